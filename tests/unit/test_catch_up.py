"""catch_up: how many samples queued behind the newest still get their frame, bounded by
count and by the compute time a share of one sample period holds."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from bimppi_link.link.catch_up import AVERAGE_WEIGHT, averaged, older_to_answer

COMPUTE = st.floats(0.0, 1e5) | st.sampled_from([math.nan, math.inf, -1.0])


@given(st.integers(-2, 50), st.integers(0, 100), st.floats(0.0, 1000.0),
       st.floats(1000.0, 1e5), COMPUTE)
def test_never_more_than_queued_allowed_or_fits(queued, limit, budget, period, compute) -> None:
    n = older_to_answer(queued, limit, budget, period, compute)
    assert 0 <= n <= max(0, min(queued, limit))
    if math.isfinite(compute) and compute > 0.0:
        assert n * compute <= budget * period * (1 + 1e-12)


@given(st.integers(1, 50), st.integers(1, 100), st.floats(1000.0, 1e5),
       st.floats(1.0, 1e4), st.floats(1.0, 1e4))
def test_a_slower_node_answers_no_more(queued, limit, period, a, b) -> None:
    fast, slow = sorted((a, b))
    assert older_to_answer(queued, limit, 0.25, period, slow) \
        <= older_to_answer(queued, limit, 0.25, period, fast)


def test_at_400_hz_a_fast_node_catches_up_and_a_pi_like_one_does_not() -> None:
    # 2.5 ms a sample, a quarter of it: 625 us for the older samples' compute.
    assert older_to_answer(7, 4, 0.25, 2500.0, 100.0) == 4
    assert older_to_answer(7, 4, 0.25, 2500.0, 300.0) == 2
    assert older_to_answer(7, 4, 0.25, 2500.0, 1500.0) == 0
    assert older_to_answer(7, 4, 0.25, 2500.0, 0.0) == 4  # nothing measured yet
    assert older_to_answer(0, 4, 0.25, 2500.0, 100.0) == 0


def test_the_average_follows_the_compute_time_and_ignores_nonsense() -> None:
    avg = averaged(0.0, 200.0)
    assert avg == 200.0
    assert averaged(avg, 400.0) == 200.0 + AVERAGE_WEIGHT * 200.0
    assert averaged(avg, math.nan) == avg and averaged(avg, -5.0) == avg
    for _ in range(400):
        avg = averaged(avg, 50.0)
    assert math.isclose(avg, 50.0, rel_tol=1e-6)
