"""Policies: action spaces (joint, PCA, GP-LVM, Bayesian GP-LVM) and DMP policies in them; parameters in -> joint trajectories out.

The seed's formulation (Koganti et al., NIPS 2016 workshop, slides 10-14): a DMP with 50 basis functions per
dimension of the action space, searched by CEM; in a latent space the DMP moves the latent point and the
latent model's decoder (the GP posterior mean; PCA's linear map) turns every latent sample into 14 joint
angles. The same reward and optimiser run in every space, so the spaces are compared on equal terms.

What is searched (``DmpPolicy``): the DMP's weights and its goal, per dimension; x0 is the target posture's
start pose in the space (its encoding, in a latent space), tau the demonstration's duration. The initial
policy is the DMP with zero weights and the demonstration's end as goal: a smooth straight movement from
start to goal in the space, which in a latent space is already a curve on the manifold of the demonstrated
motions (the seed's point: the latent space encodes the task's constraints). The optimiser works in
whitened coordinates u, theta = theta0 + scale * u, so one exploration std (``init_std``, a fraction of each
dimension's range over the demonstrations) means the same in every space: a goal moved by u = 1 moves by
init_std of the dimension's range, and a weight by u = 1 shifts the path by about as much (the forcing
term's effect on x is (g - x0) w / K, so a weight's scale is init_std * range * K / |g - x0|, with |g - x0|
floored at 10% of the range so that a dimension that starts where it ends is not blown up).

A decoded latent trajectory starts where the decoder puts x0, up to the latent model's reconstruction error;
every trajectory is offset by the constant (start pose - decode(x0)) so that it starts exactly at the
world's start pose (no jump at the first control step) while keeping the decoded shape.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol, Sequence

import numpy as np

from services.learner.dmp import DMP, DmpParams
from services.learner.latent import GPLVM, PCA, BayesianGPLVM

SPACES = ("joint", "pca", "gplvm", "bgplvm")
"""action spaces a DMP policy can move in"""
N_BASIS = 50
"""basis functions per DMP dimension (the seed's 50 x ndims)"""
AMPLITUDE_FLOOR = 0.1
"""|g - x0| is floored at this fraction of a dimension's range when scaling its weights"""
DEMO_STRIDE = 3
"""latent models are trained on every DEMO_STRIDE-th sample of each demonstration (117 of 351: the GPs'
cost grows with N^2 to N^3; neighbouring samples 20 ms apart add almost nothing)"""
RELEVANT = 0.01
"""a Bayesian GP-LVM dimension is searched when its ARD weight is at least this fraction of the largest"""


class Decoder(Protocol):
    def encode(self, Y) -> np.ndarray: ...

    def decode(self, X) -> np.ndarray: ...


class _Identity:
    """Joint space: the identity map."""

    def encode(self, Y) -> np.ndarray:
        return np.array(Y, dtype=np.float64)

    def decode(self, X) -> np.ndarray:
        return np.array(X, dtype=np.float64)


@dataclasses.dataclass
class Space:
    """An action space: what a DMP moves (``dims`` of the model's latent coordinates) and how it becomes joints."""

    kind: str
    model: Decoder
    q: int
    """the model's latent dimensions (14 in joint space)"""
    active: np.ndarray
    """(dims,) indices of the latent dimensions the DMP moves; the others stay at 0 (the prior's mean)"""
    ranges: np.ndarray
    """(dims,) range of each active dimension over the encoded demonstrations"""
    relevance: np.ndarray | None = None
    """(q,) the Bayesian GP-LVM's ARD weights (None for the other spaces)"""

    @property
    def dims(self) -> int:
        return int(len(self.active))

    def encode(self, Y: np.ndarray) -> np.ndarray:
        """(M, 14) joints -> (M, dims) coordinates of the active dimensions."""
        return np.asarray(self.model.encode(np.atleast_2d(Y)))[:, self.active]

    def decode(self, X: np.ndarray) -> np.ndarray:
        """(M, dims) -> (M, 14) joints."""
        X = np.atleast_2d(X)
        full = np.zeros((len(X), self.q))
        full[:, self.active] = X
        return np.asarray(self.model.decode(full))


def fit_space(kind: str, demos: Sequence[np.ndarray], *, latent_dim: int = 3, seed: int = 0, stride: int = DEMO_STRIDE) -> Space:
    """The action space ``kind`` (one of SPACES) learned from every ``stride``-th sample of demonstrations (each (T, 14), radians)."""
    if kind not in SPACES:
        raise ValueError(f"space: unknown {kind!r} (expected one of {', '.join(SPACES)})")
    if not demos:
        raise ValueError("demos: no demonstrations")
    Y = np.concatenate([np.asarray(d, dtype=np.float64)[::stride] for d in demos])
    relevance = None
    if kind == "joint":
        model: Decoder = _Identity()
        q = Y.shape[1]
        active = np.arange(q)
    else:
        if not 1 <= latent_dim < Y.shape[1]:
            raise ValueError(f"latent_dim: must lie in [1, {Y.shape[1] - 1}], got {latent_dim}")
        q = latent_dim
        if kind == "pca":
            model = PCA(q).fit(Y)
        elif kind == "gplvm":
            model = GPLVM(q, seed=seed).fit(Y)
        else:
            model = BayesianGPLVM(q, min(30, len(Y)), seed=seed).fit(Y)
        active = np.arange(q)
        if kind == "bgplvm":
            relevance = np.asarray(model.relevance())
            active = np.flatnonzero(relevance >= RELEVANT * relevance.max())
    latent = np.asarray(model.latent) if hasattr(model, "latent") else np.asarray(model.encode(Y))
    ranges = np.ptp(latent[:, active], axis=0)
    return Space(kind, model, q, active, np.maximum(ranges, 1e-9), relevance)


@dataclasses.dataclass
class DmpPolicy:
    """A DMP in ``space`` from the start pose towards a goal; parameters u (whitened) -> joint trajectories."""

    space: Space
    start_pose: np.ndarray
    """(14,) the world's start pose, radians"""
    base: DmpParams
    """the initial DMP (zero weights, the demonstration's end as goal), in the space's coordinates"""
    scale: np.ndarray
    """(P,) theta = theta0 + scale * u"""
    steps: int
    offset: np.ndarray
    """(14,) start pose - decode(x0), added to every decoded trajectory"""
    dmp: DMP = dataclasses.field(default_factory=lambda: DMP(n_basis=N_BASIS))

    @classmethod
    def initial(cls, space: Space, demo: np.ndarray, *, init_std: float, dt: float) -> "DmpPolicy":
        """The straight-line policy from demo[0] towards demo[-1] (the target posture's demonstration)."""
        if not (np.isfinite(init_std) and init_std > 0):
            raise ValueError(f"init_std: must be > 0, got {init_std}")
        demo = np.asarray(demo, dtype=np.float64)
        ends = space.encode(np.stack([demo[0], demo[-1]]))
        x0, goal = ends[0], ends[1]
        steps = len(demo)
        dmp = DMP(n_basis=N_BASIS, dt=dt)
        base = DmpParams(np.zeros((space.dims, N_BASIS)), x0, goal, (steps - 1) * dt)
        amplitude = np.maximum(np.abs(goal - x0), AMPLITUDE_FLOOR * space.ranges)
        weight_scale = init_std * space.ranges * dmp.K / amplitude
        scale = np.concatenate([np.repeat(weight_scale, N_BASIS), init_std * space.ranges])
        offset = demo[0] - space.decode(x0[None])[0]
        return cls(space, demo[0].copy(), base, scale, steps, offset, dmp)

    @property
    def size(self) -> int:
        """length of u"""
        return self.base.vector_size(goal=True)

    def theta(self, u: np.ndarray) -> np.ndarray:
        """(B, P) DMP parameter vectors (weights, then goal) of whitened (B, P) u."""
        return self.base.to_vector(goal=True) + self.scale * np.atleast_2d(u)

    def latent_paths(self, u: np.ndarray, *, x0: np.ndarray | None = None) -> np.ndarray:
        """(B, steps, dims) the DMPs' paths in the space."""
        weights, goals = self.base.split_vectors(self.theta(u), goal=True)
        return self.dmp.rollout_batch(weights, self.base.x0 if x0 is None else x0, goals, self.steps, tau=self.base.tau)

    def trajectories(self, u: np.ndarray, *, start_pose: np.ndarray | None = None) -> np.ndarray:
        """(B, steps, 14) joint trajectories, row 0 the start pose (``start_pose``: another posture's, the DMP
        then starts at its encoding: DMPs generalise over their start)."""
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        if u.shape[1] != self.size:
            raise ValueError(f"u: must be (B, {self.size}), got shape {u.shape}")
        if start_pose is None:
            x0, offset = None, self.offset
        else:
            start_pose = np.asarray(start_pose, dtype=np.float64)
            x0 = self.space.encode(start_pose[None])[0]
            offset = start_pose - self.space.decode(x0[None])[0]
        paths = self.latent_paths(u, x0=x0)
        b = len(u)
        joints = self.space.decode(paths.reshape(b * self.steps, -1)).reshape(b, self.steps, -1)
        return joints + offset
