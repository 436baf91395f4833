"""delay.DelayPredictor with the gear's Coulomb limit (coulomb_nm): a gear held by static
friction is predicted still, not accelerating under the breakaway torque; with no limit, or
beyond it, the prediction is the frictionless one (only the hold is modelled)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link.config import load
from bimppi_link.delay import STILL_RATE, DelayPredictor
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
