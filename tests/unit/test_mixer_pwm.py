"""Mixer and PWM map: safety by construction, proven for any input."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bimppi_link import config
from bimppi_link.mixer import Mixer
from bimppi_link.pipeline import InspectionPipeline
from bimppi_link.protocol import PWM_NEUTRAL, PWM_RANGE, Regime
from bimppi_link.pwm import ThrustCurve
from bimppi_link.vehicle import Allocation

CFG = config.load()
ALLOC = Allocation.from_vehicle(CFG.vehicle)
FMAX = CFG.vehicle.max_motor_force_n
MIXER = Mixer(ALLOC, FMAX)
CURVE = ThrustCurve(FMAX, CFG.pwm.deadband_us, CFG.pwm.thrust_expo)
PUSH = CFG.inspection.contact_margin * CFG.vehicle.weight_n

any_float = st.floats(allow_nan=True, allow_infinity=True)
regimes = st.sampled_from(list(Regime))


@given(forces=st.lists(any_float, min_size=4, max_size=4), regime=regimes)
def test_pwm_always_in_the_regime_range(forces: list[float], regime: Regime) -> None:
    out = CURVE.pwm_for_forces(tuple(forces), regime)
    lo, hi = PWM_RANGE[regime]
    assert all(isinstance(p, int) and lo <= p <= hi for p in out.pwm)
    if not all(map(math.isfinite, forces)):
        assert out.fault and out.pwm == (PWM_NEUTRAL,) * 4
    else:
        assert not out.fault


@given(phi=any_float, rate=any_float, ref=any_float, ref_rate=any_float, dt=any_float,
       push=any_float)
def test_pipeline_output_is_always_safe(phi: float, rate: float, ref: float,
                                        ref_rate: float, dt: float, push: float) -> None:
    pipe = InspectionPipeline(CFG)
    out = pipe.step(phi, rate, ref, ref_rate, dt, push)
    assert all(isinstance(p, int) and 1000 <= p <= 2000 for p in out.pwm)
    assert all(-1.0 <= c <= 1.0 for c in out.controls)
    inputs = (phi, rate, ref, ref_rate, dt, push)
    if not all(map(math.isfinite, inputs)) or not dt > 0:
        assert out.fault and out.pwm == (PWM_NEUTRAL,) * 4


@given(st.floats(-FMAX, FMAX))
def test_force_pwm_round_trip(force: float) -> None:
    pwm = CURVE.pwm_for_forces((force,) * 4, Regime.I).pwm[0]
    back = CURVE.force_for_pwm(pwm)
    # One microsecond of quantisation is at most a few percent of fmax at the curve's steepest.
    assert back == pytest.approx(force, abs=0.03 * FMAX)
    assert back == 0.0 or math.copysign(1, back) == math.copysign(1, force)


def test_zero_force_is_1500_and_deadband_gives_nothing() -> None:
    assert CURVE.pwm_for_forces((0.0,) * 4, Regime.I).pwm == (1500,) * 4
    db = CFG.pwm.deadband_us
    assert CURVE.force_for_pwm(1500 + db) == 0.0
    assert CURVE.force_for_pwm(1500 - db) == 0.0
    assert CURVE.force_for_pwm(1500 + db + 5) > 0.0
    assert CURVE.force_for_pwm(2000) == pytest.approx(FMAX)
    assert CURVE.force_for_pwm(1000) == pytest.approx(-FMAX)


def test_thrust_curve_is_monotonic() -> None:
    forces = [CURVE.force_for_pwm(p) for p in range(1000, 2001)]
    assert all(b >= a for a, b in itertools.pairwise(forces))


def test_expo_bends_the_curve() -> None:
    linear = ThrustCurve(FMAX, 0, 0.0)
    assert linear.force_for_pwm(1750) == pytest.approx(FMAX / 2)
    assert CURVE.force_for_pwm(1750) < FMAX / 2  # expo: less thrust at half stick


@pytest.mark.parametrize(("regime", "force", "expected"), [
    (Regime.N, -5.0, 1500), (Regime.R, 5.0, 1500), (Regime.I, 1e9, 2000),
    (Regime.I, -1e9, 1000), (Regime.N, 1e9, 2000), (Regime.R, -1e9, 1000)])
def test_wrong_direction_is_clamped_to_neutral(regime: Regime, force: float,
                                               expected: int) -> None:
    assert CURVE.pwm_for_forces((force,) * 4, regime).pwm == (expected,) * 4


def test_curve_refuses_bad_parameters() -> None:
    with pytest.raises(ValueError, match="max_force"):
        ThrustCurve(0.0, 20, 0.5)
    with pytest.raises(ValueError, match="deadband"):
        ThrustCurve(9.8, 600, 0.5)
    with pytest.raises(ValueError, match="expo"):
        ThrustCurve(9.8, 20, 2.0)


@given(torque=st.floats(-10, 10))
def test_inspect_mix_keeps_the_push(torque: float) -> None:
    mix = MIXER.mix_inspect(PUSH, torque)
    wrench = ALLOC.wrench(mix.forces)
    assert wrench[0] == pytest.approx(-PUSH)  # contact wins
    assert wrench[1] == pytest.approx(mix.torque)
    assert wrench[2] == pytest.approx(0.0, abs=1e-9) and wrench[3] == pytest.approx(0.0, abs=1e-9)
    assert all(-FMAX - 1e-9 <= f <= FMAX + 1e-9 for f in mix.forces)
    lo, hi = MIXER.roll_torque_limits(PUSH)
    assert mix.saturated == (not lo <= torque <= hi)


def test_inspect_torque_limit_matches_geometry() -> None:
    # Each motor has fmax - push/4 left; four of them at Ly give the roll torque.
    lo, hi = MIXER.roll_torque_limits(PUSH)
    expected = 4 * 0.10 * (FMAX - PUSH / 4)
    assert hi == pytest.approx(expected) and lo == pytest.approx(-expected)


def test_motors_1_and_3_share_a_side_in_inspection() -> None:
    mix = MIXER.mix_inspect(PUSH, 0.8)
    assert mix.forces[0] == pytest.approx(mix.forces[2])
    assert mix.forces[1] == pytest.approx(mix.forces[3])


def test_non_finite_mix_input_is_a_fault_not_an_exception() -> None:
    assert MIXER.mix_inspect(math.nan, 0.1).fault
    assert MIXER.mix_flight(Regime.N, 10.0, math.inf, 0.0, 0.0).fault


@given(regime=st.sampled_from([Regime.N, Regime.R]), thrust=st.floats(-60, 60),
       roll=st.floats(-5, 5), pitch=st.floats(-5, 5), yaw=st.floats(-1, 1))
def test_flight_mix_stays_in_the_regime_force_range(regime: Regime, thrust: float,
                                                    roll: float, pitch: float,
                                                    yaw: float) -> None:
    mix = MIXER.mix_flight(regime, thrust, roll, pitch, yaw)
    lo, hi = MIXER.force_range(regime)
    assert all(lo - 1e-9 <= f <= hi + 1e-9 for f in mix.forces)


def test_flight_mix_reproduces_a_feasible_wrench() -> None:
    mix = MIXER.mix_flight(Regime.N, 12.0, 0.2, -0.1, 0.01)
    assert not mix.saturated
    assert ALLOC.wrench(mix.forces) == pytest.approx([12.0, 0.2, -0.1, 0.01])


def test_reverse_flight_mirrors_thrust() -> None:
    mix = MIXER.mix_flight(Regime.R, -12.0, 0.2, 0.0, 0.0)
    assert not mix.saturated and all(f <= 0.0 for f in mix.forces)
    assert ALLOC.wrench(mix.forces)[0] == pytest.approx(-12.0)


@pytest.mark.parametrize("phi", [0.0, 0.7, 1.5707963, 2.5, 3.1415926, -1.2, 8.0])
def test_holding_torque_cancels_the_models_gravity(phi: float) -> None:
    pipe = InspectionPipeline(CFG)
    tau = pipe.holding_torque(phi, PUSH)
    assert tau + pipe.plant.gravity_torque(phi) == pytest.approx(0.0, abs=1e-12)


def test_holding_torque_is_bounded_and_safe() -> None:
    pipe = InspectionPipeline(CFG)
    lo, hi = pipe.mixer.roll_torque_limits(0.99 * pipe.mixer.max_push())
    assert lo <= pipe.holding_torque(1.5707963, 0.99 * pipe.mixer.max_push()) <= hi
    assert pipe.holding_torque(math.nan, PUSH) == 0.0
