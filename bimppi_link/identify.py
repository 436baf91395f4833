"""On-line identification of the rotation about the pipe: recursive least squares.

The model, in torque units, roll phi (rad, 0 on top, unwrapped), rate phi_dot (rad/s), the
roll torque tau the mixer kept (N m), eq. 23 with friction and an off-centre payload:

    tau = J phi_dd - Gs sin(phi) - Gc cos(phi) + b phi_dot + C sgn(phi_dot) - J d(t)

    J        inertia about the pipe axis (kg m^2); a torque shortfall of the motors (torque
             effectiveness eta < 1) shows as a larger J and a smaller G, which is what the
             controller has to know anyway
    Gs, Gc   the gravity torque coefficient m g r as Gs = m g r cos(d), Gc = m g r sin(d) (N m):
             d is the angle by which an off-centre payload moves the centre of mass
    b        viscous friction (N m s/rad)
    C        Coulomb friction, C = k N with k = mu r_pipe the friction arm (m) and N the
             normal force on the gear, N = push + W cos(phi) (W = m g, configured; the
             centripetal term is negligible at plan rates). Modelled with N, not as a
             constant: on a turn the cos(phi) part of a constant-C model would alias into
             Gc and move the centre of mass the controller believes in by degrees. While
             the vehicle turns one way k also takes the steady part of J d(t), which is
             what a compensation along the reference needs.

Torque units, not per-J ones, on purpose: on a slow plan the motion is quasi-static
(phi_dd ~ 0) and J is barely excited; here that only leaves J uncertain (and untrusted),
whereas dividing by J would spread its error over every other parameter.

phi_dd is never differentiated from noisy samples: both sides are passed through the same
first-order low-pass H(s) = 1 / (tf s + 1); H phi_dd is computed from the filter's own
state. The commanded torque goes through a model of the motor lag first (the plant feels it
late). RLS with exponential forgetting on the filtered regression, with four guards:

- a bad sample (non-finite, saturated torque, dt out of range) is skipped and counted;
- the covariance trace is bounded (no wind-up while nothing excites the loop), and the
  estimate is projected into configured bounds;
- each parameter is trusted only when its standard deviation (from the covariance and the
  residual variance) is small relative to its size and enough samples have been used.
  Untrusted parameters fall back to the configured (nominal) value;
- the gravity terms also need the data themselves to tell them from the Coulomb friction:
  the covariance leans on the prior, and where the samples cannot separate Gc cos(phi) from
  k (P + W cos phi) (a short arc: cos(phi) nearly constant) the prior's k decides Gc, and
  the centre of mass comes out degrees off while its standard deviation looks small. So
  the forgetting-weighted Gram matrix of the regressors of Gs, Gc and k is kept beside the
  covariance (no prior in it), and Gs, Gc are trusted only while the smallest eigenvalue
  of its correlation form (the Gram matrix scaled to a unit diagonal: 1 for orthogonal
  columns, 0 for collinear ones, whatever the units or the number of samples) is at least
  `min_gravity_excitation`. At 6 deg/s with a 10 s memory it passes 1e-3 after about 74
  deg of turn from the top, 53 deg from the side and 31 deg from the bottom (there the
  normal force varies most), and a turn back over an arc separates the friction (its sign
  changes) from the gravity.

Pure: no I/O, no clock; one instance per loop; `update` costs a 5x5 rank-one update.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

PARAMETERS = ("J", "Gs", "Gc", "b", "k")
# The regressors that alias over a short arc: Gs sin, Gc cos and k (P + W cos) (indices).
ALIASING = np.array([1, 2, 4])


@dataclass(frozen=True)
class PlantParameters:
    """The physical parameters the controller uses (SI; see the module docstring)."""

    inertia: float  # J, kg m^2
    gravity_moment: float  # m g r, N m
    com_offset_rad: float  # d: gravity torque = m g r sin(phi + d)
    viscous_nm_s_rad: float  # b, N m s/rad
    friction_arm_m: float  # k = mu r_pipe: Coulomb torque = k N, m

    def coulomb_nm(self, normal_n: float) -> float:
        """N m: the Coulomb friction torque at a normal force of `normal_n` N."""
        return self.friction_arm_m * max(normal_n, 0.0)

    def as_theta(self) -> np.ndarray:
        """[J, Gs, Gc, b, C] (PARAMETERS order)."""
        g, d = self.gravity_moment, self.com_offset_rad
        return np.array([self.inertia, g * math.cos(d), g * math.sin(d),
                         self.viscous_nm_s_rad, self.friction_arm_m])

    @classmethod
    def from_theta(cls, theta: np.ndarray) -> PlantParameters:
        j, gs, gc, b, c = (float(x) for x in theta)
        return cls(j, math.hypot(gs, gc), math.atan2(gc, gs), b, c)


@dataclass(frozen=True)
class EstimatorSettings:
    forgetting: float = 0.998  # lambda per sample: memory ~ dt / (1 - lambda) (2.5 s at 200 Hz)
    filter_s: float = 0.05  # tf of H(s), s
    motor_lag_s: float = 0.03  # s, model of the thrust lag applied to the torque
    initial_relative_std: float = 0.5  # prior: std of each parameter / its nominal value
    # Bound on trace(P), normalised parameters (1 = a 100 % std in one direction): while a
    # direction is not excited forgetting inflates P there, and the next sample that does
    # excite it would throw the estimate by that much (wind-up).
    max_trace: float = 1.0
    relative_bounds: tuple[float, float] = (0.25, 4.0)  # J, |G| within these x nominal
    max_viscous_nm_s_rad: float = 2.0  # b
    max_friction_arm_m: float = 0.05  # |k| (mu 0.6 on a 16 cm pipe)
    # J is off by default: phi_dd (filtered) is a regressor and carries the disturbance
    # d(t), which is also the equation error, so its estimate is biased low (errors in
    # variables) unless the plan excites it far above d(t). Off, J is the configured value.
    estimate_inertia: bool = False
    trust_relative_std: float = 0.15  # a parameter is trusted below this std / scale
    min_samples: int = 200  # samples used before anything is trusted
    max_dt_s: float = 0.1  # a gap longer than this restarts the filters
    # Samples beyond these are not this vehicle on a pipe (a glitch): skipped.
    max_rate_rad_s: float = 20.0
    max_torque_nm: float = 50.0
    max_push_n: float = 500.0
    # Below this rate (rad/s) the gear may be stuck: static friction takes any value up to
    # k N, which the model cannot describe, so such samples only run the filters.
    min_rate_rad_s: float = math.radians(1.0)
    # For this long (s) after a stick the filters still carry it: not used either.
    settle_after_stick_s: float = 0.25
    # Excitation of the gravity terms (module docstring): the least eigenvalue of the
    # correlation form of the Gram matrix of the Gs, Gc and k regressors below which the
    # gravity is not trusted (0: no such check). Over a short arc cos(phi) is nearly
    # constant and Gc cos(phi) cannot be told from the Coulomb term k (P + W cos phi).
    min_gravity_excitation: float = 0.0


@dataclass(frozen=True)
class EstimatorState:
    """What an RlsEstimator has learned, in its normalised units (meaningful only for an
    estimator with the same nominal parameters and settings): kept across entries into I
    and, in the resume file, across restarts of the companion (learned.py)."""

    theta: tuple[float, ...]  # the estimate, PARAMETERS order
    covariance: tuple[tuple[float, ...], ...]  # P, 5 x 5
    residual_var: float
    gram: tuple[tuple[float, ...], ...]  # the ALIASING regressors' Gram matrix, 3 x 3
    samples: int
    friction_seed: float | None  # m, a friction arm measured at a breakaway

    def check(self) -> None:
        """ValueError naming the first field that no estimator could have produced."""
        n, m = len(PARAMETERS), len(ALIASING)
        for name, value, shape in (("theta", self.theta, (n,)),
                                   ("covariance", self.covariance, (n, n)),
                                   ("gram", self.gram, (m, m))):
            try:
                a = np.array(value, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"{name}: must be numbers, got {value!r}") from None
            if a.shape != shape:
                raise ValueError(f"{name}: must be {' x '.join(map(str, shape))}, "
                                 f"got shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name}: must be finite, got {value!r}")
            if a.ndim == 2 and (not np.allclose(a, a.T, rtol=1e-9, atol=1e-12)
                                or np.linalg.eigvalsh(0.5 * (a + a.T))[0] < -1e-9):
                raise ValueError(f"{name}: must be symmetric positive semi-definite")
        if not (math.isfinite(self.residual_var) and self.residual_var > 0.0):
            raise ValueError(f"residual_var: must be finite and > 0, got {self.residual_var!r}")
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) \
                or self.samples < 0:
            raise ValueError(f"samples: must be an integer >= 0, got {self.samples!r}")
        seed = self.friction_seed
        if seed is not None and not (math.isfinite(seed) and seed >= 0.0):
            raise ValueError(f"friction_seed: must be null or a finite arm >= 0 m, got {seed!r}")


class Estimate(NamedTuple):
    """What the estimator believes now; `used` = the parameters to fly with."""

    theta: tuple[float, float, float, float, float]  # raw estimate, PARAMETERS order
    std: tuple[float, float, float, float, float]  # its standard deviation
    trusted: tuple[bool, bool, bool, bool, bool]
    used: PlantParameters  # trusted parameters, nominal ones for the others
    samples: int  # samples used
    rejected: int  # samples skipped (non-finite, saturated, bad dt)
    excitation: float  # least eigenvalue of the aliasing regressors' correlation, [0, 1]


class RlsEstimator:
    """RLS with forgetting on the filtered pipe-rotation regression (module docstring).

    `nominal` gives the prior and the fallback; parameters are normalised by their nominal
    scale internally so that one covariance bound fits all of them.
    """

    def __init__(self, nominal: PlantParameters, weight_n: float,
                 settings: EstimatorSettings | None = None) -> None:
        """`nominal`: the configured parameters (prior and fallback); `weight_n`: m g of the
        configured vehicle, N (for the normal force of the friction model)."""
        self.settings = settings or EstimatorSettings()
        self.nominal = nominal
        self.weight_n = weight_n
        th0 = nominal.as_theta()
        g0 = math.hypot(th0[1], th0[2])
        # Scale of each parameter: friction has no natural size, so use the gravity's.
        self._scale = np.array([th0[0], g0, g0, max(abs(th0[3]), 0.05 * g0),
                                max(abs(th0[4]), 0.005)])
        self._theta0 = th0 / self._scale
        self.reset()

    def reset(self) -> None:
        s = self.settings
        self.theta = self._theta0.copy()  # normalised
        self.p = np.eye(5) * s.initial_relative_std ** 2 * np.maximum(
            np.abs(self._theta0), 1.0) ** 2
        if not s.estimate_inertia:
            self.p[0, 0] = 0.0  # a zero row and column: RLS never moves J
        self.samples = 0
        self.rejected = 0
        self._residual_var = 1.0  # of the normalised regression, forgetting-weighted
        self._torque_lagged: float | None = None
        self._filt: np.ndarray | None = None  # filtered [phi_dot, tau, sin, cos, phi_dot, sgn N]
        self._moving_s = 0.0  # s since the rate last was below min_rate
        # Forgetting-weighted Gram matrix of the ALIASING regressors (the data, no prior).
        self.gram = np.zeros((len(ALIASING), len(ALIASING)))
        self.friction_seed: float | None = None  # k measured at a breakaway (m)

    def seed_friction(self, arm_m: float) -> None:
        """A friction arm k (m) measured directly (breakaway.py): the estimate starts from it
        and flies it until the regression's own k is trusted. Clipped to the bounds."""
        if not math.isfinite(arm_m):
            return
        arm = min(max(arm_m, 0.0), self.settings.max_friction_arm_m)
        self.friction_seed = arm
        self.theta[4] = arm / self._scale[4]

    def state(self) -> EstimatorState:
        """What it has learned (restore() takes it back)."""
        return EstimatorState(tuple(float(v) for v in self.theta),
                              tuple(tuple(float(v) for v in row) for row in self.p),
                              float(self._residual_var),
                              tuple(tuple(float(v) for v in row) for row in self.gram),
                              self.samples, self.friction_seed)

    def restore(self, state: EstimatorState) -> None:
        """Continue from `state` (state() of an estimator built alike): ValueError if it is
        not one (state.check), and nothing changes then. The filters start again."""
        state.check()
        self.reset()
        self.theta = np.array(state.theta, dtype=float)
        self.p = np.array(state.covariance, dtype=float)
        if not self.settings.estimate_inertia:
            self.p[0, :] = self.p[:, 0] = 0.0
        trace = float(np.trace(self.p))
        if trace > self.settings.max_trace:
            self.p *= self.settings.max_trace / trace
        self._residual_var = state.residual_var
        self.gram = np.array(state.gram, dtype=float)
        self.samples = state.samples
        self.friction_seed = None if state.friction_seed is None \
            else min(state.friction_seed, self.settings.max_friction_arm_m)
        self._project()  # within this estimator's bounds, whatever the file said

    def restart_filters(self) -> None:
        """Keep the estimate, drop the filter and motor-model states: the torques the
        filters hold were not applied as commanded (a HOLD, a restart, an entry)."""
        self._torque_lagged = None
        self._filt = None
        self._moving_s = 0.0

    def update(self, phi: float, phi_dot: float, torque: float, push: float, dt: float,
               saturated: bool = False) -> bool:
        """One sample: roll phi (rad, unwrapped), rate phi_dot (rad/s), the roll torque tau
        (N m) the mixer kept at this sample and the push toward the pipe it applied (N),
        dt (s) since the last call; `saturated`: the mixer clipped the torque (skipped: the
        loop was not in its linear range). Returns True if the sample was used."""
        s = self.settings
        if not (math.isfinite(phi) and math.isfinite(phi_dot) and math.isfinite(torque)
                and math.isfinite(push) and math.isfinite(dt)) or dt <= 0.0 or saturated \
                or abs(phi) > 1e4 or abs(phi_dot) > s.max_rate_rad_s \
                or abs(torque) > s.max_torque_nm or not 0.0 <= push <= s.max_push_n:
            self.rejected += 1
            return False
        if dt > s.max_dt_s:
            self._filt = None  # too long a gap: the filter states mean nothing now
            self._moving_s = 0.0
        # The torque as the plant feels it (first-order motor model), then the filters.
        lag = s.motor_lag_s
        if self._torque_lagged is None:
            self._torque_lagged = torque
        else:
            self._torque_lagged += (1.0 if lag <= 0.0 else 1.0 - math.exp(-dt / lag)) \
                * (torque - self._torque_lagged)
        sgn = math.tanh(phi_dot / 0.01)  # smooth sign: friction is undefined at rest
        normal = max(push + self.weight_n * math.cos(phi), 0.0)
        raw = np.array([phi_dot, self._torque_lagged, -math.sin(phi), -math.cos(phi),
                        phi_dot, sgn * normal])
        if self._filt is None:
            self._filt = raw.copy()
            return False
        alpha = dt / (s.filter_s + dt)
        prev_rate = self._filt[0]
        self._filt += alpha * (raw - self._filt)
        acc = (self._filt[0] - prev_rate) / dt  # H applied to phi_dd
        self._moving_s = self._moving_s + dt if abs(phi_dot) >= s.min_rate_rad_s else 0.0
        if self._moving_s < s.settle_after_stick_s:
            return False  # no information the model can use (static friction)
        y = float(self._filt[1])  # H applied to tau
        x = np.array([acc, *self._filt[2:]]) * self._scale  # for the normalised parameters
        return self._rls(x, y)

    @property
    def excitation(self) -> float:
        """The least eigenvalue of the Gram matrix of the Gs, Gc, k regressors scaled to a
        unit diagonal: 0 (collinear, or a column never excited) to 1 (orthogonal)."""
        return gram_excitation(self.gram)

    def _rls(self, x: np.ndarray, y: float) -> bool:
        s = self.settings
        lam = s.forgetting
        px = self.p @ x
        denom = lam + float(x @ px)
        err = y - float(x @ self.theta)
        if not (math.isfinite(denom) and math.isfinite(err)) or denom <= 0.0:
            self.rejected += 1
            return False
        gain = px / denom
        self.theta = self.theta + gain * err
        xa = x[ALIASING]
        self.gram = lam * self.gram + np.outer(xa, xa)  # the same memory as the estimate
        p = (self.p - np.outer(gain, px)) / lam
        p = 0.5 * (p + p.T)
        trace = float(np.trace(p))
        if not math.isfinite(trace) or trace > s.max_trace:
            # No excitation: forgetting inflates P; hold it at the bound, not beyond.
            p *= s.max_trace / trace if math.isfinite(trace) else 0.0
            if not math.isfinite(trace):
                p = np.eye(5)
        self.p = p
        self._residual_var = lam * self._residual_var + (1.0 - lam) * err * err / denom
        self._project()
        self.samples += 1
        return True

    def _project(self) -> None:
        """Keep the estimate physical: J and |G| within bounds, friction in [0, bound]."""
        s = self.settings
        lo, hi = s.relative_bounds
        th = self.theta
        t0 = self._theta0
        th[0] = min(max(th[0], lo * t0[0]), hi * t0[0])
        g0 = math.hypot(t0[1], t0[2])
        g = math.hypot(th[1], th[2])
        if g < lo * g0 or g > hi * g0 or not math.isfinite(g):
            k = (min(max(g, lo * g0), hi * g0) / g) if g > 0.0 and math.isfinite(g) else 0.0
            th[1], th[2] = (th[1] * k, th[2] * k) if k > 0.0 else (t0[1], t0[2])
        th[3] = min(max(th[3], 0.0), s.max_viscous_nm_s_rad / self._scale[3])
        th[4] = min(max(th[4], 0.0),
                    s.max_friction_arm_m / self._scale[4])

    def estimate(self) -> Estimate:
        s = self.settings
        theta = self.theta * self._scale
        std = np.sqrt(np.maximum(np.diag(self.p), 0.0) * self._residual_var) * self._scale
        enough = self.samples >= s.min_samples
        g_scale = self._scale[1]
        scales = (self._scale[0], g_scale, g_scale, self._scale[3], self._scale[4])
        trusted = tuple(bool(enough and math.isfinite(sd) and sd <= s.trust_relative_std * sc)
                        for sd, sc in zip(std, scales, strict=True))
        if not s.estimate_inertia:
            trusted = (False, *trusted[1:])
        excitation = self.excitation
        if excitation < s.min_gravity_excitation:
            trusted = (trusted[0], False, False, *trusted[3:])
        th0 = self.nominal.as_theta()
        # gs and gc only make sense together (magnitude and offset of one torque).
        both_g = trusted[1] and trusted[2]
        pick = (trusted[0], both_g, both_g, trusted[3], trusted[4])
        if not trusted[4] and self.friction_seed is not None:
            th0 = th0.copy()
            th0[4] = self.friction_seed  # measured, better than the configured one
        used = np.where(pick, theta, th0)
        return Estimate(tuple(float(v) for v in theta),  # type: ignore[arg-type]
                        tuple(float(v) for v in std),  # type: ignore[arg-type]
                        trusted,  # type: ignore[arg-type]
                        PlantParameters.from_theta(used), self.samples, self.rejected,
                        excitation)


def gram_excitation(gram: np.ndarray) -> float:
    """The least eigenvalue of `gram` scaled to a unit diagonal, D^-1/2 G D^-1/2 (D its
    diagonal): 1 for orthogonal regressors, 0 for collinear ones or an empty column. Scale
    free: neither the regressors' units nor the number of samples change it."""
    d = np.diag(gram)
    if not np.all(np.isfinite(gram)) or np.any(d <= 0.0):
        return 0.0
    inv = 1.0 / np.sqrt(d)
    corr = gram * np.outer(inv, inv)
    if not np.all(np.isfinite(corr)):  # a column excited at the edge of float range
        return 0.0
    return float(min(max(np.linalg.eigvalsh(0.5 * (corr + corr.T))[0], 0.0), 1.0))
