"""Latent spaces of joint trajectories: joint vectors Y (N, D) in -> latent points (N, q), an encoder of new joint
vectors and a decoder from latent points back to joint space out.

Koganti et al., NIPS 2016 workshop (slides 8-13): a robot's 14-D joint trajectories of clothing assistance live
near a low-dimensional manifold; the slides compare the reconstruction error of three latent spaces of them,
PCA, the GP-LVM (Lawrence 2005) and the Bayesian GP-LVM (Titsias & Lawrence, AISTATS 2010), whose ARD kernel
k(x, x') = s2 exp(-1/2 sum_q w_q (x_q - x'_q)^2) chooses the dimensionality. All three share one shape:

    model = BayesianGPLVM(q=5).fit(Y)     # Y (N, D) joint vectors, radians
    X = model.encode(Y_new)               # (M, D) -> (M, q); one vector (D,) -> (q,)
    Y_hat = model.decode(X)               # (M, q) -> (M, D), joint units
    reconstruction_rms(model, Y_new)      # RMS of decode(encode(Y_new)) - Y_new

Y is centred on its column means (the GPs have zero mean) and otherwise kept in its units. Fitting runs in
PyTorch, float64, by scipy's L-BFGS-B on autograd's gradients; encoding a new point runs outside torch, with
hand-derived gradients (checked against autograd in tests/unit/test_latent.py): at these sizes torch's
per-operation overhead would dominate the few milliseconds a point may take. The Bayesian GP-LVM's bound is
GPy 1.15's (``GPy.models.BayesianGPLVM`` with ``VarDTC``: the same value and gradients for the same parameters,
tested); its fit time, bound and encoding time beside GPy's: ``python benchmarks/latent.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import scipy.optimize
import torch

LOG_2PI = math.log(2.0 * math.pi)
NOISE_FLOOR = 1e-6
"""added to every noise variance: an almost noise-free trajectory would otherwise drive it to 0 and the fit into
ill-conditioned Gram matrices (GPy floors it at 1e-8 in the bound and 1e-6 when it infers a new point)"""
JITTER = 1e-8
"""added to the diagonal of K(Z, Z) and K(X, X) before the Cholesky (GPy's VarDTC adds the same 1e-8)"""


# ---------------------------------------------------------------------- input checks
def _int_arg(value, name: str, *, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name}: must be an integer >= {low}, got {value!r}")
    return int(value)


def _array(value, name: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be an array of numbers, got {type(value).__name__}") from None
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: must be finite (found NaN or inf)")
    return a


def _training_data(Y, q: int) -> np.ndarray:
    """Y as an (N, D) float64 array of finite values with q <= D and q < N; ValueError naming Y or q otherwise."""
    Y = _array(Y, "Y")
    if Y.ndim != 2 or Y.shape[0] < 2 or Y.shape[1] < 1:
        raise ValueError(f"Y: must be an (N, D) array with N >= 2, got shape {Y.shape}")
    n, d = Y.shape
    if q > d:
        raise ValueError(f"q: the latent dimension ({q}) must be <= the data's dimension D = {d}")
    if q >= n:
        raise ValueError(f"q: the latent dimension ({q}) must be < the number of points N = {n}")
    if not (Y.std(axis=0) > 0.0).any():
        raise ValueError("Y: all rows are equal (nothing varies to find a latent space of)")
    return Y


def _rows(value, name: str, width: int) -> tuple[np.ndarray, bool]:
    """(M, width) rows of ``value`` given as (width,) or (M, width), and whether it was one row."""
    a = _array(value, name)
    if a.ndim == 1 and a.shape[0] == width:
        return a[None, :], True
    if a.ndim == 2 and a.shape[1] == width:
        return a, False
    raise ValueError(f"{name}: must have shape ({width},) or (M, {width}), got {a.shape}")


def _pca(Yc: np.ndarray, q: int) -> tuple[np.ndarray, np.ndarray]:
    """The first q principal scores of centred Yc scaled to unit variance (GPy's initialisation) and the fraction
    of the variance each component explains, normalised so that the largest is 1."""
    u, s, _ = np.linalg.svd(Yc, full_matrices=False)
    scores = u[:, :q] * s[:q]
    scores = scores / np.maximum(scores.std(axis=0), 1e-12)
    frac = s[:q] ** 2
    return scores, np.maximum(frac / frac[0], 1e-6)


def reconstruction_rms(model, Y) -> float:
    """RMS over the points and dimensions of ``model.decode(model.encode(Y)) - Y``, in Y's units."""
    Y = _array(Y, "Y")
    return float(np.sqrt(np.mean((model.decode(model.encode(Y)) - Y) ** 2)))


class _Fitted:
    """What the three models share: the data's centring, and a refusal to encode or decode before fit()."""

    q: int
    y_mean: np.ndarray | None = None
    """(D,) column means of the training data"""

    def _require_fit(self) -> None:
        if self.y_mean is None:
            raise RuntimeError(f"{type(self).__name__}: call fit(Y) first")

    @property
    def output_dim(self) -> int:
        self._require_fit()
        return int(self.y_mean.shape[0])


# ---------------------------------------------------------------------- PCA
class PCA(_Fitted):
    """Principal component analysis: the q directions of largest variance; the linear baseline of the slides."""

    def __init__(self, q: int):
        self.q = _int_arg(q, "q", low=1)
        self.components: np.ndarray | None = None
        """(q, D) orthonormal principal directions"""
        self.explained: np.ndarray | None = None
        """(q,) fraction of the training variance along each direction"""

    def fit(self, Y) -> "PCA":
        Y = _training_data(Y, self.q)
        self.y_mean = Y.mean(axis=0)
        _, s, vt = np.linalg.svd(Y - self.y_mean, full_matrices=False)
        self.components = vt[: self.q]
        self.explained = s[: self.q] ** 2 / max(float((s ** 2).sum()), 1e-300)
        return self

    def encode(self, Y) -> np.ndarray:
        """(M, q) projections of joint vectors (M, D); (D,) -> (q,)."""
        self._require_fit()
        Y, one = _rows(Y, "Y", self.output_dim)
        X = (Y - self.y_mean) @ self.components.T
        return X[0] if one else X

    def decode(self, X) -> np.ndarray:
        """(M, D) joint vectors of latent points (M, q); (q,) -> (D,)."""
        self._require_fit()
        X, one = _rows(X, "X", self.q)
        Y = X @ self.components + self.y_mean
        return Y[0] if one else Y


# ---------------------------------------------------------------------- torch pieces
def ard_rbf(A: torch.Tensor, B: torch.Tensor, variance: torch.Tensor, lengthscales: torch.Tensor) -> torch.Tensor:
    """k(a, b) = variance * exp(-1/2 sum_q ((a_q - b_q) / l_q)^2), (n, m)."""
    a, b = A / lengthscales, B / lengthscales
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return variance * torch.exp(-0.5 * d2.clamp_min(0.0))


def _cholesky(K: torch.Tensor) -> torch.Tensor:
    """Lower Cholesky factor of K; where K has lost positive definiteness (a trial point of the line search with
    inducing inputs on top of each other), with jitter of 1e-6 x its mean diagonal, ten times more on each of
    five tries (GPy's jitchol does the same)."""
    L, info = torch.linalg.cholesky_ex(K)
    if int(info) == 0:
        return L
    jitter = 1e-6 * float(torch.diagonal(K).mean().detach())
    eye = torch.eye(K.shape[0], dtype=K.dtype)
    for _ in range(5):
        if not math.isfinite(jitter) or jitter <= 0.0:
            break
        L, info = torch.linalg.cholesky_ex(K + jitter * eye)
        if int(info) == 0:
            return L
        jitter *= 10.0
    raise ArithmeticError("a Gram matrix is not positive definite, even with jitter")


@dataclass(frozen=True)
class FitReport:
    """How an L-BFGS fit ended."""

    objective: float
    """the objective maximised (a log likelihood or bound), at the end"""
    evaluations: int
    """objective and gradient evaluations"""
    iterations: int
    """L-BFGS iterations"""
    message: str
    """scipy's reason for stopping"""
    history: tuple[float, ...]
    """the objective after each iteration"""


def _lbfgs(params: list[torch.Tensor], objective, *, evaluations: int) -> FitReport:
    """Maximise objective() (a torch scalar) over params by scipy's L-BFGS-B on autograd's gradients, with GPy's
    budget and stopping rule (paramz's opt_lbfgsb: at most ``evaluations`` evaluations and iterations, factr 1e7,
    pgtol 1e-5 on the unscaled objective), so that a fit of ours and of GPy stop on the same terms."""
    sizes = [p.numel() for p in params]

    def load(x: np.ndarray) -> None:
        with torch.no_grad():
            for p, chunk in zip(params, np.split(x, np.cumsum(sizes)[:-1])):
                p.copy_(torch.from_numpy(chunk).view_as(p))

    def f(x: np.ndarray) -> tuple[float, np.ndarray]:
        load(x)
        for p in params:
            p.grad = None
        loss = -objective()
        loss.backward()
        return float(loss.detach()), np.concatenate([p.grad.numpy().ravel() for p in params])

    history: list[float] = []

    def step(intermediate_result) -> None:  # scipy passes the iterate by this parameter name
        history.append(-float(intermediate_result.fun))

    x0 = np.concatenate([p.detach().numpy().ravel() for p in params])
    res = scipy.optimize.minimize(f, x0, jac=True, method="L-BFGS-B", callback=step,
                                  options={"maxiter": evaluations, "maxfun": evaluations, "ftol": 1e7 * np.finfo(float).eps,
                                           "gtol": 1e-5})
    load(res.x)
    return FitReport(-float(res.fun), int(res.nfev), int(res.nit), str(res.message), tuple(history))


def _minimise(fun, x0: np.ndarray, *, steps: int) -> np.ndarray:
    """argmin of fun (value, gradient) from x0 by scipy's L-BFGS-B (GPy's optimiser for a new point)."""
    res = scipy.optimize.minimize(fun, x0, jac=True, method="L-BFGS-B", options={"maxiter": steps})
    return res.x


# ---------------------------------------------------------------------- GP-LVM
class GPLVM(_Fitted):
    """GP-LVM (Lawrence 2005) with point estimates: the latent points X (N, q) and the ARD RBF hyper-parameters
    maximise the log marginal likelihood log N(Y | 0, K(X, X) + noise I), by L-BFGS from PCA (scaled to unit
    variance). The decoder is the GP's posterior mean; a new point is encoded by maximising its expected
    likelihood under the GP over its latent point, from the latent point of the nearest training vector.

    No prior on X (GPy's GPLVM has none either): with ARD lengthscales, a unit Gaussian prior has no maximum,
    since shrinking X and the lengthscales together leaves the likelihood as it is and raises the prior (on
    the tests' plane it drew the latent spread from 0.97 to 0.24 in 1000 evaluations, and on towards 0; without
    it the spread stays near 1)."""

    def __init__(self, q: int, *, evaluations: int = 1000, seed: int = 0):
        self.q = _int_arg(q, "q", low=1)
        self.evaluations = _int_arg(evaluations, "evaluations", low=1)
        """L-BFGS budget: objective evaluations (and iterations) at most"""
        self.seed = seed
        self.report: FitReport | None = None
        """how the last fit ended"""

    def fit(self, Y) -> "GPLVM":
        Y = _training_data(Y, self.q)
        self.y_mean = Y.mean(axis=0)
        Yc = Y - self.y_mean
        self._Yc = torch.as_tensor(Yc)
        x0, frac = _pca(Yc, self.q)
        x0 = x0 + 1e-3 * np.random.default_rng(self.seed).standard_normal(x0.shape)  # break ties of equal points
        var = float(Yc.var())
        self._X = torch.tensor(x0, requires_grad=True)
        self._log_variance = torch.tensor(math.log(var), dtype=torch.float64, requires_grad=True)
        self._log_lengthscales = torch.tensor(np.log(1.0 / np.sqrt(frac)), requires_grad=True)
        self._log_noise = torch.tensor(math.log(0.01 * var), dtype=torch.float64, requires_grad=True)
        params = [self._X, self._log_variance, self._log_lengthscales, self._log_noise]
        self.report = _lbfgs(params, self._objective, evaluations=self.evaluations)
        self._prepare()
        return self

    def _kernel(self):
        return torch.exp(self._log_variance), torch.exp(self._log_lengthscales), torch.exp(self._log_noise) + NOISE_FLOOR

    def _objective(self) -> torch.Tensor:
        """log N(Y | 0, K + noise I), summed over Y's columns."""
        X, Y = self._X, self._Yc
        n, d = Y.shape
        variance, ls, noise = self._kernel()
        K = ard_rbf(X, X, variance, ls) + (noise + JITTER) * torch.eye(n, dtype=X.dtype)
        L = _cholesky(K)
        alpha = torch.cholesky_solve(Y, L)
        ll = -0.5 * (Y * alpha).sum() - d * torch.log(torch.diagonal(L)).sum() - 0.5 * n * d * LOG_2PI
        return ll

    def log_likelihood(self) -> float:
        """The log marginal likelihood at the current parameters."""
        self._require_fit()
        with torch.no_grad():
            return float(self._objective())

    @torch.no_grad()
    def _prepare(self) -> None:
        """The posterior in numpy for encode/decode: alpha = K^-1 Y, K^-1, and the kernel's values."""
        variance, ls, noise = self._kernel()
        self.variance, self.noise = float(variance), float(noise)
        self.lengthscales = ls.numpy().copy()
        self.latent = self._X.detach().numpy().copy()
        """(N, q) the training points' latent points"""
        n = len(self.latent)
        K = ard_rbf(self._X, self._X, variance, ls) + (noise + JITTER) * torch.eye(n, dtype=torch.float64)
        L = _cholesky(K)
        self._alpha = torch.cholesky_solve(self._Yc, L).numpy()
        self._Kinv = torch.cholesky_inverse(L).numpy()
        self._Y_train = self._Yc.numpy()

    def relevance(self) -> np.ndarray:
        """(q,) ARD weights variance / lengthscale^2 (GPy's input sensitivity)."""
        self._require_fit()
        return self.variance / self.lengthscales ** 2

    def _k(self, X: np.ndarray) -> np.ndarray:
        d2 = (((X[:, None, :] - self.latent[None]) / self.lengthscales) ** 2).sum(axis=2)
        return self.variance * np.exp(-0.5 * d2)

    def decode(self, X) -> np.ndarray:
        """(M, D) posterior mean joint vectors at latent points (M, q); (q,) -> (D,)."""
        self._require_fit()
        X, one = _rows(X, "X", self.q)
        Y = self._k(X) @ self._alpha + self.y_mean
        return Y[0] if one else Y

    def _encoding_objective(self, x: np.ndarray, yc: np.ndarray) -> tuple[float, np.ndarray]:
        """Minus the expected log likelihood of a centred y under the GP's posterior at x, up to a constant, and its
        gradient in x: (|y - m(x)|^2 + D var_f(x)) / 2 noise, with m = k alpha and var_f = s2 - k^T (K + noise I)^-1 k
        (GPy's InferenceX for a GP without uncertain inputs).

        Not the predictive likelihood log N(y | m, (var_f + noise) I): that one rewards variance where the residual
        is large, and on the held-out points of the tests its search left the nearest training point for worse
        reconstructions at a lower value (3 of 50 points at 10x the noise, RMS 2.5x the noise, against 1.1x here)."""
        diff = x[None, :] - self.latent  # (N, q)
        k = self.variance * np.exp(-0.5 * ((diff / self.lengthscales) ** 2).sum(axis=1))
        r = yc - k @ self._alpha
        Kk = self._Kinv @ k
        d = len(yc)
        value = 0.5 * (r @ r + d * (self.variance - k @ Kk)) / self.noise
        dk = -(self._alpha @ r + d * Kk) / self.noise  # d value / d k
        grad = -((dk * k) @ diff) / self.lengthscales ** 2  # dk_j / dx = -k_j (x - X_j) / l^2
        return float(value), grad

    def encode(self, Y, *, steps: int = 100) -> np.ndarray:
        """(M, q) latent points of joint vectors (M, D), each maximising its expected likelihood under the GP
        (:meth:`_encoding_objective`) by L-BFGS from the latent point of the nearest training vector; (D,) -> (q,)."""
        self._require_fit()
        Y, one = _rows(Y, "Y", self.output_dim)
        out = np.empty((len(Y), self.q))
        for i, y in enumerate(Y - self.y_mean):
            start = self.latent[int(np.argmin(((self._Y_train - y) ** 2).sum(axis=1)))]
            out[i] = _minimise(lambda x: self._encoding_objective(x, y), start.copy(), steps=steps)
        return out[0] if one else out


# ---------------------------------------------------------------------- Bayesian GP-LVM
# One new point's q(x*) is searched in compiled code: at M = 30 inducing points an evaluation of its bound is a
# few thousand operations, so numpy's per-call overhead dominated (tens of evaluations a point,
# where the goal is 5 ms a point; benchmarks/latent.py gives the time now).
@numba.njit(cache=True)
def _point_objective(theta, Z, l2, a, variance, zbar, weight, psi0_term, grad):
    """Minus the bound's terms of one extra point, at theta = (mu, log S) (2q,), with its gradient into ``grad``:
    -(a . psi1 + sum_p weight_p e_p + psi0_term - KL), where psi1_m = s2 c1 exp(-1/2 sum_q (mu - z_m)^2 r1),
    e_p = c2 exp(-sum_q (mu - zbar_p)^2 r2) (psi2 of the pair p without its y-free factor, folded into weight),
    r1 = 1/(l2 + S), r2 = 1/(l2 + 2S), c1 = prod (1 + S/l2)^-1/2, c2 = prod (1 + 2S/l2)^-1/2,
    KL = 1/2 sum (mu^2 + S - log S - 1)."""
    q = Z.shape[1]
    S = np.empty(q)
    r1 = np.empty(q)
    r2 = np.empty(q)
    c1 = 1.0
    c2 = 1.0
    for k in range(q):
        S[k] = math.exp(theta[q + k])
        r1[k] = 1.0 / (l2[k] + S[k])
        r2[k] = 1.0 / (l2[k] + 2.0 * S[k])
        c1 /= math.sqrt(1.0 + S[k] / l2[k])
        c2 /= math.sqrt(1.0 + 2.0 * S[k] / l2[k])
    g_mu = np.zeros(q)  # d bound / d mu
    g_S = np.zeros(q)  # d bound / d S
    u = np.empty(q)
    s1 = 0.0
    for m in range(Z.shape[0]):
        e = 0.0
        for k in range(q):
            u[k] = (theta[k] - Z[m, k]) * r1[k]  # (mu - z) / (l2 + S)
            e += u[k] * (theta[k] - Z[m, k])
        w = a[m] * variance * c1 * math.exp(-0.5 * e)
        s1 += w
        for k in range(q):
            g_mu[k] -= w * u[k]
            g_S[k] += 0.5 * w * u[k] * u[k]
    s2 = 0.0
    for p in range(zbar.shape[0]):
        e = 0.0
        for k in range(q):
            u[k] = (theta[k] - zbar[p, k]) * r2[k]
            e += u[k] * (theta[k] - zbar[p, k])
        w = weight[p] * c2 * math.exp(-e)
        s2 += w
        for k in range(q):
            g_mu[k] -= 2.0 * w * u[k]
            g_S[k] += 2.0 * w * u[k] * u[k]
    kl = 0.0
    for k in range(q):
        mu = theta[k]
        kl += 0.5 * (mu * mu + S[k] - theta[q + k] - 1.0)
        g_S[k] += -0.5 * s1 * r1[k] - s2 * r2[k] - 0.5 * (1.0 - 1.0 / S[k])
        grad[k] = -(g_mu[k] - mu)
        grad[q + k] = -g_S[k] * S[k]  # d / d log S
    return -(s1 + s2 + psi0_term - kl)


@numba.njit(cache=True)
def _spd_inverse(A, out):
    """out = A^-1 for a symmetric A by its Cholesky factor; False (out undefined) where A is not positive definite.
    Loops rather than np.linalg: at 2q <= 20 unknowns they cost nothing, and LAPACK's bindings took numba
    seconds to compile, the first time a process ran the encoder without a cache."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            if i == j:
                if not v > 0.0:
                    return False
                L[i, i] = math.sqrt(v)
            else:
                L[i, j] = v / L[j, j]
    for c in range(n):  # solve L L^T x = e_c, column by column
        for i in range(n):
            v = 1.0 if i == c else 0.0
            for k in range(i):
                v -= L[i, k] * out[k, c]
            out[i, c] = v / L[i, i]
        for i in range(n - 1, -1, -1):
            v = out[i, c]
            for k in range(i + 1, n):
                v -= L[k, i] * out[k, c]
            out[i, c] = v / L[i, i]
    return True


@numba.njit(cache=True)
def _point_bfgs(theta0, Z, l2, a, variance, zbar, weight, psi0_term, steps):
    """argmin of :func:`_point_objective` from theta0: BFGS with a backtracking (Armijo) line search and steps of at
    most unit length (latent units, and a factor e in S); stops on a relative change below 1e-12, a gradient
    below 1e-8 (relative to the objective) or after ``steps`` iterations.

    Element loops throughout, no slice assignments or np.eye: at 2q unknowns they cost nothing to run, and those
    constructs took numba seconds to compile (the first encoding in a process without the cache)."""
    n = theta0.shape[0]
    x = theta0.copy()
    xn = np.empty(n)
    g = np.empty(n)
    gn = np.empty(n)
    p = np.empty(n)
    Hy = np.empty(n)
    f = _point_objective(x, Z, l2, a, variance, zbar, weight, psi0_term, g)
    # The bound is far steeper in mu than in log S (its curvature grows with beta = 1 / noise): from an identity
    # start BFGS learnt that over tens of iterations, so the inverse Hessian starts from forward differences of
    # the gradient (2q evaluations), where that is positive definite.
    Hf = np.empty((n, n))
    for k in range(n):
        h = 1e-6 * max(1.0, abs(x[k]))
        for i in range(n):
            xn[i] = x[i]
        xn[k] += h
        _point_objective(xn, Z, l2, a, variance, zbar, weight, psi0_term, gn)
        for i in range(n):
            Hf[i, k] = (gn[i] - g[i]) / h
    for i in range(n):
        for j in range(i):
            v = 0.5 * (Hf[i, j] + Hf[j, i])
            Hf[i, j] = v
            Hf[j, i] = v
    H = np.zeros((n, n))
    first = not _spd_inverse(Hf, H)
    if first:
        _scaled_identity(H, 1.0)
    for _ in range(steps):
        slope = 0.0
        for i in range(n):
            v = 0.0
            for j in range(n):
                v -= H[i, j] * g[j]
            p[i] = v
            slope += g[i] * v
        if slope >= 0.0:  # not a descent direction: start the curvature again
            _scaled_identity(H, 1.0)
            slope = 0.0
            for i in range(n):
                p[i] = -g[i]
                slope -= g[i] * g[i]
        norm = 0.0
        for i in range(n):
            norm += p[i] * p[i]
        t = min(1.0, 1.0 / max(math.sqrt(norm), 1e-300))
        while True:
            for i in range(n):
                xn[i] = x[i] + t * p[i]
            fn = _point_objective(xn, Z, l2, a, variance, zbar, weight, psi0_term, gn)
            if fn <= f + 1e-4 * t * slope or t < 1e-12:
                break
            t *= 0.5
        if not fn <= f:
            break
        converged = f - fn <= 1e-12 * max(1.0, abs(f))
        sy = 0.0
        yy = 0.0
        biggest = 0.0
        for i in range(n):
            step, dg = xn[i] - x[i], gn[i] - g[i]
            p[i] = step  # p, Hy: the step s and the change of gradient y from here on
            Hy[i] = dg
            sy += step * dg
            yy += dg * dg
            x[i] = xn[i]
            g[i] = gn[i]
            biggest = max(biggest, abs(g[i]))
        f = fn
        if sy > 1e-300:
            if first:  # scale the first inverse Hessian to the curvature seen
                _scaled_identity(H, sy / yy)
                first = False
            # the BFGS update of the inverse Hessian, (I - rho s y^T) H (I - rho y s^T) + rho s s^T, expanded
            for i in range(n):
                v = 0.0
                for j in range(n):
                    v += H[i, j] * Hy[j]
                xn[i] = v  # H y
            yHy = 0.0
            for i in range(n):
                yHy += Hy[i] * xn[i]
            c = (sy + yHy) / (sy * sy)
            for i in range(n):
                for j in range(n):
                    H[i, j] += c * p[i] * p[j] - (xn[i] * p[j] + p[i] * xn[j]) / sy
        if converged or biggest <= 1e-8 * max(1.0, abs(f)):
            break
    return x


@numba.njit(cache=True)
def _scaled_identity(H, scale):
    n = H.shape[0]
    for i in range(n):
        for j in range(n):
            H[i, j] = scale if i == j else 0.0


@dataclass(frozen=True)
class BGPLVMParameters:
    """The parameters of a Bayesian GP-LVM in their natural units (what GPy's model holds)."""

    mean: np.ndarray
    """(N, q) means of q(X)"""
    variance: np.ndarray
    """(N, q) diagonal variances of q(X)"""
    inducing: np.ndarray
    """(M, q) inducing inputs Z"""
    kernel_variance: float
    """s2 of the ARD RBF kernel, in Y's units squared"""
    lengthscales: np.ndarray
    """(q,) ARD lengthscales, latent units"""
    noise: float
    """Gaussian noise variance, Y's units squared (NOISE_FLOOR included)"""


class _ExpSum(torch.autograd.Function):
    """s = sum_n exp(G @ H)[n, :] for G (N, k), H (k, P), with the backward written out: dG = E (H * ds)^T and
    dH = (G^T E) * ds, two products with E = exp(G H) where autograd would first form the (N, P) product of E
    with ds broadcast along N (a slow expanded operand, most of an evaluation's backward at N = 400, P = 465)."""

    @staticmethod
    def forward(ctx, G: torch.Tensor, H: torch.Tensor) -> torch.Tensor:
        E = torch.exp(G @ H)
        ctx.save_for_backward(G, H, E)
        return E.sum(0)

    @staticmethod
    def backward(ctx, ds: torch.Tensor):
        G, H, E = ctx.saved_tensors
        return E @ (H * ds).T, (G.T @ E) * ds


def psi_statistics(variance: torch.Tensor, lengthscales: torch.Tensor, Z: torch.Tensor, mu: torch.Tensor,
                   S: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The ARD RBF kernel's expectations under q(X) = prod_n N(mu_n, diag S_n) (Titsias & Lawrence 2010, eq. 15;
    GPy's rbf_psi_comp): psi0 = sum_n <k(x_n, x_n)> (scalar), psi1[n, m] = <k(x_n, z_m)> (N, M) and
    psi2 = sum_n <k(z, x_n) k(x_n, z)> (M, M), with

        psi1 = s2 prod_q (1 + S/l2)^-1/2 exp(-(mu - z)^2 / 2(l2 + S)),
        psi2 = s2^2 prod_q (1 + 2S/l2)^-1/2 exp(-(z - z')^2 / 4 l2 - (mu - (z + z')/2)^2 / (l2 + 2S)).

    The squares are expanded so that the sums over q are matrix products, and psi2 is computed on the pairs
    m <= m' only (it is symmetric): its exponent is one (N, 2q + 1) x (2q + 1, M(M+1)/2) product, where an
    (N, M, M, q) array would cost about three times as long (forward and backward, N = 400, M = 30, q = 3)."""
    n, q = mu.shape
    m = Z.shape[0]
    l2 = lengthscales ** 2
    psi0 = n * variance
    d1 = S + l2
    e1 = -0.5 * torch.log1p(S / l2).sum(1) - 0.5 * (mu * mu / d1).sum(1)  # (N,)
    psi1 = variance * torch.exp(e1[:, None] + (mu / d1) @ Z.T - 0.5 * (1.0 / d1) @ (Z * Z).T)
    i, j = torch.triu_indices(m, m)
    zbar = 0.5 * (Z[i] + Z[j])  # (P, q), P = M(M+1)/2 pairs
    dz = ((Z[i] - Z[j]) ** 2 / l2).sum(1)  # (P,)
    d2 = l2 + 2.0 * S
    e2 = -0.5 * torch.log1p(2.0 * S / l2).sum(1) - (mu * mu / d2).sum(1)  # (N,)
    G = torch.cat([2.0 * mu / d2, -1.0 / d2, e2[:, None]], dim=1)  # (N, 2q + 1)
    H = torch.cat([zbar, zbar * zbar, torch.ones(len(zbar), 1, dtype=Z.dtype)], dim=1).T  # (2q + 1, P)
    pairs = variance ** 2 * torch.exp(-0.25 * dz) * _ExpSum.apply(G, H)  # (P,)
    upper = torch.zeros(m, m, dtype=Z.dtype).index_put((i, j), pairs)
    psi2 = upper + upper.T - torch.diag(torch.diagonal(upper))
    return psi0, psi1, psi2


class BayesianGPLVM(_Fitted):
    """Bayesian GP-LVM (Titsias & Lawrence, AISTATS 2010): q(X) = prod_n N(mu_n, diag S_n) against a unit Gaussian
    prior, ``inducing`` inducing inputs Z and an ARD RBF kernel, fitted by maximising the collapsed variational
    bound (:meth:`elbo`) over all of them and the noise with L-BFGS. ARD weights of latent dimensions the data do
    not need fall towards 0 (:meth:`relevance`). The decoder is the posterior mean through the inducing outputs,
    k(x, Z) (K_ZZ + beta Psi2)^-1 beta Psi1^T Y; a new point is encoded by maximising the bound's terms of one
    extra point over its q(x*) = N(mu*, diag S*) from the nearest training point's q(x) (GPy's ``infer_newX``).

    Initialisation (after GPy's): mu from PCA scaled to unit variance, S = 0.05, Z a seeded subset of mu,
    lengthscales sqrt(first component's variance / each component's) (GPy: without the square root), kernel
    variance the data's variance and noise 1% of it."""

    S_INIT = 0.05
    """initial variance of every q(x_n) (GPy draws it from U(0, 0.1))"""

    def __init__(self, q: int, inducing: int = 30, *, evaluations: int = 1000, seed: int = 0):
        self.q = _int_arg(q, "q", low=1)
        self.inducing = _int_arg(inducing, "inducing", low=1)
        self.evaluations = _int_arg(evaluations, "evaluations", low=1)
        """L-BFGS budget: bound evaluations (and iterations) at most, GPy's optimize(max_iters=1000) by default"""
        self.seed = seed
        self.report: FitReport | None = None
        """how the last optimise() ended"""

    # ------------------------------------------------------------------ fitting
    def initialise(self, Y) -> "BayesianGPLVM":
        """Take the data and set the starting parameters (fit() does this first); :meth:`parameters` reads them."""
        Y = _training_data(Y, self.q)
        n = len(Y)
        if self.inducing > n:
            raise ValueError(f"inducing: {self.inducing} inducing points need at least as many data points, got N = {n}")
        self.y_mean = Y.mean(axis=0)
        Yc = Y - self.y_mean
        self.Y = torch.as_tensor(Yc)
        """(N, D) the centred training data the bound is over"""
        self._trYY = float((Yc * Yc).sum())
        mu0, frac = _pca(Yc, self.q)
        rng = np.random.default_rng(self.seed)
        var = float(Yc.var())
        self._mu = torch.tensor(mu0, requires_grad=True)
        self._log_S = torch.full((n, self.q), math.log(self.S_INIT), dtype=torch.float64, requires_grad=True)
        self._Z = torch.tensor(mu0[rng.choice(n, self.inducing, replace=False)], requires_grad=True)
        self._log_variance = torch.tensor(math.log(var), dtype=torch.float64, requires_grad=True)
        self._log_lengthscales = torch.tensor(np.log(1.0 / np.sqrt(frac)), requires_grad=True)
        self._log_noise = torch.tensor(math.log(0.01 * var), dtype=torch.float64, requires_grad=True)
        self._prepare()
        return self

    def fit(self, Y) -> "BayesianGPLVM":
        """initialise(Y), then maximise the bound."""
        return self.initialise(Y).optimise()

    def optimise(self, *, evaluations: int | None = None) -> "BayesianGPLVM":
        """Maximise the bound from the current parameters (L-BFGS, :func:`_lbfgs`), over log S, log s2, log l and
        log noise where GPy uses softplus: the same optimum, reached along another path."""
        self._require_fit()
        params = [self._mu, self._log_S, self._Z, self._log_variance, self._log_lengthscales, self._log_noise]
        budget = self.evaluations if evaluations is None else _int_arg(evaluations, "evaluations", low=1)
        self.report = _lbfgs(params, self._bound, evaluations=budget)
        self._prepare()
        return self

    def _kernel(self):
        return torch.exp(self._log_variance), torch.exp(self._log_lengthscales), torch.exp(self._log_noise) + NOISE_FLOOR

    def _bound(self, with_posterior: bool = False):
        """The collapsed bound (Titsias & Lawrence 2010, eq. 14; GPy's VarDTC) and, on request, the Cholesky
        factors and c = LB^-1 Lm^-1 beta Psi1^T Y the posterior is made of:

        F = -ND/2 log 2pi + ND/2 log beta - beta/2 tr(YY^T) - D/2 (beta psi0 - tr A) - D log|LB| + 1/2 |c|^2 - KL,
        A = beta Lm^-1 Psi2 Lm^-T, B = I + A = LB LB^T, Lm Lm^T = K_ZZ + jitter,
        KL = 1/2 sum (mu^2 + S - log S - 1)."""
        Y, mu, Z = self.Y, self._mu, self._Z
        n, d = Y.shape
        m = Z.shape[0]
        S = torch.exp(self._log_S)
        variance, ls, noise = self._kernel()
        beta = 1.0 / noise
        psi0, psi1, psi2 = psi_statistics(variance, ls, Z, mu, S)
        eye = torch.eye(m, dtype=torch.float64)
        Lm = _cholesky(ard_rbf(Z, Z, variance, ls) + JITTER * eye)
        tmp = torch.linalg.solve_triangular(Lm, psi2, upper=False)
        A = beta * torch.linalg.solve_triangular(Lm, tmp.T, upper=False)
        LB = _cholesky(eye + A)
        c = beta * torch.linalg.solve_triangular(LB, torch.linalg.solve_triangular(Lm, psi1.T @ Y, upper=False), upper=False)
        kl = 0.5 * (mu * mu + S - self._log_S).sum() - 0.5 * mu.numel()
        bound = (-0.5 * n * d * (LOG_2PI + torch.log(noise)) - 0.5 * beta * self._trYY
                 - 0.5 * d * (beta * psi0 - torch.diagonal(A).sum()) - d * torch.log(torch.diagonal(LB)).sum()
                 + 0.5 * (c * c).sum() - kl)
        return (bound, Lm, LB, c) if with_posterior else bound

    def elbo(self) -> float:
        """The collapsed variational lower bound on log p(Y) at the current parameters (GPy's log_likelihood())."""
        self._require_fit()
        with torch.no_grad():
            return float(self._bound())

    @torch.no_grad()
    def _prepare(self) -> None:
        """The posterior in numpy for encode/decode: the Woodbury vector wv = (K_ZZ + beta Psi2)^-1 beta Psi1^T Y
        (M, D) and inverse W = K_ZZ^-1 - (K_ZZ + beta Psi2)^-1 (M, M), as GPy's posterior holds them."""
        _, Lm, LB, c = self._bound(with_posterior=True)
        variance, ls, noise = self._kernel()
        self.variance, self.noise = float(variance), float(noise)
        self.lengthscales = ls.numpy().copy()
        self.Z = self._Z.detach().numpy().copy()
        """(M, q) inducing inputs"""
        self.latent = self._mu.detach().numpy().copy()
        """(N, q) means of the training points' q(X)"""
        self.latent_variance = torch.exp(self._log_S).numpy().copy()
        """(N, q) variances of the training points' q(X)"""
        solve = torch.linalg.solve_triangular
        self._wv = solve(Lm.T, solve(LB.T, c, upper=True), upper=True).numpy()
        m = len(self.Z)
        Lmi = solve(Lm, torch.eye(m, dtype=torch.float64), upper=False)
        LBi_Lmi = solve(LB, Lmi, upper=False)
        self._W = (Lmi.T @ Lmi - LBi_Lmi.T @ LBi_Lmi).numpy()
        self._Y_train = self.Y.numpy()
        # What one extra point's bound needs (GPy's InferenceX.compute_dL): dL/dpsi1 = beta wv y (:meth:`infer`),
        # dL/dpsi2 = beta/2 (D W - wv wv^T), which does not depend on y, so that it is folded here into psi2's
        # y-free factor s2^2 exp(-(z - z')^2 / 4 l2) on the pairs m <= m' (off-diagonal pairs twice).
        beta, d = 1.0 / self.noise, self.output_dim
        P = 0.5 * beta * (d * self._W - self._wv @ self._wv.T)
        P = 0.5 * (P + P.T)
        i, j = np.triu_indices(m)
        Zn, l2 = self.Z, self.lengthscales ** 2
        base = self.variance ** 2 * np.exp(-0.25 * (((Zn[i] - Zn[j]) ** 2) / l2).sum(axis=1))
        self._pairs_zbar = np.ascontiguousarray(0.5 * (Zn[i] + Zn[j]))  # (P, q)
        self._pairs_weight = np.where(i == j, 1.0, 2.0) * P[i, j] * base  # (P,)
        self._psi0_term = -0.5 * beta * d * self.variance  # dL/dpsi0 psi0
        self._beta_wv = beta * self._wv  # (M, D)

    def parameters(self) -> BGPLVMParameters:
        """The current parameters in their natural units (copies)."""
        self._require_fit()
        with torch.no_grad():
            variance, ls, noise = self._kernel()
            return BGPLVMParameters(self._mu.numpy().copy(), torch.exp(self._log_S).numpy().copy(),
                                    self._Z.numpy().copy(), float(variance), ls.numpy().copy(), float(noise))

    def relevance(self) -> np.ndarray:
        """(q,) ARD weights variance / lengthscale^2 (GPy's input sensitivity): unused dimensions tend to 0."""
        self._require_fit()
        return self.variance / self.lengthscales ** 2

    # ------------------------------------------------------------------ decoder and encoder
    def _k(self, X: np.ndarray) -> np.ndarray:
        d2 = (((X[:, None, :] - self.Z[None]) / self.lengthscales) ** 2).sum(axis=2)
        return self.variance * np.exp(-0.5 * d2)

    def decode(self, X) -> np.ndarray:
        """(M, D) posterior mean joint vectors at latent points (M, q), k(x, Z) wv; (q,) -> (D,)."""
        self._require_fit()
        X, one = _rows(X, "X", self.q)
        Y = self._k(X) @ self._wv + self.y_mean
        return Y[0] if one else Y

    def _point_args(self, yc: np.ndarray) -> tuple:
        l2 = self.lengthscales ** 2
        return (self.Z, l2, self._beta_wv @ yc, self.variance, self._pairs_zbar, self._pairs_weight, self._psi0_term)

    def infer(self, y, *, steps: int = 200) -> tuple[np.ndarray, np.ndarray]:
        """q(x*) = N(mu*, diag S*) of one joint vector y (D,): mu* (q,) and S* (q,), maximising the bound's terms
        of the extra point (:meth:`point_bound`) by BFGS from the q(x) of the training vector nearest y."""
        self._require_fit()
        y = _array(y, "y")
        if y.shape != (self.output_dim,):
            raise ValueError(f"y: must have shape ({self.output_dim},), got {y.shape}")
        yc = y - self.y_mean
        j = int(np.argmin(((self._Y_train - yc) ** 2).sum(axis=1)))
        theta0 = np.concatenate([self.latent[j], np.log(self.latent_variance[j])])
        theta = _point_bfgs(theta0, *self._point_args(yc), _int_arg(steps, "steps", low=1))
        return theta[: self.q], np.exp(theta[self.q:])

    def point_bound(self, y, mu, S) -> float:
        """The bound's terms of one extra joint vector y (D,) at q(x*) = N(mu, diag S) (what :meth:`infer`
        maximises; GPy's ``InferenceX.log_likelihood()`` for the same model)."""
        self._require_fit()
        y = _array(y, "y")
        mu, S = _array(mu, "mu"), _array(S, "S")
        for name, value, shape in (("y", y, (self.output_dim,)), ("mu", mu, (self.q,)), ("S", S, (self.q,))):
            if value.shape != shape:
                raise ValueError(f"{name}: must have shape {shape}, got {value.shape}")
        if (S <= 0).any():
            raise ValueError("S: variances must be > 0")
        grad = np.empty(2 * self.q)
        return -float(_point_objective(np.concatenate([mu, np.log(S)]), *self._point_args(y - self.y_mean), grad))

    def encode(self, Y, *, steps: int = 200) -> np.ndarray:
        """(M, q) means of q(x*) of joint vectors (M, D) (:meth:`infer` for each); (D,) -> (q,)."""
        self._require_fit()
        Y, one = _rows(Y, "Y", self.output_dim)
        X = np.stack([self.infer(y, steps=steps)[0] for y in Y]) if len(Y) else np.empty((0, self.q))
        return X[0] if one else X
