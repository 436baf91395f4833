"""A synthetic companion CSV log: a landing in N, a full-perimeter rotation in I at 6 deg/s
with a gravity-shaped error, and a take-off in N (the shape of the paper's Figs. 10/11)."""

from __future__ import annotations

import math
from pathlib import Path

from bimppi_link.gcs.report import COLUMNS


def rows(rate_hz: float = 100.0, inspect_s: float = 60.0, rate_deg_s: float = 6.0,
         drop_every: int | None = None) -> list[list[str]]:
    out: list[list[str]] = []
    dt = 1.0 / rate_hz
    t0 = 1000.0  # autopilot time does not start at 0
    n_land = int(3 * rate_hz)
    n_insp = int(inspect_s * rate_hz)
    n_off = int(3 * rate_hz)
    for k in range(n_land + n_insp + n_off):
        if drop_every and k % drop_every == drop_every - 1:
            continue  # a missed sample
        t = t0 + k * dt
        if k < n_land or k >= n_land + n_insp:
            state = "N"
            ref = 0.0 if k < n_land else 2 * math.pi
            phi = ref + 0.02 * math.sin(7 * t)
            pwm_l = pwm_r = 1650 + int(20 * math.sin(3 * t))
            sat = 0
            torque = 0.0
        else:
            state = "I"
            ti = (k - n_land) * dt
            ref = math.radians(rate_deg_s) * ti
            err = math.radians(-2.6 + 9.0 * math.sin(ref))
            phi = ref + err
            torque = -0.8 * err - 0.05 * math.sin(phi)
            pwm_l = 1500 - 250 + int(400 * torque)
            pwm_r = 1500 - 250 - int(400 * torque)
            sat = 1 if abs(torque) > 0.12 else 0
        pwm_l = max(1000, min(2000, pwm_l))
        pwm_r = max(1000, min(2000, pwm_r))
        f = [(pwm_l - 1500) / 50.0, (pwm_r - 1500) / 50.0, (pwm_l - 1500) / 50.0,
             (pwm_r - 1500) / 50.0]
        # paper motors 1,3 left -> outputs 3,2; motors 2,4 right -> outputs 1,4
        pwm_out = [pwm_r, pwm_l, pwm_l, pwm_r]
        out.append([f"{t:.4f}", f"{phi:.6f}", f"{ref:.6f}", f"{phi - ref:.6f}", "0.1",
                    f"{torque:.5f}", f"{torque:.5f}", *[f"{x:.3f}" for x in f],
                    *[str(p) for p in pwm_out], "13.4", str(sat), "", "3.2",
                    f"{180 + (k % 37) * 3}", state])
    return out


def write(path: Path, **kwargs: object) -> Path:
    lines = [",".join(COLUMNS)] + [",".join(r) for r in rows(**kwargs)]  # type: ignore[arg-type]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
