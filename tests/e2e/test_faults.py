"""Refusals, an autopilot restart, and the companion killed mid-inspection."""

from __future__ import annotations

import time
from pathlib import Path

from bimppi_link.demo_scenario import scenario_yaml
from bimppi_link.harness import GroundStation, Session
from bimppi_link.link.logs import SAMPLE_COLUMNS
from bimppi_link.protocol import (
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_START,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    Regime,
)
from bimppi_link.run_metrics import read_all_samples
from sitl.truthlog import truth_summary

from .conftest import ardupilot, autopilot_url


def _refused(gcs: GroundStation, guard: str, command: int, *params: float) -> None:
    result, texts = gcs.command("node", command, *params)
    assert result == MAV_RESULT_DENIED, (result, texts)
    assert any(f"refused: {guard}:" in t for t in texts), texts


def _refusal_paths(s: Session, can_arm: bool) -> None:
    gcs = s.gcs
    assert s.wait_node_up(), s.node.tail()
    assert gcs.wait(lambda x: x.named.get("LNK_RATE", 0) > 10, s.wall(5)), \
        "no attitude stream reached the companion"
    _refused(gcs, "state", MAV_CMD_PLAN_START, 0, 6, 1)  # plans run in I only
    _refused(gcs, "plan", MAV_CMD_PLAN_ABORT)
    _refused(gcs, "route", MAV_CMD_DO_SET_MODE, 1, 1)  # N -> R directly
    _refused(gcs, "mode", MAV_CMD_DO_SET_MODE, 1, 7)
    _refused(gcs, "armed", MAV_CMD_DO_SET_MODE, 1, 2)  # disarmed
    other = GroundStation(s.node_gcs_port, None, sysid=gcs.sysid, gcs_sysid=77)
    try:
        result, texts = other.command("node", MAV_CMD_DO_SET_MODE, 1, 2)
        assert result == MAV_RESULT_DENIED and any("sysid" in t for t in texts), texts
    finally:
        other.close()
    if not can_arm:
        return
    ok, why = s.arm()
    assert ok, why
    result, why = s.request_regime(Regime.I, timeout=s.wall(10))
    assert result == MAV_RESULT_ACCEPTED, why
    # Busy while the push ramps (1 s simulated).
    result, _ = gcs.command("node", MAV_CMD_PLAN_START, 0, 6, 1)
    assert result in (MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED)
    assert gcs.wait(lambda x: x.node_regime == 2, s.wall(5)), "the status never said I"
    # Past the arming delay and the ramp: wait for the companion to say so, not a fixed time.
    assert gcs.wait_text("node", "contact push reached", s.wall(10)), s.node.tail()
    # No scripted pilot: the throttle stick is down, HOLD would drop the vehicle.
    _refused(gcs, "collective", MAV_CMD_PLAN_START, 0, 6, 1)
    _refused(gcs, "rate", MAV_CMD_PLAN_START, 0, 50, 1)
    _refused(gcs, "direction", MAV_CMD_PLAN_START, 0, 6, 0)
    _refused(gcs, "start", MAV_CMD_PLAN_START, 2, 6, 1)  # bottom->top from the top
    _refused(gcs, "end", MAV_CMD_DO_SET_MODE, 1, 1)  # R is left at the bottom only
    result, why = s.request_regime(Regime.N, timeout=s.wall(10))
    assert result == MAV_RESULT_ACCEPTED, why
    assert s.wait_regime(Regime.N, s.wall(5)), s.node.tail()


def test_refusals_on_the_sitl(session_factory) -> None:  # type: ignore[no-untyped-def]
    s = session_factory()
    _refusal_paths(s, can_arm=True)


@ardupilot
def test_refusals_on_ardupilot(session_factory) -> None:  # type: ignore[no-untyped-def]
    s = session_factory(autopilot_url=autopilot_url())
    _refusal_paths(s, can_arm=False)


def test_reconnect_after_autopilot_restart(session_factory) -> None:  # type: ignore[no-untyped-def]
    s = session_factory()
    gcs = s.gcs
    assert s.wait_node_up()
    assert gcs.wait(lambda x: x.named.get("LNK_RATE", 0) > 10, s.wall(5))
    assert s.sitl is not None
    s.sitl.stop()
    assert gcs.wait(lambda x: x.named.get("LNK_RATE", 1) == 0, 10), "stream did not stop"
    s.sitl = s.start_sitl(name="sitl-restarted")
    # The companion notices (time_boot_ms back / heartbeat gap) and asks for the streams.
    assert gcs.wait(lambda x: x.named.get("LNK_RATE", 0) > 10, 20), s.node.tail()
    log = s.node.log_path.read_text()
    assert "restarted" in log or "again" in log


STATE, PHI = SAMPLE_COLUMNS.index("state"), SAMPLE_COLUMNS.index("phi_rad")


def _latest_phi(log_dir: Path) -> float | None:
    files = sorted(log_dir.glob("samples-*.csv"), key=lambda p: p.stat().st_mtime)
    if not files:
        return None
    lines = files[-1].read_text().splitlines()
    for line in reversed(lines[1:]):
        parts = line.split(",")
        if len(parts) == len(SAMPLE_COLUMNS) and parts[STATE] == "I-PLAN":
            return float(parts[PHI])
    return None


def test_node_killed_mid_inspection_resumes(tmp_path: Path, session_factory) -> None:  # type: ignore[no-untyped-def]
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(scenario_yaml("full"))
    s = session_factory(scenario=scenario)
    gcs = s.gcs
    assert s.wait_node_up()
    ok, why = s.arm()
    assert ok, why
    result, why = s.request_regime(Regime.I, timeout=s.wall(20))
    assert result == MAV_RESULT_ACCEPTED, why
    result, why = gcs.until_accepted(MAV_CMD_PLAN_START, 0, 6, 1, timeout=s.wall(10))
    assert result == MAV_RESULT_ACCEPTED, why
    # Kill it past 150 deg (near the bottom, where HOLD keeps contact without help).
    end = time.monotonic() + s.wall(40)
    import math
    while time.monotonic() < end:
        phi = _latest_phi(s.log_dir)
        if phi is not None and phi > math.radians(150):
            break
        time.sleep(0.2)
    else:
        raise AssertionError("plan did not reach 150 deg")
    t_kill = time.monotonic()
    s.node.kill()
    assert gcs.wait_text("ap", "stream lost, HOLD", s.wall(2), since=t_kill), \
        "autopilot did not HOLD"
    assert gcs.sleep_sim(1.0), "the simulation stopped"  # a second in HOLD
    s.node = s.start_node(name="companion-restarted")
    # (Its first words go to the log: on a udpin GCS link a fresh process cannot reach the
    # ground station before it has heard from it.)
    end = time.monotonic() + s.wall(10)
    while time.monotonic() < end and "resumed in INSPECT: plan full" not in \
            s.node.log_path.read_text():
        time.sleep(0.2)
    assert "resumed in INSPECT: plan full" in s.node.log_path.read_text(), s.node.tail()
    done = gcs.wait_text("node", "PLAN: full", s.wall(40), since=t_kill)
    assert done is not None and "complete" in done, done
    truth = truth_summary(s.truth)
    assert truth["lost_contact"] is False
    assert truth["frames_rejected"] == 0  # node-monotonic time_usec survives the restart
    cols = read_all_samples(s.log_dir)
    assert cols["state"].count("I-PLAN") > 0
