"""Offline flights on a vehicle that is not the configured one: payload, friction, lag, delay.

The controller keeps the configured model; the world here has its own (`TruePlant`): a
payload of m_p kg mounted y_p m to the side of the centre of mass changes m, the inertia
about the pipe and the centre of mass (which moves off the vehicle's z axis by
d = atan(m_p y_p / (m r) ) ); the landing gear has Coulomb friction mu N r_pipe, with N the
normal force (the motors' push + m g cos(phi) - m r phi_dot^2), sticking while the other torques are
below it (as sitl/physics.py), and viscous friction b phi_dot. Motors lag by a first-order
time constant, the state reaches the controller `delay_steps` samples late, and d(t) is the
paper's. The same InspectionPipeline as on the vehicle makes the PWM, turned back into
forces with the same thrust curve.

`fly_perimeter` runs a full turn at a plan's trapezoidal rate profile with the fixed gains or
with the adaptive controller (identify.RlsEstimator + control.adaptive), and returns the
tracking figures over the turn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..adaptation import Adaptation, estimator_settings, nominal_parameters
from ..config import Config
from ..control import make_controller
from ..identify import EstimatorSettings, RlsEstimator
from ..pipeline import InspectionPipeline
from ..plant import GRAVITY_SIGN_COM_ABOVE_AXIS, PaperDisturbance, PipeRotation

# The SITL vehicle's pipe (sitl/config.py defaults): what "nominal friction" means here.
NOMINAL_FRICTION_COEFFICIENT = 0.1
NOMINAL_PIPE_DIAMETER_M = 0.16
LOOP_DT = 0.005
MOTOR_LAG_S = 0.03
DELAY_STEPS = 1
SETTLE_S = 3.0


@dataclass(frozen=True)
class TruePlant:
    """The world's rotation about the pipe (SI)."""

    mass_kg: float
    com_to_axis_m: float  # |CoM - pipe axis|
    com_offset_rad: float  # gravity torque = m g r sin(phi + d)
    inertia: float  # kg m^2 about the pipe axis
    gravity_m_s2: float
    friction_coefficient: float  # Coulomb, on the gear: torque = mu N pipe_radius
    pipe_radius_m: float
    viscous_nm_s_rad: float = 0.0

    @property
    def gravity_moment(self) -> float:
        return GRAVITY_SIGN_COM_ABOVE_AXIS * self.mass_kg * self.gravity_m_s2 \
            * self.com_to_axis_m

    @classmethod
    def from_config(cls, cfg: Config, payload_kg: float = 0.0, payload_offset_m: float = 0.0,
                    friction_scale: float = 1.0, inertia_scale: float = 1.0,
                    viscous_nm_s_rad: float = 0.0) -> TruePlant:
        """The configured vehicle with a point payload at `payload_offset_m` to the side of
        its centre of mass (same height), friction `friction_scale` x the SITL nominal."""
        v = cfg.vehicle
        m0, r0 = v.mass_kg, v.com_to_pipe_axis_m
        m = m0 + payload_kg
        lateral = payload_kg * payload_offset_m / m
        r = math.hypot(r0, lateral)
        inertia = (v.inertia_kg_m2[0] + m0 * r0 ** 2
                   + payload_kg * (r0 ** 2 + payload_offset_m ** 2)) * inertia_scale
        return cls(m, r, math.atan2(lateral, r0), inertia, v.gravity_m_s2,
                   NOMINAL_FRICTION_COEFFICIENT * friction_scale, NOMINAL_PIPE_DIAMETER_M / 2,
                   viscous_nm_s_rad)


def trapezoid_reference(rate: float, accel: float, distance: float, hold_s: float):
    """phi_ref(t), phi_ref_dot(t): hold 0 for hold_s, then accelerate at `accel` (rad/s^2) to
    `rate` (rad/s), cruise, and stop at `distance` (rad) (a plan's profile)."""
    t_acc = rate / accel
    d_acc = 0.5 * accel * t_acc ** 2
    t_cruise = (distance - 2 * d_acc) / rate

    def ref(t: float) -> tuple[float, float]:
        s = t - hold_s
        if s <= 0.0:
            return 0.0, 0.0
        if s < t_acc:
            return 0.5 * accel * s * s, accel * s
        s -= t_acc
        if s < t_cruise:
            return d_acc + rate * s, rate
        s -= t_cruise
        if s < t_acc:
            return d_acc + rate * t_cruise + rate * s - 0.5 * accel * s * s, rate - accel * s
        return distance, 0.0

    return ref, 2 * t_acc + t_cruise


@dataclass(frozen=True)
class FlightResult:
    t: np.ndarray  # s, 0 at the start of the turn
    error_deg: np.ndarray
    torque: np.ndarray  # N m applied
    estimates: np.ndarray | None  # (n, 5) used parameters [J, mgr, d, b, C] (adaptive only)
    trusted: np.ndarray | None  # (n, 5) bool

    def metrics(self) -> dict:
        turn = self.t >= 0.0
        e = self.error_deg[turn]
        return {"max_abs_error_deg": float(np.max(np.abs(e))),
                "rms_error_deg": float(np.sqrt(np.mean(e ** 2))),
                "max_abs_torque_nm": float(np.max(np.abs(self.torque[turn])))}


def fly_perimeter(cfg: Config, world: TruePlant, adaptive: bool, *, seed: int = 0,
                  rate_deg_s: float = 6.0, motor_lag_s: float = MOTOR_LAG_S,
                  delay_steps: int = DELAY_STEPS, dt: float = LOOP_DT,
                  settle_s: float = SETTLE_S,
                  settings: EstimatorSettings | None = None,
                  estimator: RlsEstimator | None = None) -> FlightResult:
    """One full turn from the top at `rate_deg_s` with the configured controller (fixed) or
    its adaptive counterpart, in `world`. An `estimator` that has already flown (a warm
    start: the companion keeps it between plans on the same pipe) is used and updated."""
    adaptation = None
    if adaptive:
        adaptation = Adaptation(cfg, settings, estimator)
        controller = adaptation.controller
    else:
        controller = make_controller(cfg.controller, PipeRotation.from_vehicle(cfg.vehicle))
    pipeline = InspectionPipeline(cfg, controller)
    push = pipeline.contact_push
    curve = pipeline.curve
    roll_row = tuple(float(v) for v in pipeline.allocation.matrix[1])
    outputs = pipeline.allocation.output_of_motor
    ref, turn_s = trapezoid_reference(math.radians(rate_deg_s),
                                      math.radians(cfg.inspection.plan_accel_deg_s2),
                                      2 * math.pi, settle_s)
    n = round((settle_s + turn_s + 2.0) / dt)
    dist = PaperDisturbance(seed=seed).draw(n)
    forces = [-push * float(pipeline.allocation.inverse[m, 0]) for m in range(4)]
    alpha = 1.0 if motor_lag_s <= 0 else 1.0 - math.exp(-dt / motor_lag_s)
    phi = phi_dot = 0.0
    history = [(phi, phi_dot)] * (delay_steps + 1)
    t_log, e_log, tau_log = np.empty(n), np.empty(n), np.empty(n)
    est_log = np.empty((n, 5)) if adaptive else None
    tr_log = np.zeros((n, 5), dtype=bool) if adaptive else None
    for k in range(n):
        tk = k * dt
        r, r_dot = ref(tk)
        seen_phi, seen_rate = history[0]
        out = pipeline.step(seen_phi, seen_rate, r, r_dot, dt, push)
        if adaptation is not None:
            adaptation.update(seen_phi, seen_rate, out, dt)
            u = adaptation.estimate.used
            est_log[k] = (u.inertia, u.gravity_moment, u.com_offset_rad,  # type: ignore[index]
                          u.viscous_nm_s_rad, u.friction_arm_m)
            tr_log[k] = adaptation.estimate.trusted  # type: ignore[index]
        for m in range(4):
            forces[m] += alpha * (curve.force_for_pwm(out.pwm[outputs[m]]) - forces[m])
        torque = sum(f * y for f, y in zip(forces, roll_row, strict=True))
        t_log[k], e_log[k], tau_log[k] = tk - settle_s, math.degrees(phi - r), torque
        # The pipe presses back with what the motors push (as sitl/physics.py), not with
        # the push asked for: the one-sided mix adds up to half of it again.
        pressed = -(forces[0] + forces[1] + forces[2] + forces[3])
        phi, phi_dot = _step_world(world, phi, phi_dot, torque, float(dist[k]), pressed, dt)
        history.append((phi, phi_dot))
        history.pop(0)
    return FlightResult(t_log, e_log, tau_log, est_log, tr_log)


def _step_world(w: TruePlant, phi: float, phi_dot: float, torque: float, d: float,
                push: float, dt: float) -> tuple[float, float]:
    """One step of the world (as sitl/physics.py's pipe step: RK4, then Coulomb as a
    velocity clamp; static friction holds while the other torques are below its limit)."""
    j, gm, off, b = w.inertia, w.gravity_moment, w.com_offset_rad, w.viscous_nm_s_rad
    normal = push + w.mass_kg * w.gravity_m_s2 * math.cos(phi + off) \
        - w.mass_kg * w.com_to_axis_m * phi_dot ** 2
    friction_max = w.friction_coefficient * max(normal, 0.0) * w.pipe_radius_m
    if phi_dot == 0.0 and abs(torque + gm * math.sin(phi + off) + j * d) <= friction_max:
        return phi, 0.0

    def acc(p: float, v: float) -> float:
        return (torque + gm * math.sin(p + off) - b * v) / j + d

    k1p, k1v = phi_dot, acc(phi, phi_dot)
    k2p, k2v = phi_dot + 0.5 * dt * k1v, acc(phi + 0.5 * dt * k1p, phi_dot + 0.5 * dt * k1v)
    k3p, k3v = phi_dot + 0.5 * dt * k2v, acc(phi + 0.5 * dt * k2p, phi_dot + 0.5 * dt * k2v)
    k4p, k4v = phi_dot + dt * k3v, acc(phi + dt * k3p, phi_dot + dt * k3v)
    phi += dt / 6.0 * (k1p + 2 * k2p + 2 * k3p + k4p)
    phi_dot += dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
    dv = friction_max / j * dt
    phi_dot = phi_dot - dv if phi_dot > dv else phi_dot + dv if phi_dot < -dv else 0.0
    return phi, phi_dot


def compare(cfg: Config, seeds: tuple[int, ...] = (0, 1, 2, 3, 4)) -> dict:
    """Fixed vs adaptive on the nominal and the perturbed world (perturbed_world), over
    disturbance seeds: {world: {controller: {metric: [one value per seed]}}}.

    "adaptive (cold)" starts each flight with a fresh estimator (the first plan on a new
    pipe); "adaptive (warm)" first flies one perimeter with another seed (1000 + seed) and
    keeps the estimator (the companion keeps it between plans on the same pipe).
    """
    worlds = {"nominal": TruePlant.from_config(cfg), "perturbed": perturbed_world(cfg)}
    out: dict = {}
    for wname, world in worlds.items():
        rows: dict[str, list[dict]] = {"fixed": [], "adaptive (cold)": [],
                                       "adaptive (warm)": []}
        for seed in seeds:
            rows["fixed"].append(fly_perimeter(cfg, world, False, seed=seed).metrics())
            rows["adaptive (cold)"].append(fly_perimeter(cfg, world, True, seed=seed).metrics())
            est = RlsEstimator(nominal_parameters(cfg), cfg.vehicle.weight_n,
                               estimator_settings(cfg))
            fly_perimeter(cfg, world, True, seed=1000 + seed, estimator=est)
            rows["adaptive (warm)"].append(
                fly_perimeter(cfg, world, True, seed=seed, estimator=est).metrics())
        out[wname] = {k: {m: [r[m] for r in v] for m in v[0]} for k, v in rows.items()}
    return out


def perturbed_world(cfg: Config) -> TruePlant:
    """Issue 14's perturbed vehicle: 0.3 kg, 3 cm off centre, friction x 2."""
    return TruePlant.from_config(cfg, payload_kg=0.3, payload_offset_m=0.03,
                                 friction_scale=2.0)


def plot_adaptive(cfg: Config, path: str, seed: int = 0) -> str:
    """Seed 0: e(t) of fixed, adaptive cold and warm on both worlds, and the m g r used."""
    from .plots import require_matplotlib

    plt = require_matplotlib()
    fig, axes = plt.subplots(2, 2, figsize=(11.0, 6.5), sharex=True)
    for col, (wname, world) in enumerate((("nominal", TruePlant.from_config(cfg)),
                                          ("perturbed", perturbed_world(cfg)))):
        est = RlsEstimator(nominal_parameters(cfg), cfg.vehicle.weight_n,
                           estimator_settings(cfg))
        fly_perimeter(cfg, world, True, seed=1000 + seed, estimator=est)
        runs = {"fixed": fly_perimeter(cfg, world, False, seed=seed),
                "adaptive (cold)": fly_perimeter(cfg, world, True, seed=seed),
                "adaptive (warm)": fly_perimeter(cfg, world, True, seed=seed, estimator=est)}
        for (name, r), color in zip(runs.items(), ("tab:blue", "tab:orange", "tab:green"),
                                    strict=True):
            axes[0][col].plot(r.t, r.error_deg, lw=0.8, color=color, label=name)
            if r.estimates is not None:
                axes[1][col].plot(r.t, r.estimates[:, 1], lw=0.8, color=color,
                                  label=f"{name}: used m g r")
        axes[1][col].axhline(world.gravity_moment, color="k", ls=":", label="true m g r")
        axes[0][col].set_title(wname)
        axes[0][col].set_ylabel("e (deg)")
        axes[1][col].set_ylabel("m g r (N m)")
        axes[1][col].set_xlabel("t (s), 0 = start of the turn")
        axes[0][col].legend(fontsize=7)
        axes[1][col].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
