"""A job flown step by step: the reference per sample, the payload trigger at each dwell, the
stop records. Pure: no I/O, no clock of its own (autopilot time in, as the plans').

The steps come from job_plan (check_job when the job is loaded, resume when it starts or is
taken over after a restart). Each `Move` is flown as its plans.Reference trapezoid from the
checked start, so the reference sweeps exactly the arcs that were checked against the
keep-out sectors; each `Dwell` holds the stop's angle until its DwellWatch says it has been
held within the tolerance for the hold time, then asks for the payload (`TriggerPayload`)
and waits for its answer, or `payload_timeout_s`, before recording the stop
(`StopRecorded`) and going on: a payload that does not answer is recorded as such and the
job continues. A stop never held within its timeout pauses the job.

A pause freezes the reference where it is; a resume (and a restart after the autopilot's
HOLD) continues the current step from where the vehicle is: a move toward its checked end,
a dwell with its hold counted afresh.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

from .events import MachineEvent, PersistJob, Say, StopRecorded, TriggerPayload
from .gcs.coverage import StopRecord, covered_deg, merge_arcs
from .job import JobFile, Stop, position, stops
from .job_plan import Dwell, DwellState, DwellWatch, Move, Step
from .plans import Reference
from .protocol import (
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_NOTICE,
    MAV_SEVERITY_WARNING,
    CompanionValue,
    JobState,
)

NO_ANSWER = "no answer"  # a stop record's payload when the payload did not answer in time
ACTIVE = frozenset({JobState.RUNNING, JobState.PAUSED})


def progress(runner: JobRunner | None, t: float) -> tuple[tuple[str, float], ...]:
    """The job's NAMED_VALUE_FLOATs (name, value) at autopilot time t; all 0 (JobState.NONE)
    without a job."""
    v = CompanionValue
    if runner is None:
        return ((v.JOB_STATE, float(JobState.NONE)), (v.JOB_DONE, 0.0), (v.JOB_STOPS, 0.0),
                (v.JOB_COVERED, 0.0))
    return ((v.JOB_STATE, float(runner.state)), (v.JOB_DONE, float(len(runner.done))),
            (v.JOB_STOPS, float(runner.total)), (v.JOB_COVERED, runner.covered_deg(t)))


class JobRunner:
    """One job from its load to done or aborted. `update` once per sample while it runs;
    `answer` when the payload answers; `pause`, `resume`, `abort`, `restart` as the
    operator, the supervisor and the autopilot's HOLD ask."""

    def __init__(self, job: JobFile, done: Iterable[int] = (),
                 payload_timeout_s: float = 5.0,
                 check: Callable[[Sequence[Step]], None] | None = None,
                 swept: Iterable[tuple[float, float]] = ()) -> None:
        if not (math.isfinite(payload_timeout_s) and payload_timeout_s > 0.0):
            raise ValueError(f"payload_timeout_s must be > 0, got {payload_timeout_s!r}")
        self.job = job
        self.stops: tuple[Stop, ...] = stops(job.job)
        self.done: list[int] = list(dict.fromkeys(done))  # stop indices, in the order done
        self.payload_timeout_s = payload_timeout_s
        # raises job_plan.JobRefusedError for a path (the way to the next stop and the rest)
        # that cannot be flown: the checks a start or a resume adds to job_plan.resume's
        self.check = check
        self.state = JobState.LOADED
        self.paused_by_supervisor = False  # only a supervisor's pause ends by recovery
        self.why = ""  # the last pause's or abort's reason
        self.steps: tuple[Step, ...] = ()
        self.index = -1
        self.reference = Reference.hold(0.0)
        self._watch: DwellWatch | None = None
        self._trigger: tuple[float, float, float] | None = None  # (t, phi, error) at it
        # rad, the moves' arcs flown so far (before a restart too: the coverage goes on)
        self._swept: list[tuple[float, float]] = list(swept)

    # --- what the machine and the shell read ---------------------------------------------
    @property
    def total(self) -> int:
        return len(self.stops)

    @property
    def step(self) -> Step | None:
        return self.steps[self.index] if 0 <= self.index < len(self.steps) else None

    @property
    def waiting_for_payload(self) -> bool:
        return self._trigger is not None

    def swept(self, t: float) -> tuple[tuple[float, float], ...]:
        """rad, the arcs the job's references have swept so far (the current move up to its
        reference at t): what a restarted companion's coverage goes on from."""
        arcs = list(self._swept)
        ref = self.reference
        if isinstance(self.step, Move) and self.state is JobState.RUNNING:
            arcs.append((ref.start, ref.at(t)[0]))
        return tuple(arcs)

    def covered_deg(self, t: float) -> float:
        """deg of the pipe the job's references have swept so far (swept)."""
        return covered_deg(merge_arcs((math.degrees(a), math.degrees(b))
                                      for a, b in self.swept(t)))

    def again(self) -> JobRunner:
        """The same job, none of its stops done, to be flown again."""
        return JobRunner(self.job, (), self.payload_timeout_s, self.check)

    def check_path(self, steps: Sequence[Step]) -> None:
        if self.check is not None:
            self.check(steps)

    # --- the job's life ------------------------------------------------------------------
    def start(self, steps: Sequence[Step], phi: float, t: float) -> list[MachineEvent]:
        """Fly `steps` (job_plan.resume's, the stops done left out) from now."""
        self.steps = tuple(steps)
        self.index = -1
        self._trigger = None  # a trigger still unanswered is not this path's: asked again
        self.state = JobState.RUNNING
        self.paused_by_supervisor = False
        self.why = ""
        out: list[MachineEvent] = [PersistJob()]
        self._next(phi, t, out)
        return out

    def update(self, t: float, phi: float) -> list[MachineEvent]:
        """One sample while the job runs: at most one step ends."""
        out: list[MachineEvent] = []
        step = self.step
        if self.state is not JobState.RUNNING or step is None:
            return out
        if isinstance(step, Move):
            if self.reference.done(t):
                self._bank_sweep(t)
                self._next(phi, t, out)
            return out
        if self._trigger is not None:
            if t - self._trigger[0] >= self.payload_timeout_s:
                self._record(NO_ANSWER, f"payload {NO_ANSWER}", out)
                self._next(phi, t, out)
            return out
        watch = self._watch
        assert watch is not None  # a dwell always has one
        verdict = watch.update(t, phi)
        if verdict is DwellState.TRIGGER:
            error = watch.error_at_trigger if watch.error_at_trigger is not None else 0.0
            self._trigger = (t, phi, error)
            out.append(TriggerPayload(step.stop, step.stop + 1))
        elif verdict is DwellState.TIMED_OUT:
            self._pause(t, f"stop {step.stop} not held within "
                           f"{math.degrees(step.tolerance):g} deg for {step.hold_s:g} s in "
                           f"{step.timeout_s:g} s (error "
                           f"{math.degrees(phi - step.angle):+.2f} deg)", False, out)
        return out

    def answer(self, stop: int, text: str, phi: float, t: float) -> list[MachineEvent]:
        """The payload's answer for `stop` (e.g. "camera image 3") at autopilot time t, the
        vehicle at `phi`; a late or stray answer (not the stop waited for) changes nothing.
        A paused job records it and goes on to the next step when resumed."""
        out: list[MachineEvent] = []
        step = self.step
        if self._trigger is None or not isinstance(step, Dwell) or step.stop != stop \
                or self.state not in ACTIVE:
            return out
        self._record(text, text, out)
        if self.state is JobState.RUNNING:
            self._next(phi, t, out)
        return out

    def pause(self, t: float, why: str, by_supervisor: bool = False) -> list[MachineEvent]:
        out: list[MachineEvent] = []
        if self.state is JobState.RUNNING:
            self._pause(t, why, by_supervisor, out)
        return out

    def resume(self, phi: float, t: float) -> list[MachineEvent]:
        """Continue a paused job from where the vehicle is."""
        out: list[MachineEvent] = []
        if self.state is not JobState.PAUSED:
            return out
        self.state = JobState.RUNNING
        self.paused_by_supervisor = False
        self.why = ""
        step = self.step
        if isinstance(step, Dwell) and step.stop in self.done:  # answered while paused
            self._next(phi, t, out)
        else:
            self.restart(phi, t)
        step = self.step
        at = "" if step is None else f" (step {self.index + 1} of {len(self.steps)})"
        out += [PersistJob(), Say(MAV_SEVERITY_INFO, f"JOB: continuing from "
                                                     f"{math.degrees(phi):.1f} deg{at}")]
        return out

    def refuse(self, why: str) -> list[MachineEvent]:
        """It cannot go on from here (a resume after a restart was refused): paused, with
        the reason."""
        self.state = JobState.PAUSED
        self.paused_by_supervisor = False
        self.why = why
        return [PersistJob(), Say(MAV_SEVERITY_WARNING, f"JOB: paused ({why})")]

    def restart(self, phi: float, t: float) -> None:
        """Continue the current step from the angle `phi` at t, without a jump (after a
        resume or the autopilot's HOLD); a paused job's reference holds `phi`."""
        step = self.step
        if self.state is not JobState.RUNNING or step is None:
            self.reference = Reference.hold(phi, t)
            return
        if isinstance(step, Move):
            self._bank_sweep(t)
            self.reference = Reference(phi, step.end, step.rate, t, step.accel)
        else:
            self.reference = step.reference(t)
            if self._trigger is None:
                self._watch = DwellWatch(step, t)

    def abort(self, t: float, why: str) -> list[MachineEvent]:
        out: list[MachineEvent] = []
        if self.state not in ACTIVE and self.state is not JobState.LOADED:
            return out
        self._bank_sweep(t)
        self.state = JobState.ABORTED
        self.why = why
        self.reference = Reference.hold(self.reference.at(t)[0], t)
        out += [PersistJob(), Say(MAV_SEVERITY_NOTICE, f"JOB: aborted ({why}), "
                                                       f"{len(self.done)} of {self.total} "
                                                       "stops done")]
        return out

    # --- inside ----------------------------------------------------------------------------
    def _pause(self, t: float, why: str, by_supervisor: bool,
               out: list[MachineEvent]) -> None:
        self._bank_sweep(t)
        self.state = JobState.PAUSED
        self.paused_by_supervisor = by_supervisor
        self.why = why
        # Freeze the reference where it is, as a paused plan's: a lagging vehicle is
        # brought up to it rather than started from rest again.
        self.reference = Reference.hold(self.reference.at(t)[0], t)
        out += [PersistJob(), Say(MAV_SEVERITY_WARNING, f"JOB: paused ({why})")]

    def _bank_sweep(self, t: float) -> None:
        """Keep what the current move's reference swept up to t before it is replaced."""
        if isinstance(self.step, Move) and self.state in ACTIVE:
            ref = self.reference
            if ref.start != ref.end:
                self._swept.append((ref.start, ref.at(t)[0]))

    def _record(self, payload: str, said: str, out: list[MachineEvent]) -> None:
        step = self.step
        assert isinstance(step, Dwell) and self._trigger is not None
        t, phi, error = self._trigger
        self._trigger = None
        stop = self.stops[step.stop]
        record = StopRecord(stop.index, stop.pass_index, stop.segment, stop.angle_deg,
                            position(math.degrees(phi)), math.degrees(error), t, payload)
        if stop.index not in self.done:
            self.done.append(stop.index)
        out += [StopRecorded(record, len(self.done), self.total), PersistJob(),
                Say(MAV_SEVERITY_INFO, f"JOB: stop {stop.index}/{self.total} at "
                                       f"{record.angle_deg:.2f} deg, error "
                                       f"{abs(record.error_deg):.2f} deg, {said}")]

    def _next(self, phi: float, t: float, out: list[MachineEvent]) -> None:
        self.index += 1
        self._watch = None
        step = self.step
        if step is None:
            self.state = JobState.DONE
            self.reference = Reference.hold(self.reference.at(t)[0], t)
            out += [PersistJob(), Say(MAV_SEVERITY_INFO, f"JOB: complete, {len(self.done)} "
                                                         f"of {self.total} stops")]
            return
        self.reference = step.reference(t)
        if isinstance(step, Dwell):
            self._watch = DwellWatch(step, t)
