"""The unwrapped roll about the pipe, judged against the vehicle's own gyro.

ATTITUDE.roll wraps at +-pi, so the companion counts turns. Counting turns from the angle
alone trusts every sample: a glitch 0 -> 2.0 -> -2.2 -> 0 rad looks like a full turn in
5 ms steps and moves the count by 2 pi while the vehicle is level. Here every sample's change
is compared with what the rate gyro (ATTITUDE.rollspeed, the same estimator's output)
integrates to over the interval; a sample that disagrees by more than the tolerance is
rejected and counted, and can never move the turn count. Pure: no I/O, no clock; the
autopilot's time arrives with each sample.

The rules for where the count starts (docs/companion.md, "Angle integrity"):

- first sample ever, or the first after `forget()` (link lost and back, same boot): the turn
  nearest the last accepted angle (0 at start-up, or the angle set by `resume_at`);
- autopilot reboot (its time went back by more than `reboot_backstep_s`): turn 0, the roll
  as reported in (-pi, pi]; a count from before the reboot is never kept;
- more than `max_interval_s` since the last accepted sample (the gyro cannot be
  integrated across it from two rates): the copy of the roll nearest the last sample
  accepted *because it agreed* (never a re-anchored one, and not extrapolated by a rate
  that may be garbage, so a long run of garbage cannot walk the count away): GAP after a
  gap in the samples, REACQUIRED (reported) after a run of refused ones. The vehicle turns
  far less than half a turn in such an interval.

Garbage can happen to fit (an angle within the tolerance, a rate within the acceleration
bound), even several samples in a row (a frozen estimator output); it would then mislead
every later prediction. So the last `history` accepted samples are kept: a sample that
disagrees with the newest but agrees with an older one shows the newer ones to have been
outliers, which are then dropped (and counted as rejected).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from .fast_enum import IdentityEnum
from .plant import TWO_PI

# |rollspeed| above this is not this vehicle (ArduPilot's ACRO default is 6.3 rad/s, its
# gyros saturate at 35): garbage with wild rates could otherwise chain into a fake turn.
MAX_RATE_RAD_S = 20.0
ROLL_LIMIT_RAD = math.pi + 1e-3  # ATTITUDE.roll is wrapped into [-pi, pi]
MAX_TIME_S = 4294967.296  # ATTITUDE.time_boot_ms is a uint32 of ms


class Verdict(IdentityEnum):
    """What the tracker made of one sample."""

    ACCEPTED = "accepted"  # consistent with the gyro: the angle moved
    FIRST = "first"  # no history to judge against: placed by the start rule
    REBOOT = "reboot"  # the autopilot's time went back: turn 0
    REACQUIRED = "reacquired"  # re-anchored after a long disagreement
    GAP = "gap"  # re-anchored after a gap in the samples
    DUPLICATE = "duplicate"  # not newer than the last accepted sample: ignored
    GLITCH = "glitch"  # disagrees with the gyro: rejected, counted
    INVALID = "invalid"  # not finite, or outside what ATTITUDE can carry: rejected

    @property
    def usable(self) -> bool:
        """A sample the loop may act on."""
        return self in _USABLE


_USABLE = frozenset({Verdict.ACCEPTED, Verdict.FIRST, Verdict.REBOOT, Verdict.REACQUIRED,
                     Verdict.GAP})


@dataclass(frozen=True)
class AngleCheck:
    """How much disagreement with the gyro is tolerated (configuration: `angle.*`)."""

    # The configured part (`angle.*` in bimppi_link/data/companion.yaml: no copy here):
    tolerance_rad: float  # fixed part: estimator noise, quantisation
    rate_error_rad_s: float  # gyro/angle mismatch per second of interval ...
    max_interval_s: float  # ... counted over at most this long, so a jump never
    # becomes acceptable by waiting; a longer interval re-anchors (GAP, REACQUIRED)
    reboot_backstep_s: float = 1.0  # autopilot time this far back = it rebooted
    # The rate itself is judged too: a plausible angle with a wild rate would otherwise
    # become the anchor that every later sample is predicted from.
    rate_step_rad_s: float = 2.0  # gyro noise and contact shocks ...
    max_accel_rad_s2: float = 100.0  # ... plus what the motors and gravity can do per s
    history: int = 8  # accepted samples kept: garbage that fits this long can be undone

    def tolerance(self, dt: float) -> float:
        return self.tolerance_rad + self.rate_error_rad_s * min(dt, self.max_interval_s)

    def rate_tolerance(self, dt: float) -> float:
        return self.rate_step_rad_s + self.max_accel_rad_s2 * min(dt, self.max_interval_s)


class AngleTracker:
    """Unwrapped roll (rad) from wrapped samples, with a gyro consistency check.

    `angle`, `rate` and `t` are the last accepted sample's. `rejected` counts GLITCH and
    INVALID verdicts since start; `disagreeing_s` is how long the current run of rejected
    samples has lasted, from the first of them (0 when the last sample was accepted).
    """

    __slots__ = (
        "_history",
        "_reject_since",
        "_trusted",
        "_wrapped",
        "angle",
        "check",
        "disagreeing_s",
        "gaps",
        "rate",
        "reacquired",
        "reboots",
        "rejected",
        "run",
        "t",
    )

    def __init__(self, check: AngleCheck) -> None:
        self.check = check
        self.angle = 0.0
        self.rate = 0.0
        self.t: float | None = None  # autopilot time of the last accepted sample
        self._wrapped: float | None = None  # None: no history to judge the next sample by
        # (t, angle, rate) of the accepted samples before the newest, oldest first
        self._history: deque[tuple[float, float, float]] = deque(maxlen=self.check.history)
        self.rejected = 0
        self.run = 0  # consecutive rejected samples
        self.disagreeing_s = 0.0
        self.reboots = 0
        self.reacquired = 0
        self.gaps = 0
        self._reject_since: float | None = None  # time of the current run's first refusal
        # (t, angle, rate) of the last sample accepted because it agreed (or a start rule)
        self._trusted: tuple[float, float, float] | None = None

    # --- rules for the start of the count -----------------------------------------------
    def forget(self) -> None:
        """The sample history broke (link lost): the next sample is placed at the turn
        nearest the last accepted angle. The autopilot time is kept, so a reboot during the
        outage is still recognised."""
        self._wrapped = None
        self._history.clear()
        self._clear_run()

    def resume_at(self, unwrapped: float) -> None:
        """A restarted companion's saved angle (same autopilot boot): the next sample is
        placed at the turn nearest it."""
        if math.isfinite(unwrapped):
            self.angle = unwrapped
        self._wrapped = None
        self._history.clear()
        self._clear_run()

    # --- one sample ---------------------------------------------------------------------
    def update(self, t: float, roll: float, rate: float) -> Verdict:
        """Judge one ATTITUDE sample (autopilot time s, wrapped roll rad, roll rate rad/s)."""
        if not (0.0 <= t <= MAX_TIME_S and math.isfinite(roll) and math.isfinite(rate)) \
                or abs(roll) > ROLL_LIMIT_RAD or abs(rate) > MAX_RATE_RAD_S:
            return self._reject(Verdict.INVALID, None)
        last_t = self.t
        if last_t is not None and t <= last_t:
            if t < last_t - self.check.reboot_backstep_s:
                self.reboots += 1
                self._history.clear()
                return self._accept(t, roll, rate, roll, Verdict.REBOOT)
            return Verdict.DUPLICATE
        if self._wrapped is None or last_t is None:
            self._history.clear()
            return self._accept(t, roll, rate, nearest_copy(roll, self.angle), Verdict.FIRST)
        dt = t - last_t
        if dt > self.check.max_interval_s:
            return self._reanchor(t, roll, rate)
        candidate = self._judge(last_t, self.angle, self.rate, t, roll, rate)
        if candidate is not None:
            return self._accept(t, roll, rate, candidate, Verdict.ACCEPTED)
        history = self._history
        for back in range(len(history) - 1, -1, -1):
            candidate = self._judge(*history[back], t, roll, rate)
            if candidate is not None:  # the newer accepted samples were the outliers
                self.rejected += len(history) - back
                self.t, self.angle, self.rate = history[back]
                for _ in range(len(history) - back):
                    history.pop()
                return self._accept(t, roll, rate, candidate, Verdict.ACCEPTED)
        # Rejected: judged again from the last accepted sample next time.
        return self._reject(Verdict.GLITCH, t)

    def _reanchor(self, t: float, roll: float, rate: float) -> Verdict:
        """Too long since the last accepted sample to judge this one by the gyro."""
        verdict = Verdict.REACQUIRED if self.run else Verdict.GAP
        if verdict is Verdict.REACQUIRED:
            self.reacquired += 1
        else:
            self.gaps += 1
        near = self._trusted[1] if self._trusted is not None else self.angle
        self._history.clear()
        return self._accept(t, roll, rate, nearest_copy(roll, near), verdict)

    def _judge(self, t0: float, angle0: float, rate0: float, t: float, roll: float,
               rate: float) -> float | None:
        """The unwrapped angle of (roll, rate) at t if it agrees with the gyro from the
        accepted sample (t0, angle0, rate0), else None."""
        dt = t - t0
        predicted = angle0 + 0.5 * (rate0 + rate) * dt
        candidate = nearest_copy(roll, predicted)
        if abs(candidate - predicted) <= self.check.tolerance(dt) \
                and abs(rate - rate0) <= self.check.rate_tolerance(dt):
            return candidate
        return None

    @property
    def turns(self) -> int:
        """Whole turns in the current angle (0: within half a turn of the top)."""
        return round(self.angle / TWO_PI)

    def _accept(self, t: float, roll: float, rate: float, angle: float,
                verdict: Verdict) -> Verdict:
        if self.t is not None and self._wrapped is not None and verdict is Verdict.ACCEPTED:
            self._history.append((self.t, self.angle, self.rate))
        self.t, self._wrapped, self.angle, self.rate = t, roll, angle, rate
        if verdict is not Verdict.REACQUIRED:
            self._trusted = (t, angle, rate)
        self._clear_run()
        return verdict

    def _reject(self, verdict: Verdict, t: float | None) -> Verdict:
        self.rejected += 1
        self.run += 1
        if t is not None:
            if self._reject_since is None:
                self._reject_since = t
            self.disagreeing_s = t - self._reject_since
        return verdict

    def _clear_run(self) -> None:
        self.run = 0
        self.disagreeing_s = 0.0
        self._reject_since = None


def nearest_copy(wrapped: float, near: float) -> float:
    """wrapped + 2 pi k closest to `near`: the one unwrapping rule of the package (the
    tracker, the plans' end angles, the Unwrapper)."""
    return wrapped + TWO_PI * round((near - wrapped) / TWO_PI)


class Unwrapper:
    """Continuous angle from samples wrapped into (-pi, pi], trusting every sample (no gyro
    check: for tools and simulations whose samples cannot be garbage; the companion uses
    AngleTracker). Each sample is the copy nearest the previous angle."""

    __slots__ = ("angle",)

    def __init__(self, angle: float = 0.0) -> None:
        self.angle = angle

    def reset(self, unwrapped: float | None = None) -> None:
        """The next sample starts at the turn nearest `unwrapped` (or the current angle)."""
        if unwrapped is not None:
            self.angle = unwrapped

    def update(self, wrapped: float) -> float:
        self.angle = nearest_copy(wrapped, self.angle)
        return self.angle
