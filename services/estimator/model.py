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
import torch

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
        ins, outs, firsts = [], [], []
        start = 0
        for length in self.sequences:
            seg = X[start:start + length]
            firsts.append(seg[:1])
            if length > 1:
                ins.append(seg[:-1])
                outs.append(seg[1:])
            start += length
        first = torch.cat(firsts)
        ll = -0.5 * (first ** 2).sum() - 0.5 * first.numel() * LOG_2PI
        if ins:
            Xin, Xout = torch.cat(ins), torch.cat(outs)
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
    @torch.no_grad()
    def _predict(self, p, Xtrain: torch.Tensor, V: torch.Tensor, Xnew: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        K = self._view_kernel(p, Xtrain) + (torch.exp(p["log_noise"]) + self.JITTER) * torch.eye(len(Xtrain), dtype=Xtrain.dtype)
        L = torch.linalg.cholesky(K)
        Ks = self._view_kernel(p, Xnew, Xtrain)
        mean = Ks @ torch.cholesky_solve(V, L)
        v = torch.cholesky_solve(Ks.T, L)
        var = torch.exp(p["log_variance"]) - (Ks * v.T).sum(dim=1) + torch.exp(p["log_noise"])
        return mean, var.clamp_min(1e-12)

    def predict_z(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pose mean (M, Dz) in the pose's units and its variance per point (M,) (normalised units) at latent points x (M, q)."""
        X = self.X.detach()
        _, xz = self.split(X)
        _, xz_new = self.split(torch.as_tensor(np.atleast_2d(x), dtype=torch.float64))
        mean, var = self._predict(self.z_kernel, xz, self.Z, xz_new)
        return mean.numpy() * self.z_scale + self.z_mean, var.numpy()

    def predict_y(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Feature mean (M, Dy) and variance per point (M,) at latent points x (M, q)."""
        X = self.X.detach()
        xy, _ = self.split(X)
        xy_new, _ = self.split(torch.as_tensor(np.atleast_2d(x), dtype=torch.float64))
        mean, var = self._predict(self.y_kernel, xy, self.Y, xy_new)
        return mean.numpy() * self.y_scale + self.y_mean, var.numpy()

    def relevance(self) -> dict[str, np.ndarray]:
        """Inverse lengthscales of each mapping over its inputs (ARD): a dimension a view ignores tends to 0."""
        with torch.no_grad():
            return {"y": torch.exp(-self.y_kernel["log_lengthscales"]).numpy(),
                    "z": torch.exp(-self.z_kernel["log_lengthscales"]).numpy()}

    # ------------------------------------------------------------------ inference (the seed's section III-D)
    def infer_shared(self, y: np.ndarray, *, steps: int = 50) -> np.ndarray:
        """(x_S, x_Y) for one feature vector y (Dy,): the Y mapping's predictive likelihood maximised from
        the training point whose features are nearest."""
        yn = torch.as_tensor((np.asarray(y, np.float64) - self.y_mean) / self.y_scale)
        post = self.y_posterior()
        x = post.xy[int(torch.argmin(((self.Y - yn) ** 2).sum(dim=1)))].clone().requires_grad_(True)
        opt = torch.optim.LBFGS([x], lr=1.0, max_iter=steps, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            nll = post.nll(x, yn)
            nll.backward()
            return nll

        opt.step(closure)
        return x.detach().numpy()

    def y_posterior(self) -> "_YPosterior":
        """The Y mapping's Cholesky and weights at the fitted point, computed once (fit() starts anew)."""
        if "y" not in self._cache:
            self._cache["y"] = _YPosterior(self)
        return self._cache["y"]

    def candidates_x_z(self) -> np.ndarray:
        """The training points' X_Z: the values the MAP and exhaustive estimates choose among."""
        c = self.config
        return self.X.detach().numpy()[:, c.shared_dim + c.private_y_dim:]

    def _full(self, x_sy: np.ndarray, x_z: np.ndarray) -> np.ndarray:
        x_z = np.atleast_2d(x_z)
        return np.hstack([np.repeat(x_sy[None], len(x_z), axis=0), x_z])

    def map_pose(self, x_sy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """MAP x_Z: of the training X_Z, the one where the pose mapping is most certain at (x_S, x_Z); (pose, variance)."""
        mean, var = self.predict_z(self._full(x_sy, self.candidates_x_z()))
        best = int(np.argmin(var))
        return mean[best], var[best]

    def exhaustive_pose(self, x_sy: np.ndarray, z_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The seed's lower bound: the training X_Z whose pose is nearest the ground truth (evaluation only)."""
        mean, var = self.predict_z(self._full(x_sy, self.candidates_x_z()))
        best = int(np.argmin(((mean - np.asarray(z_true)) ** 2).sum(axis=1)))
        return mean[best], var[best]

    # ------------------------------------------------------------------ temporal inference (beyond the seed)
    def _dyn_kernel(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        d = self.dyn
        return ard_rbf(a, b, d["log_variance"], d["log_lengthscales"]) + torch.exp(d["log_linear"]) * a @ b.T

    @torch.no_grad()
    def predict_next(self, x: np.ndarray) -> tuple[np.ndarray, float]:
        """The dynamics' prediction of the next latent point from ``x`` (q,): mean (q,) and variance."""
        if not self.config.dynamics:
            raise ValueError("predict_next: the model was fitted without dynamics")
        if "dyn" not in self._cache:  # per frame of the tracker: the Cholesky once, not every frame
            ins, outs = [], []
            start = 0
            X = self.X.detach()
            for length in self.sequences:
                if length > 1:
                    ins.append(X[start:start + length - 1])
                    outs.append(X[start + 1:start + length])
                start += length
            Xin = torch.cat(ins)
            K = self._dyn_kernel(Xin, Xin) + (torch.exp(self.dyn["log_noise"]) + self.JITTER) * torch.eye(len(Xin), dtype=X.dtype)
            L = torch.linalg.cholesky(K)
            self._cache["dyn"] = (Xin, L, torch.cholesky_solve(torch.cat(outs), L))
        Xin, L, beta = self._cache["dyn"]
        k = self._dyn_kernel
        xt = torch.as_tensor(np.asarray(x, np.float64))[None]
        ks = k(xt, Xin)
        mean = ks @ beta
        var = k(xt, xt)[0, 0] - (ks @ torch.cholesky_solve(ks.T, L))[0, 0] + torch.exp(self.dyn["log_noise"])
        return mean[0].numpy(), float(var.clamp_min(1e-9))

    def track(self, features: np.ndarray, *, steps: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses of a sequence of feature vectors (T, Dy) without ground truth (:class:`Tracker`): poses (T, Dz),
        their variances (T,) and the latent path (T, q)."""
        tracker = Tracker(self, steps=steps)
        path = np.asarray([tracker.step(y) for y in np.atleast_2d(features)])
        poses, var = self.predict_z(path)
        return poses, var, path


class _YPosterior:
    """The Y mapping at the fitted point, detached: its training inputs, Cholesky and weights."""

    def __init__(self, model: SharedGPLVM):
        self.p = {k: v.detach() for k, v in model.y_kernel.items()}
        self.xy, _ = model.split(model.X.detach())
        K = model._view_kernel(self.p, self.xy) + (torch.exp(self.p["log_noise"]) + model.JITTER) * torch.eye(len(self.xy), dtype=self.xy.dtype)
        self.L = torch.linalg.cholesky(K)
        self.alpha = torch.cholesky_solve(model.Y, self.L)
        self._kernel = model._view_kernel

    def nll(self, x_sy: torch.Tensor, yn: torch.Tensor) -> torch.Tensor:
        """-log p(yn | x_sy) (normalised features) under the predictive Gaussian, up to a constant."""
        ks = self._kernel(self.p, x_sy[None], self.xy)
        mean = (ks @ self.alpha)[0]
        var = torch.exp(self.p["log_variance"]) - (ks @ torch.cholesky_solve(ks.T, self.L))[0, 0] + torch.exp(self.p["log_noise"])
        var = var.clamp_min(1e-9)
        return 0.5 * ((yn - mean) ** 2).sum() / var + 0.5 * len(yn) * torch.log(var)


class Tracker:
    """Temporal inference, frame by frame: each latent point maximises the features' likelihood under the Y
    mapping plus the dynamics' prediction from the previous point, which alone carries X_Z (the features say
    nothing of it); the first frame (or the first after :meth:`reset`) starts at the training point whose
    features are nearest."""

    def __init__(self, model: SharedGPLVM, *, steps: int = 20):
        if not model.config.dynamics:
            raise ValueError("temporal inference needs a model fitted with dynamics")
        self.m = model
        self.steps = steps
        self._post = model.y_posterior()
        self.prev: np.ndarray | None = None

    def reset(self) -> None:
        self.prev = None

    def step(self, y: np.ndarray) -> np.ndarray:
        """The latent point (q,) of one more feature vector (Dy,)."""
        m, post = self.m, self._post
        yn = torch.as_tensor((np.asarray(y, np.float64) - m.y_mean) / m.y_scale)
        if self.prev is None:
            guess = m.X.detach()[int(torch.argmin(((m.Y - yn) ** 2).sum(dim=1)))].numpy()
            prior_mean, prior_var = guess, 1.0
        else:
            prior_mean, prior_var = m.predict_next(self.prev)
            guess = prior_mean
        x = torch.as_tensor(guess.copy()).requires_grad_(True)
        mu = torch.as_tensor(prior_mean)
        sy = len(post.xy[0])
        scale = 1.0 / len(yn) if m.config.balance_views else 1.0
        opt = torch.optim.LBFGS([x], lr=1.0, max_iter=self.steps, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            nll = scale * post.nll(x[:sy], yn) + 0.5 * ((x - mu) ** 2).sum() / prior_var
            nll.backward()
            return nll

        opt.step(closure)
        self.prev = x.detach().numpy()
        return self.prev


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
