"""Conformance of an autopilot to the BiMPPI MAVLink contract, through a MAVLink URL only.

Each test states the contract sentence it checks. Time facts use the autopilot's clock.
"""

from __future__ import annotations

import itertools
import math
import random
import statistics

import pytest
from contract_client import Autopilot, ContractTimeoutError, armed

from bimppi_link.protocol import (
    ACTUATOR_GROUP,
    AUTOPILOT_COMPID,
    AUTOPILOT_CONTRACT_VERSION,
    ECHO_SLOT_CONTRACT,
    ECHO_SLOT_DROPS,
    ECHO_SLOT_LAST_REJECTION,
    ENTRY_FRAMES,
    INSP_PUSH_DEFAULT,
    INSP_TMO_MS_DEFAULT,
    MAV_AUTOPILOT_ARDUPILOTMEGA,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_TYPE_QUADROTOR,
    MSG_ATTITUDE,
    MSG_RC_CHANNELS,
    MSG_SERVO_OUTPUT_RAW,
    PWM_NEUTRAL,
    TEXT_STREAM_LOST,
    TEXT_STREAM_RESUMED,
    CopterMode,
    EchoState,
    FrameRejection,
    hold_pwm,
    pwm_from_control,
)

REFUSED = (MAV_RESULT_DENIED, MAV_RESULT_FAILED)
PUSH = [-0.2, -0.2, -0.2, -0.2]  # a gentle push toward the pipe
# HOLD's mean output vs its held collective: the attitude controller trims around it, and the
# firmware's thrust curve maps the collective back to PWM within a few us
HOLD_COLLECTIVE_TOLERANCE_US = 25


def servos(m) -> tuple[int, int, int, int]:
    return (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw)


def enter_inspect(ap: Autopilot, controls=PUSH) -> None:
    ack, _ = ap.command_streaming(176, [1, CopterMode.INSPECT], controls)
    assert ack.result == MAV_RESULT_ACCEPTED
    ap.wait_heartbeat(lambda m: m.custom_mode == CopterMode.INSPECT, "INSPECT heartbeat",
                      stream=controls)


# --- identity and heartbeat ---------------------------------------------------------------
def test_identity_is_an_ardupilot_quadrotor_on_mavlink2(ap: Autopilot) -> None:
    hb = ap.wait_heartbeat(lambda m: True, "HEARTBEAT")
    assert hb.get_srcComponent() == AUTOPILOT_COMPID
    assert hb.type == MAV_TYPE_QUADROTOR
    assert hb.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 framing


def test_heartbeat_is_sent_at_1_hz(ap: Autopilot) -> None:
    seen = ap.pump(sim_s=3.5)
    times = [t for t, m in seen.of("HEARTBEAT")]
    assert len(times) >= 3
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert all(800 <= g <= 1200 for g in gaps), gaps


def test_attitude_roll_is_wrapped_and_time_follows_the_autopilot_clock(ap: Autopilot) -> None:
    seen = ap.pump(sim_s=0.5)
    att = [m for _, m in seen.of("ATTITUDE")]
    assert len(att) >= 10
    assert all(-math.pi <= m.roll <= math.pi for m in att)
    boot = [m.time_boot_ms for m in att]
    assert boot == sorted(boot)


# --- modes and acknowledgements -----------------------------------------------------------
def test_mode_changes_are_acked_and_announced_at_once(ap: Autopilot) -> None:
    for mode in (CopterMode.REVERSE, CopterMode.ALT_HOLD, CopterMode.STABILIZE):
        ack = ap.set_mode(mode)
        assert ack.result == MAV_RESULT_ACCEPTED
        t0 = ap.ap_ms
        ap.wait_heartbeat(lambda m, mode=mode: m.custom_mode == mode, f"heartbeat {mode}")
        assert ap.ap_ms - t0 < 300  # at once, not at the next 1 Hz beat


def test_set_mode_message_is_acked(ap: Autopilot) -> None:
    ap.conn.mav.set_mode_send(ap.sysid, 1, CopterMode.REVERSE)
    seen = ap.pump(lambda m, s: m.get_type() == "COMMAND_ACK", what="ACK to SET_MODE")
    assert seen.messages[-1][1].result == MAV_RESULT_ACCEPTED
    ap.wait_heartbeat(lambda m: m.custom_mode == CopterMode.REVERSE, "REVERSE heartbeat")


def test_inspect_is_refused_without_a_stream_with_a_reason(ap: Autopilot) -> None:
    ack = ap.set_mode(CopterMode.INSPECT)
    assert ack.result in REFUSED
    seen = ap.pump(lambda m, s: m.get_type() == "STATUSTEXT", sim_s=2.0,
                   what="STATUSTEXT with the reason")
    assert seen.texts()
    ap.wait_heartbeat(lambda m: m.custom_mode == CopterMode.STABILIZE, "still STABILIZE")


def test_inspect_is_refused_with_too_few_frames(ap: Autopilot) -> None:
    for _ in range(ENTRY_FRAMES - 1):
        ap.frame(PUSH)
    assert ap.set_mode(CopterMode.INSPECT).result in REFUSED


def test_inspect_is_accepted_with_the_stream_and_re_request_is_a_no_op(ap: Autopilot) -> None:
    ap.arm()
    enter_inspect(ap)
    ack, seen = ap.command_streaming(176, [1, CopterMode.INSPECT], PUSH)
    assert ack.result == MAV_RESULT_ACCEPTED
    seen = ap.pump(sim_s=0.3, stream=PUSH)
    echoes = [m for _, m in seen.of("ACTUATOR_CONTROL_TARGET")]
    assert echoes and echoes[-1].group_mlx == EchoState.ACTIVE
    assert all(m.custom_mode == CopterMode.INSPECT for _, m in seen.of("HEARTBEAT"))


def test_pilot_or_companion_can_leave_inspect(ap: Autopilot) -> None:
    ap.arm()
    enter_inspect(ap)
    assert ap.set_mode(CopterMode.STABILIZE).result == MAV_RESULT_ACCEPTED
    seen = ap.pump(sim_s=0.3)
    assert seen.of("ACTUATOR_CONTROL_TARGET")[-1][1].group_mlx == EchoState.NOT_INSPECTING


# --- stream validation --------------------------------------------------------------------
BAD_FRAMES = {
    "target_system": dict(target=("S+1", AUTOPILOT_COMPID), why=FrameRejection.TARGET),
    "target_component": dict(target=("S", 2), why=FrameRejection.TARGET),
    "group": dict(group=ACTUATOR_GROUP + 1, why=FrameRejection.GROUP),
    "not_finite": dict(controls=[-0.2, math.nan, -0.2, -0.2], why=FrameRejection.NOT_FINITE),
    "not_finite_logged_slot": dict(controls=[-0.2, -0.2, -0.2, -0.2, math.inf],
                                   why=FrameRejection.NOT_FINITE),
    "out_of_range": dict(controls=[-0.2, -0.2, 1.5, -0.2], why=FrameRejection.OUT_OF_RANGE),
    "time_not_increasing": dict(time="same", why=FrameRejection.TIME_NOT_INCREASING),
    # v3: only the configured companion (S, 191) drives the motors
    "source": dict(source_component=42, why=FrameRejection.SOURCE),
}


def send_bad(ap: Autopilot, kind: str, last_time: int) -> int:
    spec = BAD_FRAMES[kind]
    controls = spec.get("controls", [0.9, -0.9, 0.9, -0.9])  # distinctive if ever applied
    target = spec.get("target")
    if target is not None:
        target = (ap.sysid + 1 if target[0] == "S+1" else ap.sysid, target[1])
    time_usec = last_time if spec.get("time") == "same" else None
    return ap.frame(controls, target=target, group=spec.get("group", ACTUATOR_GROUP),
                    time_usec=time_usec, source_component=spec.get("source_component"))


@pytest.mark.parametrize("kind", sorted(BAD_FRAMES))
def test_invalid_frames_do_not_count_for_entry(ap: Autopilot, kind: str) -> None:
    last = ap.frame(PUSH)  # one valid frame (the time reference)
    for _ in range(10):
        send_bad(ap, kind, last)
    assert ap.set_mode(CopterMode.INSPECT).result in REFUSED


@pytest.mark.parametrize("kind", sorted(BAD_FRAMES))
def test_invalid_frames_are_dropped_in_inspect_and_reported(ap: Autopilot, kind: str) -> None:
    ap.arm()
    enter_inspect(ap)
    bad_times = set()
    last = None
    seen_all = []

    def until(m, seen) -> bool:
        nonlocal last
        if m.get_type() == "ATTITUDE":
            if len(bad_times) < 5:
                bad_times.add(send_bad(ap, kind, last or ap._frame_time))
            last = ap.frame(PUSH)
        return any("drop" in t.lower() for t in seen.texts()) and len(bad_times) >= 5

    seen = ap.pump(until, what="a STATUSTEXT about dropped frames")
    seen_all.extend(seen.messages)
    seen = ap.pump(sim_s=0.3, stream=PUSH)
    seen_all.extend(seen.messages)
    pushed = tuple(pwm_from_control(c) for c in PUSH)
    echoes = []
    for _, m in seen_all:
        if m.get_type() == "SERVO_OUTPUT_RAW":
            assert servos(m) in (pushed, (hold_pwm(1000),) * 4), servos(m)
        if m.get_type() == "ACTUATOR_CONTROL_TARGET":
            echoes.append(m)
            if kind != "time_not_increasing":
                assert m.time_usec not in bad_times
    # The echo counts the drops since boot and names the reason of the last one.
    last = echoes[-1]
    assert last.controls[ECHO_SLOT_DROPS] >= len(bad_times)
    assert last.controls[ECHO_SLOT_LAST_REJECTION] == BAD_FRAMES[kind]["why"]


def test_drop_reports_are_at_most_once_a_second(ap: Autopilot) -> None:
    seen = ap.pump(sim_s=2.5, stream=[0.0, 0.0, 0.0, 5.0])  # every frame out of range
    times = [t for t, m in seen.of("STATUSTEXT") if "drop" in m.text.lower()]
    assert times
    assert all(b - a >= 990 for a, b in itertools.pairwise(times)), times


# --- INSPECT output, HOLD and resume ------------------------------------------------------
def test_inspect_writes_round_1500_plus_500_c(ap: Autopilot) -> None:
    # Two frames that press the vehicle onto the pipe with no roll, pitch or yaw torque to
    # speak of, so the test leaves a physical vehicle where it was (an uneven frame rolled
    # the one on ArduPilot's JSON backend off the pipe, and every later arming check failed).
    # The first tells rounding from truncation (x.45 -> x, x.55 -> x+1), the second is the
    # end of the range.
    ap.arm()
    for controls, expected in (([-0.4999, -0.5009, -0.4991, -0.5011], (1250, 1250, 1250, 1249)),
                               ([-1.0] * 4, (1000,) * 4)):
        assert tuple(pwm_from_control(c) for c in controls) == expected
        enter_inspect(ap, controls)
        seen = ap.pump(lambda m, s, e=expected: m.get_type() == "SERVO_OUTPUT_RAW"
                       and servos(m) == e, stream=controls, what=f"SERVO_OUTPUT_RAW {expected}")
        assert seen


def test_echo_reports_the_applied_frame(ap: Autopilot) -> None:
    seen = ap.pump(sim_s=0.3)
    assert all(m.group_mlx == EchoState.NOT_INSPECTING
               for _, m in seen.of("ACTUATOR_CONTROL_TARGET"))
    ap.arm()
    controls = [-0.25, -0.3, -0.35, -0.4]
    enter_inspect(ap, controls)
    sent: list[int] = []

    def until(m, s) -> bool:
        if m.get_type() == "ATTITUDE":
            sent.append(ap.frame(controls))
        return m.get_type() == "ACTUATOR_CONTROL_TARGET" and m.group_mlx == EchoState.ACTIVE \
            and m.time_usec in sent

    seen = ap.pump(until, what="an echo of an applied frame")
    echo = seen.messages[-1][1]
    assert list(echo.controls[:4]) == pytest.approx(controls, abs=1e-6)
    assert 0 <= echo.controls[4] < INSP_TMO_MS_DEFAULT  # age of the last frame, ms


def test_hold_within_the_timeout_then_resume_after_five_fresh_frames(ap: Autopilot) -> None:
    ap.arm()
    ap.rc_throttle(1600)
    enter_inspect(ap)
    ap.pump(sim_s=0.2, stream=PUSH)
    # stop the stream: HOLD after INSP_TMO_MS (v3: the attitude held with the last push)
    seen = ap.pump(lambda m, s: m.get_type() == "ACTUATOR_CONTROL_TARGET"
                   and m.group_mlx == EchoState.HOLD, sim_s=2.0, what="echo in HOLD")
    age = seen.messages[-1][1].controls[4]
    assert INSP_TMO_MS_DEFAULT <= age <= INSP_TMO_MS_DEFAULT + 60, age
    if TEXT_STREAM_LOST not in seen.texts():
        ap.pump(lambda m, s: TEXT_STREAM_LOST in s.texts(), sim_s=2.0, what=TEXT_STREAM_LOST)
    # v3: every motor pushes toward the pipe around the held collective (the last frame's,
    # at least INSP_PUSH), whatever the stick says; the echo says which contract this is
    push = pwm_from_control(-max(-sum(PUSH) / len(PUSH), INSP_PUSH_DEFAULT))
    # (ArduCopter keeps every output at 1500 through its 2 s arming delay, then spools up
    # over MOT_SPOOL_TIME: wait for HOLD's collective, then watch it)
    ap.pump(lambda m, s: m.get_type() == "SERVO_OUTPUT_RAW"
            and abs(sum(servos(m)) / 4 - push) <= HOLD_COLLECTIVE_TOLERANCE_US, sim_s=5.0,
            what="HOLD pushing at its collective")
    seen = ap.pump(sim_s=0.5)
    outs = [servos(m) for _, m in seen.of("SERVO_OUTPUT_RAW")]
    assert outs and all(all(p < PWM_NEUTRAL for p in o) for o in outs), outs
    assert all(abs(sum(o) / 4 - push) <= HOLD_COLLECTIVE_TOLERANCE_US for o in outs), (push, outs)
    holds = [m for _, m in seen.of("ACTUATOR_CONTROL_TARGET") if m.group_mlx == EchoState.HOLD]
    assert holds and all(m.controls[ECHO_SLOT_CONTRACT] == AUTOPILOT_CONTRACT_VERSION
                         for m in holds)
    # four frames are not enough
    for _ in range(4):
        ap.frame(PUSH)
    seen = ap.pump(lambda m, s: m.get_type() == "ACTUATOR_CONTROL_TARGET", what="echo")
    assert seen.messages[-1][1].group_mlx == EchoState.HOLD
    # streaming again resumes, without re-requesting INSPECT
    frames_before = ap.frames_sent
    seen = ap.pump(lambda m, s: TEXT_STREAM_RESUMED in s.texts(), stream=PUSH,
                   what=TEXT_STREAM_RESUMED)
    assert ap.frames_sent - frames_before >= 1
    ap.pump(lambda m, s: m.get_type() == "ACTUATOR_CONTROL_TARGET"
            and m.group_mlx == EchoState.ACTIVE, stream=PUSH, what="echo ACTIVE")
    ap.rc_throttle(0)


def test_hold_ends_on_mode_change(ap: Autopilot) -> None:
    ap.arm()
    enter_inspect(ap)
    ap.pump(lambda m, s: m.get_type() == "ACTUATOR_CONTROL_TARGET"
            and m.group_mlx == EchoState.HOLD, sim_s=2.0, what="HOLD")
    assert ap.set_mode(CopterMode.STABILIZE).result == MAV_RESULT_ACCEPTED
    ap.pump(lambda m, s: m.get_type() == "ACTUATOR_CONTROL_TARGET"
            and m.group_mlx == EchoState.NOT_INSPECTING, what="echo not inspecting")


# --- PWM ranges per mode ------------------------------------------------------------------
def test_disarmed_outputs_are_1500(ap: Autopilot) -> None:
    for mode in (CopterMode.STABILIZE, CopterMode.REVERSE):
        ap.set_mode(mode)
        ap.rc_throttle(1400)
        seen = ap.pump(sim_s=0.5)
        outs = [servos(m) for _, m in seen.of("SERVO_OUTPUT_RAW")]
        assert outs and all(o == (PWM_NEUTRAL,) * 4 for o in outs)
    ap.rc_throttle(0)


@pytest.mark.parametrize(("mode", "lo", "hi"), [(CopterMode.STABILIZE, 1500, 2000),
                                                (CopterMode.REVERSE, 1000, 1500)])
def test_flight_mode_outputs_stay_in_their_range(ap: Autopilot, mode, lo, hi) -> None:
    ap.set_mode(mode)
    # Upright on the pipe, a real ArduCopter's arming checks refuse REVERSE ("Leaning": its
    # lean is measured from inverted); the outputs' range is what this test is about.
    assert ap.arm(force=mode == CopterMode.REVERSE).result == MAV_RESULT_ACCEPTED
    ap.rc_throttle(1300)  # below hover: the vehicle stays where it is
    seen = ap.pump(sim_s=1.5)
    outs = [servos(m) for _, m in seen.of("SERVO_OUTPUT_RAW")]
    assert len(outs) > 10
    assert all(lo <= p <= hi for o in outs for p in o), outs
    assert any(p != PWM_NEUTRAL for o in outs for p in o)  # the motors do run
    ap.rc_throttle(1000)
    ap.arm(False, force=True)
    ap.rc_throttle(0)


# --- message intervals --------------------------------------------------------------------
@pytest.mark.parametrize("hz", [50.0, 100.0])
def test_attitude_interval_is_honoured(ap: Autopilot, hz: float) -> None:
    assert ap.interval(MSG_ATTITUDE, hz).result == MAV_RESULT_ACCEPTED
    ap.pump(sim_s=0.2)
    seen = ap.pump(sim_s=1.0)
    boot = [m.time_boot_ms for _, m in seen.of("ATTITUDE")]
    gaps = [b - a for a, b in itertools.pairwise(boot)]
    assert statistics.median(gaps) == pytest.approx(1000 / hz, abs=1.5)


def test_servo_interval_sets_the_echo_rate_and_rc_can_be_turned_off(ap: Autopilot) -> None:
    assert ap.interval(MSG_SERVO_OUTPUT_RAW, 25.0).result == MAV_RESULT_ACCEPTED
    assert ap.interval(MSG_RC_CHANNELS, -1).result == MAV_RESULT_ACCEPTED
    ap.pump(sim_s=0.2)
    seen = ap.pump(sim_s=1.0)
    t = [m.time_usec for _, m in seen.of("SERVO_OUTPUT_RAW")]
    gaps = [(b - a) / 1000 for a, b in itertools.pairwise(t)]
    assert statistics.median(gaps) == pytest.approx(40.0, abs=1.5)
    n_echo = len(seen.of("ACTUATOR_CONTROL_TARGET"))
    assert abs(n_echo - len(t)) <= 2
    assert not seen.of("RC_CHANNELS")
    ap.interval(MSG_RC_CHANNELS, 0)


# --- robustness ---------------------------------------------------------------------------
def test_garbage_does_not_stop_the_autopilot(ap: Autopilot) -> None:
    rng = random.Random(1)
    sock_write = ap.conn.write
    for _ in range(200):
        sock_write(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
    sock_write(b"\xfd\x09\x00\x00\x00\x01\xbe\x8b\x00\x00")  # truncated MAVLink 2 frame
    for _ in range(20):
        ap.frame([math.nan] * 8, target=(ap.sysid, AUTOPILOT_COMPID))
    # A real autopilot reads a UDP link as a byte stream into a small buffer, so a command
    # right behind 30 kB of garbage may be lost in it: resend, as a GCS would.
    def is_ack(m, s) -> bool:
        return m.get_type() == "COMMAND_ACK" and m.command == 400

    for attempt in range(5):
        ap.conn.mav.command_long_send(ap.sysid, 1, 400, 0, math.nan, 0, 0, 0, 0, 0, 0)
        try:
            ap.pump(is_ack, sim_s=1.0, what="an ACK to the NaN command")
            break
        except ContractTimeoutError:  # lost in the buffer; a dead link fails after the 5th
            if attempt == 4:
                raise
    ack = ap.set_mode(CopterMode.REVERSE)
    assert ack.result == MAV_RESULT_ACCEPTED
    hb = ap.wait_heartbeat(lambda m: m.custom_mode == CopterMode.REVERSE, "still alive")
    assert not armed(hb)
