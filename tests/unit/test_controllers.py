"""The SDRE family: exact gains = numerical CARE; integrator, anti-windup, bumpless reset."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.linalg import solve_continuous_are

from bimppi_link import config
from bimppi_link.control import (
    IntegralSdreController,
    PidController,
    SdreController,
    ServoSdreController,
    exact_riccati,
    make_controller,
)
from bimppi_link.plant import PipeRotation

CFG = config.load()
PLANT = PipeRotation.from_vehicle(CFG.vehicle)
weights = st.floats(1e-2, 1e2)


@given(phi=st.floats(-2 * math.pi, 2 * math.pi), q11=weights, q22=weights, r=weights,
       sign=st.sampled_from([1.0, -1.0]))
def test_exact_gains_equal_numerical_care(phi: float, q11: float, q22: float, r: float,
                                          sign: float) -> None:
    plant = PipeRotation(PLANT.inertia, PLANT.gravity_moment, sign)
    a, b = plant.sdc_matrices(phi)
    k_num = solve_continuous_are(a, b, np.diag([q11, q22]), np.array([[r]]))
    k_exact = exact_riccati(a[1, 0], b[1, 0], q11, q22, r)
    rel = np.max(np.abs(k_exact - k_num)) / np.max(np.abs(k_num))
    assert rel < 1e-9
    assert np.all(np.linalg.eigvalsh(k_exact) > 0)  # the positive-definite root


@given(f=st.floats(-1e3, 1e3), q11=weights, q22=weights, r=weights)
def test_exact_solution_satisfies_the_riccati_equation(f: float, q11: float, q22: float,
                                                       r: float) -> None:
    g = 1.0 / PLANT.inertia
    a = np.array([[0.0, 1.0], [f, 0.0]])
    b = np.array([[0.0], [g]])
    k = exact_riccati(f, g, q11, q22, r)
    residual = a.T @ k + k @ a + np.diag([q11, q22]) - k @ b @ b.T @ k / r
    scale = max(np.max(np.abs(k @ b @ b.T @ k / r)), q11, q22)
    assert np.max(np.abs(residual)) / scale < 1e-9


def test_closed_form_matches_paper_eq29_at_small_angle() -> None:
    # Eq. 29 with the sign corrected (errata 1), the exact sinc and the paper's weights.
    ctl = SdreController(PLANT, 1.0, 1.5, 1.0)
    J, mgr = PLANT.inertia, PLANT.gravity_moment
    phi = 0.2
    f = mgr * math.sin(phi) / phi / J
    kp = (f + math.sqrt(f**2 + 1.0 / J**2)) * J
    kd = math.sqrt(1.5 + 2.0 * kp * J)
    assert ctl.pd_gains(phi) == pytest.approx((kp, kd))


def test_servo_sdre_gains_come_from_the_augmented_care() -> None:
    ctl = ServoSdreController(PLANT, 1.0, 1.0, 1.5, 1.0)
    k = ctl.riccati(0.4)
    a = np.array([[0, 1, 0], [0, 0, 1], [0, PLANT.sdc_coefficient(0.4), 0]])
    b = np.array([[0], [0], [PLANT.input_gain]])
    residual = a.T @ k + k @ a + np.diag([1.0, 1.0, 1.5]) - k @ b @ b.T @ k
    assert np.max(np.abs(residual)) < 1e-8
    g = ctl.gains(0.4, 0.0)
    assert g.ki > 0 and g.kp > 0 and g.kd > 0


def test_sdre_has_no_integrator() -> None:
    ctl = SdreController(PLANT, 1.0, 1.5, 1.0)
    for _ in range(100):
        ctl.step(0.1, 0.0, 0.0, 0.0, 0.01)
    assert ctl.integral == 0.0


def test_integral_accumulates_the_angle_error() -> None:
    ctl = IntegralSdreController(PLANT, 1.0, 1.5, 1.0, 1.0)
    for _ in range(100):
        ctl.step(0.1, 0.0, 0.0, 0.0, 0.01)
    assert ctl.integral == pytest.approx(0.1, rel=1e-9)


def test_anti_windup_stops_integration_into_saturation() -> None:
    ctl = IntegralSdreController(PLANT, 1.0, 1.5, 1.0, 1.0)
    for _ in range(1000):
        tau = ctl.step(1.0, 0.0, 0.0, 0.0, 0.01, torque_limit=0.5)
    assert tau == -0.5 and ctl.saturated
    assert ctl.integral == 0.0  # never grew while the output was clipped
    # A small error of the other sign leaves saturation: integration resumes.
    ctl.step(-0.1, 0.0, 0.0, 0.0, 0.01, torque_limit=0.5)
    assert not ctl.saturated and ctl.integral == pytest.approx(-0.001)


def test_integrator_limit_bounds_the_integral_torque() -> None:
    ctl = IntegralSdreController(PLANT, 1.0, 1.5, 1.0, 2.0, integrator_limit_nm=0.3)
    for _ in range(10000):
        ctl.step(0.5, 0.0, 0.0, 0.0, 0.01)
    assert ctl.integral * 2.0 == pytest.approx(0.3)


@pytest.mark.parametrize("kind", ["integral_sdre", "servo_sdre", "pid"])
def test_reset_is_bumpless(kind: str) -> None:
    ctl = make_controller(CFG.controller, PLANT, kind)
    ctl.reset(0.7, 0.1, 0.6, 0.1, torque=0.42)
    # With dt -> 0 the next output continues exactly from the torque given.
    assert ctl.step(0.7, 0.1, 0.6, 0.1, 1e-9) == pytest.approx(0.42, abs=1e-6)


def test_reset_clears_an_integrator_free_controller() -> None:
    ctl = make_controller(CFG.controller, PLANT, "sdre")
    ctl.reset(0.7, 0.0, 0.6, 0.0, torque=0.42)
    assert ctl.integral == 0.0


def test_feedforward_cancels_gravity_at_zero_error() -> None:
    ctl = PidController(PLANT, 1.0, 0.0, 0.5, gravity_feedforward=True)
    assert ctl.step(1.0, 0.0, 1.0, 0.0, 1e-9) == pytest.approx(-PLANT.gravity_torque(1.0))


@pytest.mark.parametrize("kind", ["sdre", "integral_sdre", "servo_sdre", "pid"])
def test_factory_builds_each_kind(kind: str) -> None:
    assert make_controller(CFG.controller, PLANT, kind).name == kind


def test_factory_refuses_unknown_kind() -> None:
    with pytest.raises(ValueError, match="unknown controller kind"):
        make_controller(CFG.controller, PLANT, "lqg")


def test_output_limit_is_respected() -> None:
    ctl = make_controller(CFG.controller, PLANT, "integral_sdre")
    assert abs(ctl.step(3.0, 5.0, 0.0, 0.0, 0.005, torque_limit=1.0)) <= 1.0
