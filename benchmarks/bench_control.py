"""Cost per sample of each controller, of mixer + PWM map, and of the whole inspection path.

Prints median and p99 per call (timer overhead, measured in the same run, subtracted) and
ratios: servo-SDRE / exact integral SDRE, scipy's CARE solver (what the servo-SDRE used to
call every step) / its exact gains, and each law + mixer + PWM against the 10 us target.
Figures only, never asserts: shared machines are noisy.

    python benchmarks/bench_control.py [--samples N]
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np
from scipy.linalg import solve_continuous_are

from bimppi_link import config
from bimppi_link.adaptation import Adaptation
from bimppi_link.control import make_controller
from bimppi_link.pipeline import InspectionPipeline
from bimppi_link.protocol import Regime

TARGET_US = 10.0


def per_call_ns(fn: Callable[[int], object], samples: int, overhead_ns: float) -> list[float]:
    """Time each call on its own; returns ns per call with the timer's cost removed."""
    clock = time.perf_counter_ns
    out = []
    for i in range(samples):
        t0 = clock()
        fn(i)
        out.append(clock() - t0 - overhead_ns)
    return out


def timer_overhead_ns(samples: int) -> float:
    clock = time.perf_counter_ns
    costs = []
    for _ in range(samples):
        t0 = clock()
        costs.append(clock() - t0)
    return statistics.median(costs)


def summary(ns: list[float]) -> tuple[float, float]:
    ordered = sorted(ns)
    return statistics.median(ordered) / 1e3, ordered[int(0.99 * (len(ordered) - 1))] / 1e3


def measure(n: int) -> dict[str, tuple[float, float]]:
    """(median us, p99 us) per row, over `n` samples (the CARE reference: n / 50)."""
    cfg = config.load()
    pipe = InspectionPipeline(cfg)
    push = pipe.contact_push
    limit = min(-v for v in pipe.mixer.roll_torque_limits(push)[:1])
    # A realistic sample stream: a slow turn with small errors, dt = 5 ms.
    phis = [0.001 * i + 0.02 * math.sin(0.01 * i) for i in range(n)]

    overhead = timer_overhead_ns(n)
    rows: dict[str, tuple[float, float]] = {}
    for kind in ("sdre", "integral_sdre", "servo_sdre", "pid"):
        ctl = make_controller(cfg.controller, pipe.plant, kind)
        rows[f"controller {kind}"] = summary(per_call_ns(
            lambda i, c=ctl: c.step(phis[i], 0.1, phis[i] - 0.01, 0.1, 0.005, limit),
            n, overhead))
    servo = make_controller(cfg.controller, pipe.plant, "servo_sdre")
    plant, w = pipe.plant, cfg.controller.servo
    rows["servo gains, exact"] = summary(per_call_ns(
        lambda i: servo.gains(phis[i], 0.1), n, overhead))
    # The reference: the same gains from scipy's CARE solver (fewer samples: it is slow).
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    b = np.array([[0.0], [0.0], [plant.input_gain]])
    q, r = np.diag([w.q_integral, w.q11, w.q22]), np.array([[w.r]])

    def care_gains(i: int) -> np.ndarray:
        a[2, 1] = plant.sdc_coefficient(phis[i])
        return (b.T @ solve_continuous_are(a, b, q, r))[0] / w.r

    rows["servo gains, scipy CARE (reference)"] = summary(per_call_ns(
        care_gains, max(n // 50, 200), overhead))
    mixer, curve = pipe.mixer, pipe.curve
    rows["mixer + PWM map"] = summary(per_call_ns(
        lambda i: curve.pwm_for_forces(mixer.mix_inspect(push, 0.5 * math.sin(phis[i])).forces,
                                       Regime.I), n, overhead))
    rows["integral SDRE + mixer + PWM (pipeline)"] = summary(per_call_ns(
        lambda i: pipe.step(phis[i], 0.1, phis[i] - 0.01, 0.1, 0.005, push), n, overhead))
    servo_pipe = InspectionPipeline(cfg, make_controller(cfg.controller, plant, "servo_sdre"))
    rows["servo-SDRE + mixer + PWM (pipeline)"] = summary(per_call_ns(
        lambda i: servo_pipe.step(phis[i], 0.1, phis[i] - 0.01, 0.1, 0.005, push), n,
        overhead))
    rows.update(adaptation_rows(n, overhead))
    return rows


def adaptation_rows(n: int, overhead: float) -> dict[str, tuple[float, float]]:
    """The adaptive configuration's per-sample extra: the estimator's update and estimate,
    and all of it (Adaptation.update: both, the breakaway, the controller re-scheduled),
    on a steady turn whose samples the estimator uses."""
    cfg = config.load("adaptive")
    adaptation = Adaptation(cfg)
    pipe = InspectionPipeline(cfg, adaptation.controller)
    estimator = adaptation.estimator
    push, rate = pipe.contact_push, math.radians(6.0)
    phis = [rate * 0.005 * i for i in range(n)]
    torques = [-1.2 * math.sin(phi) + 0.01 for phi in phis]
    for i in range(n):  # warm: past the filters' settling and the trust thresholds
        estimator.update(phis[i], rate, torques[i], push, 0.005)
    rows = {"estimator update (RLS)": summary(per_call_ns(
        lambda i: estimator.update(phis[i], rate, torques[i], push, 0.005), n, overhead))}
    rows["estimator estimate (trust, excitation)"] = summary(per_call_ns(
        lambda i: estimator.estimate(), n, overhead))
    out = pipe.step(0.1, rate, 0.1, rate, 0.005, push)
    rows["adaptation per sample (all of it)"] = summary(per_call_ns(
        lambda i: adaptation.update(phis[i], rate, out, 0.005), n, overhead))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20000)
    args = parser.parse_args()
    n = args.samples
    overhead = timer_overhead_ns(n)
    rows = measure(n)

    print(f"python {platform.python_version()} on {platform.machine()}, {n} samples, "
          f"timer overhead {overhead:.0f} ns (subtracted)")
    print(f"{'':42} {'median us':>10} {'p99 us':>10}")
    for name, (med, p99) in rows.items():
        print(f"{name:42} {med:10.2f} {p99:10.2f}")
    servo_us = rows["controller servo_sdre"][0]
    exact = rows["controller integral_sdre"][0]
    care_us = rows["servo gains, scipy CARE (reference)"][0]
    print(f"ratio servo-SDRE / exact integral SDRE (median): {servo_us / exact:.1f}x")
    print(f"ratio scipy CARE / exact servo gains (median): "
          f"{care_us / rows['servo gains, exact'][0]:.0f}x")
    for law in ("integral SDRE", "servo-SDRE"):
        path = rows[f"{law} + mixer + PWM (pipeline)"][0]
        print(f"{law} pipeline median vs {TARGET_US:.0f} us target: {path / TARGET_US:.2f} of "
              f"the budget ({'within' if path <= TARGET_US else 'OVER'} target)")


if __name__ == "__main__":
    main()
