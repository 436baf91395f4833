"""GCS-loss and battery failsafes in INSPECT and REVERSE on the real (patched) ArduCopter
SITL, JSON backend, every arming check enabled (docs/firmware.md, "Failsafes"). A battery
failsafe latches until a reboot, so this module has its own boot, on top of the pipe; the
tests run in file order and each leaves the vehicle where the next one expects it:

1. GCS loss mid-inspection: with FS_GCS_ENABLE 1 (RTL in the stock modes) the pilot's ground
   station, heartbeating as ArduPilot's GCS, falls silent for longer than FS_GCS_TIMEOUT:
   `GCS Failsafe - Continuing`, the mode stays INSPECT, the companion's goto completes on
   the pipe, and `GCS Failsafe Cleared` when the heartbeats return;
2. battery low mid-plan (SITL's battery, SIM_BATT_VOLTAGE, below BATT_LOW_VOLT): `Battery
   Failsafe - Continuing`, INSPECT kept, the top-bottom plan completes; then R under the
   pipe and the battery critical (below BATT_CRT_VOLT) in REVERSE: `Battery Failsafe -
   Continuing` again, REVERSE kept, the vehicle stays pressed on the underside, inverted;
   and a GCS loss there, which REVERSE also rides out.

What bimppi.parm sets for the stock modes (LAND on a low battery) is the stock action;
these tests check that the patched modes keep control instead. Skipped visibly without
the binary.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from ardupilot_harness import skip_reason
from operations import (
    ROLL_TOLERANCE_DEG,
    Rig,
    booted_rig,
    fly_goto,
    into_inspect_on_top,
    inverted_error_deg,
    last_contact,
    session,
    start_goto,
    truth_now,
    truth_rows,
    wait_goto_done,
)
from pilot_link import GCS_SYSID, INSPECT, REVERSE

GCS_TIMEOUT_S = 3.0  # FS_GCS_TIMEOUT (ArduPilot's range 2..120 s)
GCS_SILENCE_S = 6.0  # how long the ground station stays silent: twice the timeout
BATT_LOW_TIMER_S = 3.0  # BATT_LOW_TIMER: a low voltage counts after this long
BATT_LOW_VOLT = 10.5
BATT_CRT_VOLT = 9.0
# SITL's battery reads SIM_BATT_VOLTAGE minus 0.7 V at full throttle (about 0.1-0.4 V here)
SIM_VOLTS_LOW = 10.2  # below BATT_LOW_VOLT, above BATT_CRT_VOLT at any throttle
SIM_VOLTS_CRITICAL = 8.5  # below BATT_CRT_VOLT
UNDERSIDE_S = 5.0  # how long REVERSE must keep the vehicle on the underside after it


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    reason = skip_reason()
    if reason:
        pytest.skip(reason)
    with booted_rig(tmp_path_factory.mktemp("failsafes")) as r:
        r.pilot.gcs_heartbeats(True)
        # the suites' parameter file makes sysid 1 ArduPilot's GCS (for RC overrides), and
        # the companion is sysid 1 too: here the GCS is the pilot's ground station alone
        for name, value in (("MAV_GCS_SYSID", GCS_SYSID), ("FS_GCS_ENABLE", 1),
                            ("FS_GCS_TIMEOUT", GCS_TIMEOUT_S),
                            ("BATT_LOW_TIMER", BATT_LOW_TIMER_S),
                            ("BATT_LOW_VOLT", BATT_LOW_VOLT), ("BATT_CRT_VOLT", BATT_CRT_VOLT)):
            r.pilot.set_param(name, value)
        yield r


def _gcs_loss(rig: Rig) -> tuple[list[str], set[int]]:
    """The ground station silent for GCS_SILENCE_S, then back. Returns (texts meanwhile,
    modes seen meanwhile)."""
    pilot = rig.pilot
    since = time.monotonic()
    modes: set[int] = set()
    pilot.gcs_heartbeats(False)
    end = time.monotonic() + GCS_SILENCE_S
    while time.monotonic() < end:
        if pilot.seen.mode is not None:
            modes.add(pilot.seen.mode)
        time.sleep(0.1)
    pilot.gcs_heartbeats(True)
    assert pilot.wait_text("GCS Failsafe Cleared", 10.0, since), pilot.texts(since)
    return pilot.texts(since), modes


def _failsafe_texts(texts: list[str]) -> list[str]:
    return [t for t in texts if "ailsafe" in t or "Battery" in t]


# --- 1 ------------------------------------------------------------------------------------
@pytest.mark.ardupilot
def test_gcs_loss_mid_inspection_continues(rig: Rig, tmp_path: Path) -> None:
    ap, pilot = rig.ap, rig.pilot
    assert last_contact(ap.truth_log) == "pipe", "starts on top of the pipe (boot pose)"
    s = session(rig, tmp_path / "gcs-loss")
    try:
        into_inspect_on_top(rig, s)
        t0 = truth_now(ap.truth_log)
        since = start_goto(s, 90.0, 8.0)
        time.sleep(1.0)
        texts, modes = _gcs_loss(rig)
        print(f"\nGCS loss in INSPECT: modes {sorted(modes)}, texts {_failsafe_texts(texts)}")
        assert any("GCS Failsafe - Continuing" in t for t in texts), texts
        assert modes == {INSPECT}, f"the mode changed in the GCS failsafe: {modes}"
        wait_goto_done(s, since)
        contacts = sorted({r["contact"] for r in truth_rows(ap.truth_log, t0)})
        assert contacts == ["pipe"], f"left the pipe: {contacts}"
        # home to the top for the next test, staying in I
        fly_goto(s, 0.0)
        assert pilot.seen.mode == INSPECT
    finally:
        s.close()


# --- 2 ------------------------------------------------------------------------------------
@pytest.mark.ardupilot
def test_battery_failsafes_in_inspect_then_reverse_continue(rig: Rig, tmp_path: Path) -> None:
    from bimppi_link.protocol import MAV_CMD_PLAN_START, MAV_RESULT_ACCEPTED, PlanKind, Regime

    ap, pilot = rig.ap, rig.pilot
    assert last_contact(ap.truth_log) == "pipe", "starts on the pipe (after test 1)"
    s = session(rig, tmp_path / "battery")
    try:
        # the companion adopts the vehicle in INSPECT where test 1 left it, holding
        assert s.wait_node_up(), s.node.tail()
        assert s.wait_regime(Regime.I, s.wall(20)), s.node.tail()
        time.sleep(2.0)  # the adopt's push ramp
        since = time.monotonic()
        result, why = s.gcs.until_accepted(MAV_CMD_PLAN_START, int(PlanKind.TOP_TO_BOTTOM),
                                           6.0, 1, timeout=s.wall(10))
        assert result == MAV_RESULT_ACCEPTED, why
        time.sleep(3.0)
        pilot.set_param("SIM_BATT_VOLTAGE", SIM_VOLTS_LOW)
        low = pilot.wait_text("Battery Failsafe", s.wall(BATT_LOW_TIMER_S + 20), since)
        texts = pilot.texts(since)
        print(f"\nbattery low in INSPECT: mode {pilot.seen.mode}, texts "
              f"{_failsafe_texts(texts)}")
        assert low == "Battery Failsafe - Continuing", texts
        assert pilot.seen.mode == INSPECT
        done = s.gcs.wait_text("node", "PLAN: top-bottom complete", s.wall(60), since)
        assert done, f"the plan did not complete: {s.node.tail()}"
        assert pilot.seen.mode == INSPECT
        result, why = s.request_regime(Regime.R, timeout=s.wall(15))
        assert result == MAV_RESULT_ACCEPTED, why
        assert s.wait_regime(Regime.R, s.wall(15)), s.node.tail()
        assert pilot.wait(lambda x: x.mode == REVERSE, 10.0)
    finally:
        s.close()
    # in REVERSE under the pipe on the pilot's collective: the battery goes critical
    since = time.monotonic()
    t0 = truth_now(ap.truth_log)
    pilot.set_param("SIM_BATT_VOLTAGE", SIM_VOLTS_CRITICAL)
    assert pilot.wait_text("Battery 1 is critical", BATT_LOW_TIMER_S + 20, since), \
        pilot.texts(since)
    critical = [t for t in pilot.texts(since) if "Battery Failsafe" in t]
    time.sleep(UNDERSIDE_S)
    texts, modes = _gcs_loss(rig)
    rows = truth_rows(ap.truth_log, t0)
    worst = max(inverted_error_deg(r) for r in rows)
    contacts = sorted({r["contact"] for r in rows})
    print(f"\nbattery critical, then GCS loss, in REVERSE: modes {sorted(modes)}, contact "
          f"{contacts}, worst roll {worst:.1f} deg from inverted, texts "
          f"{critical + _failsafe_texts(texts)}")
    assert critical == ["Battery Failsafe - Continuing"], pilot.texts(since)
    assert any("GCS Failsafe - Continuing" in t for t in texts), texts
    assert modes == {REVERSE} and pilot.seen.mode == REVERSE, modes
    assert contacts == ["pipe"], f"left the underside: {contacts}"
    assert worst < ROLL_TOLERANCE_DEG
