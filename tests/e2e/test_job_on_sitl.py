"""End to end: the example job (two supports, twelve stops) flown by the companion process
on the SITL vehicle process, the companion SIGKILLed mid-job and restarted.

The ground station uploads the job by the mission protocol (as `bimppi gcs job load`) and
starts it with MAV_CMD_JOB_START.
Judged from the SITL's own records: its truth log (the true roll never inside a keep-out
sector, before, during and after the restart), its camera's captures (one per stop, each
at the stop within the dwell tolerance), and the companion's stops CSV (every stop once).
"""

from __future__ import annotations

import csv
import math
import time
from importlib import resources
from pathlib import Path
from typing import Any

import pytest
import yaml

from bimppi_link import job
from bimppi_link.demo_scenario import scenario_yaml
from bimppi_link.gcs.commands import ExitCode
from bimppi_link.harness import NODE, raw_command
from bimppi_link.protocol import MAV_CMD_JOB_START, MAV_RESULT_ACCEPTED, Regime
from sitl.camera import captures_in_log
from sitl.truthlog import rows

from .conftest import TUNED


def _example() -> job.JobFile:
    return job.from_mapping(yaml.safe_load(resources.files("bimppi_link.data")
                                           .joinpath("job-two-supports.yaml")
                                           .read_text("utf-8")))


def test_the_example_job_survives_a_companion_kill_without_entering_a_keep_out_sector(
        tmp_path: Path, session_factory: Any) -> None:
    j = _example()
    scenario = tmp_path / "scenario.yaml"  # on the pipe top; the stick up once in INSPECT
    scenario.write_text(scenario_yaml("full"), encoding="utf-8")
    s = session_factory(vehicle_config=str(TUNED), scenario=scenario)
    assert s.wait_node_up(), s.node.tail()
    verdict = s.gcs.upload_job(j, timeout=s.wall(30))
    assert verdict is not None and verdict.exit_code == ExitCode.ACCEPTED, verdict
    ok, why = s.arm()
    assert ok, why
    result, why = s.request_regime(Regime.I, timeout=s.wall(20))
    assert result == MAV_RESULT_ACCEPTED, why
    result, why = s.gcs.until_accepted(raw_command(MAV_CMD_JOB_START), timeout=s.wall(15))
    assert result == MAV_RESULT_ACCEPTED, why
    # mid-job: stop 5 (350 deg) done, on the way to 330 over the top
    # waits in simulated time: in lock-step the host's load slows the simulation
    assert s.gcs.wait_text_sim(NODE, "JOB: stop 5/12", 90.0), s.gcs.texts(NODE)
    assert s.gcs.sleep_sim(2.0), "the simulation stopped"  # on the way to 330
    s.node.kill()
    killed = time.monotonic()
    s.node = s.start_node("companion-restarted")
    # the restart is the companion process starting: a wall-clock wait
    resumed = s.gcs.wait_text(NODE, "resumed in INSPECT: job from", s.wall(20), since=killed)
    assert resumed is not None, s.node.tail()
    done = s.gcs.wait_text_sim(NODE, "JOB: complete", 90.0, since=killed)
    assert done == "JOB: complete, 12 of 12 stops", (done, s.gcs.texts(NODE, killed))
    assert s.sitl is not None
    s.sitl.stop()  # its logs complete

    # the true roll never entered a keep-out sector
    truth = [float(r["roll_unwrapped_rad"]) for r in rows(s.truth)]
    assert len(truth) > 1000
    inside = [math.degrees(phi) for phi in truth
              if any(k.contains(math.degrees(phi)) for k in j.keep_out)]
    assert not inside, inside[:5]
    # one capture per stop (a stop triggered again after the restart is not taken twice),
    # each at its stop within the dwell tolerance
    captures = captures_in_log((s.out / "sitl.log").read_text(errors="replace"))
    tolerance = j.job.dwell.tolerance_deg
    stops = job.stops(j.job)
    assert sorted(captures) == [stop.index + 1 for stop in stops]
    for stop in stops:
        error = (captures[stop.index + 1] - stop.angle_deg + 180.0) % 360.0 - 180.0
        assert abs(error) <= tolerance, (stop, captures[stop.index + 1])
    # the stops CSV: every stop once, in order, within the tolerance, with its image
    table = list(csv.DictReader((s.log_dir / "coverage.csv").read_text().splitlines()))
    assert [int(r["stop"]) for r in table] == [stop.index for stop in stops]
    assert all(r["within_tolerance"] == "yes" for r in table), table
    assert all(r["payload"].startswith("camera image") for r in table), table
    assert [float(r["target_deg"]) for r in table] == pytest.approx(
        [stop.angle_deg for stop in stops])
