"""`bimppi link` with the stall monitor (bimppi_link/link/stalls.py) wrapped around its work
from outside, node.py unchanged: for gaps.py --stalls, until the node calls it itself.

    python benchmarks/instrumented_node.py STALL_LOG THRESHOLD_MS [--slow-disk MS] link ...

Two monitors, one open span each at a time: every ATTITUDE sample (_on_attitude), and every
round of the loop's periodic work (_periodic: heartbeat, stats, state file). Inside them the
things that may block are labelled: the sample log row, STATUSTEXTs, the stats report, log
flushes, the frame's send. Each slow span is one JSON line in STALL_LOG.

`--slow-disk MS` plays a busy disk (an SD card writing back): every rename, fsync and
free-space check of the process waits MS first, on whichever thread makes it.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from typing import Any

from bimppi_link.link import logs, node
from bimppi_link.link.stalls import Stall, StallMonitor


def _spanned(monitor: StallMonitor, fn: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        monitor.start()
        try:
            return fn(*args, **kwargs)
        finally:
            monitor.finish()
    return wrapper


_labelling = [False]  # a label inside a label (the stats report flushes the logs) is not
# charged twice: the outer one keeps the time


def _labelled(monitors: tuple[StallMonitor, ...], label: str,
              fn: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        active = [m for m in monitors if m.active]
        if not active or _labelling[0]:
            return fn(*args, **kwargs)
        _labelling[0] = True
        try:
            with active[0].doing(label):
                return fn(*args, **kwargs)
        finally:
            _labelling[0] = False
    return wrapper


def install(log_path: str, threshold_s: float) -> None:
    out = open(log_path, "a", buffering=1)  # noqa: SIM115 (lives as long as the process)

    def report(kind: str) -> Callable[[Stall], None]:
        def write(s: Stall) -> None:
            out.write(json.dumps({"span": kind, "wall_ms": 1e3 * s.wall_s,
                                  "cpu_ms": 1e3 * s.cpu_s, "gc_ms": 1e3 * s.gc_s,
                                  "gc_generation": s.gc_generation,
                                  "activities_ms": {k: 1e3 * v for k, v in s.activities},
                                  "cause": s.cause}) + "\n")
        return write

    sample = StallMonitor(threshold_s, report("sample"))
    periodic = StallMonitor(threshold_s, report("periodic"))
    both = (sample, periodic)
    node.Node._on_attitude = _spanned(sample, node.Node._on_attitude)  # type: ignore[method-assign]
    node.Node._periodic = _spanned(periodic, node.Node._periodic)  # type: ignore[method-assign]
    for cls, name, label in ((logs.Logs, "sample", "sample log row"),
                             (logs.Logs, "flush", "log flush"),
                             (node.Node, "_text", "statustext"),
                             (node.Node, "_report_step", "stats report"),
                             (node.Node, "_write_state_file", "state file"),
                             (node.Node, "_send_frame", "frame send")):
        setattr(cls, name, _labelled(both, label, getattr(cls, name)))


def slow_disk(delay_s: float) -> None:
    """The file-system calls a busy disk makes wait, each `delay_s` before it runs."""
    def slowed(fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            time.sleep(delay_s)
            return fn(*args, **kwargs)
        return wrapper

    os.replace = slowed(os.replace)  # type: ignore[assignment]
    os.fsync = slowed(os.fsync)  # type: ignore[assignment]
    shutil.disk_usage = slowed(shutil.disk_usage)  # type: ignore[assignment]


def main() -> int:
    log_path, threshold_ms = sys.argv[1], float(sys.argv[2])
    rest = sys.argv[3:]
    if rest[:1] == ["--slow-disk"]:
        slow_disk(float(rest[1]) / 1e3)
        rest = rest[2:]
    install(log_path, threshold_ms / 1e3)
    from bimppi_link.cli import main as cli_main

    return cli_main(rest)


if __name__ == "__main__":
    sys.exit(main())
