"""A warm plan against a cold one, end to end: the learned load kept across entries into I.

    python benchmarks/warm_start.py [--seeds 1 2 3] [--sitl-config FILE] [--lockstep WAIT_S]
                                    [--out DIR]

One session per seed, `bimppi demo`'s pieces (the SITL vehicle in lock-step, the companion
with data/adaptive.yaml, adaptive.keep_across_entries on, the ground station), three full
perimeters at 6 deg/s from the top, each entry into I from N and back to N after it:

1. cold: the companion's first plan (nothing learned);
2. warm: I left and entered again, the estimate kept (learned.py);
3. reset: I left, `estimate reset` (MAV_CMD_ESTIMATE_RESET), I entered again: cold again,
   on the same vehicle at the same place, so 2 against 3 is the warm start alone.

Prints max |e| and RMS e of each plan's I-PLAN rows (the companion's samples log), per seed,
and when in the plan the largest error was (s from its start). `--out` keeps the logs.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from bimppi_link.demo_scenario import scenario
from bimppi_link.gcs.commands import estimate_command
from bimppi_link.harness import NODE, Session
from bimppi_link.protocol import MAV_RESULT_ACCEPTED, PlanKind, Regime

PLANS = ("cold", "warm", "reset")
RATE_DEG_S = 6.0


def three_entries_scenario() -> dict[str, Any]:
    """The demo's full-perimeter scenario with its collective steps once per entry."""
    s = scenario("full")
    s["steps"] = s["steps"] * len(PLANS)
    return s


def fly(s: Session, reset_first: bool) -> str:
    """N -> I -> one full perimeter -> N; '' or what went wrong."""
    if reset_first:
        result, texts = s.gcs.command(NODE, estimate_command("reset"))
        if result != MAV_RESULT_ACCEPTED:
            return f"estimate reset refused: {texts[-1] if texts else result}"
    since = time.monotonic()
    ok, why = s.start_plan(int(PlanKind.FULL_PERIMETER), RATE_DEG_S)
    if not ok:
        return why
    if s.gcs.wait_text_sim(NODE, "PLAN: full complete", 360.0 / RATE_DEG_S + 30.0,
                           since) is None:
        return "the plan did not complete"
    result, why = s.request_regime(Regime.N, timeout=s.wall(10))
    if result != MAV_RESULT_ACCEPTED or not s.wait_regime(Regime.N, s.wall(10)):
        return f"back to N failed: {why}"
    return ""


def plan_errors(log_dir: Path) -> list[list[tuple[float, float]]]:
    """(s since the plan's start, phi - ref in deg) of the I-PLAN rows of the companion's
    samples log, one list per plan."""
    plans: list[list[tuple[float, float]]] = []
    previous, start = "", 0.0
    for path in sorted(log_dir.glob("samples-*.csv")):
        with path.open(encoding="utf-8") as f:
            for row in csv.DictReader(f):
                state, t = row["state"], float(row["t_s"])
                if state == "I-PLAN":
                    if previous != "I-PLAN":
                        plans.append([])
                        start = t
                    error = float(row["error_rad"])
                    if math.isfinite(error):
                        plans[-1].append((t - start, math.degrees(error)))
                previous = state
    return plans


def run(seed: int, sitl_config: Path | None, lockstep: float, out: Path) -> dict[str, Any]:
    scen = out / "scenario.yaml"
    out.mkdir(parents=True, exist_ok=True)
    scen.write_text(yaml.safe_dump(three_entries_scenario(), sort_keys=False), "utf-8")
    vehicle = out / "warm.yaml"
    vehicle.write_text(yaml.safe_dump({"extends": "adaptive",
                                       "adaptive": {"keep_across_entries": True}}), "utf-8")
    s = Session(out / "run", scenario=scen, seed=seed, speedup=2.0,
                vehicle_config=str(vehicle), sitl_config=sitl_config, lockstep_s=lockstep)
    problem = ""
    try:
        for name in PLANS:
            problem = fly(s, reset_first=name == "reset")
            if problem:
                problem = f"{name}: {problem}"
                break
    finally:
        s.close()
    errors = plan_errors(s.log_dir)
    result: dict[str, Any] = {"seed": seed, "problem": problem}
    for name, rows in zip(PLANS, errors, strict=False):
        t_max, e_max = max(rows, key=lambda r: abs(r[1]))
        result[name] = (abs(e_max), math.sqrt(sum(e * e for _, e in rows) / len(rows)), t_max)
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--sitl-config", type=Path, default=None,
                    help="the SITL vehicle (e.g. sitl/configs/payload-friction2.yaml)")
    ap.add_argument("--lockstep", type=float, default=1.0, metavar="WAIT_S")
    ap.add_argument("--out", type=Path, default=None, help="keep the runs' logs here")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="warm-start-") as tmp:
        for seed in args.seeds:
            r = run(seed, args.sitl_config, args.lockstep,
                    (args.out or Path(tmp)) / f"seed{seed}")
            cells = "  ".join(f"{name} {r[name][0]:.2f}/{r[name][1]:.2f} deg (at "
                              f"{r[name][2]:.1f} s)" if name in r else f"{name} -"
                              for name in PLANS)
            print(f"seed {seed}: max|e|/RMS  {cells}" + (f"  ({r['problem']})"
                                                         if r["problem"] else ""))
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
