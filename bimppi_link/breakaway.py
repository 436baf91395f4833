"""The gear's static friction, measured at the instant it breaks free (issue 14, lever 1).

At the start of a plan the vehicle stands on its reference, held by static friction, while
the controller's torque builds up; the gear breaks free when that torque plus the gravity
torque reaches the Coulomb limit k N. So the torque the plant felt at the last sample
before the motion, beside the model's gravity torque at that angle, is k N directly:

    k = sgn(motion) (tau_felt + Gs sin(phi) + Gc cos(phi)) / N,   N = push + W cos(phi)

(eq. 23 at rest, the sign convention of identify.py). The RLS cannot learn this from the
samples at rest (they are not in its model), and its friction estimate comes seconds later.

Stuck and free are read from the angle, not the rate: the estimator's rate noise (0.01
rad/s on the SITL vehicle, 0.57 deg/s) hides the slow start of the motion. The angle is
low-passed; the vehicle is stuck while it stays within `band_rad` of where it stopped for
at least `min_stuck_s`, and it has broken free when it leaves that band toward where the
reference moves. The torque taken is the one `lookback_s` before the last sample still
within `onset_rad` of the anchor (the motion's onset, before the excess torque that
accelerates it), through a model of the motor lag.

A measurement outside (0, max_friction_arm_m] (a push the wrong way, a disturbance that
moved the vehicle, a glitch) is refused: the caller keeps what it had (fallback).

Pure: no I/O, no clock; one instance per loop.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class BreakawaySettings:
    filter_s: float = 0.05  # s, low-pass of the angle (noise 0.002 rad -> ~0.0005)
    motor_lag_s: float = 0.03  # s, the torque as the plant feels it
    band_rad: float = math.radians(0.2)  # left this far from the anchor: moving
    onset_rad: float = math.radians(0.05)  # the motion's onset: the torque taken
    min_stuck_s: float = 0.5  # s within the band before a departure counts as a breakaway
    max_friction_arm_m: float = 0.05  # m (identify.EstimatorSettings' bound)
    # s before the onset's band was left: the filter's delay (0.05) and a start under a
    # torque ramp of 0.1-0.5 N m/s; 0.05 read 0.8 mm high, 0.1 within +-0.2 mm on average.
    lookback_s: float = 0.1
    history_s: float = 1.0  # s of samples kept to find the onset
    min_dt_s: float = 1e-4  # s: samples closer or further apart than these restart it
    max_dt_s: float = 0.1


class Breakaway:
    """Feed every sample; `update` returns the friction arm k (m) at a breakaway, else None."""

    def __init__(self, weight_n: float, settings: BreakawaySettings | None = None) -> None:
        """`weight_n`: m g of the configured vehicle (N), for the normal force."""
        self.settings = settings or BreakawaySettings()
        self.weight_n = weight_n
        self.measured = 0  # breakaways measured and accepted
        self.refused = 0  # breakaways whose figure was refused
        self.reset()

    def reset(self) -> None:
        """Forget the state (an entry, a HOLD: the torques sent were not all applied)."""
        self._angle: float | None = None  # low-passed phi
        self._torque: float | None = None  # lagged torque
        self._anchor = 0.0
        self._stuck_s = 0.0
        self._anchored_s = 0.0  # s since the anchor was set at a stop
        self._history: deque[tuple[float, float, float]] = deque()  # (angle, phi, torque)

    @property
    def lagged_torque(self) -> float | None:
        """N m: the torque as the plant feels it (through the motor lag); None before the
        first sample after a reset."""
        return self._torque

    @property
    def still_s(self) -> float:
        """s the (low-passed) angle has stayed within the band: > band / rate at any rate."""
        return self._stuck_s

    def update(self, phi: float, torque: float, push: float, dt: float,
               gravity_sin: float, gravity_cos: float, reference_rate: float) -> float | None:
        """One sample: roll phi (rad), the roll torque the mixer kept (N m), the push toward
        the pipe (N), dt (s), the model's gravity coefficients Gs, Gc (N m, identify.py's)
        and the reference's rate (rad/s). Returns k (m) when the gear has just broken free
        toward where the reference moves and the figure is plausible."""
        s = self.settings
        if not (math.isfinite(phi) and math.isfinite(torque) and math.isfinite(push)
                and math.isfinite(dt)) or not s.min_dt_s <= dt <= s.max_dt_s:
            # A glitch or a gap: what was stuck before may not be now.
            self.reset()
            return None
        if self._angle is None or self._torque is None:
            self._angle, self._torque, self._anchor = phi, torque, phi
            self._history.append((phi, phi, torque))
            return None
        self._angle += dt / (s.filter_s + dt) * (phi - self._angle)
        self._torque += (1.0 if s.motor_lag_s <= 0.0
                         else 1.0 - math.exp(-dt / s.motor_lag_s)) * (torque - self._torque)
        self._history.append((self._angle, phi, self._torque))
        while len(self._history) > max(2, round(s.history_s / dt)):
            self._history.popleft()
        moved = self._angle - self._anchor
        if abs(moved) <= s.band_rad:
            self._stuck_s += dt
            if self._stuck_s - dt < s.min_stuck_s <= self._stuck_s:
                # Stuck: where it stands now (the filter has settled), not where the band
                # was entered while it was still moving.
                self._anchor, self._anchored_s = self._angle, 0.0
            elif self._stuck_s >= s.min_stuck_s:
                # From then on the mean of the angle: the noise would move the onset.
                self._anchored_s += dt
                self._anchor += dt / self._anchored_s * (self._angle - self._anchor)
            return None
        was_stuck = self._stuck_s >= s.min_stuck_s
        anchor = self._anchor
        self._anchor, self._stuck_s = self._angle, 0.0
        if not was_stuck or moved * reference_rate <= 0.0:
            # Only a departure the way the reference moves is the torque breaking the gear
            # free; at rest the angle's noise, a push's ramp or a knock also leave the band.
            return None
        # When it started to move: the last sample within the onset's band, less the
        # low-pass's delay and the time a slow start takes to get that far (`lookback_s`).
        # The torque then broke it free.
        history = list(self._history)
        crossed = 0
        for i in range(len(history) - 1, -1, -1):
            if abs(history[i][0] - anchor) <= s.onset_rad:
                crossed = i
                break
        onset = max(crossed - round(s.lookback_s / dt), 0)
        onset_phi, onset_torque = history[onset][1], history[onset][2]
        normal = push + self.weight_n * math.cos(onset_phi)
        if normal <= 0.0:
            self.refused += 1
            return None
        held = onset_torque + gravity_sin * math.sin(onset_phi) \
            + gravity_cos * math.cos(onset_phi)
        arm = math.copysign(1.0, moved) * held / normal
        if not 0.0 < arm <= s.max_friction_arm_m:
            self.refused += 1
            return None
        self.measured += 1
        return arm
