"""Figures of merit for simulated (and flown) runs. Pure functions of logged arrays."""

from __future__ import annotations

import math

import numpy as np


def regulation_metrics(t: np.ndarray, phi: np.ndarray, torque: np.ndarray,
                       phi0: float, tail_s: float = 2.0, band: float = 0.02) -> dict:
    """Section 4.3 figures: steady-state error, overshoot, settling time, torque use.

    - steady_state_error_rad: mean |phi| over the last `tail_s` seconds;
    - overshoot_pct: largest excursion past 0 on the far side from phi0, in % of |phi0|;
    - settling_time_s: first time after which |phi| stays within band*|phi0| (None if never);
    - torque_energy: integral of tau^2 dt.
    """
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    tail = t >= t[-1] - tail_s + 0.5 * dt
    far_side = -math.copysign(1.0, phi0) * phi
    overshoot = max(float(np.max(far_side)), 0.0) / abs(phi0) * 100.0
    outside = np.nonzero(np.abs(phi) > band * abs(phi0))[0]
    if len(outside) == 0:
        settling: float | None = 0.0
    elif outside[-1] == len(phi) - 1:
        settling = None
    else:
        settling = float(t[outside[-1] + 1])
    return {
        "steady_state_error_rad": float(np.mean(np.abs(phi[tail]))),
        "overshoot_pct": overshoot,
        "settling_time_s": settling,
        "max_abs_torque_nm": float(np.max(np.abs(torque))),
        "torque_energy": float(np.sum(torque**2) * dt),
    }


def tracking_metrics(t: np.ndarray, error_rad: np.ndarray, torque: np.ndarray,
                     saturated: np.ndarray) -> dict:
    """Experiment 6.1 figures; e = phi - phi_ref (negative mean: the vehicle lags)."""
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    err = np.degrees(error_rad)
    return {
        "max_abs_error_deg": float(np.max(np.abs(err))),
        "mean_error_deg": float(np.mean(err)),
        "rms_error_deg": float(np.sqrt(np.mean(err**2))),
        "max_abs_torque_nm": float(np.max(np.abs(torque))),
        "torque_energy": float(np.sum(torque**2) * dt),
        "saturated_fraction": float(np.mean(saturated)),
    }
