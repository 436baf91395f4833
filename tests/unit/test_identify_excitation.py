"""The excitation check on the regressors' information (identify.gram_excitation,
EstimatorSettings.min_gravity_excitation): over a short arc the centre of mass's offset
cannot be told from the Coulomb friction, so the gravity terms are not trusted until the
samples in the estimator's memory separate them."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link import config
from bimppi_link.adaptation import estimator_settings, nominal_parameters
from bimppi_link.identify import EstimatorSettings, RlsEstimator, gram_excitation

CFG = config.load("adaptive")
DT = 0.005
PUSH = CFG.inspection.contact_margin * CFG.vehicle.weight_n
RATE = math.radians(6.0)
THRESHOLD = CFG.adaptive.min_gravity_excitation  # the shipped one


def turn(estimator: RlsEstimator, degrees: float, start: float = 0.0, *,
         gravity: float = 1.6, offset: float = math.radians(3.0), k: float = 0.016,
         rate: float = RATE) -> float:
    """Feed a steady turn (negative degrees: the other way) by eq. 23, by default with a
    heavier, offset load and twice the friction; returns the angle reached."""
    phi, w = start, math.copysign(rate, degrees)
    for _ in range(int(math.radians(abs(degrees)) / rate / DT)):
        normal = PUSH + CFG.vehicle.weight_n * math.cos(phi)
        tau = -gravity * math.sin(phi + offset) + math.copysign(k * normal, w)
        estimator.update(phi, w, tau, PUSH, DT)
        phi += w * DT
    return phi


def estimator(threshold: float = THRESHOLD) -> RlsEstimator:
    settings_ = EstimatorSettings(forgetting=CFG.adaptive.forgetting, motor_lag_s=0.0,
                                  min_gravity_excitation=threshold)
    return RlsEstimator(nominal_parameters(CFG), CFG.vehicle.weight_n, settings_)


def test_the_shipped_configuration_checks_the_excitation() -> None:
    assert estimator_settings(CFG).min_gravity_excitation == THRESHOLD > 0.0


def test_the_gravity_terms_wait_for_the_information() -> None:
    checked, unchecked = estimator(), estimator(0.0)
    turn(checked, 45.0)
    turn(unchecked, 45.0)
    assert unchecked.estimate().trusted[2]  # the covariance alone would trust it here
    e = checked.estimate()
    assert not any(e.trusted[1:3]) and e.excitation < THRESHOLD / 5
    nominal = checked.nominal
    used = e.used  # the configured gravity, not the aliased one
    assert (used.gravity_moment, used.com_offset_rad) == (nominal.gravity_moment, 0.0)


def test_trusted_no_later_than_the_quarter_turn_the_arc_check_waited_for() -> None:
    e = estimator()
    turn(e, 90.0)
    assert e.estimate().trusted[1:3] == (True, True)
    e.restart_filters()  # a HOLD: what was learned is still what was learned
    assert e.estimate().trusted[1:3] == (True, True)
    e.reset()
    assert e.excitation == 0.0 and not e.estimate().trusted[2]


def test_from_the_bottom_the_data_separate_sooner_than_a_quarter_turn() -> None:
    # There the normal force P + W cos(phi) varies most relative to its size.
    e = estimator()
    turn(e, 60.0, start=math.pi)
    assert e.estimate().trusted[1:3] == (True, True)
    top = estimator()
    turn(top, 60.0)
    assert not top.estimate().trusted[2]


def test_a_turn_back_over_a_short_arc_separates_friction_from_gravity() -> None:
    # The Coulomb term changes sign with the direction, the gravity does not: an arc of
    # 20 deg flown there and back carries what 20 deg one way cannot.
    one_way, there_and_back = estimator(), estimator()
    turn(one_way, 40.0)
    turn(there_and_back, -20.0, start=turn(there_and_back, 20.0))
    assert one_way.excitation < THRESHOLD < there_and_back.excitation


@settings(max_examples=25, deadline=None)
@given(start_deg=st.floats(-10.0, 10.0), arc_deg=st.floats(2.0, 45.0),
       gravity=st.floats(0.8, 2.0), offset=st.floats(-0.1, 0.1), k=st.floats(0.0, 0.02),
       forward=st.booleans())
def test_never_trusted_on_a_short_arc_near_the_top(start_deg, arc_deg, gravity, offset, k,
                                                   forward):
    e = estimator()
    turn(e, arc_deg if forward else -arc_deg, math.radians(start_deg), gravity=gravity,
         offset=offset, k=k)
    est = e.estimate()
    assert est.excitation < THRESHOLD and not any(est.trusted[1:3])


@settings(max_examples=15, deadline=None)
@given(gravity=st.floats(0.8, 2.0), offset=st.floats(-0.1, 0.1), k=st.floats(0.002, 0.02),
       start_deg=st.floats(0.0, 360.0))
def test_trusted_with_enough_excitation_and_right(gravity, offset, k, start_deg):
    # A full turn: the memory (about 60 deg at 6 deg/s) always spans enough curvature.
    e = estimator()
    turn(e, 360.0, math.radians(start_deg), gravity=gravity, offset=offset, k=k)
    est = e.estimate()
    assert est.excitation >= THRESHOLD and est.trusted[1:3] == (True, True), est
    assert abs(est.used.gravity_moment - gravity) < 0.02 * gravity
    assert abs(est.used.com_offset_rad - offset) < math.radians(0.5)
    assert abs(est.theta[4] - k) < 0.001  # m


def test_no_excitation_leaves_the_information_empty() -> None:
    e = estimator()
    for _ in range(4000):  # 20 s parked on top: nothing used
        e.update(0.0, 0.0, 0.0, PUSH, DT)
    assert e.excitation == 0.0 and not np.any(e.gram)
    assert not any(e.estimate().trusted)


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-10.0, 10.0))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(finite_or_not, finite_or_not, finite_or_not, st.booleans()),
                min_size=1, max_size=300))
def test_the_information_stays_bounded_on_any_input(samples):
    s = EstimatorSettings(min_samples=0, settle_after_stick_s=0.0,
                          min_gravity_excitation=THRESHOLD)
    e = RlsEstimator(nominal_parameters(CFG), CFG.vehicle.weight_n, s)
    for phi, rate, torque, saturated in samples:
        e.update(phi, rate, torque, PUSH, DT, saturated)
    assert np.all(np.isfinite(e.gram)) and 0.0 <= e.excitation <= 1.0
    # a regressor is at most m g r (1.23 N m) or k (P + W) (0.19 N m) here: 300 samples
    # of them sum to less than 1e3, and forgetting keeps any run below 1.6 / (1 - lambda)
    assert np.max(np.abs(e.gram)) <= 1e3


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=9, max_size=9))
def test_gram_excitation_is_a_number_in_0_1_for_any_matrix(values):
    assert 0.0 <= gram_excitation(np.array(values).reshape(3, 3)) <= 1.0


def test_gram_excitation_orthogonal_and_collinear() -> None:
    assert gram_excitation(np.diag([1.0, 4.0, 1e-6])) == 1.0
    x = np.array([1.0, 2.0, 3.0])
    assert gram_excitation(np.outer(x, x)) < 1e-12
    assert gram_excitation(np.zeros((3, 3))) == 0.0
