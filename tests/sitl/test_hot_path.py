"""The SITL's per-tick shortcuts (issue 16's speed work) agree exactly with the code they
stand for, on any input: the remembered thrust curve, the written-out permutations and
clamps. test_trajectory_fingerprint.py checks whole runs bit for bit; these check the
inputs those runs never reach."""

from __future__ import annotations

import struct

from hypothesis import given, settings
from hypothesis import strategies as st
from sitl_helpers import make_physics

from sitl.physics import FORCE_TABLE_MAX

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
