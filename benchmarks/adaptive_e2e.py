"""Issue 14's end-to-end figures: the adaptive controller on the nominal and the perturbed
SITL vehicle, `bimppi demo` repeated.

    python benchmarks/adaptive_e2e.py [--seeds 1 2 3] [--batches 3] [--fixed] [--lockstep WAIT_S]
                                      [--out DIR]

Each run is `bimppi demo --config adaptive --lockstep --seed N --json` (a separate SITL
vehicle and companion, a cold estimate), on the nominal vehicle and with
`--sitl-config sitl/configs/payload-friction2.yaml` (0.3 kg payload, friction x 2); the
seeds are flown `--batches` times, one batch after the other. Lock-step takes the host's
load out; what still differs between two runs of one seed is when the ground station's
commands reach the vehicle, and the gear's stick-slip makes that visible, so the figures
are spreads over runs. `--fixed` adds the fixed (tuned) gains, one batch.

Prints one line per run (max |e|, RMS, where the largest error was: the reference angle
and the seconds into the plan) and a summary per vehicle: mean and min-max of max |e|, and
how many runs met the issue's goal (1.0 deg nominal, 3.0 deg perturbed).
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from demo_table import run_demo

PERTURBED = Path(__file__).resolve().parent.parent / "sitl" / "configs" \
    / "payload-friction2.yaml"
GOAL_DEG = {"nominal": 1.0, "perturbed": 3.0}


def largest_error(out: Path) -> tuple[float, float] | None:
    """(reference angle deg, s into the plan) of the largest |e| in the companion's I-PLAN
    rows, or None without them."""
    files = sorted((out / "companion").glob("samples-*.csv"))
    best: tuple[float, float, float] | None = None
    start = None
    for f in files:
        with f.open(newline="") as fh:
            for row in csv.DictReader(fh):
                if row.get("state") != "I-PLAN":
                    continue
                try:
                    t, ref, e = (float(row["t_s"]), float(row["phi_ref_rad"]),
                                 float(row["error_rad"]))
                except (KeyError, ValueError):
                    continue
                if not math.isfinite(e):
                    continue
                start = t if start is None else start
                if best is None or abs(e) > best[0]:
                    best = (abs(e), math.degrees(ref), t - start)
    return None if best is None else (best[1], best[2])


def fly(config: str, vehicle: str, seed: int, lockstep: float, out: Path) -> dict[str, Any]:
    extra = ["--sitl-config", str(PERTURBED)] if vehicle == "perturbed" else []
    run = run_demo("full", config, seed, lockstep, out, extra)
    run["largest_at"] = largest_error(out)
    return run


def summary(vehicle: str, config: str, runs: list[dict[str, Any]]) -> str:
    errors = [r["max_abs_error_deg"] for r in runs if r.get("max_abs_error_deg") is not None]
    if not errors:
        return f"{vehicle} {config}: no run gave a figure"
    goal = GOAL_DEG[vehicle]
    return (f"{vehicle:9s} {config:8s} max |e| mean {statistics.mean(errors):.2f} deg "
            f"[{min(errors):.2f}, {max(errors):.2f}] over {len(errors)} runs; within "
            f"{goal:.1f} deg: {sum(e <= goal for e in errors)} of {len(runs)}; full turn "
            f"flown {sum(bool(r.get('completed')) for r in runs)} of {len(runs)}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--batches", type=int, default=3)
    p.add_argument("--fixed", action="store_true", help="also the tuned fixed gains, once")
    p.add_argument("--lockstep", type=float, default=1.0, metavar="WAIT_S")
    p.add_argument("--out", type=Path, help="keep every run's folder here")
    args = p.parse_args(argv)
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
