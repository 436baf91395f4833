"""Lock-step: a stalled companion host cannot make the autopilot HOLD.

The companion is frozen (SIGSTOP) for half a second mid-plan, as a loaded host would stall
it. With the SITL's wall-clock pacing the autopilot loses the stream and HOLDs, as the
contract requires (the control case: it shows the stall is real). With `--lockstep` the
SITL's simulated time waits for the companion's answer, so the flight does not see the
stall at all. This is what makes the end-to-end suite independent of the host's load.
"""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path

import pytest

from bimppi_link.demo_scenario import scenario_yaml
from bimppi_link.harness import Session
from bimppi_link.protocol import TEXT_STREAM_LOST
from sitl.truthlog import truth_summary

from .conftest import SPEEDUP, TUNED

WALL_CLOCK_SPEEDUP = 3.0  # the control case: a fast SITL HOLDs all the more
STALL_S = 0.5  # wall: five times INSP_TMO_MS at speedup 1


def _stall_mid_plan(tmp_path: Path, lockstep_s: float | None) -> tuple[Session, float]:
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(scenario_yaml("full"), encoding="utf-8")
    speedup = WALL_CLOCK_SPEEDUP if lockstep_s is None else SPEEDUP
    s = Session(tmp_path / "run", scenario=scenario, seed=3, speedup=speedup,
                vehicle_config=str(TUNED), lockstep_s=lockstep_s)
    gcs = s.gcs
    ok, why = s.start_plan(0, 6.0)
    assert ok, why
    assert gcs.wait(lambda x: x.named.get("LNK_PHI", 0.0) > math.radians(30.0), s.wall(30))
    t_stall = time.monotonic()
    pid = s.node.popen.pid
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(STALL_S)
    finally:
        os.kill(pid, signal.SIGCONT)
    return s, t_stall


@pytest.fixture
def sessions() -> list[Session]:
    made: list[Session] = []
    yield made
    for s in made:
        s.close()


def test_a_stalled_companion_makes_the_wall_clock_sitl_hold(tmp_path: Path,
                                                             sessions: list[Session]) -> None:
    s, t_stall = _stall_mid_plan(tmp_path, lockstep_s=None)
    sessions.append(s)
    assert s.gcs.wait_text("ap", TEXT_STREAM_LOST, s.wall(3), since=t_stall), \
        "the control case did not HOLD: the stall did not reach the flight"
    # The samples queued during the stall are judged in order, so the angle stays on the
    # gyro's path: the stall is a HOLD and a resume, never an angle-integrity stop.
    assert s.gcs.wait_text("ap", "INSP: resumed", s.wall(5), since=t_stall)
    assert s.gcs.sleep_sim(2.0), "the simulation stopped"
    stops = [t for t in s.gcs.texts("node", t_stall) if t.startswith("SAFE:")]
    assert not stops, stops


def test_lockstep_hides_the_stall_from_the_flight(tmp_path: Path,
                                                  sessions: list[Session]) -> None:
    s, t_stall = _stall_mid_plan(tmp_path, lockstep_s=2.0)
    sessions.append(s)
    done = s.gcs.wait_text("node", "PLAN: full complete", s.wall(80), since=t_stall)
    assert done is not None, s.gcs.texts("node", t_stall)
    assert not [t for t in s.gcs.texts("ap") if t.startswith(TEXT_STREAM_LOST)]
    assert s.sitl is not None
    s.sitl.stop()
    truth = truth_summary(s.truth)
    assert truth["lost_contact"] is False
    assert truth.get("truth_holds", 0) == 0
