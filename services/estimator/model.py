"""Shared GP-LVM: two aligned views (depth features Y, pose Z) in -> a partitioned latent space and its GP mappings out.

Koganti et al., IROS 2015, section III (after Ek et al. 2007): the latent space is split into a shared
part X_S and private parts X_Y, X_Z; Y is a GP of (X_S, X_Y), Z a GP of (X_S, X_Z), each with an ARD RBF
kernel, so that what the depth features and the pose have in common lies in X_S. Two optional priors
shape the latent points: a back-constraint from the pose space (X = K_bc(Z, Z) A: poses that are close
get latent points that are close; Lawrence & Quinonero-Candela 2006) and GP dynamics on each recorded
sequence (x_{t+1} a GP of x_t with an RBF + linear kernel; Wang et al., GPDM). Hyper-parameters and
latent points (or the back-constraint's weights) maximise the joint log marginal likelihood, by
L-BFGS on PyTorch's autodiff, in float64.

No library here has this model: GPy's MRD has shared and private latents but neither back-constraints
nor dynamics.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg
import torch

from services.estimator import kernels

LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class SharedGPLVMConfig:
    """Shape and priors of a shared GP-LVM."""

    shared_dim: int = 2
    """dimensions of X_S, the part both views share"""
    private_y_dim: int = 2
    """dimensions of X_Y, what only the depth features vary with"""
    private_z_dim: int = 2
    """dimensions of X_Z, what only the pose varies with"""
    back_constraint: bool = True
    """latent points as a kernel regression of the pose (X = K_bc(Z, Z) A) rather than free parameters"""
    dynamics: bool = True
    """GPDM prior on each sequence's latent trajectory (else a unit Gaussian prior on the points)"""
    iterations: int = 300
    """L-BFGS iterations of the fit"""
    seed: int = 0
    """seed of the initialisation's jitter"""
    balance_views: bool = True
    """weigh each view's log likelihood by 1 / its dimension, so 640 ESF bins do not drown 12 pose values"""

    def validate(self) -> None:
        for name in ("shared_dim", "private_y_dim", "private_z_dim"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if self.shared_dim + self.private_y_dim == 0 or self.shared_dim + self.private_z_dim == 0:
            raise ValueError("each view needs at least one latent dimension (shared or private)")
        if self.iterations < 1:
            raise ValueError(f"iterations: must be >= 1, got {self.iterations}")

    @property
    def latent_dim(self) -> int:
        return self.shared_dim + self.private_y_dim + self.private_z_dim


def ard_rbf(a: torch.Tensor, b: torch.Tensor, log_variance: torch.Tensor, log_lengthscales: torch.Tensor) -> torch.Tensor:
    """k(a, b) = variance * exp(-0.5 * sum_i ((a_i - b_i) / l_i)^2), (n, m)."""
    ls = torch.exp(log_lengthscales)
    d2 = torch.cdist(a / ls, b / ls).pow(2)
    return torch.exp(log_variance) * torch.exp(-0.5 * d2)


def gp_log_likelihood(K: torch.Tensor, Y: torch.Tensor) -> torch.Tensor:
    """log N(Y | 0, K) summed over Y's columns (independent outputs sharing K)."""
    n, d = Y.shape
    L = torch.linalg.cholesky(K)
    alpha = torch.cholesky_solve(Y, L)
    return -0.5 * (Y * alpha).sum() - d * torch.log(torch.diagonal(L)).sum() - 0.5 * n * d * LOG_2PI


def _pca(X: np.ndarray, k: int) -> np.ndarray:
    if k == 0:
        return np.zeros((len(X), 0))
    Xc = X - X.mean(axis=0)
    u, s, _ = np.linalg.svd(Xc, full_matrices=False)
    out = u[:, :k] * s[:k]
    if out.shape[1] < k:
        out = np.hstack([out, np.zeros((len(X), k - out.shape[1]))])
    return out / (out.std(axis=0, keepdims=True) + 1e-12)


class SharedGPLVM(torch.nn.Module):
    """The model over N aligned frames; ``sequences`` are the lengths of the recorded trials, in order."""

    JITTER = 1e-6
    """added to every kernel's diagonal (a Cholesky of a near-singular Gram matrix otherwise fails)"""

    def __init__(self, Y: np.ndarray, Z: np.ndarray, config: SharedGPLVMConfig | None = None, *,
                 sequences: tuple[int, ...] | None = None):
        super().__init__()
        self.config = config or SharedGPLVMConfig()
        self.config.validate()
        Y = np.asarray(Y, np.float64)
        Z = np.asarray(Z, np.float64)
        if Y.ndim != 2 or Z.ndim != 2 or len(Y) != len(Z):
            raise ValueError(f"Y {Y.shape} and Z {Z.shape} must be (N, D) arrays of the same N")
        if not (np.isfinite(Y).all() and np.isfinite(Z).all()):
            raise ValueError("Y and Z must be finite")
        n = len(Y)
        self.sequences = tuple(sequences) if sequences else (n,)
        if sum(self.sequences) != n or min(self.sequences) < 1:
            raise ValueError(f"sequences {self.sequences} must be positive lengths summing to N = {n}")
        # Each view centred and scaled to unit variance per dimension (a dimension that never varies stays 0).
        self.y_mean, self.y_scale = Y.mean(axis=0), Y.std(axis=0) + 1e-9
        self.z_mean, self.z_scale = Z.mean(axis=0), Z.std(axis=0) + 1e-9
        self.Y = torch.as_tensor((Y - self.y_mean) / self.y_scale)
        self.Z = torch.as_tensor((Z - self.z_mean) / self.z_scale)
        c = self.config
        # Initialisation: the shared part from PCA of both views side by side, each private part from
        # PCA of its own view; a little seeded jitter breaks ties between equal points.
        both = np.hstack([self.Y.numpy() / math.sqrt(Y.shape[1]), self.Z.numpy() / math.sqrt(Z.shape[1])])
        x0 = np.hstack([_pca(both, c.shared_dim), _pca(self.Y.numpy(), c.private_y_dim), _pca(self.Z.numpy(), c.private_z_dim)])
        x0 += 0.01 * np.random.default_rng(c.seed).standard_normal(x0.shape)
        q = c.latent_dim
        if c.back_constraint:
            zd = torch.cdist(self.Z, self.Z)
            self.bc_lengthscale = float(torch.median(zd[zd > 0])) if bool((zd > 0).any()) else 1.0
            Kbc = self._bc_kernel(self.Z)
            # A solved so that the initial latent points are the PCA ones (ridge, for a well-posed start)
            A0 = torch.linalg.solve(Kbc + 1e-3 * torch.eye(n, dtype=torch.float64), torch.as_tensor(x0))
            self.A = torch.nn.Parameter(A0.contiguous().clone())
        else:
            self.X_free = torch.nn.Parameter(torch.as_tensor(x0))
        sy = c.shared_dim + c.private_y_dim
        sz = c.shared_dim + c.private_z_dim
        self.y_kernel = torch.nn.ParameterDict({"log_variance": torch.nn.Parameter(torch.zeros((), dtype=torch.float64)),
                                                "log_lengthscales": torch.nn.Parameter(torch.zeros(sy, dtype=torch.float64)),
                                                "log_noise": torch.nn.Parameter(torch.tensor(math.log(0.1), dtype=torch.float64))})
        self.z_kernel = torch.nn.ParameterDict({"log_variance": torch.nn.Parameter(torch.zeros((), dtype=torch.float64)),
                                                "log_lengthscales": torch.nn.Parameter(torch.zeros(sz, dtype=torch.float64)),
                                                "log_noise": torch.nn.Parameter(torch.tensor(math.log(0.1), dtype=torch.float64))})
        if c.dynamics:
            self.dyn = torch.nn.ParameterDict({"log_variance": torch.nn.Parameter(torch.zeros((), dtype=torch.float64)),
                                               "log_lengthscales": torch.nn.Parameter(torch.zeros(q, dtype=torch.float64)),
                                               "log_linear": torch.nn.Parameter(torch.tensor(math.log(0.1), dtype=torch.float64)),
                                               "log_noise": torch.nn.Parameter(torch.tensor(math.log(0.01), dtype=torch.float64))})
        self.history: list[float] = []
        self._cache: dict[str, object] = {}
        """posteriors for inference at the fitted point (fit() clears it)"""

    # ------------------------------------------------------------------ latent points
    def _bc_kernel(self, Za: torch.Tensor, Zb: torch.Tensor | None = None) -> torch.Tensor:
        Zb = self.Z if Zb is None else Zb
        return torch.exp(-0.5 * torch.cdist(Za, Zb).pow(2) / self.bc_lengthscale ** 2)

    @property
    def X(self) -> torch.Tensor:
        """(N, q) latent points: [X_S | X_Y | X_Z]."""
        return self._bc_kernel(self.Z) @ self.A if self.config.back_constraint else self.X_free

    def split(self, X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The inputs of the Y mapping (X_S, X_Y) and of the Z mapping (X_S, X_Z)."""
        c = self.config
        s, py = c.shared_dim, c.private_y_dim
        return X[:, : s + py], torch.cat([X[:, :s], X[:, s + py:]], dim=1)

    # ------------------------------------------------------------------ objective
    def _view_kernel(self, p, A, B=None):
        B = A if B is None else B
        return ard_rbf(A, B, p["log_variance"], p["log_lengthscales"])

    def _view_ll(self, p, Xv: torch.Tensor, V: torch.Tensor) -> torch.Tensor:
        K = self._view_kernel(p, Xv) + (torch.exp(p["log_noise"]) + self.JITTER) * torch.eye(len(Xv), dtype=Xv.dtype)
        ll = gp_log_likelihood(K, V)
        return ll / V.shape[1] if self.config.balance_views else ll

    def _dynamics_ll(self, X: torch.Tensor) -> torch.Tensor:
        """GPDM: x_{t+1} ~ GP(x_t) within each sequence (RBF + linear kernel), x_1 ~ N(0, I)."""
        starts = np.cumsum((0,) + self.sequences[:-1])
        first = X[torch.as_tensor(starts)]
        ll = -0.5 * (first ** 2).sum() - 0.5 * first.numel() * LOG_2PI
        pairs = self._dynamics_pairs(X)
        if pairs is not None:
            Xin, Xout = pairs
            K = self._dyn_kernel(Xin, Xin) + (torch.exp(self.dyn["log_noise"]) + self.JITTER) * torch.eye(len(Xin), dtype=X.dtype)
            ll = ll + gp_log_likelihood(K, Xout)
        return ll

    def log_likelihood(self) -> torch.Tensor:
        """The joint objective: both views' marginal likelihoods and the latent prior."""
        X = self.X
        xy, xz = self.split(X)
        ll = self._view_ll(self.y_kernel, xy, self.Y) + self._view_ll(self.z_kernel, xz, self.Z)
        if self.config.dynamics:
            return ll + self._dynamics_ll(X)
        return ll - 0.5 * (X ** 2).sum() - 0.5 * X.numel() * LOG_2PI

    def fit(self, *, iterations: int | None = None, callback=None) -> "SharedGPLVM":
        """Maximise the joint log likelihood with L-BFGS; ``callback(iteration, value)`` after each step."""
        self._cache.clear()
        total = iterations or self.config.iterations
        chunk = 10  # L-BFGS iterations a step: the callback (a progress bar) sees progress this often
        opt = torch.optim.LBFGS(self.parameters(), lr=1.0, max_iter=chunk, history_size=50,
                                tolerance_grad=1e-9, tolerance_change=1e-12, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            loss = -self.log_likelihood()
            loss.backward()
            return loss

        done = 0
        while done < total:
            value = -float(opt.step(closure).detach())
            done += chunk
            self.history.append(value)
            if callback is not None:
                callback(min(done, total), value)
        return self

    # ------------------------------------------------------------------ prediction
    def load_state_dict(self, *args, **kwargs):
        self._cache.clear()  # the posteriors belong to the old parameters
        return super().load_state_dict(*args, **kwargs)

    def posterior(self) -> "Posterior":
        """The fitted mappings in numpy, computed once (fit() and load_state_dict() start anew)."""
        if "posterior" not in self._cache:
            self._cache["posterior"] = Posterior(self)
        return self._cache["posterior"]

    def predict_z(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pose mean (M, Dz) in the pose's units and its variance per point (M,) (normalised units) at latent points x (M, q)."""
        post = self.posterior()
        mean, var = post.z.predict(post.z_inputs(np.atleast_2d(x)))
        return mean * self.z_scale + self.z_mean, var

    def predict_y(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Feature mean (M, Dy) and variance per point (M,) at latent points x (M, q)."""
        post = self.posterior()
        mean, var = post.y.predict(np.atleast_2d(x)[:, :post.sy])
        return mean * self.y_scale + self.y_mean, var

    def relevance(self) -> dict[str, np.ndarray]:
        """Inverse lengthscales of each mapping over its inputs (ARD): a dimension a view ignores tends to 0."""
        with torch.no_grad():
            return {"y": torch.exp(-self.y_kernel["log_lengthscales"]).numpy(),
                    "z": torch.exp(-self.z_kernel["log_lengthscales"]).numpy()}

    # ------------------------------------------------------------------ inference (the seed's section III-D)
    def infer_shared(self, y: np.ndarray, *, steps: int = 50) -> np.ndarray:
        """(x_S, x_Y) for one feature vector y (Dy,): the Y mapping's predictive likelihood maximised from
        the training point whose features are nearest."""
        post = self.posterior()
        frame = post.frame(y)
        return frame.fit(post.y.X[frame.nearest()], steps=steps)

    def candidates_x_z(self) -> np.ndarray:
        """The training points' X_Z: the values the MAP and exhaustive estimates choose among."""
        return self.posterior().x_z

    def map_latent(self, x_sy: np.ndarray) -> np.ndarray:
        """The MAP latent point (q,) of (x_S, x_Y): of the training X_Z, the one where the pose mapping is most certain."""
        _, var = self.posterior().z_at_candidates(x_sy)
        return np.concatenate([x_sy, self.candidates_x_z()[int(np.argmin(var))]])

    def map_pose(self, x_sy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """MAP x_Z (:meth:`map_latent`): the pose there and its variance."""
        mean, var = self.predict_z(self.map_latent(x_sy))
        return mean[0], var[0]

    def exhaustive_pose(self, x_sy: np.ndarray, z_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The seed's lower bound: the training X_Z whose pose is nearest the ground truth (evaluation only)."""
        mean, var = self.posterior().z_at_candidates(x_sy)
        mean = mean * self.z_scale + self.z_mean
        best = int(np.argmin(((mean - np.asarray(z_true)) ** 2).sum(axis=1)))
        return mean[best], var[best]

    # ------------------------------------------------------------------ temporal inference (beyond the seed)
    def _dyn_kernel(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        d = self.dyn
        return ard_rbf(a, b, d["log_variance"], d["log_lengthscales"]) + torch.exp(d["log_linear"]) * a @ b.T

    def _dynamics_pairs(self, X: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
        """(x_t, x_{t+1}) of every sequence, stacked; None when no sequence has two frames."""
        ins, outs = [], []
        start = 0
        for length in self.sequences:
            if length > 1:
                ins.append(X[start:start + length - 1])
                outs.append(X[start + 1:start + length])
            start += length
        return (torch.cat(ins), torch.cat(outs)) if ins else None

    def predict_next(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """The dynamics' prediction of the next latent point from ``x`` (q,): mean (q,) and variance."""
        if self.posterior().dyn is None:
            raise ValueError("predict_next: the model was fitted without dynamics")
        mean, var = self.posterior().dyn.predict(np.asarray(x, np.float64)[None])
        return mean[0], float(var[0])

    def track(self, features: np.ndarray, **kw) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses of a sequence of feature vectors (T, Dy) without ground truth (:class:`Tracker`): poses (T, Dz),
        their variances (T,) and the latent path (T, q)."""
        tracker = Tracker(self, **kw)
        out = [tracker.step(y) for y in np.atleast_2d(features)]
        return (np.asarray([e.pose for e in out]), np.asarray([e.variance for e in out]),
                np.asarray([e.latent for e in out]))


# Inference runs in numpy with hand-derived gradients (checked against finite differences in the tests)
# rather than on torch's autograd: at these sizes (a few hundred training points, a 4-D search) torch's
# per-operation overhead dominated a frame; benchmarks/estimator.py gives the time a frame now takes.
class _Mapping:
    """One GP mapping at the fitted point, detached: inputs X (N, d), targets' weights, K^-1."""

    @torch.no_grad()
    def __init__(self, X: torch.Tensor, V: torch.Tensor, p, jitter: float, *, linear: torch.Tensor | None = None):
        self.X = X.detach().numpy().copy()
        self.variance = float(torch.exp(p["log_variance"]))
        self.inv_l2 = torch.exp(-2.0 * p["log_lengthscales"]).detach().numpy().copy()
        self.noise = float(torch.exp(p["log_noise"]))
        self.linear = float(torch.exp(linear)) if linear is not None else 0.0
        K = self.k(self.X) + (self.noise + jitter) * np.eye(len(self.X))
        cho = scipy.linalg.cho_factor(K, lower=True)
        self.Kinv = scipy.linalg.cho_solve(cho, np.eye(len(self.X)))
        self.alpha = scipy.linalg.cho_solve(cho, V.detach().numpy())

    def rbf(self, x: np.ndarray) -> np.ndarray:
        """RBF part of k(x, X), (M, N)."""
        d2 = (((x[:, None, :] - self.X[None]) ** 2) * self.inv_l2).sum(axis=2)
        return self.variance * np.exp(-0.5 * d2)

    def k(self, x: np.ndarray) -> np.ndarray:
        out = self.rbf(x)
        return out + self.linear * x @ self.X.T if self.linear else out

    def predict(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean (M, D) and variance (M,) at x (M, d), normalised units."""
        ks = self.k(x)
        prior = self.variance + (self.linear * (x * x).sum(axis=1) if self.linear else 0.0)
        var = prior - ((ks @ self.Kinv) * ks).sum(axis=1) + self.noise
        return ks @ self.alpha, np.maximum(var, 1e-12)


class Posterior:
    """The fitted model's three mappings (features, pose, dynamics) for inference."""

    def __init__(self, model: SharedGPLVM):
        c = model.config
        X = model.X.detach()
        xy, xz = model.split(X)
        self.sy = c.shared_dim + c.private_y_dim
        self.shared_dim = c.shared_dim
        self.x_z = X[:, self.sy:].numpy().copy()
        self.X = X.numpy().copy()
        self.y = _Mapping(xy, model.Y, model.y_kernel, model.JITTER)
        self.z = _Mapping(xz, model.Z, model.z_kernel, model.JITTER)
        self.G = self.y.alpha @ self.y.alpha.T
        """alpha alpha^T: the feature residual of any frame is then a quadratic form in k (N), not in Dy"""
        self.Yn = model.Y.numpy()
        self.Y_sq = (self.Yn * self.Yn).sum(axis=1)
        self.alpha_and_y = np.ascontiguousarray(np.vstack([self.y.alpha, self.Yn]))
        self.G_Kinv = np.vstack([self.G, self.y.Kinv])
        self.y_mean, self.y_scale = model.y_mean, model.y_scale
        self.balance = c.balance_views
        self.dyn = None
        pairs = model._dynamics_pairs(X) if c.dynamics else None
        if pairs is not None:
            self.dyn = _Mapping(*pairs, model.dyn, model.JITTER, linear=model.dyn["log_linear"])
            self.dyn_in, self.dyn_out = pairs[0].numpy().copy(), pairs[1].numpy().copy()
        self._z_train: tuple[np.ndarray, np.ndarray] | None = None
        self._ez: np.ndarray | None = None

    @property
    def z_train(self) -> tuple[np.ndarray, np.ndarray]:
        """The pose mapping's mean (N, Dz) and variance (N,) at the training points, normalised units."""
        if self._z_train is None:
            self._z_train = self.z.predict(self.z_inputs(self.X))
        return self._z_train

    def z_at_candidates(self, x_sy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pose mapping at (x_S, X_Z_i) for every training X_Z_i: mean (N, Dz) and variance (N,), normalised.

        The RBF factors over dimensions, k = s2 * e_S(x_S, X_S_j) * e_Z(X_Z_i, X_Z_j): the (N, N) e_Z is
        computed once, so a frame costs one product with K^-1 rather than N kernel rows."""
        z, s = self.z, self.shared_dim
        if self._ez is None:
            xz = self.x_z
            self._ez = np.exp(-0.5 * (((xz[:, None, :] - z.X[None, :, s:]) ** 2) * z.inv_l2[s:]).sum(axis=2))
        e_s = np.exp(-0.5 * (((np.asarray(x_sy)[:s] - z.X[:, :s]) ** 2) * z.inv_l2[:s]).sum(axis=1))
        ks = z.variance * self._ez * e_s[None, :]
        var = z.variance - ((ks @ z.Kinv) * ks).sum(axis=1) + z.noise
        return ks @ z.alpha, np.maximum(var, 1e-12)

    def log_transitions(self, scale: float) -> np.ndarray:
        """(N, N) log weights of going from training point i to j: a Gaussian around the dynamics' mean f(X_i)
        of variance ``scale`` x the median squared step of the training sequences; rows normalised."""
        f, _ = self.dyn.predict(self.X)
        step = np.median(((self.dyn_out - self.dyn_in) ** 2).sum(axis=1))
        s2 = scale * max(float(step), 1e-12)
        L = -0.5 * ((self.X[None, :, :] - f[:, None, :]) ** 2).sum(axis=2) / s2
        top = L.max(axis=1, keepdims=True)
        return L - (top + np.log(np.exp(L - top).sum(axis=1, keepdims=True)))

    def z_inputs(self, x: np.ndarray) -> np.ndarray:
        """(x_S, x_Z) of full latent points (M, q)."""
        return np.hstack([x[:, :self.shared_dim], x[:, self.sy:]])

    def frame(self, y: np.ndarray) -> "_Frame":
        return _Frame(self, (np.asarray(y, np.float64) - self.y_mean) / self.y_scale)


class _Frame:
    """-log p(y | x_S, x_Y) of one normalised feature vector under the Y mapping's predictive Gaussian, with its
    gradient: r2 = |y|^2 - 2 k.a + k^T G k (a = alpha y), v = s2 - k^T K^-1 k + noise, nll = r2 / 2v + D/2 log v."""

    def __init__(self, post: Posterior, yn: np.ndarray):
        self.post = post
        self.yn = yn
        both = post.alpha_and_y @ yn  # a = alpha y and Y_j . y in one pass over the (2N, D) matrix
        n = len(post.Yn)
        self.a, self._y_dot = both[:n], both[n:]
        self.yy = float(yn @ yn)
        self.scale = 1.0 / len(yn) if post.balance else 1.0

    def nearest(self) -> int:
        """The training frame whose features are nearest."""
        return int(np.argmin(self.post.Y_sq - 2.0 * self._y_dot))

    def nll(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The value and gradient at x (d,) (``kernels.nll``)."""
        m = self.post.y
        grad = np.empty(len(x))
        value = kernels.nll(np.asarray(x, np.float64), m.X, m.inv_l2, m.variance, m.noise, self.a, self.yy,
                            self.post.G_Kinv, float(len(self.yn)), grad)
        return value, grad

    def fit(self, x0: np.ndarray, *, steps: int, tolerance: float = 1e-6) -> np.ndarray:
        """argmin over (x_S, x_Y) of the nll (scaled by 1 / Dy when the views are balanced) from x0 (``kernels.bfgs``)."""
        m = self.post.y
        return kernels.bfgs(np.array(x0, np.float64), m.X, m.inv_l2, m.variance, m.noise, self.a, self.yy,
                            self.post.G_Kinv, float(len(self.yn)), float(self.scale), int(steps), float(tolerance))


@dataclass(frozen=True)
class Estimate:
    """One frame's pose estimate: the pose (Dz,) in its units, its variance (normalised units, mean over the
    pose's values) and the latent point (q,)."""

    pose: np.ndarray
    variance: float
    latent: np.ndarray


class Tracker:
    """Temporal inference without ground truth (beyond the seed, which names it as the missing piece): a
    point-mass filter whose points are the training latent points X_j.

    The learned GPDM carries the belief from frame to frame: from point i, the next latent point is
    expected at the dynamics' mean f(X_i), so the transition to point j has weight
    exp(-|X_j - f(X_i)|^2 / 2 s^2), with s^2 ``transition_scale`` times the median squared step of the
    training sequences (the GPDM's own predictive variance, ~1e-6 on these noise-free trajectories,
    would freeze the belief). Each frame's features then weigh the points by
    exp(-precision/2 * mean_d (y_d - Y_jd)^2) in normalised units. The estimate is the belief's mean of
    the pose mapping at the points (its variance: the mixture's), its latent point the belief's mean.

    Why not the continuous estimators: carrying x_Z by the dynamics alone from one optimised
    (x_S, x_Y) to the next (a dynamics-constrained optimisation) follows the noise-free dynamics open
    loop and drifted further from the truth than MAP on the test trials, and a particle filter or this
    filter weighing the points by the Y mapping's predictive likelihood (which smooths the features
    through 4 latent dimensions) did no better than MAP there, against far better with the training
    features themselves (scratch runs on the recorded trials, while choosing this design). The two
    constants were chosen on a trial of the training posture held out of a model fitted on its other
    trial, not on the test postures.
    """

    PRECISION = 30.0
    """weight of the mean squared normalised feature distance in a point's log likelihood"""
    TRANSITION_SCALE = 0.3
    """transition variance over the training sequences' median squared latent step"""

    def __init__(self, model: SharedGPLVM, *, precision: float = PRECISION, transition_scale: float = TRANSITION_SCALE):
        post = model.posterior()
        if post.dyn is None:
            raise ValueError("temporal inference needs a model fitted with dynamics (on sequences of two frames or more)")
        if not (precision > 0 and transition_scale > 0):
            raise ValueError(f"precision and transition_scale must be > 0, got {precision} and {transition_scale}")
        self.m = model
        self.precision = precision
        self._post = post
        self._log_t = post.log_transitions(transition_scale)
        self._log_belief: np.ndarray | None = None
        self.restarts = 0
        """frames where no point kept any weight, so the belief started again from the features alone"""

    def reset(self) -> None:
        self._log_belief = None

    def step(self, y: np.ndarray) -> Estimate:
        """The estimate of one more feature vector (Dy,)."""
        post = self._post
        yn = (np.asarray(y, np.float64) - post.y_mean) / post.y_scale
        log_e = -0.5 * self.precision * ((post.Yn - yn) ** 2).mean(axis=1)
        if self._log_belief is None:
            lb = log_e
        else:
            M = self._log_belief[:, None] + self._log_t  # from i (rows) to j (columns)
            top = M.max(axis=0)
            lb = top + np.log(np.exp(M - top).sum(axis=0)) + log_e
        if not np.isfinite(lb.max()):
            self.restarts += 1
            lb = log_e
        lb = lb - lb.max()
        self._log_belief = lb
        w = np.exp(lb)
        w /= w.sum()
        poses, var = post.z_train  # the pose mapping at the training points, normalised
        mean = w @ poses
        spread = float(w @ (var + ((poses - mean) ** 2).mean(axis=1)))
        return Estimate(mean * self.m.z_scale + self.m.z_mean, spread, w @ post.X)


# ---------------------------------------------------------------------- model files
FORMAT = "valet.shared_gplvm/1"


@dataclass
class ModelFile:
    """A trained model with what it was trained on: its feature kind and length, its pose view, its metrics."""

    model: SharedGPLVM
    kind: str
    """descriptor the model reads: "esf" or "vfh"."""
    pose: str
    """what it predicts: "topology" (12) or "markers" (36)"""
    metrics: dict[str, float]

    @property
    def feature_length(self) -> int:
        return int(self.model.Y.shape[1])

    def check_features(self, kind: str, length: int) -> None:
        """ValueError (one line) when features of ``kind`` and ``length`` are not what the model was trained on."""
        if kind != self.kind or length != self.feature_length:
            raise ValueError(f"the model reads {self.kind} features of length {self.feature_length}, got {kind} of length {length}")

    def save(self, path: Path) -> None:
        m = self.model
        torch.save({
            "format": FORMAT, "kind": self.kind, "pose": self.pose, "metrics": dict(self.metrics),
            "config": dataclasses.asdict(m.config), "sequences": list(m.sequences),
            "Y": torch.as_tensor(m.Y.numpy() * m.y_scale + m.y_mean), "Z": torch.as_tensor(m.Z.numpy() * m.z_scale + m.z_mean),
            "state": m.state_dict(),
        }, path)

    @classmethod
    def load(cls, path: Path) -> "ModelFile":
        """ValueError (one line) for a file that is not a model of this format."""
        try:
            data = torch.load(path, weights_only=True)  # tensors and plain values only: no code runs on load
        except Exception as exc:  # torch raises several types for a foreign or broken file
            raise ValueError(f"{path}: not a model file ({type(exc).__name__}: {str(exc)[:120]})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} model file")
        config = SharedGPLVMConfig(**data["config"])
        model = SharedGPLVM(data["Y"].numpy(), data["Z"].numpy(), config, sequences=tuple(data["sequences"]))
        model.load_state_dict(data["state"])
        return cls(model, str(data["kind"]), str(data["pose"]), {k: float(v) for k, v in data["metrics"].items()})
