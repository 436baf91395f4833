"""A job's coverage as data: every dwell stop's record, the arcs of the pipe the vehicle
swept, and the tables (CSV, Markdown) of the stops. Pure: strings in, strings out, apart
from `read_stops_csv`. The polar figure is coverage_plot.py (matplotlib is optional).

Angles are positions on the pipe in degrees, as in job files (0 on top, positive the way
the roll is positive). A stop record is what the companion knows at the trigger: the angle
it measured, the tracking error (angle - stop, degrees), the autopilot time, and the
payload's answer (e.g. "ACCEPTED image 3", "no answer").
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..job import FULL_TURN_DEG, position

STOP_COLUMNS = ("stop", "pass", "segment", "target_deg", "angle_deg", "error_deg", "t_s",
                "within_tolerance", "payload")


@dataclass(frozen=True)
class StopRecord:
    stop: int
    pass_index: int
    segment: int
    target_deg: float  # the stop's position on the pipe
    angle_deg: float  # the angle measured at the trigger (position, [0, 360))
    error_deg: float  # tracking error at the trigger, angle - stop
    t_s: float  # autopilot time of the trigger
    payload: str  # the payload's answer


def within(record: StopRecord, tolerance_deg: float) -> bool:
    return abs(record.error_deg) <= tolerance_deg


# --- covered arcs --------------------------------------------------------------------------
Arc = tuple[float, float]  # (from, to) degrees, from <= to, within [0, 360]


def merge_arcs(swept: Iterable[tuple[float, float]]) -> tuple[Arc, ...]:
    """The positions covered by arcs swept between two unwrapped angles (degrees, either
    order), as disjoint sorted arcs in [0, 360]; a sweep of a full turn covers everything."""
    pieces: list[Arc] = []
    for a, b in swept:
        lo, hi = min(a, b), max(a, b)
        if hi - lo >= FULL_TURN_DEG:
            return ((0.0, FULL_TURN_DEG),)
        start = position(lo)
        end = start + (hi - lo)
        if end <= FULL_TURN_DEG:
            pieces.append((start, end))
        else:  # over 360 (the top): two pieces
            pieces.extend([(start, FULL_TURN_DEG), (0.0, end - FULL_TURN_DEG)])
    merged: list[Arc] = []
    for lo, hi in sorted(pieces):
        if merged and lo <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
        else:
            merged.append((lo, hi))
    return tuple(merged)


def arcs_from_angles(phi_deg: Sequence[float] | np.ndarray,
                     max_step_deg: float = 5.0) -> tuple[Arc, ...]:
    """The arcs a trace of unwrapped angles (degrees, in time order) swept. A step larger
    than `max_step_deg` between two samples (a gap in the log) is not counted as swept."""
    phi = np.asarray(phi_deg, dtype=float)
    phi = phi[np.isfinite(phi)]
    if phi.size < 2:
        return ()
    steps = np.abs(np.diff(phi)) <= max_step_deg
    return merge_arcs((float(phi[i]), float(phi[i + 1])) for i in np.flatnonzero(steps))


def covered_deg(arcs: Iterable[Arc]) -> float:
    return float(sum(hi - lo for lo, hi in arcs))


# --- tables --------------------------------------------------------------------------------
def _row(r: StopRecord, tolerance_deg: float) -> list[str]:
    return [str(r.stop), str(r.pass_index), str(r.segment), f"{r.target_deg:.2f}",
            f"{r.angle_deg:.2f}", f"{r.error_deg:+.3f}", f"{r.t_s:.3f}",
            "yes" if within(r, tolerance_deg) else "no", r.payload]


def stops_csv(records: Iterable[StopRecord], tolerance_deg: float, header: bool = True) -> str:
    """The records as CSV lines, after the header line (`header`; without it, lines to
    append to a file that has one: the companion writes each stop as it is done)."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    if header:
        w.writerow(STOP_COLUMNS)
    for r in records:
        w.writerow(_row(r, tolerance_deg))
    return out.getvalue()


def stops_markdown(records: Sequence[StopRecord], tolerance_deg: float,
                   arcs: Sequence[Arc] = ()) -> str:
    """The stops as a Markdown table, after one line of totals."""
    held = sum(within(r, tolerance_deg) for r in records)
    answered = sum(not r.payload.startswith("no answer") for r in records)
    worst = max((abs(r.error_deg) for r in records), default=math.nan)
    lines = [f"{len(records)} stops, {held} within ±{tolerance_deg:g}° "
             f"(worst |e| {worst:.2f}°), {answered} payload answers, "
             f"{covered_deg(arcs):.0f}° of 360° covered", "",
             "| " + " | ".join(STOP_COLUMNS) + " |",
             "|" + "---|" * len(STOP_COLUMNS)]
    for r in records:
        cells = [c.replace("|", "\\|") for c in _row(r, tolerance_deg)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


class CoverageDataError(ValueError):
    """A stops CSV that cannot be read; the message names the line and column."""


def parse_stops_csv(text: str, source: str = "stops") -> list[StopRecord]:
    """The records of `stops_csv` read back (the `within_tolerance` column is derived)."""
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None or tuple(header) != STOP_COLUMNS:
        raise CoverageDataError(f"{source}: line 1: the header must be "
                                f"{','.join(STOP_COLUMNS)}")
    out: list[StopRecord] = []
    for n, row in enumerate(reader, start=2):
        if len(row) != len(STOP_COLUMNS):
            raise CoverageDataError(f"{source}: line {n}: {len(row)} columns, "
                                    f"expected {len(STOP_COLUMNS)}")
        values = dict(zip(STOP_COLUMNS, row, strict=True))
        numbers: list[float] = []
        for column, kind in (("stop", int), ("pass", int), ("segment", int),
                             ("target_deg", float), ("angle_deg", float),
                             ("error_deg", float), ("t_s", float)):
            try:
                number = kind(values[column])
            except ValueError:
                raise CoverageDataError(f"{source}: line {n}: {column} must be "
                                        f"{kind.__name__}, got {values[column]!r}") from None
            if not math.isfinite(number):
                raise CoverageDataError(f"{source}: line {n}: {column} must be finite")
            numbers.append(number)
        out.append(StopRecord(*numbers, values["payload"]))  # type: ignore[arg-type]
    return out


def read_stops_csv(path: str | Path) -> list[StopRecord]:
    p = Path(path)
    return parse_stops_csv(p.read_text(encoding="utf-8"), str(p))
