"""The companion's stderr logging (link/logs.py)."""

from __future__ import annotations

import io
import logging
import sys
import threading

import pytest

from bimppi_link.link.logs import STDERR_BACKLOG, setup_stderr_logging

from .fakes import wait_for


def test_stderr_logging_follows_sys_stderr(monkeypatch: pytest.MonkeyPatch) -> None:
    """A program run in-process set the handler up while stderr was a stream that is
    closed since (a test's capture): later records go to the present stderr, no
    "--- Logging error ---"."""
    first = io.StringIO()
    monkeypatch.setattr(sys, "stderr", first)
    setup_stderr_logging()
    first.close()
    second = io.StringIO()
    monkeypatch.setattr(sys, "stderr", second)
    logging.getLogger("bimppi.link").info("after the first stream closed")
    assert "after the first stream closed" in second.getvalue()
    assert "Logging error" not in second.getvalue()
    logging.getLogger("bimppi").handlers.clear()


class _BlockedStream:
    """A stderr that does not take anything until released: a journal that stopped
    reading, a full pipe."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.entered = threading.Event()
        self.text: list[str] = []

    def write(self, text: str) -> int:
        self.entered.set()
        self.release.wait(60.0)
        self.text.append(text)
        return len(text)

    def flush(self) -> None:
        pass


def test_a_blocked_stderr_does_not_block_the_companions_logging(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """`bimppi link` logs through a thread of its own: with stderr blocked, a log call
    returns at once; past STDERR_BACKLOG waiting records they are dropped and counted, and
    said once stderr takes text again."""
    stream = _BlockedStream()
    monkeypatch.setattr(sys, "stderr", stream)
    stop = setup_stderr_logging(off_thread=True)
    log = logging.getLogger("bimppi.link")
    try:
        log.info("first line")
        assert stream.entered.wait(10.0)  # the logging thread is stuck in write()
        calls = threading.Thread(target=lambda: [log.info("line %d", i) for i in
                                                 range(STDERR_BACKLOG + 10)])
        calls.start()
        calls.join(30.0)
        assert not calls.is_alive(), "a log call blocked on stderr"
        stream.release.set()
        wait_for(lambda: any("line 998" in t for t in stream.text), timeout=30.0)
        log.info("after the drops")
    finally:
        stream.release.set()
        stop()
        logging.getLogger("bimppi").handlers.clear()
    text = "".join(stream.text)
    assert "first line" in text and "line 0" in text
    # the first line was being written: 1000 more waited, the last 10 were dropped
    assert "10 log lines dropped: stderr was blocked" in text and "line 999" in text
    assert "line 1000" not in text
    assert text.index("first line") < text.index("dropped") < text.index("after the drops")


def test_without_the_thread_logging_writes_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    stream = io.StringIO()
    monkeypatch.setattr(sys, "stderr", stream)
    stop = setup_stderr_logging()
    try:
        logging.getLogger("bimppi.link").info("in line")
        assert "in line" in stream.getvalue()
    finally:
        stop()
        logging.getLogger("bimppi").handlers.clear()
