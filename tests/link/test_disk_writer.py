"""The companion's file writes go through one writer thread (link/disk_writer.py): a
blocked disk never stops the frames.

Finding (gaps.py --minutes 10 --stalls 20, 400 Hz, 0.5 s of host steal): 7 of the 7 loop
spans over 20 ms were rounds of the once-a-second report, 40-59 ms each with under 1 ms of
CPU: the loop thread waited on the disk (the state file's write and rename, the logs'
flushes and free-space checks) while no frame went out. Here the disk is made to block
outright, and the node over real sockets must go on answering the fake autopilot."""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from bimppi_link.link.disk_writer import DiskWriter
from bimppi_link.link.logs import read_samples
from bimppi_link.protocol import COMPANION_COMPID, MAV_CMD_DO_SET_MODE

from .fakes import Gcs, wait_for
from .test_node import Harness


class StuckDisk:
    """Makes a file-system call wait until `release()`: a disk that does not answer."""

    def __init__(self) -> None:
        self.entered = threading.Event()
        self._release = threading.Event()
        self.threads: set[str] = set()  # the threads that were made to wait

    def wrap(self, real: Callable[..., Any]) -> Callable[..., Any]:
        def stuck(*args: Any, **kwargs: Any) -> Any:
            if not self._release.is_set():
                self.threads.add(threading.current_thread().name)
                self.entered.set()
                self._release.wait(60.0)
            return real(*args, **kwargs)
        return stuck

    def release(self) -> None:
        self._release.set()


def test_frames_go_on_while_the_disk_is_blocked(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    state = tmp_path / "state.json"
    h = Harness(tmp_path, extra={"state_file": str(state)})
    gcs = Gcs(h.gcs_port)
    disk = StuckDisk()
    try:
        h.wait_static()
        h.ap.roll = 0.05
        ack, texts = gcs.command((7, COMPANION_COMPID), MAV_CMD_DO_SET_MODE, 1, 2)
        assert ack is not None and ack.result == 0, texts
        wait_for(lambda: len(h.ap.frames) > 20)
        # the state file's rename and the logs' free-space check, both once a second
        monkeypatch.setattr(os, "replace", disk.wrap(os.replace))
        monkeypatch.setattr(shutil, "disk_usage", disk.wrap(shutil.disk_usage))
        assert disk.entered.wait(10.0), "no file write within 10 s"
        stuck_from, stuck_wall = h.node.tel.t, time.time()
        n = len(h.ap.frames)
        # two seconds of frames at 100 Hz, the disk not answering the whole time
        wait_for(lambda: len(h.ap.frames) > n + 200, timeout=30.0)
        stuck_to = h.node.tel.t
        assert disk.threads == {"disk-writer"}, disk.threads
    finally:
        disk.release()
        gcs.close()
        h.close()
    # nothing written while the disk was stuck is lost: the writer wrote it afterwards
    rows = [t for f in sorted((tmp_path / "logs").glob("samples-*.csv"))
            for t in read_samples(f)["t_s"]]
    assert sum(stuck_from < t <= stuck_to for t in rows) >= 150
    # and the state file is one handed over while it was stuck, or later
    assert json.loads(state.read_text())["wall"] >= stuck_wall


def test_jobs_run_in_the_order_handed_over() -> None:
    writer = DiskWriter()
    done: list[int] = []
    for i in range(50):
        assert writer.submit(lambda i=i: done.append(i), f"job {i}")
    assert writer.close(timeout_s=10.0)
    assert done == list(range(50))


def test_a_stuck_disk_fills_the_backlog_and_later_jobs_are_refused_and_counted() -> None:
    writer = DiskWriter(max_backlog=3)
    release = threading.Event()
    started = threading.Event()
    ran: list[str] = []

    def blocked() -> None:
        started.set()
        release.wait(30.0)
        ran.append("blocked")

    assert writer.submit(blocked, "blocked")
    assert started.wait(10.0)
    accepted = [writer.submit(lambda i=i: ran.append(str(i)), f"job {i}") for i in range(5)]
    assert accepted == [True, True, True, False, False]
    assert writer.refused == 2 and writer.backlog == 4
    assert not writer.drain(timeout_s=0.0)
    release.set()
    assert writer.close(timeout_s=10.0)
    assert ran == ["blocked", "0", "1", "2"]


def test_a_failing_job_is_counted_and_the_writer_goes_on(caplog: pytest.LogCaptureFixture
                                                          ) -> None:
    writer = DiskWriter()
    done: list[str] = []

    def fails() -> None:
        raise OSError(28, "No space left on device")

    writer.submit(fails, "state file")
    writer.submit(lambda: done.append("after"), "log")
    assert writer.close(timeout_s=10.0)
    assert done == ["after"] and writer.failed == 1
    assert "state file failed" in caplog.text


def test_a_closed_writer_refuses_and_says_what_was_not_written(
        caplog: pytest.LogCaptureFixture) -> None:
    for writer in (DiskWriter(), DiskWriter.inline()):
        assert writer.close(timeout_s=1.0)
        assert not writer.submit(lambda: None, "samples log")
        assert writer.refused == 1
    assert "samples log not written (closed)" in caplog.text


def test_close_gives_up_on_a_disk_that_stays_stuck(caplog: pytest.LogCaptureFixture) -> None:
    writer = DiskWriter()
    release = threading.Event()
    writer.submit(lambda: release.wait(30.0), "state file")
    assert not writer.close(timeout_s=0.05)
    assert "1 writes unfinished" in caplog.text
    release.set()
    assert writer.drain(timeout_s=10.0)


def test_inline_runs_at_once_on_the_callers_thread() -> None:
    writer = DiskWriter.inline()
    where: list[str] = []
    writer.submit(lambda: where.append(threading.current_thread().name), "job")
    assert where == [threading.current_thread().name]


def test_a_backlog_below_one_is_refused() -> None:
    with pytest.raises(ValueError, match="backlog must be >= 1"):
        DiskWriter(max_backlog=0)


def test_the_writer_thread_is_started_only_by_a_job() -> None:
    before = {t.name for t in threading.enumerate()}
    writer = DiskWriter(name="idle-writer")
    assert "idle-writer" not in {t.name for t in threading.enumerate()} - before
    writer.close(timeout_s=1.0)
