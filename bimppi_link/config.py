"""Vehicle, controller, mixer and PWM-map configuration: YAML -> validated, frozen objects.

A configuration file is either complete, or starts with ``extends: <name or path>`` and
overrides only what it names. The configurations shipped in the package are `SHIPPED`
(``paper``: the paper's vehicle and weights, what `load` gives without a name; ``tuned``:
the tuned controller of docs/tuning.md; ``adaptive``); docs/configuration.md lists each
key with its range and each shipped value.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from . import schema
from .protocol import PLAN_RATE_MIN_DEG_S
from .schema import ConfigError, each, field, in_range, one_of

CONTROLLER_KINDS = ("sdre", "integral_sdre", "servo_sdre", "pid")


@dataclass(frozen=True)
class MotorConfig:
    x_m: float = field(check=in_range(-1.0, 1.0),
                       doc="m, forward of the centre of mass (body x, FLU)")
    y_m: float = field(check=in_range(-1.0, 1.0), doc="m, left of the centre of mass (body y, FLU)")
    spin: str = field(check=one_of("cw", "ccw"), doc="propeller spin seen from above")
    output: int = field(check=in_range(1, 4), doc="autopilot output channel (SERVOn)")


@dataclass(frozen=True)
class VehicleConfig:
    mass_kg: float = field(check=in_range(0.05, 20.0), doc="kg")
    inertia_kg_m2: tuple[float, float, float] = field(check=each(in_range(1e-5, 10.0)),
                                                      doc="kg m^2, (Ixx, Iyy, Izz)")
    gravity_m_s2: float = field(check=in_range(1.0, 30.0), doc="m/s^2")
    com_to_pipe_axis_m: float = field(check=in_range(0.01, 1.0), doc="m, r_ctr when landed")
    max_motor_force_n: float = field(check=in_range(0.1, 200.0), doc="N, fmax of one motor")
    yaw_drag_ratio_m: float = field(check=in_range(1e-4, 0.5), doc="m, kd = c_d / c_t")
    motors: tuple[MotorConfig, ...] = field(doc="paper numbering, motor 1 first")

    def validate(self) -> None:
        for i, value in enumerate(self.inertia_kg_m2):
            if value <= 0:
                raise ConfigError(f"inertia_kg_m2[{i}]", f"must be > 0, got {value!r}")
        if len(self.motors) != 4:
            raise ConfigError("motors", f"must list 4 motors, got {len(self.motors)}")
        outputs = [m.output for m in self.motors]
        if sorted(outputs) != [1, 2, 3, 4]:
            raise ConfigError("motors", f"outputs must be 1..4 once each, got {outputs}")
        # The allocation must be invertible, or the vehicle cannot be flown.
        import numpy as np

        from .vehicle import allocation_matrix  # local: vehicle imports this module

        cond = np.linalg.cond(allocation_matrix(self))
        if not np.isfinite(cond) or cond > 1e8:
            raise ConfigError("motors", "layout gives a singular allocation matrix "
                                        "(check positions and spin directions)")

    @property
    def roll_inertia_about_pipe(self) -> float:
        """kg m^2: m r^2 + Ixx, the inertia of the constrained rotation (eq. 23)."""
        return self.mass_kg * self.com_to_pipe_axis_m**2 + self.inertia_kg_m2[0]

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2


@dataclass(frozen=True)
class SdreWeights:
    q11: float = field(check=in_range(1e-6, 1e6), doc="weight on the angle error")
    q22: float = field(check=in_range(1e-6, 1e6), doc="weight on the rate error")
    r: float = field(check=in_range(1e-6, 1e6), doc="weight on the torque")


@dataclass(frozen=True)
class ServoWeights:
    q_integral: float = field(check=in_range(1e-6, 1e6),
                              doc="weight on the integral of the angle error")
    q11: float = field(check=in_range(1e-6, 1e6), doc="weight on the angle error")
    q22: float = field(check=in_range(1e-6, 1e6), doc="weight on the rate error")
    r: float = field(check=in_range(1e-6, 1e6), doc="weight on the torque")


@dataclass(frozen=True)
class PidGains:
    kp: float = field(check=in_range(0.0, 100.0), doc="N m / rad")
    ki: float = field(check=in_range(0.0, 100.0), doc="N m / (rad s)")
    kd: float = field(check=in_range(0.0, 100.0), doc="N m s / rad")


@dataclass(frozen=True)
class ControllerConfig:
    kind: str = field(check=one_of(*CONTROLLER_KINDS),
                      doc="the law that flies I: its gains below (docs/tuning.md)")
    sdre: SdreWeights = field()
    integral_gain: float = field(check=in_range(0.0, 100.0), doc="K_I, N m / (rad s)")
    servo: ServoWeights = field()
    pid: PidGains = field()
    gravity_feedforward: bool = field(doc="add the model's gravity torque (off in the paper)")
    integrator_limit_nm: float = field(check=in_range(0.0, 50.0, open_low=True),
                                       doc="N m, |K_I * integral| bound")


@dataclass(frozen=True)
class InspectionConfig:
    contact_margin: float = field(check=in_range(0.0, 10.0, open_low=True),
                                  doc="push toward the pipe >= margin * m g")
    max_rate_deg_s: float = field(check=in_range(PLAN_RATE_MIN_DEG_S, 90.0), doc="deg/s")
    collective_ramp_s: float = field(check=in_range(0.05, 10.0),
                                     doc="s, 0 -> contact push on entry")
    plan_accel_deg_s2: float = field(check=in_range(0.1, 1000.0),
                                     doc="deg/s^2, how fast a plan reaches and sheds its rate")
    tracking_bound_deg: float = field(check=in_range(0.5, 45.0),
                                      doc="deg: a plan's bound on |e|, about twice this "
                                          "controller's nominal worst; beyond it the "
                                          "companion's supervisor pauses the plan")
    one_side_push_ratio: float = field(check=in_range(1.0, 3.0),
                                       doc="the push may rise up to this times the requested "
                                           "one to keep every motor reverse under the torque "
                                           "(1 = never: motors cross neutral at their push "
                                           "share)")
    min_spin_force_n: float = field(check=in_range(0.0, 10.0),
                                    doc="N, the least reverse force of a motor kept reverse "
                                        "that way, so that it never stops (like MOT_SPIN_MIN); "
                                        "near zero push, a smaller forward ask stops the motor "
                                        "instead (0 with a ratio of 1: the plain mix)")


@dataclass(frozen=True)
class PwmConfig:
    deadband_us: int = field(check=in_range(0, 200), doc="us each side of 1500 with no thrust")
    thrust_expo: float = field(check=in_range(0.0, 1.0),
                               doc="like MOT_THST_EXPO: 0 linear, 1 quadratic")


@dataclass(frozen=True)
class AdaptiveConfig:
    """On-line identification (identify.py) and the re-scheduled integral SDRE
    (control/adaptive.py). Optional: the defaults describe the configured vehicle."""

    online: bool = field(False, doc="identify the load in the companion during inspection "
                                    "and fly the adaptive controller re-scheduled from it")
    friction_compensation: bool = field(True, doc="add the identified friction along the "
                                                  "reference (adaptive controller only)")
    friction_arm_m: float = field(0.0, check=in_range(0.0, 0.05),
                                  doc="m, configured Coulomb friction arm mu r_pipe: "
                                      "torque = it x the normal force (the estimator's prior "
                                      "and fallback; 0.008 for the SITL's mu 0.1, 16 cm pipe)")
    breakaway_friction: bool = field(False, doc="measure the friction arm when the gear "
                                                "breaks free of static friction (a plan's "
                                                "start) and fly it until the estimator's "
                                                "own is trusted (breakaway.py)")
    stiction_integrator: bool = field(False, doc="hold the integrator while the gear is "
                                                 "stuck ahead of the reference (needs "
                                                 "breakaway_friction: it tells stuck)")
    viscous_nm_s_rad: float = field(0.0, check=in_range(0.0, 1.0),
                                    doc="N m s/rad, configured viscous friction (prior and "
                                        "fallback)")
    forgetting: float = field(0.998, check=in_range(0.9, 1.0, open_low=True),
                              doc="RLS forgetting factor per sample (memory dt / (1 - it))")
    min_gravity_excitation: float = field(0.0, check=in_range(0.0, 1.0),
                                          doc="the gravity estimate is trusted only while the "
                                              "least eigenvalue of the correlation form of "
                                              "the Gram matrix of its and the Coulomb "
                                              "friction's regressors is at least this (1: "
                                              "orthogonal, 0: aliased; 0 here: no check)")
    motor_lag_s: float = field(0.03, check=in_range(0.0, 0.5),
                               doc="s, the motor lag the estimator applies to the torque")
    keep_across_entries: bool = field(False, doc="keep the learned load across entries "
                                                 "into I (a warm start on the same pipe and "
                                                 "payload; after a change: the operator's "
                                                 "estimate reset); false: each entry starts "
                                                 "from the configured model")
    gravity_compensation: bool = field(False, doc="cancel the estimated gravity torque "
                                                  "(then give weights tuned for it below)")
    q11: float | None = field(None, check=in_range(1e-6, 1e6),
                              doc="adaptive controller's q11 (null: controller.sdre's)")
    q22: float | None = field(None, check=in_range(1e-6, 1e6),
                              doc="(null: controller.sdre's)")
    r: float | None = field(None, check=in_range(1e-6, 1e6), doc="(null: controller.sdre's)")
    integral_gain: float | None = field(None, check=in_range(0.0, 100.0),
                                        doc="N m / (rad s) (null: controller.integral_gain)")
    fallback_q11: float | None = field(None, check=in_range(1e-6, 1e6),
                                       doc="q11 of the law flown while the gravity is not "
                                           "trusted, the fallback (null: controller.sdre's)")
    fallback_q22: float | None = field(None, check=in_range(1e-6, 1e6),
                                       doc="(null: controller.sdre's)")
    fallback_r: float | None = field(None, check=in_range(1e-6, 1e6),
                                     doc="(null: controller.sdre's)")
    fallback_integral_gain: float | None = field(None, check=in_range(0.0, 100.0),
                                                 doc="N m / (rad s) (null: "
                                                     "controller.integral_gain)")


@dataclass(frozen=True)
class Config:
    vehicle: VehicleConfig = field()
    controller: ControllerConfig = field()
    inspection: InspectionConfig = field()
    pwm: PwmConfig = field()
    adaptive: AdaptiveConfig = field(default_factory=AdaptiveConfig)

    def validate(self) -> None:
        v = self.vehicle
        push = self.inspection.contact_margin * v.weight_n
        if self.inspection.contact_margin <= 1.0:
            raise ConfigError("inspection.contact_margin",
                              f"contact push {push:.2f} N is not above m g = {v.weight_n:.2f} N: "
                              "the vehicle would fall off the bottom of the pipe")
        if self.inspection.min_spin_force_n >= v.max_motor_force_n:
            raise ConfigError("inspection.min_spin_force_n",
                              f"must be below fmax = {v.max_motor_force_n:g} N")
        available = len(v.motors) * v.max_motor_force_n
        if push >= available:
            raise ConfigError("inspection.contact_margin",
                              f"contact push {push:.2f} N leaves no torque: the motors give at "
                              f"most {available:.2f} N")


SHIPPED = {"paper": "paper.yaml", "tuned": "tuned.yaml", "adaptive": "adaptive.yaml"}


def shipped_text(name: str = "paper") -> str:
    return resources.files("bimppi_link.data").joinpath(SHIPPED[name]).read_text("utf-8")


def _resolve(source: str | Path | None) -> dict[str, Any]:
    """The raw mapping for a shipped name, a file path, or the default, `extends` applied."""
    shipped = {name: (lambda n=name: shipped_text(n)) for name in SHIPPED}
    return schema.load_layered(source if source is not None else "paper", shipped)


def load(source: str | Path | None = None) -> Config:
    """Load and validate a configuration (None = the shipped paper vehicle)."""
    return from_mapping(_resolve(source))


def from_mapping(data: Any) -> Config:
    return schema.build(Config, data)


def replace(cfg: Any, **changes: Any) -> Any:
    """A copy of a frozen config object with some fields changed, validated again."""
    return dataclasses.replace(cfg, **changes)
