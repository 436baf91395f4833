"""The constrained rotation (eq. 23): gravity sign, SDC form over a full turn, integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bimppi_link import config
from bimppi_link.plant import PipeRotation, sinc, taylor_sinc, wrap_pi

PLANT = PipeRotation.from_vehicle(config.load().vehicle)


def test_top_is_unstable_and_bottom_stable() -> None:
    # Errata 1: the centre of mass sits above the axis on top, so gravity pushes it away.
    assert PLANT.acceleration(0.05, 0.0, 0.0) > 0.0
    assert PLANT.acceleration(-0.05, 0.0, 0.0) < 0.0
    # Near the bottom gravity restores: it accelerates the vehicle back toward pi.
    assert PLANT.acceleration(math.pi - 0.05, 0.0, 0.0) > 0.0
    assert PLANT.acceleration(math.pi + 0.05, 0.0, 0.0) < 0.0


def test_gravity_moment_value() -> None:
    assert PLANT.gravity_moment == pytest.approx(1.0454 * 9.81 * 0.12)
    assert PLANT.gravity_torque(math.pi / 2) == pytest.approx(PLANT.gravity_moment)


@given(st.floats(-4 * math.pi, 4 * math.pi))
def test_sdc_form_is_exact_at_every_angle(phi: float) -> None:
    # f(x) * wrap(phi) must equal the gravity term over any number of turns (errata 5).
    f = PLANT.sdc_coefficient(phi)
    assert f * wrap_pi(phi) == pytest.approx(PLANT.gravity_torque(phi) / PLANT.inertia,
                                             abs=1e-9)
    assert 0.0 <= f <= PLANT.gravity_moment / PLANT.inertia + 1e-12


def test_truncated_series_fails_over_a_full_turn() -> None:
    assert taylor_sinc(2 * math.pi) == pytest.approx(7.4, abs=0.1)
    assert sinc(wrap_pi(2 * math.pi)) == pytest.approx(1.0)  # same attitude as the top


def test_sdc_gain_is_periodic_in_attitude() -> None:
    for phi in np.linspace(-3, 3, 13):
        assert PLANT.sdc_coefficient(phi) == pytest.approx(PLANT.sdc_coefficient(phi + 2 * math.pi))


@given(st.floats(-1e6, 1e6))
def test_wrap_pi_range(angle: float) -> None:
    w = wrap_pi(angle)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.sin(w), math.sin(angle), abs_tol=1e-6)


def test_energy_is_conserved_without_torque() -> None:
    phi, rate = 0.3, 0.0
    e0 = PLANT.energy(phi, rate)
    for _ in range(20000):  # 20 s, a swing through the bottom and back
        phi, rate = PLANT.step_rk4(phi, rate, 0.0, 0.0, 0.001)
    assert PLANT.energy(phi, rate) == pytest.approx(e0, rel=1e-6)


def test_disturbance_is_the_papers() -> None:
    from bimppi_link.plant import PaperDisturbance

    d = PaperDisturbance(1.0, 0.5, seed=3).draw(20000)
    assert d.min() >= 0.0 and d.max() <= 1.0
    assert d.mean() == pytest.approx(0.5, abs=0.01)
    assert np.array_equal(d, PaperDisturbance(1.0, 0.5, seed=3).draw(20000))
