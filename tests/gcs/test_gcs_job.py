"""`bimppi gcs job load|start|pause|resume|abort|status`: the upload's tracker (pure, real
MAVLink messages), the command line over loopback against the stand-in companion, and the
job line of the status views."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from bimppi_link import job
from bimppi_link.cli import main
from bimppi_link.data import __file__ as data_init
from bimppi_link.gcs.commands import ArgumentError, ExitCode, command_from_words, job_command
from bimppi_link.gcs.job_upload import UploadTracker
from bimppi_link.gcs.status import (
    StatusModel,
    format_status,
    job_line,
    job_lines,
    status_line,
)
from bimppi_link.job_transfer import SendCount, SendItem, encode
from bimppi_link.protocol import (
    COMPANION_COMPID,
    MAV_CMD_JOB_CONTROL,
    MAV_CMD_JOB_START,
    MAV_MISSION_TYPE_MISSION,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    CompanionValue,
    JobControl,
    JobState,
    MissionResult,
)
from bimppi_link.texts import chunks

from .mav import message
from .responder import FakeCompanion

EXAMPLE = Path(data_init).with_name("job-two-supports.yaml")
JOB = job.load(EXAMPLE)
N = len(encode(JOB))
S = 1  # the vehicle


def run(*argv: str) -> int:
    return main(["gcs", *argv])


# --- the tracker ----------------------------------------------------------------------------
def companion(name: str, *fields: Any, compid: int = COMPANION_COMPID) -> Any:
    return message(S, compid, name, *fields)


def request(seq: int) -> Any:
    return companion("mission_request_int", 255, 190, seq, MAV_MISSION_TYPE_MISSION)


def ack(result: int) -> Any:
    return companion("mission_ack", 255, 190, result, MAV_MISSION_TYPE_MISSION)


def text(words: str, severity: int = MAV_SEVERITY_WARNING) -> Any:
    return companion("statustext", severity, words.encode(), 0, 0)


def test_tracker_uploads_and_accepts() -> None:
    t = UploadTracker(JOB, S, 255)
    assert t.start(0.0) == [SendCount(N)]
    for k in range(N):
        out = t.feed(request(k), 0.1)
        assert out == [SendItem(k, t.items[k])]
    assert t.feed(ack(MissionResult.ACCEPTED), 0.2) == []
    assert t.verdict is not None and t.verdict.exit_code == ExitCode.ACCEPTED
    assert t.verdict.summary == "job load 'two supports, twelve stops' (12 stops): ACCEPTED"


def test_tracker_waits_for_the_reason_then_gives_it() -> None:
    t = UploadTracker(JOB, S, 255, grace=0.5)
    t.start(0.0)
    t.feed(text("progress, not a reason", MAV_SEVERITY_INFO), 0.05)
    t.feed(ack(MissionResult.INVALID), 0.1)
    assert t.verdict is None  # the reason may come just after the ACK
    t.feed(text("JOB_LOAD refused: keep-out: segment 1 at 272.0 deg"), 0.2)
    assert t.verdict is not None and t.verdict.exit_code == ExitCode.DENIED
    assert t.verdict.summary.endswith(": INVALID: JOB_LOAD refused: keep-out: segment 1 "
                                      "at 272.0 deg")
    late = UploadTracker(JOB, S, 255, grace=0.5)
    late.start(0.0)
    late.feed(ack(MissionResult.NO_SPACE), 0.1)
    late.poll(0.7)
    assert late.verdict is not None and late.verdict.exit_code == ExitCode.FAILED
    assert late.verdict.summary.endswith("NO_SPACE (no reason given)")


def test_tracker_ignores_what_is_not_the_companions_answer() -> None:
    t = UploadTracker(JOB, S, 255, require_signed=True)
    t.start(0.0)
    assert t.feed(request(0), 0.1) == []  # unsigned while signing: a forgery
    other = UploadTracker(JOB, S, 255)
    other.start(0.0)
    assert other.feed(companion("mission_request_int", 255, 190, 0, MAV_MISSION_TYPE_MISSION,
                                compid=1), 0.1) == []  # the autopilot's, not the companion's
    assert other.feed(companion("mission_request_int", 200, 190, 0,
                                MAV_MISSION_TYPE_MISSION), 0.1) == []  # another station's
    assert other.feed(companion("mission_request_int", 255, 190, 0, 1), 0.1) == []  # fence
    other.feed(companion("mission_ack", 255, 190, 0, 1), 0.1)
    assert other.verdict is None


def test_tracker_times_out_naming_the_step() -> None:
    t = UploadTracker(JOB, S, 255, timeout_s=1.0, retries=1)
    t.start(0.0)
    t.feed(request(0), 0.0)
    assert t.poll(1.0) == [SendItem(0, t.items[0])]
    t.poll(2.0)
    assert t.verdict is not None and t.verdict.exit_code == ExitCode.TIMEOUT
    assert t.verdict.summary.endswith(": no MISSION_REQUEST for item 1 after 2 tries, 1 s "
                                      "each from the companion")


# --- the words ------------------------------------------------------------------------------
def test_job_commands() -> None:
    assert job_command("start").command == MAV_CMD_JOB_START
    for word, control in (("pause", JobControl.PAUSE), ("resume", JobControl.RESUME),
                          ("abort", JobControl.ABORT)):
        c = command_from_words(["job", word])
        assert (c.command, c.params[0], c.label) == (MAV_CMD_JOB_CONTROL, control,
                                                     f"job {word}")
    with pytest.raises(ArgumentError, match="job: expected load, status, start, pause"):
        job_command("fly")
    with pytest.raises(ArgumentError, match=re.escape("usage: job start|pause|resume|abort")):
        command_from_words(["job"])


# --- the command line over loopback ---------------------------------------------------------
def test_job_load_uploads_every_item(capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion() as fake:
        assert run("job", "load", str(EXAMPLE), "--url", fake.url) == ExitCode.ACCEPTED
        got = list(fake.jobs)
        counts = [m for m in fake.mission if m.get_type() == "MISSION_COUNT"]
    assert "job load 'two supports, twelve stops' (12 stops): ACCEPTED" in \
        capsys.readouterr().out
    assert len(got) == 1 and got[0].job == JOB.job and got[0].pipe == JOB.pipe
    assert [(m.count, m.target_component, m.get_srcComponent()) for m in counts] == \
        [(N, COMPANION_COMPID, 190)]


def test_job_load_refused_prints_the_companions_reason(
        capsys: pytest.CaptureFixture[str]) -> None:
    reason = ("JOB_LOAD refused: envelope: segment 1 at 200.0 deg: the motors cannot hold "
              "contact at 6 deg/s with the collective 0.40")  # longer than one STATUSTEXT
    with FakeCompanion(job_policy=lambda _j: (MissionResult.INVALID, reason)) as fake:
        assert run("job", "load", str(EXAMPLE), "--url", fake.url) == ExitCode.DENIED
    assert f"(12 stops): INVALID: {reason}" in capsys.readouterr().err


def test_job_load_with_no_answer_names_the_step(capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion(job_policy=lambda _j: (None, None)) as fake:
        assert run("job", "load", str(EXAMPLE), "--url", fake.url) == ExitCode.TIMEOUT
    assert "no MISSION_ACK (after the last item) after 6 tries" in capsys.readouterr().err


def test_job_load_refuses_a_bad_file_before_sending(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(EXAMPLE.read_text().replace("stops_deg: [350,", "stops_deg: [100,"))
    with FakeCompanion() as fake:
        assert run("job", "load", str(bad), "--url", fake.url) == ExitCode.USAGE
        assert fake.mission == []
    err = capsys.readouterr().err
    assert f"job {bad}: job.segments[1].stops_deg[0]: 100 deg is not on the segment" in err


def test_job_start_pause_resume_abort_on_the_wire() -> None:
    with FakeCompanion() as fake:
        for action in ("start", "pause", "resume", "abort"):
            assert run("job", action, "--url", fake.url) == ExitCode.ACCEPTED
        sent = [(m.command, m.param1) for m in fake.received]
    assert sent == [(MAV_CMD_JOB_START, 0), (MAV_CMD_JOB_CONTROL, JobControl.PAUSE),
                    (MAV_CMD_JOB_CONTROL, JobControl.RESUME),
                    (MAV_CMD_JOB_CONTROL, JobControl.ABORT)]


RUNNING = {CompanionValue.JOB_STATE: float(JobState.RUNNING), CompanionValue.JOB_DONE: 3.0,
           CompanionValue.JOB_STOPS: 12.0, CompanionValue.JOB_COVERED: 60.0}
STOP_TEXT = "JOB: stop 3/12 at 60.02 deg, error 0.21 deg, camera image 3"


def test_job_status_prints_state_stops_coverage_and_reports(
        capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion(values=RUNNING, job_texts=(STOP_TEXT,)) as fake:
        assert run("job", "status", "--url", fake.url, "--duration", "0.8") == \
            ExitCode.ACCEPTED
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"job  RUNNING  stops 3/12  covered 60°  (last: {STOP_TEXT})"
    assert out[1] == f"  {STOP_TEXT}"


def test_job_status_of_a_companion_without_jobs(capsys: pytest.CaptureFixture[str]) -> None:
    with FakeCompanion() as fake:
        assert run("job", "status", "--url", fake.url, "--duration", "0.5") == \
            ExitCode.ACCEPTED
    assert capsys.readouterr().out.startswith("job  ? (no job state heard from the companion")


# --- the status views -----------------------------------------------------------------------
def model_with(values: dict[str, float], texts: tuple[str, ...] = ()) -> StatusModel:
    m = StatusModel()
    for name, value in values.items():
        m.feed(companion("named_value_float", 0, name.encode(), value), 1.0)
    for n, words in enumerate(texts, start=1):
        for chunk, text_id, seq in chunks(words, n):  # as the companion sends a long one
            m.feed(companion("statustext", MAV_SEVERITY_INFO, chunk, text_id, seq), 1.0)
    return m


def test_the_status_screen_has_a_job_line_only_with_a_job() -> None:
    loaded = model_with(RUNNING, (STOP_TEXT, "attitude fresh again"))
    lines = format_status(loaded, 1.5)
    assert lines[3].startswith(f"job  RUNNING  stops 3/12  covered 60°  (last: {STOP_TEXT})")
    none = model_with({CompanionValue.JOB_STATE: float(JobState.NONE)})
    assert job_line(none.status) is None
    assert not any(line.startswith("job ") for line in format_status(none, 1.5))
    assert job_lines(none.status) == ["job  none loaded"]
    done = model_with({CompanionValue.JOB_STATE: float(JobState.DONE)},
                      ("JOB: complete, 12 of 12 stops",))
    assert job_line(done.status) == ("job  DONE  stops ?/?  covered ?°  "
                                     "(last: JOB: complete, 12 of 12 stops)")
    assert " job RUNNING 3/12" in status_line(loaded, 1.5)
    assert " job " not in status_line(none, 1.5)


# --- the report -----------------------------------------------------------------------------
def stop_records() -> str:
    from bimppi_link.gcs.coverage import StopRecord, stops_csv

    records = [StopRecord(s.index, s.pass_index, s.segment, s.angle_deg,
                          job.position(s.angle_deg + 0.2), 0.2, 10.0 + s.index,
                          f"camera image {s.index}") for s in job.stops(JOB.job)]
    return stops_csv(records, JOB.job.dwell.tolerance_deg)


def test_report_with_a_job_adds_its_coverage(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from . import synthetic

    log = synthetic.write(tmp_path / "samples-1.csv")  # one full turn in I
    (tmp_path / "coverage.csv").write_text(stop_records())  # where the companion writes it
    out = tmp_path / "report"
    assert run("report", str(log), "--job", str(EXAMPLE), "--out", str(out)) == 0
    printed = capsys.readouterr().out
    for name in ("coverage.csv", "coverage.md", "coverage.png"):
        assert (out / name).is_file() and f"coverage: {out / name}" in printed
    md = (out / "coverage.md").read_text()
    assert md.startswith("12 stops, 12 within ±1°")
    assert "360° of 360° covered" in md
    assert (out / "coverage.csv").read_text() == stop_records()
    assert len((out / "coverage.png").read_bytes()) > 1000
    assert len(__import__("json").loads((out / "metrics.json").read_text())["coverage"]) == 3


def test_report_job_tables_without_plots_and_an_explicit_stops_file(tmp_path: Path) -> None:
    from . import synthetic

    log = synthetic.write(tmp_path / "samples-1.csv")
    stops = tmp_path / "elsewhere.csv"
    stops.write_text(stop_records())
    out = tmp_path / "report"
    assert run("report", str(log), "--job", str(EXAMPLE), "--stops", str(stops),
               "--out", str(out), "--no-plots") == 0
    assert sorted(p.name for p in out.iterdir()) == ["coverage.csv", "coverage.md",
                                                     "metrics.json"]


def test_report_job_errors_name_the_file(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    from . import synthetic

    log = synthetic.write(tmp_path / "samples-1.csv")
    assert run("report", str(log), "--job", str(EXAMPLE), "--no-plots") == ExitCode.ERROR
    assert f"--stops: no stop records at {tmp_path / 'coverage.csv'}" in \
        capsys.readouterr().err
    (tmp_path / "coverage.csv").write_text("stop,pass\n1,2\n")
    assert run("report", str(log), "--job", str(EXAMPLE), "--no-plots") == ExitCode.ERROR
    assert f"--stops: {tmp_path / 'coverage.csv'}: line 1: the header must be" in \
        capsys.readouterr().err
    (tmp_path / "coverage.csv").write_text(stop_records())
    bad = tmp_path / "bad.yaml"
    bad.write_text("pipe: {diameter_m: 1.0}\n")
    assert run("report", str(log), "--job", str(bad), "--no-plots") == ExitCode.ERROR
    assert f"--job {bad}: pipe.diameter_m: must be in" in capsys.readouterr().err
