"""The on-line adaptation as one object for a control loop: estimator + adaptive controller.

    adaptation = Adaptation(cfg)                      # cfg: config.Config with `adaptive:`
    pipeline = InspectionPipeline(cfg, adaptation.controller)
    ...every ATTITUDE sample in regime I, after pipeline.step(...) -> out:
    adaptation.update(phi, phi_dot, out, dt)          # rad (unwrapped), rad/s, -, s
    record = adaptation.log_record()                  # flat dict of floats/bools to log

Pure, no I/O, no clock: the caller passes dt. The estimate persists across plans and entries
into I (warm start on the same pipe); `learned()` and `keep()` carry it across a restart
(learned.py); `reset()` forgets it (a new pipe, a payload change). Importing this module
does not load the simulator.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from .breakaway import Breakaway, BreakawaySettings
from .config import Config
from .control.adaptive import AdaptiveIntegralSdreController
from .delay import DelayPredictor
from .identify import PARAMETERS, Estimate, EstimatorSettings, PlantParameters, RlsEstimator
from .learned import LearnedEstimate, difference, plain
from .pipeline import InspectionOutput
from .plant import PipeRotation
from .protocol import EstimateValue

# |sin(phi)| up to which a breakaway is measured on the configured gravity (11.5 deg from the
# top or the bottom): 0.3 m g r sin(phi) stays below 0.1 of the Coulomb torque there.
BREAKAWAY_MAX_SIN = 0.2
# s within breakaway.py's band (0.2 deg) for the gear to count as stuck: below 2 deg/s.
STUCK_S = 0.1


def nominal_parameters(cfg: Config) -> PlantParameters:
    """The configured model: the estimator's prior and the fallback."""
    plant = PipeRotation.from_vehicle(cfg.vehicle)
    a = cfg.adaptive
    return PlantParameters(plant.inertia, plant.gravity_moment, 0.0, a.viscous_nm_s_rad,
                           a.friction_arm_m)


def estimator_settings(cfg: Config) -> EstimatorSettings:
    a = cfg.adaptive
    return EstimatorSettings(forgetting=a.forgetting, motor_lag_s=a.motor_lag_s,
                             min_gravity_excitation=a.min_gravity_excitation)


def learned_under(cfg: Config) -> dict[str, Any]:
    """What an estimate learned with `cfg` depends on (learned.py): the vehicle (its pipe
    geometry with it), the contact push, the estimator's prior and settings. Not the
    controller's weights: they do not change what the load is."""
    return plain({"vehicle": dataclasses.asdict(cfg.vehicle),
                  "contact_margin": cfg.inspection.contact_margin,
                  "prior": dataclasses.asdict(nominal_parameters(cfg)),
                  "estimator": dataclasses.asdict(estimator_settings(cfg))})


def _or(value: float | None, default: float) -> float:
    return default if value is None else value


def fallback_law(cfg: Config) -> Config:
    """`cfg` with the adaptive controller's fallback law as its controller: the integral
    SDRE with adaptive.fallback_* weights (null: the configured law's), no feed-forward. It
    flies while the gravity is not trusted; `bimppi sim robust --fallback` checks it."""
    ctl, a = cfg.controller, cfg.adaptive
    sdre = dataclasses.replace(ctl.sdre, q11=_or(a.fallback_q11, ctl.sdre.q11),
                               q22=_or(a.fallback_q22, ctl.sdre.q22),
                               r=_or(a.fallback_r, ctl.sdre.r))
    return dataclasses.replace(cfg, controller=dataclasses.replace(
        ctl, kind="integral_sdre", sdre=sdre, gravity_feedforward=False,
        integral_gain=_or(a.fallback_integral_gain, ctl.integral_gain)))


def make_adaptive(cfg: Config) -> AdaptiveIntegralSdreController:
    """The adaptive controller of `cfg`: its fallback law (fallback_law) while the gravity
    is not trusted, adaptive.* weights while it is compensated."""
    ctl, a = cfg.controller, cfg.adaptive
    fb = fallback_law(cfg).controller
    return AdaptiveIntegralSdreController(
        PipeRotation.from_vehicle(cfg.vehicle), fb.sdre.q11, fb.sdre.q22, fb.sdre.r,
        fb.integral_gain,
        push_n=cfg.inspection.contact_margin * cfg.vehicle.weight_n,
        weight_n=cfg.vehicle.weight_n, friction_compensation=a.friction_compensation,
        gravity_compensation=a.gravity_compensation,
        compensated_weights=(_or(a.q11, ctl.sdre.q11), _or(a.q22, ctl.sdre.q22),
                             _or(a.r, ctl.sdre.r), _or(a.integral_gain, ctl.integral_gain)),
        integrator_limit_nm=ctl.integrator_limit_nm,
        stiction_integrator=a.stiction_integrator)


class Adaptation:
    """RlsEstimator feeding AdaptiveIntegralSdreController, sample by sample."""

    def __init__(self, cfg: Config, settings: EstimatorSettings | None = None,
                 estimator: RlsEstimator | None = None) -> None:
        self.controller = make_adaptive(cfg)
        self.estimator = estimator or RlsEstimator(nominal_parameters(cfg),
                                                   cfg.vehicle.weight_n,
                                                   settings or estimator_settings(cfg))
        self.estimate: Estimate = self.estimator.estimate()
        self.controller.set_model(self.estimate)
        self.weight_n = cfg.vehicle.weight_n
        self.under = learned_under(cfg)
        # The loop's delay predictor, if any (the loop sets it): it is handed the friction
        # flown with, so that a gear held by static friction is not predicted moving.
        self.predictor: DelayPredictor | None = None
        self.breakaway = Breakaway(cfg.vehicle.weight_n, BreakawaySettings(
            motor_lag_s=self.estimator.settings.motor_lag_s,
            max_friction_arm_m=self.estimator.settings.max_friction_arm_m)) \
            if cfg.adaptive.breakaway_friction else None
        # An entry into I with the load kept: until the gear has broken free, the estimated
        # gravity is not cancelled (entered_i).
        self._until_free = False
        self._held_nm = 0.0  # N m: _held_while_stuck's

    def update(self, phi: float, phi_dot: float, out: InspectionOutput, dt: float) -> bool:
        """Feed one sample: the state the controller saw (phi rad unwrapped, phi_dot rad/s),
        the pipeline's output for it (the torque the mixer kept, its push, saturation and
        fault flags) and dt (s). Re-schedules the controller for the next sample. Returns
        True if the estimator used the sample."""
        if out.fault:
            used = self.estimator.update(math.nan, math.nan, math.nan, math.nan, dt)
        else:
            push = -(out.forces[0] + out.forces[1] + out.forces[2] + out.forces[3])
            used = self.estimator.update(phi, phi_dot, out.torque, push, dt, out.saturated)
            self.controller.set_push(push)  # the friction's push, as the estimator's
            if self.breakaway is not None:
                self._breakaway(phi, out.torque, push, dt)
        self.estimate = self.estimator.estimate()
        broke_free = self._until_free and self.controller.reference_rate != 0.0 \
            and not self.controller.gear_stuck
        if broke_free:
            self._until_free = False  # the learned law from here, with the whole load
        self.controller.set_model(self._flown(self.estimate), broke_free=broke_free)
        if self.predictor is not None and self.controller.friction_compensation \
                and not out.fault:
            self._hand_predictor(self.predictor, phi, push)
        return used

    def _hand_predictor(self, predictor: DelayPredictor, phi: float, push: float) -> None:
        """The delay predictor predicts with the model flown. While the gravity is trusted
        (and cancelled) that is the whole estimate: its gravity and the friction braking a
        moving gear; without the braking the predicted rate ran 25-31 deg/s above the
        measured 6 deg/s at 240-300 deg on the perturbed vehicle, and the rate feedback
        on it lagged the vehicle 3 deg. Until then the configured plant and only the hold:
        with its gravity 29 % off on the perturbed vehicle the braking made it ring. While
        the breakaway detector sees the gear stuck, a small measured rate is noise
        (DelayPredictor.seen_stuck), and the Coulomb limit is at least the torque that has
        held it (_held_while_stuck): beyond the model's limit (on the perturbed vehicle
        the prior's is half the true one) the predictor had the standing gear moving at
        3-17 deg/s over its horizon, measured in a companion run."""
        ctl = self.controller
        coulomb = self.estimate.used.coulomb_nm(push + self.weight_n * math.cos(phi))
        predictor.seen_stuck = ctl.gear_stuck  # the rate's noise is not a motion then
        trusted = ctl.gravity_compensation
        plant, offset = (ctl.plant, ctl.model.com_offset_rad) if trusted else (ctl.nominal, 0.0)
        coulomb = max(coulomb, self._held_while_stuck(phi, plant, offset))
        if trusted:
            predictor.set_model(plant, offset, coulomb, kinetic=True,
                                viscous_nm_s_rad=ctl.model.viscous_nm_s_rad)
        else:
            predictor.set_model(plant, coulomb_nm=coulomb)

    def _held_while_stuck(self, phi: float, plant: PipeRotation, com_offset_rad: float
                          ) -> float:
        """N m: the largest driving torque (the plant's lagged torque plus the predictor's
        gravity) that has held the gear since the detector last saw it stuck, 0 when it is
        not: static friction is at least that, whatever the model's Coulomb limit says."""
        lagged = None if self.breakaway is None else self.breakaway.lagged_torque
        if not self.controller.gear_stuck or lagged is None:
            self._held_nm = 0.0
            return 0.0
        self._held_nm = max(self._held_nm,
                            abs(lagged + plant.gravity_torque(phi + com_offset_rad)))
        return self._held_nm

    def _breakaway(self, phi: float, torque: float, push: float, dt: float) -> None:
        assert self.breakaway is not None
        g = self.estimate.used
        arm = self.breakaway.update(phi, torque, push, dt,
                                    g.gravity_moment * math.cos(g.com_offset_rad),
                                    g.gravity_moment * math.sin(g.com_offset_rad),
                                    self.controller.reference_rate)
        gravity_known = self.estimate.trusted[1] and self.estimate.trusted[2]
        # Away from the top and the bottom an error of the configured m g r (30 % with a
        # payload) is read as friction; there, only a trusted gravity model will do.
        self.controller.gear_stuck = self.breakaway.still_s >= STUCK_S
        if arm is not None and not self.estimate.trusted[4] \
                and (gravity_known or abs(math.sin(phi)) <= BREAKAWAY_MAX_SIN):
            self.estimator.seed_friction(arm)
            self.controller.rebase()

    def entered_i(self) -> None:
        """An entry into I that keeps the load (adaptive.keep_across_entries): the first
        breakaway is flown by the configured law (its integrator builds the breakaway
        torque in about 2 s), the learned one from the first sample the gear moves with the
        reference. With the compensated law from rest the gear stayed stuck 2.5 s (5 deg
        behind on the perturbed SITL vehicle; docs/tuning.md)."""
        self.resync()
        self._until_free = self.breakaway is not None  # it tells stuck from free

    def _flown(self, e: Estimate) -> Estimate:
        """What the controller flies: the estimate, without the gravity before the first
        breakaway of an entry (entered_i)."""
        if not self._until_free:
            return e
        return e._replace(trusted=(e.trusted[0], False, False, *e.trusted[3:]))

    def resync(self) -> None:
        """The torques of the last samples were not applied as sent (a HOLD, a restart):
        keep the estimate, restart the estimator's filters."""
        self.estimator.restart_filters()
        if self.breakaway is not None:
            self.breakaway.reset()

    def learned(self) -> LearnedEstimate | None:
        """What to keep across a restart; None while nothing is learned."""
        est = self.estimator
        if est.samples == 0 and est.friction_seed is None:
            return None
        return LearnedEstimate(est.state(), self.under)

    def keep(self, saved: LearnedEstimate) -> str | None:
        """Continue from `saved` (a previous run's learned()) if it was learned under this
        configuration: None when kept, else why it is discarded (the estimate is then the
        configured model, as after reset)."""
        changed = difference(plain(saved.under), self.under)
        if changed is not None:
            self.reset()
            return f"learned under another configuration ({changed})"
        try:
            self.estimator.restore(saved.state)
        except ValueError as exc:
            self.reset()
            return f"not an estimate of this estimator ({exc})"
        self._rescheduled()
        return None

    def _rescheduled(self) -> None:
        self.estimate = self.estimator.estimate()
        self.controller.set_model(self._flown(self.estimate))

    def reset(self) -> None:
        """Forget the estimate (new pipe or payload): back to the configured law."""
        self.estimator.reset()
        if self.breakaway is not None:
            self.breakaway.reset()
        if self.predictor is not None:  # the configured plant, no friction until the next
            self.predictor.set_model(self.controller.nominal)  # sample says on what
            self.predictor.seen_stuck = False
        self._until_free = False
        self._held_nm = 0.0
        self._rescheduled()
        self.controller.set_push(self.controller.contact_push_n)

    def log_record(self) -> dict[str, float | bool | int]:
        """Flat record for the log and the ground station (names are stable)."""
        e, u = self.estimate, self.estimate.used
        rec: dict[str, float | bool | int] = {}
        for name, value, std, ok in zip(PARAMETERS, e.theta, e.std, e.trusted, strict=True):
            rec[f"est_{name}"] = value
            rec[f"est_{name}_std"] = std
            rec[f"est_{name}_trusted"] = ok
        rec.update({"used_inertia": u.inertia, "used_mgr_nm": u.gravity_moment,
                    "used_com_offset_deg": math.degrees(u.com_offset_rad),
                    "used_viscous_nm_s_rad": u.viscous_nm_s_rad,
                    "used_friction_arm_m": u.friction_arm_m,
                    "est_samples": e.samples, "est_rejected": e.rejected,
                    "est_excitation": e.excitation,
                    "gravity_compensation": self.controller.gravity_compensation,
                    "compensation_nm": self.controller.last_compensation})
        return rec

    def named_values(self) -> tuple[tuple[str, float], ...]:
        """(NAMED_VALUE_FLOAT name, value) of the estimate for the ground station."""
        e, u, v = self.estimate, self.estimate.used, EstimateValue
        trusted = sum(1 << i for i, ok in enumerate(e.trusted) if ok)
        return ((v.MGR, u.gravity_moment), (v.COM, math.degrees(u.com_offset_rad)),
                (v.FRICTION, u.friction_arm_m), (v.VISCOUS, u.viscous_nm_s_rad),
                (v.TRUSTED, float(trusted)),
                (v.GRAVITY, 1.0 if self.controller.gravity_compensation else 0.0),
                (v.SAMPLES, float(e.samples)), (v.REJECTED, float(e.rejected)))

    def describe(self) -> str:
        """One line for the companion's log: what is flown with, and what is trusted."""
        e, u = self.estimate, self.estimate.used
        trusted = ",".join(n for n, ok in zip(PARAMETERS, e.trusted, strict=True) if ok)
        law = "gravity cancelled" if self.controller.gravity_compensation \
            else "configured law"
        return (f"m g r {u.gravity_moment:.3f} N m, CoM offset "
                f"{math.degrees(u.com_offset_rad):+.1f} deg, friction arm "
                f"{u.friction_arm_m * 1000:.1f} mm, viscous {u.viscous_nm_s_rad:.3f} N m s/rad; "
                f"trusted {trusted or 'none'} (excitation {e.excitation:.1e}); {law}; "
                f"{e.samples} samples used, "
                f"{e.rejected} refused")
