"""Loop delay estimation and the Smith-style predictor (bimppi_link/delay.py, issue 9)."""

from __future__ import annotations

import heapq
import math
import random
import statistics

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bimppi_link.config import load
from bimppi_link.delay import DelayPredictor, LoopDelayEstimator
from bimppi_link.pipeline import InspectionPipeline
from bimppi_link.plant import PipeRotation

PLANT = PipeRotation(inertia=0.05, gravity_moment=1.2)
PERIOD = 0.005  # s, ATTITUDE at 200 Hz


def run_link(est: LoopDelayEstimator, delay: float, samples: int = 400, echo_every: int = 20,
             usec_per_s: float = 1e6, usec0: int = 123_456_789,
             newest_lag: float = 0.0) -> None:
    """A link with a fixed loop delay: frame k (from the sample at k PERIOD) is applied at
    k PERIOD + delay; every `echo_every` samples an echo names the last applied frame.
    `usec_per_s` is the companion's µs per autopilot second (SITL speedup k: 1e6 / k);
    `newest_lag` how long before the echo the newest received sample left the autopilot."""
    for k in range(samples):
        t = k * PERIOD
        est.frame_sent(usec0 + round(k * PERIOD * usec_per_s), t)
        if k % echo_every == 0 and k * PERIOD > delay + PERIOD:
            t_echo = t + 0.0013  # the echo leaves between two samples
            last = math.floor((t_echo - delay) / PERIOD + 1e-9)  # newest applied frame
            age_ms = (t_echo - (last * PERIOD + delay)) * 1e3
            est.echo(usec0 + round(last * PERIOD * usec_per_s), age_ms, t_echo - newest_lag)


# --- LoopDelayEstimator -------------------------------------------------------------------

def test_estimator_measures_the_loop_delay() -> None:
    est = LoopDelayEstimator()
    run_link(est, 0.080)
    assert est.estimate == pytest.approx(0.080, abs=1e-9)
    assert est.rejected == 0 and est.measurements > 10


def test_estimator_is_none_until_enough_measurements() -> None:
    est = LoopDelayEstimator(min_count=5)
    for k in range(10):
        est.frame_sent(1000 + k, k * PERIOD)
    for k in range(4):
        assert est.echo(1000 + k, 10.0, k * PERIOD + 0.05) is None
    assert est.echo(1000 + 4, 10.0, 4 * PERIOD + 0.05) == pytest.approx(0.040)


def test_estimator_low_by_at_most_one_sample_period() -> None:
    # The newest ATTITUDE left the autopilot before the echo: the measurement is that much
    # low, never high (documented bias).
    est = LoopDelayEstimator()
    run_link(est, 0.060, newest_lag=0.9 * PERIOD)
    assert 0.060 - PERIOD <= est.estimate <= 0.060


def test_estimator_does_not_depend_on_the_companion_clock_rate() -> None:
    # SITL --speedup 4: the companion's µs run 4x slower per autopilot second. The estimate
    # is all autopilot time, so it must not change.
    a, b = LoopDelayEstimator(), LoopDelayEstimator()
    run_link(a, 0.120, usec_per_s=1e6)
    run_link(b, 0.120, usec_per_s=0.25e6, usec0=9)
    assert a.estimate == pytest.approx(0.120) and b.estimate == pytest.approx(a.estimate)


def test_estimator_median_ignores_outliers_and_is_clipped() -> None:
    est = LoopDelayEstimator(max_delay_s=0.25, window=20, min_count=5)
    for k in range(40):
        est.frame_sent(k + 1, float(k))
    for k in range(20):
        d = 1.5 if k % 5 == 0 else 0.05  # 20 % late echoes (a stall)
        est.echo(k + 1, 0.0, k + d)
    assert est.estimate == pytest.approx(0.05)
    for k in range(20, 40):
        est.echo(k + 1, 0.0, k + 0.4)  # truly longer than the maximum
    assert est.estimate == 0.25


def test_estimator_counts_garbage_without_raising() -> None:
    est = LoopDelayEstimator()
    est.frame_sent(100, 1.0)
    est.frame_sent(100, 1.1)  # time_usec did not increase
    est.frame_sent(float("nan"), 1.2)  # type: ignore[arg-type]
    est.frame_sent(200, float("inf"))
    assert est.bad_input == 3
    est.echo(100, -1.0, 2.0)  # age -1: nothing applied yet
    est.echo(100, float("nan"), 2.0)
    est.echo(-5, 1.0, 2.0)
    assert est.bad_input == 6
    est.echo(999, 1.0, 2.0)
    assert est.unmatched == 1
    est.echo(100, 5.0, 1.0)  # applied before it was sampled
    assert est.negative == 1
    est.frame_sent(300, 2.0)
    est.echo(300, 0.0, 10.0)
    assert est.implausible == 1
    est.frame_sent(400, 3.0)
    est.echo(400, 10.0, 3.05)
    est.echo(400, 20.0, 3.06)  # the same frame again: the stream stalled
    assert est.repeats == 1 and est.measurements == 1
    assert est.estimate is None


def test_estimator_forgets_frames_beyond_its_ring_and_on_reset() -> None:
    est = LoopDelayEstimator(capacity=8, min_count=1)
    for k in range(20):
        est.frame_sent(k + 1, k * PERIOD)
    est.echo(5, 0.0, 1.0)  # overwritten long ago
    assert est.unmatched == 1
    assert est.echo(20, 0.0, 19 * PERIOD + 0.03) == pytest.approx(0.03)
    est.reset()
    assert est.estimate is None
    est.echo(19, 0.0, 1.0)
    assert est.unmatched == 2


def jittered_link(lo: float, hi: float, seed: int = 0,
                  seconds: float = 30.0) -> tuple[float | None, float]:
    """Issue 9's link: each packet delayed U(lo, hi) independently each way, so packets
    reorder (as netem with jitter). The node answers only samples newer than the last, the
    autopilot drops a frame whose time_usec did not increase, echoes at 10 Hz. Returns
    (estimate, median delay of the frames applied)."""
    rng = random.Random(seed)
    est = LoopDelayEstimator()
    # (autopilot time, kind, payload...); kinds: 0 sample arrives, 1 frame arrives,
    # 2 echo sent, 3 echo arrives.
    events: list[tuple[float, int, float, float]] = []
    for k in range(round(seconds / PERIOD)):
        heapq.heappush(events, (k * PERIOD + rng.uniform(lo, hi), 0, k * PERIOD, 0.0))
    for m in range(1, round(seconds / 0.1)):
        heapq.heappush(events, (m * 0.1 + 0.0013, 2, 0.0, 0.0))
    newest, usec, applied_usec, applied_at = -1.0, 1000, 0, -1.0
    sample_of: dict[int, float] = {}
    applied: list[float] = []
    while events:
        t, kind, a, b = heapq.heappop(events)
        if kind == 0 and a > newest:
            newest, usec = a, usec + 1
            sample_of[usec] = a
            est.frame_sent(usec, a)
            heapq.heappush(events, (t + rng.uniform(lo, hi), 1, usec, 0.0))
        elif kind == 1 and a > applied_usec:
            applied_usec, applied_at = int(a), t
            applied.append(t - sample_of[applied_usec])
        elif kind == 2 and applied_at >= 0.0:
            age_ms = (t - applied_at) * 1e3
            heapq.heappush(events, (t + rng.uniform(lo, hi), 3, applied_usec, age_ms))
        elif kind == 3:
            est.echo(int(a), b, newest)
    return est.estimate, statistics.median(applied)


@pytest.mark.parametrize(("lo", "hi"), [(0.02, 0.05), (0.05, 0.1)])
def test_estimator_on_a_reordering_jittered_link(lo: float, hi: float) -> None:
    # Per echo the error is now +- the jitter (the newest sample may have left after the
    # echo); the median keeps it small. Measured over seeds 0-9: mean -0.3 / +4 ms, worst
    # -8 / +10 ms. A low quantile (0.25) reads about 8 / 14 ms low and fails the mean.
    errors = []
    for seed in range(10):
        estimate, truth = jittered_link(lo, hi, seed=seed, seconds=20.0)
        assert estimate is not None
        errors.append(estimate - truth)
    assert abs(statistics.mean(errors)) < 0.006
    assert max(abs(e) for e in errors) < 0.015


garbage = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.integers(min_value=-(1 << 70), max_value=1 << 70), st.none(),
                    st.booleans(), st.text(max_size=3))
frame_id = st.one_of(st.integers(0, 2000), garbage)
autopilot_t = st.one_of(st.floats(-10.0, 10.0), garbage)
op = st.tuples(st.sampled_from(["frame", "echo"]), frame_id,
               st.one_of(st.floats(-10.0, 3000.0), garbage), autopilot_t)


@settings(max_examples=300, deadline=None)
@given(st.lists(op, max_size=120), st.floats(0.0, 1.0))
def test_estimator_never_raises_and_stays_in_bounds(ops: list, max_delay: float) -> None:
    est = LoopDelayEstimator(max_delay_s=max_delay, min_count=1, capacity=16)
    for kind, usec, value, t in ops:
        if kind == "frame":
            est.frame_sent(usec, t)
        else:
            out = est.echo(usec, value, t)
            assert out is None or 0.0 <= out <= max_delay
        assert est.estimate is None or 0.0 <= est.estimate <= max_delay


# --- DelayPredictor -----------------------------------------------------------------------

def test_predictor_reproduces_the_delayed_plant_exactly() -> None:
    dt, n = 0.005, 20
    # The torque at step k is recorded under the time of the sample it was computed from.
    pred = DelayPredictor(PLANT, delay=n * dt)
    rng = random.Random(1)
    states = [(0.3, -0.2)]
    checked = 0
    for k in range(200):
        tau = rng.uniform(-1.5, 1.5)
        seen_t = (k - n) * dt
        if k >= n:
            p, w = pred.predict(seen_t, *states[k - n])
            assert p == pytest.approx(states[k][0], abs=1e-9)
            assert w == pytest.approx(states[k][1], abs=1e-9)
            checked += 1
        pred.record(seen_t, tau)
        states.append(PLANT.step_rk4(*states[k], tau, 0.0, dt))
    assert checked == 180


def test_predictor_with_irregular_samples_matches_fine_integration() -> None:
    # Samples with gaps (lost ATTITUDE): each torque is held until the next recorded one.
    rng = random.Random(2)
    times = [0.0]
    while times[-1] < 0.5:
        times.append(times[-1] + rng.choice((0.005, 0.005, 0.01, 0.035)))
    taus = [rng.uniform(-1, 1) for _ in times]
    delay = 0.12
    pred = DelayPredictor(PLANT, delay=delay)
    for t, tau in zip(times, taus, strict=True):
        pred.record(t, tau)
    now = times[-1] + 0.005
    got = pred.predict(now, 0.1, 0.5)
    # Reference: 0.1 ms steps of the same zero-order-held torque over [now - D, now).
    p, w, t = 0.1, 0.5, now - delay
    h = 1e-4
    while t < now - 1e-12:
        tau = [tq for tt, tq in zip(times, taus, strict=True) if tt <= t + 1e-12][-1]
        p, w = PLANT.step_rk4(p, w, tau, 0.0, h)
        t += h
    assert got[0] == pytest.approx(p, abs=1e-5) and got[1] == pytest.approx(w, abs=1e-4)


def constant_torque(p: float, w: float, tau: float, horizon: float) -> tuple[float, float]:
    steps = 400
    for _ in range(steps):
        p, w = PLANT.step_rk4(p, w, tau, 0.0, horizon / steps)
    return p, w


def test_predictor_reset_and_overflow_hold_the_known_torque() -> None:
    pred = DelayPredictor(PLANT, delay=0.1, capacity=4)
    pred.reset(0.7)
    expect = constant_torque(0.2, 0.0, 0.7, 0.1)
    assert pred.predict(1.0, 0.2, 0.0) == pytest.approx(expect, abs=1e-6)
    pred.reset(-2.0)
    for k in range(30):  # a constant torque over far more records than the ring holds:
        pred.record(0.5 + k * 0.005, 0.7)  # the overwritten ones, not -2, came before
    assert pred.predict(0.5 + 30 * 0.005, 0.2, 0.0) == pytest.approx(expect, abs=1e-6)
    pred.record(0.01, -0.4)  # the autopilot clock went back: old records are void
    assert pred.predict(0.3, 0.2, 0.0) == pytest.approx(
        constant_torque(0.2, 0.0, -0.4, 0.1), abs=1e-6)


def test_predictor_lag_and_clipping_extend_the_horizon() -> None:
    a = DelayPredictor(PLANT, delay=0.05, lag_s=0.03)
    b = DelayPredictor(PLANT, delay=0.08)
    c = DelayPredictor(PLANT, delay=5.0, max_delay_s=0.08)
    for pred in (a, b, c):
        pred.reset(0.3)
    out = a.predict(2.0, 1.0, 0.4)
    assert out != (1.0, 0.4)
    assert out == pytest.approx(b.predict(2.0, 1.0, 0.4))
    assert out == pytest.approx(c.predict(2.0, 1.0, 0.4))


finite = st.floats(-50.0, 50.0)
history = st.lists(st.tuples(st.floats(0.0, 2.0), st.floats(-5.0, 5.0)), max_size=60)


@settings(max_examples=200, deadline=None)
@given(history, finite, finite, st.sampled_from([None, 0.0, -0.1]))
def test_predictor_without_delay_is_the_identity(hist: list, phi: float, rate: float,
                                                 delay: float | None) -> None:
    pred = DelayPredictor(PLANT, delay=delay)
    for t, tau in sorted(hist):
        pred.record(t, tau)
    assert pred.predict(2.0, phi, rate) == (phi, rate)


@settings(max_examples=200, deadline=None)
@given(history, finite, finite, st.floats(0.0, 1.0), st.floats(0.0, 3.0),
       st.floats(-1e6, 1e6))
def test_predictor_output_is_finite(hist: list, phi: float, rate: float, delay: float,
                                    now: float, reset_torque: float) -> None:
    pred = DelayPredictor(PLANT, delay=delay)
    pred.reset(reset_torque)
    for t, tau in hist:  # unsorted: time going back resets, never raises
        pred.record(t, tau)
    p, w = pred.predict(now, phi, rate)
    assert math.isfinite(p) and math.isfinite(w)


def _predict_by_intervals(pred: DelayPredictor, sample_t: float, phi: float,
                          phi_dot: float) -> tuple[float, float]:
    """predict() as first written: every recorded interval through _integrate. The
    fast path inlines the one-step case; this is what it must reproduce to the bit."""
    d = pred.delay
    if d is None or not all(math.isfinite(x) for x in (d, sample_t, phi, phi_dot)):
        return phi, phi_dot
    d = min(d + pred.lag_s, pred.max_delay_s)
    if d <= 0.0:
        return phi, phi_dot
    start = sample_t - d
    cap, head, times, taus = pred._cap, pred._head, pred._t, pred._tau
    n_in, idx = 0, head
    for _ in range(pred._count):
        idx = (idx - 1) % cap
        if times[idx] <= start:
            break
        n_in += 1
    i0 = (head - n_in) % cap
    tau = taus[(i0 - 1) % cap] if n_in < pred._count else pred._before
    p, w, t0 = phi, phi_dot, start
    for k in range(n_in + 1):
        j = (i0 + k) % cap
        t1 = min(times[j], sample_t) if k < n_in else sample_t
        if t1 > t0:
            p, w = pred._integrate(p, w, tau, t1 - t0)
            t0 = t1
        if k < n_in:
            tau = taus[j]
        if t0 >= sample_t:
            break
    return (p, w) if math.isfinite(p) and math.isfinite(w) else (phi, phi_dot)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0005, 0.03), st.floats(-5.0, 5.0)), max_size=150),
       st.floats(-3.0, 3.0), st.floats(-5.0, 5.0), st.floats(0.0, 0.3),
       st.sampled_from([0.0, 0.03]), st.floats(0.0, 0.03), st.integers(8, 128))
def test_predictor_is_bit_identical_to_one_integrate_per_interval(
        steps: list, phi: float, rate: float, delay: float, lag: float, ahead: float,
        capacity: int) -> None:
    """Samples 0.5-30 ms apart (gaps longer than max_step_s included), the ring wrapped or
    not, the newest sample `ahead` of the last record."""
    pred = DelayPredictor(PLANT, delay=delay, lag_s=lag, capacity=capacity, max_delay_s=0.28)
    t = 1.0
    for dt, tau in steps:
        t += dt
        pred.record(t, tau)
    now = t + ahead
    assert pred.predict(now, phi, rate) == _predict_by_intervals(pred, now, phi, rate)


# --- the pipeline hook --------------------------------------------------------------------

def test_pipeline_hook_default_is_unchanged_and_records_the_kept_torque() -> None:
    cfg = load("tuned")
    plain, hooked = InspectionPipeline(cfg), InspectionPipeline(cfg)
    pred = DelayPredictor(hooked.plant, delay=0.0)
    hooked.predictor = pred
    push = plain.contact_push
    for k in range(50):
        args = (0.01 * k, 0.1, 0.02 * k, 0.1, 0.005, push)
        # No delay: identical output, with or without sample_t, with or without a hook.
        assert hooked.step(*args, sample_t=k * 0.005) == plain.step(*args)
    pred.delay = 0.1
    out = hooked.step(0.5, 0.1, 1.0, 0.1, 0.005, push, sample_t=50 * 0.005)
    # The hook recorded every kept torque: predicting now integrates them.
    assert pred.predict(0.255, 0.5, 0.1) != (0.5, 0.1)
    assert out.torque_demand != plain.step(0.5, 0.1, 1.0, 0.1, 0.005, push).torque_demand


def test_the_frame_ring_keeps_what_each_frame_carried() -> None:
    # One ring of frames for the delay and for the echo comparison.
    est = LoopDelayEstimator(capacity=4)
    for i in range(6):
        est.frame_sent(100 + i, 1.0 + i, (0.1 * i, -0.1 * i, 0.5, -0.5))
    assert est.sent_controls(105) == pytest.approx((0.5, -0.5, 0.5, -0.5))
    assert est.sent_controls(102) == pytest.approx((0.2, -0.2, 0.5, -0.5))
    assert est.sent_controls(101) is None  # overwritten by the ring
    assert est.sent_controls(999) is None and est.sent_controls(-1) is None
    est.reset()
    assert est.sent_controls(105) is None
