"""The companion's inspection loop as one pure object: telemetry in, frames and events out.

    ATTITUDE sample -> AngleTracker -> ModeManager.sample -> InspectionPipeline.step
                    -> Frame (+ the decision's entry command, Supervisor.sample)

The tracker and the pipeline are driven through a TrackingCore (tracking.py), the one the
offline simulation and the SITL's HOLD check drive too.

Each core is asked once per sample, top to bottom: the machine's answer (a SampleDecision)
already says what to command if the frame goes out, and whether it did reaches the machine
with the next sample (Telemetry.last_frame_t). A shell that passes `send` gets the frame the
moment it is made: what only books the sample (the load estimator's update, the delay
estimator's record, the supervisor) runs after it, and so is no part of the frame's latency.

It owns every core on that line (angle.py, modes.py, pipeline.py, supervisor.py, delay.py)
and every reset decision between them: a reboot of the autopilot, a lost link, a controller
re-synchronisation the machine asks for, the resume of a restarted companion. No I/O, no
clock, no logging: the shell (link/node.py) gives it what arrived on the sockets, with the
companion's clock reading where a frame needs a name (time_usec), and turns the typed
events it returns (events.py) into messages, files and log lines.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from .adaptation import Adaptation
from .angle import AngleTracker, Verdict
from .config import Config
from .control import make_controller
from .delay import DelayPredictor, LoopDelayEstimator
from .events import (
    AngleReanchored,
    AutopilotRebooted,
    CommandMode,
    Decision,
    Escalated,
    Guard,
    LoopEvent,
    PersistEstimate,
    ResetController,
    SampleRefused,
    SamplesValidAgain,
    Say,
    StartTorque,
    deny,
)
from .job import JobFile
from .job_plan import JobRefusedError, check_job, check_moves, hold_limit, model_for_pipe
from .job_plan import Step as JobStep
from .job_runner import ACTIVE, JobRunner
from .learned import LearnedEstimate
from .modes import SUPERVISED_STATES, ModeManager, Setpoint, State, Telemetry, params_from
from .pipeline import InspectionOutput, InspectionPipeline
from .plans import Plan
from .plant import PipeRotation
from .protocol import (
    CONTROL_SLOT_PHI,
    CONTROL_SLOT_PHI_REF,
    CONTROL_SLOT_TORQUE,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_ESTIMATE_RESET,
    MAV_CMD_JOB_CONTROL,
    MAV_CMD_JOB_START,
    MAV_CMD_PLAN_ABORT,
    MAV_CMD_PLAN_GOTO,
    MAV_CMD_PLAN_START,
    MAV_RESULT_ACCEPTED,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    PWM_HALF_RANGE,
    RC_VALID_MAX,
    RC_VALID_MIN,
    TEXT_STREAM_LOST,
    TEXT_STREAM_RESUMED,
    CopterMode,
    EchoState,
    JobState,
    echo_contract_version,
)
from .schema import ConfigError
from .supervisor import Escalation, Supervisor
from .tracking import TrackingCore

MAX_CONTROL_DT_S = 0.05  # a longer gap is not integrated whole (the machine resyncs instead)
ECHO_TOLERANCE = 2.0 / PWM_HALF_RANGE  # two PWM steps: float32 on the wire and the rounding


class AttitudeSample(NamedTuple):  # built every sample: a tuple is the cheapest record
    """One ATTITUDE message, as the loop needs it."""

    boot_ms: int  # time_boot_ms: the autopilot's clock
    roll: float  # rad, wrapped into [-pi, pi]
    rate: float  # rad/s, rollspeed
    stamp_usec: int  # the companion's clock now, us: names the frame, if one is made


class Frame(NamedTuple):  # built every sample, like AttitudeSample
    """One SET_ACTUATOR_CONTROL_TARGET, ready to encode (docs/contract.md)."""

    time_usec: int  # strictly increasing
    controls: tuple[float, float, float, float]  # output order, [-1, 1]
    ref: float  # rad, logged by the autopilot
    phi: float  # rad
    torque: float  # N m

    def wire_controls(self) -> list[float]:
        """SET_ACTUATOR_CONTROL_TARGET.controls, every slot where protocol.py puts it."""
        wire = [0.0] * 8
        wire[:4] = self.controls
        wire[CONTROL_SLOT_PHI_REF] = self.ref
        wire[CONTROL_SLOT_PHI] = self.phi
        wire[CONTROL_SLOT_TORQUE] = self.torque
        return wire


@dataclass(slots=True)
class Step:
    """What one ATTITUDE sample gave."""

    verdict: Verdict
    events: list[LoopEvent]
    t: float = math.nan  # s, autopilot time (usable samples)
    phi: float = math.nan  # rad, unwrapped
    rate: float = math.nan  # rad/s
    missed: int = 0  # samples lost on the way since the previous usable one
    state: State = State.N  # the machine's state after the sample
    setpoint: Setpoint | None = None  # None: the machine does not stream
    output: InspectionOutput | None = None
    frame: Frame | None = None  # None: nothing to send (idle, a fault, a refused sample)


@dataclass(frozen=True, slots=True)
class SavedJob:
    """A job as a restarted companion takes it over: the job, its stops done (in the order
    done) and where it was (LOADED, RUNNING or PAUSED; the reason of a pause)."""

    job: JobFile
    done: tuple[int, ...]
    state: JobState
    why: str = ""
    swept: tuple[tuple[float, float], ...] = ()  # rad, the arcs covered before (coverage)


@dataclass(frozen=True, slots=True)
class ResumeState:
    """What a restarted companion needs to take over a running inspection (persistence is
    the shell's; the file also carries the wall time it was written)."""

    sysid: int | None
    boot_ms: int | None
    phi: float | None  # rad, unwrapped
    streaming: bool
    plan: Plan | None
    job: SavedJob | None = None
    # What the on-line identification learned, with the configuration it was learned
    # under: kept across restarts however old the file (learned.py).
    estimate: LearnedEstimate | None = None


class InspectionLoop:
    """One inspection's pure data path. Feed it every input; act on what it returns."""

    def __init__(self, pipeline: InspectionPipeline, machine: ModeManager,
                 angle: AngleTracker, supervisor: Supervisor,
                 delay_estimator: LoopDelayEstimator, period_s: float,
                 adaptation: Adaptation | None = None, *, cfg: Config,
                 payload_timeout_s: float = 5.0) -> None:
        self.core = TrackingCore(pipeline, angle)  # shared with the offline simulation
        # On-line identification (adaptation.py): its controller is the pipeline's.
        self.adaptation = adaptation
        self.machine = machine
        self.supervisor = supervisor
        self.delay_estimator = delay_estimator  # also the ring of the frames sent
        self.period_s = period_s  # the requested ATTITUDE interval
        self.tel = Telemetry()
        self.sysid: int | None = None  # the autopilot's, once the shell learned it
        self.last_boot_ms: int | None = None
        self.invalid_run = 0  # consecutive INVALID samples
        self._last_time_usec = 0
        self._adopt_pending = False
        self._saved: ResumeState | None = None
        self._pending_mode: int | None = None  # the DO_SET_MODE awaiting its ACK
        self._last_autopilot_text = ""
        self.cfg = cfg  # jobs are checked against its vehicle on the job's pipe
        self.payload_timeout_s = payload_timeout_s
        self._job_running_saved = False  # the saved job was running: an adopt continues it

    @classmethod
    def build(cls, cfg: Config, settings: Any, controller_kind: str | None = None
              ) -> InspectionLoop:
        """From the vehicle config and the companion settings (link/settings.py)."""
        kind = controller_kind or settings.controller or cfg.controller.kind
        plant = PipeRotation.from_vehicle(cfg.vehicle)
        # Another controller than the configuration's, asked for by name, is flown as
        # configured, never adapted.
        adaptation = Adaptation(cfg) if cfg.adaptive.online \
            and kind == cfg.controller.kind else None
        pipeline = InspectionPipeline(cfg, adaptation.controller if adaptation is not None
                                      else make_controller(cfg.controller, plant, kind))
        machine = ModeManager(params_from(cfg, settings, pipeline.mixer.max_push(),
                                          pipeline.curve))
        ds = settings.delay
        if ds.compensate:
            pipeline.predictor = DelayPredictor(pipeline.plant, lag_s=ds.motor_lag_s,
                                                max_delay_s=ds.max_delay_s + ds.motor_lag_s)
            if adaptation is not None:
                adaptation.predictor = pipeline.predictor  # gets the friction flown with
        return cls(pipeline, machine, AngleTracker(settings.angle_check()),
                   Supervisor(settings.supervisor_limits(
                       machine.p.hold_gap_s, cfg.inspection.tracking_bound_deg)),
                   LoopDelayEstimator(max_delay_s=ds.max_delay_s),
                   1.0 / settings.streams.attitude_hz, adaptation, cfg=cfg,
                   payload_timeout_s=settings.payload.timeout_s)

    @property
    def pipeline(self) -> InspectionPipeline:
        return self.core.pipeline

    @property
    def angle(self) -> AngleTracker:
        tracker = self.core.angle
        assert tracker is not None  # the loop always builds its core with one
        return tracker

    # --- the per-sample path ------------------------------------------------------------
    def attitude(self, sample: AttitudeSample,
                 send: Callable[[Frame], object] | None = None) -> Step:
        """One ATTITUDE sample: at most one frame, and the events it caused. `send`, if
        given, is called with the frame before the sample's bookkeeping, which runs even if
        `send` raises; the caller sends `step.frame` itself otherwise."""
        events: list[LoopEvent] = []
        boot_ms = sample.boot_ms
        if self._adopt_pending:
            self._prepare_adopt(boot_ms)  # may place the angle's turn: before judging it
        last = self.last_boot_ms
        verdict = self.core.judge(boot_ms / 1000.0, sample.roll, sample.rate)
        if not verdict.usable:
            self._refused(verdict, sample, events)
            return Step(verdict, events)
        if self._restarts_the_count(verdict, last, boot_ms, events):
            last = None
        if self.invalid_run:
            events.append(SamplesValidAgain(self.invalid_run))
            self.invalid_run = 0
        return self._answer(verdict, sample, last, events, send)

    def _refused(self, verdict: Verdict, sample: AttitudeSample,
                 events: list[LoopEvent]) -> None:
        """No frame from this sample: a duplicate (ignored), an invalid one or a glitch."""
        angle = self.angle
        if verdict is Verdict.INVALID:
            self.invalid_run += 1
            events.append(SampleRefused(verdict, sample.roll, sample.rate, angle.angle,
                                        self.invalid_run))
        elif verdict is Verdict.GLITCH:
            events.append(SampleRefused(verdict, sample.roll, sample.rate, angle.angle,
                                        angle.run))
            if self.machine.state in SUPERVISED_STATES:
                self._escalate(self.supervisor.rejected(angle.disagreeing_s), events)

    def _restarts_the_count(self, verdict: Verdict, last: int | None, boot_ms: int,
                            events: list[LoopEvent]) -> bool:
        """The tracker placed the turn afresh: say so; True after an autopilot reboot (the
        interval to the previous sample means nothing)."""
        angle = self.angle
        if verdict is Verdict.REBOOT:
            events.append(AutopilotRebooted(last, boot_ms))
            self._autopilot_restarted()
            return True
        if verdict is Verdict.GAP:
            events.append(AngleReanchored(verdict, boot_ms - (last or boot_ms), angle.angle))
        elif verdict is Verdict.REACQUIRED:
            events.append(Say(MAV_SEVERITY_WARNING, f"angle re-acquired at "
                                                    f"{math.degrees(angle.angle):.1f} deg "
                                                    "after disagreeing with the gyro"))
        return False

    def _answer(self, verdict: Verdict, sample: AttitudeSample, last: int | None,
                events: list[LoopEvent], send: Callable[[Frame], object] | None) -> Step:
        """A usable sample: the machine, then (streaming) the pipeline, the frame (sent),
        and the bookkeeping that does not change it."""
        boot_ms, rate = sample.boot_ms, sample.rate
        dt = self.period_s if last is None else (boot_ms - last) / 1000.0
        missed = 0 if last is None else int(dt / self.period_s + 0.5) - 1
        self.last_boot_ms = boot_ms
        t, phi = boot_ms / 1000.0, self.angle.angle
        tel = self.tel
        tel.t, tel.phi, tel.phi_dot, tel.fresh = t, phi, rate, True
        machine = self.machine
        decision = machine.sample(tel)  # the machine's one say on this sample
        self._collect(events, None if decision is None else decision.setpoint)
        step = Step(verdict, events, t, phi, rate, missed, machine.state,
                    None if decision is None else decision.setpoint)
        if decision is None:
            return step
        setpoint = decision.setpoint
        out = self.core.step(phi, rate, setpoint, min(dt, MAX_CONTROL_DT_S), t,
                             self.delay_estimator.estimate)
        step.output = out
        frame = step.frame = None if out.fault else self._frame(out, setpoint.ref, phi,
                                                                sample.stamp_usec)
        try:
            if frame is not None and send is not None:
                send(frame)
        finally:
            if self.adaptation is not None and machine.state in SUPERVISED_STATES:
                # The measured state with the torque this sample commanded: the estimator
                # models the motor lag itself. Re-schedules the controller for the next one.
                self.adaptation.update(phi, rate, out, min(dt, MAX_CONTROL_DT_S))
            if frame is not None:
                self.delay_estimator.frame_sent(frame.time_usec, t, out.controls)
                tel.last_frame_t = t  # the machine books it with the next sample
                if decision.on_sent is not None:
                    self._issue(decision.on_sent, events)
            if machine.state in SUPERVISED_STATES:
                self._escalate(self.supervisor.sample(t, phi - setpoint.ref, out.saturated,
                                                      dt, max(missed, 0)), events)
        return step

    def _frame(self, out: InspectionOutput, ref: float, phi: float, stamp_usec: int
               ) -> Frame:
        usec = stamp_usec if stamp_usec > self._last_time_usec else self._last_time_usec + 1
        self._last_time_usec = usec
        return Frame(usec, out.controls, ref, phi, out.torque)

    def track_only(self, boot_ms: int, roll: float, rate: float) -> Verdict:
        """A queued sample older than the one answered: no frame, but the angle tracker
        sees it, so the gyro's path stays continuous across a stall of the shell's."""
        return self.core.judge(boot_ms / 1000.0, roll, rate)

    # --- the autopilot's other messages -------------------------------------------------
    def heartbeat(self, mode: int, armed: bool) -> list[LoopEvent]:
        """The autopilot's HEARTBEAT (custom_mode, the armed flag)."""
        tel = self.tel
        if armed and not tel.armed:
            tel.armed_since = tel.t  # the latest sample's autopilot time: close enough
        elif not armed:
            tel.armed_since = None
        tel.mode, tel.armed = mode, armed
        machine = self.machine
        before = machine.state
        machine.autopilot(tel)
        # Found in INSPECT with a saved state: the next sample resumes from it (the machine
        # holds by itself when nothing is saved). Once: a later HEARTBEAT while it waits
        # for the echo must not start it again without the state the first one took.
        if before in (State.N, State.R) and mode == CopterMode.INSPECT and armed \
                and not machine.streaming and self._saved is not None:
            self._adopt_pending = True
        return self._collect([])

    def rc_channels(self, throttle_us: int) -> None:
        """RC_CHANNELS chan3_raw; outside the valid range: unknown."""
        self.tel.rc_throttle = float(throttle_us) \
            if RC_VALID_MIN <= throttle_us <= RC_VALID_MAX else None

    def echo(self, time_usec: int, controls: Sequence[float], state: int) -> list[LoopEvent]:
        """ACTUATOR_CONTROL_TARGET from the autopilot: what it applied (group_mlx = its
        EchoState)."""
        events: list[LoopEvent] = []
        tel = self.tel
        tel.peer_contract = echo_contract_version(controls)
        if state == EchoState.ACTIVE:
            self._check_echo(time_usec, controls, events)
            if self.last_boot_ms is not None:
                self.delay_estimator.echo(time_usec, float(controls[4]),
                                          self.last_boot_ms / 1000.0)
        before, tel.echo_state = tel.echo_state, state
        if state == EchoState.HOLD:
            tel.hold_outputs = tuple(controls[:4])  # what HOLD pushes with: resume from it
        if state != before and EchoState.HOLD in (state, before):
            self.machine.autopilot_hold(state == EchoState.HOLD, tel)
            self._collect(events)
        if state != EchoState.HOLD:
            tel.hold_outputs = None
        return events

    def _check_echo(self, time_usec: int, applied: Sequence[float],
                    events: list[LoopEvent]) -> None:
        """Compare what the autopilot says it applied with the frame sent under that
        time_usec (only frames still in the ring; HOLD and idle echoes are not ours)."""
        sent = self.delay_estimator.sent_controls(time_usec)
        if sent is None or self.machine.state not in SUPERVISED_STATES:
            return
        matches = all(abs(applied[i] - sent[i]) <= ECHO_TOLERANCE for i in range(4))
        self._escalate(self.supervisor.echo(matches), events)

    def autopilot_text(self, text: str) -> list[LoopEvent]:
        """A STATUSTEXT from the autopilot: its HOLD announcements, and the reason the
        next refused DO_SET_MODE will be given."""
        self._last_autopilot_text = text
        if text.startswith(TEXT_STREAM_LOST) or text.startswith(TEXT_STREAM_RESUMED):
            self.machine.autopilot_hold(text.startswith(TEXT_STREAM_LOST), self.tel)
            return self._collect([])
        return []

    def mode_ack(self, result: int) -> list[LoopEvent]:
        """The autopilot's COMMAND_ACK for our DO_SET_MODE."""
        mode = self._pending_mode
        if mode is None or result == MAV_RESULT_ACCEPTED:
            return []
        self._pending_mode = None
        why = self._last_autopilot_text or f"result {result}"
        self.machine.mode_refused(mode, why, self.tel)
        return self._collect([])

    def stale(self) -> None:
        """The shell found the attitude stale (no sample for streams.stale_ms)."""
        self.tel.fresh = False

    def link_lost(self) -> list[LoopEvent]:
        """No autopilot message for the link timeout: stop, forget the timing."""
        self.machine.link_lost(self.tel)
        events = self._collect([])
        self.last_boot_ms = None
        self.angle.forget()
        return events

    def _autopilot_restarted(self) -> None:
        self.machine.autopilot_reset()
        self.delay_estimator.reset()
        self.last_boot_ms = None
        self.tel.last_frame_t = None  # a new boot's clock may pass through the old times

    # --- the ground station's requests --------------------------------------------------
    def command(self, command: int, p1: float, p2: float, p3: float, fresh: bool
                ) -> tuple[Decision | None, list[LoopEvent]]:
        """An authorised GCS command; None: not one the companion implements. `fresh`: the
        shell's judgement that the attitude is recent."""
        tel, machine = self.tel, self.machine
        tel.fresh = fresh
        if command == MAV_CMD_DO_SET_MODE:
            decision = machine.request_regime(p2, tel)
        elif command == MAV_CMD_PLAN_START:
            decision = machine.request_plan(p1, p2, p3, tel)
        elif command == MAV_CMD_PLAN_ABORT:
            decision = machine.request_abort(tel)
        elif command == MAV_CMD_PLAN_GOTO:
            decision = machine.request_goto(p1, p2, p3, tel)
        elif command == MAV_CMD_JOB_START:
            decision = machine.request_job_start(tel)
        elif command == MAV_CMD_JOB_CONTROL:
            decision = machine.request_job_control(p1, tel)
        elif command == MAV_CMD_ESTIMATE_RESET:
            return self._reset_estimate()
        else:
            return None, []
        if decision.accepted:
            self.supervisor.clear()  # the operator's command starts a new episode
        return decision, self._collect([])

    def _reset_estimate(self) -> tuple[Decision, list[LoopEvent]]:
        """MAV_CMD_ESTIMATE_RESET: forget the learned load (the payload or the pipe changed);
        refused while a plan or a job flies with it."""
        adaptation, state = self.adaptation, self.machine.state
        if adaptation is None:
            return deny(Guard.ESTIMATE, "this configuration does not identify the load on "
                                        "line (adaptive.online): nothing to reset"), []
        if state in (State.PLAN, State.JOB):
            what = "a plan" if state is State.PLAN else "a job"
            return deny(Guard.PLAN if state is State.PLAN else Guard.JOB,
                        f"{what} flies with the estimate; a reset now would change the "
                        "law in the middle of it: abort it or let it end, then reset"), []
        adaptation.reset()
        u = adaptation.estimate.used
        return Decision(MAV_RESULT_ACCEPTED), [
            Say(MAV_SEVERITY_INFO, f"ESTIMATE: reset: the configured model (m g r "
                                   f"{u.gravity_moment:.3f} N m, friction arm "
                                   f"{u.friction_arm_m * 1000:.1f} mm) until the load is "
                                   "learned again"),
            PersistEstimate()]

    # --- jobs ------------------------------------------------------------------------------
    def load_job(self, job: JobFile) -> Decision:
        """Check `job` (job_plan.check_job: keep-out with the plan tracking bound as the
        clearance, the envelope at the contact push I flies with, the hold limit) and load
        it to fly next. Refused with the first reason, naming the segment and the angle
        (guard keep-out, envelope or hold), or, while a job runs, with guard job. Its events
        (the STATUSTEXT, the resume file) go out with the next sample's."""
        refusal = self._check_job(job)
        if refusal is not None:
            return refusal
        return self.machine.request_job_load(self._runner(job, ()))

    def _runner(self, job: JobFile, done: Sequence[int],
                swept: Sequence[tuple[float, float]] = ()) -> JobRunner:
        """A runner whose starts and resumes also check their path (the way from the
        vehicle to the next stop included) against the envelope at the contact push and
        the hold limit; job_plan.resume keeps that way out of the sectors."""
        cfg, p = self.cfg, self.machine.p
        model, limit = model_for_pipe(cfg, job), hold_limit(cfg)

        def check(path: Sequence[JobStep]) -> None:
            check_moves(path, job.keep_out, model, p.contact_push_n, hold_limit_nm=limit)

        return JobRunner(job, done, self.payload_timeout_s, check, swept)

    def _check_job(self, job: JobFile) -> Decision | None:
        """job_plan.check_job as load_job describes it: None when the job may be flown."""
        cfg, p = self.cfg, self.machine.p
        try:
            check_job(job, model_for_pipe(cfg, job), p.contact_push_n, p.plan_accel,
                      clearance_deg=cfg.inspection.tracking_bound_deg,
                      hold_limit_nm=hold_limit(cfg))
        except JobRefusedError as exc:
            return deny(Guard(exc.check), str(exc).split(": ", 1)[1])
        except ConfigError as exc:  # a job this vehicle cannot be placed on (its gear)
            return deny(Guard.PIPE, str(exc))
        return None

    def clear_job(self) -> Decision:
        """Forget the loaded (or paused, done, aborted) job; refused with guard job while it
        runs. Its events go out with the next sample's, as load_job's."""
        return self.machine.request_job_clear()

    def payload_answer(self, stop: int, answer: str) -> list[LoopEvent]:
        """The payload answered the trigger of `stop` (the shell matched it), or did not:
        the stop is recorded with `answer`."""
        self.machine.job_payload(stop, answer, self.tel)
        return self._collect([])

    # --- resume after a companion restart -----------------------------------------------
    def resume_from(self, saved: ResumeState | None) -> None:
        """The state a previous run of the companion left (None: none; a file too old for a
        takeover carries only the estimate). A saved job is restored at once (loaded, or
        paused when it was running: an adopt of the vehicle in INSPECT continues it). A
        saved estimate is kept if it was learned under this configuration (learned.py)."""
        self._saved = saved
        if saved is not None and saved.estimate is not None and self.adaptation is not None:
            self._keep_estimate(saved.estimate)
        if saved is None or saved.job is None:
            return
        sj = saved.job
        # checked again: the configuration may have changed since it was loaded
        refusal = self._check_job(sj.job)
        if refusal is not None:
            self.machine.events.append(Say(MAV_SEVERITY_WARNING, f"JOB: the saved job is "
                                                                 f"dropped: {refusal.reason}"))
            return
        runner = self._runner(sj.job, sj.done, sj.swept)
        if sj.state in ACTIVE:
            runner.refuse(sj.why or "the companion restarted")
        self.machine.job = runner
        self._job_running_saved = sj.state is JobState.RUNNING

    def _keep_estimate(self, saved: LearnedEstimate) -> None:
        assert self.adaptation is not None
        discarded = self.adaptation.keep(saved)
        text = f"ESTIMATE: the saved estimate is discarded: {discarded}" if discarded \
            else f"ESTIMATE: kept from the last run: {self.adaptation.describe()}"
        self.machine.events.append(Say(MAV_SEVERITY_WARNING if discarded
                                       else MAV_SEVERITY_INFO, text))

    def resume_state(self, plan: Plan | None = None, keep_plan: bool = True) -> ResumeState:
        """What to persist now: the running plan (keep_plan), or `plan`; the job."""
        m = self.machine
        if keep_plan:
            plan = m.plan if m.state is State.PLAN else None
        phi = self.tel.phi
        runner = m.job
        job = None
        if runner is not None and runner.state in (JobState.LOADED, *ACTIVE):
            job = SavedJob(runner.job, tuple(runner.done), runner.state, runner.why,
                           runner.swept(self.tel.t))
        estimate = None if self.adaptation is None else self.adaptation.learned()
        return ResumeState(self.sysid, self.last_boot_ms, phi if math.isfinite(phi) else None,
                           m.streaming, plan, job, estimate)

    def _prepare_adopt(self, boot_ms: int) -> None:
        """First sample with the autopilot found in INSPECT: resume from the saved state if
        it belongs to this autopilot boot, else hold where the vehicle is."""
        self._adopt_pending = False
        saved, self._saved = self._saved, None
        plan = None
        job = False
        if saved is not None and saved.sysid == self.sysid and saved.boot_ms is not None \
                and saved.boot_ms <= boot_ms:
            if saved.phi is not None:
                self.angle.resume_at(saved.phi)
            plan = saved.plan
            job, self._job_running_saved = self._job_running_saved, False
        self.machine.adopt(plan, job)

    # --- between the cores --------------------------------------------------------------
    def _escalate(self, escalation: Escalation | None, events: list[LoopEvent]) -> None:
        if escalation is None:
            return
        events.append(Escalated(escalation))
        self.machine.supervise(escalation, self.tel)
        self._collect(events)

    def _collect(self, events: list[LoopEvent], setpoint: Setpoint | None = None
                 ) -> list[LoopEvent]:
        """Move the machine's events into `events`, applying the controller resets here
        (the loop owns the controller); `setpoint`: the machine's, if already asked."""
        machine = self.machine
        for event in machine.events:
            if isinstance(event, ResetController):
                self._reset_controller(event.start, setpoint)
                continue
            if isinstance(event, CommandMode):
                self._issue(event, events)
                continue
            events.append(event)
        machine.events.clear()
        return events

    def _issue(self, command: CommandMode, events: list[LoopEvent]) -> None:
        """A mode command goes out: its ACK (or refusal) is awaited from now."""
        self._pending_mode = command.mode
        self._last_autopilot_text = ""
        events.append(command)

    def _reset_controller(self, start: StartTorque, setpoint: Setpoint | None) -> None:
        tel, pipeline = self.tel, self.pipeline
        sp = setpoint if setpoint is not None else self.machine.setpoint(tel.t)
        torque = 0.0 if start is StartTorque.ZERO else pipeline.holding_torque(tel.phi, sp.push)
        # Every reset follows frames that were not applied as sent (HOLD, a restart, the
        # entry): the torques in flight are `torque` from now on.
        if pipeline.predictor is not None:
            pipeline.predictor.reset(torque)
        pipeline.controller.reset(tel.phi, tel.phi_dot, sp.ref, sp.ref_dot, torque)
        if self.adaptation is not None:
            # The load is kept across a HOLD and a restart; across an entry into I only with
            # adaptive.keep_across_entries (usually the same pipe and payload, as ArduPilot
            # keeps MOT_THST_HOVER across flights; a change is the operator's reset,
            # MAV_CMD_ESTIMATE_RESET), else the entry starts from the configured model.
            if start is not StartTorque.ZERO:
                self.adaptation.resync()
            elif self.cfg.adaptive.keep_across_entries:
                self.adaptation.entered_i()
            else:
                self.adaptation.reset()
