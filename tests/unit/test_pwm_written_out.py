"""The mixer's and ThrustCurve's per-sample paths (the PWM map inlined for speed, the
inverse curve's constants kept, min/max written out) give exactly what the definitions
they replace give, on any input."""

from __future__ import annotations

import math
import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link.mixer import _bounds4
from bimppi_link.protocol import PWM_NEUTRAL, PWM_RANGE, Regime
from bimppi_link.pwm import ThrustCurve

CURVES = st.builds(ThrustCurve, st.floats(0.5, 20.0), st.integers(0, 100),
                   st.sampled_from([0.0, 1e-10, 0.3, 0.65, 1.0]))
FORCE = st.floats(-40.0, 40.0) | st.sampled_from([0.0, -0.0, math.nan, math.inf, 1e-300])


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


@settings(max_examples=300)
@given(CURVES, st.lists(FORCE, min_size=4, max_size=4), st.sampled_from(list(Regime)))
def test_pwm_for_forces_is_the_clamped_rounded_offset_of_each_force(curve, forces,
                                                                    regime) -> None:
    got = curve.pwm_for_forces(tuple(forces), regime)
    if not all(math.isfinite(f) for f in forces):
        assert got.fault and got.pwm == (PWM_NEUTRAL,) * 4
        return
    lo, hi = PWM_RANGE[regime]
    want = tuple(min(max(math.floor(PWM_NEUTRAL + curve.pwm_offset(f) + 0.5), lo), hi)
                 for f in forces)
    assert got.pwm == want and not got.fault


def _root(curve: ThrustCurve, fraction: float) -> float:
    """The throttle of `fraction`, as the formula reads (before its constants were kept)."""
    e = curve.expo
    if e <= 1e-9:
        return fraction
    a = 1.0 - e
    return (-a + math.sqrt(a * a + 4.0 * e * fraction)) / (2.0 * e)


@settings(max_examples=300)
@given(CURVES, st.floats(0.0, 1.0), st.floats(-40.0, 40.0))
def test_the_inverse_curve_is_the_quadratic_root(curve, fraction, force) -> None:
    assert _bits(curve.throttle_for_fraction(fraction)) == _bits(_root(curve, fraction))
    f = min(abs(force) / curve.max_force, 1.0)
    offset = curve.deadband + (500 - curve.deadband) * _root(curve, f)
    want = 0.0 if f <= 0.0 else offset if force > 0.0 else -offset
    assert _bits(curve.pwm_offset(force)) == _bits(want)


FLOAT = st.floats(allow_infinity=True) | st.sampled_from([0.0, -0.0, math.nan])


@settings(max_examples=500)
@given(FLOAT, FLOAT, FLOAT, FLOAT)
def test_the_mixers_bounds_choose_as_the_builtins(a, b, c, d) -> None:
    low, high = _bounds4(a, b, c, d)
    assert _bits(low) == _bits(min(a, b, c, d)) and _bits(high) == _bits(max(a, b, c, d))
