"""Motor force <-> PWM for reversible (3D) ESCs, with the regime's range enforced.

1500 us is zero thrust. Away from it, a deadband of `deadband_us` gives nothing, then the
normalised throttle t in [0, 1] spans the rest of the half range, and thrust follows
ArduPilot's MOT_THST_EXPO curve |f| / fmax = (1 - e) t + e t^2, mirrored for reverse.

Safety by construction: `pwm_for_forces` ends with an integer clamp into the regime's range
(N 1500..2000, R 1000..1500, I 1000..2000), so no input, however wrong, can produce a value
outside it; a non-finite force gives 1500 on every motor and raises the fault flag instead of
an exception, because an exception in the output path would stop the stream.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from .protocol import PWM_HALF_RANGE, PWM_NEUTRAL, PWM_RANGE, Regime


class PwmOutput(NamedTuple):  # built every sample: a tuple is the cheapest record
    pwm: tuple[int, int, int, int]
    fault: bool  # a non-finite input was replaced by neutral output


NEUTRAL_OUTPUT = (PWM_NEUTRAL,) * 4
# 1500 as a float: the same sums as with the int, without converting it every time
NEUTRAL_US = float(PWM_NEUTRAL)


class ThrustCurve:
    """The force <-> PWM map of one motor type (both directions alike)."""

    def __init__(self, max_force: float, deadband_us: int, expo: float) -> None:
        if not max_force > 0:
            raise ValueError(f"max_force must be > 0, got {max_force!r}")
        if not 0 <= deadband_us < PWM_HALF_RANGE:
            raise ValueError(f"deadband_us must be in [0, {PWM_HALF_RANGE}), got {deadband_us}")
        if not 0.0 <= expo <= 1.0:
            raise ValueError(f"expo must be in [0, 1], got {expo!r}")
        self.max_force = max_force
        self.deadband = float(deadband_us)
        self.expo = expo
        self._span = PWM_HALF_RANGE - self.deadband
        # the inverse curve's constant parts, once (the same values the formula computes)
        a = 1.0 - expo
        self._minus_a, self._a_squared = -a, a * a
        self._four_e, self._two_e = 4.0 * expo, 2.0 * expo

    def throttle_for_fraction(self, fraction: float) -> float:
        """Inverse of the expo curve: t with (1 - e) t + e t^2 = fraction, fraction in [0, 1]."""
        if self.expo <= 1e-9:
            return fraction
        return (self._minus_a + math.sqrt(self._a_squared + self._four_e * fraction)) \
            / self._two_e

    def pwm_offset(self, force: float) -> float:
        """Microseconds from 1500 (signed, not rounded, not clamped) for a force in N."""
        fraction = abs(force) / self.max_force
        if fraction <= 0.0:
            return 0.0
        if fraction > 1.0:
            fraction = 1.0
        if self.expo <= 1e-9:
            t = fraction
        else:  # throttle_for_fraction, inlined: this runs four times per sample
            t = (self._minus_a + math.sqrt(self._a_squared + self._four_e * fraction)) \
                / self._two_e
        offset = self.deadband + self._span * t
        return offset if force > 0.0 else -offset

    def force_for_pwm(self, pwm: float) -> float:
        """N: the thrust this curve gives at `pwm` (inverse map)."""
        offset = pwm - PWM_NEUTRAL
        magnitude = abs(offset)
        if magnitude <= self.deadband:
            return 0.0
        t = min((magnitude - self.deadband) / self._span, 1.0)
        force = ((1.0 - self.expo) * t + self.expo * t * t) * self.max_force
        return force if offset > 0 else -force

    def pwm_for_forces(self, forces: tuple[float, ...], regime: Regime) -> PwmOutput:
        """Integer PWM per motor, always inside the regime's range."""
        lo, hi = PWM_RANGE[regime]
        out: list[int] = []
        isfinite, floor, sqrt = math.isfinite, math.floor, math.sqrt
        fmax, deadband, span = self.max_force, self.deadband, self._span
        linear = self.expo <= 1e-9
        minus_a, a_squared, four_e, two_e = (self._minus_a, self._a_squared, self._four_e,
                                             self._two_e)
        for force in forces:
            if not isfinite(force):
                return PwmOutput(NEUTRAL_OUTPUT, True)
            # pwm_offset(force), inlined: this runs four times per sample
            fraction = abs(force) / fmax
            if fraction <= 0.0:
                offset = 0.0
            else:
                if fraction > 1.0:
                    fraction = 1.0
                t = fraction if linear else (minus_a + sqrt(a_squared + four_e * fraction)) \
                    / two_e
                offset = deadband + span * t
                if not force > 0.0:
                    offset = -offset
            value = floor(NEUTRAL_US + offset + 0.5)
            out.append(lo if value < lo else hi if value > hi else value)
        return PwmOutput(tuple(out), False)  # type: ignore[arg-type]
