"""The README's end-to-end table: `bimppi demo` repeated per plan and configuration.

    python benchmarks/demo_table.py [--seeds 1 2 3] [--lockstep WAIT_S] [--markdown]

Each cell runs `bimppi demo --json` once per seed (a separate SITL vehicle and companion
each time) and reports the spread over the runs: min-max of max |e| and RMS e, how many
runs passed the demo's error bound, completed and kept contact, and the HOLDs. Lock-step
(default 1 s) takes the host's load out of the figures; what still varies from run to run
is when the ground station's commands reach the simulated vehicle.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

CELLS = (  # (plan, configuration)
    ("full", "tuned"),
    ("full", "paper"),
    ("top-bottom", "tuned"),
    ("bottom-top", "tuned"),
)


def run_demo(plan: str, config: str, seed: int, lockstep: float, out: Path,
             extra: list[str] | None = None) -> dict[str, Any]:
    """`bimppi demo --json` once (`extra`: more of its options); its JSON, or a "crashed"
    record with the end of its stderr."""
    cmd = [sys.executable, "-m", "bimppi_link", "demo", "--plan", plan, "--config", config,
           "--seed", str(seed), "--lockstep", f"{lockstep:g}", "--json", "--out", str(out),
           *(extra or [])]
    if config == "paper":
        cmd += ["--error-bound", "15"]  # its own tracking bound: the run is reported, not judged
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    try:
        return json.loads(done.stdout)
    except json.JSONDecodeError:
        return {"outcome": "crashed", "problem": done.stderr[-500:]}


def spread(values: list[float], unit: str = "°") -> str:
    if not values:
        return "n/a"
    lo, hi = min(values), max(values)
    return f"{lo:.2f}{unit}" if abs(hi - lo) < 0.005 else f"{lo:.2f}–{hi:.2f}{unit}"


def cell_row(plan: str, config: str, runs: list[dict[str, Any]]) -> str:
    n = len(runs)
    ok = [r for r in runs if r.get("outcome") != "crashed"]
    return (f"| {plan} | `{config}` | {sum(r.get('outcome') == 'passed' for r in runs)} of {n} "
            f"| {sum(bool(r.get('completed')) for r in ok)} of {n} "
            f"| {sum(bool(r.get('lost_contact')) for r in ok)} "
            f"| {spread([r['max_abs_error_deg'] for r in ok if r.get('max_abs_error_deg')])} "
            f"| {spread([r['rms_error_deg'] for r in ok if r.get('rms_error_deg')])} "
            f"| {sum(int(r.get('autopilot_holds') or 0) for r in ok)} |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--lockstep", type=float, default=1.0, metavar="WAIT_S")
    p.add_argument("--markdown", action="store_true", help="print only the table")
    args = p.parse_args(argv)
    rows = ["| plan (6°/s) | configuration | passed its bound | completed | contact lost "
            "| max \\|e\\| | RMS e | HOLDs |", "|---|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for plan, config in CELLS:
            runs = []
            for seed in args.seeds:
                out = Path(tmp) / f"{plan}-{config}-{seed}"
                r = run_demo(plan, config, seed, args.lockstep, out)
                runs.append(r)
                if not args.markdown:
                    print(f"{plan} {config} seed {seed}: {r.get('outcome')} "
                          f"max|e| {r.get('max_abs_error_deg')} rms {r.get('rms_error_deg')}",
                          file=sys.stderr, flush=True)
            rows.append(cell_row(plan, config, runs))
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
