"""GPy's MRD as a peer baseline for the shared GP-LVM: two aligned views (features Y, pose Z) in -> a pose from features out.

Manifold relevance determination (Damianou, Ek, Titsias & Lawrence, ICML 2012; ``GPy.models.MRD``,
GPy 1.15) is a Bayesian GP-LVM over several views that share one variational latent space X; each
view has its own ARD RBF kernel, so the dimensions a view ignores get inverse lengthscales near 0 and
the split into shared and private parts is learnt, not fixed. Our estimator
(``services.estimator.model.SharedGPLVM``) fixes the split and adds back-constraints and dynamics; this
module is only the peer it is measured against, in benchmarks and tests.

    peer = fit_mrd(Y, Z, iterations=500)        # Y (N, Dy), Z (N, Dz), rows aligned
    z = peer.predict_pose(y)                    # y (Dy,) -> z (Dz,), in Z's units
    peer.relevance()                            # {"y": (Q,), "z": (Q,)} inverse lengthscales

Prediction: the latent point of a new frame is inferred from the Y view alone (GPy's ``infer_newX`` on
that view's Bayesian GP-LVM: its variational q(x) optimised from the training point whose features are
nearest), then the Z view's GP gives the pose at the mean of q(x). Latent dimensions only Z uses
get no pull from y, so the KL term moves them towards the prior's mean 0.

Its training time, inference time and test error beside ours: ``python benchmarks/estimator.py``. Run it
with OMP_NUM_THREADS=1 (the benchmark sets it): OpenBLAS's threads slow the fit on two busy cores.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import GPy
import numpy as np

NOISE_INIT = 1.0 / 40.0
"""initial noise variance of each standardised view: GPy's own MRD demo starts at Y.var() / 40"""


def _standardise(V: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mean = V.mean(axis=0)
    scale = V.std(axis=0)
    scale = np.where(scale > 0.0, scale, 1.0)  # a constant column stays 0, not NaN
    return (V - mean) / scale, mean, scale


@dataclass(frozen=True)
class MrdPeer:
    """A fitted MRD over views ``y`` (index 0) and ``z`` (index 1), with each view's column standardisation."""

    model: GPy.models.MRD
    y_mean: np.ndarray
    """(Dy,) column means of the training Y"""
    y_scale: np.ndarray
    """(Dy,) column standard deviations of the training Y (1 where a column is constant)"""
    z_mean: np.ndarray
    """(Dz,)"""
    z_scale: np.ndarray
    """(Dz,)"""
    fit_seconds: float
    """wall time of building the model and ``optimize``, seconds"""

    @property
    def y_view(self) -> GPy.core.SparseGP:
        return self.model.bgplvms[0]

    @property
    def z_view(self) -> GPy.core.SparseGP:
        return self.model.bgplvms[1]

    def infer_latent(self, y: np.ndarray) -> np.ndarray:
        """(Q,) mean of q(x) for one frame y (Dy,) in Y's units, from the Y view alone."""
        y = np.asarray(y, dtype=np.float64)
        if y.shape != self.y_mean.shape:
            raise ValueError(f"predict_pose: y must have shape ({self.y_mean.size},) like the training frames, got {y.shape}")
        if not np.isfinite(y).all():
            raise ValueError("predict_pose: y must be finite")  # GPy reads NaN as missing data instead
        qx, _ = self.y_view.infer_newX(((y - self.y_mean) / self.y_scale)[None, :], optimize=True)
        return np.array(qx.mean.values[0])

    def predict_pose(self, y: np.ndarray) -> np.ndarray:
        """(Dz,) pose in Z's units for one frame y (Dy,): the Z view's predictive mean at the inferred latent point."""
        x = self.infer_latent(y)
        mean, _ = self.z_view.predict(x[None, :])
        return mean[0] * self.z_scale + self.z_mean

    def predict_poses(self, Y_new: np.ndarray) -> np.ndarray:
        """(M, Dz) poses for frames Y_new (M, Dy), one latent inference per frame."""
        Y_new = np.asarray(Y_new, dtype=np.float64)
        if Y_new.ndim != 2:
            raise ValueError(f"predict_poses: Y_new must be (M, {self.y_mean.size}), got {Y_new.shape}")
        return np.stack([self.predict_pose(y) for y in Y_new]) if len(Y_new) else np.empty((0, self.z_mean.size))

    def relevance(self) -> dict[str, np.ndarray]:
        """Inverse lengthscales (Q,) of each view's ARD RBF kernel: a latent dimension a view ignores tends to 0."""
        return {"y": 1.0 / np.array(self.y_view.kern.lengthscale.values),
                "z": 1.0 / np.array(self.z_view.kern.lengthscale.values)}


def fit_mrd(Y: np.ndarray, Z: np.ndarray, *, shared_dim: int = 2, private_y_dim: int = 2, private_z_dim: int = 2,
            iterations: int = 500, seed: int = 0, inducing: int | None = None) -> MrdPeer:
    """Fit GPy's MRD on aligned views Y (N, Dy) and Z (N, Dz).

    The latent space has Q = shared_dim + private_y_dim + private_z_dim dimensions; MRD does not assign
    them to parts, the ARD weights it learns do (see ``MrdPeer.relevance``). X starts at PCA of both
    standardised views side by side (GPy's default), the ``inducing`` inducing inputs (default 40, at most
    N) at a random subset of it, drawn with ``seed``. L-BFGS-B stops after ``iterations`` objective
    evaluations at most (paramz passes ``max_iters`` as both maxiter and maxfun, and maxfun binds first).
    """
    Y = np.asarray(Y, dtype=np.float64)
    Z = np.asarray(Z, dtype=np.float64)
    if Y.ndim != 2 or Z.ndim != 2 or len(Y) != len(Z):
        raise ValueError(f"Y {Y.shape} and Z {Z.shape} must be (N, D) arrays of the same N")
    if not (np.isfinite(Y).all() and np.isfinite(Z).all()):
        raise ValueError("Y and Z must be finite")
    q = shared_dim + private_y_dim + private_z_dim
    if min(shared_dim, private_y_dim, private_z_dim) < 0 or q < 1:
        raise ValueError(f"latent dimensions must be >= 0 and sum to >= 1, got {shared_dim}, {private_y_dim}, {private_z_dim}")
    if iterations < 1:
        raise ValueError(f"iterations: must be >= 1, got {iterations}")
    Ys, y_mean, y_scale = _standardise(Y)
    Zs, z_mean, z_scale = _standardise(Z)
    num_inducing = min(len(Y), 40 if inducing is None else inducing)

    t0 = time.perf_counter()
    # MRD draws its inducing inputs from NumPy's global generator: seed it for this fit only.
    state = np.random.get_state()
    try:
        np.random.seed(seed)
        kernels = None  # GPy's default: one RBF(Q, ARD=True) per view, lengthscales 1 / (PCA variance fractions)
        model = GPy.models.MRD([Ys, Zs], input_dim=q, num_inducing=num_inducing, kernel=kernels,
                               Ynames=["y", "z"], initx="PCA_concat", initz="permute")
    finally:
        np.random.set_state(state)
    for view in model.bgplvms:
        view.likelihood.variance[:] = NOISE_INIT
    model.optimize(messages=False, max_iters=iterations)
    fit_seconds = time.perf_counter() - t0
    return MrdPeer(model, y_mean, y_scale, z_mean, z_scale, fit_seconds)
