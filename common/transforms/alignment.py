"""Umeyama (1991) alignment: corresponding point sets in, the least-squares similarity (R, t, s) out."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._kernels import _as_f64
from .conventions import TransformError


def umeyama(
    src: ArrayLike, dst: ArrayLike, *, with_scale: bool = True, rank_tol: float = 1e-10
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Least-squares similarity (R, t, s) with dst ≈ s R src + t (Umeyama 1991).

    src, dst: (..., N, 3) corresponding points, N >= 3, batched over leading dims.
    Returns R (..., 3, 3), t (..., 3), s (...) (s = 1 when ``with_scale=False``).
    Raises TransformError for mismatched shapes or degenerate (coincident / collinear)
    point sets, for which the rotation is not unique.
    """
    x = _as_f64(src, "src", (3,))
    y = _as_f64(dst, "dst", (3,))
    if x.shape != y.shape:
        raise TransformError(f"src {x.shape} and dst {y.shape} must have the same shape (..., N, 3)")
    if x.ndim < 2 or x.shape[-2] < 3:
        raise TransformError(f"umeyama needs at least 3 corresponding points; got shape {x.shape}")
    n = x.shape[-2]
    mx = x.mean(axis=-2)  # eq. 34
    my = y.mean(axis=-2)  # eq. 35
    xc = x - mx[..., None, :]
    yc = y - my[..., None, :]
    var_x = np.einsum("...ni,...ni->...", xc, xc) / n  # eq. 36
    cov = np.einsum("...ni,...nj->...ij", yc, xc) / n  # eq. 38: Σxy
    u, d, vt = np.linalg.svd(cov)
    if not (d[..., 1] > rank_tol * np.maximum(d[..., 0], np.finfo(float).tiny)).all() or not (var_x > 0).all():
        raise TransformError("degenerate point set (coincident or collinear points): rotation is not unique")
    # eq. 39/43: S = diag(1, 1, det(U) det(V)); using det(U V) also covers rank 2 (eq. 43).
    sgn = np.where(np.linalg.det(u) * np.linalg.det(vt) < 0.0, -1.0, 1.0)
    s_diag = np.ones(d.shape)
    s_diag[..., 2] = sgn
    R = (u * s_diag[..., None, :]) @ vt  # eq. 40: R = U S Vᵀ
    if with_scale:
        s = np.einsum("...i,...i->...", d, s_diag) / var_x  # eq. 42: c = tr(DS) / σx²
    else:
        s = np.ones(var_x.shape)
    t = my - s[..., None] * np.einsum("...ij,...j->...i", R, mx)  # eq. 41
    return R, t, s
