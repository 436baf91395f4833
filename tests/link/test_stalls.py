"""The stall monitor: slow samples and what they were spent on (injected clocks, the real
garbage collector's callbacks)."""

from __future__ import annotations

import gc
from collections.abc import Iterator

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bimppi_link.link.stalls import COMPUTING, DESCHEDULED, GC, Stall, StallMonitor, classify


class Clocks:
    """A wall clock and a CPU clock the test moves by hand."""

    def __init__(self) -> None:
        self.wall = 100.0
        self.cpu = 7.0

    def advance(self, wall_s: float, cpu_s: float) -> None:
        self.wall += wall_s
        self.cpu += cpu_s


@pytest.fixture
def clocks() -> Clocks:
    return Clocks()


@pytest.fixture
def monitor(clocks: Clocks) -> Iterator[StallMonitor]:
    m = StallMonitor(0.005, wall=lambda: clocks.wall, cpu=lambda: clocks.cpu)
    yield m
    m.close()


def test_a_fast_sample_is_no_stall(monitor: StallMonitor, clocks: Clocks) -> None:
    assert not monitor.active
    monitor.start()
    assert monitor.active
    clocks.advance(0.004, 0.004)
    assert monitor.finish() is None
    assert not monitor.active
    assert (monitor.samples, monitor.stalls, monitor.longest) == (1, 0, None)


def test_a_fast_sample_reads_the_cpu_clock_once(clocks: Clocks) -> None:
    """The CPU clock is a system call: a fast sample reads it at start() only, a slow one
    again at finish()."""
    reads: list[float] = []

    def cpu() -> float:
        reads.append(clocks.cpu)
        return clocks.cpu

    m = StallMonitor(0.005, wall=lambda: clocks.wall, cpu=cpu, hook_gc=False)
    m.start()
    clocks.advance(0.004, 0.004)
    assert m.finish() is None and len(reads) == 1
    m.start()
    clocks.advance(0.006, 0.001)
    stall = m.finish()
    assert stall is not None and len(reads) == 3 and stall.cpu_s == pytest.approx(0.001)


def test_a_label_inside_a_label_charges_both(monitor: StallMonitor, clocks: Clocks) -> None:
    monitor.start()
    with monitor.doing("stats"):
        clocks.advance(0.002, 0.002)
        with monitor.doing("flush"):
            clocks.advance(0.010, 0.0)
        with monitor.doing("flush"):
            clocks.advance(0.001, 0.0)
    stall = monitor.finish()
    assert stall is not None
    assert dict(stall.activities) == pytest.approx({"stats": 0.013, "flush": 0.011})


def test_off_cpu_time_is_descheduled(monitor: StallMonitor, clocks: Clocks) -> None:
    monitor.start()
    clocks.advance(0.020, 0.001)
    stall = monitor.finish()
    assert stall is not None
    assert stall.cause == DESCHEDULED
    assert stall.wall_s == pytest.approx(0.020) and stall.cpu_s == pytest.approx(0.001)


def test_on_cpu_time_is_computing(monitor: StallMonitor, clocks: Clocks) -> None:
    monitor.start()
    clocks.advance(0.020, 0.019)
    stall = monitor.finish()
    assert stall is not None and stall.cause == COMPUTING


def test_a_labelled_blocking_write_is_charged_to_its_label(monitor: StallMonitor,
                                                           clocks: Clocks) -> None:
    monitor.start()
    clocks.advance(0.001, 0.001)
    with monitor.doing("log write"):
        clocks.advance(0.015, 0.0002)  # blocked in write(2): off the CPU
    with monitor.doing("text"):
        clocks.advance(0.002, 0.002)
    stall = monitor.finish()
    assert stall is not None and stall.cause == "log write"
    assert dict(stall.activities) == pytest.approx({"log write": 0.015, "text": 0.002})
    assert "log write 15.0 ms" in stall.describe()


def test_a_real_collection_inside_a_sample_is_charged_to_gc(clocks: Clocks) -> None:
    def slow_gc(phase: str, info: dict) -> None:  # runs before the monitor's own hook
        if phase == "stop":
            clocks.advance(0.030, 0.030)

    gc.callbacks.append(slow_gc)
    reported: list[Stall] = []
    monitor = StallMonitor(0.005, reported.append, wall=lambda: clocks.wall,
                           cpu=lambda: clocks.cpu)
    try:
        gc.collect()  # outside a sample: not counted
        monitor.start()
        gc.collect()
        stall = monitor.finish()
    finally:
        monitor.close()
        gc.callbacks.remove(slow_gc)
    assert stall is not None and reported == [stall]
    assert stall.cause == GC
    assert stall.gc_collections == 1 and stall.gc_generation == 2
    assert stall.gc_s == pytest.approx(0.030)
    assert monitor.longest is stall


def test_close_removes_the_gc_hook(clocks: Clocks) -> None:
    m = StallMonitor(0.005, wall=lambda: clocks.wall, cpu=lambda: clocks.cpu)
    assert m._on_gc in gc.callbacks
    m.close()
    m.close()
    assert m._on_gc not in gc.callbacks


def test_the_longest_stall_is_kept(monitor: StallMonitor, clocks: Clocks) -> None:
    for wall in (0.010, 0.040, 0.020):
        monitor.start()
        clocks.advance(wall, 0.0)
        monitor.finish()
    assert monitor.stalls == 3
    assert monitor.longest is not None and monitor.longest.wall_s == pytest.approx(0.040)


def test_bad_use_is_refused(clocks: Clocks) -> None:
    with pytest.raises(ValueError, match="threshold"):
        StallMonitor(0.0, hook_gc=False)
    m = StallMonitor(0.005, hook_gc=False)
    with pytest.raises(RuntimeError, match="without start"):
        m.finish()
    with pytest.raises(ValueError, match=">= 0"):
        classify(-1.0, 0.0, 0.0, ())


durations = st.floats(0.0, 1.0, allow_nan=False)


@given(wall=durations, cpu=durations, gc_s=durations,
       acts=st.lists(st.tuples(st.sampled_from(["log", "text", "write"]), durations),
                     max_size=3, unique_by=lambda a: a[0]))
def test_whatever_takes_more_than_half_the_sample_is_its_cause(
        wall: float, cpu: float, gc_s: float, acts: list[tuple[str, float]]) -> None:
    labelled = gc_s + sum(s for _, s in acts)
    wall = max(wall, labelled)  # the parts fit in the sample
    cause = classify(wall, min(cpu, wall), gc_s, tuple(acts))
    assert cause in {GC, DESCHEDULED, COMPUTING, *(label for label, _ in acts)}
    if gc_s > wall / 2:
        assert cause == GC
    for label, s in acts:
        if s > wall / 2:
            assert cause == label
