"""control.adaptive against the gear's friction: the feed-forward is whole early in a plan's
ramp-in (the gear is held by static friction until it is) and does not step at the first
sample; the integrator holds while the gear is stuck ahead of the reference and runs faster
while it is stuck behind."""

from __future__ import annotations

import math

import pytest

from bimppi_link import config
from bimppi_link.adaptation import Adaptation
from bimppi_link.control.adaptive import STUCK_BEHIND_INTEGRAL_RATE

CFG = config.load("adaptive")
DT = 0.005


def test_the_whole_coulomb_torque_within_half_a_second_of_a_gentle_ramp() -> None:
    controller = Adaptation(CFG).controller  # the configured friction, nothing learned
    accel = math.radians(CFG.inspection.plan_accel_deg_s2)
    normal = controller.push_n + controller.weight_n  # on top
    coulomb = CFG.adaptive.friction_arm_m * normal
    assert coulomb > 0.0
    previous = 0.0
    for k in range(1, round(0.5 / DT) + 1):
        t = k * DT
        controller.step(0.0, 0.0, 0.5 * accel * t * t, accel * t, DT, 2.5)
        ff = controller.last_compensation
        assert ff - previous < 0.1 * coulomb  # fades in: no step
        previous = ff
    assert math.isclose(previous, coulomb, rel_tol=1e-6)


def _integral_after(stuck: bool, error: float, enabled: bool = True) -> tuple[float, float]:
    controller = Adaptation(CFG).controller
    controller.stiction_integrator = enabled
    rate = math.radians(6.0)
    controller.step(0.2, 0.0, 0.2, rate, DT, 2.5)
    controller.gear_stuck = stuck
    before = controller.integral
    controller.step(0.2, 0.0, 0.2 - error, rate, DT, 2.5)
    return before, controller.integral


def test_the_integrator_holds_while_stuck_ahead_and_hurries_while_stuck_behind() -> None:
    assert CFG.adaptive.stiction_integrator
    before, after = _integral_after(stuck=True, error=0.02)  # ahead, stuck: waits
    assert after == before
    before, after = _integral_after(stuck=True, error=-0.02)  # behind, stuck: faster
    assert after == pytest.approx(before - STUCK_BEHIND_INTEGRAL_RATE * 0.02 * DT)
    assert STUCK_BEHIND_INTEGRAL_RATE > 1.0
    for stuck, error, enabled in ((False, -0.02, True), (False, 0.02, True),
                                  (True, 0.02, False), (True, -0.02, False)):
        before, after = _integral_after(stuck, error, enabled)
        assert after == pytest.approx(before + error * DT)  # moving, or off


def test_hurrying_keeps_the_integrator_within_its_limit() -> None:
    controller = Adaptation(CFG).controller
    controller.integrator_limit_nm = 0.05
    rate = math.radians(6.0)
    controller.step(0.0, 0.0, 0.0, rate, DT, 2.5)
    controller.gear_stuck = True
    bound = 0.05 / controller.integral_gain
    for _ in range(2000):  # 10 s stuck 0.1 rad behind
        controller.step(0.0, 0.0, 0.1, rate, DT, 2.5)
        assert abs(controller.integral) <= bound + 1e-12
    assert abs(controller.integral) == pytest.approx(bound)


def test_the_adaptation_tells_the_controller_when_the_gear_is_still() -> None:
    from bimppi_link.pipeline import InspectionPipeline

    adaptation = Adaptation(CFG)
    pipeline = InspectionPipeline(CFG, adaptation.controller)
    push = CFG.inspection.contact_margin * CFG.vehicle.weight_n
    seen = []
    for k in range(60):
        phi = 0.0 if k < 40 else math.radians(6.0) * (k - 40) * DT * 10  # still, then fast
        out = pipeline.step(phi, 0.0, phi, 0.0, DT, push)
        adaptation.update(phi, 0.0, out, DT)
        seen.append(adaptation.controller.gear_stuck)
    assert not seen[0] and all(seen[25:40]) and not seen[-1]


def test_a_plan_leaving_from_rest_drops_what_static_friction_held() -> None:
    controller = Adaptation(CFG).controller
    for _ in range(400):  # at rest on top, 0.3 deg behind a still reference
        controller.step(0.0, 0.0, math.radians(0.3), 0.0, DT, 2.5)
    held = controller.last_torque
    assert held > 0.1  # N m: the integrator's charge, which static friction took
    accel = math.radians(CFG.inspection.plan_accel_deg_s2)
    first = controller.step(0.0, 0.0, math.radians(0.3), accel * DT, DT, 2.5)
    # The model's holding torque on top is 0; what remains is this sample's P, D and
    # feed-forward, not the charge.
    assert abs(first) < 0.05 < held - first
