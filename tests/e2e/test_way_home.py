"""Issue 9 finding: "After an abort there is no way home."

Stopped at 101-115 deg, every command was refused (a plan starts only at the top or the
bottom; R only near the bottom). Here, over real sockets with the SITL vehicle: a full
perimeter is aborted past 110 deg, the paper's commands are still refused there, and
`goto` (MAV_CMD_PLAN_GOTO, contract v2) brings the vehicle home to the top, from where it
leaves to N. The vehicle never leaves the pipe.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from bimppi_link.demo_scenario import scenario_yaml
from bimppi_link.harness import Session
from bimppi_link.protocol import (
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_GOTO,
    MAV_CMD_PLAN_START,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    Regime,
)
from sitl.truthlog import truth_summary

from .conftest import TUNED

ABORT_AT_DEG = 110.0


@pytest.fixture
def session(tmp_path: Path, session_factory) -> Session:  # type: ignore[no-untyped-def]
    # lock-step (conftest): an abort, refusals and a goto need no wall clock
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(scenario_yaml("full"), encoding="utf-8")
    return session_factory(scenario=scenario, vehicle_config=str(TUNED))


def test_home_from_the_side_after_an_abort(session: Session) -> None:
    s, gcs = session, session.gcs
    ok, why = s.start_plan(0, 6.0)
    assert ok, why
    assert gcs.wait(lambda x: x.named.get("LNK_PHI", 0.0) > math.radians(ABORT_AT_DEG),
                    s.wall(40)), "the plan did not reach the side of the pipe"
    t_abort = time.monotonic()
    result, texts = gcs.command("node", MAV_CMD_PLAN_ABORT)
    assert result == MAV_RESULT_ACCEPTED, texts
    assert gcs.wait_text("node", "PLAN: aborted", s.wall(2), since=t_abort)

    # On the side of the pipe the paper's operations have no way out ...
    result, texts = gcs.command("node", MAV_CMD_DO_SET_MODE, 1, int(Regime.N))
    assert result == MAV_RESULT_DENIED and any("end:" in t for t in texts), texts
    result, texts = gcs.command("node", MAV_CMD_PLAN_START, 0, 6, 1)
    assert result == MAV_RESULT_DENIED, texts
    # ... goto has: home to the top, the shorter way.
    t_home = time.monotonic()
    result, why = gcs.until_accepted(MAV_CMD_PLAN_GOTO, 0.0, 6.0, 0, timeout=s.wall(10))
    assert result == MAV_RESULT_ACCEPTED, why
    done = gcs.wait_text("node", "PLAN: goto complete", s.wall(40), since=t_home)
    assert done is not None, gcs.texts("node", t_home)
    phi = gcs.wait(lambda x: abs(x.named.get("LNK_PHI", 9.0)) < math.radians(5.0), s.wall(5))
    assert phi, "not back at the top"

    # From the top the way out is open.
    result, why = s.request_regime(Regime.N, timeout=s.wall(10))
    assert result == MAV_RESULT_ACCEPTED, why
    assert s.wait_regime(Regime.N, s.wall(10))
    assert s.sitl is not None
    s.sitl.stop()
    assert truth_summary(s.truth)["lost_contact"] is False
