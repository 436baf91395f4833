"""The companion's file writes, on one thread of their own, so the loop thread never waits
on a disk.

Why: a write, a rename or a free-space check can block for tens of ms when the disk is
busy (an SD card on the Pi; ext4 allocating a renamed file's blocks at once). On the
loop thread that was a gap between frames: a 10-minute run at 400 Hz had seven of them,
40-59 ms long with under 1 ms of CPU, each a round of the once-a-second report that wrote
the state file and flushed the logs (docs/performance.md, "Stalls").

The loop hands each write over as a job (a callable) and goes on; the writer runs them
one after another, in the order they came, so a later state file always replaces an
earlier one. The backlog is bounded: when the disk stays blocked that long, new jobs are
refused and counted (the caller drops what it had to write) rather than the companion
growing without end. `inline()` runs each job at once, on the caller's thread: for the
offline tools and the unit tests of the files themselves.
"""

from __future__ import annotations

import collections
import logging
import threading
from collections.abc import Callable

log = logging.getLogger("bimppi.link")

Job = Callable[[], None]

MAX_BACKLOG = 64  # jobs: the report hands over about four a second, so 16 s of a stuck disk


class DiskWriter:
    """Runs jobs in order on one daemon thread, started with the first job.

        writer = DiskWriter()
        writer.submit(lambda: path.write_text("..."), "state file")
        writer.close(timeout_s=2.0)  # waits for what was handed over
    """

    def __init__(self, max_backlog: int = MAX_BACKLOG, threaded: bool = True,
                 name: str = "disk-writer") -> None:
        if max_backlog < 1:
            raise ValueError(f"disk writer backlog must be >= 1 job, got {max_backlog!r}")
        self.max_backlog = max_backlog
        self.threaded = threaded
        self.name = name
        self.refused = 0  # jobs not run: the backlog was full
        self.failed = 0  # jobs that raised
        self._jobs: collections.deque[tuple[Job, str]] = collections.deque()
        self._busy = False  # a job taken off the queue and not yet finished
        self._cond = threading.Condition()
        self._closed = False
        self._thread: threading.Thread | None = None

    @classmethod
    def inline(cls) -> DiskWriter:
        """A writer that runs every job at once, on the caller's thread."""
        return cls(threaded=False)

    def submit(self, job: Job, what: str) -> bool:
        """Hand `job` over (`what` names it in a log line if it fails). False if it was
        refused: the writer is closed or its backlog is full."""
        if not self.threaded:
            if self._closed:
                return self._refuse(what, "closed")
            self._run(job, what)
            return True
        with self._cond:
            if self._closed:
                return self._refuse(what, "closed")
            if len(self._jobs) >= self.max_backlog:
                return self._refuse(what, f"{self.max_backlog} writes waiting for the disk")
            self._jobs.append((job, what))
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, daemon=True, name=self.name)
                self._thread.start()
            self._cond.notify()
        return True

    @property
    def backlog(self) -> int:
        """Jobs handed over and not finished."""
        with self._cond:
            return len(self._jobs) + self._busy

    def drain(self, timeout_s: float) -> bool:
        """Wait until every job handed over so far has run; False if `timeout_s` passed
        first (the disk is still blocked)."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._jobs and not self._busy, timeout_s)

    def close(self, timeout_s: float) -> bool:
        """Refuse new jobs, then wait up to `timeout_s` for the ones handed over. False
        (and an error logged) if some did not run in time: their data is lost."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        if self.drain(timeout_s):
            return True
        log.error("disk writer: %d writes unfinished after %.1f s: the disk is blocked, "
                  "they are lost", self.backlog, timeout_s)
        return False

    def _refuse(self, what: str, why: str) -> bool:
        self.refused += 1
        if self.refused == 1 or self.refused % 100 == 0:
            log.error("disk writer: %s not written (%s); %d writes lost so far", what, why,
                      self.refused)
        return False

    def _run(self, job: Job, what: str) -> None:
        try:
            job()
        except Exception:  # a write must never end the writer, nor the loop
            self.failed += 1
            log.exception("disk writer: %s failed", what)

    def _work(self) -> None:
        while True:
            with self._cond:
                while not self._jobs:
                    if self._closed:
                        return
                    self._cond.wait()
                job, what = self._jobs.popleft()
                self._busy = True
            try:
                self._run(job, what)
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()
