"""Samples that queue up while the node is late (a late wake-up, a bunched send): each gets
its own frame, in order, as the contract asks (a frame for each ATTITUDE sample), up to
`streams.catch_up_samples` older than the newest and as many as fit in
`streams.catch_up_budget` of a sample period. A real node on real loopback sockets,
driven one loop round at a time, so what is queued is known exactly.

Issue 16 finding: at 400 Hz the companion skipped 34 of 23,996 samples in 60 s (the echo
none): of several queued samples it answered only the newest."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import bench_scripts
import pytest

from bimppi_link.link import settings
from bimppi_link.modes import State


def _streaming(tmp: Path, overrides: dict[str, object] | None = None) -> Any:
    """A node in I answering one sample a loop round, as bench_sample.py drives it."""
    bench = bench_scripts.load("bench_sample").Bench(str(tmp), delay_ms=10.0,
                                                     overrides=overrides)
    bench.settle()
    assert bench.node.machine.state is State.I
    return bench


# The compute-time budget never binds here, so what is answered does not depend on the
# host's speed (the budget's own tests are below and in tests/unit/test_catch_up.py).
UNBOUNDED = {"streams.catch_up_budget": 1000.0}


@pytest.fixture
def late_node(tmp_path: Path) -> Iterator[Any]:
    bench = _streaming(tmp_path, UNBOUNDED)
    yield bench
    bench.close()


def _queued_then_one_round(bench: Any, n: int) -> tuple[list[float], list[Any]]:
    """`n` samples queued at once, then one loop round: their rolls, the frames it sent."""
    rolls = [bench.send_attitude() for _ in range(n)]
    bench.node.poll_once(0.1)
    frames: list[Any] = []
    while True:
        try:
            data = bench.peer.recv(65535)
        except BlockingIOError:
            break
        frames += [m for m in bench.parser.parse_buffer(data) or []
                   if m.get_type() == "SET_ACTUATOR_CONTROL_TARGET"]
    return rolls, frames


def test_samples_queued_together_each_get_their_frame_in_order(late_node: Any) -> None:
    skipped = late_node.node.stats.skipped
    rolls, frames = _queued_then_one_round(late_node, 3)
    assert len(frames) == 3
    # Each frame answers its own sample: controls[5] is that sample's (unwrapped) roll.
    assert [f.controls[5] for f in frames] == pytest.approx(rolls, abs=1e-7)
    assert all(b.time_usec > a.time_usec for a, b in itertools.pairwise(frames))
    assert late_node.node.stats.skipped == skipped
    assert all(-1.0 <= c <= 1.0 for f in frames for c in f.controls[:4])


def test_after_a_longer_stall_only_the_newest_samples_are_answered(late_node: Any) -> None:
    """Beyond `catch_up_samples` (4) older than the newest the older frames would only
    delay the newest one's: those samples are tracked and counted as skipped."""
    skipped = late_node.node.stats.skipped
    rolls, frames = _queued_then_one_round(late_node, 8)
    assert len(frames) == 5
    assert [f.controls[5] for f in frames] == pytest.approx(rolls[3:], abs=1e-7)
    assert late_node.node.stats.skipped == skipped + 3
    # The tracker saw the skipped ones: the next sample is not a gap.
    missed = late_node.node.stats.missed_total
    _queued_then_one_round(late_node, 1)
    assert late_node.node.stats.missed_total == missed


@pytest.mark.parametrize("overrides", [{**UNBOUNDED, "streams.catch_up_samples": 0},
                                       {"streams.catch_up_budget": 0.0}],
                         ids=["no catch-up", "no time for it"])
def test_without_catch_up_only_the_newest_is_answered(tmp_path: Path,
                                                      overrides: dict[str, object]) -> None:
    bench = _streaming(tmp_path, overrides)
    try:
        skipped = bench.node.stats.skipped
        rolls, frames = _queued_then_one_round(bench, 3)
        assert [f.controls[5] for f in frames] == pytest.approx(rolls[2:], abs=1e-7)
        assert bench.node.stats.skipped == skipped + 2
    finally:
        bench.close()


def test_a_catch_up_beyond_its_range_is_refused_by_name() -> None:
    url = {"link.autopilot_url": "udpin:127.0.0.1:14550"}
    streams = settings.load(None, url).streams
    assert (streams.catch_up_samples, streams.catch_up_budget) == (4, 0.25)
    with pytest.raises(Exception, match="catch_up_samples") as err:
        settings.load(None, {**url, "streams.catch_up_samples": -1})
    assert "-1" in str(err.value)
