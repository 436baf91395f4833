"""How many of the ATTITUDE samples queued behind the newest still get their own frame.

The contract asks one frame for each sample. A late wake-up or a bunched send leaves a few
samples queued at once, and each gets its frame, in order (the law integrates each with its
own dt). Each older frame delays the newest one's by a loop round, though, and a node that
is behind because it is short of CPU (a loaded host, a slow core) would only fall further
behind by answering more. So the older samples answered are bounded twice: by count
(`streams.catch_up_samples`) and by what fits in a share of one sample period
(`streams.catch_up_budget`) at the compute time measured lately. Pure: the node measures.
"""

from __future__ import annotations

import math

# Per answered sample: the average follows about the last 20 samples' compute time.
AVERAGE_WEIGHT = 0.05


def older_to_answer(queued_older: int, limit: int, budget: float, period_us: float,
                    compute_us: float) -> int:
    """Of `queued_older` samples queued behind the newest, how many to answer: at most
    `limit`, and at most as many as fit in `budget` x `period_us` at `compute_us` each (an
    unknown or non-positive compute time bounds nothing)."""
    if queued_older <= 0 or limit <= 0:
        return 0
    if not (math.isfinite(compute_us) and compute_us > 0.0):
        return min(queued_older, limit)
    fits = budget * period_us / compute_us
    return max(0, min(queued_older, limit, int(fits) if math.isfinite(fits) else limit))


def averaged(average_us: float, compute_us: float) -> float:
    """The running compute time after one more answered sample (0: none yet)."""
    if not (math.isfinite(compute_us) and compute_us >= 0.0):
        return average_us
    if average_us <= 0.0:
        return compute_us
    return average_us + AVERAGE_WEIGHT * (compute_us - average_us)
