"""The MAVProxy module: the real mavproxy.py, non-interactive, against a stand-in companion
(the end-to-end run against `bimppi link` + SITL is in test_gcs_e2e.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from bimppi_link.gcs.keys import keygen, load_key
from bimppi_link.processes import free_udp_port
from bimppi_link.protocol import MAV_CMD_DO_SET_MODE, MAV_RESULT_DENIED

from .mavproxy_run import require_mavproxy, run_mavproxy
from .responder import FakeCompanion

pytestmark = pytest.mark.usefixtures("_mavproxy")


@pytest.fixture
def _mavproxy() -> None:
    require_mavproxy()


def refuse_inspect(msg: Any) -> tuple[int | None, str | None]:
    if msg.command == MAV_CMD_DO_SET_MODE and msg.param2 == 2:
        return MAV_RESULT_DENIED, "mode I refused: not on the pipe"
    return 0, None


def test_commands_in_real_mavproxy(tmp_path: Path) -> None:
    with FakeCompanion(refuse_inspect) as fake:
        out = run_mavproxy(fake.url, ["bimppi mode R", "bimppi mode I",
                                      "bimppi inspect top-bottom --rate 5 --direction -1",
                                      "bimppi inspect full --rate 0", "bimppi abort",
                                      "bimppi status"],
                           [r"bimppi: abort: ACCEPTED"], tmp_path)
        received = list(fake.received)
    assert "bimppi: mode R: ACCEPTED" in out, out
    assert "bimppi: mode I: DENIED: mode I refused: not on the pipe" in out, out
    assert "bimppi: inspect top-bottom 5 deg/s direction -1: ACCEPTED" in out, out
    assert "bimppi: --rate: must be a finite number > 0" in out, out
    assert [m.command for m in received] == [176, 176, 31010, 31011]
    assert all((m.get_srcSystem(), m.get_srcComponent()) == (255, 190) for m in received)
    plan = received[2]
    assert (plan.param1, plan.param2, plan.param3) == (1, 5, -1)


LONG_REASON = ("mode I refused: route: the vehicle is 37.5 deg from the top of the pipe, "
               "land it within 15 deg first (guards.landing_tolerance_deg)")


def test_long_reasons_are_reassembled_in_real_mavproxy(tmp_path: Path) -> None:
    assert len(LONG_REASON) > 100  # three STATUSTEXT chunks
    with FakeCompanion(lambda m: (MAV_RESULT_DENIED, LONG_REASON)) as fake:
        out = run_mavproxy(fake.url, ["bimppi mode I"], [r"bimppi: mode I: DENIED"], tmp_path)
    assert f"bimppi: mode I: DENIED: {LONG_REASON}" in out, out


def test_signing_in_real_mavproxy(tmp_path: Path) -> None:
    key_file = keygen(tmp_path / "link.key")
    with FakeCompanion(key=load_key(key_file)) as fake:
        out = run_mavproxy(fake.url, ["bimppi mode R"], [r"bimppi: mode R: DENIED"], tmp_path)
        assert "mode R: DENIED: unsigned command" in out, out
        out = run_mavproxy(fake.url, [f"bimppi signing {key_file}", "bimppi mode R"],
                           [r"bimppi: mode R: ACCEPTED"], tmp_path)
        assert "signing on" in out and "bimppi: mode R: ACCEPTED" in out, out
        received = list(fake.received)
    assert [getattr(m, "_signed", False) for m in received] == [False, True]
    assert fake.regime == 1


def test_no_companion_in_real_mavproxy(tmp_path: Path) -> None:

    out = run_mavproxy(f"udpout:127.0.0.1:{free_udp_port()}",
                       ["bimppi set timeout 0.5", "bimppi abort"],
                       [r"abort: no HEARTBEAT from the companion"], tmp_path)
    assert "bimppi: abort: no HEARTBEAT from the companion" in out, out


def test_shim_makes_module_load_bimppi_work(tmp_path: Path) -> None:
    from bimppi_link.cli import main

    shim_dir = tmp_path / "shim"
    shim_dir.mkdir()
    assert main(["gcs", "mavproxy-shim", "--dir", str(shim_dir)]) == 0
    text = (shim_dir / "mavproxy_bimppi.py").read_text()
    assert "from bimppi_link.gcs.mavproxy_bimppi import init" in text


def test_jobs_in_real_mavproxy(tmp_path: Path) -> None:
    from bimppi_link import job
    from bimppi_link.data import __file__ as data_init
    from bimppi_link.protocol import (
        MAV_CMD_JOB_CONTROL,
        MAV_CMD_JOB_START,
        CompanionValue,
        JobControl,
        JobState,
        MissionResult,
    )

    example = Path(data_init).with_name("job-two-supports.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text(example.read_text().replace("diameter_m: 0.16", "diameter_m: 0.5"))
    refusals = iter([(MissionResult.ACCEPTED, None),
                     (MissionResult.DENIED, "JOB_LOAD refused: busy: a job is running")])
    values = {CompanionValue.JOB_STATE: float(JobState.LOADED), CompanionValue.JOB_DONE: 0.0,
              CompanionValue.JOB_STOPS: 12.0, CompanionValue.JOB_COVERED: 0.0}
    with FakeCompanion(job_policy=lambda _j: next(refusals), values=values) as fake:
        out = run_mavproxy(fake.url, ["bimppi job status", "bimppi set statusperiod 0.5",
                                      f"bimppi job load {bad}", f"bimppi job load {example}",
                                      "bimppi job start", "bimppi job pause",
                                      f"bimppi job load {example}"],
                           [r"bimppi: job pause: ACCEPTED", r"a job is running",
                            r" job LOADED 0/12"], tmp_path)
        jobs = list(fake.jobs)
        received = [(m.command, m.param1) for m in fake.received]
    assert f"bimppi: job {bad}: pipe.diameter_m: must be in [0.16, 0.36]" in out, out
    assert "bimppi: job load 'two supports, twelve stops' (12 stops): ACCEPTED" in out, out
    assert ("bimppi: job load 'two supports, twelve stops' (12 stops): DENIED: JOB_LOAD "
            "refused: busy: a job is running") in out, out
    assert "job  ? (no job state heard from the companion: not yet" in out, out  # at start
    assert " job LOADED 0/12" in out, out  # the status line, once the values came
    assert len(jobs) == 2 and jobs[0].job == job.load(example).job
    assert received == [(MAV_CMD_JOB_START, 0), (MAV_CMD_JOB_CONTROL, JobControl.PAUSE)]


def test_estimate_reset_in_real_mavproxy(tmp_path: Path) -> None:
    from bimppi_link.protocol import MAV_CMD_ESTIMATE_RESET

    with FakeCompanion() as fake:
        out = run_mavproxy(fake.url, ["bimppi estimate reset"],
                           [r"bimppi: estimate reset: ACCEPTED"], tmp_path)
        received = [m.command for m in fake.received]
    assert "bimppi: estimate reset: ACCEPTED" in out, out
    assert received == [MAV_CMD_ESTIMATE_RESET]
