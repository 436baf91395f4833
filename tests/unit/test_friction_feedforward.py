"""control.adaptive: the friction feed-forward is whole early in a plan's ramp-in (the
gear is held by static friction until it is), and it does not step at the first sample."""

from __future__ import annotations

import math

from bimppi_link import config
from bimppi_link.adaptation import Adaptation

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
