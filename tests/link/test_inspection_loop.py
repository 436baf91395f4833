"""The inspection loop: telemetry in, frames and typed events out, with no shell around it."""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bimppi_link import config
from bimppi_link.angle import Verdict
from bimppi_link.events import (
    AngleReanchored,
    AutopilotRebooted,
    CommandMode,
    Escalated,
    Guard,
    PersistPlan,
    SampleRefused,
    SamplesValidAgain,
    Say,
    deny,
)
from bimppi_link.inspection_loop import AttitudeSample, InspectionLoop, ResumeState, Step
from bimppi_link.link import settings as companion_settings
from bimppi_link.modes import State
from bimppi_link.plans import make_plan
from bimppi_link.protocol import (
    AUTOPILOT_CONTRACT_VERSION,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_GOTO,
    MAV_CMD_PLAN_START,
    MAV_RESULT_DENIED,
    RC_VALID_MAX,
    RC_VALID_MIN,
    CopterMode,
    EchoState,
)
from bimppi_link.supervisor import Action, Fault

CFG = config.load()
SETTINGS = companion_settings.load()
INSPECT, STAB = int(CopterMode.INSPECT), int(CopterMode.STABILIZE)
EVENT_TYPES = (AngleReanchored, AutopilotRebooted, CommandMode, Escalated, PersistPlan,
               SampleRefused, SamplesValidAgain, Say)


class Vehicle:
    """Plays the autopilot to one loop: a static vehicle, 200 Hz ATTITUDE."""

    def __init__(self, loop: InspectionLoop, roll: float = 0.0, boot_ms: int = 10_000) -> None:
        self.loop, self.roll, self.boot_ms = loop, roll, boot_ms
        self.usec = 1_000_000
        self.steps: list[Step] = []
        self.modes: list[int] = []

    def sample(self, n: int = 1, stamp_usec: int | None = None) -> Step:
        for _ in range(n):
            self.boot_ms += 5
            self.usec += 5000
            step = self.loop.attitude(AttitudeSample(self.boot_ms, self.roll, 0.0,
                                                     self.usec if stamp_usec is None
                                                     else stamp_usec))
            self.steps.append(step)
            self.modes += [e.mode for e in step.events if isinstance(e, CommandMode)]
        return step

    def heartbeat(self, mode: int, armed: bool = True) -> None:
        self.loop.heartbeat(mode, armed)

    def idle_echo(self) -> None:
        self.loop.echo(0, [0.0] * 7 + [float(AUTOPILOT_CONTRACT_VERSION)], EchoState.NOT_INSPECTING)

    def hold_echo(self, push_control: float = -0.6) -> None:
        """The autopilot in HOLD, every motor at `push_control` (toward the pipe)."""
        self.loop.echo(0, [push_control] * 4 + [0.0] * 3 + [float(AUTOPILOT_CONTRACT_VERSION)],
                       EchoState.HOLD)

    def request_i(self) -> None:
        """Armed in STABILIZE, static on top: the ground station's I is accepted."""
        self.heartbeat(STAB)
        self.loop.rc_channels(1900)
        self.idle_echo()
        self.sample(120)  # static for the guard
        decision, _ = self.loop.command(MAV_CMD_DO_SET_MODE, 1, 2, 0, fresh=True)
        assert decision is not None and decision.accepted, decision

    def enter_i(self) -> None:
        self.request_i()
        self.sample(10)
        assert self.modes == [INSPECT]
        self.heartbeat(INSPECT)
        self.sample(int((CFG.inspection.collective_ramp_s + 0.2) / 0.005))
        assert self.loop.machine.state is State.I


def new_loop() -> InspectionLoop:
    return InspectionLoop.build(CFG, SETTINGS)


def test_idle_samples_make_no_frame() -> None:
    v = Vehicle(new_loop())
    v.heartbeat(STAB)
    step = v.sample(20)
    assert step.verdict is Verdict.ACCEPTED and step.frame is None and step.setpoint is None
    assert step.state is State.N


def test_entry_frames_are_named_increasingly_and_inspect_is_asked_with_the_fifth() -> None:
    v = Vehicle(new_loop())
    v.request_i()
    first = len(v.steps)
    v.sample(5, stamp_usec=42)  # the companion's clock stood still: names still increase
    frames = [s.frame for s in v.steps[first:]]
    assert all(f is not None for f in frames)
    names = [f.time_usec for f in frames if f is not None]
    assert names == sorted(set(names)) and len(names) == 5
    assert [type(e) for e in v.steps[-1].events].count(CommandMode) == 1  # with the fifth
    assert v.modes == [INSPECT]


def test_the_loop_resets_the_controller_itself_on_entry() -> None:
    v = Vehicle(new_loop())
    v.enter_i()
    step = v.sample()
    assert step.frame is not None and step.output is not None
    assert abs(step.output.torque_demand) < 0.5  # from zero torque on a level vehicle


def test_echo_mismatch_is_judged_against_the_one_frame_ring() -> None:
    v = Vehicle(new_loop())
    v.enter_i()
    for _ in range(5):  # faithful echoes: nothing
        step = v.sample()
        assert step.frame is not None
        events = v.loop.echo(step.frame.time_usec, [*step.frame.controls, 3.0, 0, 0, 3.0],
                             EchoState.ACTIVE)
        assert not any(isinstance(e, Escalated) for e in events)
    escalations = []
    for _ in range(SETTINGS.supervisor.echo_mismatches):
        step = v.sample()
        assert step.frame is not None
        wrong = [c + 0.1 for c in step.frame.controls]
        events = v.loop.echo(step.frame.time_usec, [*wrong, 3.0, 0, 0, 3.0], EchoState.ACTIVE)
        escalations += [e.escalation for e in events if isinstance(e, Escalated)]
    assert [(e.action, e.fault) for e in escalations] == [(Action.STOP, Fault.ECHO_MISMATCH)]
    assert v.loop.machine.state is State.STOPPED
    assert v.sample().frame is None  # the stream is stopped on purpose


def test_rc_outside_the_valid_range_is_no_reading() -> None:
    loop = new_loop()
    for value, known in ((RC_VALID_MIN, True), (RC_VALID_MAX, True), (RC_VALID_MIN - 1, False),
                         (RC_VALID_MAX + 1, False), (65535, False)):
        loop.rc_channels(value)
        assert (loop.tel.rc_throttle is not None) is known, value


def test_reboot_is_an_event_with_both_times() -> None:
    v = Vehicle(new_loop())
    v.sample(10)
    last = v.boot_ms
    v.boot_ms = 100
    step = v.sample()
    assert step.verdict is Verdict.REBOOT
    assert AutopilotRebooted(last, 105) in step.events


def test_invalid_samples_are_refused_and_counted_as_a_run() -> None:
    loop = new_loop()
    loop.attitude(AttitudeSample(1000, 0.0, 0.0, 1))
    steps = [loop.attitude(AttitudeSample(1005 + 5 * i, math.nan, 0.0, 2 + i)) for i in range(3)]
    runs = [e.run for s in steps for e in s.events if isinstance(e, SampleRefused)]
    assert runs == [1, 2, 3] and loop.invalid_run == 3
    step = loop.attitude(AttitudeSample(1030, 0.0, 0.0, 9))
    assert SamplesValidAgain(3) in step.events and loop.invalid_run == 0


def _resumed(saved: ResumeState, sysid: int = 7) -> Vehicle:
    loop = new_loop()
    loop.sysid = sysid
    loop.resume_from(saved)
    v = Vehicle(loop, roll=0.3, boot_ms=50_000)
    loop.rc_channels(1900)
    v.heartbeat(INSPECT)
    v.hold_echo()  # the autopilot holds while the companion is away
    return v


def test_a_restarted_loop_resumes_the_saved_plan_of_this_boot() -> None:
    plan = make_plan(0, 6, 1, 0.0, 20, math.radians(15))
    v = _resumed(ResumeState(7, 40_000, 0.3, True, plan))
    step = v.sample()
    m = v.loop.machine
    assert m.state is State.PLAN and m.plan == plan
    # The controller starts from what holds the vehicle at 0.3 rad, not from zero.
    assert step.output is not None and step.setpoint is not None
    hold = v.loop.pipeline.holding_torque(0.3, step.setpoint.push)
    assert abs(hold) > 0.3 and step.output.torque_demand == pytest.approx(hold, abs=0.15)
    assert abs(step.setpoint.ref_dot) < 0.5 * plan.rate  # accelerates into its rate
    assert v.loop.resume_state().plan == plan


@pytest.mark.parametrize("saved", [
    ResumeState(7, 60_000, 0.3, True, make_plan(0, 6, 1, 0.0, 20, 0.3)),  # a later boot
    ResumeState(8, 40_000, 0.3, True, make_plan(0, 6, 1, 0.0, 20, 0.3)),  # another vehicle
    ResumeState(7, None, 0.3, True, make_plan(0, 6, 1, 0.0, 20, 0.3)),
])
def test_a_saved_plan_from_elsewhere_is_not_resumed(saved: ResumeState) -> None:
    v = _resumed(saved)
    v.sample()
    assert v.loop.machine.state is State.RAMP_IN  # holding where the vehicle is


def test_refusals_carry_a_typed_guard() -> None:
    loop = new_loop()
    decision, events = loop.command(MAV_CMD_PLAN_START, 0, 6, 1, fresh=True)
    assert decision is not None and decision.result == MAV_RESULT_DENIED
    assert decision.guard is Guard.STATE and decision.reason.startswith("state: ")
    assert events == []
    assert deny(Guard.STATIC, "moving").reason == "static: moving"
    assert loop.command(31999, 0, 0, 0, fresh=True) == (None, [])


INPUTS = st.lists(st.one_of(
    st.tuples(st.just("sample"), st.integers(-50, 400), st.floats(-4.0, 4.0),
              st.floats(-25.0, 25.0)),
    st.tuples(st.just("nan"), st.just(0), st.just(math.nan), st.just(0.0)),
    st.tuples(st.just("heartbeat"), st.sampled_from([STAB, INSPECT, 50, 0]), st.booleans(),
              st.just(0.0)),
    st.tuples(st.just("command"), st.sampled_from([MAV_CMD_DO_SET_MODE, MAV_CMD_PLAN_START,
                                                   MAV_CMD_PLAN_ABORT, MAV_CMD_PLAN_GOTO]),
              st.sampled_from([0.0, 1.0, 2.0, 6.0, 180.0, math.nan]),
              st.sampled_from([0.0, 1.0, 2.0, 6.0, -1.0])),
    st.tuples(st.just("echo"), st.sampled_from(list(EchoState)), st.floats(-1.0, 1.0),
              st.just(0.0)),
    st.tuples(st.just("text"), st.sampled_from(["INSP: stream lost, HOLD", "INSP: resumed",
                                                "other"]), st.just(0.0), st.just(0.0)),
    st.tuples(st.just("lost"), st.just(0), st.just(0.0), st.just(0.0)),
), max_size=120)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(INPUTS)
def test_any_input_gives_typed_events_and_sane_frames(inputs: list[tuple]) -> None:  # type: ignore[type-arg]
    loop = new_loop()
    loop.rc_channels(1900)
    boot, usec, last = 10_000, 0, 0
    for kind, a, b, c in inputs:
        if kind == "sample" or kind == "nan":
            boot += a if kind == "sample" else 5
            usec += 1
            step = loop.attitude(AttitudeSample(max(boot, 0), b, c, usec))
            events = step.events
            if step.frame is not None:
                assert step.frame.time_usec > last
                last = step.frame.time_usec
                assert all(-1.0 <= x <= 1.0 for x in step.frame.controls)
        elif kind == "heartbeat":
            events = loop.heartbeat(a, b)
        elif kind == "command":
            decision, events = loop.command(a, b, b, c, fresh=True)
            assert decision is not None and (decision.accepted or decision.guard in Guard)
        elif kind == "echo":
            events = loop.echo(last, [b, b, b, b, 2.0, 0, 0, 3.0], int(a))
        elif kind == "text":
            events = loop.autopilot_text(a)
        else:
            events = loop.link_lost()
        assert all(isinstance(e, EVENT_TYPES) for e in events), events


@given(st.sampled_from(list(Guard)), st.text(max_size=80),
       st.sampled_from(["SET_MODE", "PLAN_START", "PLAN_ABORT", "PLAN_GOTO"]))
def test_a_refusal_text_names_its_guard_where_a_ground_station_can_read_it(
        guard: Guard, why: str, name: str) -> None:
    from bimppi_link.events import busy, guard_of_refusal, refusal_text

    decision = busy(why) if guard is Guard.BUSY else deny(guard, why)
    text = refusal_text(name, decision)
    assert text.startswith(f"{name} {'busy' if guard is Guard.BUSY else 'refused'}: ")
    assert guard_of_refusal(text) is guard


def test_texts_that_are_no_guard_refusal_name_no_guard() -> None:
    from bimppi_link.events import guard_of_refusal

    for text in ("SET_MODE refused: signing: unsigned command (signing is required)",
                 "SET_MODE refused: sysid: 42 is not the GCS (255)",
                 "command 31999 refused: unsupported by the companion",
                 "PLAN: full complete at 360.1 deg", "static: a word first", ""):
        assert guard_of_refusal(text) is None, text


class CallCounter:
    """Stands in for the loop's mode machine and counts the methods the loop calls on it."""

    def __init__(self, machine: object) -> None:
        self._machine = machine
        self.calls: list[str] = []

    def __getattr__(self, name: str) -> object:
        value = getattr(self._machine, name)
        if not callable(value):
            return value

        def counted(*args: object, **kwargs: object) -> object:
            self.calls.append(name)
            return value(*args, **kwargs)
        return counted


def test_one_sample_asks_the_machine_once_through_entry_and_a_plan() -> None:
    loop = new_loop()
    counter = CallCounter(loop.machine)
    v = Vehicle(loop)
    v.enter_i()  # before the counter: the guards read the real machine
    loop.machine = counter  # type: ignore[assignment]
    loop.command(MAV_CMD_PLAN_START, 0, 6.0, 1, fresh=True)
    per_sample = []
    for _ in range(200):
        counter.calls.clear()
        step = v.sample()
        assert step.frame is not None
        per_sample.append(list(counter.calls))
    assert all(calls == ["sample"] for calls in per_sample), per_sample[:3]


def test_a_frame_that_is_not_sent_does_not_count_for_entry() -> None:
    from bimppi_link.pipeline import FAULT_OUTPUT

    v = Vehicle(new_loop())
    v.request_i()
    pipeline = v.loop.pipeline
    real_step = pipeline.step
    calls = [0]

    def faulting_third(*args: object, **kwargs: object) -> object:
        calls[0] += 1
        return FAULT_OUTPUT if calls[0] == 3 else real_step(*args, **kwargs)  # type: ignore[arg-type]
    pipeline.step = faulting_third  # type: ignore[method-assign]
    first = len(v.steps)
    v.sample(6)
    steps = v.steps[first:]
    assert [s.frame is not None for s in steps] == [True, True, False, True, True, True]
    asked = [any(isinstance(e, CommandMode) for e in s.events) for s in steps]
    assert asked == [False] * 5 + [True]  # with the fifth frame sent, the sixth sample


def test_a_frame_puts_every_value_in_its_protocol_slot() -> None:
    from bimppi_link.inspection_loop import Frame
    from bimppi_link.protocol import (
        CONTROL_SLOT_PHI,
        CONTROL_SLOT_PHI_REF,
        CONTROL_SLOT_RESERVED,
        CONTROL_SLOT_TORQUE,
    )

    wire = Frame(7, (0.1, -0.2, 0.3, -0.4), 1.5, 1.25, -0.75).wire_controls()
    assert len(wire) == 8 and wire[:4] == [0.1, -0.2, 0.3, -0.4]
    assert (wire[CONTROL_SLOT_PHI_REF], wire[CONTROL_SLOT_PHI], wire[CONTROL_SLOT_TORQUE],
            wire[CONTROL_SLOT_RESERVED]) == (1.5, 1.25, -0.75, 0.0)
