"""The SITL vehicle's GCS-loss and battery failsafes, as the patched ArduCopter's
(events.cpp failsafe_gcs_check / failsafe_gcs_on_event / handle_battery_failsafe,
AP_BattMonitor's voltage levels and BATT_LOW_TIMER, patch 0005): REVERSE and INSPECT
continue and keep their mode, a landed stock mode disarms, an airborne one takes the action
(LAND: the SITL has no RTL). The triggers on the pure cores, the responses on the vehicle
stepped by the test, and both through the server on real loopback sockets."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st
from sitl_helpers import arm_past_delay, make_config, pressing_in_reverse
from sitl_rig import Peer, Rig

from bimppi_link.protocol import (
    ACTUATOR_GROUP,
    ARM_DISARM_FORCE,
    COMPANION_COMPID,
    DEFAULT_GCS_SYSID,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_FAILED,
    PWM_NEUTRAL,
    RC_CHANNEL_THROTTLE,
    CopterMode,
)
from sitl import headless, params, pilot
from sitl.autopilot import GCS_CHECK_PERIOD_US
from sitl.failsafes import (
    BatteryLevel,
    BatteryMonitor,
    FailsafeAction,
    FailsafeSettings,
    GcsEvent,
    GcsWatch,
    priority,
)
from sitl.physics import Contact
from sitl.sim import SimVehicle

# one slot of the slower (GCS, 3 Hz) check, waited beyond each timeout
CHECK_S = 1.2 * GCS_CHECK_PERIOD_US / 1e6

SECOND_US = 1_000_000
# the frame's failsafe actions (bimppi.parm: BATT_FS_LOW_ACT 1, BATT_FS_CRT_ACT 1) with the
# GCS failsafe on (RTL, the stock FS_GCS_ENABLE 1) and a critical level
ON = FailsafeSettings(gcs_enable=1, low_action=FailsafeAction.LAND,
                      critical_action=FailsafeAction.LAND, critical_volt=10.0)


# --- the triggers (pure) --------------------------------------------------------------------
def test_gcs_loss_needs_traffic_first_and_the_parameter_on() -> None:
    w = GcsWatch()
    assert w.update(60 * SECOND_US, ON) is None  # never heard: nothing to lose
    w.seen(0)
    assert w.update(60 * SECOND_US, replace(ON, gcs_enable=0)) is None
    assert w.update(5 * SECOND_US, ON) is None  # exactly the timeout: not yet
    assert w.update(5 * SECOND_US + 1, ON) == GcsEvent.LOST
    assert w.update(9 * SECOND_US, ON) is None  # once per loss
    w.seen(9 * SECOND_US)
    assert w.update(9 * SECOND_US + 1, ON) == GcsEvent.CLEARED
    assert w.update(10 * SECOND_US, ON) is None


@given(st.lists(st.tuples(st.booleans(), st.integers(1, 40)), min_size=1, max_size=12),
       st.integers(1, 3))
def test_the_battery_fires_exactly_when_a_dip_outlasts_the_timer(
        segments: list[tuple[bool, int]], timer_s: int) -> None:
    """Readings every 0.25 s, low or fine in runs: LOW (once) iff some unbroken run of low
    readings spans more than BATT_LOW_TIMER from its first reading to its last."""
    s = replace(ON, low_timer_s=timer_s, critical_volt=0.0)
    m = BatteryMonitor()
    step = SECOND_US // 4
    readings = [low for low, n in segments for _ in range(n)]
    events = [m.check(k * step, 10.0 if low else 12.6, s) for k, low in enumerate(readings)]
    longest, first = 0, None
    for k, low in enumerate(readings):
        first = None if not low else k if first is None else first
        if first is not None:
            longest = max(longest, (k - first) * step)
    fired = longest > timer_s * SECOND_US
    assert [e.level for e in events if e is not None] == ([BatteryLevel.LOW] if fired else [])


def test_a_dip_shorter_than_the_timer_does_nothing_and_the_level_latches() -> None:
    m = BatteryMonitor()
    for t in range(0, 10 * SECOND_US, SECOND_US // 10):  # 9.9 s below 10.5 V
        assert m.check(t, 10.2, ON) is None
    assert m.check(10 * SECOND_US, 12.6, ON) is None  # back up: the timer restarts
    assert m.check(11 * SECOND_US, 10.2, ON) is None
    event = m.check(21 * SECOND_US + 1, 10.2, ON)
    assert event is not None and event.level == BatteryLevel.LOW and event.run
    assert event.text == "Battery 1 is low 10.20V used 0 mAh"
    for t in (22, 40, 80):  # recovered or not: no second event until reboot
        assert m.check(t * SECOND_US, 12.6 if t == 22 else 10.2, ON) is None
    assert m.level == BatteryLevel.LOW and m.has_failsafed


def test_low_then_critical_are_two_events_and_critical_escalates_once() -> None:
    m = BatteryMonitor()
    m.check(0, 10.3, ON)
    low = m.check(10 * SECOND_US + 1, 10.3, ON)
    assert low is not None and low.level == BatteryLevel.LOW
    m.check(11 * SECOND_US, 9.8, ON)
    crit = m.check(21 * SECOND_US + 1, 9.8, ON)
    assert crit is not None and crit.level == BatteryLevel.CRITICAL and crit.run
    assert crit.text.startswith("Battery 1 is critical 9.80V")
    assert m.check(40 * SECOND_US, 9.8, ON) is None


def test_a_critical_action_less_urgent_than_the_low_one_is_announced_only() -> None:
    s = replace(ON, low_action=FailsafeAction.LAND, critical_action=FailsafeAction.RTL)
    m = BatteryMonitor()
    m.check(0, 9.0, replace(s, critical_volt=0.0))
    assert m.check(10 * SECOND_US + 1, 9.0, replace(s, critical_volt=0.0)) is not None
    m.check(11 * SECOND_US, 9.0, s)
    crit = m.check(21 * SECOND_US + 1, 9.0, s)
    assert crit is not None and not crit.run
    assert priority(FailsafeAction.TERMINATE) < priority(FailsafeAction.LAND) < \
        priority(FailsafeAction.RTL) < priority(FailsafeAction.NONE) < priority(42)


def test_below_both_levels_at_once_is_critical_only() -> None:
    m = BatteryMonitor()
    m.check(0, 9.0, ON)
    event = m.check(10 * SECOND_US + 1, 9.0, ON)
    assert event is not None and event.level == BatteryLevel.CRITICAL
    assert m.check(20 * SECOND_US, 9.0, ON) is None


def test_a_zero_timer_or_threshold_turns_the_voltage_failsafe_off() -> None:
    for s in (replace(ON, low_timer_s=0), replace(ON, low_volt=0.0, critical_volt=0.0)):
        m = BatteryMonitor()
        assert all(m.check(t * SECOND_US, 5.0, s) is None for t in range(0, 60, 5))


# --- the responses on the vehicle -----------------------------------------------------------
def said(v: SimVehicle) -> list[str]:
    return [t for _, t in v.autopilot.drain_texts()]


def run(v: SimVehicle, seconds: float, frames: bool = False) -> None:
    """Step the vehicle; `frames`: as the companion, a pushing frame every loop."""
    for _ in range(round(seconds * SECOND_US / v.tick_us)):
        if frames:
            v.autopilot.on_frame(v.t_us, 1, 1, ACTUATOR_GROUP, 10_000 + v.t_us,
                                 [-0.6] * 4 + [0.0] * 4)
        v.tick()


def on_the_pipe_in_inspect(settings: FailsafeSettings = ON) -> SimVehicle:
    v = SimVehicle(make_config(), 0, None)
    v.autopilot.failsafe_settings = settings
    arm_past_delay(v)
    run(v, 0.1, frames=True)
    assert v.autopilot.set_mode(int(CopterMode.INSPECT), v.t_us)[1] is None
    said(v)
    return v


def hovering_in(mode: CopterMode, settings: FailsafeSettings = ON) -> SimVehicle:
    """Took off in GUIDED to 1.5 m over the start, then `mode`."""
    v = SimVehicle(make_config(), 0, None)
    ap = v.autopilot
    ap.failsafe_settings = settings
    assert ap.set_mode(int(CopterMode.GUIDED), v.t_us)[1] is None
    arm_past_delay(v)
    x, y, z = v.estimate.position
    ap.set_guided_target((x, y, z + 1.5))
    run(v, 4.0)
    assert not ap.land_complete and ap.armed
    ap.set_rc({RC_CHANNEL_THROTTLE: PWM_NEUTRAL})  # mid stick: LOITER holds its height
    assert ap.set_mode(int(mode), v.t_us)[1] is None
    said(v)
    return v


# REVERSE pressed onto the pipe's underside (as tests/sitl/test_rc_failsafe.py)
UNDER_THE_PIPE = pressing_in_reverse("pressing-in-reverse", 9)


@pytest.fixture
def under_the_pipe(tmp_path) -> SimVehicle:  # type: ignore[no-untyped-def]
    path = tmp_path / "s.yaml"
    path.write_text(UNDER_THE_PIPE)
    v, _ = headless.run_scenario(pilot.load(path), seed=0)
    assert v.physics.contact is Contact.PIPE and v.autopilot.armed
    assert not v.autopilot.land_complete
    v.autopilot.failsafe_settings = ON
    said(v)
    return v


def test_gcs_loss_under_the_pipe_in_reverse_continues(under_the_pipe: SimVehicle) -> None:
    v = under_the_pipe
    ap = v.autopilot
    ap.gcs_seen(v.t_us)
    run(v, 5.0 + CHECK_S)
    assert said(v) == ["GCS Failsafe - Continuing"]
    assert ap.mode == CopterMode.REVERSE and ap.armed
    assert v.physics.contact is Contact.PIPE
    ap.gcs_seen(v.t_us)
    run(v, CHECK_S)
    assert said(v) == ["GCS Failsafe Cleared"]


def test_low_battery_under_the_pipe_in_reverse_continues(under_the_pipe: SimVehicle) -> None:
    v = under_the_pipe
    ap = v.autopilot
    ap.failsafe_settings = replace(ON, sim_voltage=10.3)
    run(v, 10.0 + CHECK_S)
    assert said(v) == ["Battery 1 is low 10.30V used 0 mAh", "Battery Failsafe - Continuing"]
    assert ap.mode == CopterMode.REVERSE and ap.armed
    assert v.physics.contact is Contact.PIPE


def test_gcs_loss_and_battery_in_inspect_continue_and_never_disarm_on_the_pipe() -> None:
    v = on_the_pipe_in_inspect()
    ap = v.autopilot
    assert ap.land_complete  # INSPECT: pressed onto the pipe, which is not grounded
    ap.gcs_seen(v.t_us)
    run(v, 5.0 + CHECK_S, frames=True)
    assert said(v) == ["GCS Failsafe - Continuing"]
    ap.failsafe_settings = replace(ON, sim_voltage=9.5)
    run(v, 10.0 + CHECK_S, frames=True)
    assert said(v) == ["Battery 1 is critical 9.50V used 0 mAh", "Battery Failsafe - Continuing"]
    assert ap.mode == CopterMode.INSPECT and ap.armed


def test_landed_in_a_stock_mode_both_failsafes_disarm() -> None:
    for kind in ("GCS", "Battery"):
        v = SimVehicle(make_config(), 0, None)
        ap = v.autopilot
        ap.failsafe_settings = replace(ON, sim_voltage=10.0 if kind == "Battery" else 12.6)
        arm_past_delay(v)
        if kind == "GCS":
            ap.gcs_seen(v.t_us)
        run(v, 10.0 + CHECK_S)
        assert ap.land_complete and not ap.armed, kind
        assert f"{kind} Failsafe - Disarming" in said(v)


def test_landed_in_reverse_a_failsafe_disarms_as_the_firmware() -> None:
    """should_disarm_on_failsafe comes before patch 0005's "Continuing": REVERSE at zero
    throttle on the pipe is landed (only INSPECT's "landed" is not grounded)."""
    for kind in ("Radio", "GCS"):
        v = SimVehicle(make_config(), 0, None)
        ap = v.autopilot
        ap.failsafe_settings = ON
        assert ap.set_mode(int(CopterMode.REVERSE), v.t_us)[1] is None
        arm_past_delay(v)
        run(v, 1.5)
        assert ap.land_complete and ap.armed
        if kind == "Radio":
            ap.set_rc_lost(True)
        else:
            ap.gcs_seen(v.t_us)
            run(v, 5.0 + CHECK_S)
        assert not ap.armed and f"{kind} Failsafe - Disarming" in said(v), kind


def test_in_the_arming_delay_a_failsafe_disarms_even_inspect_would() -> None:
    v = SimVehicle(make_config(), 0, None)
    ap = v.autopilot
    ap.failsafe_settings = replace(ON, gcs_timeout_s=0.5)
    ap.gcs_seen(v.t_us)
    ap.arm(True, v.t_us, force=True)
    run(v, 0.5 + CHECK_S)
    assert not ap.armed and "GCS Failsafe - Disarming" in said(v)


def test_airborne_in_a_stock_mode_gcs_loss_lands() -> None:
    v = hovering_in(CopterMode.GUIDED)
    ap = v.autopilot
    ap.gcs_seen(v.t_us)
    run(v, 5.0 + CHECK_S)
    assert ap.mode == CopterMode.LAND and ap.armed
    assert said(v) == ["GCS Failsafe"]


def test_airborne_in_a_pilot_flown_mode_gcs_loss_continues_unless_fs_options_says() -> None:
    v = hovering_in(CopterMode.LOITER)  # FS_OPTIONS' default: continue in pilot control
    v.autopilot.gcs_seen(v.t_us)
    run(v, 5.0 + CHECK_S)
    assert v.autopilot.mode == CopterMode.LOITER
    assert said(v) == ["GCS Failsafe - Continuing Pilot Control"]
    v = hovering_in(CopterMode.LOITER, replace(ON, options=0))
    v.autopilot.gcs_seen(v.t_us)
    run(v, 5.0 + CHECK_S)
    assert v.autopilot.mode == CopterMode.LAND and said(v) == ["GCS Failsafe"]


def test_airborne_in_a_stock_mode_low_battery_lands() -> None:
    v = hovering_in(CopterMode.LOITER)
    ap = v.autopilot
    ap.failsafe_settings = replace(ON, sim_voltage=10.3)
    run(v, 10.0 + CHECK_S)
    assert said(v) == ["Battery 1 is low 10.30V used 0 mAh", "Battery Failsafe"]
    assert ap.mode == CopterMode.LAND and ap.armed


def test_gcs_loss_while_landing_on_a_battery_failsafe_keeps_landing() -> None:
    v = hovering_in(CopterMode.LOITER, replace(ON, gcs_timeout_s=11.0))
    ap = v.autopilot
    ap.failsafe_settings = replace(ap.failsafe_settings, sim_voltage=10.3)
    ap.gcs_seen(v.t_us)
    run(v, 11.2)  # the battery's LAND after 10 s, the GCS lost after 11 s: still descending
    assert not ap.land_complete and ap.mode == CopterMode.LAND
    assert said(v) == ["Battery 1 is low 10.30V used 0 mAh", "Battery Failsafe",
                       "GCS + Battery Failsafe - Continuing Landing"]


def test_the_gcs_failsafe_is_off_on_this_frame_and_when_never_heard() -> None:
    for settings, heard in ((replace(ON, gcs_enable=0), True), (ON, False)):
        v = hovering_in(CopterMode.GUIDED, settings)
        if heard:
            v.autopilot.gcs_seen(v.t_us)
        run(v, 6.0)
        assert v.autopilot.mode == CopterMode.GUIDED and said(v) == []


def test_gcs_loss_while_disarmed_is_announced_only() -> None:
    v = SimVehicle(make_config(), 0, None)
    v.autopilot.failsafe_settings = ON
    v.autopilot.gcs_seen(v.t_us)
    run(v, 5.0 + CHECK_S)
    assert said(v) == ["GCS Failsafe"] and v.autopilot.mode == CopterMode.STABILIZE


def test_the_frame_file_sets_the_failsafes_the_vehicle_uses() -> None:
    from sitl.config import AutopilotConfig

    v = SimVehicle(make_config(), 0, None)
    params.ParamStore.boot_with_frame_file(AutopilotConfig()).apply_to(v.autopilot)
    s = v.autopilot.failsafe_settings
    assert (s.gcs_enable, s.low_action, s.critical_action) == (0, 1, 1)  # bimppi.parm
    assert (s.gcs_timeout_s, s.low_volt, s.critical_volt, s.low_timer_s, s.sim_voltage) == \
        (5.0, 10.5, 0.0, 10, pytest.approx(12.6))


# --- through the server on loopback sockets -------------------------------------------------
@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig(gcs_peers=1)
    yield r
    r.close()


def param_set(rig: Rig, name: str, value: float) -> None:
    gcs = rig.gcs[0]
    gcs.send(gcs.mav.param_set_encode(1, 1, name.encode(), value,
                                      rig.server.params.specs[name].type))
    rig.settle(5)
    assert rig.server.params.get(name) == pytest.approx(value), name


def arm(rig: Rig) -> int:
    gcs = rig.gcs[0]
    before = len(gcs.of_type("COMMAND_ACK"))
    gcs.send(gcs.mav.command_long_encode(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0,
                                         0, 0, 0, 0, 0))
    rig.settle(5)
    return int(gcs.of_type("COMMAND_ACK")[before].result)


def texts(peer: Peer) -> list[str]:
    return [m.text for m in peer.of_type("STATUSTEXT")]


def fly(rig: Rig, seconds: float, companion: Peer | None, beat: bool) -> None:
    """Step the server; `companion` streams a frame every loop, the GCS (sysid 255)
    heartbeats every 0.5 s if `beat` and reads what it gets. Waits on the sockets, never
    on a clock."""
    gcs = rig.gcs[0]
    v = rig.vehicle
    ticks = round(seconds * SECOND_US / v.tick_us)
    for k in range(ticks):
        sent = False
        if companion is not None:
            companion.send(companion.mav.set_actuator_control_target_encode(
                10_000 + v.t_us, ACTUATOR_GROUP, 1, 1, [-0.6] * 4 + [0.0] * 4))
            sent = True
        if beat and k % (SECOND_US // 2 // v.tick_us) == 0:
            gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 0))
            sent = True
        rig.server.poll(0.05 if sent else 0.0)
        rig.server.step()
        gcs.received()  # keep up, or its socket's buffer overflows and drops datagrams


def test_a_silent_ground_station_over_udp_leaves_inspect_running(rig: Rig) -> None:
    gcs = rig.gcs[0]
    assert gcs.mav.srcSystem == DEFAULT_GCS_SYSID
    port = rig.links[0].sock.getsockname()[1]
    companion = Peer(port, 1, COMPANION_COMPID)
    try:
        param_set(rig, "FS_GCS_ENABLE", 1)
        param_set(rig, "FS_GCS_TIMEOUT", 2.0)
        assert arm(rig) == MAV_RESULT_ACCEPTED
        fly(rig, 2.1, None, beat=True)  # through the arming delay, the GCS there
        fly(rig, 0.1, companion, beat=True)
        ap = rig.vehicle.autopilot
        assert ap.set_mode(int(CopterMode.INSPECT), rig.vehicle.t_us)[1] is None
        fly(rig, 1.0, companion, beat=True)
        assert not any("GCS" in t for t in texts(gcs))
        fly(rig, 2.2, companion, beat=False)  # the ground station goes quiet
        assert "GCS Failsafe - Continuing" in texts(gcs)
        assert ap.mode == CopterMode.INSPECT and ap.armed
        assert gcs.of_type("HEARTBEAT")[-1].custom_mode == CopterMode.INSPECT
        fly(rig, 0.2, companion, beat=True)
        assert texts(gcs).count("GCS Failsafe Cleared") == 1
        assert texts(gcs).count("GCS Failsafe - Continuing") == 1
    finally:
        companion.close()


def test_a_low_simulated_battery_over_udp_gives_the_battery_texts(rig: Rig) -> None:
    gcs = rig.gcs[0]
    assert arm(rig) == MAV_RESULT_ACCEPTED
    fly(rig, 2.1, None, beat=False)  # landed on the pipe, past the arming delay
    param_set(rig, "SIM_BATT_VOLTAGE", 10.2)
    gcs.send(gcs.mav.command_long_encode(1, 1, MAV_CMD_REQUEST_MESSAGE, 0, 1, 0, 0, 0, 0,
                                         0, 0))  # SYS_STATUS
    rig.settle(5)
    assert gcs.of_type("SYS_STATUS")[-1].voltage_battery == 10200
    fly(rig, 10.0 + CHECK_S, None, beat=False)
    assert "Battery 1 is low 10.20V used 0 mAh" in texts(gcs)
    assert "Battery Failsafe - Disarming" in texts(gcs)  # landed in STABILIZE
    assert not rig.vehicle.autopilot.armed
    assert arm(rig) == MAV_RESULT_FAILED
    assert "PreArm: Battery 1 low voltage failsafe" in texts(gcs)
    gcs.send(gcs.mav.command_long_encode(1, 1, MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                         ARM_DISARM_FORCE, 0, 0, 0, 0, 0))
    rig.settle(5)
    assert rig.vehicle.autopilot.armed  # forcing skips the checks


def test_only_the_ground_stations_heartbeat_override_and_manual_control_count() -> None:
    """sysid_mygcs_seen: a HEARTBEAT, an RC_CHANNELS_OVERRIDE or a MANUAL_CONTROL for this
    vehicle from sysid 255; another sysid, another target or another message does not."""
    r = Rig(gcs_peers=2)
    try:
        gcs, other = r.gcs
        assert other.mav.srcSystem != DEFAULT_GCS_SYSID
        watch = r.vehicle.autopilot.gcs_watch
        keep = [65535] * 18

        def counts(peer: Peer, msg: object) -> bool:
            before = watch.last_seen_us
            peer.send(msg)
            r.settle(5)
            return watch.last_seen_us != before

        assert watch.last_seen_us is not None  # the rig's first heartbeat from 255
        assert not counts(other, other.mav.heartbeat_encode(6, 8, 0, 0, 0))
        assert not counts(other, other.mav.rc_channels_override_encode(1, 1, *keep))
        assert not counts(gcs, gcs.mav.param_request_read_encode(1, 1, b"FS_OPTIONS", -1))
        assert not counts(gcs, gcs.mav.rc_channels_override_encode(7, 1, *keep))
        assert not counts(gcs, gcs.mav.manual_control_encode(7, 0, 0, 500, 0, 0))
        assert counts(gcs, gcs.mav.rc_channels_override_encode(1, 1, *keep))
        assert counts(gcs, gcs.mav.manual_control_encode(1, 0, 0, 500, 0, 0))
        assert counts(gcs, gcs.mav.heartbeat_encode(6, 8, 0, 0, 0))
    finally:
        r.close()


def test_the_checks_run_at_arducopters_scheduler_rates() -> None:
    """failsafe_gcs_check in three_hz_loop, the battery monitor at 10 Hz: not every tick."""
    v = SimVehicle(make_config(), 0, None)
    ap = v.autopilot
    arm_past_delay(v)
    calls = {"gcs": 0, "battery": 0}
    gcs_update, battery_check = ap.gcs_watch.update, ap.battery.check

    def counted_gcs(*a: object) -> object:
        calls["gcs"] += 1
        return gcs_update(*a)  # type: ignore[arg-type]

    def counted_battery(*a: object) -> object:
        calls["battery"] += 1
        return battery_check(*a)  # type: ignore[arg-type]

    ap.gcs_watch.update = counted_gcs  # type: ignore[method-assign]
    ap.battery.check = counted_battery  # type: ignore[method-assign]
    run(v, 3.0)
    assert calls["gcs"] in (9, 10) and calls["battery"] in (30, 31), calls
