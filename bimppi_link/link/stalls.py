"""Stall accounting for the per-sample path: which samples took longer than a threshold,
and what the process was doing meanwhile.

The node calls `start()` when a sample arrives and `finish()` when its frame is out, and
wraps the few things that may block in `doing(label)` (a log write, a STATUSTEXT, a file
flush). For a slow sample the monitor tells apart, by two clocks:

- wall time (time.perf_counter) against this thread's CPU time (time.thread_time): CPU
  time that is not ours was spent descheduled or blocked in the kernel;
- garbage collection, from gc.callbacks (start/stop of each collection);
- the labelled activities, by wall time.

`classify` is pure; `StallMonitor` is the thin shell that reads the clocks and hooks the
collector (injectable clocks for tests). One monitor per thread: the GC hook only counts
collections that run while a sample is open, whichever thread triggered them.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

Clock = Callable[[], float]

GC = "garbage collection"
DESCHEDULED = "descheduled or blocked (not on the CPU, outside any labelled activity)"
COMPUTING = "computing (on the CPU, outside GC and the labelled activities)"


@dataclass(frozen=True, slots=True)
class Stall:
    """One sample slower than the threshold."""

    wall_s: float  # start() to finish()
    cpu_s: float  # this thread's CPU time over the same span
    gc_s: float  # wall time inside garbage collections
    gc_collections: int
    gc_generation: int  # the oldest generation collected (-1: none)
    activities: tuple[tuple[str, float], ...]  # (label, wall s), in first-use order
    cause: str  # the largest share: GC, an activity's label, DESCHEDULED or COMPUTING

    def describe(self) -> str:
        parts = [f"gc {1e3 * self.gc_s:.1f} ms ({self.gc_collections}, gen "
                 f"{self.gc_generation})" if self.gc_collections else "no gc"]
        parts += [f"{label} {1e3 * s:.1f} ms" for label, s in self.activities]
        return (f"slow sample {1e3 * self.wall_s:.1f} ms (cpu {1e3 * self.cpu_s:.1f} ms; "
                f"{', '.join(parts)}): mostly {self.cause}")


def classify(wall_s: float, cpu_s: float, gc_s: float,
             activities: tuple[tuple[str, float], ...]) -> str:
    """What took most of a sample's wall time.

    GC and the labelled activities are charged by wall time. The rest is split into CPU
    time (computing) and off-CPU time (descheduled, or blocked outside any label). A
    labelled activity may itself be off-CPU (a blocking write): it is still charged to its
    label, which is what the operator can act on.
    """
    if wall_s < 0 or cpu_s < 0 or gc_s < 0 or any(s < 0 for _, s in activities):
        raise ValueError(f"stall times must be >= 0: wall {wall_s}, cpu {cpu_s}, gc {gc_s}, "
                         f"activities {activities}")
    labelled = gc_s + sum(s for _, s in activities)
    rest = max(wall_s - labelled, 0.0)
    # CPU time inside GC/activities is unknown; assume they ran on the CPU up to their
    # length, so what is left of the CPU time belongs to the unlabelled rest
    rest_cpu = min(max(cpu_s - labelled, 0.0), rest)
    shares = [(gc_s, GC), *((s, label) for label, s in activities),
              (rest - rest_cpu, DESCHEDULED), (rest_cpu, COMPUTING)]
    return max(shares, key=lambda share: share[0])[1]


class StallMonitor:
    """start()/finish() around each sample; finish() returns a Stall for a slow one.

        monitor = StallMonitor(0.005, report=lambda s: log.warning(s.describe()))
        monitor.start()
        ...
        with monitor.doing("log write"):
            ...
        monitor.finish()
        monitor.close()  # removes the GC hook
    """

    def __init__(self, threshold_s: float, report: Callable[[Stall], None] | None = None,
                 wall: Clock = time.perf_counter, cpu: Clock = time.thread_time,
                 hook_gc: bool = True) -> None:
        if not threshold_s > 0:
            raise ValueError(f"stall threshold must be > 0 s, got {threshold_s!r}")
        self.threshold_s = threshold_s
        self.report = report
        self._wall, self._cpu = wall, cpu
        self._open = False
        self._t0 = self._c0 = 0.0
        self._gc_t0: float | None = None
        self._gc_s = 0.0
        self._gc_n = 0
        self._gc_gen = -1
        self._activities: dict[str, float] = {}
        self.samples = 0
        self.stalls = 0
        self.longest: Stall | None = None
        self._hooked = False
        if hook_gc:
            gc.callbacks.append(self._on_gc)
            self._hooked = True

    def close(self) -> None:
        if self._hooked:
            gc.callbacks.remove(self._on_gc)
            self._hooked = False

    @property
    def active(self) -> bool:
        """Between start() and finish()."""
        return self._open

    def _on_gc(self, phase: str, info: dict[str, Any]) -> None:
        if not self._open:
            return
        if phase == "start":
            self._gc_t0 = self._wall()
        elif self._gc_t0 is not None:
            self._gc_s += self._wall() - self._gc_t0
            self._gc_t0 = None
            self._gc_n += 1
            self._gc_gen = max(self._gc_gen, int(info.get("generation", -1)))

    def start(self) -> None:
        self._open = True
        self._gc_s, self._gc_n, self._gc_gen, self._gc_t0 = 0.0, 0, -1, None
        if self._activities:
            self._activities = {}
        self._t0 = self._wall()
        self._c0 = self._cpu()

    def doing(self, label: str) -> _Activity:
        """Charge the wall time of the `with` block to `label` (summed if used twice)."""
        return _Activity(self, label)

    def finish(self) -> Stall | None:
        """Close the sample; a Stall (also passed to `report`) if it was slower than the
        threshold, else None."""
        if not self._open:
            raise RuntimeError("StallMonitor.finish() without start()")
        wall_s = self._wall() - self._t0
        self._open = False
        self.samples += 1
        if wall_s <= self.threshold_s:
            return None  # the CPU clock is a system call: read only for a slow sample
        cpu_s = self._cpu() - self._c0
        activities = tuple(self._activities.items())
        stall = Stall(wall_s, max(cpu_s, 0.0), self._gc_s, self._gc_n, self._gc_gen,
                      activities, classify(wall_s, max(cpu_s, 0.0), self._gc_s, activities))
        self.stalls += 1
        if self.longest is None or wall_s > self.longest.wall_s:
            self.longest = stall
        if self.report is not None:
            self.report(stall)
        return stall


class _Activity:
    """One `with monitor.doing(label):` block. A class, not a generator context manager:
    the node enters two a sample, and a generator's set-up costs several times this."""

    __slots__ = ("_label", "_monitor", "_t0")

    def __init__(self, monitor: StallMonitor, label: str) -> None:
        self._monitor, self._label = monitor, label

    def __enter__(self) -> None:
        self._t0 = self._monitor._wall()

    def __exit__(self, *_exc: object) -> None:
        monitor = self._monitor
        acts = monitor._activities
        acts[self._label] = acts.get(self._label, 0.0) + monitor._wall() - self._t0
