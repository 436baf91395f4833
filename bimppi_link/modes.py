"""The companion's N/R/I mode manager: a pure state machine with named guards.

No I/O and no clock: every input arrives as an argument (autopilot time in seconds from
ATTITUDE.time_boot_ms, the latest attitude, the autopilot's mode, the RC throttle), and every
output is either the `Setpoint` `sample` returns (reference, its rate, push) or a typed
event in `events` (events.py) that the inspection loop drains: command the autopilot's mode,
send a STATUSTEXT, reset the controller (the loop does that itself), persist the plan. What
the autopilot and the supervisor can do goes through one (state, input) -> handler table,
`TRANSITIONS`; docs/companion.md has the tables.

States:

    N        idle; the autopilot flies a stock mode                (HEARTBEAT custom_mode 0)
    R        idle; the autopilot is in REVERSE                     (1)
    ENTER    streaming at the hand-over push, waiting for INSPECT  (2)
    RAMP_IN  autopilot in INSPECT; push ramps hand-over -> contact (2)
    I        in contact, reference holding                         (2)
    PLAN     in contact, reference ramping (an inspection plan)    (2)
    JOB      in contact, flying a job (job_runner.py)              (2)
    RAMP_OUT push ramps contact -> hand-over                       (2)
    EXIT     hand-over push, waiting for the autopilot's N or R    (2)
    STOPPED  stream stopped on purpose (supervisor): autopilot HOLDs (2)

A running plan may be paused by the supervisor (`paused`): the reference holds the angle
and the plan continues from there once the supervisor says the loop is healthy again. A
job (docs/jobs.md) is loaded in any state, started from I like a plan (the same guards),
and flown in JOB by its JobRunner, which the operator and the supervisor pause, resume and
abort; a paused job keeps JOB (the reference holds), a finished or aborted one returns to I.

The hand-over push is what the autopilot applies on either side of INSPECT: 0 in N (landed
on the pipe top, gravity holds the vehicle on), the RC collective in R (it holds the vehicle
against the pipe bottom). So the motor reversal happens inside INSPECT, under our ramp,
without a jump.

A refused request changes nothing and names the guard that failed.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from .envelope import EnvelopeModel, plan_feasible
from .events import (
    ACCEPTED,
    CommandMode,
    Decision,
    Guard,
    MachineEvent,
    PersistJob,
    PersistPlan,
    ResetController,
    Say,
    StartTorque,
    busy,
    deny,
)
from .fast_enum import IdentityEnum
from .job_plan import JobRefusedError, resume
from .job_runner import JobRunner
from .plans import (
    BOTTOM,
    TOP,
    Plan,
    PlanRefusedError,
    Reference,
    distance_to,
    make_goto,
    make_plan,
    position_name,
)
from .plant import wrap_pi
from .protocol import (
    ARMING_DELAY_S,
    AUTOPILOT_CONTRACT_VERSION,
    ENTRY_FRAMES,
    ENTRY_WINDOW_MS,
    MAV_SEVERITY_ERROR,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_NOTICE,
    MAV_SEVERITY_WARNING,
    PLAN_NAMES,
    CopterMode,
    JobControl,
    JobState,
    Regime,
    hold_pwm,
    pwm_from_control,
    regime_of_mode,
)
from .supervisor import Action, Escalation


class State(IdentityEnum):
    N = "N"
    R = "R"
    ENTER = "ENTER"
    RAMP_IN = "I-RAMP"
    I = "I"  # noqa: E741
    PLAN = "I-PLAN"
    JOB = "I-JOB"
    RAMP_OUT = "I-UNRAMP"
    EXIT = "EXIT"
    STOPPED = "I-STOPPED"


STREAMING_STATES = frozenset({State.ENTER, State.RAMP_IN, State.I, State.PLAN, State.JOB,
                              State.RAMP_OUT, State.EXIT})
# The vehicle is pressed on the pipe by our frames: what the supervisor watches.
SUPERVISED_STATES = frozenset({State.RAMP_IN, State.I, State.PLAN, State.JOB,
                               State.RAMP_OUT})
# In contact, holding or moving on a reference of ours: the push is the ramp's.
CONTACT_STATES = frozenset({State.RAMP_IN, State.RAMP_OUT, State.I, State.PLAN, State.JOB})
BUSY_STATES = frozenset({State.ENTER, State.RAMP_IN, State.RAMP_OUT, State.EXIT})
REGIME_OF_STATE = {State.N: Regime.N, State.R: Regime.R}


@dataclass(frozen=True)
class Params:
    """Everything the guards and ramps need, in SI units (angles in rad)."""

    weight_n: float  # m g
    contact_push_n: float  # the node's push in I: contact_margin m g
    max_push_n: float  # the largest push the motors can give
    max_rate_deg_s: float
    plan_accel: float  # rad/s^2: plans reach and shed their rate this fast
    ramp_s: float  # collective ramp through the motor reversal
    landing_tolerance: float  # rad: how close to top/bottom counts as landed on the pipe
    end_tolerance: float  # rad: how close to the end angle counts as arrived
    static_rate: float  # rad/s: |roll rate| below this counts as static ...
    static_time_s: float  # ... for at least this long
    mode_retry_s: float  # resend DO_SET_MODE to the autopilot this often
    mode_timeout_s: float  # give up waiting for the autopilot's mode after this
    settle_timeout_s: float  # after the reference reached the end, wait this for the vehicle
    hold_gap_s: float  # the autopilot's INSP_TMO: a gap this long means it went to HOLD
    normal_mode: int  # stock mode to hand back to when leaving I toward N
    stick_push: Callable[[float], float]  # RC3 us -> push (N) of the stick's collective
    # the autopilot's outputs (controls, one per motor) -> their push toward the pipe (N)
    outputs_push: Callable[[Sequence[float]], float]
    # The vehicle's envelope (envelope.py): every plan is checked against it before it
    # starts. None: no check (tests of the machine alone).
    envelope: EnvelopeModel | None = None


@dataclass(slots=True)
class Telemetry:
    """The shell's view of the autopilot, updated in place (no per-sample allocation)."""

    t: float = 0.0  # s, autopilot time of the latest attitude sample
    phi: float = math.nan  # rad, unwrapped
    phi_dot: float = math.nan  # rad/s
    fresh: bool = False  # the latest sample is recent and finite
    armed: bool = False
    armed_since: float | None = None  # s, autopilot time the node saw it armed (None: not)
    mode: int | None = None  # autopilot HEARTBEAT custom_mode, None until heard
    rc_throttle: float | None = None  # RC3 us, None until RC_CHANNELS heard
    # the outputs (controls) of the autopilot's latest HOLD echo; None when not in HOLD
    hold_outputs: Sequence[float] | None = None
    echo_state: int | None = None  # ACTUATOR_CONTROL_TARGET echo group_mlx
    peer_contract: int | None = None  # the autopilot's contract version (echo), None: unheard
    # s, autopilot time of the sample whose frame the loop last sent (None: none yet): the
    # fate of the previous sample's frame arrives with the next sample, never as a call back
    last_frame_t: float | None = None


@dataclass(frozen=True, slots=True)
class Adoption:
    """The autopilot was found in INSPECT (the companion restarted): resume at the next
    sample, continuing `plan`, or the machine's job (`job`: it was running; the machine
    holds it restored, paused, with its stops done), or holding where the vehicle is."""

    plan: Plan | None
    job: bool = False


class Setpoint(NamedTuple):
    """What the pipeline needs from the machine for one sample."""

    ref: float  # rad, the reference angle
    ref_dot: float  # rad/s
    push: float  # N toward the pipe


class SampleDecision(NamedTuple):
    """The machine's whole answer to one sample: what to track, and the mode command the
    contract's entry rule wants issued once this sample's frame is out (None: nothing)."""

    setpoint: Setpoint
    on_sent: CommandMode | None


class Ramp:
    """A linear push ramp in autopilot time."""

    __slots__ = ("duration", "end", "start", "t0")

    def __init__(self, start: float, end: float, t0: float, duration: float) -> None:
        self.start, self.end, self.t0, self.duration = start, end, t0, duration

    def value(self, t: float) -> float:
        if self.duration <= 0.0:
            return self.end
        s = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        return self.start + (self.end - self.start) * s

    def done(self, t: float) -> bool:
        return t - self.t0 >= self.duration


def _deg(rad: float) -> float:
    return math.degrees(rad)


def wrap_deg(rad: float) -> float:
    """deg in (-180, 180]: a position on the pipe, whatever the turn count."""
    return math.degrees(wrap_pi(rad)) if math.isfinite(rad) else math.nan


ARMING_DELAY_MARGIN_S = 0.2  # on top of the autopilot's arming delay before asking for I


class Input(IdentityEnum):
    """What can happen to the machine, besides the ground station's requests."""

    SAMPLE = "sample"  # a valid attitude sample (after the common bookkeeping)
    HEARTBEAT = "heartbeat"  # the autopilot's mode or armed flag
    HOLD_BEGAN = "hold began"  # the autopilot reported HOLD (STATUSTEXT or echo) ...
    HOLD_ENDED = "hold ended"  # ... and its end, after a HOLD that began in contact
    MODE_REFUSED = "mode refused"  # the autopilot refused our DO_SET_MODE
    LINK_LOST = "link lost"  # no message from the autopilot for the link timeout
    STOP = "stop"  # the supervisor's escalations (supervisor.Action)
    ABORT = "abort"
    PAUSE = "pause"
    RECOVERED = "recovered"


_INPUT_OF_ACTION = {Action.STOP: Input.STOP, Action.ABORT: Input.ABORT,
                    Action.PAUSE: Input.PAUSE, Action.NONE: Input.RECOVERED}


class ModeManager:
    """The state machine. Call `sample` once per valid attitude sample, `autopilot` on every
    autopilot HEARTBEAT, the `request_*` methods for GCS commands; drain `events` (typed,
    bimppi_link/events.py: CommandMode, Say, PersistPlan, ResetController).
    """

    def __init__(self, params: Params) -> None:
        self.p = params
        self.state = State.N
        self.events: list[MachineEvent] = []
        self.reference = Reference.hold(0.0)
        self.plan: Plan | None = None  # the running (or last) plan
        self.job: JobRunner | None = None  # the loaded, running, paused or last job
        self.plan_completed = False
        self.ramp = Ramp(0.0, 0.0, 0.0, 0.0)
        self.target = Regime.N  # where EXIT/RAMP_OUT is heading; where ENTER came from
        self._mode_sent_t: float | None = None
        self._mode_first_t = 0.0
        self._motors_start_t = 0.0  # autopilot time from which the motors run (ENTER)
        self._frames: deque[float] = deque(maxlen=ENTRY_FRAMES)
        self._static_since: float | None = None
        self._last_t: float | None = None
        self._last_frame_t: float | None = None
        # (t, entry command decided): the last streamed sample, until the next sample says
        # whether its frame went out
        self._unconfirmed: tuple[float, bool] | None = None
        self._adopt: Adoption | None = None  # a resume waiting for the next sample
        self._settle_t: float | None = None
        self._autopilot_holding = False
        self.paused = False  # the running plan is frozen by the supervisor
        self.stop_reason = ""  # why the stream was stopped (STOPPED)
        self._waiting_echo_said = False
        self._entry_refusal = ""  # the autopilot's last reason for refusing INSPECT
        self._escalation: Escalation | None = None  # the one being applied (supervise)
        self._refused: tuple[int, str] = (0, "")  # (mode, why): the autopilot's last refusal

    # --- what the loop reads every sample ---------------------------------------------------
    @property
    def streaming(self) -> bool:
        return self.state in STREAMING_STATES

    @property
    def regime(self) -> Regime:
        """The node's HEARTBEAT custom_mode."""
        return REGIME_OF_STATE.get(self.state, Regime.I)

    def _plan_reference(self, plan: Plan, phi: float, t: float) -> Reference:
        """The one way a plan's reference is built: from where the vehicle is, toward the
        plan's end, accelerating into its rate (a start, a continue, a resume, an adopt)."""
        return Reference(phi, plan.end, plan.rate, t, self.p.plan_accel)

    def weight_holding_push(self, phi: float) -> float:
        """N: the least push toward the pipe that keeps the vehicle on it at `phi` against
        gravity alone (0 on the upper half, m g at the bottom)."""
        return self.p.weight_n * max(0.0, -math.cos(phi)) if math.isfinite(phi) \
            else self.p.weight_n

    def _resume_push(self, tel: Telemetry, cap: float, last_push: float | None) -> float:
        """Where a resumed push ramp starts: the push the autopilot's HOLD applies, so the
        resume is bumpless. Its HOLD echo says it exactly; without one, the contract's rule
        (v3): the last frame's push (`last_push`, None after a companion restart: the
        contact push). Never below what holds the vehicle where it is, never above `cap`."""
        if tel.hold_outputs is not None:
            hold = self.p.outputs_push(tel.hold_outputs)
        else:
            hold = self.p.contact_push_n if last_push is None else last_push
        return min(max(hold, self.weight_holding_push(tel.phi)), cap)

    def push(self, t: float) -> float:
        if self.state in CONTACT_STATES:
            return self.ramp.value(t)
        if self.state in (State.ENTER, State.EXIT):
            return self.ramp.end
        return 0.0

    def _entry_due(self, t: float) -> bool:
        """Contract entry rule: ask for INSPECT right after the ENTRY_FRAMES-th frame that
        fits the window (with a margin for the link's jitter), if the frame for `t` goes."""
        if self.state is not State.ENTER or self._mode_sent_t is not None \
                or t < self._motors_start_t:
            return False
        frames = [*self._frames, t][-ENTRY_FRAMES:]
        return len(frames) >= ENTRY_FRAMES \
            and t - frames[0] < ENTRY_WINDOW_MS / 1000.0 * 0.8

    def _confirm_frame(self, tel: Telemetry) -> None:
        """Book the previous streamed sample's frame, if the loop says it went out."""
        unconfirmed, self._unconfirmed = self._unconfirmed, None
        if unconfirmed is None or tel.last_frame_t != unconfirmed[0]:
            return
        t, entry_asked = unconfirmed
        self._frames.append(t)
        self._last_frame_t = t
        if entry_asked:
            self._mode_sent_t = t

    # --- guards -----------------------------------------------------------------------------
    def _handover_push(self, regime: Regime, tel: Telemetry) -> float:
        if regime is Regime.R and tel.rc_throttle is not None:
            return min(self.p.stick_push(tel.rc_throttle), self.p.contact_push_n)
        return 0.0

    def _static_for(self, tel: Telemetry) -> float:
        return 0.0 if self._static_since is None else max(tel.t - self._static_since, 0.0)

    def _guard_fresh(self, tel: Telemetry) -> Decision | None:
        if not tel.fresh or not (math.isfinite(tel.phi) and math.isfinite(tel.phi_dot)):
            return deny(Guard.FRESH, "no fresh attitude from the autopilot")
        return None

    def _guard_armed(self, tel: Telemetry) -> Decision | None:
        return None if tel.armed else deny(Guard.ARMED, "vehicle is disarmed")

    def _guard_static(self, tel: Telemetry) -> Decision | None:
        if abs(tel.phi_dot) > self.p.static_rate:
            return deny(Guard.STATIC, f"roll rate {_deg(tel.phi_dot):.1f} deg/s above "
                                   f"{_deg(self.p.static_rate):.1f} deg/s")
        held = self._static_for(tel)
        if held < self.p.static_time_s:
            return deny(Guard.STATIC, f"static for {held:.2f} s, need "
                                   f"{self.p.static_time_s:.2f} s")
        return None

    def _guard_at(self, position: float, tolerance: float, guard: Guard,
                  tel: Telemetry) -> Decision | None:
        off = distance_to(position, tel.phi)
        if off > tolerance:
            return deny(guard, f"roll {_deg(wrap_pi(tel.phi)):.1f} deg is "
                                f"{_deg(off):.1f} deg from the {position_name(position)} "
                                f"(tolerance {_deg(tolerance):.1f})")
        return None

    def _guard_collective(self, tel: Telemetry) -> Decision | None:
        if tel.rc_throttle is None:
            return deny(Guard.COLLECTIVE, "no RC_CHANNELS from the autopilot yet")
        push = self.p.stick_push(tel.rc_throttle)
        if not push >= self.p.weight_n:
            return deny(Guard.COLLECTIVE, f"RC collective pushes {push:.1f} N < m g "
                                       f"{self.p.weight_n:.1f} N: a stream loss would drop "
                                       "the vehicle (raise the throttle)")
        return None

    def _guard_push(self) -> Decision | None:
        p = self.p
        if not p.weight_n < p.contact_push_n <= p.max_push_n:
            return deny(Guard.PUSH, f"contact push {p.contact_push_n:.1f} N must exceed m g "
                                 f"{p.weight_n:.1f} N and fit the motors ({p.max_push_n:.1f} N)")
        return None

    def _guard_autopilot(self, want: Regime, tel: Telemetry) -> Decision | None:
        if tel.mode is None:
            return deny(Guard.AUTOPILOT, "no HEARTBEAT from the autopilot yet")
        have = regime_of_mode(tel.mode)
        if have is not want:
            return deny(Guard.AUTOPILOT, f"autopilot is in {have.name} (mode {tel.mode}), "
                                      f"node is in {want.name}")
        return None

    def _guard_contract(self, tel: Telemetry) -> Decision | None:
        # The companion relies on the v3 HOLD (the angle is held); a v1/v2 autopilot's HOLD
        # lets the vehicle roll, so I is refused with it rather than flown.
        if tel.peer_contract is None:
            return deny(Guard.ECHO, "no ACTUATOR_CONTROL_TARGET echo from the autopilot yet "
                                     "(its contract version is unknown)")
        if tel.peer_contract != AUTOPILOT_CONTRACT_VERSION:
            return deny(Guard.CONTRACT, f"autopilot implements contract v{tel.peer_contract}, "
                                     f"this companion needs v{AUTOPILOT_CONTRACT_VERSION} "
                                     "(HOLD that holds the angle): update the firmware patch")
        return None

    def _guard_plan_start(self, tel: Telemetry) -> Decision | None:
        """What every plan (and goto) needs to start, after its own argument checks."""
        return self._first(self._guard_fresh(tel), self._guard_armed(tel),
                           self._guard_static(tel), self._guard_collective(tel))

    def _guard_envelope(self, plan: Plan, tel: Telemetry) -> Decision | None:
        """The plan's rate profile from here, at the push it flies with (the contact push
        of I), within what the motors give at every angle (envelope.py)."""
        if self.p.envelope is None:
            return None
        f = plan_feasible(self.p.envelope, tel.phi, plan.end, plan.rate, self.p.plan_accel,
                          self.p.contact_push_n)
        return None if f.ok else deny(Guard.ENVELOPE, f.reason)

    @staticmethod
    def _first(*checks: Decision | None) -> Decision | None:
        for check in checks:
            if check is not None:
                return check
        return None

    # --- requests (GCS commands) ------------------------------------------------------------
    def request_regime(self, target: int | float, tel: Telemetry) -> Decision:
        """MAV_CMD_DO_SET_MODE param2 on the GCS link: 0 N, 1 R, 2 I."""
        if not (isinstance(target, int | float) and math.isfinite(target)) \
                or int(target) != target or int(target) not in {r.value for r in Regime}:
            return deny(Guard.MODE, f"mode {target!r} unknown (0 N, 1 R, 2 I)")
        want = Regime(int(target))
        if self.state in BUSY_STATES:
            return busy(f"transition in progress ({self.state.value})")
        if self.state is State.STOPPED:
            return deny(Guard.STOPPED, f"stream stopped ({self.stop_reason}); bring the vehicle "
                                    "home with goto first")
        if want is self.regime:
            return ACCEPTED  # already there: a no-op
        if self.state in (State.N, State.R):
            if want is not Regime.I:
                return deny(Guard.ROUTE, f"{self.regime.name} -> {want.name} goes through I "
                                      "(land on the pipe first)")
            return self._enter(tel)
        # In I, PLAN or JOB, leaving toward N or R.
        if self.state is State.JOB:
            return deny(Guard.JOB, "job running (abort it first)")
        if self.state is State.PLAN:
            return deny(Guard.PLAN, f"plan {self.plan.name if self.plan else ''} running "
                                 "(abort it first)")
        position = TOP if want is Regime.N else BOTTOM
        refusal = self._first(
            self._guard_fresh(tel),
            self._guard_at(position, self.p.end_tolerance, Guard.END, tel),
            self._guard_static(tel),
            self._guard_collective(tel) if want is Regime.R else None,
        )
        if refusal is not None:
            return refusal
        self.target = want
        self.state = State.RAMP_OUT
        self.ramp = Ramp(self.push(tel.t), self._handover_push(want, tel), tel.t, self.p.ramp_s)
        self.reference = Reference.hold(self.reference.at(tel.t)[0], tel.t)
        self._text(MAV_SEVERITY_INFO, f"leaving I toward {want.name}: ramping the push down")
        return ACCEPTED

    def _enter(self, tel: Telemetry) -> Decision:
        source = self.regime
        position = TOP if source is Regime.N else BOTTOM
        refusal = self._first(
            self._guard_autopilot(source, tel),
            self._guard_contract(tel),
            self._guard_armed(tel),
            self._guard_fresh(tel),
            self._guard_push(),
            self._guard_at(position, self.p.landing_tolerance, Guard.CONTACT, tel),
            self._guard_static(tel),
            self._guard_collective(tel) if source is Regime.R else None,
        )
        if refusal is not None:
            return refusal
        self.target = source
        self.state = State.ENTER
        handover = self._handover_push(source, tel)
        self.ramp = Ramp(handover, handover, tel.t, 0.0)
        self.reference = Reference.hold(tel.phi, tel.t)
        self._frames.clear()
        self._unconfirmed = None
        self._mode_sent_t = None
        self._entry_refusal = ""
        # ArduCopter keeps the outputs at neutral for ARMING_DELAY_S after arming, INSPECT's
        # too: ask for it only once the motors run, or the push ramp would happen on motors
        # that are not turning yet and arrive as a jump.
        # (armed_since None: armed before the node could see it, long enough ago.)
        self._motors_start_t = tel.t if tel.armed_since is None else \
            max(tel.t, tel.armed_since + ARMING_DELAY_S + ARMING_DELAY_MARGIN_S)
        self._mode_first_t = self._motors_start_t
        self._text(MAV_SEVERITY_INFO, f"entering I from {source.name}: streaming")
        return ACCEPTED

    def request_plan(self, kind: float, rate_deg_s: float, direction: float,
                     tel: Telemetry) -> Decision:
        """MAV_CMD_USER_1: param1 kind, param2 rate (deg/s), param3 direction."""
        refusal = self._guard_free_in_i("plans")
        if refusal is not None:
            return refusal
        try:
            plan = make_plan(kind, rate_deg_s, direction, tel.phi, self.p.max_rate_deg_s,
                             self.p.landing_tolerance)
        except PlanRefusedError as exc:
            return deny(exc.guard, exc.reason)
        refusal = self._guard_plan_start(tel) or self._guard_envelope(plan, tel)
        if refusal is not None:
            return refusal
        self._start_plan(plan, tel)
        self._text(MAV_SEVERITY_INFO, f"PLAN: {plan.name} at {rate_deg_s:g} deg/s dir "
                                      f"{plan.direction:+d} to {_deg(plan.end):.0f} deg")
        return ACCEPTED

    def request_goto(self, target_deg: float, rate_deg_s: float, direction: float,
                     tel: Telemetry) -> Decision:
        """MAV_CMD_PLAN_GOTO: param1 target angle (deg, 0 top, 180 bottom), param2 rate
        (deg/s), param3 direction (+1, -1, 0 the shorter way). Accepted from any angle on
        the pipe, holding (I), during a plan (it replaces it) or with the stream stopped
        (it resumes the stream): the way home after an abort."""
        if self.state in BUSY_STATES:
            return busy(f"transition in progress ({self.state.value})")
        if self.state is State.JOB:
            return busy("job running (pause or abort it first)")
        if self.state not in (State.I, State.PLAN, State.STOPPED):
            return deny(Guard.STATE, f"goto runs in I; node is in {self.regime.name}")
        try:
            plan = make_goto(target_deg, rate_deg_s, direction, tel.phi, self.p.max_rate_deg_s)
        except PlanRefusedError as exc:
            return deny(exc.guard, exc.reason)
        refusal = self._guard_plan_start(tel) or self._guard_envelope(plan, tel)
        if refusal is not None:
            return refusal
        resuming = self.state is State.STOPPED
        self._start_plan(plan, tel)
        if resuming:
            self._resume_after_hold(tel)
        self._text(MAV_SEVERITY_INFO, f"PLAN: goto {wrap_deg(plan.end):.0f} deg at "
                                      f"{rate_deg_s:g} deg/s dir {plan.direction:+d}")
        return ACCEPTED

    def _start_plan(self, plan: Plan, tel: Telemetry) -> None:
        self.plan = plan
        self.plan_completed = False
        self.paused = False
        self._settle_t = None
        self.state = State.PLAN
        self.reference = self._plan_reference(plan, tel.phi, tel.t)
        self.events.append(PersistPlan(plan))

    def request_abort(self, tel: Telemetry) -> Decision:
        """MAV_CMD_USER_2: hold the current angle."""
        if self.state in (State.I, State.STOPPED):
            return ACCEPTED  # nothing running: already holding (or the autopilot is)
        if self.state is State.JOB:
            self._abort_job(tel, "aborted by PLAN_ABORT")
            return ACCEPTED
        if self.state is not State.PLAN:
            return deny(Guard.PLAN, "no plan running")
        self._abort(tel, "aborted")
        return ACCEPTED

    def _abort(self, tel: Telemetry, why: str) -> None:
        angle = tel.phi if math.isfinite(tel.phi) else self.reference.at(tel.t)[0]
        self.reference = Reference.hold(angle, tel.t)
        self.state = State.I
        self.paused = False
        self.plan_completed = False
        self.events.append(PersistPlan(None))
        self._text(MAV_SEVERITY_NOTICE, f"PLAN: {why}, holding {_deg(angle):.1f} deg")

    # --- the supervisor's escalations (supervisor.py) ----------------------------------
    def supervise(self, escalation: Escalation, tel: Telemetry) -> None:
        """Apply one escalation. Only the streaming states with contact act on it."""
        self._escalation = escalation
        self._dispatch(_INPUT_OF_ACTION[escalation.action], tel)

    def _why(self) -> str:
        e = self._escalation
        return "" if e is None else f"{e.fault.value}: {e.detail}"

    def _safe_stop(self, tel: Telemetry) -> None:
        if self.state is State.PLAN:
            self.events.append(PersistPlan(None))
        self._pause_job_for(tel, f"stream stopped: {self._why()}")
        self.state = State.STOPPED
        self.paused = False
        self.plan_completed = False
        self.stop_reason = self._escalation.fault.value if self._escalation else ""
        self._text(MAV_SEVERITY_ERROR, f"SAFE: stream stopped at {wrap_deg(tel.phi):.0f} "
                                       f"deg ({self._why()}): autopilot HOLD")

    def _supervisor_abort(self, tel: Telemetry) -> None:
        self._abort(tel, f"aborted by the supervisor ({self._why()})")

    def _pause(self, tel: Telemetry) -> None:
        if not self.paused:
            # Freeze the reference where it is (not at the vehicle): the controller then
            # brings a lagging vehicle up to it, pushing through static friction, instead
            # of starting the breakaway again from rest when the plan continues.
            self.paused = True
            self.reference = Reference.hold(self.reference.at(tel.t)[0], tel.t)
            self._text(MAV_SEVERITY_WARNING, f"PLAN: paused at {_deg(tel.phi):.1f} deg "
                                             f"({self._why()})")

    def _continue(self, tel: Telemetry) -> None:
        if self.paused and self.plan is not None:
            self.paused = False  # the pause's cause cleared
            self.reference = self._plan_reference(self.plan, tel.phi, tel.t)
            self._text(MAV_SEVERITY_INFO, f"PLAN: continuing from {_deg(tel.phi):.1f} deg")

    # --- the transition table -----------------------------------------------------------
    def _dispatch(self, what: Input, tel: Telemetry) -> None:
        """Run the handler of (state, input); a pair not in the table changes nothing."""
        handler = TRANSITIONS.get((self.state, what))
        if handler is not None:
            handler(self, tel)

    # --- inputs from the autopilot ----------------------------------------------------------
    def adopt(self, plan: Plan | None, job: bool = False) -> None:
        """Found the autopilot already in INSPECT (node restarted): resume at the next sample,
        continuing `plan` or the restored job (`job`, from the saved state) or holding where
        the vehicle is."""
        self._adopt = Adoption(plan, job)

    def autopilot(self, tel: Telemetry) -> None:
        """The autopilot's mode or armed flag (HEARTBEAT) may have changed."""
        if tel.mode is not None:
            self._dispatch(Input.HEARTBEAT, tel)

    def _heartbeat_entering(self, tel: Telemetry) -> None:
        if tel.mode == CopterMode.INSPECT and tel.armed:
            self.state = State.RAMP_IN
            self.ramp = Ramp(self.ramp.end, self.p.contact_push_n, tel.t, self.p.ramp_s)
            self.reference = Reference.hold(tel.phi, tel.t)
            self.events.append(ResetController(StartTorque.ZERO))
            self._text(MAV_SEVERITY_INFO, "autopilot in INSPECT: ramping the push")
        elif not tel.armed or regime_of_mode(tel.mode) is not self.target:
            self._fall_back(tel, f"autopilot changed to mode {tel.mode} during entry")

    def _heartbeat_exiting(self, tel: Telemetry) -> None:
        if tel.mode != CopterMode.INSPECT and regime_of_mode(tel.mode) is self.target:
            self.state = State.N if self.target is Regime.N else State.R
            self._text(MAV_SEVERITY_INFO, f"left I: node in {self.target.name}")
        elif not tel.armed:
            self._fall_back(tel, "vehicle disarmed")

    def _heartbeat_inspecting(self, tel: Telemetry) -> None:
        if tel.mode != CopterMode.INSPECT:
            self._fall_back(tel, f"autopilot left INSPECT (mode {tel.mode})")
        elif not tel.armed:
            self._fall_back(tel, "vehicle disarmed")

    def _heartbeat_idle(self, tel: Telemetry) -> None:
        # Idle in N or R: follow the autopilot (the pilot's mode switch is authoritative).
        if tel.mode == CopterMode.INSPECT:
            if tel.armed and self._adopt is None:
                self._adopt = Adoption(None)  # hold where the vehicle is (no saved plan known)
            return
        self.state = State.R if regime_of_mode(tel.mode) is Regime.R else State.N

    def _fall_back(self, tel: Telemetry, why: str) -> None:
        was_plan = self.state is State.PLAN
        self._pause_job_for(tel, why)
        mode = tel.mode if tel.mode is not None else 0
        self.state = State.R if regime_of_mode(mode) is Regime.R else State.N
        self.paused = False
        self._adopt = None
        if was_plan:
            self.events.append(PersistPlan(None))
        self._text(MAV_SEVERITY_WARNING, f"{why}: stream stopped, node in {self.state.value}")

    def mode_refused(self, custom_mode: int, why: str, tel: Telemetry) -> None:
        """The autopilot answered our DO_SET_MODE with something other than ACCEPTED."""
        self._refused = (custom_mode, why)
        self._dispatch(Input.MODE_REFUSED, tel)

    def _entry_refused(self, _tel: Telemetry) -> None:
        mode, why = self._refused
        if mode != CopterMode.INSPECT:
            return
        # Usually transient (on a lossy link too few frames reached its entry window):
        # keep streaming and asking until mode_timeout_s, as a pilot would retry.
        if not self._entry_refusal:
            self._text(MAV_SEVERITY_WARNING, f"autopilot refused INSPECT ({why}): "
                                             "asking again")
        self._entry_refusal = why

    def _exit_refused(self, tel: Telemetry) -> None:
        mode, why = self._refused
        self._back_to_contact(tel, f"autopilot refused mode {mode} ({why})")

    def _link_lost(self, tel: Telemetry) -> None:
        self._fall_back(tel, "autopilot link lost")

    def _back_to_contact(self, tel: Telemetry, why: str) -> None:
        self.state = State.RAMP_IN
        self.ramp = Ramp(self.push(tel.t), self.p.contact_push_n, tel.t, self.p.ramp_s)
        self._text(MAV_SEVERITY_ERROR, f"{why}: staying in I")

    def autopilot_reset(self) -> None:
        """The autopilot rebooted (time_boot_ms went back) or the link was lost and back."""
        self._last_t = None
        self._last_frame_t = None
        self._static_since = None
        self._frames.clear()
        self._unconfirmed = None

    def autopilot_hold(self, holding: bool, tel: Telemetry) -> None:
        """The autopilot reported HOLD (STATUSTEXT or echo) or its end. Our frames were not
        applied meanwhile, so when it resumes, re-synchronise bumplessly: the controller
        continues from its last torque, the reference from where the vehicle is, and the push
        ramps from the HOLD collective back to the contact push.
        """
        was_holding, self._autopilot_holding = self._autopilot_holding, False
        if holding:
            self._dispatch(Input.HOLD_BEGAN, tel)
        elif was_holding and math.isfinite(tel.phi):
            self._dispatch(Input.HOLD_ENDED, tel)

    def _hold_began(self, _tel: Telemetry) -> None:
        self._autopilot_holding = True  # our frames press the vehicle on: resume at the end

    def link_lost(self, tel: Telemetry) -> None:
        """No autopilot HEARTBEAT for the link timeout: stop, forget the timing."""
        self._dispatch(Input.LINK_LOST, tel)
        self._adopt = None
        self.autopilot_reset()

    def sample(self, tel: Telemetry) -> SampleDecision | None:
        """One valid (finite) attitude sample at autopilot time tel.t: what the pipeline is
        to track for it and what to command once its frame is sent, or None when the machine
        does not stream. Asked once per sample: the frame's fate is booked at the next one
        (tel.last_frame_t)."""
        self._confirm_frame(tel)
        self._on_sample(tel)
        if not self.streaming:
            return None
        t = tel.t
        entry = self._entry_due(t)
        self._unconfirmed = (t, entry)
        return SampleDecision(self.setpoint(t),
                              CommandMode(int(CopterMode.INSPECT)) if entry else None)

    def setpoint(self, t: float) -> Setpoint:
        ref, ref_dot = self.reference.at(t)
        return Setpoint(ref, ref_dot, self.push(t))

    def _on_sample(self, tel: Telemetry) -> None:
        t = tel.t
        if abs(tel.phi_dot) <= self.p.static_rate:
            if self._static_since is None:
                self._static_since = t
        else:
            self._static_since = None
        gap_frame = None if self._last_frame_t is None else t - self._last_frame_t
        self._last_t = t
        if self._adopt is not None:
            self._do_adopt(tel, self._adopt)
            return
        state = self.state
        if state not in STREAMING_STATES:
            return
        # A gap in our own stream longer than the autopilot's timeout: it has been in HOLD,
        # holding the angle with the last frame's push. Resume from there, bumplessly.
        if gap_frame is not None and gap_frame >= self.p.hold_gap_s and state is not State.ENTER:
            self._autopilot_holding = False
            self._resume_after_hold(tel)
        self._dispatch(Input.SAMPLE, tel)

    def _sample_ramping_in(self, tel: Telemetry) -> None:
        if self.ramp.done(tel.t):
            self.state = State.I
            self._text(MAV_SEVERITY_INFO, "in I: contact push reached, holding")

    def _sample_ramping_out(self, tel: Telemetry) -> None:
        t = tel.t
        if self.ramp.done(t):
            self.state = State.EXIT
            self._mode_sent_t = None
            self._mode_first_t = t
            self._command_exit_mode(t)

    def _sample_exiting(self, tel: Telemetry) -> None:
        self._retry_mode(tel.t, self._exit_mode())

    def _exit_mode(self) -> int:
        return int(CopterMode.REVERSE) if self.target is Regime.R else self.p.normal_mode

    def _command_exit_mode(self, t: float) -> None:
        self._mode_sent_t = t
        self.events.append(CommandMode(self._exit_mode()))

    def _retry_mode(self, t: float, mode: int) -> None:
        if t - self._mode_first_t > self.p.mode_timeout_s:
            if self.state is State.ENTER:
                self._fall_back_enter(t)
            else:
                self.state = State.RAMP_IN
                self.ramp = Ramp(self.ramp.end, self.p.contact_push_n, t, self.p.ramp_s)
                self._text(MAV_SEVERITY_ERROR, f"autopilot did not change to mode {mode} in "
                                               f"{self.p.mode_timeout_s:g} s: staying in I")
            return
        if self._mode_sent_t is not None and t - self._mode_sent_t >= self.p.mode_retry_s:
            self._mode_sent_t = t
            self.events.append(CommandMode(mode))

    def _fall_back_enter(self, t: float) -> None:
        self.state = State.N if self.target is Regime.N else State.R
        last = f" (last refusal: {self._entry_refusal})" if self._entry_refusal else ""
        self._text(MAV_SEVERITY_ERROR, f"autopilot did not enter INSPECT in "
                                       f"{self.p.mode_timeout_s:g} s{last}: node in "
                                       f"{self.state.value}")

    def _step_enter(self, tel: Telemetry) -> None:
        t = tel.t
        # Not in I yet: the reference follows the vehicle so nothing winds up.
        self.reference = Reference.hold(tel.phi, t)
        if self._mode_sent_t is None:  # frames not yet enough (see _entry_due)
            if t - self._mode_first_t > self.p.mode_timeout_s:
                self._fall_back_enter(t)
            return
        self._retry_mode(t, int(CopterMode.INSPECT))

    def _step_plan(self, tel: Telemetry) -> None:
        t = tel.t
        plan = self.plan
        if plan is None or self.paused or not self.reference.done(t):
            return
        if self._settle_t is None:
            self._settle_t = t
        if abs(tel.phi - plan.end) <= self.p.end_tolerance:
            self.state = State.I
            self.paused = False
            self.plan_completed = True
            self.events.append(PersistPlan(None))  # done: nothing to resume
            self._text(MAV_SEVERITY_INFO, f"PLAN: {plan.name} complete at "
                                          f"{_deg(tel.phi):.1f} deg")
        elif t - self._settle_t > self.p.settle_timeout_s:
            self.state = State.I
            self.plan_completed = False
            self.events.append(PersistPlan(None))
            self._text(MAV_SEVERITY_WARNING, f"PLAN: {plan.name} ended off target, error "
                                             f"{_deg(tel.phi - plan.end):.1f} deg")

    def _resume_after_hold(self, tel: Telemetry) -> None:
        t = tel.t
        # HOLD pushed with the last frame's collective (at least INSP_PUSH): restart from
        # what it applied, never below what holds the vehicle where it is.
        last = None if self._last_frame_t is None else self.ramp.value(self._last_frame_t)
        hold = self._resume_push(tel, self.p.max_push_n, last)
        self._last_frame_t = None
        # During HOLD gravity may have rolled the vehicle a long way (toward the bottom), and
        # the torque the controller had before is the gravity compensation of another angle,
        # possibly of the other sign. Restart from what holds the vehicle where it is now;
        # the integrator then only has to remove the model's error.
        self.events.append(ResetController(StartTorque.HOLD_ANGLE))
        if self.state in (State.I, State.PLAN, State.JOB, State.RAMP_IN):
            self.ramp = Ramp(hold, self.p.contact_push_n, t, self.p.ramp_s)
            if self.state is State.JOB and self.job is not None:
                self.job.restart(tel.phi, t)  # the job's current step, from here
                self.reference = self.job.reference
            elif self.state is State.PLAN:
                self.paused = False
                self.reference = self._plan_reference(self.plan, tel.phi, t) \
                    if self.plan is not None else Reference.hold(tel.phi, t)
            else:
                # PLAN keeps going while the push ramps back (HOLD kept contact).
                self.reference = Reference.hold(tel.phi, t)
                self.state = State.RAMP_IN
        elif self.state is State.RAMP_OUT:
            self.ramp = Ramp(hold, self.ramp.end, t, self.p.ramp_s)
            self.reference = Reference.hold(tel.phi, t)
        self._text(MAV_SEVERITY_NOTICE, f"stream resumed after HOLD at "
                                        f"{_deg(tel.phi):.1f} deg")

    def _do_adopt(self, tel: Telemetry, adoption: Adoption) -> None:
        plan = adoption.plan
        if tel.mode != CopterMode.INSPECT or not tel.armed:
            self._adopt = None
            return
        if tel.echo_state is None:
            # The autopilot's HOLD echo says what push it holds with; a ramp that starts
            # from a guess would be a step in the push. Wait for an echo.
            if not self._waiting_echo_said:
                self._waiting_echo_said = True
                self._text(MAV_SEVERITY_NOTICE, "autopilot in INSPECT: waiting for its "
                                                "echo before resuming")
            return
        self._adopt = None
        self._waiting_echo_said = False
        t = tel.t
        # A companion restart has no torque to continue from: never above the contact push.
        self.ramp = Ramp(self._resume_push(tel, self.p.contact_push_n, None),
                         self.p.contact_push_n, t, self.p.ramp_s)
        self.events.append(ResetController(StartTorque.HOLD_ANGLE))  # adopted anywhere on the pipe
        self.paused = False
        if adoption.job and self.job is not None and self.job.state is JobState.PAUSED:
            self.state = State.RAMP_IN  # holding, unless the job can go on from here
            self.reference = Reference.hold(tel.phi, t)
            self._adopt_job(tel)
            return
        if plan is not None:
            self.plan = plan
            self.plan_completed = False
            self._settle_t = None
            self.state = State.PLAN
            self.reference = self._plan_reference(plan, tel.phi, t)
            self._text(MAV_SEVERITY_NOTICE, f"resumed in INSPECT: plan {PLAN_NAMES[plan.kind]} "
                                            f"from {_deg(tel.phi):.1f} to "
                                            f"{_deg(plan.end):.0f} deg")
        else:
            self.state = State.RAMP_IN
            self.reference = Reference.hold(tel.phi, t)
            self._text(MAV_SEVERITY_NOTICE, f"resumed in INSPECT: holding "
                                            f"{_deg(tel.phi):.1f} deg")

    # --- jobs (job_runner.py, docs/jobs.md) ---------------------------------------------
    def request_job_load(self, runner: JobRunner) -> Decision:
        """A job checked by the loop (job_plan.check_job) to fly next; refused while one
        runs."""
        if self.state is State.JOB:
            return deny(Guard.JOB, "a job runs: abort it before loading another")
        self.job = runner
        self.events.append(PersistJob())
        name = f" '{runner.job.name}'" if runner.job.name else ""
        self._text(MAV_SEVERITY_INFO, f"JOB: loaded{name}, {runner.total} stops")
        return ACCEPTED

    def request_job_clear(self) -> Decision:
        """Forget the job (MISSION_CLEAR_ALL); refused while it runs or is paused in
        I-JOB."""
        if self.state is State.JOB:
            return deny(Guard.JOB, "a job runs: abort it before clearing it")
        if self.job is not None:
            self.job = None
            self.events.append(PersistJob())
            self._text(MAV_SEVERITY_INFO, "JOB: cleared")
        return ACCEPTED

    def _guard_free_in_i(self, what: str) -> Decision | None:
        """Where a plan or a job may start (or a job be resumed) from: I, nothing running."""
        if self.state is State.JOB:
            return busy("job running")
        if self.state is State.PLAN:
            return busy(f"plan {self.plan.name if self.plan else ''} running")
        if self.state in BUSY_STATES:
            return busy(f"transition in progress ({self.state.value})")
        if self.state is State.STOPPED:
            return deny(Guard.STOPPED, f"stream stopped ({self.stop_reason}); bring the vehicle "
                                    "home with goto first")
        if self.state is not State.I:
            return deny(Guard.STATE, f"{what} run in I; node is in {self.regime.name}")
        return None

    def request_job_start(self, tel: Telemetry) -> Decision:
        """MAV_CMD_JOB_START: fly the loaded job from its first stop (a job done or aborted
        is flown again from the start)."""
        runner = self.job
        refusal = self._guard_free_in_i("jobs")
        if refusal is None and runner is None:
            refusal = deny(Guard.JOB, "no job loaded")
        if refusal is None and runner is not None and runner.state is JobState.PAUSED:
            refusal = deny(Guard.JOB, "the job is paused: resume it (JOB_CONTROL 1) or "
                                      "abort it")
        refusal = refusal or self._guard_plan_start(tel)
        if refusal is not None:
            return refusal
        assert runner is not None
        if runner.state is not JobState.LOADED:
            self.job = runner = runner.again()
        return self._fly_job(runner, tel, "started")

    def request_job_control(self, action: float, tel: Telemetry) -> Decision:
        """MAV_CMD_JOB_CONTROL param1: 0 pause, 1 resume, 2 abort."""
        if not (isinstance(action, int | float) and math.isfinite(action)) \
                or int(action) != action or int(action) not in {c.value for c in JobControl}:
            return deny(Guard.JOB, f"job control {action!r} unknown (0 pause, 1 resume, "
                                   "2 abort)")
        control = JobControl(int(action))
        runner = self.job
        if runner is None or runner.state not in (JobState.LOADED, JobState.RUNNING,
                                                  JobState.PAUSED):
            return deny(Guard.JOB, "no job loaded" if runner is None
                        else f"the job is {runner.state.name.lower()}")
        if control is JobControl.ABORT:
            self._abort_job(tel, "aborted by the operator")
            return ACCEPTED
        if control is JobControl.PAUSE:
            if runner.state is JobState.LOADED:
                return deny(Guard.JOB, "the job has not started")
            self.events.extend(runner.pause(tel.t, "by the operator"))
            self.reference = runner.reference
            return ACCEPTED
        if runner.state is JobState.RUNNING:
            return ACCEPTED  # already running: a no-op
        if runner.state is not JobState.PAUSED:
            return deny(Guard.JOB, "the job has not started (JOB_START)")
        if self.state is State.JOB:
            refusal = self._guard_fresh(tel) or self._guard_armed(tel)
            if refusal is not None:
                return refusal
            self.events.extend(runner.resume(tel.phi, tel.t))
            self.reference = runner.reference
            return ACCEPTED
        refusal = self._guard_free_in_i("jobs") or self._guard_plan_start(tel)
        if refusal is not None:
            return refusal
        return self._fly_job(runner, tel, "resumed")

    def _fly_job(self, runner: JobRunner, tel: Telemetry, verb: str) -> Decision:
        """Fly `runner`'s undone stops from where the vehicle is: job_plan.resume's way to
        the next one enters no keep-out sector (or the job is refused)."""
        try:
            path = resume(runner.job, runner.done, tel.phi, self.p.plan_accel)
            runner.check_path(path.steps)
        except JobRefusedError as exc:
            return deny(Guard(exc.check), str(exc).split(": ", 1)[1])
        self.state = State.JOB
        self.paused = False
        self.events.extend(runner.start(path.steps, tel.phi, tel.t))
        self.reference = runner.reference
        nxt = "every stop done" if path.next_stop is None else f"next stop {path.next_stop}"
        self._text(MAV_SEVERITY_INFO, f"JOB: {verb} at {_deg(tel.phi):.1f} deg, {nxt} of "
                                      f"{runner.total}")
        return ACCEPTED

    def _adopt_job(self, tel: Telemetry) -> None:
        """A restarted companion took over a running job: on from the next undone stop by a
        way that enters no sector, or, refused, the job paused and the vehicle held."""
        runner = self.job
        assert runner is not None
        try:
            path = resume(runner.job, runner.done, tel.phi, self.p.plan_accel)
            runner.check_path(path.steps)
        except JobRefusedError as exc:
            self.events.extend(runner.refuse(f"resume refused: {exc}"))
            self._text(MAV_SEVERITY_NOTICE, f"resumed in INSPECT: holding "
                                            f"{_deg(tel.phi):.1f} deg")
            return
        self.state = State.JOB
        self.events.extend(runner.start(path.steps, tel.phi, tel.t))
        self.reference = runner.reference
        nxt = "every stop done" if path.next_stop is None else f"next stop {path.next_stop}"
        self._text(MAV_SEVERITY_NOTICE, f"resumed in INSPECT: job from {_deg(tel.phi):.1f} "
                                        f"deg, {nxt} of {runner.total}")

    def job_payload(self, stop: int, answer: str, tel: Telemetry) -> None:
        """The payload's answer for a stop (the shell matched it)."""
        runner = self.job
        if runner is None:
            return
        self.events.extend(runner.answer(stop, answer, tel.phi, tel.t))
        if self.state is State.JOB:
            self._after_job_step(tel)

    def _step_job(self, tel: Telemetry) -> None:
        runner = self.job
        if runner is None:
            self.state = State.I
            return
        self.events.extend(runner.update(tel.t, tel.phi))
        self._after_job_step(tel)

    def _after_job_step(self, tel: Telemetry) -> None:
        runner = self.job
        assert runner is not None
        self.reference = runner.reference
        if runner.state in (JobState.DONE, JobState.ABORTED):
            self.state = State.I  # the runner's reference holds where it ended

    def _abort_job(self, tel: Telemetry, why: str) -> None:
        runner = self.job
        if runner is None:
            return
        self.events.extend(runner.abort(tel.t, why))
        if self.state is State.JOB:
            angle = tel.phi if math.isfinite(tel.phi) else self.reference.at(tel.t)[0]
            self.reference = Reference.hold(angle, tel.t)
            self.state = State.I

    def _pause_job_for(self, tel: Telemetry, why: str) -> None:
        """The stream stops or falls back with a job running: the job is paused, to be
        resumed from I (JOB_CONTROL 1) once the vehicle is back in contact."""
        if self.state is State.JOB and self.job is not None:
            self.events.extend(self.job.pause(tel.t, why))

    def _supervisor_abort_job(self, tel: Telemetry) -> None:
        self._abort_job(tel, f"by the supervisor ({self._why()})")

    def _supervisor_pause_job(self, tel: Telemetry) -> None:
        runner = self.job
        if runner is not None and runner.state is JobState.RUNNING:
            self.events.extend(runner.pause(tel.t, f"supervisor: {self._why()}",
                                            by_supervisor=True))
            self.reference = runner.reference

    def _continue_job(self, tel: Telemetry) -> None:
        runner = self.job
        if runner is not None and runner.state is JobState.PAUSED \
                and runner.paused_by_supervisor:
            self.events.extend(runner.resume(tel.phi, tel.t))
            self.reference = runner.reference

    def _text(self, severity: int, text: str) -> None:
        self.events.append(Say(severity, text))


Handler = Callable[[ModeManager, Telemetry], None]

# (state, input) -> handler: every transition the autopilot and the supervisor can cause.
TRANSITIONS: dict[tuple[State, Input], Handler] = {
    (State.N, Input.HEARTBEAT): ModeManager._heartbeat_idle,
    (State.R, Input.HEARTBEAT): ModeManager._heartbeat_idle,
    (State.ENTER, Input.HEARTBEAT): ModeManager._heartbeat_entering,
    (State.ENTER, Input.SAMPLE): ModeManager._step_enter,
    (State.EXIT, Input.HEARTBEAT): ModeManager._heartbeat_exiting,
    (State.EXIT, Input.SAMPLE): ModeManager._sample_exiting,
    (State.ENTER, Input.MODE_REFUSED): ModeManager._entry_refused,
    (State.EXIT, Input.MODE_REFUSED): ModeManager._exit_refused,
    (State.RAMP_IN, Input.SAMPLE): ModeManager._sample_ramping_in,
    (State.PLAN, Input.SAMPLE): ModeManager._step_plan,
    (State.RAMP_OUT, Input.SAMPLE): ModeManager._sample_ramping_out,
    (State.PLAN, Input.ABORT): ModeManager._supervisor_abort,
    (State.PLAN, Input.PAUSE): ModeManager._pause,
    (State.PLAN, Input.RECOVERED): ModeManager._continue,
    (State.JOB, Input.SAMPLE): ModeManager._step_job,
    (State.JOB, Input.ABORT): ModeManager._supervisor_abort_job,
    (State.JOB, Input.PAUSE): ModeManager._supervisor_pause_job,
    (State.JOB, Input.RECOVERED): ModeManager._continue_job,
    **{(s, Input.HEARTBEAT): ModeManager._heartbeat_inspecting
       for s in (State.RAMP_IN, State.I, State.PLAN, State.JOB, State.RAMP_OUT,
                 State.STOPPED)},
    **{(s, Input.STOP): ModeManager._safe_stop for s in SUPERVISED_STATES},
    **{(s, Input.HOLD_BEGAN): ModeManager._hold_began for s in SUPERVISED_STATES},
    **{(s, Input.HOLD_ENDED): ModeManager._resume_after_hold for s in STREAMING_STATES},
    **{(s, Input.LINK_LOST): ModeManager._link_lost for s in STREAMING_STATES | {State.STOPPED}},
}


def stick_push_function(curve: Any, motors: int = 4) -> Callable[[float], float]:
    """RC3 -> the push (N, toward the pipe) of the stick's collective as the contract maps
    it: every motor at hold_pwm(RC3), so -motors * force_for_pwm(hold_pwm(RC3))."""

    def push(rc_throttle: float) -> float:
        return -motors * curve.force_for_pwm(hold_pwm(rc_throttle))

    return push


def outputs_push_function(curve: Any) -> Callable[[Sequence[float]], float]:
    """The autopilot's outputs (controls in [-1, 1], one per motor, as its echo reports
    them) -> their push toward the pipe (N): minus the sum of the motors' thrusts."""

    def push(controls: Sequence[float]) -> float:
        return -sum(curve.force_for_pwm(pwm_from_control(c)) for c in controls)

    return push


def params_from(cfg: Any, companion: Any, max_push_n: float, curve: Any) -> Params:
    """Params from the vehicle Config and the companion settings (see link/settings.py)."""
    v = cfg.vehicle
    g = companion.guards
    return Params(
        weight_n=v.weight_n,
        contact_push_n=cfg.inspection.contact_margin * v.weight_n,
        max_push_n=max_push_n,
        max_rate_deg_s=cfg.inspection.max_rate_deg_s,
        plan_accel=math.radians(cfg.inspection.plan_accel_deg_s2),
        ramp_s=cfg.inspection.collective_ramp_s,
        landing_tolerance=math.radians(g.landing_tolerance_deg),
        end_tolerance=math.radians(g.end_tolerance_deg),
        static_rate=math.radians(g.static_rate_deg_s),
        static_time_s=g.static_time_s,
        mode_retry_s=g.mode_retry_s,
        mode_timeout_s=g.mode_timeout_s,
        settle_timeout_s=g.settle_timeout_s,
        hold_gap_s=companion.autopilot.inspect_timeout_ms / 1000.0,
        normal_mode=companion.autopilot.normal_mode,
        stick_push=stick_push_function(curve),
        outputs_push=outputs_push_function(curve),
        envelope=EnvelopeModel.from_config(cfg),
    )
