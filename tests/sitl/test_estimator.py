"""The EKF stand-in: delay, noise and bias, deterministic per seed."""

from __future__ import annotations

import math
import statistics
from types import SimpleNamespace

import pytest

from sitl.config import EstimatorConfig
from sitl.estimator import Estimator
from sitl.physics import quat_from_euler_flu


def feed(est: Estimator, roll: float, t_us: int, wx: float = 0.0) -> None:
    est.record(SimpleNamespace(t_us=t_us, q=quat_from_euler_flu(roll, 0.0, 0.0), wx=wx,
                               wy=0.0, wz=0.0, px=0.0, py=0.0, pz=1.0, vx=0.0, vy=0.0,
                               vz=0.0))


def quiet(**kw: object) -> EstimatorConfig:
    base = dict(delay_s=0.0, attitude_noise_rad=0.0, rate_noise_rad_s=0.0,
                position_noise_m=0.0, velocity_noise_m_s=0.0)
    base.update(kw)
    return EstimatorConfig(**base)  # type: ignore[arg-type]


def test_delay_is_a_whole_number_of_physics_steps() -> None:
    est = Estimator(quiet(delay_s=0.010), dt=0.001)
    assert est.delay_steps == 10
    for k in range(100):
        feed(est, 0.001 * k, k * 1000, wx=0.1 * k)
        e = est.estimate()
        lag = max(0, k - 10)
        assert e.roll == pytest.approx(0.001 * lag, abs=1e-12)
        assert e.rollspeed == pytest.approx(0.1 * lag, abs=1e-12)
        assert e.t_us == k * 1000  # issued now, describing the past


def test_noise_has_the_configured_spread_and_bias_the_configured_offset() -> None:
    est = Estimator(quiet(attitude_noise_rad=0.01, rate_noise_rad_s=0.05,
                          attitude_bias_rad=(0.02, -0.01, 0.0),
                          rate_bias_rad_s=(0.1, 0.0, 0.0)), dt=0.001, seed=4)
    rolls, pitches, rates = [], [], []
    for k in range(5000):
        feed(est, 0.0, k * 1000)
        e = est.estimate()
        rolls.append(e.roll)
        pitches.append(e.pitch)
        rates.append(e.rollspeed)
    assert statistics.mean(rolls) == pytest.approx(0.02, abs=1e-3)
    assert statistics.mean(pitches) == pytest.approx(-0.01, abs=1e-3)
    assert statistics.stdev(rolls) == pytest.approx(0.01, rel=0.1)
    assert statistics.mean(rates) == pytest.approx(0.1, abs=3e-3)
    assert statistics.stdev(rates) == pytest.approx(0.05, rel=0.1)


def test_same_seed_same_noise() -> None:
    def run(seed: int) -> list[float]:
        est = Estimator(quiet(attitude_noise_rad=0.01), dt=0.001, seed=seed)
        out = []
        for k in range(50):
            feed(est, 0.0, k * 1000)
            out.append(est.estimate().roll)
        return out

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_roll_is_wrapped_like_ardupilot() -> None:
    est = Estimator(quiet(), dt=0.001)
    feed(est, math.radians(200), 0)
    assert est.estimate().roll == pytest.approx(math.radians(-160))
