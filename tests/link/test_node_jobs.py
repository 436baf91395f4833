"""A job in the node, over real sockets with the fake autopilot: the job saved as loaded
in the resume file, started from the ground station, the payload triggered at the first
stop (the camera component answering, silent, or a relay through the autopilot), the stop
recorded in the stops CSV, the resume file and the progress values."""

from __future__ import annotations

import csv
import json
import time
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from bimppi_link import job
from bimppi_link.gcs.commands import TextAssembler
from bimppi_link.inspection_loop import ResumeState, SavedJob
from bimppi_link.link import resume_file
from bimppi_link.modes import State
from bimppi_link.protocol import (
    COMPANION_COMPID,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_DO_SET_RELAY,
    MAV_CMD_IMAGE_START_CAPTURE,
    MAV_CMD_JOB_START,
    CompanionValue,
    JobState,
)

from .fakes import Gcs, wait_for
from .test_node import Harness


def _job() -> job.JobFile:
    return job.from_mapping(yaml.safe_load(resources.files("bimppi_link.data")
                                           .joinpath("job-two-supports.yaml")
                                           .read_text("utf-8")))


def _started(tmp: Path, camera_answers: bool = True, **payload: object) -> tuple[Harness, Gcs]:
    state = tmp / "state.json"
    resume_file.write(state, ResumeState(None, None, None, False, None,
                                         SavedJob(_job(), (), JobState.LOADED)))
    h = Harness(tmp, extra={"state_file": str(state),
                            **{f"payload.{k}": v for k, v in payload.items()}},
                vehicle="tuned")  # the paper's tracking bound does not fit the example
    h.ap.camera_answers = camera_answers
    gcs = Gcs(h.gcs_port)
    h.wait_static()
    ack, texts = gcs.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 2)
    assert ack is not None and ack.result == 0, texts
    wait_for(lambda: h.node.machine.state is State.I, timeout=10.0)
    h.wait_static()  # the job start's plan guards: static again after the ramp
    ack, texts = gcs.command((7, COMPANION_COMPID), MAV_CMD_JOB_START)
    assert ack is not None and ack.result == 0, texts
    return h, gcs


def _text(gcs: Gcs, start: str, timeout: float = 10.0) -> str:
    """The first STATUSTEXT (reassembled from its chunks) that starts with `start`."""
    texts = TextAssembler()
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = gcs.conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.1)
        text = None if m is None else texts.push_msg(m)
        if text is not None and text.startswith(start):
            return text
    raise AssertionError(f"no STATUSTEXT starting {start!r}")


def _saved_with_done(path: Path) -> dict[str, Any] | None:
    """The state file once it records a done stop (the disk writer writes it soon after)."""
    saved = json.loads(path.read_text()) if path.exists() else None
    return saved if saved and saved.get("job") and saved["job"]["done"] else None


def _rows(h: Harness) -> list[dict[str, Any]]:
    """The stop records so far (written off the loop thread: none until the writer ran)."""
    path = Path(h.node.settings.logs.dir) / "coverage.csv"
    return list(csv.DictReader(path.read_text().splitlines())) if path.exists() else []


def test_the_camera_is_triggered_at_a_held_stop_and_its_image_recorded(tmp_path: Path) -> None:
    h, gcs = _started(tmp_path)
    try:
        text = _text(gcs, "JOB: stop 0/12")
        assert text == "JOB: stop 0/12 at 0.00 deg, error 0.00 deg, camera image 0"
        captures = [m for m in h.ap.of_type("COMMAND_LONG")
                    if m.command == MAV_CMD_IMAGE_START_CAPTURE]
        assert [(m.target_system, m.target_component, m.param3, m.param4)
                for m in captures] == [(7, 100, 1.0, 1.0)]
        rows = wait_for(lambda: _rows(h))
        assert [(r["stop"], r["target_deg"], r["payload"], r["within_tolerance"])
                for r in rows] == [("0", "0.00", "camera image 0", "yes")]
        saved = wait_for(lambda: _saved_with_done(tmp_path / "state.json"))
        assert saved["job"]["done"] == [0] and saved["job"]["state"] == JobState.RUNNING
        seen: dict[str, float] = {}
        names = {CompanionValue.JOB_STATE, CompanionValue.JOB_DONE, CompanionValue.JOB_STOPS}
        end = time.monotonic() + 4.0
        while time.monotonic() < end and not names <= set(seen):
            m = gcs.conn.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.1)
            if m is not None:
                seen[m.name] = m.value
        assert seen[CompanionValue.JOB_STOPS] == 12.0 and seen[CompanionValue.JOB_DONE] >= 1.0
        assert seen[CompanionValue.JOB_STATE] in (JobState.RUNNING, JobState.PAUSED)
    finally:
        gcs.close()
        h.close()


def test_a_silent_camera_is_asked_again_then_the_stop_is_recorded_without_answer(
        tmp_path: Path) -> None:
    h, gcs = _started(tmp_path, camera_answers=False, retry_s=0.2, retries=2, timeout_s=1.5)
    try:
        text = _text(gcs, "JOB: stop 0/12")
        assert text.endswith("payload no answer"), text
        confirmations = [m.confirmation for m in h.ap.of_type("COMMAND_LONG")
                         if m.command == MAV_CMD_IMAGE_START_CAPTURE]
        assert confirmations == [0, 1, 2]
        assert [r["payload"] for r in wait_for(lambda: _rows(h))] == ["no answer"]
    finally:
        gcs.close()
        h.close()


def test_a_relay_payload_is_set_through_the_autopilot(tmp_path: Path) -> None:
    h, gcs = _started(tmp_path, kind="relay", relay=3)
    try:
        assert _text(gcs, "JOB: stop 0/12").endswith("relay 3 on")
        relays = [m for m in h.ap.of_type("COMMAND_LONG") if m.command == MAV_CMD_DO_SET_RELAY]
        assert [(m.target_component, m.param1, m.param2) for m in relays] == [(1, 3.0, 1.0)]
    finally:
        gcs.close()
        h.close()
