"""The companion's stderr logging (link/logs.py)."""

from __future__ import annotations

import io
import logging
import sys

import pytest

from bimppi_link.link.logs import setup_stderr_logging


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
