"""Dynamic Movement Primitives: a demonstration (T, n_dims) in -> DmpParams out; parameters in -> trajectories out.

The policy representation of the seed (Koganti et al., NIPS 2016 workshop, slide 12: a DMP with 50
basis functions per dimension, searched by CEM), written after Ijspeert, Nakanishi, Hoffmann, Pastor
and Schaal, "Dynamical movement primitives", Neural Computation 25 (2013), section 2.1. Per dimension:

    tau z' = K (g - x) - D z + (g - x0) f(s),    tau x' = z           # transformation system
    f(s) = sum_i w_i psi_i(s) s / sum_i psi_i(s),   psi_i(s) = exp(-h_i (s - c_i)^2)
    tau s' = -alpha_s s,  s(0) = 1,  so s(t) = exp(-alpha_s t / tau)    # canonical system, solved exactly

The seed's ``tau x'' = K (g - x) - D x' + ...`` is the usual shorthand for this pair (z = tau x'); the
pair is the form in which tau is a pure time scale: rolling out with tau' = c tau plays the same path
c times slower. tau is the movement's duration in seconds (a fit sets it to the demonstration's).

Constants (``DMP``'s defaults): alpha_z = 25, beta_z = alpha_z / 4, the values of Ijspeert 2013,
so K = alpha_z beta_z = 156.25 and D = alpha_z = 25 = 2 sqrt(K): critically damped. alpha_s = 4.6
brings s to 1% at t = tau. Centres are spaced evenly in time over [0, tau] (c_i = exp(-alpha_s i /
(n - 1))); each width is set from the spacing to the next centre so that neighbours cross at half
height (h_i = 4 ln 2 / (c_i - c_{i+1})^2).

Imitation (``DMP.fit``): velocities and accelerations of the demonstration by second-order finite
differences, the forcing target (tau^2 x'' + D tau x' - K (g - x)) / (g - x0) with g the last sample
and x0 the first, and the weights of all dimensions by one least-squares solve on the shared
normalised basis.

Integration: between two control samples the transformation system is linear and time-invariant,
so each step is its exact solution with the forcing term interpolated linearly between the samples
(a first-order hold; the 2x2 system augmented with the input ramp, through one matrix exponential
per tau). Its eigenvalues are exp(lambda dt) with Re(lambda) < 0, so it is stable at any dt and any
tau (explicit and semi-implicit Euler need lambda dt below about 2 and 0.8: substeps for short tau).
The unit tests bound the reproduction of a 14-D demonstration (T = 350, dt = 0.02 s) at 1% of its
range (RMS) and its end point at 0.1%. ``substeps`` refines only the forcing term's sampling (for a tau
so short that the basis functions are narrower than dt). Rollouts start at rest (z = 0) at x0.

Parameter vectors (``DmpParams.to_vector``): theta = weights.ravel() (dimension-major: the
n_basis weights of dimension 0, then of dimension 1, ...), then optionally the goal (n_dims).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np
import scipy.linalg

_STILL = 1e-12
"""a demonstrated dimension whose range is below this (times max(1, its largest |value|)) is constant"""
_FLAT_ENDS = 1e-6
"""a moving dimension whose |g - x0| is below this fraction of its range cannot be reproduced"""


@dataclass(frozen=True, eq=False)
class DmpParams:
    """One DMP: what the learner searches over (weights, optionally goal) and what it holds fixed (x0, tau)."""

    weights: np.ndarray
    """(n_dims, n_basis) forcing-term weights, dimensionless (the forcing is scaled by g - x0)"""
    x0: np.ndarray
    """(n_dims,) start, the demonstration's units (radians for joint angles)"""
    goal: np.ndarray
    """(n_dims,) goal g, the same units"""
    tau: float
    """duration, seconds"""

    def __post_init__(self) -> None:
        weights = _finite("weights", self.weights, ndim=2)
        if weights.shape[0] < 1 or weights.shape[1] < 1:
            raise ValueError(f"weights: must be (n_dims >= 1, n_basis >= 1), got shape {weights.shape}")
        n_dims = weights.shape[0]
        object.__setattr__(self, "weights", _frozen(weights))
        object.__setattr__(self, "x0", _frozen(_finite("x0", self.x0, shape=(n_dims,))))
        object.__setattr__(self, "goal", _frozen(_finite("goal", self.goal, shape=(n_dims,))))
        object.__setattr__(self, "tau", _positive("tau", self.tau))

    @property
    def n_dims(self) -> int:
        return self.weights.shape[0]

    @property
    def n_basis(self) -> int:
        return self.weights.shape[1]

    def vector_size(self, *, goal: bool = False) -> int:
        """Length of theta: n_dims * n_basis, plus n_dims with the goal."""
        return self.weights.size + (self.n_dims if goal else 0)

    def to_vector(self, *, goal: bool = False) -> np.ndarray:
        """theta (P,): the weights, dimension-major, then the goal if ``goal``."""
        parts = [self.weights.ravel(), self.goal] if goal else [self.weights.ravel()]
        return np.concatenate(parts)

    def from_vector(self, theta: np.ndarray, *, goal: bool = False) -> DmpParams:
        """These parameters with the weights (and the goal, if ``goal``) read from theta (P,); x0 and tau kept."""
        theta = _finite("theta", theta, shape=(self.vector_size(goal=goal),))
        weights, new_goal = self.split_vectors(theta[None], goal=goal)
        return DmpParams(weights[0], self.x0, new_goal[0] if goal else self.goal, self.tau)

    def split_vectors(self, thetas: np.ndarray, *, goal: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """A batch of theta (B, P) -> (weights (B, n_dims, n_basis), goal (B, n_dims), or this goal (n_dims,)),
        the arguments ``DMP.rollout_batch`` takes."""
        size = self.vector_size(goal=goal)
        thetas = _finite("thetas", thetas, ndim=2)
        if thetas.shape[1] != size or thetas.shape[0] < 1:
            raise ValueError(f"thetas: must be (B >= 1, {size}), got shape {thetas.shape}")
        weights = thetas[:, : self.weights.size].reshape(len(thetas), self.n_dims, self.n_basis)
        goals = thetas[:, self.weights.size :] if goal else self.goal
        return weights, goals


@dataclass(frozen=True)
class DMP:
    """A discrete DMP's constants; fits demonstrations and integrates parameters into trajectories."""

    n_basis: int = 50
    """Gaussian basis functions per dimension"""
    alpha_s: float = 4.6
    """canonical system's decay, per duration tau (s(tau) = exp(-alpha_s) = 1%)"""
    K: float = 156.25
    """spring constant, alpha_z beta_z with alpha_z = 25, beta_z = alpha_z / 4 (Ijspeert 2013)"""
    D: float = 25.0
    """damping, alpha_z; 2 sqrt(K) is critical"""
    dt: float = 0.02
    """seconds between output samples (the control period)"""
    substeps: int = 1
    """integration steps per dt; the linear part is exact at any step, more only sample the forcing finer"""

    def __post_init__(self) -> None:
        _count("n_basis", self.n_basis)
        _count("substeps", self.substeps)
        for name in ("alpha_s", "K", "D", "dt"):
            _positive(name, getattr(self, name))

    @property
    def centres(self) -> np.ndarray:
        """(n_basis,) c_i = s(t_i) for t_i evenly spaced over [0, tau]."""
        return np.exp(-self.alpha_s * np.linspace(0.0, 1.0, self.n_basis))

    @property
    def widths(self) -> np.ndarray:
        """(n_basis,) h_i = 4 ln 2 / (c_i - c_{i+1})^2: neighbours cross at half height (the last reuses the gap before)."""
        if self.n_basis == 1:
            return np.ones(1)  # the normalised basis is 1 whatever the width
        gaps = -np.diff(self.centres)
        return 4.0 * math.log(2.0) / np.append(gaps, gaps[-1]) ** 2

    def features(self, t: np.ndarray, tau: float) -> np.ndarray:
        """(len(t), n_basis) psi_i(s) s / sum_j psi_j(s) at times t (seconds) of a movement of duration tau."""
        s = np.exp(-self.alpha_s * _finite("t", t, ndim=1) / _positive("tau", tau))[:, None]
        log_psi = -self.widths * (s - self.centres) ** 2
        psi = np.exp(log_psi - log_psi.max(axis=1, keepdims=True))  # no 0/0 far from every centre
        return psi * s / psi.sum(axis=1, keepdims=True)

    def fit(self, demo: np.ndarray, dt: float | None = None) -> DmpParams:
        """Imitation: the DMP that reproduces ``demo`` (T, n_dims), sampled every ``dt`` seconds (default self.dt).

        x0 is the first sample, the goal the last, tau the duration (T - 1) dt. A dimension that stays
        constant gets zero weights; one that moves but ends where it starts cannot be represented (its
        forcing term is scaled by g - x0 = 0) and is refused.
        """
        demo = _finite("demo", demo, ndim=2)
        if demo.shape[0] < 3 or demo.shape[1] < 1:
            raise ValueError(f"demo: must be (T >= 3, n_dims >= 1), got shape {demo.shape}")
        dt = self.dt if dt is None else _positive("dt", dt)
        tau = (len(demo) - 1) * dt
        x0, goal = demo[0], demo[-1]
        vel = np.gradient(demo, dt, axis=0, edge_order=2)
        acc = np.gradient(vel, dt, axis=0, edge_order=2)
        span = np.ptp(demo, axis=0)
        moving = span > _STILL * np.maximum(1.0, np.abs(demo).max(axis=0))
        amplitude = goal - x0
        flat = moving & (np.abs(amplitude) <= _FLAT_ENDS * span)
        if flat.any():
            raise ValueError(
                f"demo: dimensions {np.flatnonzero(flat).tolist()} move but end where they start; "
                "the forcing term (g - x0) f(s) cannot reproduce them"
            )
        weights = np.zeros((demo.shape[1], self.n_basis))
        if moving.any():
            # Ijspeert 2013, sec. 2.1, with z = tau x': the forcing that makes the demonstration a solution.
            target = tau**2 * acc + self.D * tau * vel - self.K * (goal - demo)
            phi = self.features(np.arange(len(demo)) * dt, tau)
            solution, *_ = np.linalg.lstsq(phi, target[:, moving] / amplitude[moving], rcond=None)
            weights[moving] = solution.T
        return DmpParams(weights, x0, goal, tau)

    def rollout(self, params: DmpParams, steps: int | None = None, *, tau: float | None = None) -> np.ndarray:
        """(steps, n_dims) positions at t = 0, dt, ..., (steps - 1) dt.

        ``tau`` (seconds, default params.tau) time-scales the movement; ``steps`` defaults to the
        samples that cover it, round(tau / dt) + 1.
        """
        if not isinstance(params, DmpParams):
            raise ValueError(f"params: must be DmpParams, got {type(params).__name__}")
        if params.n_basis != self.n_basis:
            raise ValueError(f"params: has {params.n_basis} basis functions, this DMP {self.n_basis}")
        tau = params.tau if tau is None else _positive("tau", tau)
        steps = round(tau / self.dt) + 1 if steps is None else steps
        return self.rollout_batch(params.weights[None], params.x0, params.goal, steps, tau=tau)[0]

    def rollout_batch(
        self, weights: np.ndarray, x0: np.ndarray, goal: np.ndarray, steps: int, *, tau: float | None = None
    ) -> np.ndarray:
        """(B, steps, n_dims) positions of B DMPs at t = 0, dt, ..., (steps - 1) dt, integrated together.

        weights (B, n_dims, n_basis); x0 and goal (n_dims,) for all or (B, n_dims) each; tau seconds,
        default (steps - 1) dt (the movement spans the rollout).
        """
        weights = _finite("weights", weights, ndim=3)
        batch, n_dims, n_basis = weights.shape
        if batch < 1 or n_dims < 1 or n_basis != self.n_basis:
            raise ValueError(f"weights: must be (B >= 1, n_dims >= 1, {self.n_basis}), got shape {weights.shape}")
        x0 = _per_rollout("x0", x0, batch, n_dims)
        goal = _per_rollout("goal", goal, batch, n_dims)
        steps = _count("steps", steps)
        if steps == 1:
            return x0[:, None, :].copy()
        tau = (steps - 1) * self.dt if tau is None else _positive("tau", tau)

        n = (steps - 1) * self.substeps
        h = self.dt / self.substeps
        phi = self.features(np.arange(n + 1) * h, tau)  # (n + 1, n_basis)
        step, c0, c1 = self._transition(tau, h)
        # The forcing does not depend on the state, so every step's input term (the hold's mix of the
        # forcing at both ends of the step, for e and for z) comes out of one product with the basis.
        held = c0[None, :, None] * phi[:-1, None] + c1[None, :, None] * phi[1:, None]  # (n, 2, n_basis)
        scaled = (weights * (goal - x0)[:, :, None]).reshape(batch * n_dims, n_basis)
        drive = (held.reshape(2 * n, n_basis) @ scaled.T).reshape(n, 2, batch * n_dims)

        # State (e = x - g, z) of every rollout and dimension side by side: one 2x2 product a step.
        state = np.zeros((2, batch * n_dims))
        state[0] = (x0 - goal).ravel()
        out = np.empty((steps, batch * n_dims))
        out[0] = state[0]
        for k in range(n):
            state = step @ state
            state += drive[k]
            if (k + 1) % self.substeps == 0:
                out[(k + 1) // self.substeps] = state[0]
        out += goal.ravel()
        return out.reshape(steps, batch, n_dims).transpose(1, 0, 2)  # a view of the time-major array

    def _transition(self, tau: float, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact step of length h of (e = x - g, z) with the input u = (g - x0) f linear between u_k and u_{k+1}:
        (e, z)_{k+1} = step (e, z)_k + c0 u_k + c1 u_{k+1}; returns step (2, 2), c0 (2,), c1 (2,)."""
        system = np.array([[0.0, 1.0 / tau], [-self.K / tau, -self.D / tau]])
        augmented = np.zeros((4, 4))  # states e, z, u, du over one step's normalised time sigma in [0, 1]
        augmented[:2, :2] = system * h
        augmented[1, 2] = h / tau
        augmented[2, 3] = 1.0
        exact = scipy.linalg.expm(augmented)
        ramp = exact[:2, 3]
        return exact[:2, :2], exact[:2, 2] - ramp, ramp

def _finite(name: str, value, *, ndim: int | None = None, shape: tuple[int, ...] | None = None) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be an array of numbers ({exc})") from None
    if shape is not None and array.shape != shape:
        raise ValueError(f"{name}: must have shape {shape}, got {array.shape}")
    if ndim is not None and array.ndim != ndim:
        raise ValueError(f"{name}: must be {ndim}-D, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name}: must be finite (no NaN or inf)")
    return array


def _per_rollout(name: str, value, batch: int, n_dims: int) -> np.ndarray:
    array = _finite(name, value)
    if array.shape == (n_dims,):
        return np.broadcast_to(array, (batch, n_dims))
    if array.shape != (batch, n_dims):
        raise ValueError(f"{name}: must be ({n_dims},) or ({batch}, {n_dims}), got shape {array.shape}")
    return array


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)  # a copy: the caller's array may change later
    array.setflags(write=False)
    return array


def _positive(name: str, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(number) or number <= 0.0:
        raise ValueError(f"{name}: must be finite and > 0, got {value!r}")
    return number


def _count(name: str, value) -> int:
    try:
        number = operator.index(value)
    except TypeError:
        raise ValueError(f"{name}: must be an integer, got {value!r}") from None
    if isinstance(value, bool) or number < 1:
        raise ValueError(f"{name}: must be >= 1, got {value!r}")
    return number
