"""The pure physics core of the SITL vehicle: rigid body, motors, pipe and floor contact.

Frames: the world is x along the pipe axis, z up, y = z x x ("NWU" if x is north); the body
is FLU (x forward, y left, z up), as in bimppi_link.vehicle. The attitude is the quaternion
q (body -> world). ArduPilot's angles (NED/FRD) follow: roll is the same, pitch and yaw
change sign (see `ardupilot_euler`).

Contact states:
- AIR: 6-DoF rigid body (eq. 21), thrust along body z, gravity, linear drag.
- PIPE: the landing gear wraps the pipe; one degree of freedom, the roll phi about the pipe
  axis (eq. 23 with the geometry-derived sign +1):
      J phi_dd = tau + m g r sin(phi) + J d(t) - b phi_dot - friction,  J = m r^2 + Ixx
  normal force N = push + m g cos(phi) - m r phi_dot^2 (push = -collective along body z);
  N < 0 releases the vehicle (take-off, or falling off the bottom with too little push).
- FLOOR: resting level on the bottom gear (upright) or the top gear (inverted) until the
  vertical thrust exceeds the weight.

Hot loops are scalar Python on purpose (numpy's per-call cost dominates on 3-vectors).
Deterministic: the only randomness is the seeded disturbance stream.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from enum import IntEnum

from bimppi_link.plant import GRAVITY_SIGN_COM_ABOVE_AXIS, rk4_step
from bimppi_link.pwm import ThrustCurve
from bimppi_link.vehicle import Allocation

from .config import Resolved


class Contact(IntEnum):
    AIR = 0
    PIPE = 1
    FLOOR = 2


_PIPE, _FLOOR = Contact.PIPE, Contact.FLOOR  # bound once: the step compares every time
_PI, _TWO_PI = math.pi, 2 * math.pi
# N: every motor below this counts as stopped (a lag decays toward zero, never to it)
MOTORS_STOPPED_N = 1e-3
FORCE_TABLE_MAX = 4096  # PWM values whose thrust is remembered (a 3D ESC uses ~1000)


@dataclass(frozen=True, slots=True)
class TruthState:
    """A snapshot of the true state (world NWU, body FLU)."""

    t_us: int
    contact: Contact
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]  # w, x, y, z
    rates: tuple[float, float, float]  # body FLU, rad/s
    phi: float  # unwrapped roll, rad
    phi_dot: float
    normal_force: float  # N, on the pipe (0 elsewhere)
    forces: tuple[float, float, float, float]  # N, paper motor order


def quat_mul(a: tuple[float, float, float, float],
             b: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def quat_from_euler_flu(roll: float, pitch: float, yaw: float) -> tuple[float, float, float,
                                                                         float]:
    """q = qz(yaw) qy(pitch) qx(roll), angles in the FLU/NWU sense."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr)


def rotation(q: tuple[float, float, float, float]) -> tuple[float, ...]:
    """Row-major 3x3 rotation matrix body -> world."""
    w, x, y, z = q
    return (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


def ardupilot_euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) as ArduPilot reports them (NED/FRD), roll and yaw in (-pi, pi]."""
    w, x, y, z = q
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    r10 = 2 * (x * y + w * z)
    r00 = 1 - 2 * (y * y + z * z)
    roll = math.atan2(r21, r22)
    pitch = math.asin(max(-1.0, min(1.0, r20)))
    yaw = math.atan2(-r10, r00)
    return roll, pitch, yaw


def _sign(x: float) -> int:
    return 1 if x > 0.0 else -1 if x < 0.0 else 0


class Physics:
    """The simulated world. `step(pwm)` advances one fixed step with the outputs applied."""

    # Slots: with more than 30 attributes an instance loses CPython's shared-key layout and
    # every attribute access of the step goes through a dict lookup.
    __slots__ = (
        "J", "_alpha", "_capture_armed", "_fcmd", "_force_of_pwm", "_last_roll",
        "_output_of_motor", "_pitch_row", "_plain_lag", "_pwm", "_r_squared",
        "_rearm_r_squared", "_reversal_left", "_reversal_steps", "_rng", "_roll_row",
        "_yaw_row", "alloc", "ang_drag", "arm_radius", "capture_cos", "capture_rate",
        "capture_speed", "captures", "contact", "crash_speed", "crashes", "curve",
        "dist_amp", "dist_shift", "drag", "dt", "dt_us", "events", "fall_offs",
        "floor_inverted", "floor_z", "forces", "g", "gravity_moment", "h_bottom", "h_top",
        "ixx", "iyy", "izz", "last_disturbance", "last_touchdown_speed", "m", "mu",
        "normal_force", "phi", "phi_dot", "pipe_enabled", "pipe_heading", "pipe_radius",
        "pipe_strikes", "pipe_x_hi", "pipe_x_lo", "pipe_y", "pipe_z", "px", "py", "pz",
        "q", "r", "releases", "res", "restitution", "reversals", "roll_unwrapped",
        "settle_cos", "spin", "t_us", "touchdowns", "viscous", "vx", "vy", "vz", "wx",
        "wy", "wz",
    )

    def __init__(self, res: Resolved, seed: int = 0) -> None:
        self.res = res
        cfg = res.sim
        v = res.airframe.vehicle
        self.dt = res.dt
        self.dt_us = res.dt_us
        self.m = v.mass_kg
        self.g = v.gravity_m_s2
        self.ixx, self.iyy, self.izz = v.inertia_kg_m2
        self.alloc = Allocation.from_vehicle(v)
        mat = self.alloc.matrix
        self._roll_row = tuple(float(c) for c in mat[1])
        self._pitch_row = tuple(float(c) for c in mat[2])
        self._yaw_row = tuple(float(c) for c in mat[3])
        mc = cfg.motors
        self.curve = ThrustCurve(res.motor_fmax, mc.deadband_us, mc.thrust_expo)
        self._output_of_motor = self.alloc.output_of_motor
        self._force_of_pwm: dict[float, float] = {}  # see _force_for
        tau = mc.time_constant_s
        self._alpha = 1.0 if tau <= 0 else 1.0 - math.exp(-self.dt / tau)
        self._reversal_steps = round(mc.reversal_s / self.dt)
        self.drag = cfg.physics.drag_n_s_m
        self.ang_drag = cfg.physics.angular_drag_nm_s_rad
        # pipe
        p = cfg.pipe
        self.pipe_enabled = p.enabled
        self.pipe_y, self.pipe_z = p.axis_y_m, p.axis_z_m
        self.pipe_x_lo = p.center_x_m - p.length_m / 2
        self.pipe_x_hi = p.center_x_m + p.length_m / 2
        self.r = res.com_to_axis
        # the gear touches the pipe inside r; a release re-arms the capture 1 cm beyond
        self._r_squared, self._rearm_r_squared = self.r * self.r, (self.r + 0.01) ** 2
        self.pipe_radius = p.diameter_m / 2
        self.J = self.m * self.r ** 2 + self.ixx
        self.gravity_moment = GRAVITY_SIGN_COM_ABOVE_AXIS * self.m * self.g * self.r
        self.mu = p.friction_coefficient
        self.viscous = p.viscous_nm_s_rad
        self.capture_speed = p.capture_speed_m_s
        self.capture_rate = p.capture_rate_rad_s
        self.capture_cos = math.cos(math.radians(p.capture_angle_deg))
        self.restitution = p.restitution
        self.dist_amp = cfg.disturbance.amplitude_rad_s2
        self.dist_shift = cfg.disturbance.shift_rad_s2
        self._rng = random.Random(seed)
        # floor
        f = cfg.floor
        self.floor_z = f.height_m
        self.h_bottom, self.h_top = f.bottom_gear_m, f.top_gear_m
        self.arm_radius = f.arm_radius_m
        self.crash_speed = f.crash_speed_m_s
        self.settle_cos = math.cos(math.radians(f.settle_angle_deg))
        # state
        self.t_us = 0
        self.contact = Contact.AIR
        self.px = self.py = self.pz = 0.0
        self.vx = self.vy = self.vz = 0.0
        self.q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self.wx = self.wy = self.wz = 0.0
        self.forces = [0.0, 0.0, 0.0, 0.0]  # paper motor order
        # The way each rotor turns (+1 pushes along +z, -1 reversed, 0 at rest) and, during a
        # reversal, the steps left until it has stopped (0: not reversing).
        self.spin = [0, 0, 0, 0]
        self._reversal_left = [0, 0, 0, 0]
        self.reversals = 0  # reversals completed (rotor stopped and restarted the other way)
        self._pwm: tuple[int, ...] = ()
        self._fcmd = (0.0, 0.0, 0.0, 0.0)
        self._plain_lag = self._lag_is_plain()  # see step
        self.phi = 0.0  # on the pipe: the generalised coordinate (unwrapped)
        self.phi_dot = 0.0
        self.pipe_heading = 0.0  # 0 or pi: body x along +x or -x of the world
        self.normal_force = 0.0
        self.roll_unwrapped = 0.0
        self._last_roll = 0.0
        self._capture_armed = True
        self.floor_inverted = False
        self.last_disturbance = 0.0
        # event counters (for the truth log and the tests)
        self.captures = 0
        self.releases = 0
        self.fall_offs = 0
        self.pipe_strikes = 0
        self.crashes = 0
        self.touchdowns = 0
        self.last_touchdown_speed = 0.0
        self.events: list[str] = []  # human-readable, drained by the owner

    # --- placement ----------------------------------------------------------------------
    def place_on_pipe(self, phi: float = 0.0, heading: float = 0.0, x: float = 0.0) -> None:
        self.contact = Contact.PIPE
        self.phi, self.phi_dot = phi, 0.0
        self.pipe_heading = 0.0 if math.cos(heading) >= 0 else math.pi
        self.px = x
        self.roll_unwrapped = phi
        self._sync_pipe_pose()
        self._last_roll = ardupilot_euler(self.q)[0]
        self.normal_force = self.m * self.g * math.cos(phi)

    def place_on_floor(self, x: float, y: float, yaw: float = 0.0,
                       inverted: bool = False) -> None:
        self.contact = Contact.FLOOR
        self.px, self.py = x, y
        self._settle_floor(yaw, inverted)

    def place_in_air(self, position: tuple[float, float, float], roll: float = 0.0,
                     pitch: float = 0.0, yaw: float = 0.0) -> None:
        self.contact = Contact.AIR
        self.px, self.py, self.pz = position
        self.vx = self.vy = self.vz = 0.0
        self.wx = self.wy = self.wz = 0.0
        self.q = quat_from_euler_flu(roll, pitch, yaw)
        self.roll_unwrapped = self._last_roll = roll

    # --- stepping -----------------------------------------------------------------------
    def step(self, pwm: tuple[int, ...]) -> None:
        """Advance one step with output-channel PWM `pwm` (SERVO1..4) held over it."""
        if pwm != self._pwm:
            # the outputs in paper-motor order (Allocation.from_outputs, written out), each
            # through the thrust curve once per PWM value (a pure function of an integer)
            o0, o1, o2, o3 = self._output_of_motor
            table = self._force_of_pwm
            p0, p1, p2, p3 = pwm[o0], pwm[o1], pwm[o2], pwm[o3]
            f0, f1, f2, f3 = table.get(p0), table.get(p1), table.get(p2), table.get(p3)
            if f0 is None or f1 is None or f2 is None or f3 is None:
                f0, f1, f2, f3 = (self._force_for(p0), self._force_for(p1),
                                  self._force_for(p2), self._force_for(p3))
            self._fcmd = (f0, f1, f2, f3)
            self._pwm = pwm
            self._plain_lag = self._lag_is_plain()
        f = self.forces
        if self._plain_lag:
            # the plain lag (what _step_reversible_motors does when nothing reverses)
            a = self._alpha
            c0, c1, c2, c3 = self._fcmd
            f0 = f[0] = f[0] + a * (c0 - f[0])
            f1 = f[1] = f[1] + a * (c1 - f[1])
            f2 = f[2] = f[2] + a * (c2 - f[2])
            f3 = f[3] = f[3] + a * (c3 - f[3])
        else:
            self._step_reversible_motors()
            self._plain_lag = self._lag_is_plain()
            f0, f1, f2, f3 = f
        thrust = f0 + f1 + f2 + f3
        rr, pr, yr = self._roll_row, self._pitch_row, self._yaw_row
        tx = rr[0] * f0 + rr[1] * f1 + rr[2] * f2 + rr[3] * f3
        contact = self.contact
        if contact is _PIPE:
            if self._step_pipe(thrust, tx):
                self._step_air(thrust, tx, pr[0] * f0 + pr[1] * f1 + pr[2] * f2 + pr[3] * f3,
                               yr[0] * f0 + yr[1] * f1 + yr[2] * f2 + yr[3] * f3)
        elif contact is _FLOOR:
            self._step_floor(thrust)
        else:
            self._step_air(thrust, tx, pr[0] * f0 + pr[1] * f1 + pr[2] * f2 + pr[3] * f3,
                           yr[0] * f0 + yr[1] * f1 + yr[2] * f2 + yr[3] * f3)
        self.t_us += self.dt_us

    def _lag_is_plain(self) -> bool:
        """True while the motors need no reversal logic: no reversal modelled, or every
        rotor asked for the side it turns and none reversing. Only a new command or the
        reversal step change that, so the step asks this only then."""
        if not self._reversal_steps:
            return True
        fc, spin = self._fcmd, self.spin
        return fc[0] * spin[0] > 0.0 and fc[1] * spin[1] > 0.0 and fc[2] * spin[2] > 0.0 \
            and fc[3] * spin[3] > 0.0 and not any(self._reversal_left)

    def _force_for(self, pwm: int) -> float:
        """The thrust curve at `pwm`, remembered (bounded: a PWM is an integer of a few
        thousand values; anything else only refills the table)."""
        table = self._force_of_pwm
        force = table.get(pwm)
        if force is None:
            if len(table) >= FORCE_TABLE_MAX:
                table.clear()
            force = table[pwm] = self.curve.force_for_pwm(pwm)
        return force

    def _step_reversible_motors(self) -> None:
        """The first-order lag, with a 3D ESC's reversal: a rotor asked for the other side
        first spins down (its thrust decays toward zero at the lag, never changing sign) and
        only after `reversal_s` restarts from standstill the other way. Asked back for its
        own side before then, it simply speeds up again (it never stopped)."""
        a = self._alpha
        f, fc, spin, left = self.forces, self._fcmd, self.spin, self._reversal_left
        for i in range(4):
            command = fc[i]
            turning = spin[i]
            if turning == 0:  # at rest it starts whichever way it is asked (forces set from
                # outside, as by a spin-up, say which way it already turns)
                spin[i] = turning = _sign(f[i]) or _sign(command)
            if turning == 0 or command * turning > 0.0:  # at rest, or its own side
                left[i] = 0
            elif command != 0.0 or left[i]:  # the other side asked (or a reversal going on)
                if not left[i]:
                    left[i] = self._reversal_steps
                left[i] -= 1
                if left[i] == 0:  # stopped: the ESC restarts it from zero next step
                    f[i], spin[i] = 0.0, 0
                    self.reversals += 1
                else:
                    f[i] -= a * f[i]
                continue
            f[i] += a * (command - f[i])

    def _disturbance(self) -> float:
        """The paper's d(t) while any motor gives thrust. It stands for what flying adds
        (thrust noise, airflow); a parked vehicle with its motors stopped feels none, or
        the paper's steady part (S_h) would creep it off a pipe that friction holds it on.
        The random stream is drawn either way, so a run stays the same draw by draw."""
        d = self.dist_amp * (self._rng.random() - 0.5) + self.dist_shift
        f0, f1, f2, f3 = self.forces
        # max(|f0|, |f1|, |f2|, |f3|) <= MOTORS_STOPPED_N, the builtin's choice written out
        # (this runs every step on the pipe)
        largest = abs(f0)
        for f in (abs(f1), abs(f2), abs(f3)):
            if f > largest:
                largest = f
        if largest <= MOTORS_STOPPED_N:
            d = 0.0
        self.last_disturbance = d
        return d

    def _step_pipe(self, thrust: float, torque: float) -> bool:
        """One constrained step; True if the vehicle left the pipe (then fly this step)."""
        phi, phi_dot = self.phi, self.phi_dot
        m, r = self.m, self.r
        normal = -thrust + m * self.g * math.cos(phi) - m * r * phi_dot * phi_dot
        if normal < 0.0:
            self._release(thrust)
            return True
        self.normal_force = normal
        d = self._disturbance()
        dt = self.dt
        J = self.J
        gm = self.gravity_moment
        friction_max = self.mu * normal * self.pipe_radius
        if phi_dot == 0.0:
            # Static friction holds the vehicle while the other torques are below its limit.
            driving = torque + gm * math.sin(phi) + J * d
            if abs(driving) <= friction_max:
                return False
        phi, phi_dot = rk4_step(phi, phi_dot, dt, torque, gm, J, d, self.viscous)
        if friction_max > 0.0:
            # Coulomb friction as a velocity clamp: it can stop the motion, never reverse it.
            dv = friction_max / J * dt
            if phi_dot > dv:
                phi_dot -= dv
            elif phi_dot < -dv:
                phi_dot += dv
            else:
                phi_dot = 0.0
        self.phi, self.phi_dot = phi, phi_dot
        self.roll_unwrapped = phi
        self._sync_pipe_pose()
        return False

    def _sync_pipe_pose(self) -> None:
        """Pose and velocity in the world from (phi, phi_dot, heading)."""
        phi, r = self.phi, self.r
        s, c = math.sin(phi), math.cos(phi)
        if self.pipe_heading == 0.0:
            self.q = (math.cos(phi / 2), math.sin(phi / 2), 0.0, 0.0)
            oy = -r * s
            self.wx = self.phi_dot
        else:
            # qz(pi) qx(phi): body x along -x of the world; the offset mirrors in y.
            self.q = (0.0, 0.0, math.sin(phi / 2), math.cos(phi / 2))
            oy = r * s
            self.wx = self.phi_dot
        oz = r * c
        self.py = self.pipe_y + oy
        self.pz = self.pipe_z + oz
        # v = omega x offset, omega = phi_dot along the body x axis (world +-x)
        ax = 1.0 if self.pipe_heading == 0.0 else -1.0
        w = self.phi_dot * ax
        self.vx = 0.0
        self.vy = -w * oz
        self.vz = w * oy
        self.wy = self.wz = 0.0

    def _release(self, thrust: float) -> None:
        self.contact = Contact.AIR
        self.releases += 1
        self._capture_armed = False
        self.normal_force = 0.0
        if thrust > 0.5 * self.m * self.g * max(math.cos(self.phi), 0.0):
            self.events.append(f"took off from the pipe at roll {math.degrees(self.phi):.1f} "
                               "deg")
        else:
            self.fall_offs += 1
            self.events.append(f"left the pipe at roll {math.degrees(self.phi):.1f} deg "
                               f"(push {-thrust:.2f} N)")

    def _step_floor(self, thrust: float) -> None:
        up = -thrust if self.floor_inverted else thrust
        if up > self.m * self.g:
            self.contact = Contact.AIR
            self.releases += 1
            self.events.append("took off from the floor")

    def _step_air(self, thrust: float, tx: float, ty: float, tz: float) -> None:
        dt = self.dt
        m = self.m
        w, x, y, z = self.q
        # body z in the world
        bzx = 2.0 * (x * z + w * y)
        bzy = 2.0 * (y * z - w * x)
        bzz = 1.0 - 2.0 * (x * x + y * y)
        drag = self.drag
        vx, vy, vz = self.vx, self.vy, self.vz
        vx += dt * (thrust * bzx - drag * vx) / m
        vy += dt * (thrust * bzy - drag * vy) / m
        vz += dt * ((thrust * bzz - drag * vz) / m - self.g)
        self.px = px = self.px + dt * vx
        self.py = py = self.py + dt * vy
        self.pz = pz = self.pz + dt * vz
        self.vx, self.vy, self.vz = vx, vy, vz
        # Euler's equations in the body frame
        ixx, iyy, izz = self.ixx, self.iyy, self.izz
        wx, wy, wz = self.wx, self.wy, self.wz
        ad = self.ang_drag
        wx += dt * (tx - (izz - iyy) * wy * wz - ad * wx) / ixx
        wy += dt * (ty - (ixx - izz) * wz * wx - ad * wy) / iyy
        wz += dt * (tz - (iyy - ixx) * wx * wy - ad * wz) / izz
        self.wx, self.wy, self.wz = wx, wy, wz
        # q <- q (x) exp(omega dt / 2)
        angle = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
        if angle > 1e-12:
            half = 0.5 * angle
            sh = math.sin(half) / angle * dt
            dw, dx, dy, dz = math.cos(half), wx * sh, wy * sh, wz * sh
            nw = w * dw - x * dx - y * dy - z * dz
            nx = w * dx + x * dw + y * dz - z * dy
            ny = w * dy - x * dz + y * dw + z * dx
            nz = w * dz + x * dy - y * dx + z * dw
            n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
            w, x, y, z = nw * n, nx * n, ny * n, nz * n
            self.q = (w, x, y, z)
        # the unwrapped roll follows the attitude (the shortest way from the last roll)
        bzz = 1.0 - 2.0 * (x * x + y * y)  # body z's world z component, new attitude
        roll = math.atan2(2.0 * (y * z + w * x), bzz)
        delta = roll - self._last_roll
        if delta > _PI:
            delta -= _TWO_PI
        elif delta < -_PI:
            delta += _TWO_PI
        self.roll_unwrapped += delta
        self._last_roll = roll
        # --- contacts (written in: this runs every free-flight step) ---
        # floor: the lowest point of the gear that faces it, or of the frame when tipped
        reach = self.h_bottom * bzz if bzz >= 0.0 else -self.h_top * bzz
        tilt = 1.0 - bzz * bzz
        side = self.arm_radius * math.sqrt(tilt if tilt > 0.0 else 0.0)  # max(0.0, tilt)
        if side > reach:
            reach = side
        if pz - reach <= self.floor_z:
            self._touch_floor(bzz)
            return
        if not self.pipe_enabled or not self.pipe_x_lo <= px <= self.pipe_x_hi:
            self._capture_armed = True
            return
        dy = py - self.pipe_y
        dz = pz - self.pipe_z
        rho2 = dy * dy + dz * dz
        if rho2 > self._r_squared:
            if rho2 > self._rearm_r_squared:
                self._capture_armed = True
            return
        rho = math.sqrt(rho2) or 1e-9
        uy, uz = dy / rho, dz / rho
        v_radial = vy * uy + vz * uz
        if v_radial >= 0.0 and not self._capture_armed:
            return  # just released, moving away
        self._touch_pipe(rho, uy, uz, v_radial)

    # --- contacts -----------------------------------------------------------------------
    def _touch_pipe(self, rho: float, uy: float, uz: float, v_radial: float) -> None:
        w, x, y, z = self.q
        bzy = 2 * (y * z - w * x)
        bzz = 1 - 2 * (x * x + y * y)
        bxx = 1 - 2 * (y * y + z * z)
        speed = math.sqrt(self.vx * self.vx + self.vy * self.vy + self.vz * self.vz)
        rate = math.sqrt(self.wx * self.wx + self.wy * self.wy + self.wz * self.wz)
        aligned = bzy * uy + bzz * uz >= self.capture_cos and abs(bxx) >= self.capture_cos
        if aligned and speed <= self.capture_speed and rate <= self.capture_rate:
            self._capture(uy, uz)
            return
        # A strike: the vehicle bounces off the pipe (treated as a sphere of radius r).
        self.pipe_strikes += 1
        self.events.append(f"struck the pipe at {speed:.2f} m/s (not captured)")
        if v_radial < 0.0:
            k = (1.0 + self.restitution) * v_radial
            self.vy -= k * uy
            self.vz -= k * uz
        self.py = self.pipe_y + uy * self.r
        self.pz = self.pipe_z + uz * self.r

    def _capture(self, uy: float, uz: float) -> None:
        w, x, y, z = self.q
        bxx = 1 - 2 * (y * y + z * z)
        heading = 0.0 if bxx >= 0 else math.pi
        ax = 1.0 if heading == 0.0 else -1.0
        # The gear seats itself around the pipe: phi is the vehicle's own roll (body z
        # against the pipe axis), and the position slides the little needed to match.
        bzy = 2 * (y * z - w * x)
        bzz = 1 - 2 * (x * x + y * y)
        phi = math.atan2(-ax * bzy, bzz)
        # angular momentum about the pipe axis (direction ax * world x) is kept
        r = self.r
        oy, oz = uy * r, uz * r
        l_orbit = self.m * (oy * self.vz - oz * self.vy) * ax
        r00 = bxx
        r01 = 2 * (x * y - w * z)
        r02 = 2 * (x * z + w * y)
        w_world_x = r00 * self.wx + r01 * self.wy + r02 * self.wz
        phi_dot = (l_orbit + self.ixx * w_world_x * ax) / self.J
        # keep phi on the same turn as the tracked roll
        turns = round((self.roll_unwrapped - phi) / (2 * math.pi))
        self.phi = phi + 2 * math.pi * turns
        self.phi_dot = phi_dot
        self.pipe_heading = heading
        self.contact = Contact.PIPE
        self.captures += 1
        self.events.append(f"landed on the pipe at roll {math.degrees(phi):.1f} deg")
        self.roll_unwrapped = self.phi
        self._sync_pipe_pose()
        self.normal_force = self.m * self.g * math.cos(self.phi)

    def _touch_floor(self, bzz: float) -> None:
        speed = math.sqrt(self.vx * self.vx + self.vy * self.vy + self.vz * self.vz)
        self.touchdowns += 1
        self.last_touchdown_speed = speed
        inverted = bzz < 0.0
        if abs(bzz) < self.settle_cos or speed > self.crash_speed:
            self.crashes += 1
            self.events.append(f"CRASH on the floor at {speed:.2f} m/s, tilt "
                               f"{math.degrees(math.acos(max(-1.0, min(1.0, bzz)))):.0f} deg")
        else:
            gear = "top" if inverted else "bottom"
            self.events.append(f"landed on the floor on the {gear} landing gear at "
                               f"{speed:.2f} m/s")
        w, x, y, z = self.q
        yaw = math.atan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
        self.contact = Contact.FLOOR
        self._settle_floor(yaw, inverted)

    def _settle_floor(self, yaw: float, inverted: bool) -> None:
        self.floor_inverted = inverted
        self.q = quat_from_euler_flu(math.pi if inverted else 0.0, 0.0, yaw)
        self.pz = self.floor_z + (self.h_top if inverted else self.h_bottom)
        self.vx = self.vy = self.vz = 0.0
        self.wx = self.wy = self.wz = 0.0
        roll = math.pi if inverted else 0.0
        turns = round((self.roll_unwrapped - roll) / (2 * math.pi))
        self.roll_unwrapped = roll + 2 * math.pi * turns
        self._last_roll = ardupilot_euler(self.q)[0]
        self.normal_force = 0.0

    # --- views --------------------------------------------------------------------------
    def truth(self) -> TruthState:
        return TruthState(self.t_us, self.contact, (self.px, self.py, self.pz),
                          (self.vx, self.vy, self.vz), self.q, (self.wx, self.wy, self.wz),
                          self.roll_unwrapped, self.phi_dot if self.contact == Contact.PIPE
                          else self.wx, self.normal_force, tuple(self.forces))  # type: ignore

    def pipe_energy(self) -> float:
        """J: kinetic + potential of the constrained rotation (cf. PipeRotation.energy)."""
        return 0.5 * self.J * self.phi_dot ** 2 + self.gravity_moment * math.cos(self.phi)

    def drain_events(self) -> list[str]:
        out, self.events = self.events, []
        return out
