"""The paper's two simulations: regulation (section 4.3, Fig. 5) and tracking (6.1, Fig. 10)."""

from __future__ import annotations

import math
from dataclasses import replace

from ..config import Config
from .engine import SimOptions, SimResult, constant_reference, ramp_reference, simulate
from .metrics import regulation_metrics, tracking_metrics

REGULATE_CONTROLLERS = ("sdre", "integral_sdre", "servo_sdre")
TRACK_CONTROLLERS = ("sdre", "integral_sdre", "servo_sdre", "pid")

REGULATE_DEFAULTS = SimOptions(dt=0.001, duration=10.0, seed=0, phi0=0.3)
# The experiment: phi_ref = a t from the top, one full turn, at the companion's 200 Hz.
TRACK_RATE_DEG_S = 6.0
TRACK_DEFAULTS = SimOptions(dt=0.005, duration=60.0, seed=0, phi0=0.0)
# Before a plan starts the companion holds the vehicle at its angle (entry into I, collective
# ramp): by then the integrator carries the steady part of the disturbance. The settle phase
# models that hold; metrics cover the turn only. 0 starts the turn with the integrator empty.
TRACK_SETTLE_S = 3.0


def regulate(cfg: Config, opts: SimOptions = REGULATE_DEFAULTS,
             controllers: tuple[str, ...] = REGULATE_CONTROLLERS
             ) -> tuple[dict, dict[str, SimResult]]:
    runs = {k: simulate(cfg, k, constant_reference(0.0), opts) for k in controllers}
    report = {
        "scenario": "regulate",
        "dt": opts.dt,
        "seed": opts.seed,
        "controllers": {k: regulation_metrics(r.t, r.phi, r.torque, opts.phi0)
                        for k, r in runs.items()},
    }
    return report, runs


def track(cfg: Config, rate_deg_s: float = TRACK_RATE_DEG_S,
          duration: float | None = None, opts: SimOptions = TRACK_DEFAULTS,
          controllers: tuple[str, ...] = TRACK_CONTROLLERS, settle_s: float = TRACK_SETTLE_S
          ) -> tuple[dict, dict[str, SimResult]]:
    """Runs are returned with t = 0 at the start of the turn (the settle phase before it)."""
    if rate_deg_s == 0.0 or not math.isfinite(rate_deg_s):
        raise ValueError(f"--rate-deg-s must be a non-zero number, got {rate_deg_s!r}")
    if not (math.isfinite(settle_s) and settle_s >= 0.0):
        raise ValueError(f"--settle must be >= 0, got {settle_s!r}")
    turn_s = duration if duration is not None else 360.0 / abs(rate_deg_s)
    opts = replace(opts, duration=settle_s + turn_s)
    ref = ramp_reference(math.radians(rate_deg_s), opts.phi0, hold_s=settle_s)
    runs = {k: _from_turn_start(simulate(cfg, k, ref, opts), settle_s) for k in controllers}
    report = {
        "scenario": "track",
        "dt": opts.dt,
        "seed": opts.seed,
        "rate_deg_s": rate_deg_s,
        "duration_s": turn_s,
        "settle_s": settle_s,
        "controllers": {k: tracking_metrics(*_turn(r)) for k, r in runs.items()},
    }
    return report, runs


def _from_turn_start(run: SimResult, settle_s: float) -> SimResult:
    return replace(run, t=run.t - settle_s)


def _turn(run: SimResult) -> tuple:
    during = run.t >= -1e-9
    return run.t[during], run.error[during], run.torque[during], run.saturated[during]
