"""Wrench -> four motor forces within the regime's force range, reporting saturation.

Two priorities, as the vehicle needs them:
- inspection (I): the push toward the pipe is kept whole and the roll torque gives way, since
  losing contact is a crash while a torque shortfall is only a tracking error; pitch and yaw
  are zero (the pipe fixes them);
- flight (N, R): as ArduPilot's AP_MotorsMatrix, roll and pitch first, then yaw, and the
  collective moves to fit (in R the forces are mirrored, so the same logic keeps meaning).

Scalar Python on purpose: this runs once per ATTITUDE sample and numpy's per-call overhead
on 4-vectors is larger than the arithmetic.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .protocol import FORCE_RANGE_UNITS, Regime
from .vehicle import Allocation

Sides = tuple[bool, bool, bool, bool]  # per paper motor: True = turning forward (+z)


class MixResult(NamedTuple):  # built every sample: a tuple is the cheapest record
    forces: tuple[float, float, float, float]  # N, paper motor order
    torque: float  # N m: the roll torque actually produced
    saturated: bool  # the demand did not fit and was reduced
    fault: bool = False  # a non-finite input: all forces are zero
    forward: Sides = (False, False, False, False)  # I: the motors left forward (see below)


ZERO_FORCES = (0.0, 0.0, 0.0, 0.0)
ALL_REVERSE: Sides = (False, False, False, False)


def _bounds4(a: float, b: float, c: float, d: float) -> tuple[float, float]:
    """(min(a, b, c, d), max(a, b, c, d)) with the builtins' exact choice (the first
    extreme; NaN as it compares), at a fraction of their cost: CPython 3.11 parses
    keywords on every min/max call."""
    low = high = a
    if b < low:
        low = b
    if b > high:
        high = b
    if c < low:
        low = c
    if c > high:
        high = c
    if d < low:
        low = d
    if d > high:
        high = d
    return low, high


class Mixer:
    def __init__(self, allocation: Allocation, max_motor_force: float) -> None:
        inv = allocation.inverse
        self.fmax = max_motor_force
        # Columns of M^-1: the force pattern of a unit of each wrench component.
        self._thrust_col = tuple(float(v) for v in inv[:, 0])
        self._roll_col = tuple(float(v) for v in inv[:, 1])
        self._pitch_col = tuple(float(v) for v in inv[:, 2])
        self._yaw_col = tuple(float(v) for v in inv[:, 3])
        self._roll_row = tuple(float(v) for v in allocation.matrix[1])
        self._force_ranges = {r: (lo * max_motor_force, hi * max_motor_force)
                              for r, (lo, hi) in FORCE_RANGE_UNITS.items()}
        self._max_push = max_motor_force / max(abs(c) for c in self._thrust_col)
        # The push changes rarely (ramps, RC), the torque every sample: remember the last one.
        self._limits_for: tuple[float, tuple[float, float]] = (math.nan, (0.0, 0.0))

    def force_range(self, regime: Regime) -> tuple[float, float]:
        return self._force_ranges[regime]

    # --- inspection -------------------------------------------------------------------------
    def roll_torque_limits(self, push: float) -> tuple[float, float]:
        """(lowest, highest) roll torque that fits beside a push of `push` N toward the pipe."""
        requested = push
        cached_push, cached = self._limits_for
        if push == cached_push:
            return cached
        push = min(max(push, 0.0), self._max_push)  # what mix_inspect will actually apply
        lo_t, hi_t = -math.inf, math.inf
        fmax = self.fmax
        for tc, rc in zip(self._thrust_col, self._roll_col, strict=True):
            base = -push * tc
            if rc > 0.0:
                hi_t = min(hi_t, (fmax - base) / rc)
                lo_t = max(lo_t, (-fmax - base) / rc)
            elif rc < 0.0:
                hi_t = min(hi_t, (-fmax - base) / rc)
                lo_t = max(lo_t, (fmax - base) / rc)
        self._limits_for = (requested, (lo_t, hi_t))
        return lo_t, hi_t

    def max_push(self) -> float:
        """The largest push toward the pipe the motors can give with no torque."""
        return self._max_push

    def mix_inspect(self, push: float, roll_torque: float) -> MixResult:
        """Forces for a push of `push` N toward the pipe and the roll torque `roll_torque`.

        The push is negative thrust along body z (the landing gear is on the pipe). Contact
        wins: the torque is clipped to what fits; a push beyond the motors is clipped too.
        """
        if not (math.isfinite(push) and math.isfinite(roll_torque)):
            return MixResult(ZERO_FORCES, 0.0, True, fault=True)
        saturated = False
        if push > self._max_push:
            push, saturated = self._max_push, True
        elif push < 0.0:
            push = 0.0
        lo_t, hi_t = self.roll_torque_limits(push)
        torque = lo_t if roll_torque < lo_t else hi_t if roll_torque > hi_t else roll_torque
        saturated = saturated or torque != roll_torque
        tc, rc = self._thrust_col, self._roll_col
        forces = (-push * tc[0] + torque * rc[0], -push * tc[1] + torque * rc[1],
                  -push * tc[2] + torque * rc[2], -push * tc[3] + torque * rc[3])
        return MixResult(forces, torque, saturated)

    def mix_inspect_one_sided(self, push: float, roll_torque: float, forward: Sides,
                              push_ratio: float, min_spin: float) -> MixResult:
        """mix_inspect, plus the least extra push that keeps every motor on its side.

        In I each motor gives its push share plus or minus its torque share, so the push
        alone puts them all in reverse; a torque beyond a motor's push share takes it across
        neutral, which a 3D ESC pays for with a stop and a restart. Pushing harder is always
        allowed (contact wins), so the same force is added to every motor (more push, the
        same torque, pitch and yaw) until each motor that is not `forward` keeps at least
        `min_spin` N of reverse, as long as everything stays within fmax and the push within
        `push_ratio` times the requested one. Only when that cannot be done does a motor
        cross, as mix_inspect has it, and `forward` in the result remembers it: a motor
        stays forward while mix_inspect keeps it forward, so it comes back only once the
        torque has dropped below its push share (hysteresis, not chatter at the edge).
        Where the push is too small for any of that (the ends of the ramps), motors the
        torque would start forward by less than `min_spin` are stopped instead (0 N, in the
        ESC's deadband) by giving up that bit of torque: a sign hysteresis of `min_spin`.

        The saturation flag and the guaranteed push are mix_inspect's exactly, the push is
        never less, and the wrench is always [-push, torque, 0, 0]. The torque is
        mix_inspect's but for such a stop, short then by at most min_spin / |roll share|
        (reported as produced). Pure: the caller keeps `forward` between samples.
        """
        base = self.mix_inspect(push, roll_torque)
        if base.fault:
            return base
        forces = base.forces
        stays_forward = (forward[0] and forces[0] > 0.0, forward[1] and forces[1] > 0.0,
                         forward[2] and forces[2] > 0.0, forward[3] and forces[3] > 0.0)
        applied = min(max(push, 0.0), self._max_push)
        extra = self._extra_push_for_sides(forces, stays_forward, min_spin,
                                           applied * (push_ratio - 1.0))
        if extra is None:  # a crossing is needed: the torque side goes forward ...
            held = self._torque_to_stop_small_asks(forces, stays_forward, applied,
                                                   base.torque, min_spin)
            if held is not None:  # ... unless asked for less than min_spin: stopped instead
                return self.mix_inspect(applied, held)._replace(saturated=base.saturated)
            crossed = (forces[0] > 0.0, forces[1] > 0.0, forces[2] > 0.0, forces[3] > 0.0)
            return base._replace(forward=crossed)
        tc = self._thrust_col
        shifted = (forces[0] - extra * tc[0], forces[1] - extra * tc[1],
                   forces[2] - extra * tc[2], forces[3] - extra * tc[3])
        # Built directly: NamedTuple._replace (a dict of keywords and a map over the fields)
        # costs more than the rest of this common path. base.fault is False here.
        return MixResult(shifted, base.torque, base.saturated, False, stays_forward)

    def _torque_to_stop_small_asks(self, forces: tuple[float, float, float, float],
                                   forward: Sides, push: float, torque: float,
                                   min_spin: float) -> float | None:
        """The torque, nearer zero, that stops every motor the torque would start forward
        by less than min_spin (0 N: in the ESC's deadband), or None if some motor is
        forward for real (remembered, or asked for min_spin or more) or the torque cannot
        do it. Giving up at most min_spin / |roll share| of torque, and none of the push
        (the plain mix of a smaller torque), beats a stop and restart the other way."""
        held = torque
        for force, tc, rc, ahead in zip(forces, self._thrust_col, self._roll_col, forward,
                                        strict=True):
            if force <= 0.0:
                continue
            if ahead or force >= min_spin or tc <= 0.0 or rc * torque <= 0.0:
                return None
            at_zero = push * tc / rc  # this motor's force is zero at this torque
            if abs(at_zero) < abs(held):
                held = at_zero
        return None if held == torque else held

    def _extra_push_for_sides(self, forces: tuple[float, float, float, float],
                              forward: Sides, min_spin: float,
                              most: float) -> float | None:
        """The least extra push e in [0, most] with every motor on its side and within
        fmax (force_i - e tc_i), or None if there is none. Each condition bounds e on one
        side: a linear interval, intersected motor by motor."""
        lowest, highest = 0.0, most
        fmax = self.fmax
        for force, tc, ahead in zip(forces, self._thrust_col, forward, strict=True):
            if tc > 0.0:  # more push lowers this motor's force
                highest = min(highest, (force + fmax) / tc)
                if ahead:
                    highest = min(highest, force / tc)  # not pushed back across
                else:
                    lowest = max(lowest, (force + min_spin) / tc)
            elif tc < 0.0:  # (not in a quad X: more push raises this motor's force)
                highest = min(highest, (force - fmax) / tc)
                if ahead:
                    lowest = max(lowest, force / tc)
                else:
                    highest = min(highest, (force + min_spin) / tc)
            elif not ahead and force > -min_spin:  # the push cannot move it
                return None
        return lowest if lowest <= highest else None

    # --- free flight ------------------------------------------------------------------------
    def mix_flight(self, regime: Regime, thrust: float, roll: float, pitch: float,
                   yaw: float) -> MixResult:
        """Forces for a body wrench in N or R (thrust signed along body z: negative in R).

        Written out for four motors: the SITL autopilot calls this every loop.
        """
        isfinite = math.isfinite
        if not (isfinite(thrust) and isfinite(roll) and isfinite(pitch) and isfinite(yaw)):
            return MixResult(ZERO_FORCES, 0.0, True, fault=True)
        lo, hi = self._force_ranges[regime]  # force_range(regime), without the call
        width = hi - lo
        saturated = False
        rc, pc, yc, tc = self._roll_col, self._pitch_col, self._yaw_col, self._thrust_col
        rp0 = roll * rc[0] + pitch * pc[0]
        rp1 = roll * rc[1] + pitch * pc[1]
        rp2 = roll * rc[2] + pitch * pc[2]
        rp3 = roll * rc[3] + pitch * pc[3]
        low, high = _bounds4(rp0, rp1, rp2, rp3)
        spread = high - low
        if spread > width:  # roll and pitch alone do not fit: scale them down together
            k = width / spread
            rp0, rp1, rp2, rp3 = rp0 * k, rp1 * k, rp2 * k, rp3 * k
            saturated = True
        y0, y1, y2, y3 = yaw * yc[0], yaw * yc[1], yaw * yc[2], yaw * yc[3]
        d0, d1, d2, d3 = rp0 + y0, rp1 + y1, rp2 + y2, rp3 + y3
        low, high = _bounds4(d0, d1, d2, d3)
        if high - low > width:
            # Reduce yaw only, as far as needed (roll and pitch already fit).
            lo_s, hi_s = 0.0, 1.0
            for _ in range(30):
                mid = 0.5 * (lo_s + hi_s)
                t0, t1, t2, t3 = rp0 + mid * y0, rp1 + mid * y1, rp2 + mid * y2, rp3 + mid * y3
                low, high = _bounds4(t0, t1, t2, t3)
                if high - low <= width:
                    lo_s = mid
                else:
                    hi_s = mid
            d0, d1, d2, d3 = rp0 + lo_s * y0, rp1 + lo_s * y1, rp2 + lo_s * y2, rp3 + lo_s * y3
            saturated = True
        # Collective: as asked where it fits, otherwise shifted (the same force added to every
        # motor) until all are in range; the differential is kept.
        f0, f1 = thrust * tc[0] + d0, thrust * tc[1] + d1
        f2, f3 = thrust * tc[2] + d2, thrust * tc[3] + d3
        low, high = _bounds4(f0, f1, f2, f3)
        shift = (lo - low if low < lo else 0.0) + (hi - high if high > hi else 0.0)
        if shift != 0.0:
            saturated = True
            f0, f1, f2, f3 = f0 + shift, f1 + shift, f2 + shift, f3 + shift
        # A last clamp against rounding: nothing leaves the regime's range.
        f0 = lo if f0 < lo else hi if f0 > hi else f0
        f1 = lo if f1 < lo else hi if f1 > hi else f1
        f2 = lo if f2 < lo else hi if f2 > hi else f2
        f3 = lo if f3 < lo else hi if f3 > hi else f3
        rr = self._roll_row
        achieved_roll = f0 * rr[0] + f1 * rr[1] + f2 * rr[2] + f3 * rr[3]
        return MixResult((f0, f1, f2, f3), achieved_roll, saturated)
