"""Integral SDRE re-scheduled from the on-line estimate (identify.py), with friction and
(optionally) gravity compensation.

Certainty equivalence on the tuned law: the exact Riccati gains of sdre.py are computed for
the plant the estimator believes in (inertia J, gravity moment m g r, centre-of-mass offset
d: the SDC coefficient is taken at phi + d), and a feed-forward adds the friction the
estimator has found along the reference, k N(phi) sgn(phi_ref_dot) + b phi_ref_dot, so that
the integrator does not have to build it up when the gear breaks free. With
`gravity_feedforward` it also cancels the estimated gravity torque, -m g r sin(phi + d),
and the gains are those of the residual double integrator (as sdre.py does
for the configured model), with their own weights tuned for that structure.

Fallback: the gravity compensation runs only while the estimator trusts the gravity terms;
otherwise the law is the fallback one (the constructor's weights: adaptation.fallback_law,
by default the configured law's; no gravity feed-forward, gains on the configured model),
because a feed-forward from a wrong model is a disturbance and its weights are softer. At a
switch to the compensated law the integrator starts from 0 (the trusted model carries the
load); back to the fallback law it is re-set so that the law carries the load the
compensated one did (_hand_over). Other untrusted parameters are the configured ones
(Estimate.used), so with no estimate this is IntegralSdreController with the fallback
weights, plus the configured friction (0 by default).

Against the gear's static friction, with `stiction_integrator` (docs/tuning.md, "The
breakaway"): the integrator holds while the gear is stuck ahead of the reference
(`gear_stuck`, told by the caller) and runs STUCK_BEHIND_INTEGRAL_RATE times as fast while
it is stuck behind; a plan leaving from rest starts from the model's holding torque, not
from whatever the integrator held at rest.
"""

from __future__ import annotations

import math

from ..identify import Estimate, PlantParameters
from ..plant import PipeRotation
from .base import Gains
from .sdre import IntegralSdreController, exact_k12_k22

# Below this reference rate (rad/s) the friction feed-forward fades out linearly, so that it
# does not step at a plan's first sample (a kick if the friction is overestimated). Small: the
# gear is held by static friction until the whole Coulomb torque is there, and while the
# feed-forward fades in the integrator winds up against it and throws the vehicle ahead at
# the breakaway (2 deg/s, 1.3 s of a 1.5 deg/s^2 plan, gave 1.4 deg of overshoot offline).
FRICTION_RAMP_RATE = math.radians(0.5)
# The integrator's rate while the gear is stuck behind the reference (static friction holds it
# while the reference leaves), against 1 elsewhere: the breakaway's torque is built sooner,
# so the gear leaves with less lag and is thrown ahead less when it does. Offline, perturbed
# cold, seeds 0-39: over 1.2 deg in 9 -> 2, worst 1.27 -> 1.23 deg (1.5 and 2.5 threw single
# seeds further, 1.38 and 1.36); docs/tuning.md, "The integrator hurries while stuck behind".
STUCK_BEHIND_INTEGRAL_RATE = 2.0
# N m: at the switch to the compensated law the trusted model's load replaces the configured
# law's by up to this much (_hand_over). The configured law's integrator swings with the
# stick-slip: its load differed from the trusted model's by -0.04 to +0.09 N m in seven
# traced switches on the perturbed SITL vehicle. A larger difference is a model error, not a
# swing: the integrator keeps the excess, and the torque steps by no more than this.
MODEL_HANDOVER_NM = 0.1


class AdaptiveIntegralSdreController(IntegralSdreController):
    """IntegralSdreController whose plant model follows `set_model` (call it at any rate)."""

    name = "adaptive_sdre"

    def __init__(self, plant: PipeRotation, q11: float, q22: float, r: float,
                 integral_gain: float, *, push_n: float, weight_n: float,
                 friction_compensation: bool = True, gravity_compensation: bool = False,
                 compensated_weights: tuple[float, float, float, float] | None = None,
                 stiction_integrator: bool = False, **kwargs: object) -> None:
        """q11, q22, r, integral_gain: the configured (fallback) law. `push_n`: the contact
        push toward the pipe (N), the friction model's push until `set_push` says what the
        mixer applied; `weight_n`: m g configured (N), for the normal force
        N(phi) = push + W cos(phi) of the friction model. `compensated_weights`: (q11, q22,
        r, K_I) used while the gravity is compensated (default: the same)."""
        kwargs.pop("gravity_feedforward", None)
        super().__init__(plant, q11, q22, r, integral_gain, **kwargs)
        self.nominal = plant
        self.contact_push_n, self.weight_n = push_n, weight_n
        self.push_n = push_n  # N: the push the friction feed-forward presses with (set_push)
        self.friction_compensation = friction_compensation
        self.gravity_compensation_allowed = gravity_compensation
        self.gravity_compensation = False  # on only while the estimate is trusted
        self._weights = {False: (q11, q22, r, integral_gain),
                         True: compensated_weights or (q11, q22, r, integral_gain)}
        # After the law or its feed-forward changed (_hand_over): the old law's load (N m, its
        # torque at zero error), whether the trusted model takes it over at the next step,
        # and whether within MODEL_HANDOVER_NM of the old load.
        self._handover: tuple[float, bool, bool] | None = None
        self.model = PlantParameters(plant.inertia, plant.gravity_moment, 0.0, 0.0, 0.0)
        self._ref_rate = 0.0
        self.last_compensation = 0.0  # N m, logged
        # Stiction-aware integrator: while the gear is stuck ahead of the reference (set
        # from outside, `gear_stuck`), the integrator holds. Static friction holds the
        # vehicle there until the reference comes by; integrating the error meanwhile only
        # unwinds the torque the next breakaway needs (stick-slip with the tuned K_I).
        self.stiction_integrator = stiction_integrator
        self.gear_stuck = False
        self._was_at_rest = True  # the reference's rate was 0 at the last step

    def set_model(self, model: PlantParameters | Estimate, broke_free: bool = False) -> None:
        """Fly with these parameters from the next sample (an Estimate: its `used` ones).
        `broke_free`: the gear has just broken free of static friction, so a switch to the
        compensated law now hands the model the whole load (_hand_over).

        Non-finite or non-positive inertia/gravity are ignored (the previous model stays)."""
        if isinstance(model, Estimate):
            est = model
            model = est.used
            compensate = self.gravity_compensation_allowed and est.trusted[1] and est.trusted[2]
        else:
            compensate = self.gravity_compensation_allowed
        if not (math.isfinite(model.inertia) and model.inertia > 0.0
                and math.isfinite(model.gravity_moment) and model.gravity_moment >= 0.0
                and math.isfinite(model.com_offset_rad)
                and math.isfinite(model.viscous_nm_s_rad)
                and math.isfinite(model.friction_arm_m)):
            return
        self.model = model
        if not compensate:  # the configured law: gains on the configured model
            model = PlantParameters(self.nominal.inertia, self.nominal.gravity_moment, 0.0,
                                    model.viscous_nm_s_rad, model.friction_arm_m)
            self.model = model
        self.plant = PipeRotation(model.inertia, model.gravity_moment, self.nominal.gravity_sign)
        if compensate != self.gravity_compensation:
            self._hand_over(to_model=compensate, bounded=not broke_free)
            self.gravity_compensation = compensate
            self.q11, self.q22, self.r, self.integral_gain = self._weights[compensate]

    def set_push(self, push: float) -> None:
        """N: the push toward the pipe the mixer applied at the last sample, for the next
        sample's friction. Not the contact push: to keep the motors of one side reverse
        the mixer adds push (up to inspection.one_side_push_ratio x), the pipe presses back
        as hard and the Coulomb torque grows with it (k 16 mm, 5 N more: 0.08 N m). The
        estimator fits k on the applied push, so a feed-forward on the contact push fell
        short by k times the extra, the steady lag at 240-270 deg on the perturbed vehicle.
        A non-finite or negative push is ignored (the previous one stays)."""
        if math.isfinite(push) and push >= 0.0:
            self.push_n = push

    @property
    def reference_rate(self) -> float:
        """rad/s: the reference's rate at the last step."""
        return self._ref_rate

    def rebase(self) -> None:
        """The feed-forward's model changed under a running integrator (a friction measured
        at the breakaway): re-set the integrator at the next sample so that the law carries
        the same load; what it had built up against the stiction is now the feed-forward."""
        self._hand_over(to_model=False)

    @property
    def load_nm(self) -> float:
        """N m: the load the law carried at the last step, its torque at zero error
        (feed-forward - K_I x integral)."""
        return self.last_compensation - self.integral_gain * self.integral

    def _hand_over(self, to_model: bool, bounded: bool = True) -> None:
        """The law or its feed-forward changes under a running integrator. At the next step
        the integrator is re-set so that the law carries the load the old one carried
        (load_nm) and its own proportional and rate terms act on the errors; `to_model`
        (the gravity just trusted): the trusted model carries the load, the integrator
        starts from 0, unless the model's load is further than MODEL_HANDOVER_NM from the
        old law's: then the integrator keeps the excess. Not `bounded` (the gear has just
        broken free, a warm entry's first breakaway): the old law's load held the static
        friction, which has just let go, so the model's load replaces it whole; bounded,
        the excess threw the gear 3-5 deg ahead at the breakaway of warm plans on the
        perturbed SITL vehicle.

        Why not continue the whole torque: it holds the rate term of the moment, and the
        configured law's integrator, which carries the gravity, swings with the stick-slip.
        Switched so at 74-77 deg on the perturbed SITL vehicle, often in the middle of a
        slip (12-15 deg/s where the plan asks 6), the compensated law braked 0.07-0.13 N m
        less than its model asked, which its K_I of 1.25 took seconds to unwind: 2.1-3.2
        deg ahead at 78-82 deg in 4 of 6 runs (docs/tuning.md, "The switch hands the load
        to the model"). A breakaway's `rebase` carries the load too: continuing the torque
        there threw the nominal gear 1.45-1.64 deg ahead in 2 of 6 companion runs."""
        if self._handover is None:
            load = self.load_nm
        else:  # changed twice before a step: the load is the one the last step flew with
            load, to_model = self._handover[0], to_model or self._handover[1]
            bounded = bounded and self._handover[2]
        self._handover = (load, to_model, bounded)

    def reset(self, phi: float, phi_dot: float, phi_ref: float, phi_ref_dot: float = 0.0,
              torque: float = 0.0) -> None:
        self._handover = None  # re-set to continue from `torque`: nothing left to hand over
        super().reset(phi, phi_dot, phi_ref, phi_ref_dot, torque)

    def pd_gains(self, phi: float) -> tuple[float, float]:
        g = self.plant.input_gain
        f = 0.0 if self.gravity_compensation else \
            self.plant.sdc_coefficient(phi + self.model.com_offset_rad)
        k12, k22 = exact_k12_k22(f, g, self.q11, self.q22, self.r)
        return g * k12 / self.r, g * k22 / self.r

    def gains(self, phi: float, phi_dot: float) -> Gains:
        kp, kd = self.pd_gains(phi)
        return Gains(kp, kd, self.integral_gain)

    def feedforward(self, phi: float) -> float:
        """N m: friction along the reference (+ gravity if enabled)."""
        m = self.model
        total = 0.0
        if self.friction_compensation:
            w = self._ref_rate
            fade = min(abs(w) / FRICTION_RAMP_RATE, 1.0)
            normal = self.push_n + self.weight_n * math.cos(phi)
            total += fade * math.copysign(m.coulomb_nm(normal), w) + m.viscous_nm_s_rad * w
        if self.gravity_compensation:
            total += -self.plant.gravity_sign * m.gravity_moment \
                * math.sin(phi + m.com_offset_rad)
        return total

    def step(self, phi: float, phi_dot: float, phi_ref: float, phi_ref_dot: float, dt: float,
             torque_limit: float = math.inf) -> float:
        self._ref_rate = phi_ref_dot if math.isfinite(phi_ref_dot) else 0.0
        # The base class adds feedforward() only with this flag; the gains above do not
        # depend on it (unlike sdc_seen_by_feedback).
        self.gravity_feedforward = self.friction_compensation or self.gravity_compensation
        self.last_compensation = self.feedforward(phi)
        starting = self.stiction_integrator and self._ref_rate != 0.0 and self._was_at_rest
        self._was_at_rest = self._ref_rate == 0.0
        if starting:
            # A plan leaves from rest: what the integrator held there is whatever static
            # friction took (anything within +-k N), not a load, and added to the friction
            # feed-forward it broke the gear free early or late. Start from the model's
            # holding torque instead; the feed-forward brings the breakaway's.
            self.reset(phi, phi_dot, phi_ref, phi_ref_dot,
                       -self.plant.gravity_sign * self.model.gravity_moment
                       * math.sin(phi + self.model.com_offset_rad))
        if self._handover is not None:
            (load, to_model, bounded), self._handover = self._handover, None
            ff, ki = self.last_compensation, self.integral_gain
            if to_model and not bounded:  # the model's load whole
                load = ff
            elif to_model:  # the model's load, within MODEL_HANDOVER_NM of the old law's
                load = min(max(ff, load - MODEL_HANDOVER_NM), load + MODEL_HANDOVER_NM)
            self.integral = 0.0 if ki <= 0.0 else self._clip_integral((ff - load) / ki, ki)
        held = self.integral
        torque = super().step(phi, phi_dot, phi_ref, phi_ref_dot, dt, torque_limit)
        if self.stiction_integrator and self.gear_stuck:
            ahead = (phi - phi_ref) * self._ref_rate
            if ahead > 0.0:
                self.integral = held  # stuck ahead: wait for the reference, keep the push
            elif ahead < 0.0:  # stuck behind: build the breakaway's torque sooner
                self.integral = self._clip_integral(
                    held + STUCK_BEHIND_INTEGRAL_RATE * (self.integral - held),
                    self.integral_gain)
        return torque
