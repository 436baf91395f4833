"""The emulated autopilot's cascaded controllers (paper eqs. 24-27), scalar and pure.

- position (24): v_ref = k_pp (p_ref - p) + v_ff;  a_ref = PID(v_ref - v) + g z_W;  f_R = m a_ref
- reference attitude (25): z_r = f_R / |f_R| (N) or -f_R / |f_R| (R), x_r, y_r from the yaw
- attitude (26): omega_ref = k_p_eta * (attitude error as a rotation vector) + feed-forward,
  zeta = PID(omega_ref - omega), tau = J zeta + omega x J omega
- allocation (27) is bimppi_link.mixer.Mixer.mix_flight with the regime's force range.

The attitude error is taken on quaternions, so the same law holds upright (N) and inverted
(R, roll equilibrium 180 deg) without Euler singularities.
"""

from __future__ import annotations

import math

from .config import GainsConfig

D_FILTER_HZ = 20.0  # like ATC_RAT_*_FLTD

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]


def _lpf_alpha(dt: float, cutoff_hz: float) -> float:
    return dt / (dt + 1.0 / (2 * math.pi * cutoff_hz)) if dt > 0 else 1.0


def quat_from_matrix_columns(xr: Vec3, yr: Vec3, zr: Vec3) -> Quat:
    """Unit quaternion of the rotation whose columns are xr, yr, zr."""
    m00, m10, m20 = xr
    m01, m11, m21 = yr
    m02, m12, m22 = zr
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        return (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    if m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2.0
        return ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    if m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2.0
        return ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    s = math.sqrt(1.0 + m22 - m00 - m11) * 2.0
    return ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)


def attitude_from_force(fx: float, fy: float, fz: float, yaw: float, inverted: bool) -> Quat:
    """Eq. 25: the attitude whose thrust axis carries f_R, heading `yaw` (FLU/NWU sense).

    Upright the body z axis points along f_R; inverted (R: thrust along -z_B) against it.
    """
    n = math.sqrt(fx * fx + fy * fy + fz * fz) or 1e-9
    z0, z1, z2 = fx / n, fy / n, fz / n
    if inverted:
        z0, z1, z2 = -z0, -z1, -z2
    h0, h1, h2 = math.cos(yaw), math.sin(yaw), 0.0
    # yr = cross(zr, heading) and xr = cross(yr, zr), written out (this runs every loop)
    y0, y1, y2 = z1 * h2 - z2 * h1, z2 * h0 - z0 * h2, z0 * h1 - z1 * h0
    ny = math.sqrt(y0 ** 2 + y1 ** 2 + y2 ** 2) or 1e-9
    y0, y1, y2 = y0 / ny, y1 / ny, y2 / ny
    # inverted xr is R_z(yaw) R_x(pi): the nose stays on the heading
    xr = (y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0)
    return quat_from_matrix_columns(xr, (y0, y1, y2), (z0, z1, z2))


class AttitudeController:
    """Eq. 26 with an integrator on the rate loop (ArduPilot's rate PID)."""

    def __init__(self, gains: GainsConfig, inertia: Vec3) -> None:
        self.g = gains
        self.inertia = inertia
        self._alpha_dt = -1.0
        self._alpha = 1.0
        self.reset()

    def _set_alpha(self, dt: float) -> float:
        self._alpha_dt = dt
        self._alpha = _lpf_alpha(dt, D_FILTER_HZ)
        return self._alpha

    def reset(self) -> None:
        self._i = [0.0, 0.0, 0.0]
        self._d = [0.0, 0.0, 0.0]
        self._last_err: Vec3 | None = None

    def update(self, q: Quat, rates: Vec3, q_target: Quat, dt: float,
               ff: Vec3 = (0.0, 0.0, 0.0)) -> Vec3:
        """Body torque (FLU, N m) driving q toward q_target."""
        g = self.g
        # rotation_vector(quat_mul(quat_conj(q), q_target)), written out: same arithmetic
        aw, ax, ay, az = q
        ax, ay, az = -ax, -ay, -az
        bw, bx, by, bz = q_target
        w = aw * bw - ax * bx - ay * by - az * bz
        x = aw * bx + ax * bw + ay * bz - az * by
        y = aw * by - ax * bz + ay * bw + az * bx
        z = aw * bz + ax * by - ay * bx + az * bw
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        s = math.sqrt(x * x + y * y + z * z)
        if s < 1e-9:
            ex, ey, ez = 2 * x, 2 * y, 2 * z
        else:
            k = 2.0 * math.atan2(s, w) / s
            ex, ey, ez = k * x, k * y, k * z
        kp = g.kp_angle
        lim = g.max_rate_rad_s
        nlim = -lim
        rx, ry, rz = rates
        # the rate target min(lim, max(-lim, v)), written out (the builtins' exact choice)
        v0, v1, v2 = kp * ex + ff[0], kp * ey + ff[1], kp * ez + ff[2]
        v0 = v0 if v0 > nlim else nlim
        v1 = v1 if v1 > nlim else nlim
        v2 = v2 if v2 > nlim else nlim
        err = ((v0 if v0 < lim else lim) - rx, (v1 if v1 < lim else lim) - ry,
               (v2 if v2 < lim else lim) - rz)
        last = self._last_err or rates
        self._last_err = rates
        ilim = g.rate_integrator_limit
        a = self._alpha if dt == self._alpha_dt else self._set_alpha(dt)
        ki, kpr, kd = g.ki_rate, g.kp_rate, g.kd_rate
        ii, dd = self._i, self._d
        inv_dt = 1.0 / dt if dt > 0.0 else 0.0
        # the three axes written out (this runs every autopilot loop); same arithmetic as
        # one loop over i
        e0, e1, e2 = err
        r0, r1, r2 = rates
        v = ii[0] + ki[0] * e0 * dt
        ii[0] = ilim if v > ilim else -ilim if v < -ilim else v
        v = ii[1] + ki[1] * e1 * dt
        ii[1] = ilim if v > ilim else -ilim if v < -ilim else v
        v = ii[2] + ki[2] * e2 * dt
        ii[2] = ilim if v > ilim else -ilim if v < -ilim else v
        # derivative on the measurement (no kick from target steps), low-passed
        dd[0] += a * ((last[0] - r0) * inv_dt - dd[0])
        dd[1] += a * ((last[1] - r1) * inv_dt - dd[1])
        dd[2] += a * ((last[2] - r2) * inv_dt - dd[2])
        zeta = (kpr[0] * e0 + ii[0] + kd[0] * dd[0], kpr[1] * e1 + ii[1] + kd[1] * dd[1],
                kpr[2] * e2 + ii[2] + kd[2] * dd[2])
        ix, iy, iz = self.inertia
        wx, wy, wz = rates
        # tau = J zeta + omega x J omega
        return (ix * zeta[0] + (iz - iy) * wy * wz,
                iy * zeta[1] + (ix - iz) * wz * wx,
                iz * zeta[2] + (iy - ix) * wx * wy)


class PositionController:
    """Eq. 24: position -> velocity (PID) -> force f_R, with speed and tilt bounds."""

    def __init__(self, gains: GainsConfig, mass: float, gravity: float, max_speed: float,
                 max_climb: float, max_tilt: float) -> None:
        self.g = gains
        self.m = mass
        self.grav = gravity
        self.max_speed = max_speed
        self.max_climb = max_climb
        self.max_tilt = max_tilt
        self._tan_max_tilt = math.tan(max_tilt)
        self._k_dt = -1.0  # the derivative filter's coefficient, kept for the last dt
        self._k = 1.0
        self.reset()

    def reset(self) -> None:
        self._i = [0.0, 0.0, 0.0]
        self._d = [0.0, 0.0, 0.0]
        self._last_err: Vec3 | None = None

    def velocity_target(self, p: Vec3, p_ref: Vec3, v_ff: Vec3 = (0.0, 0.0, 0.0)) -> Vec3:
        kp = self.g.kp_position
        vx = kp * (p_ref[0] - p[0]) + v_ff[0]
        vy = kp * (p_ref[1] - p[1]) + v_ff[1]
        vz = kp * (p_ref[2] - p[2]) + v_ff[2]
        h = math.hypot(vx, vy)
        top = self.max_speed
        if h > top:
            vx, vy = vx * top / h, vy * top / h
        climb = self.max_climb
        vz = vz if vz < climb else climb  # max(-climb, min(climb, vz)), written out
        return (vx, vy, vz if vz > -climb else -climb)

    def force(self, v: Vec3, v_ref: Vec3, dt: float) -> Vec3:
        """f_R = m (PID(v_ref - v) + g z_W), horizontal part bounded by the tilt limit."""
        g = self.g
        v0, v1, v2 = v
        e0, e1, e2 = v_ref[0] - v0, v_ref[1] - v1, v_ref[2] - v2
        last = self._last_err or v
        self._last_err = v
        if dt != self._k_dt:
            self._k_dt, self._k = dt, _lpf_alpha(dt, D_FILTER_HZ / 4)
        k = self._k
        ii, dd = self._i, self._d
        # the three axes written out (this runs every autopilot loop); same arithmetic as
        # one loop over i
        ki = g.ki_velocity
        # max(-3.0, min(3.0, v)), written out (the builtins' exact choice, NaN included)
        v = ii[0] + ki * e0 * dt
        v = v if v < 3.0 else 3.0
        ii[0] = v if v > -3.0 else -3.0
        v = ii[1] + ki * e1 * dt
        v = v if v < 3.0 else 3.0
        ii[1] = v if v > -3.0 else -3.0
        v = ii[2] + ki * e2 * dt
        v = v if v < 3.0 else 3.0
        ii[2] = v if v > -3.0 else -3.0
        if dt > 0.0:
            d0, d1, d2 = -(v0 - last[0]) / dt, -(v1 - last[1]) / dt, -(v2 - last[2]) / dt
        else:
            d0 = d1 = d2 = 0.0
        dd[0] += k * (d0 - dd[0])
        dd[1] += k * (d1 - dd[1])
        dd[2] += k * (d2 - dd[2])
        kp, kd = g.kp_velocity, g.kd_velocity
        a0, a1 = kp * e0 + ii[0] + kd * dd[0], kp * e1 + ii[1] + kd * dd[1]
        az = kp * e2 + ii[2] + kd * dd[2] + self.grav
        least = 0.2 * self.grav
        az = az if az > least else least  # max(least, az)
        hmax = az * self._tan_max_tilt
        h = math.hypot(a0, a1)
        if h > hmax:
            a0, a1 = a0 * hmax / h, a1 * hmax / h
        m = self.m
        return (m * a0, m * a1, m * az)
