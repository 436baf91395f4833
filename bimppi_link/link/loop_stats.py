"""The companion's loop statistics: counters over one reporting period, and the
NAMED_VALUE_FLOATs made of them (names: protocol.CompanionValue, docs/companion.md)."""

from __future__ import annotations

from dataclasses import dataclass

from ..accounting import InputCounts
from ..protocol import COMPANION_VALUE_PREFIX, CompanionValue


class LoopStats:
    """Counters of the per-sample path over one reporting period (plus totals)."""

    __slots__ = ("age_max", "age_sum", "bad", "compute_max", "compute_sum", "computed",
                 "frames", "frames_total", "garbage", "glitches", "missed", "missed_total",
                 "samples", "samples_total", "skipped")

    def __init__(self) -> None:
        self.frames_total = 0
        self.missed_total = 0
        self.samples_total = 0
        self.garbage = 0
        self.bad = 0
        self.glitches = 0  # samples the angle tracker refused (disagreed with the gyro)
        self.skipped = 0  # samples unanswered: more queued than streams.catch_up_samples (total)
        self.reset_period()

    def reset_period(self) -> None:
        self.samples = 0
        self.frames = 0
        self.missed = 0
        self.computed = 0
        self.age_sum = 0.0
        self.age_max = 0.0
        self.compute_sum = 0.0
        self.compute_max = 0.0

    def answered(self, compute_us: float, age_ms: float) -> None:
        """One sample answered with a frame computation."""
        self.computed += 1
        self.compute_sum += compute_us
        if compute_us > self.compute_max:
            self.compute_max = compute_us
        self.age_sum += age_ms
        if age_ms > self.age_max:
            self.age_max = age_ms

    def period(self, span_s: float) -> Period:
        """The means of the period that lasted `span_s` (wall s)."""
        n = self.computed
        return Period(self.samples / max(span_s, 1e-6), self.age_sum / n if n else 0.0,
                      self.compute_sum / n if n else 0.0)


@dataclass(frozen=True, slots=True)
class Period:
    rate: float  # answered samples per second
    age_mean: float  # ms
    compute_mean: float  # us


def companion_values(stats: LoopStats, period: Period, delay_s: float | None,
                     inputs: InputCounts, texts_suppressed: int
                     ) -> tuple[tuple[str, float], ...]:
    """(name, value) of every statistic the companion reports once a second."""
    v = CompanionValue
    values: tuple[tuple[str, float], ...] = (
        (v.RATE, period.rate), (v.AGE, period.age_mean), (v.AGE_MAX, stats.age_max),
        (v.COMPUTE, period.compute_mean), (v.COMPUTE_MAX, stats.compute_max),
        (v.MISSED, float(stats.missed_total)), (v.SKIPPED, float(stats.skipped)),
        (v.GLITCHES, float(stats.glitches)), (v.DELAY, 1000.0 * (delay_s or 0.0)),
        (v.FRAMES, float(stats.frames_total)))
    values += tuple((n, float(c)) for n, c in inputs.named_values(COMPANION_VALUE_PREFIX))
    return (*values, (v.TEXTS_SUPPRESSED, float(texts_suppressed)))
