"""The SITL's per-tick shortcuts (issue 16's speed work) agree exactly with the code they
stand for, on any input: the remembered thrust curve, the written-out permutations and
clamps. test_trajectory_fingerprint.py checks whole runs bit for bit; these check the
inputs those runs never reach."""

from __future__ import annotations

import copy
import math
import struct

from hypothesis import given, settings
from hypothesis import strategies as st
from sitl_helpers import make_physics

from sitl import config as sim_config
from sitl import control
from sitl.autopilot import Autopilot
from sitl.config import Resolved
from sitl.physics import FORCE_TABLE_MAX, Physics, quat_mul

PWM = st.one_of(st.integers(0, 3000), st.floats(500.0, 2500.0, allow_nan=False))


def _same(a: float, b: float) -> bool:
    """Equal to the bit (the sign of a zero included)."""
    return struct.pack("<d", a) == struct.pack("<d", b)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(PWM, PWM, PWM, PWM), min_size=1, max_size=8))
def test_the_commanded_forces_are_the_curve_of_the_outputs_in_motor_order(pwms) -> None:
    phys = make_physics()
    phys.place_in_air((0.0, -2.0, 50.0))
    for pwm in pwms:
        phys.step(pwm)
        want = [phys.curve.force_for_pwm(p) for p in phys.alloc.from_outputs(pwm)]
        assert all(_same(a, b) for a, b in zip(phys._fcmd, want, strict=True))


def test_the_remembered_curve_stays_bounded_and_right_after_it_refills() -> None:
    phys = make_physics()
    phys.place_in_air((0.0, -2.0, 1e6))
    for i in range(FORCE_TABLE_MAX + 300):
        pwm = 1000.0 + i * 0.25
        phys.step((pwm, 1500, 1500, 1500))
        assert len(phys._force_of_pwm) <= FORCE_TABLE_MAX
    assert _same(phys._force_for(1700), phys.curve.force_for_pwm(1700))


# --- sitl/control.py: the formulations before the speed-up (as of 02bb11e), the reference
def _ref_rotation_vector(q):
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-9:
        return (2 * x, 2 * y, 2 * z)
    k = 2.0 * math.atan2(s, w) / s
    return (k * x, k * y, k * z)


def _ref_cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _ref_attitude_from_force(fx, fy, fz, yaw, inverted):
    n = math.sqrt(fx * fx + fy * fy + fz * fz) or 1e-9
    zr = (fx / n, fy / n, fz / n)
    if inverted:
        zr = (-zr[0], -zr[1], -zr[2])
    heading = (math.cos(yaw), math.sin(yaw), 0.0)
    yr = _ref_cross(zr, heading)
    ny = math.sqrt(yr[0] ** 2 + yr[1] ** 2 + yr[2] ** 2) or 1e-9
    yr = (yr[0] / ny, yr[1] / ny, yr[2] / ny)
    xr = _ref_cross(yr, zr)
    return control.quat_from_matrix_columns(xr, yr, zr)


def _ref_attitude_update(c, q, rates, q_target, dt, ff=(0.0, 0.0, 0.0)):
    g = c.g
    ex, ey, ez = _ref_rotation_vector(quat_mul((q[0], -q[1], -q[2], -q[3]), q_target))
    kp, lim = g.kp_angle, g.max_rate_rad_s
    rx, ry, rz = rates
    err = (min(lim, max(-lim, kp * ex + ff[0])) - rx,
           min(lim, max(-lim, kp * ey + ff[1])) - ry,
           min(lim, max(-lim, kp * ez + ff[2])) - rz)
    last = c._last_err or rates
    c._last_err = rates
    ilim = g.rate_integrator_limit
    a = c._alpha if dt == c._alpha_dt else c._set_alpha(dt)
    ii, dd = c._i, c._d
    inv_dt = 1.0 / dt if dt > 0 else 0.0
    for i in range(3):
        v = ii[i] + g.ki_rate[i] * err[i] * dt
        ii[i] = ilim if v > ilim else -ilim if v < -ilim else v
        dd[i] += a * ((last[i] - rates[i]) * inv_dt - dd[i])
    zeta = [g.kp_rate[i] * err[i] + ii[i] + g.kd_rate[i] * dd[i] for i in range(3)]
    ix, iy, iz = c.inertia
    wx, wy, wz = rates
    return (ix * zeta[0] + (iz - iy) * wy * wz, iy * zeta[1] + (ix - iz) * wz * wx,
            iz * zeta[2] + (iy - ix) * wx * wy)


def _ref_velocity_target(c, p, p_ref, v_ff=(0.0, 0.0, 0.0)):
    kp = c.g.kp_position
    vx = kp * (p_ref[0] - p[0]) + v_ff[0]
    vy = kp * (p_ref[1] - p[1]) + v_ff[1]
    vz = kp * (p_ref[2] - p[2]) + v_ff[2]
    h = math.hypot(vx, vy)
    if h > c.max_speed:
        vx, vy = vx * c.max_speed / h, vy * c.max_speed / h
    return (vx, vy, max(-c.max_climb, min(c.max_climb, vz)))


def _ref_force(c, v, v_ref, dt):
    g = c.g
    e = [v_ref[i] - v[i] for i in range(3)]
    last = c._last_err or v
    c._last_err = v
    if dt != c._k_dt:
        c._k_dt, c._k = dt, control._lpf_alpha(dt, control.D_FILTER_HZ / 4)
    ii, dd = c._i, c._d
    for i in range(3):
        ii[i] = max(-3.0, min(3.0, ii[i] + g.ki_velocity * e[i] * dt))
        d = -(v[i] - last[i]) / dt if dt > 0 else 0.0
        dd[i] += c._k * (d - dd[i])
    a = [g.kp_velocity * e[i] + ii[i] + g.kd_velocity * dd[i] for i in range(3)]
    az = max(0.2 * c.grav, a[2] + c.grav)
    hmax = az * math.tan(c.max_tilt)
    h = math.hypot(a[0], a[1])
    if h > hmax:
        a[0], a[1] = a[0] * hmax / h, a[1] * hmax / h
    return (c.m * a[0], c.m * a[1], c.m * az)


def _same_all(a, b) -> bool:
    return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))


ANY = st.floats(allow_infinity=False, width=64)  # NaN included: the clamps' choice matters
SMALL = st.floats(-20.0, 20.0)
VEC = st.tuples(SMALL, SMALL, SMALL)
QUAT = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
                 st.floats(-1.0, 1.0))


def _controllers():
    res = Resolved.of(sim_config.load())
    ap = res.sim.autopilot
    v = res.airframe.vehicle
    return (control.AttitudeController(ap.gains, v.inertia_kg_m2),
            control.PositionController(ap.gains, v.mass_kg, v.gravity_m_s2, ap.max_speed_m_s,
                                       ap.max_climb_m_s, math.radians(ap.angle_max_deg)))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(QUAT, st.tuples(SMALL, SMALL, ANY), QUAT,
                          st.tuples(ANY, SMALL, SMALL)), min_size=1, max_size=6),
       st.sampled_from([0.002, 0.0025, 0.0]))
def test_the_attitude_controller_is_its_former_self(steps, dt) -> None:
    new, _ = _controllers()
    old = copy.deepcopy(new)
    for q, rates, q_target, ff in steps:
        assert _same_all(new.update(q, rates, q_target, dt, ff),
                         _ref_attitude_update(old, q, rates, q_target, dt, ff))
        assert _same_all(new._i + new._d, old._i + old._d)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(VEC, st.tuples(SMALL, SMALL, ANY), VEC, VEC), min_size=1,
                max_size=6), st.sampled_from([0.002, 0.0025, 0.0]))
def test_the_position_controller_is_its_former_self(steps, dt) -> None:
    _, new = _controllers()
    old = copy.deepcopy(new)
    for p, p_ref, v, v_ff in steps:
        assert _same_all(new.velocity_target(p, p_ref, v_ff),
                         _ref_velocity_target(old, p, p_ref, v_ff))
        assert _same_all(new.force(v, p_ref, dt), _ref_force(old, v, p_ref, dt))
        assert _same_all(new._i + new._d, old._i + old._d)


@settings(max_examples=300, deadline=None)
@given(SMALL, SMALL, ANY, SMALL, st.booleans())
def test_the_attitude_from_a_force_is_its_former_self(fx, fy, fz, yaw, inverted) -> None:
    assert _same_all(control.attitude_from_force(fx, fy, fz, yaw, inverted),
                     _ref_attitude_from_force(fx, fy, fz, yaw, inverted))


class _AsksEveryStep(Physics):
    """The motor lag deciding plain or reversing at every step, as before the flag."""

    def step(self, pwm: tuple[int, ...]) -> None:
        if pwm == self._pwm:
            self._plain_lag = self._lag_is_plain()
        super().step(pwm)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.tuples(PWM, PWM, PWM, PWM), st.integers(1, 60)), min_size=1,
                max_size=10))
def test_the_plain_lag_flag_decides_as_the_condition_at_every_step(commands) -> None:
    """Commands across neutral, held for a few steps (reversals start, finish and are
    called off): the flag kept between commands gives the same motors as asking anew."""
    res = Resolved.of(sim_config.load())
    fast, slow = Physics(res, 1), _AsksEveryStep(res, 1)
    for p in (fast, slow):
        p.place_in_air((0.0, -2.0, 1e6))
    for pwm, steps in commands:
        for _ in range(steps):
            fast.step(pwm)
            slow.step(pwm)
            assert _same_all(fast.forces, slow.forces)
            assert fast.spin == slow.spin and fast._reversal_left == slow._reversal_left
    assert fast.reversals == slow.reversals


@given(st.tuples(PWM, PWM, PWM, PWM))
def test_the_autopilots_written_out_permutation_is_allocation_to_outputs(values) -> None:
    ap = Autopilot(Resolved.of(sim_config.load()))
    assert ap.alloc.output_of_motor != (0, 1, 2, 3)  # a real permutation (the X quad's)
    m0, m1, m2, m3 = ap._motor_of_output
    assert (values[m0], values[m1], values[m2], values[m3]) == ap.alloc.to_outputs(values)
