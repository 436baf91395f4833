"""Loop delay: measure it from the autopilot's echo, and predict the state over it (issue 9).

The loop delay D is what the controller has to look ahead by: the autopilot time at which a
frame is applied minus the autopilot time of the ATTITUDE sample it was computed from
(uplink + companion compute + downlink). Two pure, I/O-free pieces:

- `LoopDelayEstimator` measures D from the ACTUATOR_CONTROL_TARGET echo;
- `DelayPredictor` integrates the plant model over D with the torques already on their way
  to the motors (a Smith-style model predictor), so the controller acts on the state the
  frame will actually meet.

Every time here is in autopilot seconds (ATTITUDE.time_boot_ms / 1000); the companion's
clock only names frames (time_usec) and is never subtracted from an autopilot time.
"""

from __future__ import annotations

import math
from array import array

from .plant import PipeRotation

_INT64_MAX = (1 << 63) - 1
# rad/s: a measured rate this small is the estimator's noise (0.57 deg/s sigma on the SITL
# vehicle) on a gear that may be stuck (DelayPredictor.coulomb_nm).
STILL_RATE = math.radians(2.0)
# rad/s: up to this a measured rate is taken as noise on a gear the caller has seen stuck
# (DelayPredictor.seen_stuck): the horizon starts at rest. End to end the perturbed
# vehicle's first breakaway then overshoots less; 4 deg/s hid the start of the nominal
# one's motion too long (docs/tuning.md, "The first breakaway, measured again").
SEEN_STUCK_MAX_RATE = math.radians(3.0)


class LoopDelayEstimator:
    """Robust estimate of the loop delay D, in autopilot seconds, from the echo.

    For every frame sent: `frame_sent(time_usec, sample_t, controls)` (frame id -> sample
    time and the controls sent, kept in a fixed ring of `capacity` frames: the companion's
    one record of its frames, which the echo comparison reads too, `sent_controls`). For
    every echo: `echo(time_usec, age_ms, latest_sample_t)`. The echo says the frame
    `time_usec` was the last valid one and arrived
    `age_ms` (autopilot clock) before the echo was sent; the echo was sent at about
    `latest_sample_t`, the time of the newest ATTITUDE the companion has received, because
    echo and ATTITUDE share the uplink. So the frame was applied at latest_sample_t - age_ms /
    1000, and one measurement is

        D_i = latest_sample_t - age_ms / 1000 - sample_t(time_usec).

    Why this is right under SITL --speedup: every term is autopilot time (time_boot_ms, the
    autopilot's age, the sample time stored with the frame). A wall-clock delay w on the link
    becomes k w of simulated time at speedup k, which is exactly the delay the simulated
    plant lives through, and that is what we measure. The companion's monotonic time_usec is
    only used as a key to find the frame.

    Error: on an in-order link the newest ATTITUDE left the autopilot up to one ATTITUDE
    period before the echo, so D_i is low by 0..1 period (2.5 ms on average at 200 Hz). On
    a link that reorders (independent jitter per packet) the newest sample may have left
    before or after the echo: D_i is off by up to +- the jitter, but the errors mostly
    cancel in the median (tests: 20-50 ms each way, mean error -0.3 ms, worst 8 ms). The
    echo names the frame in force at an instant, so each frame weighs by how long it was
    applied: the weighting the plant feels.

    Estimate: the `quantile` (default 0.5, the median) of the last `window` accepted
    measurements, `None` until `min_count` of them, clipped to [0, max_delay_s]. The median,
    not a low quantile: the measurement error above is centred or low already, the delay
    the plant meets is the typical one, not the luckiest, and under-estimating D costs a bit
    more than over-estimating it (docs/companion.md); the median also ignores the heavy upper
    tail (a stalled scheduler, a retransmission) and a few garbage values.

    Rejected and counted, never raised: non-finite or out-of-range inputs (`bad_input`), an
    echo for a frame not in the ring (`unmatched`, e.g. after a companion restart), the same
    frame echoed again (`repeats`: the stream stalled, nothing new to learn), a negative
    measurement (`negative`) and one above `plausible_s` (`implausible`).
    """

    def __init__(self, max_delay_s: float = 0.25, window: int = 32, min_count: int = 5,
                 quantile: float = 0.5, capacity: int = 512, plausible_s: float = 2.0) -> None:
        if not (max_delay_s >= 0.0 and window >= 1 and 1 <= min_count <= window
                and 0.0 <= quantile <= 1.0 and capacity >= 1 and plausible_s >= max_delay_s):
            raise ValueError("bad LoopDelayEstimator parameters")
        self.max_delay_s = float(max_delay_s)
        self.min_count = min_count
        self.quantile = quantile
        self.plausible_s = float(plausible_s)
        # Frame ring: preallocated typed arrays, so frame_sent allocates nothing.
        self._cap = capacity
        self._usec = array("q", bytes(8 * capacity))
        self._sample = array("d", bytes(8 * capacity))
        self._controls = [array("d", bytes(8 * capacity)) for _ in range(4)]
        self._head = 0  # next write position
        self._count = 0
        self._window = window
        self._meas = array("d", bytes(8 * window))
        self._meas_head = 0
        self._meas_count = 0
        self._last_echo_usec: int | None = None
        self.estimate: float | None = None
        self.bad_input = 0
        self.unmatched = 0
        self.repeats = 0
        self.negative = 0
        self.implausible = 0
        self.measurements = 0  # accepted, total

    def reset(self) -> None:
        """Forget frames and measurements (autopilot reboot: its clock restarted)."""
        self._head = self._count = 0
        self._meas_head = self._meas_count = 0
        self._last_echo_usec = None
        self.estimate = None

    @property
    def rejected(self) -> int:
        return self.bad_input + self.unmatched + self.repeats + self.negative + self.implausible

    def frame_sent(self, time_usec: int, sample_t: float,
                   controls: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
                   ) -> None:
        """A frame named `time_usec` (companion µs) carrying `controls` was computed from
        the sample at `sample_t` (autopilot s)."""
        usec = _as_usec(time_usec)
        if usec is None or not _finite(sample_t):
            self.bad_input += 1
            return
        if self._count and usec <= self._usec[(self._head - 1) % self._cap]:
            self.bad_input += 1  # time_usec must increase (the autopilot drops it otherwise)
            return
        self._usec[self._head] = usec
        self._sample[self._head] = sample_t
        for ring, value in zip(self._controls, controls, strict=True):
            ring[self._head] = value
        self._head = (self._head + 1) % self._cap
        if self._count < self._cap:
            self._count += 1

    def echo(self, time_usec: int, age_ms: float, latest_sample_t: float) -> float | None:
        """An ACTUATOR_CONTROL_TARGET echo (time_usec, controls[4] = age in ms) arrived; the
        newest ATTITUDE so far was at `latest_sample_t`. Returns the (new) estimate."""
        usec = _as_usec(time_usec)
        if usec is None or not (_finite(age_ms) and _finite(latest_sample_t)) or age_ms < 0.0:
            self.bad_input += 1  # includes age -1: no frame accepted yet
            return self.estimate
        if usec == self._last_echo_usec:
            self.repeats += 1
            return self.estimate
        idx = self._find(usec)
        if idx is None:
            self.unmatched += 1
            return self.estimate
        sample_t = self._sample[idx]
        self._last_echo_usec = usec
        d = latest_sample_t - age_ms * 1e-3 - sample_t
        if d < 0.0:
            self.negative += 1
            return self.estimate
        if d > self.plausible_s:
            self.implausible += 1
            return self.estimate
        self._meas[self._meas_head] = d
        self._meas_head = (self._meas_head + 1) % self._window
        if self._meas_count < self._window:
            self._meas_count += 1
        self.measurements += 1
        if self._meas_count >= self.min_count:
            # A sort of <= `window` values at echo rate (~10 Hz), not per sample.
            values = sorted(self._meas[:self._meas_count])
            q = values[round(self.quantile * (len(values) - 1))]
            self.estimate = min(max(q, 0.0), self.max_delay_s)
        return self.estimate

    def sent_controls(self, time_usec: int) -> tuple[float, float, float, float] | None:
        """The controls of the frame named `time_usec`, None if not in the ring."""
        usec = _as_usec(time_usec)
        idx = None if usec is None else self._find(usec)
        if idx is None:
            return None
        c = self._controls
        return c[0][idx], c[1][idx], c[2][idx], c[3][idx]

    def _find(self, usec: int) -> int | None:
        """The ring index of frame `usec`: scan back from the newest (the echoed frame is
        a few tens of frames old), stop once past it (time_usec increases)."""
        cap, idx = self._cap, self._head
        for _ in range(self._count):
            idx = (idx - 1) % cap
            stored = self._usec[idx]
            if stored == usec:
                return idx
            if stored < usec:
                return None
        return None


def _finite(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _as_usec(x: object) -> int | None:
    """A frame id as the int64 MAVLink carries, or None for garbage."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    if isinstance(x, float):
        if not math.isfinite(x) or x != math.floor(x):
            return None
        x = int(x)
    return x if 0 <= x <= _INT64_MAX else None


class DelayPredictor:
    """Smith-style model predictor: (phi, phi_dot) at sample_t + D from the measured state.

    Per sample: `predict(sample_t, phi, phi_dot)` before the controller, `record(sample_t,
    torque)` after it with the roll torque actually sent (the mixer's, not the demand). The
    torque recorded for the sample at t_i is applied at t_i + D until the next frame's
    t_{i+1} + D, so over the horizon [t, t + D) the plant gets the torques recorded at
    [t - D, t): all of them known. We integrate eq. 23 (PipeRotation, RK4, torque held over
    each recorded interval, disturbance 0) through them: no new information, only the
    model's own answer to "where will the vehicle be when this frame lands".

    `delay` (s, autopilot time; set it from `LoopDelayEstimator.estimate`) None: identity.
    The horizon is delay + `lag_s`, clipped to `max_delay_s`; <= 0: identity. `lag_s` is the
    motors' first-order time constant taken as extra dead time (its slow-response
    equivalent): offline, with 30 ms motors, predicting over D alone leaves 47 deg at
    D = 150 ms, over D + 30 ms 2.3 deg (docs/companion.md).

    Cost: one RK4 step per recorded interval in the horizon, more only for an interval
    longer than `max_step_s` (a gap in the samples), bounded by `capacity` + max_delay_s /
    max_step_s steps; no allocation beyond the returned tuple. Not modelled: the
    disturbance, the motors' lag beyond `lag_s`, PWM quantisation, a delay that changes
    inside the horizon.

    History is invalid after a controller reset or an autopilot HOLD (the torques recorded
    are not what was applied): call `reset(torque)` with the torque in force from then on
    (0 in HOLD: the collective has no differential). Time going backwards resets it too.

    The model: `plant` (set it, or `set_model`, to what the controller flies with), the
    centre-of-mass offset `com_offset_rad` (gravity torque s m g r sin(phi + d)), and the
    gear's friction: `coulomb_nm` holds a gear nearly still; with `kinetic` it also brakes a
    moving one (and `viscous_nm_s_rad` with it), as sitl/physics.py has it. Without the
    kinetic part a gear rolling under a torque that only balances gravity and friction is
    predicted accelerating: on the perturbed SITL vehicle, with the configured plant, the
    rate came out up to 31 deg/s above the measured 6 deg/s over a 30 ms horizon. A gear the
    caller has seen stuck (`seen_stuck`) starts the horizon at rest unless its measured
    rate is beyond SEEN_STUCK_MAX_RATE: the rate's noise is not a motion.
    """

    def __init__(self, plant: PipeRotation, delay: float | None = None, capacity: int = 128,
                 max_delay_s: float = 0.3, max_step_s: float = 0.01, lag_s: float = 0.0) -> None:
        if not (capacity >= 1 and max_delay_s >= 0.0 and max_step_s > 0.0 and lag_s >= 0.0):
            raise ValueError("bad DelayPredictor parameters")
        self.plant = plant
        self.delay = delay
        self.lag_s = float(lag_s)
        self.max_delay_s = float(max_delay_s)
        self.max_step_s = float(max_step_s)
        self._cap = capacity
        self._t = array("d", bytes(8 * capacity))
        self._tau = array("d", bytes(8 * capacity))
        self._head = 0
        self._count = 0
        # The torque in force before the oldest record: the reset torque, or the torque of
        # the record the ring last overwrote.
        self._before = 0.0
        # N m, the gear's Coulomb limit over the horizon (the caller's model, 0: none). With
        # it the gear sticks in the prediction as on the pipe: without it a vehicle held by
        # static friction under the breakaway torque is predicted moving at up to 12 deg/s,
        # and the rate feedback on that prediction pushes against the breakaway.
        self.coulomb_nm = 0.0
        self.kinetic = False  # coulomb_nm (and viscous) also brake a moving gear
        self.viscous_nm_s_rad = 0.0  # N m s/rad, with `kinetic` only
        self.com_offset_rad = 0.0  # rad: d of the gravity torque s m g r sin(phi + d)
        # The caller has seen the gear stuck (its low-passed angle, not the noisy rate): a
        # measured rate up to SEEN_STUCK_MAX_RATE is then taken as 0 at the horizon's start.
        self.seen_stuck = False

    def set_model(self, plant: PipeRotation, com_offset_rad: float = 0.0,
                  coulomb_nm: float = 0.0, kinetic: bool = False,
                  viscous_nm_s_rad: float = 0.0) -> None:
        """Predict with this model from the next call (see the class docstring). Non-finite
        or negative friction, or a non-finite offset, leave the previous model."""
        if not (math.isfinite(com_offset_rad) and math.isfinite(coulomb_nm)
                and math.isfinite(viscous_nm_s_rad) and coulomb_nm >= 0.0
                and viscous_nm_s_rad >= 0.0):
            return
        self.plant = plant
        self.com_offset_rad = com_offset_rad
        self.coulomb_nm = coulomb_nm
        self.kinetic = kinetic
        self.viscous_nm_s_rad = viscous_nm_s_rad

    def reset(self, torque: float = 0.0) -> None:
        """Forget the history; `torque` (N m) is taken as applied over the whole horizon."""
        self._head = self._count = 0
        self._before = torque if _finite(torque) else 0.0

    def record(self, sample_t: float, torque: float) -> None:
        """The frame for the sample at `sample_t` (s) carried roll torque `torque` (N m)."""
        if not (_finite(sample_t) and _finite(torque)):
            return
        cap = self._cap
        if self._count:
            last = (self._head - 1) % cap
            if sample_t == self._t[last]:
                self._tau[last] = torque  # the same sample answered again: latest wins
                return
            if sample_t < self._t[last]:
                self.reset(torque)  # autopilot clock went back: old records mean nothing
        if self._count == cap:
            self._before = self._tau[self._head]
        else:
            self._count += 1
        self._t[self._head] = sample_t
        self._tau[self._head] = torque
        self._head = (self._head + 1) % cap

    def predict(self, sample_t: float, phi: float, phi_dot: float) -> tuple[float, float]:
        """(phi, phi_dot) expected at sample_t + delay + lag_s; the input itself when there
        is no delay, on bad input, or if the model's answer were not finite."""
        d = self.delay
        isfinite = math.isfinite
        if d is None or not (isfinite(d) and isfinite(sample_t) and isfinite(phi)
                             and isfinite(phi_dot)):
            return phi, phi_dot
        d += self.lag_s
        if d <= 0.0:
            return phi, phi_dot
        if d > self.max_delay_s:
            d = self.max_delay_s
        start = sample_t - d  # in record time: the torques of [start, sample_t) act next
        cap, head, times, taus = self._cap, self._head, self._t, self._tau
        # Oldest record inside the horizon: scan back from the newest (bounded by capacity).
        n_in = 0
        idx = head
        for _ in range(self._count):
            idx = (idx - 1) % cap
            if times[idx] <= start:
                break
            n_in += 1
        i0 = (head - n_in) % cap  # oldest record after `start`
        # The torque in force at `start`: the record just before the horizon, if kept.
        tau = taus[(i0 - 1) % cap] if n_in < self._count else self._before
        p, w = phi, phi_dot
        if self.seen_stuck and -SEEN_STUCK_MAX_RATE <= w <= SEEN_STUCK_MAX_RATE:
            w = 0.0
        t0 = start
        # One RK4 step per recorded interval, written out here: this runs ~10-40 times per
        # sample (the horizon over 2.5 ms samples), and a call to _integrate per interval
        # cost more than its arithmetic. The same operations in the same order as there
        # (a test holds it to the bit); what only changes with the torque or the interval's
        # length is computed when that changes, not per step.
        plant = self.plant
        inertia = plant.inertia
        b = plant.gravity_sign * plant.gravity_moment / inertia
        max_step = self.max_step_s
        sin = math.sin
        off = self.com_offset_rad
        kinetic = self.kinetic and (self.coulomb_nm > 0.0 or self.viscous_nm_s_rad > 0.0)
        holds = self.coulomb_nm > 0.0
        a = tau / inertia
        h_was = half = sixth = -1.0
        for k in range(n_in + 1):
            if k < n_in:
                j = (i0 + k) % cap
                t1 = times[j]
                if t1 >= sample_t:
                    t1 = sample_t  # records at/after this sample are not in flight yet
            else:
                t1 = sample_t
            if t1 > t0:
                h = t1 - t0
                if kinetic:  # hold and braking (_integrate_with_kinetic_friction)
                    p, w = self._integrate_with_kinetic_friction(p, w, tau, h)
                elif holds:  # the gear's hold (_integrate_with_friction)
                    p, w = self._integrate_with_friction(p, w, tau, h)
                elif h / max_step - 1e-9 > 1.0:  # longer than one step: a gap in the samples
                    p, w = self._integrate(p, w, tau, h)
                else:  # one step: _integrate's RK4 step written out (no call per interval)
                    if h != h_was:
                        h_was, half, sixth = h, 0.5 * h, h / 6.0
                    po = p + off
                    k1v = a + b * sin(po)
                    k2p = w + half * k1v
                    k2v = a + b * sin(po + half * w)
                    k3p = w + half * k2v
                    k3v = a + b * sin(po + half * k2p)
                    k4p = w + h * k3v
                    k4v = a + b * sin(po + h * k3p)
                    p, w = (p + sixth * (w + 2.0 * k2p + 2.0 * k3p + k4p),
                            w + sixth * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))
                t0 = t1
            if k < n_in:
                tau = taus[j]
                a = tau / inertia
            if t0 >= sample_t:
                break
        if not (isfinite(p) and isfinite(w)):
            return phi, phi_dot
        return p, w

    def _integrate(self, p: float, w: float, tau: float, h: float) -> tuple[float, float]:
        """PipeRotation.step_rk4 (disturbance 0) over h, inlined: this runs once per recorded
        interval per sample, and the call and closure there cost more than the arithmetic."""
        steps = max(1, math.ceil(h / self.max_step_s - 1e-9))
        dt = h / steps
        plant = self.plant
        a = tau / plant.inertia  # rad/s^2 from the torque
        b = plant.gravity_sign * plant.gravity_moment / plant.inertia  # times sin(phi)
        sin, half, sixth = math.sin, 0.5 * dt, dt / 6.0
        off = self.com_offset_rad
        for _ in range(steps):
            k1v = a + b * sin(p + off)
            k2p = w + half * k1v
            k2v = a + b * sin(p + off + half * w)
            k3p = w + half * k2v
            k3v = a + b * sin(p + off + half * k2p)
            k4p = w + dt * k3v
            k4v = a + b * sin(p + off + dt * k3p)
            p, w = (p + sixth * (w + 2.0 * k2p + 2.0 * k3p + k4p),
                    w + sixth * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))
        return p, w

    def _integrate_with_friction(self, p: float, w: float, tau: float, h: float
                                 ) -> tuple[float, float]:
        """_integrate, except that a gear nearly still (|w| <= STILL_RATE) under torques the
        Coulomb limit holds stays where it is, at rest (static friction, as sitl/physics.py
        holds it). Only the hold: its kinetic part would make the prediction hinge on the
        exact balance of torque, gravity and friction, which the configured model does not
        know well (off by 30 % with a payload, that made the loop ring); for a model that
        knows them (a trusted estimate) `kinetic` adds it."""
        if self._held(p, w, tau):
            return p, 0.0
        return self._integrate(p, w, tau, h)

    def _held(self, p: float, w: float, tau: float) -> bool:
        """Static friction's hold (sitl/physics.py's rule): a gear nearly still (|w| <=
        STILL_RATE) under torques within the Coulomb limit stays at rest."""
        plant = self.plant
        gravity = plant.gravity_sign * plant.gravity_moment * math.sin(p + self.com_offset_rad)
        return abs(w) <= STILL_RATE and abs(tau + gravity) <= self.coulomb_nm

    def _integrate_with_kinetic_friction(self, p: float, w: float, tau: float, h: float
                                         ) -> tuple[float, float]:
        """_integrate_with_friction's hold, and a moving gear braked by the Coulomb torque
        (against the rate at each step's start) and the viscous one, in the RK4 step; a
        step that would take the rate through zero stops the gear there, and a stopped gear
        stays while the torques are within the Coulomb limit (sitl/physics.py's rules).
        One call per recorded interval: the braking cannot be inlined as cheaply."""
        if self._held(p, w, tau):
            return p, 0.0
        plant = self.plant
        off, coulomb = self.com_offset_rad, self.coulomb_nm
        inv_j = 1.0 / plant.inertia
        gm = plant.gravity_sign * plant.gravity_moment
        steps = max(1, math.ceil(h / self.max_step_s - 1e-9))
        dt = h / steps
        b, c, brake = gm * inv_j, self.viscous_nm_s_rad * inv_j, coulomb * inv_j
        sin, half, sixth = math.sin, 0.5 * dt, dt / 6.0
        a = tau * inv_j
        for _ in range(steps):
            drive = a + b * sin(p + off)
            if w == 0.0:
                if abs(drive) <= brake:
                    continue  # held
                moving = 1.0 if drive > 0.0 else -1.0
            else:
                moving = 1.0 if w > 0.0 else -1.0
            a_f = a - moving * brake
            k1v = drive - moving * brake - c * w
            k2p = w + half * k1v
            k2v = a_f + b * sin(p + off + half * w) - c * k2p
            k3p = w + half * k2v
            k3v = a_f + b * sin(p + off + half * k2p) - c * k3p
            k4p = w + dt * k3v
            k4v = a_f + b * sin(p + off + dt * k3p) - c * k4p
            p, w = (p + sixth * (w + 2.0 * k2p + 2.0 * k3p + k4p),
                    w + sixth * (k1v + 2.0 * k2v + 2.0 * k3v + k4v))
            if w * moving < 0.0:
                w = 0.0  # friction stops the gear, it does not reverse it
        return p, w
