"""identify.RlsEstimator and control.adaptive: convergence, bounds, fallback (issue 14)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

from bimppi_link import config
from bimppi_link.control import IntegralSdreController
from bimppi_link.control.adaptive import MODEL_HANDOVER_NM, AdaptiveIntegralSdreController
from bimppi_link.identify import EstimatorSettings, PlantParameters, RlsEstimator
from bimppi_link.plant import PipeRotation

CFG = config.load("tuned")
PLANT = PipeRotation.from_vehicle(CFG.vehicle)
WEIGHT = CFG.vehicle.weight_n
PUSH = CFG.inspection.contact_margin * WEIGHT
NOMINAL = PlantParameters(PLANT.inertia, PLANT.gravity_moment, 0.0, 0.0, 0.0)
DT = 0.005


def synthetic_flight(true: PlantParameters, estimator: RlsEstimator, seconds: float,
                     seed: int, lag_s: float = 0.03) -> None:
    """The model of identify.py itself, driven by a PD around a ramp with a wobble (the
    rate stays above 3 deg/s, so the gear never sticks), measurement noise on the rate."""
    rng = np.random.default_rng(seed)
    phi, rate, applied = 0.0, math.radians(6.0), 0.0
    sub = 10
    for k in range(round(seconds / DT)):
        t = k * DT
        w = 2.0
        ref = math.radians(6.0) * t + 0.03 * math.sin(w * t)
        ref_rate = math.radians(6.0) + 0.03 * w * math.cos(w * t)
        cmd = -true.gravity_moment * math.sin(phi + true.com_offset_rad) \
            - 2.0 * (phi - ref) - 0.5 * (rate - ref_rate)
        estimator.update(phi, rate + 1e-4 * rng.standard_normal(), cmd, PUSH, DT)
        h = DT / sub
        for _ in range(sub):  # the plant between samples, torque lagged
            applied += (1.0 - math.exp(-h / lag_s)) * (cmd - applied)
            normal = PUSH + WEIGHT * math.cos(phi)
            acc = (applied + true.gravity_moment * math.sin(phi + true.com_offset_rad)
                   - true.viscous_nm_s_rad * rate
                   - true.coulomb_nm(normal) * math.copysign(1.0, rate)) / true.inertia
            rate += acc * h
            phi += rate * h


# No shrinking: each example is a 60 s flight, and the failing parameters are printed anyway.
@settings(max_examples=12, deadline=None, phases=(Phase.explicit, Phase.reuse, Phase.generate))
@given(inertia=st.floats(0.025, 0.06), gravity=st.floats(0.8, 2.0),
       offset=st.floats(-0.1, 0.1), viscous=st.floats(0.0, 0.05),
       arm=st.floats(0.0, 0.02), seed=st.integers(0, 1000))
def test_converges_on_synthetic_data_with_known_parameters(inertia, gravity, offset, viscous,
                                                           arm, seed):
    true = PlantParameters(inertia, gravity, offset, viscous, arm)
    # J is estimated here too: the synthetic data have no disturbance inside phi_dd.
    est = RlsEstimator(NOMINAL, WEIGHT, EstimatorSettings(forgetting=0.9995,
                                                          estimate_inertia=True))
    synthetic_flight(true, est, 60.0, seed)
    e = est.estimate()
    used = e.used
    assert all(e.trusted[1:3]), e
    assert abs(used.gravity_moment - gravity) < 0.02 * gravity
    assert abs(used.com_offset_rad - offset) < math.radians(1.0)
    assert abs(e.theta[4] - arm) < 0.002  # friction arm k, m (0.002: mu 0.025 at 8 cm)
    # J and b are not asserted: on this excitation they trade against each other and stay
    # off by up to 40 % and 0.03 N m s/rad while the covariance claims less (an open point,
    # docs/tuning.md); the controller uses the configured J by default.


def test_no_excitation_keeps_the_prior_and_falls_back():
    est = RlsEstimator(NOMINAL, WEIGHT)
    for _ in range(20000):  # 100 s parked on top: nothing to learn
        est.update(0.0, 0.0, 0.0, PUSH, DT)
    e = est.estimate()
    assert e.samples == 0
    assert e.used == NOMINAL
    assert not any(e.trusted)
    assert np.trace(est.p) <= est.settings.max_trace + 1e-12


def test_constant_rate_does_not_wind_up_the_covariance():
    est = RlsEstimator(NOMINAL, WEIGHT)
    for k in range(40000):  # 200 s at a constant angle and rate: one direction excited
        est.update(1.0, 0.2, 0.3, PUSH, DT)
        assert k < 5 or np.trace(est.p) <= est.settings.max_trace * (1 + 1e-9)
    assert np.all(np.isfinite(est.theta))


def test_non_finite_and_saturated_samples_are_skipped():
    est = RlsEstimator(NOMINAL, WEIGHT)
    before = est.theta.copy()
    for bad in ((math.nan, 0.1, 0.0), (0.0, math.inf, 0.0), (0.0, 0.1, -math.inf)):
        assert not est.update(*bad, PUSH, DT)
    assert not est.update(0.1, 0.1, 0.2, PUSH, DT, saturated=True)
    assert not est.update(0.1, 0.1, 0.2, math.nan, DT)
    assert not est.update(0.1, 0.1, 0.2, PUSH, -DT)
    assert est.rejected == 6
    assert np.array_equal(est.theta, before)


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-10.0, 10.0))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(finite_or_not, finite_or_not, finite_or_not, finite_or_not,
                          st.booleans()), min_size=1, max_size=300))
def test_stays_bounded_on_any_input(samples):
    s = EstimatorSettings(min_samples=0, settle_after_stick_s=0.0)
    est = RlsEstimator(NOMINAL, WEIGHT, s)
    for phi, rate, torque, push, sat in samples:
        est.update(phi, rate, torque, push, DT, sat)
    e = est.estimate()
    lo, hi = s.relative_bounds
    assert np.all(np.isfinite(est.theta)) and np.all(np.isfinite(est.p))
    assert lo * NOMINAL.inertia * 0.999 <= e.used.inertia <= hi * NOMINAL.inertia * 1.001
    assert lo * 0.999 * NOMINAL.gravity_moment <= e.used.gravity_moment \
        <= hi * 1.001 * NOMINAL.gravity_moment
    assert 0.0 <= e.used.friction_arm_m <= s.max_friction_arm_m * 1.001
    assert 0.0 <= e.used.viscous_nm_s_rad <= s.max_viscous_nm_s_rad * 1.001


def _pair():
    w = CFG.controller.sdre
    fixed = IntegralSdreController(PLANT, w.q11, w.q22, w.r, CFG.controller.integral_gain,
                                   integrator_limit_nm=2.0)
    adaptive = AdaptiveIntegralSdreController(
        PLANT, w.q11, w.q22, w.r, CFG.controller.integral_gain, push_n=PUSH,
        weight_n=WEIGHT, gravity_compensation=True, compensated_weights=(4.4, 0.4, 1.0, 1.2),
        integrator_limit_nm=2.0)
    return fixed, adaptive


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-7.0, 7.0), st.floats(-1.0, 1.0), st.floats(-0.1, 0.1),
                          st.floats(-0.2, 0.2)), min_size=1, max_size=30))
def test_untrusted_estimate_is_exactly_the_fixed_law(states):
    fixed, adaptive = _pair()
    adaptive.set_model(RlsEstimator(NOMINAL, WEIGHT).estimate())  # nothing trusted
    for phi, rate, err, ref_rate in states:
        a = fixed.step(phi, rate, phi - err, ref_rate, DT, 2.5)
        b = adaptive.step(phi, rate, phi - err, ref_rate, DT, 2.5)
        assert a == b


def _configured_load_after_a_run(adaptive, phi: float) -> float:
    """Run the configured law with an error so that its integrator carries something; its
    load (torque at zero error) at the last step."""
    for _ in range(50):
        adaptive.step(phi, 0.1, phi - 0.01, 0.1, DT, 2.5)
    assert abs(adaptive.integral) > 1e-3
    return adaptive.load_nm


def test_at_the_switch_to_compensation_the_trusted_model_carries_the_load():
    # The configured law's integrator carries the gravity and swings with the stick-slip;
    # handed over as it stood, its error stayed as a load the soft compensated K_I took
    # seconds to unwind. From the switch the model carries the load: the integrator starts
    # from 0 (here the model's load is within MODEL_HANDOVER_NM of the old law's).
    _, adaptive = _pair()
    phi = 0.02
    old = _configured_load_after_a_run(adaptive, phi)
    adaptive.set_model(PlantParameters(0.04, 1.5, 0.0, 0.0, 0.0))  # trusted, compensate
    assert adaptive.gravity_compensation
    model_load = adaptive.feedforward(phi)
    assert abs(model_load - old) < MODEL_HANDOVER_NM
    at_zero_error = adaptive.step(phi, 0.1, phi, 0.1, DT, 2.5)
    assert adaptive.integral == 0.0
    assert at_zero_error == pytest.approx(model_load, abs=1e-12)


def test_a_model_far_from_the_configured_load_steps_the_torque_by_the_bound_only():
    # A trusted model whose load is far from what the configured law carried: a model
    # error rather than a swing. The integrator keeps the excess.
    _, adaptive = _pair()
    phi = 0.5
    old = _configured_load_after_a_run(adaptive, phi)
    adaptive.set_model(PlantParameters(0.04, 1.5, 0.0, 0.0, 0.0))
    model_load = adaptive.feedforward(phi)
    assert abs(model_load - old) > 3 * MODEL_HANDOVER_NM
    at_zero_error = adaptive.step(phi, 0.1, phi, 0.1, DT, 2.5)
    toward_model = math.copysign(MODEL_HANDOVER_NM, model_load - old)
    assert at_zero_error == pytest.approx(old + toward_model, abs=1e-12)


def test_when_the_gear_has_just_broken_free_the_model_takes_the_whole_load():
    # A warm entry's first breakaway (Adaptation.entered_i): the configured law's
    # integrator held the static friction, which has just let go. Bounded by
    # MODEL_HANDOVER_NM, the excess threw the gear 3-5 deg ahead on the perturbed SITL.
    _, adaptive = _pair()
    phi = 0.5
    old = _configured_load_after_a_run(adaptive, phi)
    adaptive.set_model(PlantParameters(0.04, 1.5, 0.0, 0.0, 0.0), broke_free=True)
    model_load = adaptive.feedforward(phi)
    assert abs(model_load - old) > 3 * MODEL_HANDOVER_NM
    at_zero_error = adaptive.step(phi, 0.1, phi, 0.1, DT, 2.5)
    assert adaptive.integral == 0.0
    assert at_zero_error == pytest.approx(model_load, abs=1e-12)


def test_back_to_the_configured_law_the_load_is_carried_not_the_slip():
    # Trust lost in the middle of a slip: the configured law takes over the load the
    # compensated one carried (its torque at zero error), not the slip's rate term.
    _, adaptive = _pair()
    adaptive.set_model(PlantParameters(0.04, 1.5, 0.05, 0.0, 0.01))
    for _ in range(50):
        adaptive.step(0.5, 0.1, 0.49, 0.1, DT, 2.5)
    adaptive.step(0.5, 0.35, 0.5, 0.1, DT, 2.5)  # slipping at 3.5 x the reference's rate
    load = adaptive.load_nm
    adaptive.set_model(RlsEstimator(NOMINAL, WEIGHT).estimate())  # nothing trusted
    assert not adaptive.gravity_compensation
    at_zero_error = adaptive.step(0.5, 0.1, 0.5, 0.1, DT, 2.5)
    assert at_zero_error == pytest.approx(load, abs=1e-12)


def test_bad_models_are_ignored():
    _, adaptive = _pair()
    adaptive.set_model(PlantParameters(0.04, 1.5, 0.05, 0.0, 0.01))
    adaptive.set_model(PlantParameters(math.nan, 1.5, 0.0, 0.0, 0.0))
    assert adaptive.model.inertia == 0.04


def test_adaptation_facade_feeds_the_estimator_and_logs():
    from bimppi_link.adaptation import Adaptation
    from bimppi_link.pipeline import InspectionPipeline

    cfg = config.load("adaptive")
    adaptation = Adaptation(cfg)
    pipeline = InspectionPipeline(cfg, adaptation.controller)
    push = cfg.inspection.contact_margin * cfg.vehicle.weight_n
    out = pipeline.step(0.3, 0.1, 0.3, 0.1, DT, push)
    adaptation.update(0.3, 0.1, out, DT)
    assert adaptation.estimator.rejected == 0
    faulted = pipeline.step(math.nan, 0.1, 0.3, 0.1, DT, push)
    assert faulted.fault and not adaptation.update(math.nan, 0.1, faulted, DT)
    assert adaptation.estimator.rejected == 1
    rec = adaptation.log_record()
    assert rec["est_samples"] == 0 and rec["gravity_compensation"] is False
    assert rec["used_mgr_nm"] == PLANT.gravity_moment
    assert {"est_k", "est_k_std", "est_k_trusted", "compensation_nm"} <= set(rec)
    adaptation.reset()
    assert adaptation.estimator.rejected == 0
