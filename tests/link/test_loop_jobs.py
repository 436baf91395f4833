"""Jobs in the inspection loop: the check at load, JOB_START and JOB_CONTROL through the
command path, a job flown to the end with the payload answering, the supervisor's pause
and abort, and the resume of a restarted companion."""

from __future__ import annotations

import math
from importlib import resources
from typing import Any

import pytest
import yaml

from bimppi_link import config, job, job_plan
from bimppi_link.events import Guard, PersistJob, Say, StopRecorded, TriggerPayload
from bimppi_link.inspection_loop import AttitudeSample, InspectionLoop, ResumeState, SavedJob
from bimppi_link.link import settings as companion_settings
from bimppi_link.modes import State
from bimppi_link.protocol import (
    MAV_CMD_JOB_CONTROL,
    MAV_CMD_JOB_START,
    MAV_CMD_PLAN_START,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    CopterMode,
    EchoState,
    JobControl,
    JobState,
)
from bimppi_link.supervisor import Action, Escalation, Fault

from .test_inspection_loop import INSPECT, Vehicle

TUNED = config.load("tuned")
SETTINGS = companion_settings.load()


def example(**changes: Any) -> job.JobFile:
    data = yaml.safe_load(resources.files("bimppi_link.data")
                          .joinpath("job-two-supports.yaml").read_text("utf-8"))
    data.update(changes)
    return job.from_mapping(data)


class Flier(Vehicle):
    """A vehicle on the loop's reference (perfect tracking), the payload answering each
    trigger at once (or never)."""

    def __init__(self, loop: InspectionLoop, answer: bool = True, **kw: Any) -> None:
        super().__init__(loop, **kw)
        self.answer = answer
        self.events: list[Any] = []

    def fly(self, seconds: float) -> None:
        rate = 0.0
        for _ in range(int(seconds / 0.005)):
            self.boot_ms += 5
            self.usec += 5000
            step = self.loop.attitude(AttitudeSample(self.boot_ms, self.wrapped(), rate,
                                                     self.usec))
            self.events += step.events
            if step.setpoint is not None:
                self.roll, rate = step.setpoint.ref, step.setpoint.ref_dot
            for e in step.events:
                if isinstance(e, TriggerPayload) and self.answer:
                    self.events += self.loop.payload_answer(e.stop, f"camera image {e.stop}")

    def wrapped(self) -> float:
        return math.atan2(math.sin(self.roll), math.cos(self.roll))

    def command(self, command: int, p1: float = 0.0) -> Any:
        decision, events = self.loop.command(command, p1, 0, 0, fresh=True)
        self.events += events
        return decision

    def texts(self) -> list[str]:
        return [e.text for e in self.events if isinstance(e, Say)]


def in_i(answer: bool = True) -> Flier:
    loop = InspectionLoop.build(TUNED, SETTINGS)
    f = Flier(loop, answer)
    f.request_i()
    f.sample(10)
    f.heartbeat(INSPECT)
    f.fly(TUNED.inspection.collective_ramp_s + 0.3)
    assert loop.machine.state is State.I
    f.fly(1.0)  # static again for the start guard
    return f


def test_a_job_is_checked_at_load_naming_the_segment_and_the_angle() -> None:
    paper = InspectionLoop.build(config.load("paper"), SETTINGS)
    decision = paper.load_job(example())
    # the paper's tracking bound (15 deg) does not fit between the end stops and the supports
    assert decision.result == MAV_RESULT_DENIED and decision.guard is Guard.KEEP_OUT
    assert decision.reason.startswith("keep-out: segment 0 at ")
    assert "right support" in decision.reason and "15 deg clearance" in decision.reason
    big = InspectionLoop.build(TUNED, SETTINGS).load_job(example(pipe={"diameter_m": 0.36}))
    assert big.guard is Guard.HOLD and "segment 0 at 80.0 deg" in big.reason
    loop = InspectionLoop.build(TUNED, SETTINGS)
    assert loop.load_job(example()).accepted
    assert loop.machine.job is not None and loop.machine.job.state is JobState.LOADED
    assert loop.resume_state().job == SavedJob(example(), (), JobState.LOADED)


def test_a_job_starts_from_i_only_and_flies_every_stop_to_the_end() -> None:
    loop = InspectionLoop.build(TUNED, SETTINGS)
    decision, _ = loop.command(MAV_CMD_JOB_START, 0, 0, 0, fresh=True)
    assert decision is not None and decision.guard is Guard.STATE  # not in I
    f = in_i()
    assert f.command(MAV_CMD_JOB_START).guard is Guard.JOB  # nothing loaded
    assert f.loop.load_job(example()).accepted
    assert f.command(MAV_CMD_JOB_START).accepted
    assert f.loop.machine.state is State.JOB
    assert f.loop.load_job(example()).guard is Guard.JOB  # not while it runs
    assert f.command(MAV_CMD_PLAN_START, 0).result == MAV_RESULT_TEMPORARILY_REJECTED
    f.fly(120.0)
    records = [e.record for e in f.events if isinstance(e, StopRecorded)]
    assert [r.stop for r in records] == list(range(12))
    assert all(abs(r.error_deg) <= 1.0 for r in records)
    assert [e.stop for e in f.events if isinstance(e, TriggerPayload)] == list(range(12))
    assert "JOB: complete, 12 of 12 stops" in f.texts()
    assert "JOB: stop 3/12 at 60.00 deg, error 0.00 deg, camera image 3" in f.texts()
    assert f.loop.machine.state is State.I and f.loop.machine.job.state is JobState.DONE
    assert f.loop.resume_state().job is None  # nothing left to resume
    assert any(isinstance(e, PersistJob) for e in f.events)


def test_job_control_pauses_resumes_and_aborts_and_refuses_what_it_does_not_know() -> None:
    f = in_i()
    f.loop.load_job(example())
    assert f.command(MAV_CMD_JOB_CONTROL, JobControl.PAUSE).guard is Guard.JOB  # not started
    f.command(MAV_CMD_JOB_START)
    f.fly(6.0)
    assert f.command(MAV_CMD_JOB_CONTROL, 7).guard is Guard.JOB
    assert f.command(MAV_CMD_JOB_CONTROL, math.nan).guard is Guard.JOB
    assert f.command(MAV_CMD_JOB_CONTROL, JobControl.PAUSE).accepted
    runner = f.loop.machine.job
    assert runner is not None and runner.state is JobState.PAUSED
    held = f.roll
    f.fly(3.0)
    assert f.roll == pytest.approx(held, abs=1e-9)  # the reference holds
    assert f.command(MAV_CMD_JOB_CONTROL, JobControl.RESUME).accepted
    f.fly(5.0)
    assert runner.state is JobState.RUNNING and f.roll != pytest.approx(held, abs=1e-3)
    assert f.command(MAV_CMD_JOB_CONTROL, JobControl.ABORT).accepted
    assert runner.state is JobState.ABORTED and f.loop.machine.state is State.I
    assert any(t.startswith("JOB: aborted (aborted by the operator)") for t in f.texts())
    assert f.command(MAV_CMD_JOB_CONTROL, JobControl.RESUME).guard is Guard.JOB


def test_the_supervisor_pauses_and_continues_a_job_and_its_abort_ends_it() -> None:
    f = in_i()
    f.loop.load_job(example())
    f.command(MAV_CMD_JOB_START)
    f.fly(6.0)
    machine, runner = f.loop.machine, f.loop.machine.job
    assert runner is not None
    machine.supervise(Escalation(Action.PAUSE, Fault.SAMPLES_LATE, "test"), f.loop.tel)
    assert runner.state is JobState.PAUSED and runner.paused_by_supervisor
    machine.supervise(Escalation(Action.NONE, Fault.RECOVERED, "healthy"), f.loop.tel)
    assert runner.state is JobState.RUNNING
    # an operator's pause does not end by the supervisor's recovery
    f.command(MAV_CMD_JOB_CONTROL, JobControl.PAUSE)
    machine.supervise(Escalation(Action.NONE, Fault.RECOVERED, "healthy"), f.loop.tel)
    assert runner.state is JobState.PAUSED
    f.command(MAV_CMD_JOB_CONTROL, JobControl.RESUME)
    machine.supervise(Escalation(Action.ABORT, Fault.TRACKING, "far off"), f.loop.tel)
    assert runner.state is JobState.ABORTED and machine.state is State.I


def _restarted(saved: ResumeState, roll: float) -> Flier:
    loop = InspectionLoop.build(TUNED, SETTINGS)
    loop.sysid = 7
    loop.resume_from(saved)
    f = Flier(loop, roll=roll, boot_ms=50_000)
    loop.rc_channels(1900)
    f.heartbeat(int(CopterMode.INSPECT))
    f.hold_echo()
    return f


def test_a_restarted_companion_goes_on_at_the_next_undone_stop() -> None:
    f = in_i()
    f.loop.load_job(example())
    f.command(MAV_CMD_JOB_START)
    f.fly(30.0)
    runner = f.loop.machine.job
    assert runner is not None and len(runner.done) >= 2
    done = tuple(runner.done)
    saved = f.loop.resume_state()
    assert saved.job is not None
    assert saved.job == SavedJob(example(), done, JobState.RUNNING, "", saved.job.swept)
    covered = runner.covered_deg(f.loop.tel.t)
    assert covered > 40.0  # the first segment's moves, at least 0 -> 40 deg
    phi = f.loop.tel.phi
    g = _restarted(ResumeState(7, 40_000, phi, True, None, saved.job), f.wrapped())
    g.fly(0.5)
    machine = g.loop.machine
    assert machine.state is State.JOB and machine.job is not None
    # the coverage goes on from what was covered before the restart, not from 0
    assert machine.job.covered_deg(g.loop.tel.t) >= covered
    assert any("resumed in INSPECT: job from" in t and f"next stop {len(done)} of 12" in t
               for t in g.texts())
    g.fly(120.0)
    records = [e.record for e in g.events if isinstance(e, StopRecorded)]
    assert [r.stop for r in records] == list(range(len(done), 12))  # none done twice
    assert machine.job.state is JobState.DONE


def test_a_heartbeat_while_waiting_for_the_echo_keeps_the_saved_job() -> None:
    """Finding (the e2e job test, once in ten loaded runs): the restarted companion waited
    for the autopilot's echo past its next 1 Hz HEARTBEAT, which started the adoption
    again without the saved state (taken by the first), and it resumed holding."""
    saved = SavedJob(example(), (0, 1), JobState.RUNNING)
    at = math.radians(45.0)  # between stops 2 (40) and 3 (60), no sector near
    loop = InspectionLoop.build(TUNED, SETTINGS)
    loop.sysid = 7
    loop.resume_from(ResumeState(7, 40_000, at, True, None, saved))
    g = Flier(loop, roll=at, boot_ms=50_000)
    loop.rc_channels(1900)
    for _ in range(3):  # three HEARTBEATs a second apart, no echo yet
        g.heartbeat(int(CopterMode.INSPECT))
        g.fly(1.0)
    assert any("waiting for its echo" in t for t in g.texts())
    g.hold_echo()
    g.fly(0.5)
    assert loop.machine.state is State.JOB, g.texts()
    assert any("resumed in INSPECT: job from" in t for t in g.texts()), g.texts()


def test_a_restart_inside_a_keep_out_sector_pauses_the_job_and_holds() -> None:
    saved = SavedJob(example(), (0, 1), JobState.RUNNING)
    inside = math.radians(100.0)  # in the right support's 88..118
    g = _restarted(ResumeState(7, 40_000, inside, True, None, saved), inside)
    g.fly(0.5)
    machine = g.loop.machine
    assert machine.state in (State.RAMP_IN, State.I)
    assert machine.job is not None and machine.job.state is JobState.PAUSED
    assert any(t.startswith("JOB: paused (resume refused: keep-out: resume at 100.0 deg")
               for t in g.texts())
    assert g.loop.resume_state().job.state is JobState.PAUSED


def test_a_saved_job_not_taken_over_in_inspect_is_restored_loaded_or_paused() -> None:
    loop = InspectionLoop.build(TUNED, SETTINGS)
    loop.resume_from(ResumeState(None, None, None, False, None,
                                 SavedJob(example(), (), JobState.LOADED)))
    assert loop.machine.job is not None and loop.machine.job.state is JobState.LOADED
    loop.resume_from(ResumeState(None, None, None, False, None,
                                 SavedJob(example(), (0,), JobState.RUNNING)))
    runner = loop.machine.job
    assert runner.state is JobState.PAUSED and runner.done == [0]
    assert runner.why == "the companion restarted"


def test_a_hold_and_its_end_continue_the_job_from_the_vehicle() -> None:
    f = in_i()
    f.loop.load_job(example())
    f.command(MAV_CMD_JOB_START)
    f.fly(4.0)  # into the first move, 0 -> 20 deg
    runner = f.loop.machine.job
    assert runner is not None
    move = runner.step
    f.hold_echo()
    f.fly(0.5)
    f.roll -= 0.01  # the vehicle moved a little while the autopilot held
    texts, phi = len(f.texts()), f.loop.tel.phi
    f.events += f.loop.echo(0, [0.0] * 7 + [3.0], EchoState.ACTIVE)  # the HOLD ended
    assert any(t.startswith("stream resumed after HOLD") for t in f.texts()[texts:])
    # the same move, restarted from where the vehicle is
    assert runner.step is move and runner.reference.end == move.end
    assert runner.reference.start == phi != move.start
    f.fly(0.01)
    assert f.loop.machine.state is State.JOB and runner.state is JobState.RUNNING


def test_a_stopped_stream_pauses_the_job_which_is_resumed_from_i_only() -> None:
    f = in_i()
    f.loop.load_job(example())
    f.command(MAV_CMD_JOB_START)
    f.fly(4.0)
    machine, runner = f.loop.machine, f.loop.machine.job
    assert runner is not None
    machine.supervise(Escalation(Action.STOP, Fault.ECHO_MISMATCH, "test"), f.loop.tel)
    assert machine.state is State.STOPPED and runner.state is JobState.PAUSED
    assert runner.why.startswith("stream stopped: echo mismatch")
    assert f.command(MAV_CMD_JOB_START).guard is Guard.STOPPED
    assert f.command(MAV_CMD_JOB_CONTROL, JobControl.RESUME).guard is Guard.STOPPED
    assert f.loop.resume_state().job.state is JobState.PAUSED


def test_a_saved_job_the_configuration_now_refuses_is_dropped_with_the_reason() -> None:
    loop = InspectionLoop.build(config.load("paper"), SETTINGS)  # its 15 deg bound: refused
    loop.resume_from(ResumeState(None, None, None, False, None,
                                 SavedJob(example(), (0,), JobState.RUNNING)))
    assert loop.machine.job is None
    [say] = [e for e in loop.machine.events if isinstance(e, Say)]
    assert say.text.startswith("JOB: the saved job is dropped: keep-out: segment 0 at ")


def test_a_start_checks_its_path_from_the_vehicle_against_the_envelope() -> None:
    f = in_i()
    f.loop.load_job(example())
    runner = f.loop.machine.job
    assert runner is not None and runner.check is not None
    runner.check(job_plan.resume(example(), (), 0.0, math.radians(1.5)).steps)  # flyable
    checked: list[Any] = []

    def refuse(path: Any) -> None:
        checked.append(path)
        raise job_plan.JobRefusedError("envelope", None, 123.0, "too much torque")

    runner.check = refuse
    decision = f.command(MAV_CMD_JOB_START)
    assert decision.guard is Guard.ENVELOPE
    assert decision.reason == "envelope: resume at 123.0 deg: too much torque"
    assert checked and f.loop.machine.state is State.I and runner.state is JobState.LOADED


def test_a_job_is_cleared_unless_it_runs() -> None:
    f = in_i()
    assert f.loop.clear_job().accepted  # nothing loaded: a no-op
    f.loop.load_job(example())
    f.command(MAV_CMD_JOB_START)
    f.fly(1.0)
    assert f.loop.clear_job().guard is Guard.JOB
    f.command(MAV_CMD_JOB_CONTROL, JobControl.ABORT)
    assert f.loop.clear_job().accepted
    assert f.loop.machine.job is None and f.loop.resume_state().job is None
    assert any(isinstance(e, Say) and e.text == "JOB: cleared" for e in f.loop.machine.events)
