"""The coverage figure and files of a job: a polar plot of the pipe's cross-section seen from
behind the vehicle (looking along its x axis, so positive roll turns clockwise), with the
covered arcs, the keep-out sectors and each stop where it was measured, coloured by its
angle error; beside it the stops as CSV and Markdown (coverage.py). matplotlib is the
`plot` extra; `write_coverage` is what `bimppi gcs report` calls for a job."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..job import JobFile
from ..sim.plots import require_matplotlib, save_figure
from .coverage import Arc, StopRecord, covered_deg, stops_csv, stops_markdown, within

_PIPE = "#9e9e9e"
_COVERED = "#2e7d32"
_KEEP_OUT = "#c62828"


def _theta(deg: float | np.ndarray) -> Any:
    return np.radians(deg)


def _radial_text(ax: Any, angle_deg: float, r: float, text: str, **kw: Any) -> None:
    """Text along the radius at a pipe angle, outward and never upside down."""
    screen = (90.0 - angle_deg + 180.0) % 360.0 - 180.0  # degrees CCW from east
    flip = abs(screen) > 90.0
    ax.text(_theta(angle_deg), r, text, rotation=screen + 180.0 if flip else screen,
            rotation_mode="anchor", ha="right" if flip else "left", va="center", **kw)


def coverage_figure(records: Sequence[StopRecord], arcs: Sequence[Arc], job: JobFile,
                    path: Path, dpi: int = 150) -> Path:
    plt = require_matplotlib()
    tol = job.job.dwell.tolerance_deg
    pipe_cm = job.pipe.diameter_m * 50.0  # the radius
    band = pipe_cm * 1.12  # covered arcs: a band just off the pipe's surface
    stop_r = pipe_cm * 1.35  # stops further out, labelled along the radius beyond
    outer = pipe_cm * 2.0
    fig = plt.figure(figsize=(7.6, 7.4))
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    full = np.linspace(0.0, 2 * math.pi, 361)
    ax.fill_between(full, 0.0, pipe_cm, color=_PIPE, alpha=0.35, lw=0)
    ax.plot(full, np.full_like(full, pipe_cm), color=_PIPE, lw=1.5,
            label=f"pipe, {job.pipe.diameter_m * 100:g} cm")
    for i, k in enumerate(job.keep_out):
        t = _theta(np.linspace(k.start_deg, k.start_deg + k.width_deg, 60))
        ax.fill_between(t, pipe_cm, outer, color=_KEEP_OUT, alpha=0.25, lw=0,
                        label="keep-out sector" if i == 0 else None)
        _radial_text(ax, k.start_deg + k.width_deg / 2, pipe_cm * 1.1, k.name or "keep-out",
                     color=_KEEP_OUT, fontsize=8)
    for i, (lo, hi) in enumerate(arcs):
        t = _theta(np.linspace(lo, hi, max(2, int(hi - lo) + 2)))
        ax.plot(t, np.full_like(t, band), color=_COVERED, lw=5, solid_capstyle="butt",
                label=f"covered, {covered_deg(arcs):.0f} of 360 deg" if i == 0 else None)
    if records:
        errors = np.array([r.error_deg for r in records])
        scale = max(tol, float(np.max(np.abs(errors))))
        sc = ax.scatter(_theta(np.array([r.angle_deg for r in records])),
                        np.full(len(records), stop_r), c=errors, cmap="coolwarm",
                        vmin=-scale, vmax=scale, s=60, edgecolors="k", zorder=5,
                        label="stop, where measured")
        for r in records:
            ax.plot([_theta(r.target_deg)] * 2, [band, stop_r], color="k", lw=0.6, zorder=4)
            mark = "  OUT" if not within(r, tol) else ""
            _radial_text(ax, r.angle_deg, stop_r * 1.07,
                         f"{r.stop}: {r.error_deg:+.2f}°{mark}", fontsize=7)
        bar = fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.1)
        bar.set_label(f"angle error at the trigger, deg (tolerance ±{tol:g})")
    ax.set_ylim(0.0, outer)
    ax.set_yticks([])
    ax.set_xticks(_theta(np.arange(0, 360, 30)))
    ax.set_title((job.name or "inspection job")
                 + "\ncoverage, seen from behind the vehicle (thin line: the stop's target)",
                 pad=14, fontsize=10)
    ax.legend(loc="lower left", bbox_to_anchor=(-0.18, -0.14), fontsize=8, frameon=False)
    return save_figure(fig, path, dpi)


def write_coverage(out_dir: str | Path, records: Sequence[StopRecord], arcs: Sequence[Arc],
                   job: JobFile, stem: str = "coverage", figure: bool = True) -> list[Path]:
    """`stem`.csv, `stem`.md (the stops) and `stem`.png (the figure, unless not `figure`)
    in `out_dir`; the tables are written before the figure needs matplotlib."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tol = job.job.dwell.tolerance_deg
    csv_path = out / f"{stem}.csv"
    csv_path.write_text(stops_csv(records, tol), encoding="utf-8")
    md_path = out / f"{stem}.md"
    md_path.write_text(stops_markdown(records, tol, arcs), encoding="utf-8")
    if not figure:
        return [csv_path, md_path]
    return [csv_path, md_path, coverage_figure(records, arcs, job, out / f"{stem}.png")]


def job_report(out_dir: str | Path, job_path: str | Path, stops_path: str | Path,
               phi_rad: Sequence[float] | np.ndarray, figure: bool = True) -> list[Path]:
    """What `bimppi gcs report --job FILE --stops CSV` writes beside its figures: the job
    file, the companion's stop records (coverage.STOP_COLUMNS) and the logged unwrapped
    angle of the job's rows (the report's ``phi_rad`` column) -> write_coverage."""
    from .. import job as job_file
    from .coverage import arcs_from_angles, read_stops_csv

    j = job_file.load(job_path)
    records = read_stops_csv(stops_path)
    return write_coverage(out_dir, records, arcs_from_angles(np.degrees(np.asarray(phi_rad))),
                          j, figure=figure)
