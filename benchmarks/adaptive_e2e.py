"""Issue 14's end-to-end figures: the adaptive controller on the nominal and the perturbed
SITL vehicle, `bimppi demo` repeated.

    python benchmarks/adaptive_e2e.py [--seeds 1 2 3] [--batches 3] [--fixed] [--lockstep WAIT_S]
                                      [--out DIR]
    python benchmarks/adaptive_e2e.py --summarize DIR [DIR ...] [--plot FILE.png]

Each run is `bimppi demo --config adaptive --lockstep --seed N --json` (a separate SITL
vehicle and companion, a cold estimate), on the nominal vehicle and with
`--sitl-config sitl/configs/payload-friction2.yaml` (0.3 kg payload, friction x 2); the
seeds are flown `--batches` times, one batch after the other. Lock-step takes the host's
load out; what still differs between two runs of one seed is when the ground station's
commands reach the vehicle, and the gear's stick-slip makes that visible, so the figures
are spreads over runs. `--fixed` adds the fixed (tuned) gains, one batch.

Prints one line per run (max |e|, RMS, where the largest error was: the reference angle
and the seconds into the plan) and a summary per vehicle: median, mean, sd and min-max of
max |e|, how many runs met the issue's goal (1.0 deg nominal, 3.0 deg perturbed), and in
which stretch of the turn their largest errors were (WHERE). `--summarize DIR [DIR ...]`
prints the summary again from the folders that earlier runs kept with `--out`, pooled,
without flying; `--plot FILE.png` draws every kept run's error against the reference angle,
a panel per vehicle, a colour per folder (to set two trees' runs side by side).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
from collections import Counter
from pathlib import Path
from typing import Any

from demo_table import run_demo

from bimppi_link.run_metrics import ROTATION_STATE, read_all_samples
from bimppi_link.sim.plots import require_matplotlib

PERTURBED = Path(__file__).resolve().parent.parent / "sitl" / "configs" \
    / "payload-friction2.yaml"
GOAL_DEG = {"nominal": 1.0, "perturbed": 3.0}
# Stretches of the turn by reference angle (deg), where the largest errors have been found:
# the first breakaway (the gear leaves rest before the reference is 6.5 deg out), slips
# before the gravity is trusted, and the switch to the gravity-compensated law near 80 deg.
WHERE = (("breakaway", 0.0, 6.5), ("early slip", 6.5, 30.0), ("switch", 76.0, 84.0))


def rotation_rows(out: Path) -> list[tuple[float, float, float]]:
    """(t s, reference rad, error rad) of the companion's ROTATION_STATE rows (the ones
    `bimppi demo` takes its max |e| over) in a run's folder, finite errors only."""
    cols = read_all_samples(out / "companion")
    return [(t, ref, e) for t, ref, e, state in
            zip(cols["t_s"], cols["phi_ref_rad"], cols["error_rad"], cols["state"],
                strict=True) if state == ROTATION_STATE and math.isfinite(e)]


def largest_at(rows: list[tuple[float, float, float]]) -> tuple[float, float] | None:
    """(reference angle deg, s into the plan) of the largest |e| in a run's rotation_rows,
    or None without them."""
    if not rows:
        return None
    t, ref, _ = max(rows, key=lambda row: abs(row[2]))  # the first of equal ones
    return math.degrees(ref), t - rows[0][0]


def fly(config: str, vehicle: str, seed: int, lockstep: float, out: Path) -> dict[str, Any]:
    """One `bimppi demo` into `out`, which must not exist yet: a companion started in a
    folder another one used reads its state file and flies warm (two of these benchmarks
    given one --out at once mixed their runs so)."""
    try:
        out.mkdir(parents=True)
    except FileExistsError:
        raise SystemExit(f"adaptive_e2e: {out} already holds a run; give --out a new "
                         "folder (a run in a used one starts from its learned load)") from None
    extra = ["--sitl-config", str(PERTURBED)] if vehicle == "perturbed" else []
    run = run_demo("full", config, seed, lockstep, out, extra)
    run["largest_at"] = largest_at(rotation_rows(out))
    return run


def stretch(reference_deg: float) -> str:
    """The WHERE stretch a reference angle (deg, the plan's; beyond 360 wraps) is in."""
    a = abs(reference_deg) % 360.0
    return next((name for name, lo, hi in WHERE if lo <= a < hi), "elsewhere")


def summary(vehicle: str, config: str, runs: list[dict[str, Any]]) -> str:
    errors = [r["max_abs_error_deg"] for r in runs if r.get("max_abs_error_deg") is not None]
    if not errors:
        return f"{vehicle} {config}: no run gave a figure"
    goal = GOAL_DEG[vehicle]
    sd = statistics.stdev(errors) if len(errors) > 1 else 0.0
    where = Counter(stretch(r["largest_at"][0]) for r in runs
                    if r.get("largest_at") is not None)
    places = ", ".join(f"{name} {where[name]}" for name in
                       [w[0] for w in WHERE] + ["elsewhere"] if name in where)
    return (f"{vehicle:9s} {config:8s} max |e| median {statistics.median(errors):.2f} deg, "
            f"mean {statistics.mean(errors):.2f} +- {sd:.2f} "
            f"[{min(errors):.2f}, {max(errors):.2f}] over {len(errors)} runs; within "
            f"{goal:.1f} deg: {sum(e <= goal for e in errors)} of {len(runs)}; full turn "
            f"flown {sum(bool(r.get('completed')) for r in runs)} of {len(runs)}; largest at: "
            f"{places or 'not known'}")


def kept_runs(dirs: list[Path]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """The runs kept by `--out` in each of `dirs` (folders CONFIG-VEHICLE-seedN-batchM with
    the demo's result.json), by (vehicle, config), in folder-name order; each with its
    rotation_rows, read once, and the folder of `dirs` it came from ("kept_in")."""
    results: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for d in dirs:
        for result in sorted(d.glob("*-*-seed*-batch*/result.json")):
            config, vehicle = result.parent.name.split("-")[:2]
            run = json.loads(result.read_text())
            run["rows"] = rotation_rows(result.parent)
            run["largest_at"] = largest_at(run["rows"])
            run["kept_in"] = d
            results.setdefault((vehicle, config), []).append(run)
    return results


def plot(kept: dict[tuple[str, str], list[dict[str, Any]]], dirs: list[Path],
         path: Path) -> Path:
    """Every kept run's error against the reference angle (kept_runs(dirs)): a panel per
    vehicle, a colour per folder of `dirs`, the goal as dashed lines."""
    plt = require_matplotlib()
    vehicles = list(GOAL_DEG)
    fig, axes = plt.subplots(len(vehicles), 1, figsize=(9.0, 6.5), sharex=True)
    for (vehicle, _config), runs in kept.items():
        ax = axes[vehicles.index(vehicle)]
        per_folder = Counter(run["kept_in"] for run in runs)
        labelled: set[Path] = set()
        for run in runs:
            d, rows = run["kept_in"], run["rows"]
            label = None if d in labelled else f"{d.name} ({per_folder[d]} runs)"
            labelled.add(d)
            ax.plot([math.degrees(ref) for _, ref, _ in rows],
                    [math.degrees(e) for _, _, e in rows], color=f"C{dirs.index(d) % 10}",
                    lw=0.6, alpha=0.6, label=label)
    for ax, vehicle in zip(axes, vehicles, strict=True):
        goal = GOAL_DEG[vehicle]
        for y in (-goal, goal):
            ax.axhline(y, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{vehicle}: e (deg)")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("reference angle (deg)")
    fig.suptitle("adaptive, end to end: the error of each lock-step run (goal dashed)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--batches", type=int, default=3)
    p.add_argument("--fixed", action="store_true", help="also the tuned fixed gains, once")
    p.add_argument("--lockstep", type=float, default=1.0, metavar="WAIT_S")
    p.add_argument("--out", type=Path, help="keep every run's folder here (a folder no "
                   "earlier run used: a companion reads the state file it finds)")
    p.add_argument("--summarize", type=Path, nargs="+", metavar="DIR",
                   help="no flights: the summary of the runs kept in these --out folders")
    p.add_argument("--plot", type=Path, metavar="FILE.png",
                   help="with --summarize: each kept run's error against the reference")
    args = p.parse_args(argv)
    if args.plot and not args.summarize:
        p.error("--plot needs --summarize (the folders whose runs it draws)")
    if args.summarize:
        missing = [str(d) for d in args.summarize if not d.is_dir()]
        if missing:
            p.error(f"--summarize: not a folder: {', '.join(missing)}")
        kept = kept_runs(args.summarize)
        if not kept:
            p.error("--summarize: no kept runs (CONFIG-VEHICLE-seedN-batchM/result.json) in "
                    + ", ".join(map(str, args.summarize)))
        for (vehicle, config), runs in kept.items():
            print(summary(vehicle, config, runs))
        if args.plot:
            print(f"plot: {plot(kept, args.summarize, args.plot)}")
        return 0
    cells = [("adaptive", args.batches)] + ([("tuned", 1)] if args.fixed else [])
    results: dict[tuple[str, str], list[dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out or Path(tmp)
        for config, batches in cells:
            for batch in range(1, batches + 1):
                for seed in args.seeds:
                    for vehicle in ("nominal", "perturbed"):
                        out = root / f"{config}-{vehicle}-seed{seed}-batch{batch}"
                        r = fly(config, vehicle, seed, args.lockstep, out)
                        results.setdefault((vehicle, config), []).append(r)
                        at = r["largest_at"]
                        where = "" if at is None else \
                            f", largest at ref {at[0]:.1f} deg, {at[1]:.1f} s into the plan"
                        print(f"{config} {vehicle} seed {seed} batch {batch}: "
                              f"{r.get('outcome')} max |e| {r.get('max_abs_error_deg')} "
                              f"RMS {r.get('rms_error_deg')}{where}", flush=True)
    for (vehicle, config), runs in results.items():
        print(summary(vehicle, config, runs))
    return 0


if __name__ == "__main__":
    sys.exit(main())
