"""Run the real MAVProxy non-interactively with the bimppi module loaded, and collect what it
prints until the expected lines have appeared (or a generous deadline passes)."""

from __future__ import annotations

import contextlib
import os
import queue
import re
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import pytest

import bimppi_link

REPO = Path(bimppi_link.__file__).resolve().parents[1]
MODULE = "bimppi_link.gcs.mavproxy_bimppi"


def require_mavproxy() -> None:
    try:
        import MAVProxy  # noqa: F401
    except ModuleNotFoundError:
        pytest.skip("MAVProxy is not installed (pip install 'bimppi-link[mavproxy]')")


def run_mavproxy(master: str, commands: Sequence[str], expect: Sequence[str], cwd: Path,
                 deadline_s: float = 30.0, extra_args: Sequence[str] = ()) -> str:
    """Start MAVProxy, wait until every `expect` regular expression matched what it printed,
    then stop it."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(
        os.pathsep)
    env.pop("DISPLAY", None)
    cmd = "; ".join([f"module load {MODULE}", *commands])
    proc = subprocess.Popen(
        [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={master}", "--non-interactive",
         "--no-state", *extra_args, "--cmd", cmd],
        cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue[str] = queue.Queue()

    def reader() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line)

    threading.Thread(target=reader, daemon=True).start()
    out: list[str] = []
    end = time.monotonic() + deadline_s
    try:
        while time.monotonic() < end:
            with contextlib.suppress(queue.Empty):
                out.append(lines.get(timeout=0.2))
            text = "".join(out)
            if all(re.search(e, text) for e in expect):
                break
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    while not lines.empty():
        out.append(lines.get())
    return "".join(out)
