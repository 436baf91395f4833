"""Whole operations and failsafes on the real (patched) ArduCopter SITL, JSON backend,
every arming check enabled. One ArduPilot boot for the module, started inverted on the
floor right under the pipe (scenario bottom-top-start); the tests run in file order and
each leaves the vehicle where the next one expects it:

1. arming upside down: refused in STABILIZE ("Leaning"), accepted in REVERSE (the patched
   lean check measures from inverted);
2. bottom -> top: take-off in REVERSE from the floor onto the pipe's underside, an RC loss
   there (SIM_RC_FAIL, ArduPilot's RC-loss simulation: REVERSE continues on the last good
   collective), the companion's INSPECT and its bottom-top plan with an RC loss mid-plan
   (INSPECT continues), N on top;
3. reconnect: the companion's link to the autopilot is cut mid-inspection and restored;
   ArduCopter HOLDs the angle, the companion takes the vehicle back and brings it home;
4. top -> bottom, REVERSE down to the floor: the inverted landing is detected and a normal
   disarm is accepted (the land detector measures the requested lean from inverted).

The pilot's sticks go to SITL's RC input (SIM_RC_FAIL can take them away); arming, modes
and texts use ArduPilot's second link. Skipped visibly without the binary.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from ardupilot_harness import skip_reason
from operations import (
    DESCEND_US,
    IDLE_US,
    RC_LOSS_S,
    ROLL_TOLERANCE_DEG,
    Rig,
    booted_rig,
    climb_onto_the_underside,
    fly_goto,
    into_inspect_on_top,
    inverted_error_deg,
    last_contact,
    leave_to_n_and_disarm,
    rc_loss,
    roll_deg,
    session,
    truth_now,
    truth_rows,
    wait_contact,
)
from pilot_link import INSPECT, MAV_LANDED_STATE_ON_GROUND, REVERSE, STABILIZE


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    reason = skip_reason()
    if reason:
        pytest.skip(reason)
    with booted_rig(tmp_path_factory.mktemp("operations"), "bottom-top-start") as r:
        yield r


# --- 1 ------------------------------------------------------------------------------------
@pytest.mark.ardupilot
def test_arming_upside_down_is_refused_in_stabilize_and_accepted_in_reverse(rig: Rig) -> None:
    pilot = rig.pilot
    assert pilot.wait(lambda s: s.mode == STABILIZE, 10.0)
    ok, texts = pilot.arm()
    assert not ok, "ArduCopter armed upside down in STABILIZE"
    assert any("Leaning" in t for t in texts), texts
    assert pilot.set_mode(REVERSE), "REVERSE refused"
    ok, texts = pilot.arm()
    assert ok, f"arming inverted in REVERSE refused: {texts}"
    ok, texts = pilot.arm(False)
    assert ok, f"disarm refused: {texts}"


# --- 2 ------------------------------------------------------------------------------------
@pytest.mark.ardupilot
def test_bottom_to_top_from_the_floor_with_rc_losses_in_reverse_and_inspect(
        rig: Rig, tmp_path: Path) -> None:
    from bimppi_link.protocol import MAV_CMD_PLAN_START, MAV_RESULT_ACCEPTED, PlanKind, Regime

    ap, pilot = rig.ap, rig.pilot
    assert last_contact(ap.truth_log) == "floor", "starts inverted on the floor (boot pose)"
    s = session(rig, tmp_path / "bottom-top")
    try:
        assert s.wait_node_up(), s.node.tail()
        climb_onto_the_underside(rig)
        # RC loss on the underside in REVERSE: it goes on pressing with the last collective
        texts, modes, t0 = rc_loss(rig, RC_LOSS_S)
        rows = truth_rows(ap.truth_log, t0)
        worst = max(inverted_error_deg(r) for r in rows)
        contacts = sorted({r["contact"] for r in rows})
        print(f"\nRC loss in REVERSE: modes {sorted(modes)}, contact {contacts}, worst roll "
              f"{worst:.1f} deg from inverted, texts {[t for t in texts if 'ailsafe' in t]}")
        assert any("Radio Failsafe - Continuing" in t for t in texts), texts
        assert modes == {REVERSE}, f"the mode changed in the RC failsafe: {modes}"
        assert worst < ROLL_TOLERANCE_DEG
        assert contacts == ["pipe"], f"left the underside during the RC loss: {contacts}"
        # the companion takes over from REVERSE and runs the bottom-top plan
        result, why = s.request_regime(Regime.I, timeout=s.wall(30))
        assert result == MAV_RESULT_ACCEPTED, why
        assert pilot.wait(lambda x: x.mode == INSPECT, 10.0)
        assert s.wait_regime(Regime.I, s.wall(20)), s.node.tail()
        time.sleep(2.0)  # the handover's ramp
        since = time.monotonic()
        result, why = s.gcs.until_accepted(MAV_CMD_PLAN_START, int(PlanKind.BOTTOM_TO_TOP),
                                           6.0, 1, timeout=s.wall(10))
        assert result == MAV_RESULT_ACCEPTED, why
        time.sleep(5.0)
        # RC loss mid-plan in INSPECT: the companion goes on flying
        texts, modes, _ = rc_loss(rig, RC_LOSS_S)
        print(f"\nRC loss in INSPECT: modes {sorted(modes)}, "
              f"texts {[t for t in texts if 'ailsafe' in t]}")
        assert any("Radio Failsafe - Continuing" in t for t in texts), texts
        assert modes == {INSPECT}, f"the mode changed in the RC failsafe: {modes}"
        done = s.gcs.wait_text("node", "PLAN: bottom-top complete", s.wall(60), since)
        assert done, f"the plan did not complete: {s.node.tail()}"
        leave_to_n_and_disarm(rig, s)
    finally:
        s.close()
    rows = truth_rows(ap.truth_log)
    assert rows[-1]["contact"] == "pipe" and abs(roll_deg(rows[-1])) < 10.0, rows[-1]


# --- 3 ------------------------------------------------------------------------------------
@pytest.mark.ardupilot
def test_reconnect_after_the_companion_link_is_cut_mid_inspection(
        rig: Rig, tmp_path: Path) -> None:
    ap, pilot = rig.ap, rig.pilot
    assert last_contact(ap.truth_log) == "pipe", "starts on top of the pipe (after test 2)"
    s = session(rig, tmp_path / "reconnect")
    try:
        into_inspect_on_top(rig, s)
        fly_goto(s, 60.0)
        t_cut = time.monotonic()
        truth_cut = truth_now(ap.truth_log)
        rig.link.cut()
        assert pilot.wait_text("stream lost, HOLD", 5.0, t_cut), pilot.texts(t_cut)
        time.sleep(3.0)
        rig.link.restore()
        resumed = pilot.wait_text("INSP: resumed", s.wall(20), t_cut)
        assert resumed, f"ArduCopter did not resume: {pilot.texts(t_cut)}\n{s.node.tail()}"
        assert pilot.seen.mode == INSPECT
        rows = truth_rows(ap.truth_log, truth_cut)
        contacts = sorted({r["contact"] for r in rows})
        roll0 = roll_deg(rows[0])
        dev = max(abs((roll_deg(r) - roll0 + 180.0) % 360.0 - 180.0) for r in rows)
        print(f"\nlink cut at {roll0:.1f} deg for 3 s: max |roll - roll at cut| {dev:.2f} "
              f"deg, contact {contacts}, datagrams dropped {rig.link.dropped}")
        assert contacts == ["pipe"], contacts
        assert dev < 10.0
        # the companion has the vehicle again: home to the top, N, disarm
        fly_goto(s, 0.0)
        leave_to_n_and_disarm(rig, s)
    finally:
        s.close()


# --- 4 ------------------------------------------------------------------------------------
@pytest.mark.ardupilot
def test_top_to_bottom_then_an_inverted_landing_disarms_normally(
        rig: Rig, tmp_path: Path) -> None:
    from bimppi_link.protocol import MAV_CMD_PLAN_START, MAV_RESULT_ACCEPTED, PlanKind, Regime

    ap, pilot = rig.ap, rig.pilot
    assert last_contact(ap.truth_log) == "pipe", "starts on top of the pipe (after test 3)"
    s = session(rig, tmp_path / "top-bottom")
    try:
        into_inspect_on_top(rig, s)
        since = time.monotonic()
        result, why = s.gcs.until_accepted(MAV_CMD_PLAN_START, int(PlanKind.TOP_TO_BOTTOM),
                                           6.0, 1, timeout=s.wall(10))
        assert result == MAV_RESULT_ACCEPTED, why
        done = s.gcs.wait_text("node", "PLAN: top-bottom complete", s.wall(60), since)
        assert done, f"the plan did not complete: {s.node.tail()}"
        result, why = s.request_regime(Regime.R, timeout=s.wall(15))
        assert result == MAV_RESULT_ACCEPTED, why
        assert s.wait_regime(Regime.R, s.wall(15)), s.node.tail()
        assert pilot.wait(lambda x: x.mode == REVERSE, 10.0)
    finally:
        s.close()
    # the pilot flies REVERSE down to the floor, inverted, onto the top landing gear
    ap.send_pilot_rc(DESCEND_US)
    assert wait_contact(ap, "air", 20.0), "did not leave the pipe"
    assert wait_contact(ap, "floor", 30.0), "did not reach the floor"
    ap.send_pilot_rc(IDLE_US)
    landed = pilot.wait(lambda x: x.landed_state == MAV_LANDED_STATE_ON_GROUND, 15.0)
    ok, texts = pilot.arm(False)  # a normal disarm, no force
    if not ok:
        pilot.arm(False, force=True)  # leave the vehicle safe for whatever runs next
    assert landed, (f"ArduCopter did not detect the inverted landing (landed_state "
                    f"{pilot.seen.landed_state})")
    assert ok, f"normal disarm after the inverted landing refused: {texts}"

