"""breakaway.Breakaway: the friction arm read at the instant the gear breaks free, on a
synthetic stick-then-slip with known parameters, and its refusals (issue 14, lever 1)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link import config
from bimppi_link.adaptation import Adaptation
from bimppi_link.breakaway import Breakaway

CFG = config.load("adaptive")
WEIGHT = CFG.vehicle.weight_n
PUSH = CFG.inspection.contact_margin * WEIGHT
DT = 0.005
INERTIA = 0.04


def stick_then_slip(arm: float, gravity: float, start: float, ramp: float, seed: int,
                    noise_rad: float = 0.002):
    """A vehicle held by static friction at `start` while the torque ramps at `ramp` N m/s
    (the plant feels it through a 30 ms lag), then sliding: yields (measured phi, torque
    commanded) samples and returns nothing. Same world model as sitl/physics.py."""
    rng = np.random.default_rng(seed)
    hold = -gravity * math.sin(start)  # what holds it at rest on the configured model
    phi, rate, felt = start, 0.0, hold
    seconds = 2.0 + 1.5 * arm * (PUSH + WEIGHT) / abs(ramp)  # well past the breakaway
    for k in range(round(seconds / DT)):
        cmd = hold + ramp * max(k * DT - 1.0, 0.0)  # still for 1 s, then the ramp
        yield phi + noise_rad * rng.standard_normal(), cmd
        felt += (1.0 - math.exp(-DT / 0.03)) * (cmd - felt)
        limit = arm * (PUSH + WEIGHT * math.cos(phi))
        drive = felt + gravity * math.sin(phi)
        if rate == 0.0 and abs(drive) <= limit:
            continue
        rate += (drive - math.copysign(limit, drive if rate == 0.0 else rate)) / INERTIA * DT
        phi += rate * DT


@settings(max_examples=40, deadline=None)
@given(arm=st.floats(0.003, 0.03), gravity=st.floats(0.8, 2.0),
       start=st.floats(-0.15, 0.15), ramp=st.floats(0.1, 0.6), sign=st.sampled_from((1, -1)),
       seed=st.integers(0, 1000))
def test_reads_the_friction_arm_of_a_known_stick_slip(arm, gravity, start, ramp, sign, seed):
    b = Breakaway(WEIGHT)
    found = []
    for phi, cmd in stick_then_slip(arm, gravity, start, sign * ramp, seed):
        k = b.update(phi, cmd, PUSH, DT, gravity, 0.0, sign * 0.1)
        if k is not None:
            found.append(k)
    assert found, "no breakaway seen"
    # The first one, in torque: within 10 % or 0.02 N m (the angle noise's floor), plus
    # what the ramp adds in 30 ms (the onset is found to about that through the filters).
    normal = PUSH + WEIGHT * math.cos(start)
    assert abs(found[0] - arm) * normal <= max(0.10 * arm * normal, 0.02) + 0.03 * ramp


def test_no_breakaway_against_the_reference_nor_at_rest_nor_when_implausible():
    against, still, wild = Breakaway(WEIGHT), Breakaway(WEIGHT), Breakaway(WEIGHT)
    for phi, cmd in stick_then_slip(0.01, 1.2, 0.0, 0.3, 0):
        assert against.update(phi, cmd, PUSH, DT, 1.2, 0.0, -0.1) is None
        assert still.update(phi, cmd, PUSH, DT, 1.2, 0.0, 0.0) is None
        # A gravity model 30 N m off reads a friction beyond any pipe's: refused.
        assert wild.update(phi, cmd, PUSH, DT, 1.2, 30.0, 0.1) is None
    assert wild.refused >= 1 and wild.measured == 0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-1e6, 1e6), st.floats(-1.0, 1.0), st.floats(-5.0, 5.0)),
                max_size=60))
def test_any_input_gives_none_or_a_bounded_arm(samples):
    b = Breakaway(WEIGHT)
    for phi, torque, push, dt, rate in samples:
        k = b.update(phi, torque, push, dt, 1.2, 0.1, rate)
        assert k is None or 0.0 < k <= b.settings.max_friction_arm_m


def test_the_adaptation_flies_the_measured_friction_until_its_own_is_trusted():
    adaptation = Adaptation(CFG)
    assert adaptation.estimate.used.friction_arm_m == CFG.adaptive.friction_arm_m
    adaptation.estimator.seed_friction(0.016)  # what a breakaway hands over
    adaptation.reset()  # an entry (another pipe): forgotten
    assert adaptation.estimator.friction_seed is None
    adaptation.estimator.seed_friction(0.016)
    e = adaptation.estimator.estimate()
    assert not e.trusted[4] and e.used.friction_arm_m == 0.016
    adaptation.estimator.seed_friction(math.inf)  # ignored
    assert adaptation.estimator.friction_seed == 0.016
