"""What the EKF reports: the true state delayed, plus a constant bias and white noise.

Pure and seeded. `record` is called once per physics step with the truth; `estimate` draws
the noisy, delayed output the autopilot uses and reports (ATTITUDE). Angles and rates come
out both in the simulator's frames (for the emulated controllers) and in ArduPilot's
NED/FRD convention (for MAVLink).
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass

from .config import EstimatorConfig
from .physics import Physics

TWO_PI = 2.0 * math.pi


@dataclass(slots=True)  # not frozen: frozen dataclass construction costs ~4 us per sample
class Estimate:
    t_us: int  # the time the estimate is issued (simulated)
    q: tuple[float, float, float, float]  # body FLU -> world NWU
    rates: tuple[float, float, float]  # body FLU, rad/s
    position: tuple[float, float, float]  # world NWU, m
    velocity: tuple[float, float, float]  # m/s
    roll: float  # ArduPilot: rad, (-pi, pi]
    pitch: float
    yaw: float
    rollspeed: float  # ArduPilot body FRD rates, rad/s
    pitchspeed: float
    yawspeed: float


def small_rotation(ex: float, ey: float, ez: float) -> tuple[float, float, float, float]:
    half = 0.5 * math.sqrt(ex * ex + ey * ey + ez * ez)
    if half < 1e-12:
        return (1.0, 0.5 * ex, 0.5 * ey, 0.5 * ez)
    s = math.sin(half) / (2 * half)
    return (math.cos(half), ex * s, ey * s, ez * s)


class Estimator:
    def __init__(self, cfg: EstimatorConfig, dt: float, seed: int = 0) -> None:
        self.cfg = cfg
        self.delay_steps = round(cfg.delay_s / dt)
        self._buf: deque[tuple] = deque(maxlen=self.delay_steps + 1)
        self._rng = random.Random((seed << 1) ^ 0x5EED)
        br, bp, byaw = cfg.attitude_bias_rad
        # FRD (roll, pitch, yaw) bias -> FLU body rotation (pitch and yaw change sign)
        self._bias_q = small_rotation(br, -bp, -byaw)
        self._rate_bias = cfg.rate_bias_rad_s

    def restart(self, phys: Physics) -> None:
        """Forget the delay line and start it at the physics' present state (the vehicle
        was placed somewhere new)."""
        self._buf.clear()
        self.record(phys)

    def record(self, phys: Physics) -> None:
        self._buf.append((phys.t_us, phys.q, phys.wx, phys.wy, phys.wz, phys.px, phys.py,
                          phys.pz, phys.vx, phys.vy, phys.vz))

    def estimate(self) -> Estimate:
        """The estimate issued now: the oldest sample in the delay line, with errors.

        Written out, as it runs once per tick: twelve N(0, 1) draws (scalar Box-Muller,
        random.gauss is slower; always drawn, so the stream stays aligned), the noise and
        bias rotations (small_rotation, physics.quat_mul) and ardupilot_euler, with the
        same arithmetic in the same order."""
        buf = self._buf
        t_us = buf[-1][0]
        _, q, wx, wy, wz, px, py, pz, vx, vy, vz = buf[0]
        c = self.cfg
        rnd, log, sqrt, cos, sin = self._rng.random, math.log, math.sqrt, math.cos, math.sin
        r0 = sqrt(-2.0 * log(1.0 - rnd()))
        a0 = TWO_PI * rnd()
        r1 = sqrt(-2.0 * log(1.0 - rnd()))
        a1 = TWO_PI * rnd()
        r2 = sqrt(-2.0 * log(1.0 - rnd()))
        a2 = TWO_PI * rnd()
        r3 = sqrt(-2.0 * log(1.0 - rnd()))
        a3 = TWO_PI * rnd()
        r4 = sqrt(-2.0 * log(1.0 - rnd()))
        a4 = TWO_PI * rnd()
        r5 = sqrt(-2.0 * log(1.0 - rnd()))
        a5 = TWO_PI * rnd()
        qw, qx, qy, qz = q
        sa = c.attitude_noise_rad
        if sa > 0.0:
            ex, ey, ez = sa * (r0 * cos(a0)), sa * (r0 * sin(a0)), sa * (r1 * cos(a1))
            half = 0.5 * sqrt(ex * ex + ey * ey + ez * ez)
            if half < 1e-12:
                bw, bx, by, bz = 1.0, 0.5 * ex, 0.5 * ey, 0.5 * ez
            else:
                k = sin(half) / (2.0 * half)
                bw, bx, by, bz = cos(half), ex * k, ey * k, ez * k
            qw, qx, qy, qz = (qw * bw - qx * bx - qy * by - qz * bz,
                              qw * bx + qx * bw + qy * bz - qz * by,
                              qw * by - qx * bz + qy * bw + qz * bx,
                              qw * bz + qx * by - qy * bx + qz * bw)
        bw, bx, by, bz = self._bias_q
        w = qw * bw - qx * bx - qy * by - qz * bz
        x = qw * bx + qx * bw + qy * bz - qz * by
        y = qw * by - qx * bz + qy * bw + qz * bx
        z = qw * bz + qx * by - qy * bx + qz * bw
        sr = c.rate_noise_rad_s
        bp, bq, br = self._rate_bias
        p = wx + bp + sr * (r1 * sin(a1))
        qq = -wy + bq + sr * (r2 * cos(a2))
        r = -wz + br + sr * (r2 * sin(a2))
        sp, sv = c.position_noise_m, c.velocity_noise_m_s
        px, py, pz = px + sp * (r3 * cos(a3)), py + sp * (r3 * sin(a3)), pz + sp * (r4 * cos(a4))
        vx, vy, vz = vx + sv * (r4 * sin(a4)), vy + sv * (r5 * cos(a5)), vz + sv * (r5 * sin(a5))
        # ardupilot_euler(w, x, y, z)
        r20 = 2.0 * (x * z - w * y)
        r20 = r20 if r20 < 1.0 else 1.0  # max(-1.0, min(1.0, r20)), written out
        roll = math.atan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))
        pitch = math.asin(r20 if r20 > -1.0 else -1.0)
        yaw = math.atan2(-(2.0 * (x * y + w * z)), 1.0 - 2.0 * (y * y + z * z))
        return Estimate(t_us, (w, x, y, z), (p, -qq, -r), (px, py, pz), (vx, vy, vz), roll,
                        pitch, yaw, p, qq, r)
