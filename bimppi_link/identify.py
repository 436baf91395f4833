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
from collections.abc import Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import NamedTuple

import numpy as np

PARAMETERS = ("J", "Gs", "Gc", "b", "k")
N_PARAMETERS = len(PARAMETERS)
# The regressors that alias over a short arc: Gs sin, Gc cos and k (P + W cos) (indices).
ALIASING = (1, 2, 4)
_aliasing_regressors = itemgetter(*ALIASING)  # of a regressor vector, in that order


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
    scale internally so that one covariance bound fits all of them. The per-sample work
    (`update`, `estimate`) is written out in floats: numpy's per-call cost on 5 x 5
    matrices was most of it (bench_control.py; docs/performance.md, "The adaptive
    configuration's estimator"). `theta`, `p` and `gram` are numpy copies for readers.
    """

    def __init__(self, nominal: PlantParameters, weight_n: float,
                 settings: EstimatorSettings | None = None) -> None:
        """`nominal`: the configured parameters (prior and fallback); `weight_n`: m g of the
        configured vehicle, N (for the normal force of the friction model)."""
        self.settings = settings or EstimatorSettings()
        self.nominal = nominal
        self.weight_n = weight_n
        th0 = [float(v) for v in nominal.as_theta()]
        self._nominal_theta = tuple(th0)
        g0 = math.hypot(th0[1], th0[2])
        # Scale of each parameter: friction has no natural size, so use the gravity's.
        self._scale = (th0[0], g0, g0, max(abs(th0[3]), 0.05 * g0), max(abs(th0[4]), 0.005))
        self._theta0 = tuple(v / s for v, s in zip(th0, self._scale, strict=True))
        self._g0 = math.hypot(self._theta0[1], self._theta0[2])  # |G| nominal, normalised
        self.reset()

    def reset(self) -> None:
        s = self.settings
        self._th = list(self._theta0)  # normalised
        self._p = [[0.0] * N_PARAMETERS for _ in range(N_PARAMETERS)]
        for i, t0 in enumerate(self._theta0):
            self._p[i][i] = s.initial_relative_std ** 2 * max(abs(t0), 1.0) ** 2
        if not s.estimate_inertia:
            self._p[0][0] = 0.0  # a zero row and column: RLS never moves J
        self.samples = 0
        self.rejected = 0
        self._residual_var = 1.0  # of the normalised regression, forgetting-weighted
        self._torque_lagged: float | None = None
        self._filt: list[float] | None = None  # filtered [phi_dot, tau, sin, cos, phi_dot, sgn N]
        self._moving_s = 0.0  # s since the rate last was below min_rate
        # Forgetting-weighted Gram matrix of the ALIASING regressors (the data, no prior).
        self._gram = [[0.0] * len(ALIASING) for _ in ALIASING]
        self.friction_seed: float | None = None  # k measured at a breakaway (m)

    @property
    def theta(self) -> np.ndarray:
        """The estimate, normalised by the nominal scale (a copy)."""
        return np.array(self._th)

    @property
    def p(self) -> np.ndarray:
        """The covariance of the normalised estimate, 5 x 5 (a copy)."""
        return np.array(self._p)

    @property
    def gram(self) -> np.ndarray:
        """The forgetting-weighted Gram matrix of the ALIASING regressors, 3 x 3 (a copy)."""
        return np.array(self._gram)

    def seed_friction(self, arm_m: float) -> None:
        """A friction arm k (m) measured directly (breakaway.py): the estimate starts from it
        and flies it until the regression's own k is trusted. Clipped to the bounds."""
        if not math.isfinite(arm_m):
            return
        arm = min(max(arm_m, 0.0), self.settings.max_friction_arm_m)
        self.friction_seed = arm
        self._th[4] = arm / self._scale[4]

    def state(self) -> EstimatorState:
        """What it has learned (restore() takes it back)."""
        return EstimatorState(tuple(self._th), tuple(tuple(row) for row in self._p),
                              float(self._residual_var), tuple(tuple(row) for row in self._gram),
                              self.samples, self.friction_seed)

    def restore(self, state: EstimatorState) -> None:
        """Continue from `state` (state() of an estimator built alike): ValueError if it is
        not one (state.check), and nothing changes then. The filters start again."""
        state.check()
        self.reset()
        self._th = [float(v) for v in state.theta]
        self._p = [[float(v) for v in row] for row in state.covariance]
        if not self.settings.estimate_inertia:
            for i in range(N_PARAMETERS):
                self._p[0][i] = self._p[i][0] = 0.0
        trace = sum(self._p[i][i] for i in range(N_PARAMETERS))
        if trace > self.settings.max_trace:
            k = self.settings.max_trace / trace
            self._p = [[v * k for v in row] for row in self._p]
        self._residual_var = state.residual_var
        self._gram = [[float(v) for v in row] for row in state.gram]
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
        raw = (phi_dot, self._torque_lagged, -math.sin(phi), -math.cos(phi), phi_dot,
               sgn * normal)
        f = self._filt
        if f is None:
            self._filt = list(raw)
            return False
        alpha = dt / (s.filter_s + dt)
        prev_rate = f[0]
        for i in range(6):
            f[i] += alpha * (raw[i] - f[i])
        acc = (f[0] - prev_rate) / dt  # H applied to phi_dd
        self._moving_s = self._moving_s + dt if abs(phi_dot) >= s.min_rate_rad_s else 0.0
        if self._moving_s < s.settle_after_stick_s:
            return False  # no information the model can use (static friction)
        sc = self._scale  # regressors for the normalised parameters; H applied to tau:
        return self._rls((acc * sc[0], f[2] * sc[1], f[3] * sc[2], f[4] * sc[3],
                          f[5] * sc[4]), f[1])

    @property
    def excitation(self) -> float:
        """The least eigenvalue of the Gram matrix of the Gs, Gc, k regressors scaled to a
        unit diagonal: 0 (collinear, or a column never excited) to 1 (orthogonal)."""
        return gram_excitation(self._gram)

    def _rls(self, x: tuple[float, float, float, float, float], y: float) -> bool:
        s = self.settings
        lam = s.forgetting
        p, th = self._p, self._th
        x0, x1, x2, x3, x4 = x
        px = [r[0] * x0 + r[1] * x1 + r[2] * x2 + r[3] * x3 + r[4] * x4 for r in p]
        denom = lam + (x0 * px[0] + x1 * px[1] + x2 * px[2] + x3 * px[3] + x4 * px[4])
        err = y - (x0 * th[0] + x1 * th[1] + x2 * th[2] + x3 * th[3] + x4 * th[4])
        if not (math.isfinite(denom) and math.isfinite(err)) or denom <= 0.0:
            self.rejected += 1
            return False
        gain = [v / denom for v in px]
        for i in range(N_PARAMETERS):
            th[i] += gain[i] * err
        xa = _aliasing_regressors(x)  # the same memory as the estimate
        self._gram = [[lam * g + a * b for g, b in zip(row, xa, strict=True)]
                      for row, a in zip(self._gram, xa, strict=True)]
        # P' = (P - g px^T) / lam, kept exactly symmetric (rounding would drift it).
        q = [[(pij - gi * pxj) / lam for pij, pxj in zip(row, px, strict=True)]
             for row, gi in zip(p, gain, strict=True)]
        new = [[0.5 * (q[i][j] + q[j][i]) for j in range(N_PARAMETERS)]
               for i in range(N_PARAMETERS)]
        trace = sum(new[i][i] for i in range(N_PARAMETERS))
        if not math.isfinite(trace):
            new = [[float(i == j) for j in range(N_PARAMETERS)] for i in range(N_PARAMETERS)]
            if not s.estimate_inertia:
                new[0][0] = 0.0  # J stays the configured one, whatever happened
        elif trace > s.max_trace:
            # No excitation: forgetting inflates P; hold it at the bound, not beyond.
            k = s.max_trace / trace
            new = [[v * k for v in row] for row in new]
        self._p = new
        self._residual_var = lam * self._residual_var + (1.0 - lam) * err * err / denom
        self._project()
        self.samples += 1
        return True

    def _project(self) -> None:
        """Keep the estimate physical: J and |G| within bounds, friction in [0, bound]."""
        s = self.settings
        lo, hi = s.relative_bounds
        th = self._th
        t0 = self._theta0
        th[0] = min(max(th[0], lo * t0[0]), hi * t0[0])
        g0 = self._g0
        g = math.hypot(th[1], th[2])
        if g < lo * g0 or g > hi * g0 or not math.isfinite(g):
            k = (min(max(g, lo * g0), hi * g0) / g) if g > 0.0 and math.isfinite(g) else 0.0
            th[1], th[2] = (th[1] * k, th[2] * k) if k > 0.0 else (t0[1], t0[2])
        th[3] = min(max(th[3], 0.0), s.max_viscous_nm_s_rad / self._scale[3])
        th[4] = min(max(th[4], 0.0),
                    s.max_friction_arm_m / self._scale[4])

    def estimate(self) -> Estimate:
        s = self.settings
        sc = self._scale
        theta = tuple(t * k for t, k in zip(self._th, sc, strict=True))
        rv = self._residual_var
        std = tuple(math.sqrt(max(self._p[i][i], 0.0) * rv) * sc[i]
                    for i in range(N_PARAMETERS))
        enough = self.samples >= s.min_samples
        trusted = [enough and math.isfinite(sd) and sd <= s.trust_relative_std * k
                   for sd, k in zip(std, sc, strict=True)]
        if not s.estimate_inertia:
            trusted[0] = False
        excitation = self.excitation
        if excitation < s.min_gravity_excitation:
            trusted[1] = trusted[2] = False
        # gs and gc only make sense together (magnitude and offset of one torque).
        both_g = trusted[1] and trusted[2]
        pick = (trusted[0], both_g, both_g, trusted[3], trusted[4])
        th0 = self._nominal_theta
        if not trusted[4] and self.friction_seed is not None:
            th0 = (*th0[:4], self.friction_seed)  # measured, better than the configured one
        used = [t if ok else t0 for t, t0, ok in zip(theta, th0, pick, strict=True)]
        return Estimate(theta, std, tuple(trusted),  # type: ignore[arg-type]
                        PlantParameters.from_theta(used), self.samples, self.rejected,
                        excitation)


def gram_excitation(gram: np.ndarray | Sequence[Sequence[float]]) -> float:
    """The least eigenvalue of the 3 x 3 `gram` scaled to a unit diagonal, D^-1/2 G D^-1/2
    (D its diagonal): 1 for orthogonal regressors, 0 for collinear ones or an empty column.
    Scale free: neither the regressors' units nor the number of samples change it.

    >>> gram_excitation([[1.0, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0, 0.0, 9.0]])
    1.0
    >>> round(gram_excitation([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), 12)
    0.0
    """
    if isinstance(gram, np.ndarray):
        gram = gram.tolist()  # Python floats: their overflow is a silent inf, caught below
    (g00, g01, g02), (g10, g11, g12), (g20, g21, g22) = gram
    isfinite = math.isfinite
    if not (isfinite(g00) and isfinite(g01) and isfinite(g02) and isfinite(g10)
            and isfinite(g11) and isfinite(g12) and isfinite(g20) and isfinite(g21)
            and isfinite(g22)) or g00 <= 0.0 or g11 <= 0.0 or g22 <= 0.0:
        return 0.0
    s0, s1, s2 = 1.0 / math.sqrt(g00), 1.0 / math.sqrt(g11), 1.0 / math.sqrt(g22)
    c01, c02, c12 = 0.5 * (g01 + g10) * s0 * s1, 0.5 * (g02 + g20) * s0 * s2, \
        0.5 * (g12 + g21) * s1 * s2
    if not (isfinite(c01) and isfinite(c02) and isfinite(c12)):
        return 0.0  # a column excited at the edge of float range
    c00, c11, c22 = g00 * s0 * s0, g11 * s1 * s1, g22 * s2 * s2
    least = _least_eigenvalue_3x3(c00, c11, c22, c01, c02, c12)
    if not math.isfinite(least):  # beyond the closed form's range (huge off-diagonals)
        least = float(np.linalg.eigvalsh(np.array([[c00, c01, c02], [c01, c11, c12],
                                                   [c02, c12, c22]]))[0])
    return min(max(least, 0.0), 1.0)


def _least_eigenvalue_3x3(a00: float, a11: float, a22: float, a01: float, a02: float,
                          a12: float) -> float:
    """The least eigenvalue of the symmetric 3 x 3 matrix with these entries, in closed form
    (the trigonometric solution of its characteristic cubic, O. K. Smith 1961): it agrees
    with LAPACK's to about 1e-15 on a correlation matrix, at a tenth of numpy's cost on so
    small a matrix."""
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    if p1 == 0.0:
        return min(a00, a11, a22)  # diagonal
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = math.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) \
        + a02 * (a01 * a12 - b11 * a02)
    # det((A - q I) / p) / 2, clipped: rounding can put it a little outside [-1, 1].
    r = min(max(det / (2.0 * p * p * p), -1.0), 1.0)
    return q + 2.0 * p * math.cos(math.acos(r) / 3.0 + 2.0 * math.pi / 3.0)
