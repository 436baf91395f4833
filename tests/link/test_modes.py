"""The mode manager: every guarded transition, every refusal, and properties."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bimppi_link.events import StartTorque
from bimppi_link.modes import ModeManager, Params, State
from bimppi_link.protocol import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    CopterMode,
    EchoState,
    Regime,
)
from bimppi_link.supervisor import Action, Escalation, Fault

from .conftest import RC_LOW, Driver, deg, telemetry

INSPECT, REVERSE, STAB = int(CopterMode.INSPECT), int(CopterMode.REVERSE), \
    int(CopterMode.STABILIZE)


def snapshot(m: ModeManager) -> tuple[object, ...]:
    return (m.state, m.plan, m.plan_completed, m.target, m.ramp.start, m.ramp.end, m.ramp.t0,
            m.reference.start, m.reference.end, m.reference.t0, len(m.events))


def test_entry_from_n_streams_first_then_asks_then_ramps(params: Params) -> None:
    d = Driver(params)
    d.settle(0.6)
    assert d.m.request_regime(2, d.tel).accepted
    assert d.m.state is State.ENTER and d.m.streaming and d.m.push(d.tel.t) == 0.0
    d.step(4)
    assert d.modes_sent == []  # fewer than 5 frames: not asked yet
    d.step(1)
    assert d.modes_sent == [INSPECT]
    d.autopilot_follows()
    assert d.m.state is State.RAMP_IN and d.resets == [StartTorque.ZERO]
    t0 = d.tel.t
    d.step(int(params.ramp_s / 2 / d.dt))
    assert 0.3 * params.contact_push_n < d.m.push(d.tel.t) < 0.7 * params.contact_push_n
    d.settle(params.ramp_s)
    assert d.m.state is State.I and d.m.push(d.tel.t) == pytest.approx(params.contact_push_n)
    assert d.tel.t - t0 >= params.ramp_s


def test_inspect_is_asked_for_only_after_the_arming_delay(params: Params) -> None:
    # Just armed: ArduCopter keeps the outputs at 1500 for 2 s, INSPECT's too. The node
    # streams at once (entry rule) but asks for INSPECT only once the motors run.
    from bimppi_link.protocol import ARMING_DELAY_S

    d = Driver(params)
    d.settle(0.6)
    d.tel.armed_since = d.tel.t
    assert d.m.request_regime(2, d.tel).accepted
    d.step(int((ARMING_DELAY_S - 0.1) / d.dt))
    assert d.m.streaming and d.modes_sent == []
    d.step(int(0.5 / d.dt))
    assert d.modes_sent == [INSPECT]
    assert d.m.state is State.ENTER  # waiting for the autopilot, not timed out


def test_push_ramp_has_no_jump(params: Params) -> None:
    d = Driver(params)
    d.settle(0.6)
    d.m.request_regime(2, d.tel)
    pushes = []
    for _ in range(600):
        d.step()
        d.autopilot_follows()
        pushes.append(d.m.push(d.tel.t))
    step = max(abs(b - a) for a, b in itertools.pairwise(pushes))
    assert step <= params.contact_push_n * d.dt / params.ramp_s * 1.01


def test_full_operation_and_exit_to_n(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    assert d.m.request_plan(0, 20.0, 1, d.tel).accepted
    assert d.m.state is State.PLAN
    # The vehicle follows the reference perfectly.
    while d.m.state is State.PLAN:
        d.tel.phi, d.tel.phi_dot = d.m.reference.at(d.tel.t)
        d.step()
    assert d.m.plan_completed and any("complete" in t for t in d.texts)
    d.tel.phi_dot = 0.0
    d.settle(0.6)
    assert d.m.request_regime(0, d.tel).accepted
    assert d.m.state is State.RAMP_OUT
    d.settle(params.ramp_s + 0.1)
    assert d.m.state is State.EXIT and d.modes_sent == [params.normal_mode]
    assert d.m.push(d.tel.t) == 0.0
    d.autopilot_follows()
    assert d.m.state is State.N and not d.m.streaming


def test_top_bottom_leaves_in_r_with_the_rc_collective(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    assert d.m.request_plan(1, 20.0, 1, d.tel).accepted
    while d.m.state is State.PLAN:
        d.tel.phi, d.tel.phi_dot = d.m.reference.at(d.tel.t)
        d.step()
    d.tel.phi_dot = 0.0
    d.settle(0.6)
    assert d.m.request_regime(1, d.tel).accepted
    d.settle(params.ramp_s + 0.1)
    assert d.modes_sent == [REVERSE]
    # Hand-over at the RC collective, never above the contact push.
    assert d.m.push(d.tel.t) == pytest.approx(min(params.stick_push(d.tel.rc_throttle),
                                                  params.contact_push_n))
    d.autopilot_follows()
    assert d.m.state is State.R and d.m.regime is Regime.R


def test_entry_from_r_at_the_bottom(params: Params) -> None:
    d = Driver(params, telemetry(mode=REVERSE, phi=math.pi))
    assert d.m.state is State.R
    d.enter_i()
    assert d.m.state is State.I
    assert d.m.request_plan(2, 6.0, 1, d.tel).accepted
    assert d.m.plan is not None and d.m.plan.end == pytest.approx(2 * math.pi)


# --- every refusal ------------------------------------------------------------------------
def _refusal(params: Params, guard: str, result: int = MAV_RESULT_DENIED, **kw: object
             ) -> None:
    d = Driver(params, telemetry(**kw))
    d.settle(0.6)
    before = snapshot(d.m)
    decision = d.m.request_regime(2, d.tel)
    assert decision.result == result
    assert decision.guard == guard, decision.reason
    assert snapshot(d.m) == before  # nothing changed


@pytest.mark.parametrize(("guard", "kw"), [
    ("armed", {"armed": False}),
    ("fresh", {"fresh": False}),
    ("fresh", {"phi": math.nan}),
    ("contact", {"phi": deg(40)}),
    ("contact", {"phi": math.pi}),
    ("autopilot", {"mode": None}),
])
def test_entry_refusals(params: Params, guard: str, kw: dict[str, object]) -> None:
    _refusal(params, guard, **kw)


def test_entry_refused_when_not_static(params: Params) -> None:
    d = Driver(params)
    d.tel.phi_dot = deg(10)
    d.settle(1.0)
    before = snapshot(d.m)
    dec = d.m.request_regime(2, d.tel)
    assert dec.guard == "static" and "roll rate" in dec.reason and snapshot(d.m) == before
    d.tel.phi_dot = 0.0
    d.step(5)  # static, but not for long enough
    dec = d.m.request_regime(2, d.tel)
    assert dec.guard == "static" and "need" in dec.reason


def test_entry_from_r_needs_collective(params: Params) -> None:
    d = Driver(params, telemetry(mode=REVERSE, phi=math.pi, rc_throttle=RC_LOW))
    d.settle(0.6)
    dec = d.m.request_regime(2, d.tel)
    assert dec.guard == "collective" and "m g" in dec.reason
    d.tel.rc_throttle = None
    assert d.m.request_regime(2, d.tel).guard == "collective"


def test_push_guard(params: Params) -> None:
    from dataclasses import replace
    weak = replace(params, contact_push_n=params.weight_n * 0.9)
    d = Driver(weak)
    d.settle(0.6)
    assert d.m.request_regime(2, d.tel).guard == "push"
    too_much = replace(params, contact_push_n=params.max_push_n * 1.1)
    d = Driver(too_much)
    d.settle(0.6)
    assert d.m.request_regime(2, d.tel).guard == "push"


def test_bad_mode_values(params: Params) -> None:
    d = Driver(params)
    for bad in (3, -1, 1.5, math.nan, math.inf):
        dec = d.m.request_regime(bad, d.tel)
        assert dec.result == MAV_RESULT_DENIED and dec.guard == "mode"


def test_route_n_to_r_denied(params: Params) -> None:
    d = Driver(params)
    d.settle(0.6)
    dec = d.m.request_regime(1, d.tel)
    assert dec.guard == "route"
    assert d.m.request_regime(0, d.tel).result == MAV_RESULT_ACCEPTED  # already N: no-op
    assert d.m.state is State.N


def test_busy_during_transitions(params: Params) -> None:
    d = Driver(params)
    d.settle(0.6)
    d.m.request_regime(2, d.tel)
    for req in (lambda: d.m.request_regime(0, d.tel), lambda: d.m.request_regime(2, d.tel),
                lambda: d.m.request_plan(0, 6, 1, d.tel)):
        dec = req()
        assert dec.result == MAV_RESULT_TEMPORARILY_REJECTED and dec.guard == "busy"
    d.step(5)
    d.autopilot_follows()
    assert d.m.state is State.RAMP_IN
    assert d.m.request_plan(0, 6, 1, d.tel).result == MAV_RESULT_TEMPORARILY_REJECTED


def test_plan_refusals(params: Params) -> None:
    d = Driver(params)
    assert d.m.request_plan(0, 6, 1, d.tel).guard == "state"
    assert d.m.request_abort(d.tel).guard == "plan"
    d.enter_i()
    before = snapshot(d.m)
    for args, guard in [((9, 6, 1), "kind"), ((0, 0, 1), "rate"), ((0, 99, 1), "rate"),
                        ((0, 6, 0), "direction"), ((2, 6, 1), "start")]:
        dec = d.m.request_plan(*args, d.tel)
        assert dec.guard == guard, dec.reason
        assert snapshot(d.m) == before
    d.tel.rc_throttle = RC_LOW
    assert d.m.request_plan(0, 6, 1, d.tel).guard == "collective"
    d.tel.rc_throttle = 1900.0
    d.tel.fresh = False
    assert d.m.request_plan(0, 6, 1, d.tel).guard == "fresh"
    d.tel.fresh = True
    d.tel.phi_dot = deg(10)
    d.step()
    assert d.m.request_plan(0, 6, 1, d.tel).guard == "static"
    d.tel.phi_dot = 0.0
    d.settle(0.6)
    assert snapshot(d.m)[:3] == before[:3]
    assert d.m.request_plan(0, 6, 1, d.tel).accepted
    dec = d.m.request_plan(0, 6, 1, d.tel)
    assert dec.result == MAV_RESULT_TEMPORARILY_REJECTED
    dec = d.m.request_regime(0, d.tel)
    assert dec.guard == "plan"


def test_leave_refusals(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    dec = d.m.request_regime(1, d.tel)  # R needs the bottom
    assert dec.guard == "end"
    d.tel.phi = deg(20)
    assert d.m.request_regime(0, d.tel).guard == "end"
    d.tel.phi = 0.0
    d.tel.phi_dot = deg(10)
    d.step()
    assert d.m.request_regime(0, d.tel).guard == "static"
    d.tel.phi_dot = 0.0
    d.tel.fresh = False
    assert d.m.request_regime(0, d.tel).guard == "fresh"


def test_leave_to_r_needs_collective(params: Params) -> None:
    d = Driver(params, telemetry(mode=REVERSE, phi=math.pi))
    d.enter_i()
    d.tel.rc_throttle = RC_LOW
    assert d.m.request_regime(1, d.tel).guard == "collective"


def test_abort_holds_the_current_angle(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    d.m.request_plan(0, 10, 1, d.tel)
    d.settle(1.0)
    d.tel.phi = 0.15
    assert d.m.request_abort(d.tel).accepted
    d.drain()
    assert d.m.state is State.I
    assert d.m.reference.at(d.tel.t + 5) == (0.15, 0.0)
    assert d.plans[-1] is None


def test_autopilot_refuses_inspect_then_accepts(params: Params) -> None:
    # On a lossy link the entry rule can fail once: keep streaming and asking.
    d = Driver(params)
    d.settle(0.6)
    d.m.request_regime(2, d.tel)
    d.step(5)
    d.m.mode_refused(INSPECT, "INSPECT refused: 3/5 frames", d.tel)
    d.drain()
    assert d.m.state is State.ENTER and d.m.streaming
    assert any("refused INSPECT" in t and "asking again" in t for t in d.texts)
    d.modes_sent.clear()
    d.settle(params.mode_retry_s + 0.1)
    assert d.modes_sent == [INSPECT]  # asked again
    d.autopilot_follows()
    assert d.m.state is State.RAMP_IN


def test_autopilot_keeps_refusing_inspect(params: Params) -> None:
    d = Driver(params)
    d.settle(0.6)
    d.m.request_regime(2, d.tel)
    d.step(5)
    for _ in range(int(params.mode_timeout_s / params.mode_retry_s) + 2):
        d.m.mode_refused(INSPECT, "INSPECT refused: 3/5 frames", d.tel)
        d.settle(params.mode_retry_s)
    assert d.m.state is State.N and not d.m.streaming
    assert any("did not enter INSPECT" in t and "3/5 frames" in t for t in d.texts)


def test_entry_times_out(params: Params) -> None:
    d = Driver(params)
    d.settle(0.6)
    d.m.request_regime(2, d.tel)
    d.settle(params.mode_timeout_s + 0.5)
    assert d.m.state is State.N
    assert len(d.modes_sent) >= 2  # retried before giving up


def test_exit_refused_stays_in_i(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    d.m.request_regime(0, d.tel)
    d.settle(params.ramp_s + 0.1)
    assert d.m.state is State.EXIT
    d.m.mode_refused(params.normal_mode, "no", d.tel)
    d.settle(params.ramp_s + 0.1)
    assert d.m.state is State.I and d.m.push(d.tel.t) == pytest.approx(params.contact_push_n)


def test_pilot_leaves_inspect(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    d.m.request_plan(0, 6, 1, d.tel)
    d.heartbeat(STAB)
    assert d.m.state is State.N and not d.m.streaming
    assert d.plans[-1] is None
    assert any("left INSPECT" in t for t in d.texts)


def test_disarm_stops_streaming(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    d.heartbeat(armed=False)
    assert not d.m.streaming


def test_resume_after_hold_is_bumpless(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    d.m.request_plan(0, 6, 1, d.tel)
    d.settle(2.0)
    end = d.m.plan.end  # type: ignore[union-attr]
    # Stream gap longer than the autopilot's timeout: it has been in HOLD.
    d.tel.t += 0.5
    d.tel.phi = 0.4
    d.step()
    # from the torque that holds the vehicle where HOLD left it, not the pre-HOLD torque
    assert d.resets[-1] == StartTorque.HOLD_ANGLE
    assert d.m.state is State.PLAN
    assert d.m.reference.at(d.tel.t)[0] == pytest.approx(0.4, abs=0.01)  # from where it is
    assert d.m.reference.end == end
    # HOLD (contract v3) pushed with the last frame's push, not with the stick: the ramp
    # starts there (before, it started from the RC collective, 32.8 N against 13.3 N).
    assert d.m.push(d.tel.t) == pytest.approx(params.contact_push_n)
    assert params.stick_push(d.tel.rc_throttle) > 2 * params.contact_push_n


def test_resume_starts_from_the_push_the_hold_echo_reports(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    d.m.request_plan(0, 6, 1, d.tel)
    d.settle(1.0)
    hold_outputs = (-0.8,) * 4  # the autopilot holds harder than our last frame (INSP_PUSH)
    d.tel.echo_state, d.tel.hold_outputs = EchoState.HOLD, hold_outputs
    d.m.autopilot_hold(True, d.tel)
    d.step(stream=False)
    d.m.autopilot_hold(False, d.tel)
    d.drain()
    start = d.m.push(d.tel.t)
    assert start == pytest.approx(params.outputs_push(hold_outputs))
    assert start > params.contact_push_n
    d.settle(params.ramp_s + 0.1)
    assert d.m.push(d.tel.t) == pytest.approx(params.contact_push_n)


def test_adopt_after_node_restart(params: Params) -> None:
    from bimppi_link.plans import make_plan
    d = Driver(params, telemetry(mode=INSPECT, phi=1.0))
    plan = make_plan(0, 6, 1, 0.0, 20, params.landing_tolerance)
    d.m.adopt(plan)
    d.step()
    assert d.m.state is State.PLAN and d.resets == [StartTorque.HOLD_ANGLE]
    assert d.m.reference.at(d.tel.t)[0] == pytest.approx(1.0, abs=0.01)
    d2 = Driver(params, telemetry(mode=INSPECT, phi=1.0))  # no saved plan: hold
    d2.step()
    assert d2.m.state is State.RAMP_IN and d2.m.reference.at(d2.tel.t + 9)[0] == 1.0


def _stopped_mid_pipe(params: Params, phi_deg: float) -> Driver:
    d = Driver(params)
    d.enter_i()
    assert d.m.request_plan(0, 6, 1, d.tel).accepted
    d.settle(1.0)
    d.tel.phi = deg(phi_deg)
    d.m.supervise(Escalation(Action.STOP, Fault.DIVERGING, "test"), d.tel)
    d.drain()
    return d


def test_the_way_home_after_an_abort_at_the_side(params: Params) -> None:
    # The finding: stopped at 101-115 deg, every command was refused.
    d = Driver(params)
    d.enter_i()
    d.tel.phi = deg(110.0)
    assert d.m.request_abort(d.tel).accepted
    d.settle(1.0)
    assert not d.m.request_plan(0, 6, 1, d.tel).accepted  # the paper's plans still refuse
    dec = d.m.request_goto(0.0, 6.0, 0, d.tel)  # home to the top, the shorter way
    assert dec.accepted, dec.reason
    assert d.m.state is State.PLAN and d.m.plan is not None
    assert d.m.plan.end == pytest.approx(0.0) and d.m.plan.direction == -1
    for _ in range(int(25 / d.dt)):
        d.tel.phi = d.m.reference.at(d.tel.t)[0]  # a vehicle that tracks perfectly
        d.step()
    assert d.m.state is State.I and d.m.plan_completed
    assert any("goto" in t and "complete" in t for t in d.texts)
    # Now at the top, the way out is open.
    assert d.m.request_regime(0, d.tel).accepted


@pytest.mark.parametrize(("target", "direction", "end"), [
    (180.0, 0, 180.0), (180.0, 1, 180.0), (180.0, -1, -180.0), (0.0, 1, 360.0),
    (-90.0, 0, 270.0), (270.0, -1, -90.0), (-80.0, 0, -80.0)])
def test_goto_end_angles(params: Params, target: float, direction: int, end: float) -> None:
    d = Driver(params)
    d.enter_i()
    d.tel.phi = deg(100.0)
    d.settle(1.0)
    assert d.m.request_goto(target, 6.0, direction, d.tel).accepted
    assert d.m.plan is not None and d.m.plan.end == pytest.approx(deg(end))


def test_goto_refusals_change_nothing(params: Params) -> None:
    d = Driver(params)
    assert d.m.request_goto(0.0, 6.0, 0, d.tel).guard == "state"  # not in I
    d.enter_i()
    before = snapshot(d.m)
    for args, guard in [((400.0, 6.0, 0), "target"), ((math.nan, 6.0, 0), "target"),
                        ((0.0, 0.0, 0), "rate"), ((0.0, 1e-45, 0), "rate"),
                        ((0.0, 50.0, 0), "rate"), ((0.0, 6.0, 2), "direction")]:
        dec = d.m.request_goto(*args, d.tel)
        assert dec.guard == guard, (args, dec.reason)
        assert snapshot(d.m)[:-1] == before[:-1]
    d.tel.rc_throttle = RC_LOW
    assert d.m.request_goto(0.0, 6.0, 0, d.tel).guard == "collective"


def test_stop_latches_until_the_operator_brings_it_home(params: Params) -> None:
    d = _stopped_mid_pipe(params, 100.0)
    assert d.m.state is State.STOPPED and not d.m.streaming
    assert d.m.regime is Regime.I  # the autopilot is still in INSPECT (HOLD)
    assert any(t.startswith("SAFE: stream stopped") for t in d.texts)
    assert d.plans[-1] is None
    d.settle(1.0)
    assert d.m.state is State.STOPPED  # no sample restarts the stream by itself
    assert d.m.request_regime(0, d.tel).guard == "stopped"
    assert d.m.request_plan(0, 6, 1, d.tel).guard == "stopped"
    dec = d.m.request_goto(180.0, 6.0, 0, d.tel)
    assert dec.accepted, dec.reason
    d.drain()
    assert d.m.streaming and d.m.state is State.PLAN
    assert d.resets[-1] == StartTorque.HOLD_ANGLE  # restarts from what holds it there
    # The push resumes from the HOLD collective, never below what holds the vehicle on.
    assert d.m.push(d.tel.t) >= d.m.weight_holding_push(d.tel.phi)


def test_pilot_takes_over_from_stopped(params: Params) -> None:
    d = _stopped_mid_pipe(params, 60.0)
    d.heartbeat(STAB)
    assert d.m.state is State.N


def test_pause_freezes_the_plan_and_continues(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    assert d.m.request_plan(0, 6, 1, d.tel).accepted
    d.settle(2.0)
    end = d.m.plan.end  # type: ignore[union-attr]
    d.tel.phi = d.m.reference.at(d.tel.t)[0]
    d.m.supervise(Escalation(Action.PAUSE, Fault.SAMPLES_MISSED, "test"), d.tel)
    held = d.tel.phi
    d.settle(10.0)  # long past the plan's own duration
    assert d.m.state is State.PLAN and d.m.paused
    assert d.m.reference.at(d.tel.t) == (held, 0.0)
    d.m.supervise(Escalation(Action.NONE, Fault.RECOVERED, "test"), d.tel)
    assert not d.m.paused and d.m.reference.end == end
    assert d.m.reference.at(d.tel.t)[0] == pytest.approx(held)  # from where it is


def test_abort_escalation_ends_the_plan(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    assert d.m.request_plan(0, 6, 1, d.tel).accepted
    d.m.supervise(Escalation(Action.ABORT, Fault.TRACKING, "test"), d.tel)
    d.drain()
    assert d.m.state is State.I and d.plans[-1] is None
    assert any("aborted by the supervisor" in t for t in d.texts)


def test_restart_never_pushes_below_the_weight(params: Params) -> None:
    # The finding: restarted at 181 deg before RC_CHANNELS arrived, the first frames pushed
    # 0, 0.29, 0.51 ... N and the vehicle left the pipe. HOLD's push is in its echo now.
    d = Driver(params, telemetry(mode=INSPECT, phi=deg(181.0), rc_throttle=RC_LOW,
                                 echo_state=None))
    d.m.adopt(None)
    d.step(5)
    assert d.m.state is State.N and not d.m.streaming  # waits: HOLD's push is unknown
    assert any("waiting for its echo" in t for t in d.texts)
    # an echo of outputs that hold nothing (a stick at the bottom, were it v2) ...
    d.tel.echo_state, d.tel.hold_outputs = EchoState.HOLD, (-0.05,) * 4
    d.step()
    assert d.m.streaming
    # ... still the push starts at the weight at the bottom, and only rises.
    assert d.m.push(d.tel.t) >= params.weight_n * 0.99
    pushes = []
    for _ in range(int(params.ramp_s / d.dt) + 5):
        d.step()
        pushes.append(d.m.push(d.tel.t))
    assert min(pushes) >= params.weight_n * 0.99
    assert pushes[-1] == pytest.approx(params.contact_push_n)


def test_adopted_plan_accelerates_into_its_rate(params: Params) -> None:
    from bimppi_link.plans import make_plan
    d = Driver(params, telemetry(mode=INSPECT, phi=1.0))
    d.m.adopt(make_plan(0, 6, 1, 0.0, 20, params.landing_tolerance))
    d.step()
    _, rate = d.m.reference.at(d.tel.t + 0.01)
    assert abs(rate) < math.radians(6.0) * 0.5  # not a step to the full rate


# --- properties ---------------------------------------------------------------------------
ACTIONS = st.lists(st.one_of(
    st.tuples(st.just("regime"), st.sampled_from([0, 1, 2, 3, -1, 1.5, math.nan])),
    st.tuples(st.just("plan"), st.tuples(st.sampled_from([0, 1, 2, 5]),
                                         st.sampled_from([0.0, 6.0, 20.0, 50.0]),
                                         st.sampled_from([1, -1, 0]))),
    st.tuples(st.just("abort"), st.none()),
    st.tuples(st.just("goto"), st.tuples(st.sampled_from([0.0, 180.0, 90.0, 400.0]),
                                         st.sampled_from([0.0, 6.0, 20.0]),
                                         st.sampled_from([1, -1, 0, 3]))),
    st.tuples(st.just("supervise"), st.sampled_from(list(Action))),
    st.tuples(st.just("rc"), st.sampled_from([None, 1000.0, 1900.0])),
    st.tuples(st.just("hb"), st.sampled_from([STAB, REVERSE, INSPECT, 9])),
    st.tuples(st.just("arm"), st.booleans()),
    st.tuples(st.just("steps"), st.integers(1, 300)),
    st.tuples(st.just("phi"), st.floats(-7, 14, allow_nan=False)),
    st.tuples(st.just("rate"), st.sampled_from([0.0, 0.01, 0.3])),
    st.tuples(st.just("gap"), st.floats(0.0, 2.0)),
    st.tuples(st.just("follow"), st.none()),
    st.tuples(st.just("refuse"), st.none()),
), max_size=40)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(actions=ACTIONS)
def test_machine_invariants(params: Params, actions: list[tuple[str, object]]) -> None:
    d = Driver(params)
    for action, arg in actions:
        state_before = snapshot(d.m)
        if action == "regime":
            dec = d.m.request_regime(arg, d.tel)  # type: ignore[arg-type]
        elif action == "plan":
            dec = d.m.request_plan(*arg, d.tel)  # type: ignore[misc]
        elif action == "abort":
            dec = d.m.request_abort(d.tel)
        elif action == "goto":
            dec = d.m.request_goto(*arg, d.tel)  # type: ignore[misc]
        else:
            dec = None
            if action == "hb":
                d.heartbeat(arg)  # type: ignore[arg-type]
            elif action == "arm":
                d.heartbeat(armed=bool(arg))
            elif action == "steps":
                d.step(arg)  # type: ignore[arg-type]
            elif action == "phi":
                d.tel.phi = arg  # type: ignore[assignment]
            elif action == "rate":
                d.tel.phi_dot = arg  # type: ignore[assignment]
            elif action == "gap":
                d.tel.t += arg  # type: ignore[operator]
            elif action == "follow":
                d.autopilot_follows()
            elif action == "supervise":
                d.m.supervise(Escalation(arg, Fault.TRACKING, "test"), d.tel)  # type: ignore[arg-type]
            elif action == "rc":
                d.tel.rc_throttle = arg  # type: ignore[assignment]
            elif action == "refuse" and d.modes_sent:
                d.m.mode_refused(d.modes_sent[-1], "test", d.tel)
                d.modes_sent.clear()
        if dec is not None:
            assert dec.result in (MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED,
                                  MAV_RESULT_TEMPORARILY_REJECTED)
            if not dec.accepted:
                assert dec.reason and ":" in dec.reason  # names its guard
                assert snapshot(d.m)[:-1] == state_before[:-1]  # refused: nothing changed
        d.drain()
        m = d.m
        push = m.push(d.tel.t)
        # The push is never negative and never beyond the motors (it exceeds the contact
        # push only while ramping down from a higher HOLD collective, bumplessly).
        assert 0.0 <= push <= params.max_push_n + 1e-9
        if m.state in (State.I, State.PLAN) and m.ramp.done(d.tel.t):
            assert push == pytest.approx(params.contact_push_n)
        # Streaming exactly in the I-side states; the reported regime matches.
        assert m.streaming == (m.state not in (State.N, State.R, State.STOPPED))
        assert (m.regime is Regime.I) == (m.state not in (State.N, State.R))
        # A plan runs only while the autopilot was last seen in INSPECT and armed.
        if m.state is State.PLAN:
            assert d.tel.mode == INSPECT and d.tel.armed
        ref, ref_dot = m.reference.at(d.tel.t)
        assert math.isfinite(ref) and math.isfinite(ref_dot)
        assert abs(ref_dot) <= math.radians(params.max_rate_deg_s) + 1e-9


@pytest.mark.parametrize("peer", [None, 0, 2, 4])
def test_i_is_refused_with_an_autopilot_of_another_contract(params: Params, peer: int | None
                                                            ) -> None:
    # v3: the companion relies on the autopilot's HOLD keeping the angle; a v1/v2 autopilot
    # (echo controls[7] = 0) or one not heard yet is refused with the reason
    d = Driver(params, telemetry(peer_contract=peer))
    d.settle()
    decision = d.m.request_regime(2, d.tel)
    # not heard yet is a passing refusal (the echo comes), another version a lasting one
    assert not decision.accepted, decision
    assert decision.guard == ("echo" if peer is None else "contract"), decision
    assert ("unknown" if peer is None else f"v{peer}") in decision.reason
    assert d.m.regime.name == "N"


def test_the_transition_table_hears_the_autopilot_in_every_state() -> None:
    from bimppi_link.modes import SUPERVISED_STATES, TRANSITIONS, Input

    heard = {state for state, what in TRANSITIONS if what is Input.HEARTBEAT}
    assert heard == set(State)
    stopped_by_supervisor = {state for state, what in TRANSITIONS if what is Input.STOP}
    assert stopped_by_supervisor == SUPERVISED_STATES


def test_a_pair_outside_the_table_changes_nothing(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    before = snapshot(d.m)
    for action in (Action.ABORT, Action.PAUSE, Action.NONE):  # nothing to pause in I
        d.m.supervise(Escalation(action, Fault.TRACKING, "test"), d.tel)
    assert snapshot(d.m) == before


def test_a_hold_reported_by_the_autopilot_is_resumed_from_bumplessly(params: Params) -> None:
    d = Driver(params)
    d.enter_i()
    d.m.request_plan(0, 6, 1, d.tel)
    d.settle(1.0)
    end = d.m.plan.end  # type: ignore[union-attr]
    d.m.autopilot_hold(True, d.tel)  # "INSP: stream lost, HOLD" (or the echo's HOLD)
    d.tel.phi = 0.3  # gravity rolled it meanwhile
    d.step(stream=False)
    d.resets.clear()
    d.m.autopilot_hold(False, d.tel)  # "INSP: resumed"
    d.drain()
    assert d.resets == [StartTorque.HOLD_ANGLE] and d.m.state is State.PLAN
    assert d.m.reference.at(d.tel.t)[0] == pytest.approx(0.3) and d.m.reference.end == end
    assert d.m.push(d.tel.t) == pytest.approx(params.contact_push_n)  # the last frame's push
    d.m.autopilot_hold(False, d.tel)  # a second "resumed": nothing more to do
    d.drain()
    assert d.resets == [StartTorque.HOLD_ANGLE]


def test_a_hold_that_began_before_contact_is_not_resumed_from(params: Params) -> None:
    d = Driver(params)
    d.settle(0.6)
    assert d.m.request_regime(2, d.tel).accepted  # ENTER: our frames do not press yet
    d.m.autopilot_hold(True, d.tel)
    d.m.autopilot_hold(False, d.tel)
    d.drain()
    assert d.resets == [] and d.m.state is State.ENTER
