"""`bimppi sim robust`: the robustness check of sim/robust.py, as a table and a plot."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .. import config as config_mod
from .plots import PlotUnavailableError, require_matplotlib
from .robust import Uncertainty, margins_over, tracking_over


def register(ssub: argparse._SubParsersAction) -> None:
    rob = ssub.add_parser("robust", help="issue 14: worst margins and tracking over the "
                                         "angles and a stated uncertainty")
    rob.add_argument("--config", help="controller configuration (default: the paper's)")
    rob.add_argument("--fallback", action="store_true",
                     help="check the adaptive controller's fallback law (adaptive.fallback_*"
                          ", flown while the gravity is not trusted) instead of controller.*")
    rob.add_argument("--no-sim", action="store_true", help="margins only (no perimeter runs)")
    rob.add_argument("--seed", type=int, default=0)
    rob.add_argument("--json", action="store_true")
    rob.add_argument("--plot", metavar="FILE.png")
    rob.set_defaults(func=run_robust)


def _fmt(v: float) -> str:
    return "unstable" if v == -math.inf else "none" if v == math.inf else f"{v:.1f}"


def run_robust(args: argparse.Namespace) -> int:
    cfg = config_mod.load(args.config)
    if args.fallback:
        from ..adaptation import fallback_law

        cfg = fallback_law(cfg)
    unc = Uncertainty()
    margins = margins_over(cfg, unc)
    tracking = None if args.no_sim else tracking_over(cfg, unc, args.seed)
    if args.json:
        json.dump({"uncertainty": unc.describe(), "margins": margins, "tracking": tracking},
                  sys.stdout, default=str)
        sys.stdout.write("\n")
    else:
        c = cfg.controller
        print(f"controller {c.kind}" + (" (the adaptive controller's fallback law)"
                                         if args.fallback else "")
              + f", weights q11 {c.sdre.q11:g} q22 {c.sdre.q22:g} r {c.sdre.r:g} K_I "
              f"{c.integral_gain:g}, gravity feed-forward {c.gravity_feedforward}")
        print(f"uncertainty: {unc.describe()}")
        print(f"margins over {margins['points']} linearised loops "
              f"({margins['unstable']} unstable):")
        print(f"  worst phase margin {_fmt(margins['phase_margin_deg'])} deg at "
              f"{margins['worst_phase_at']}")
        print(f"  worst gain margin {_fmt(margins['gain_margin_db'])} dB at "
              f"{margins['worst_gain_at']}")
        print("  worst phase margin by angle (deg): " + ", ".join(
            f"{a:.0f}: {_fmt(v)}" for a, v in margins["phase_margin_by_angle"].items()))
        if tracking is not None:
            print(f"full perimeter at 6 deg/s, seed {args.seed}, corners of the box:")
            print(f"  {'J x':>5} {'mgr x':>6} {'mu x':>5} {'lag s':>6} {'late':>5} "
                  f"{'max |e| deg':>12} {'RMS deg':>8}")
            for r in tracking["rows"]:
                print(f"  {r['inertia_scale']:5.2f} {r['gravity_scale']:6.2f} "
                      f"{r['friction_scale']:5.1f} {r['motor_lag_s']:6.3f} "
                      f"{r['delay_steps']:5d} {r['max_abs_error_deg']:12.2f} "
                      f"{r['rms_error_deg']:8.2f}")
            w = tracking["worst"]
            print(f"  worst max |e| {w['max_abs_error_deg']:.2f} deg (nominal "
                  f"{tracking['nominal']['max_abs_error_deg']:.2f} deg)")
    if args.plot:
        try:
            out = plot_robust(margins, tracking, args.plot)
        except PlotUnavailableError as exc:
            print(f"bimppi sim robust: {exc}", file=sys.stderr)
            return 3
        print(f"figure: {out}", file=sys.stderr)
    return 0


def plot_robust(margins: dict, tracking: dict | None, path: str | Path) -> Path:
    plt = require_matplotlib()
    fig, axes = plt.subplots(1, 2 if tracking else 1, figsize=(11.0, 4.0), squeeze=False)
    ax = axes[0][0]
    by = margins["phase_margin_by_angle"]
    ax.plot(list(by), [max(v, -10.0) for v in by.values()], "o-")
    ax.axhline(30.0, color="r", ls=":", label="30 deg floor (tuning constraint)")
    ax.set_xlabel("angle (deg, 0 = top)")
    ax.set_ylabel("worst phase margin over the box (deg; -10: unstable)")
    ax.legend(fontsize=8)
    if tracking:
        ax = axes[0][1]
        rows = tracking["rows"]
        ax.bar(range(len(rows)), [r["max_abs_error_deg"] for r in rows])
        ax.set_xlabel("case (0 = nominal, then the corners: see the table)")
        ax.set_ylabel("max |e| over the perimeter (deg)")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
