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


class MixResult(NamedTuple):  # built every sample: a tuple is the cheapest record
    forces: tuple[float, float, float, float]  # N, paper motor order
    torque: float  # N m: the roll torque actually produced
    saturated: bool  # the demand did not fit and was reduced
    fault: bool = False  # a non-finite input: all forces are zero


ZERO_FORCES = (0.0, 0.0, 0.0, 0.0)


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
        self._max_push = max_motor_force / max(abs(c) for c in self._thrust_col)
        # The push changes rarely (ramps, RC), the torque every sample: remember the last one.
        self._limits_for: tuple[float, tuple[float, float]] = (math.nan, (0.0, 0.0))

    def force_range(self, regime: Regime) -> tuple[float, float]:
        lo, hi = FORCE_RANGE_UNITS[regime]
        return lo * self.fmax, hi * self.fmax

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

    # --- free flight ------------------------------------------------------------------------
    def mix_flight(self, regime: Regime, thrust: float, roll: float, pitch: float,
                   yaw: float) -> MixResult:
        """Forces for a body wrench in N or R (thrust signed along body z: negative in R)."""
        if not all(math.isfinite(v) for v in (thrust, roll, pitch, yaw)):
            return MixResult(ZERO_FORCES, 0.0, True, fault=True)
        lo, hi = self.force_range(regime)
        width = hi - lo
        saturated = False
        rp = [roll * r + pitch * p for r, p in zip(self._roll_col, self._pitch_col, strict=True)]
        spread = max(rp) - min(rp)
        if spread > width:
            scale = width / spread
            rp = [v * scale for v in rp]
            saturated = True
        yw = [yaw * c for c in self._yaw_col]
        diff = [a + b for a, b in zip(rp, yw, strict=True)]
        spread = max(diff) - min(diff)
        if spread > width:
            # Reduce yaw only, as far as needed (roll/pitch already fit).
            lo_s, hi_s = 0.0, 1.0
            for _ in range(30):
                mid = 0.5 * (lo_s + hi_s)
                trial = [a + mid * b for a, b in zip(rp, yw, strict=True)]
                if max(trial) - min(trial) <= width:
                    lo_s = mid
                else:
                    hi_s = mid
            diff = [a + lo_s * b for a, b in zip(rp, yw, strict=True)]
            saturated = True
        # Collective: as asked where it fits, otherwise shifted (the same force added to every
        # motor) until all are in range; the differential is kept.
        total = [thrust * c + d for c, d in zip(self._thrust_col, diff, strict=True)]
        shift = max(lo - min(total), 0.0) + min(hi - max(total), 0.0)
        if shift != 0.0:
            saturated = True
        forces = tuple(min(max(f + shift, lo), hi) for f in total)
        achieved_roll = sum(f * y for f, y in zip(forces, self._roll_row, strict=True))
        return MixResult(forces, achieved_roll, saturated)  # type: ignore[arg-type]
