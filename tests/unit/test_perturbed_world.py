"""sim.perturbed: the offline world's pipe presses back with what the motors push (as
sitl/physics.py), so the friction grows where the one-sided mix adds push."""

from __future__ import annotations

import math

import pytest

from bimppi_link import config
from bimppi_link.sim import perturbed
from bimppi_link.sim.perturbed import TruePlant, fly_perimeter

CFG = config.load("adaptive")


def test_the_world_is_pressed_with_the_motors_push(monkeypatch: pytest.MonkeyPatch) -> None:
    pressed: list[tuple[float, float]] = []
    step = perturbed._step_world

    def recording(w, phi, phi_dot, torque, d, push, dt):
        pressed.append((phi, push))
        return step(w, phi, phi_dot, torque, d, push, dt)

    monkeypatch.setattr(perturbed, "_step_world", recording)
    world = TruePlant.from_config(CFG, payload_kg=0.3, payload_offset_m=0.03,
                                  friction_scale=2.0)
    fly_perimeter(CFG, world, True, rate_deg_s=20.0, settle_s=0.5)
    contact = CFG.inspection.contact_margin * CFG.vehicle.weight_n
    # At the first motor lag the motors still ramp from the push they started with.
    settled = pressed[20:]
    assert min(push for _, push in settled) > 0.95 * contact  # never much below it
    # Where gravity needs more torque than the push share gives (the payload's 1.59 N m
    # beside 1.29 N m), the mixer pushes harder to keep the motors reverse.
    heavy = [push for phi, push in settled if abs(math.sin(phi)) > 0.95]
    assert heavy and max(heavy) > 1.15 * contact
