"""adaptation.Adaptation hands the controller's friction feed-forward and the delay
predictor the model as flown: the push the mixer applied (not the contact push), and, once
the gravity is trusted, the estimate's gravity and the friction braking a moving gear."""

from __future__ import annotations

import math

import pytest

from bimppi_link import config
from bimppi_link.adaptation import Adaptation
from bimppi_link.delay import DelayPredictor
from bimppi_link.identify import Estimate, PlantParameters, RlsEstimator
from bimppi_link.pipeline import InspectionOutput, InspectionPipeline

CFG = config.load("adaptive")
DT = 0.005
WEIGHT = CFG.vehicle.weight_n
CONTACT = CFG.inspection.contact_margin * WEIGHT
# A payload's vehicle, as the estimator might have found it.
FOUND = PlantParameters(0.037, 1.59, math.radians(-2.2), 0.01, 0.0146)


class Trusting(RlsEstimator):
    """The real estimator, except that it claims to trust FOUND's gravity and friction."""

    def estimate(self) -> Estimate:
        return super().estimate()._replace(trusted=(False, True, True, True, True),
                                           used=FOUND)


def output(push: float, torque: float) -> InspectionOutput:
    """A pipeline output for a push of `push` N and a roll torque, through the mixer."""
    mix = InspectionPipeline(CFG).mixer.mix_inspect(push, torque)
    return InspectionOutput((1500,) * 4, (0.0,) * 4, mix.forces, torque, torque, False,
                            False)


def test_the_friction_feed_forward_presses_with_the_push_the_mixer_applied() -> None:
    adaptation = Adaptation(CFG)
    controller = adaptation.controller
    assert controller.push_n == pytest.approx(CONTACT)
    phi, rate = math.radians(250.0), math.radians(6.0)
    pushed = 1.3 * CONTACT  # what the one-sided mix adds there
    adaptation.update(phi, rate, output(pushed, 1.6), DT)
    assert controller.push_n == pytest.approx(pushed)
    controller.step(phi, rate, phi, rate, DT, 2.5)
    arm = adaptation.estimate.used.friction_arm_m
    assert controller.last_compensation == pytest.approx(
        arm * (pushed + WEIGHT * math.cos(phi)))
    adaptation.update(phi, rate, output(pushed, 1.6)._replace(fault=True), DT)
    assert controller.push_n == pytest.approx(pushed)  # a faulted frame says nothing
    adaptation.reset()
    assert controller.push_n == pytest.approx(CONTACT)


def test_a_push_the_controller_cannot_use_is_ignored() -> None:
    controller = Adaptation(CFG).controller
    for bad in (math.nan, -1.0, math.inf):
        controller.set_push(bad)
        assert controller.push_n == pytest.approx(CONTACT)


def predicting(estimator: RlsEstimator | None = None) -> tuple[Adaptation, DelayPredictor]:
    adaptation = Adaptation(CFG, estimator=estimator)
    predictor = DelayPredictor(adaptation.controller.nominal, delay=0.0, lag_s=0.03)
    adaptation.predictor = predictor
    return adaptation, predictor


def test_untrusted_the_predictor_has_the_configured_plant_and_only_the_hold() -> None:
    adaptation, predictor = predicting()
    phi = math.radians(30.0)
    adaptation.update(phi, 0.1, output(CONTACT, 0.2), DT)
    assert not adaptation.controller.gravity_compensation
    assert predictor.plant == adaptation.controller.nominal
    assert (predictor.com_offset_rad, predictor.kinetic) == (0.0, False)
    assert predictor.coulomb_nm == pytest.approx(
        CFG.adaptive.friction_arm_m * (CONTACT + WEIGHT * math.cos(phi)), rel=1e-6)


def test_trusted_the_predictor_has_the_estimate_whole_until_a_reset() -> None:
    from bimppi_link.adaptation import estimator_settings, nominal_parameters

    trusting = Trusting(nominal_parameters(CFG), WEIGHT, estimator_settings(CFG))
    adaptation, predictor = predicting(trusting)
    phi, pushed = math.radians(250.0), 1.3 * CONTACT
    adaptation.update(phi, 0.1, output(pushed, 1.6), DT)
    assert adaptation.controller.gravity_compensation
    assert predictor.plant.gravity_moment == pytest.approx(FOUND.gravity_moment)
    assert predictor.plant.inertia == pytest.approx(FOUND.inertia)
    assert predictor.com_offset_rad == pytest.approx(FOUND.com_offset_rad)
    assert predictor.kinetic and predictor.viscous_nm_s_rad == pytest.approx(0.01)
    assert predictor.coulomb_nm == pytest.approx(
        FOUND.friction_arm_m * (pushed + WEIGHT * math.cos(phi)), rel=1e-6)
    adaptation.reset()
    assert predictor.plant == adaptation.controller.nominal
    assert (predictor.com_offset_rad, predictor.coulomb_nm, predictor.kinetic) == \
        (0.0, 0.0, False)


def test_the_predictor_is_told_when_the_gear_is_seen_stuck_and_a_reset_forgets_it() -> None:
    adaptation, predictor = predicting()
    for _ in range(60):  # 0.3 s standing still on top: stuck by the low-passed angle
        adaptation.update(0.0, 0.0, output(CONTACT, 0.1), DT)
    assert adaptation.controller.gear_stuck and predictor.seen_stuck
    adaptation.reset()
    assert not predictor.seen_stuck
    for k in range(60):  # rolling at 6 deg/s: never stuck
        adaptation.update(math.radians(0.03 * k), math.radians(6.0), output(CONTACT, 0.3), DT)
    assert not adaptation.controller.gear_stuck and not predictor.seen_stuck


def test_a_gear_seen_stuck_is_predicted_held_up_to_the_torque_that_held_it() -> None:
    adaptation, predictor = predicting()
    phi = math.radians(5.0)
    gravity = adaptation.controller.nominal.gravity_torque(phi)
    adaptation.update(phi, 0.0, output(CONTACT, 0.0), DT)
    model_limit = predictor.coulomb_nm  # the estimate's Coulomb torque there
    torque = model_limit + 0.2 - gravity  # drives 0.2 N m beyond it
    for _ in range(200):  # 1 s still under it: seen stuck, the motor lag settled
        adaptation.update(phi, 0.0, output(CONTACT, torque), DT)
    assert predictor.seen_stuck
    held = predictor.coulomb_nm
    assert held == pytest.approx(model_limit + 0.2, abs=0.01)  # at least what held it
    adaptation.update(phi, 0.0, output(CONTACT, 0.0), DT)
    assert predictor.coulomb_nm == pytest.approx(held)  # still stuck: the bound stays
    for k in range(60):  # rolling at 6 deg/s: not stuck, the model's limit again
        adaptation.update(phi + math.radians(0.03 * k), math.radians(6.0),
                          output(CONTACT, 0.3), DT)
    assert not predictor.seen_stuck
    assert predictor.coulomb_nm == pytest.approx(model_limit, rel=0.01)
    for _ in range(200):
        adaptation.update(phi, 0.0, output(CONTACT, torque), DT)
    assert predictor.coulomb_nm > model_limit + 0.1
    adaptation.reset()
    assert predictor.coulomb_nm == 0.0  # a reset forgets the bound with the estimate
    adaptation.update(phi, 0.0, output(CONTACT, 0.0), DT)
    assert predictor.coulomb_nm == pytest.approx(model_limit, rel=0.01)
