"""The contract's numbers and its small pure helpers."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from bimppi_link import protocol as p


def test_mode_numbers_and_regimes() -> None:
    assert (p.CopterMode.REVERSE, p.CopterMode.INSPECT) == (50, 51)
    assert p.MODE_NAME4 == {p.CopterMode.REVERSE: "REVR", p.CopterMode.INSPECT: "INSP"}
    assert p.regime_of_mode(50) is p.Regime.R
    assert p.regime_of_mode(51) is p.Regime.I
    for stock in (0, 2, 4, 5, 9):
        assert p.regime_of_mode(stock) is p.Regime.N


def test_identity_is_never_a_gcs() -> None:
    assert p.COMPANION_COMPID == 191 and p.COMPANION_COMPID != 0
    assert p.DEFAULT_GCS_SYSID == 255 and p.GCS_COMPID == 190


def test_pwm_ranges_share_the_neutral() -> None:
    for lo, hi in p.PWM_RANGE.values():
        assert lo <= p.PWM_NEUTRAL <= hi
    assert p.PWM_RANGE[p.Regime.N] == (1500, 2000)
    assert p.PWM_RANGE[p.Regime.R] == (1000, 1500)
    assert p.PWM_RANGE[p.Regime.I] == (1000, 2000)


@given(st.integers(1000, 2000))
def test_control_round_trips_every_pwm(pwm: int) -> None:
    c = p.control_from_pwm(pwm)
    assert -1.0 <= c <= 1.0
    assert p.pwm_from_control(c) == pwm


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_hold_pwm_is_always_on_the_push_side(rc: float) -> None:
    pwm = p.hold_pwm(rc)
    assert 1000 <= pwm <= 1500
    if not math.isfinite(rc) or rc <= 1000:
        assert pwm == 1500


def test_hold_pwm_scale() -> None:
    assert p.hold_pwm(2000) == 1000
    assert p.hold_pwm(1500) == 1250
    assert p.throttle_fraction(1650) == 0.65
