"""The job runner: references per sample that stay out of every keep-out sector, the
payload trigger at each held dwell, the stop records, timeouts, pause, resume, abort."""

from __future__ import annotations

import math
from importlib import resources
from typing import Any

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link import job, job_plan
from bimppi_link.events import PersistJob, Say, StopRecorded, TriggerPayload
from bimppi_link.job_plan import Dwell, Move
from bimppi_link.job_runner import NO_ANSWER, JobRunner
from bimppi_link.protocol import JobState
from tests.unit.test_job_plan import jobs_and_restarts

ACCEL = math.radians(10.0)
DT = 0.02


def example(**dwell: Any) -> job.JobFile:
    data = yaml.safe_load(resources.files("bimppi_link.data")
                          .joinpath("job-two-supports.yaml").read_text("utf-8"))
    data["job"]["dwell"].update(dwell)
    return job.from_mapping(data)


def started(j: job.JobFile, **kw: Any) -> tuple[JobRunner, list[Any]]:
    runner = JobRunner(j, **kw)
    return runner, runner.start(job_plan.steps(j, ACCEL), 0.0, 0.0)


def fly(runner: JobRunner, t: float, until: float, answer: bool = True,
        lag: float = 0.0) -> tuple[float, list[Any], list[float]]:
    """A vehicle on the reference (`lag` rad behind it), the payload answering at once."""
    events: list[Any] = []
    refs: list[float] = []
    while t < until and runner.state is JobState.RUNNING:
        t += DT
        ref = runner.reference.at(t)[0]
        refs.append(ref)
        phi = ref - lag
        out = runner.update(t, phi)
        events += out
        for e in out:
            if isinstance(e, TriggerPayload) and answer:
                events += runner.answer(e.stop, f"camera image {e.stop}", phi, t)
    return t, events, refs


def test_the_example_triggers_each_stop_once_in_order_and_completes() -> None:
    runner, first = started(example())
    assert isinstance(first[0], PersistJob)
    _, events, _ = fly(runner, 0.0, 600.0)
    triggers = [e for e in events if isinstance(e, TriggerPayload)]
    assert [e.stop for e in triggers] == list(range(12))
    assert [e.sequence for e in triggers] == list(range(1, 13))
    records = [e.record for e in events if isinstance(e, StopRecorded)]
    assert [r.stop for r in records] == list(range(12))
    assert [r.target_deg for r in records] == [s.angle_deg for s in job.stops(example().job)]
    assert all(abs(r.error_deg) <= 1.0 and r.payload.startswith("camera image") for r in records)
    assert runner.state is JobState.DONE and runner.done == list(range(12))
    texts = [e.text for e in events if isinstance(e, Say)]
    assert "JOB: stop 3/12 at 60.00 deg, error 0.00 deg, camera image 3" in texts
    assert texts[-1] == "JOB: complete, 12 of 12 stops"
    assert runner.covered_deg(1e9) == pytest.approx(160.0)  # 280..360 and 0..80


def test_the_trigger_waits_for_the_hold_time_within_the_tolerance() -> None:
    runner, _ = started(example(hold_s=2.0, tolerance_deg=0.5))
    first = runner.step
    assert isinstance(first, Dwell) and first.angle == 0.0
    # outside the tolerance: nothing, however long (below the timeout)
    for k in range(1, 100):
        assert runner.update(k * DT, math.radians(0.6)) == []
    t0 = 100 * DT
    events: list[Any] = []
    t = t0
    while not events:
        events = runner.update(t, math.radians(0.4))
        t += DT
    assert events == [TriggerPayload(0, 1)]
    assert t - DT - t0 == pytest.approx(2.0, abs=1.5 * DT)


def test_a_payload_that_does_not_answer_is_recorded_and_the_job_goes_on() -> None:
    runner, _ = started(example(hold_s=0.0), payload_timeout_s=3.0)
    t, events, _ = fly(runner, 0.0, 1.0, answer=False)
    assert [e for e in events if isinstance(e, TriggerPayload)] == [TriggerPayload(0, 1)]
    assert isinstance(runner.step, Dwell) and runner.waiting_for_payload
    t, events, _ = fly(runner, t, t + 3.1, answer=False)
    records = [e.record for e in events if isinstance(e, StopRecorded)]
    assert [(r.stop, r.payload) for r in records] == [(0, NO_ANSWER)]
    assert "payload no answer" in next(e.text for e in events if isinstance(e, Say))
    assert isinstance(runner.step, Move) and runner.done == [0]
    # a late answer for stop 0 changes nothing
    assert runner.answer(0, "camera image 0", 0.0, t) == []


def test_a_stop_never_held_pauses_the_job_and_a_resume_holds_it_afresh() -> None:
    runner, _ = started(example(timeout_s=2.0))
    t = 0.0
    while runner.state is JobState.RUNNING:
        t += DT
        runner.update(t, math.radians(3.0))  # 3 deg off, tolerance 1
    assert runner.state is JobState.PAUSED and "stop 0 not held" in runner.why
    assert t == pytest.approx(2.0, abs=2 * DT)
    assert runner.update(t + 1.0, 0.0) == []  # paused: nothing happens
    out = runner.resume(0.0, t + 1.0)
    assert runner.state is JobState.RUNNING and any(isinstance(e, Say) for e in out)
    _, events, _ = fly(runner, t + 1.0, t + 3.0)
    assert TriggerPayload(0, 1) in events


def test_a_pause_freezes_the_reference_and_a_resume_continues_the_move_from_the_vehicle(
) -> None:
    runner, _ = started(example(hold_s=0.0))
    t, _, _ = fly(runner, 0.0, 3.0)  # into the first move (0 -> 20 deg)
    move = runner.step
    assert isinstance(move, Move)
    frozen = runner.reference.at(t)[0]
    runner.pause(t, "operator")
    assert runner.state is JobState.PAUSED
    assert runner.reference.at(t + 10.0) == (frozen, 0.0)
    phi = frozen - math.radians(0.5)  # the vehicle lags a little
    runner.resume(phi, t + 10.0)
    ref = runner.reference
    assert (ref.start, ref.end) == (phi, move.end)
    assert ref.at(t + 10.0) == (phi, 0.0)  # no jump, from rest


def test_a_supervisor_pause_is_marked_and_an_abort_ends_the_job_holding() -> None:
    runner, _ = started(example())
    runner.pause(1.0, "late samples", by_supervisor=True)
    assert runner.paused_by_supervisor
    out = runner.abort(2.0, "operator")
    assert runner.state is JobState.ABORTED
    assert "JOB: aborted (operator), 0 of 12 stops done" in [e.text for e in out
                                                            if isinstance(e, Say)]
    assert runner.update(3.0, 0.0) == [] and runner.abort(3.0, "again") == []


def test_an_answer_while_paused_is_recorded_and_the_resume_goes_on_to_the_next_step() -> None:
    runner, _ = started(example(hold_s=0.0))
    t, events, _ = fly(runner, 0.0, 0.5, answer=False)
    assert TriggerPayload(0, 1) in events
    runner.pause(t, "operator")
    out = runner.answer(0, "camera image 0", 0.0, t)
    assert [e.record.stop for e in out if isinstance(e, StopRecorded)] == [0]
    runner.resume(0.0, t + 1.0)
    assert isinstance(runner.step, Move)


def test_the_payload_timeout_must_be_positive() -> None:
    with pytest.raises(ValueError, match="payload_timeout_s"):
        JobRunner(example(), payload_timeout_s=0.0)


@settings(max_examples=60, deadline=None)
@given(jobs_and_restarts(), st.floats(-0.01, 0.01), st.lists(st.floats(0.0, 200.0),
                                                              max_size=3))
def test_the_references_never_enter_a_keep_out_sector(case: Any, lag: float,
                                                      pauses: list[float]) -> None:
    """Random jobs in a free arc, started from a random angle by job_plan.resume, flown by
    a vehicle a little off the reference, paused and resumed at random times: every
    reference sample stays out of every sector."""
    j, phi, done = case
    try:
        path = job_plan.resume(j, done, phi, ACCEL)
    except job_plan.JobRefusedError:
        return
    runner = JobRunner(j, done)
    runner.start(path.steps, phi, 0.0)
    t, refs = 0.0, [runner.reference.at(0.0)[0]]
    for stop_at in [*sorted(pauses), 1e4]:
        t, _, more = fly(runner, t, stop_at, lag=lag)
        refs += more
        if runner.state is not JobState.RUNNING:
            break
        runner.pause(t, "test")
        runner.resume(runner.reference.at(t)[0] - lag, t)
    assert runner.state is JobState.DONE
    for ref in refs:
        assert not any(k.contains(math.degrees(ref)) for k in j.keep_out), math.degrees(ref)


def test_what_a_move_swept_before_a_pause_counts_as_covered() -> None:
    runner, _ = started(example(hold_s=0.0))
    t, _, _ = fly(runner, 0.0, 4.0)  # part of the first move
    assert isinstance(runner.step, Move)
    before = runner.covered_deg(t)
    assert before > 1.0
    runner.pause(t, "operator")
    assert runner.covered_deg(t + 5.0) == pytest.approx(before)
    phi = runner.reference.at(t)[0]
    runner.resume(phi, t + 5.0)
    assert runner.covered_deg(t + 5.0) == pytest.approx(before)
    fly(runner, t + 5.0, t + 6.0)
    assert runner.covered_deg(t + 6.0) > before


def test_a_restarted_runner_goes_on_from_the_coverage_saved_before() -> None:
    runner, _ = started(example(hold_s=0.0))
    t, _, _ = fly(runner, 0.0, 4.0)
    before = runner.covered_deg(t)
    # what the resume file keeps, given to the runner a restarted companion builds
    again = JobRunner(runner.job, runner.done, swept=runner.swept(t))
    assert again.covered_deg(0.0) == pytest.approx(before)
    assert JobRunner(runner.job, runner.done).covered_deg(0.0) == 0.0


def test_a_start_over_a_trigger_still_unanswered_triggers_the_stop_again() -> None:
    j = example(hold_s=0.0)
    runner, _ = started(j, payload_timeout_s=3.0)
    t, events, _ = fly(runner, 0.0, 0.5, answer=False)
    assert TriggerPayload(0, 1) in events and runner.waiting_for_payload
    runner.pause(t, "stream stopped")
    runner.start(job_plan.resume(j, runner.done, 0.0, ACCEL).steps, 0.0, t + 10.0)
    assert not runner.waiting_for_payload
    _, events, _ = fly(runner, t + 10.0, t + 10.5, answer=False)
    assert TriggerPayload(0, 1) in events
    assert not [e for e in events if isinstance(e, StopRecorded)]  # not an old timeout
