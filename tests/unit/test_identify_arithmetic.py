"""identify.py's per-sample arithmetic, written out in floats, against numpy's.

The estimator's update and the excitation check run every sample of an adaptive flight,
so they are written without numpy (whose per-call cost on 5 x 5 matrices was most of
their time). Here the same RLS step is done the textbook way with numpy, and the least
eigenvalue by LAPACK, on whatever hypothesis draws: the two must agree to rounding."""

from __future__ import annotations

import doctest
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link import identify
from bimppi_link.identify import (
    ALIASING,
    EstimatorSettings,
    PlantParameters,
    RlsEstimator,
    gram_excitation,
)

NOMINAL = PlantParameters(0.037, 1.2, 0.02, 0.01, 0.01)
# Bounds far away, so that the projection never acts and the step alone is compared.
WIDE = EstimatorSettings(relative_bounds=(1e-6, 1e6), max_viscous_nm_s_rad=1e6,
                         max_friction_arm_m=1e6, estimate_inertia=True, max_trace=1e6)


def numpy_step(theta: np.ndarray, p: np.ndarray, gram: np.ndarray, x: np.ndarray, y: float,
               lam: float, max_trace: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RLS with forgetting, the textbook form: gain, estimate, covariance, trace bound."""
    px = p @ x
    gain = px / (lam + x @ px)
    theta = theta + gain * (y - x @ theta)
    p = (p - np.outer(gain, px)) / lam
    p = 0.5 * (p + p.T)
    if np.trace(p) > max_trace:
        p *= max_trace / np.trace(p)
    xa = x[list(ALIASING)]
    return theta, p, lam * gram + np.outer(xa, xa)


regressor = st.floats(-3.0, 3.0)
steps = st.lists(st.tuples(st.tuples(regressor, regressor, regressor, regressor, regressor),
                           st.floats(-5.0, 5.0)), min_size=1, max_size=60)


@settings(max_examples=200)
@given(steps)
def test_the_rls_step_is_numpys(samples):
    est = RlsEstimator(NOMINAL, 3.6, WIDE)
    theta, p, gram = est.theta, est.p, est.gram
    theta0 = theta.copy()
    for x, y in samples:
        theta, p, gram = numpy_step(theta, p, gram, np.array(x), y, WIDE.forgetting,
                                    WIDE.max_trace)
        if theta[0] < 1e-6 * theta0[0] or np.any(theta[3:] < 0.0) \
                or math.hypot(theta[1], theta[2]) < 1e-6 * math.hypot(theta0[1], theta0[2]):
            return  # the projection acts (J, |G| > 0, friction >= 0): the two differ on purpose
        assert est._rls(x, y)
        scale = 1.0 + np.abs(theta)
        assert np.all(np.abs(est.theta - theta) <= 1e-9 * scale), (est.theta, theta)
        assert np.allclose(est.p, p, rtol=1e-9, atol=1e-12)
        assert np.array_equal(est.p, est.p.T)
        assert np.allclose(est.gram, gram, rtol=1e-9, atol=1e-12)


@settings(max_examples=300)
@given(st.lists(st.floats(-10.0, 10.0), min_size=9, max_size=9),
       st.lists(st.floats(1e-3, 1e3), min_size=3, max_size=3))
def test_the_least_eigenvalue_is_lapacks(values, scales):
    # Any Gram matrix with no empty column: A^T A, its columns scaled by any units.
    a = np.array(values).reshape(3, 3) * np.array(scales)
    gram = a.T @ a
    d = np.diag(gram)
    if np.any(d <= 1e-12 * np.max(d)):
        return
    inv = 1.0 / np.sqrt(d)
    lapack = np.linalg.eigvalsh(gram * np.outer(inv, inv))[0]
    assert math.isclose(gram_excitation(gram), min(max(lapack, 0.0), 1.0), abs_tol=1e-9)


def test_the_least_eigenvalue_of_nearly_collinear_regressors_is_resolved() -> None:
    # The excitation threshold is about 1e-3: near it the closed form must not round away.
    for eps in (1e-2, 1e-3, 1e-4):
        x = np.array([[1.0, 1.0 + eps, 0.3], [0.5, 0.5 - eps, 1.0], [0.2, 0.2, 0.4]])
        gram = x.T @ x
        inv = 1.0 / np.sqrt(np.diag(gram))
        lapack = np.linalg.eigvalsh(gram * np.outer(inv, inv))[0]
        assert math.isclose(gram_excitation(gram), lapack, rel_tol=1e-6)


def test_the_module_examples() -> None:
    failed, tried = doctest.testmod(identify)
    assert tried > 0 and failed == 0
