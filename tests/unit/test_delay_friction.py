"""delay.DelayPredictor with the gear's Coulomb limit (coulomb_nm): a gear held by static
friction is predicted still, not accelerating under the breakaway torque; with no limit, or
beyond it, the prediction is the frictionless one (only the hold is modelled)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link.config import load
from bimppi_link.delay import SEEN_STUCK_MAX_RATE, STILL_RATE, DelayPredictor
from bimppi_link.plant import PipeRotation

PLANT = PipeRotation.from_vehicle(load("adaptive").vehicle)
DT = 0.005


def predictor(coulomb: float, torque: float) -> DelayPredictor:
    p = DelayPredictor(PLANT, delay=0.01, lag_s=0.03)
    p.coulomb_nm = coulomb
    for k in range(20):
        p.record(k * DT, torque)
    return p


def test_a_stuck_gear_under_the_breakaway_torque_is_predicted_still() -> None:
    torque = 0.2  # N m, below a Coulomb limit of 0.21 on top
    still = predictor(0.21, torque).predict(19 * DT, 0.0, math.radians(0.5))
    assert still == (0.0, 0.0)
    free = predictor(0.0, torque).predict(19 * DT, 0.0, math.radians(0.5))
    assert free[1] > math.radians(5.0)  # frictionless: 40 ms of 0.2 N m
    over = predictor(0.15, torque).predict(19 * DT, 0.0, math.radians(0.5))
    assert over == free  # beyond the limit: moving, the frictionless answer


@settings(max_examples=100, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0))
def test_moving_or_without_a_limit_it_is_the_frictionless_prediction(phi, rate, torque):
    free = predictor(0.0, torque).predict(19 * DT, phi, rate)
    limited = predictor(0.5, torque).predict(19 * DT, phi, rate)
    assert limited == free or limited[1] == 0.0  # or it came to rest and sticks
    if abs(rate) <= STILL_RATE and limited != free:
        assert limited == (phi, 0.0)  # held from the start
    if abs(torque) > 0.5 + PLANT.gravity_moment:  # nothing the limit can hold
        assert limited == free


def test_a_gear_seen_stuck_is_held_whatever_the_noise_on_its_rate() -> None:
    """A rate within SEEN_STUCK_MAX_RATE on a gear the caller has seen stuck is noise: the
    prediction starts at rest, held within the limit, moving from rest beyond it."""
    torque, noisy = 0.2, math.radians(2.5)  # within the limit; a rate above STILL_RATE
    unseen = predictor(0.21, torque).predict(19 * DT, 0.0, noisy)
    assert unseen[1] > noisy  # taken as a motion: predicted accelerating
    seen = predictor(0.21, torque)
    seen.seen_stuck = True
    assert seen.predict(19 * DT, 0.0, noisy) == (0.0, 0.0)
    over = predictor(0.15, torque)  # beyond the limit it moves, from rest
    over.seen_stuck = True
    assert over.predict(19 * DT, 0.0, noisy)[1] > 0.0


@settings(max_examples=100, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0))
def test_seen_stuck_changes_only_a_rate_within_its_gate(phi, rate, torque):
    seen = predictor(0.5, torque)
    seen.seen_stuck = True
    plain = predictor(0.5, torque)
    if abs(rate) > SEEN_STUCK_MAX_RATE:  # a real motion: the prediction is untouched
        assert seen.predict(19 * DT, phi, rate) == plain.predict(19 * DT, phi, rate)
    else:  # as if measured at rest
        assert seen.predict(19 * DT, phi, rate) == plain.predict(19 * DT, phi, 0.0)


def rolling(kinetic: bool, phi: float, rate: float, arm: float, viscous: float,
            offset: float, plant: PipeRotation = PLANT) -> DelayPredictor:
    """A predictor whose torque history is what holds a gear rolling at `rate` by the
    model (cancels its gravity at phi, overcomes its Coulomb and viscous friction)."""
    coulomb = arm * 20.0  # N m: a 20 N normal force
    p = DelayPredictor(plant, delay=0.01, lag_s=0.03)
    p.set_model(plant, offset, coulomb, kinetic=kinetic, viscous_nm_s_rad=viscous)
    torque = -plant.gravity_torque(phi + offset) + math.copysign(coulomb, rate) \
        + viscous * rate
    for k in range(20):
        p.record(k * DT, torque)
    return p


@settings(max_examples=100, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(math.radians(3.0), math.radians(30.0)),
       st.sampled_from((1.0, -1.0)), st.floats(0.004, 0.03), st.floats(0.0, 0.05),
       st.floats(-0.1, 0.1))
def test_a_rolling_gear_held_at_its_rate_by_the_model_is_predicted_at_that_rate(
        phi, speed, direction, arm, viscous, offset):
    rate = direction * speed
    horizon = 0.04  # s: delay + lag
    p, w = rolling(True, phi, rate, arm, viscous, offset).predict(19 * DT, phi, rate)
    # What is left is gravity's change over the 0.2-1.2 deg travelled: |dg/dphi| <= m g r.
    slack = PLANT.gravity_moment / PLANT.inertia * abs(rate) * horizon * horizon
    assert w == pytest.approx(rate, abs=slack + 1e-9)
    assert p == pytest.approx(phi + rate * horizon, abs=slack * horizon + 1e-9)
    # Without the braking the friction torque is read as acceleration.
    free = rolling(False, phi, rate, arm, viscous, offset).predict(19 * DT, phi, rate)[1]
    assert (free - rate) * direction > 0.5 * arm * 20.0 / PLANT.inertia * horizon


@settings(max_examples=100, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-0.5, 0.5), st.floats(0.0, 0.5))
def test_braking_stops_a_gear_never_reverses_it(phi, rate, coulomb):
    p = DelayPredictor(PLANT, delay=0.01, lag_s=0.03)
    p.set_model(PLANT, 0.0, coulomb, kinetic=True)
    torque = -PLANT.gravity_torque(phi)  # nothing drives it but its own rate
    for k in range(20):
        p.record(k * DT, torque)
    w = p.predict(19 * DT, phi, rate)[1]
    # The torque cancels gravity only to round-off (1e-16 rad/s): below that no sign counts.
    reversed_by = -w if rate > 0 else w if rate < 0 else 0.0
    assert reversed_by <= 1e-12, (w, rate)
    assert abs(w) <= abs(rate) + PLANT.gravity_moment / PLANT.inertia * 0.04 \
        * (abs(rate) * 0.04 + 1e-3)


@settings(max_examples=100, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0),
       st.floats(-0.2, 0.2))
def test_the_centre_of_mass_offset_shifts_the_gravity_torque(phi, rate, torque, offset):
    shifted = DelayPredictor(PLANT, delay=0.01, lag_s=0.03)
    shifted.set_model(PLANT, offset)
    plain = DelayPredictor(PLANT, delay=0.01, lag_s=0.03)
    for k in range(20):
        shifted.record(k * DT, torque)
        plain.record(k * DT, torque)
    p, w = shifted.predict(19 * DT, phi, rate)
    q, v = plain.predict(19 * DT, phi + offset, rate)
    assert p == pytest.approx(q - offset, abs=1e-9) and w == pytest.approx(v, abs=1e-9)


def test_a_bad_model_is_refused() -> None:
    p = DelayPredictor(PLANT, delay=0.01)
    p.set_model(PLANT, 0.01, 0.2, kinetic=True)
    for bad in ((math.nan, 0.2, 0.0), (0.0, -0.1, 0.0), (0.0, 0.2, math.inf)):
        p.set_model(PipeRotation(1.0, 1.0), bad[0], bad[1], kinetic=False,
                    viscous_nm_s_rad=bad[2])
        assert (p.plant, p.com_offset_rad, p.coulomb_nm, p.kinetic) == (PLANT, 0.01, 0.2, True)
