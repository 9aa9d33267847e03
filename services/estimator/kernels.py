"""Numba kernels of the estimator's per-frame search: the Y mapping's negative log likelihood of one feature
vector at a latent point (with its gradient) and the BFGS that minimises it.

Compiled rather than numpy: at a few hundred training points each numpy call of the objective does
little work, so per-call overhead dominated (a BFGS calls it tens of times a frame), and the per-frame budget
of a MAP estimate is 5 ms (benchmarks/estimator.py). Compiled on first use and cached beside this
module (``cache=True``); :func:`warm_up` runs them once.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def nll(x, X, inv_l2, variance, noise, a, yy, G_Kinv, dim, grad):
    """-log p(y | x) up to a constant, for y given through a = alpha y and yy = |y|^2 (normalised units), at the
    inputs x (d,) of the Y mapping: r2 = yy - 2 k.a + k^T G k, v = s2 - k^T K^-1 k + noise,
    nll = r2 / 2v + dim/2 log v; the gradient goes into ``grad`` (d,)."""
    n, d = X.shape
    k = np.empty(n)
    for j in range(n):
        s = 0.0
        for c in range(d):
            t = x[c] - X[j, c]
            s += t * t * inv_l2[c]
        k[j] = variance * math.exp(-0.5 * s)
    ka = 0.0
    kGk = 0.0
    kKk = 0.0
    w_r = np.empty(n)  # d r2 / d k
    w_v = np.empty(n)  # d v / d k
    for i in range(n):
        gi = 0.0
        ki = 0.0
        for j in range(n):
            gi += G_Kinv[i, j] * k[j]
            ki += G_Kinv[n + i, j] * k[j]
        ka += k[i] * a[i]
        kGk += k[i] * gi
        kKk += k[i] * ki
        w_r[i] = 2.0 * gi - 2.0 * a[i]
        w_v[i] = -2.0 * ki
    r2 = yy - 2.0 * ka + kGk
    v = variance - kKk + noise
    floor = v < 1e-9
    if floor:
        v = 1e-9
    c_r = 0.5 / v
    c_v = 0.0 if floor else (0.5 * dim / v - 0.5 * r2 / (v * v))
    for c in range(d):
        grad[c] = 0.0
    for j in range(n):
        wj = c_r * w_r[j] + c_v * w_v[j]
        for c in range(d):
            grad[c] += wj * k[j] * (-(x[c] - X[j, c]) * inv_l2[c])  # dk_j / dx_c
    return 0.5 * r2 / v + 0.5 * dim * math.log(v)


@numba.njit(cache=True)
def bfgs(x0, X, inv_l2, variance, noise, a, yy, G_Kinv, dim, scale, steps, tolerance):
    """argmin of scale * nll from x0: BFGS with a backtracking (Armijo) line search and steps of at most unit
    length in latent units (the lengthscales' order: a long first step leaves the training points for the flat
    region far from them, where the likelihood is only the prior's). Stops on a relative change of 1e-10
    (about scipy's L-BFGS-B) or a gradient below ``tolerance``."""
    d = x0.shape[0]
    x = x0.copy()
    g = np.empty(d)
    f = scale * nll(x, X, inv_l2, variance, noise, a, yy, G_Kinv, dim, g)
    g *= scale
    H = np.eye(d)
    first = True
    gn = np.empty(d)
    for _ in range(steps):
        p = -(H @ g)
        slope = g @ p
        if slope >= 0.0:  # not a descent direction: start the curvature again
            H = np.eye(d)
            p = -g
            slope = g @ p
        t = min(1.0, 1.0 / max(math.sqrt(p @ p), 1e-12))
        while True:
            xn = x + t * p
            fn = scale * nll(xn, X, inv_l2, variance, noise, a, yy, G_Kinv, dim, gn)
            if fn <= f + 1e-4 * t * slope or t < 1e-10:
                break
            t *= 0.5
        if not fn <= f:
            break
        gn_s = gn * scale
        step = xn - x
        dg = gn_s - g
        converged = f - fn <= 1e-10 * max(1.0, abs(f))
        x, f, g = xn, fn, gn_s
        sy = step @ dg
        if sy > 1e-12:
            if first:  # scale the first inverse Hessian to the curvature seen
                H = np.eye(d) * (sy / (dg @ dg))
                first = False
            rho = 1.0 / sy
            V = np.eye(d) - rho * np.outer(step, dg)
            H = V @ H @ V.T + rho * np.outer(step, step)
        if converged or np.abs(g).max() < tolerance:
            break
    return x


def warm_up() -> None:
    """Compile (or load from the cache) both kernels on a small problem."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(8, 3))
    G_Kinv = np.vstack([np.eye(8), np.eye(8)])
    bfgs(X[0] + 0.1, X, np.ones(3), 1.0, 0.1, rng.normal(size=8), 1.0, G_Kinv, 5.0, 0.2, 5, 1e-6)
