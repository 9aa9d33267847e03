"""Pose-vector states in, the normalised task reward of Tamei et al. (2011) out, fitted on demonstration states."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .layout import POSE_GROUPS, TopologyInputError


class TopologyReward:
    """r(s) = sum_i (r_i - mu_i) / sigma_i with r_i = -||s_target_i - s_i|| (Tamei et al. 2011).

    ``i`` runs over ``groups`` of pose-vector entries; by default ``POSE_GROUPS``, one term per
    topology on its 3-D (writhe, center_cloth, center_body) sub-vector (the seed's sum over
    i = 1..3 groups Tamei's topology coordinates the same way, one norm per group). mu_i and
    sigma_i are the mean and standard deviation of r_i over demonstration states
    (:meth:`fit`); sigma_i is floored at ``sigma_floor`` so that a term every demonstration
    reaches equally (sigma = 0) stays finite.
    """

    def __init__(
        self,
        target: ArrayLike,
        *,
        groups: Sequence[Sequence[int]] = POSE_GROUPS,
        sigma_floor: float = 1e-6,
    ) -> None:
        tgt = np.asarray(target, dtype=np.float64)
        if tgt.ndim != 1 or not np.isfinite(tgt).all():
            raise TopologyInputError(f"target must be a finite 1-D state vector, got shape {tgt.shape}")
        idx = [np.asarray(g, dtype=np.intp) for g in groups]
        if not idx or any(g.ndim != 1 or g.size == 0 for g in idx):
            raise TopologyInputError("groups must be a non-empty sequence of non-empty index lists")
        if any((g < 0).any() or (g >= tgt.size).any() for g in idx):
            raise TopologyInputError(f"group indices must lie in [0, {tgt.size})")
        if not sigma_floor > 0.0:
            raise TopologyInputError(f"sigma_floor must be > 0, got {sigma_floor}")
        self.target = tgt
        self.groups = tuple(idx)
        self.sigma_floor = float(sigma_floor)
        self.mu: NDArray[np.float64] | None = None
        self.sigma: NDArray[np.float64] | None = None

    def _check_state(self, state: ArrayLike, name: str) -> NDArray[np.float64]:
        s = np.asarray(state, dtype=np.float64)
        if s.ndim < 1 or s.shape[-1] != self.target.size:
            raise TopologyInputError(f"{name} must have shape (..., {self.target.size}), got {s.shape}")
        if not np.isfinite(s).all():
            raise TopologyInputError(f"{name} holds non-finite values")
        return s

    def distances(self, state: ArrayLike) -> NDArray[np.float64]:
        """r_i = -||s_target_i - s_i|| per group: (..., n_groups)."""
        s = self._check_state(state, "state")
        diff = self.target - s
        return np.stack([-np.linalg.norm(diff[..., g], axis=-1) for g in self.groups], axis=-1)

    def fit(self, demonstration_states: ArrayLike) -> TopologyReward:
        """Fit mu_i, sigma_i from demonstration states (N, dim), N >= 1; returns self."""
        demos = self._check_state(demonstration_states, "demonstration_states")
        if demos.ndim != 2 or demos.shape[0] < 1:
            raise TopologyInputError(f"demonstration_states must have shape (N >= 1, {self.target.size})")
        r = self.distances(demos)
        self.mu = r.mean(axis=0)
        self.sigma = np.maximum(r.std(axis=0), self.sigma_floor)
        return self

    def terms(self, state: ArrayLike) -> NDArray[np.float64]:
        """(r_i - mu_i) / sigma_i per group: (..., n_groups)."""
        if self.mu is None or self.sigma is None:
            raise RuntimeError("TopologyReward.fit(demonstration_states) must be called first")
        return (self.distances(state) - self.mu) / self.sigma

    def __call__(self, state: ArrayLike) -> NDArray[np.float64] | float:
        r = self.terms(state).sum(axis=-1)
        return float(r) if np.ndim(r) == 0 else r
