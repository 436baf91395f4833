"""The companion's files: a per-sample CSV, a 1 Hz statistics CSV, the link's .tlog, and
stderr logging fit for journald. Rotation by size, a free-space floor, and a flush every
second, so a crash loses at most the last second.

The sample CSV format is an interface (`bimppi gcs report` reads it); docs/companion.md
describes every column. Do not change it without changing the reader.

Every sample row names the autopilot boot it belongs to (`boot`, from 1 in each companion
run): `t_s` is the autopilot's own clock, which restarts with it, so a log spanning an
autopilot restart has one boot after another, each with its own time from near zero.
"""

from __future__ import annotations

import contextlib
import logging
import logging.handlers
import os
import queue
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, ClassVar

from .disk_writer import DiskWriter

SAMPLE_HEADER = ("t_s,phi_rad,phi_ref_rad,error_rad,phi_dot_rad_s,torque_demand_nm,torque_nm,"
                 "f1_n,f2_n,f3_n,f4_n,pwm1,pwm2,pwm3,pwm4,push_n,saturated,fault,"
                 "sample_age_ms,compute_us,state,boot")
SAMPLE_COLUMNS = tuple(SAMPLE_HEADER.split(","))
# Logs written before the boot column; still read (their boots are found from t_s).
SAMPLE_COLUMNS_BEFORE_BOOT = SAMPLE_COLUMNS[:-1]
_ROW = ("%.3f,%.6f,%.6f,%.6f,%.6f,%.5f,%.5f,%.4f,%.4f,%.4f,%.4f,%d,%d,%d,%d,%.3f,%d,%d,"
        "%.3f,%.1f,%s,%d\n")
_IDLE_ROW = "%.3f,%.6f,nan,nan,%.6f,nan,nan,nan,nan,nan,nan,,,,,nan,0,0,%.3f,nan,%s,%d\n"

STATS_HEADER = ("wall_s,t_s,state,samples,rate_hz,missed,frames_sent,age_mean_ms,age_max_ms,"
                "compute_mean_us,compute_max_us,bad_samples,garbage")

log = logging.getLogger("bimppi.link")


def boot_after(boot: int, last_t: float | None, t: float) -> int:
    """The boot of a sample at autopilot time `t` that follows one at `last_t` in `boot`.

    The companion logs each autopilot time once and in order (duplicates and reordered
    samples are dropped before logging), so the clock going back means the autopilot
    restarted. The writer and the report's reader of older logs share this rule.
    """
    return boot + 1 if last_t is not None and t < last_t else boot

def under_systemd() -> bool:
    return bool(os.environ.get("INVOCATION_ID") or os.environ.get("JOURNAL_STREAM")
                or os.environ.get("NOTIFY_SOCKET"))


class _JournalFormatter(logging.Formatter):
    """`<N>message`: journald reads the priority prefix and adds its own timestamp."""

    PRIORITY: ClassVar[dict[int, int]] = {logging.DEBUG: 7, logging.INFO: 6,
                                          logging.WARNING: 4, logging.ERROR: 3,
                                          logging.CRITICAL: 2}

    def format(self, record: logging.LogRecord) -> str:
        prio = self.PRIORITY.get(record.levelno, 6)
        return f"<{prio}>{record.getMessage()}"


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever sys.stderr is when a record comes, not to the stream it was when
    the handler was made: a program run in-process (a test's captured stderr, closed
    since) must not leave a handler that fails on every later record."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, _value: Any) -> None:
        pass  # always the present sys.stderr


STDERR_BACKLOG = 1000  # log records waiting for a blocked stderr before more are dropped
STDERR_CLOSE_TIMEOUT_S = 2.0  # at exit, how long a blocked stderr may hold the process


class _HandOver(logging.handlers.QueueHandler):
    """Hands each record to the stderr thread, or drops it (and counts it) when that many
    are waiting already: a logging call on the loop thread never blocks."""

    def __init__(self, records: queue.Queue[logging.LogRecord]) -> None:
        super().__init__(records)
        self.dropped = 0

    def enqueue(self, record: logging.LogRecord) -> None:
        try:
            self.queue.put_nowait(record)
        except queue.Full:
            self.dropped += 1


class _StderrThread(logging.handlers.QueueListener):
    """Writes the handed-over records, and says how many were dropped before the next one
    (or at exit); at exit it waits for a blocked stderr only so long."""

    def __init__(self, records: queue.Queue[logging.LogRecord], hand_over: _HandOver,
                 handler: logging.Handler) -> None:
        super().__init__(records, handler)
        self.hand_over = hand_over
        self._said = 0  # of hand_over.dropped

    def handle(self, record: logging.LogRecord) -> None:
        self._say_dropped()
        super().handle(record)

    def _say_dropped(self) -> None:
        dropped = self.hand_over.dropped
        if dropped != self._said:
            super().handle(logging.makeLogRecord({
                "name": log.name, "levelno": logging.WARNING, "levelname": "WARNING",
                "msg": f"{dropped - self._said} log lines dropped: stderr was blocked"}))
            self._said = dropped

    def enqueue_sentinel(self) -> None:
        with contextlib.suppress(queue.Full):
            self.queue.put(self._sentinel, timeout=STDERR_CLOSE_TIMEOUT_S)

    def stop(self) -> None:
        self.enqueue_sentinel()
        if self._thread is not None:
            self._thread.join(STDERR_CLOSE_TIMEOUT_S)
            if not self._thread.is_alive():
                self._say_dropped()
            self._thread = None


def setup_stderr_logging(verbose: bool = False, off_thread: bool = False
                         ) -> Callable[[], None]:
    """The `bimppi` loggers to stderr (journald's format under systemd). `off_thread`
    (the companion daemon): a thread of its own writes them, as a journal that stops
    reading must not stop the loop. Returns what flushes and ends that thread (a no-op
    without one); call it before the process exits."""
    root = logging.getLogger("bimppi")
    root.handlers.clear()
    handler = _StderrHandler()
    if under_systemd():
        handler.setFormatter(_JournalFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s",
                                               "%H:%M:%S"))
    root.setLevel(logging.DEBUG if verbose else logging.INFO)
    root.propagate = False
    if not off_thread:
        root.addHandler(handler)
        return lambda: None
    records: queue.Queue[logging.LogRecord] = queue.Queue(STDERR_BACKLOG)
    hand_over = _HandOver(records)
    root.addHandler(hand_over)
    writer = _StderrThread(records, hand_over, handler)
    writer.start()
    return writer.stop


class RotatingFile:
    """One kind of log file (`prefix-YYYYmmdd-HHMMSS-N.ext`) with size rotation, a count
    limit and a free-space floor.

    Two sides. The loop's: `write()` keeps the data in memory and `flush()`, once a
    second, hands what was kept to the `DiskWriter`. The writer's: it writes, flushes,
    fsyncs, and rotates or suspends, so the loop never waits on the disk (disk_writer.py).
    The first file is opened at once, on the caller's thread, before the loop runs."""

    def __init__(self, directory: Path, prefix: str, ext: str, header: str | None,
                 max_bytes: int, keep: int, min_free_bytes: int, binary: bool = False,
                 writer: DiskWriter | None = None) -> None:
        self.dir = directory
        self.prefix, self.ext, self.header = prefix, ext, header
        self.max_bytes, self.keep, self.min_free = max_bytes, keep, min_free_bytes
        self.binary = binary
        self.writer = writer if writer is not None else DiskWriter.inline()
        self.file: IO[Any] | None = None  # the writer's (the loop only reads whether open)
        self.path: Path | None = None
        self.suspended = False  # out of disk: not writing until space returns
        self._serial = 0
        self._kept: list[Any] = []  # the loop's: written since the last flush()
        self.dir.mkdir(parents=True, exist_ok=True)
        self._open_new()

    # --- the loop's side --------------------------------------------------------------------
    def write(self, data: Any) -> None:
        if not self.suspended:  # (not `file`: the writer closes it a moment to rotate)
            self._kept.append(data)

    def flush(self) -> None:
        """Once a second: hand what was written to the writer (and, while suspended, let
        it look for free space again). Refused by a full writer, the second is lost."""
        kept, self._kept = self._kept, []
        self.writer.submit(lambda: self._write_out(kept), f"{self.prefix} log")

    def close(self) -> None:
        """The last data and the file's close, handed to the writer."""
        kept, self._kept = self._kept, []
        self.writer.submit(lambda: self._write_out(kept, last=True), f"{self.prefix} log")

    # --- the writer's side ------------------------------------------------------------------
    def _write_out(self, kept: list[Any], last: bool = False) -> None:
        if self.file is None:
            if not last and self.suspended and self._ensure_space():
                self._open_new()
            return
        if kept:
            self.file.write((b"" if self.binary else "").join(kept))
        self.file.flush()  # a crash of this process now loses nothing written
        with contextlib.suppress(OSError):
            os.fsync(self.file.fileno())  # a power loss neither
        if last:
            self._close_file()
        elif self.file.tell() >= self.max_bytes or not self._ensure_space():
            self._open_new()

    def _files(self) -> list[Path]:
        return sorted(self.dir.glob(f"{self.prefix}-*.{self.ext}"), key=lambda p: p.stat().st_mtime)

    def _open_new(self) -> None:
        self._close_file()
        if not self._ensure_space():
            return
        self._serial += 1
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.path = self.dir / f"{self.prefix}-{stamp}-{os.getpid()}-{self._serial}.{self.ext}"
        file = open(self.path, "wb" if self.binary else "w",  # noqa: SIM115
                    buffering=1 << 16, **({} if self.binary else {"encoding": "utf-8",
                                                                    "newline": "\n"}))
        if self.header is not None:
            file.write(self.header + "\n")
            file.flush()  # a reader finds the header from the start
        self.file = file
        self._prune()

    def _prune(self) -> None:
        files = self._files()
        for old in files[:max(len(files) - self.keep, 0)]:
            if old != self.path:
                old.unlink(missing_ok=True)

    def _ensure_space(self) -> bool:
        """Delete our oldest files while below the floor; False if still below."""
        while shutil.disk_usage(self.dir).free < self.min_free:
            files = [f for f in self._files() if f != self.path]
            if not files:
                if not self.suspended:
                    log.error("log dir %s below %d MB free: %s logging suspended", self.dir,
                              self.min_free >> 20, self.prefix)
                self.suspended = True
                return False
            files[0].unlink(missing_ok=True)
        if self.suspended:
            log.warning("free space back: %s logging resumed", self.prefix)
        self.suspended = False
        return True

    def _close_file(self) -> None:
        file, self.file = self.file, None
        if file is not None:
            try:
                file.flush()
                file.close()
            except OSError:
                pass


class Logs:
    """All the companion's files; every method is a no-op without a log directory."""

    def __init__(self, settings: Any, writer: DiskWriter | None = None) -> None:
        self.enabled = settings.dir is not None
        self.samples: RotatingFile | None = None
        self.stats: RotatingFile | None = None
        self.tlog: RotatingFile | None = None
        self.boot = 1  # the autopilot boot the latest sample belongs to
        self._last_t: float | None = None
        if not self.enabled:
            return
        d = Path(settings.dir)
        mb = 1 << 20
        common = {"max_bytes": int(settings.max_file_mb * mb), "keep": settings.keep_files,
                  "min_free_bytes": int(settings.min_free_mb * mb), "writer": writer}
        self.samples = RotatingFile(d, "samples", "csv", SAMPLE_HEADER, **common)
        self.stats = RotatingFile(d, "stats", "csv", STATS_HEADER, **common)
        if settings.tlog:
            self.tlog = RotatingFile(d, "link", "tlog", None, binary=True, **common)

    def sample(self, t: float, phi: float, ref: float, phi_dot: float, demand: float,
               torque: float, forces: tuple[float, ...], pwm: tuple[int, ...], push: float,
               saturated: bool, fault: bool, age_ms: float, compute_us: float,
               state: str) -> None:
        boot = self._boot_of(t)
        f = self.samples
        if f is not None and not f.suspended:  # (a row to drop is not formatted)
            f.write(_ROW % (t, phi, ref, phi - ref, phi_dot, demand, torque, forces[0],
                            forces[1], forces[2], forces[3], pwm[0], pwm[1], pwm[2], pwm[3],
                            push, saturated, fault, age_ms, compute_us, state, boot))

    def idle_sample(self, t: float, phi: float, phi_dot: float, age_ms: float,
                    state: str) -> None:
        boot = self._boot_of(t)
        f = self.samples
        if f is not None and not f.suspended:  # (a row to drop is not formatted)
            f.write(_IDLE_ROW % (t, phi, phi_dot, age_ms, state, boot))

    def _boot_of(self, t: float) -> int:
        """Counted even while logging is suspended, so a boot number always means the same."""
        boot = boot_after(self.boot, self._last_t, t)
        if boot != self.boot:
            log.info("autopilot clock went back (%.3f s -> %.3f s): sample log boot %d",
                     self._last_t, t, boot)
        self.boot, self._last_t = boot, t
        return boot

    def stats_row(self, row: str) -> None:
        if self.stats is not None:
            self.stats.write(row + "\n")

    def tlog_file(self) -> Any:
        """A file-like object for pymavlink's `logfile` (timestamped .tlog records)."""
        return _TlogProxy(self.tlog) if self.tlog is not None else None

    def flush(self) -> None:
        for f in (self.samples, self.stats, self.tlog):
            if f is not None:
                f.flush()

    def close(self) -> None:
        for f in (self.samples, self.stats, self.tlog):
            if f is not None:
                f.close()


class _TlogProxy:
    """Lets pymavlink write .tlog records into a RotatingFile that may rotate under it."""

    def __init__(self, target: RotatingFile) -> None:
        self.target = target

    def write(self, data: bytes) -> None:
        self.target.write(data)

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


def read_samples(path: str | Path) -> dict[str, list[Any]]:
    """A sample CSV as columns (floats; `state` as strings, `boot` as ints). For the demo
    and tests. A log from before the boot column gets its boots from `t_s`."""
    cols: dict[str, list[Any]] = {name: [] for name in SAMPLE_COLUMNS}
    with open(path, encoding="utf-8") as fh:
        header = tuple(fh.readline().strip().split(","))
        if header not in (SAMPLE_COLUMNS, SAMPLE_COLUMNS_BEFORE_BOOT):
            raise ValueError(f"{path}: not a companion sample log (header {header[:3]}...)")
        infer_boots = header == SAMPLE_COLUMNS_BEFORE_BOOT
        boot, last_t = 1, None
        for line in fh:
            parts = line.rstrip("\n").split(",")
            if len(parts) != len(header):
                continue  # a torn last line after a crash
            for name, value in zip(header, parts, strict=True):
                if name == "state":
                    cols[name].append(value)
                elif name == "boot":
                    cols[name].append(int(value))
                else:
                    cols[name].append(float(value) if value else float("nan"))
            if infer_boots:
                boot = boot_after(boot, last_t, cols["t_s"][-1])
                cols["boot"].append(boot)
            last_t = cols["t_s"][-1]
    return cols
