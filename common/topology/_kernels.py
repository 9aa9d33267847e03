"""Private GLI kernels: raw point arrays in, checked (n, 3) curves and the exact vectorised writhe matrix out."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .layout import TopologyInputError


_COPLANAR_TOL = 1e-12
"""a segment pair is coplanar (T = 0) when |det[a, b, A]| <= tol |a| |b| L (L: scene extent)"""
_TINY = 1e-300
_R2_FLOOR = 1e-60
"""floor on squared corner lengths in a unit-size scene (a length floor of 1e-30)"""
_CENTER_EPS = 1e-12
"""regulariser of the centers: with no twist at all the center is 0.5 (continuously)"""
_INV_2PI = 1.0 / (2.0 * math.pi)
_BLOCK_ELEMENTS = 14_000
"""corner vectors per row block of the vectorised writhe matrix: each temporary stays under
128 KiB (in cache, below glibc's mmap threshold); measured best on the 2-core dev machine"""


# --------------------------------------------------------------------------------------------
# Input checking
# --------------------------------------------------------------------------------------------


def _as_points(x: ArrayLike, name: str, *, batch: bool = False) -> NDArray[np.float64]:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TopologyInputError(f"{name}: not a numeric array ({exc})") from None
    if batch:
        if arr.ndim < 2 or arr.shape[-1] != 3:
            raise TopologyInputError(f"{name} must have shape (..., n, 3), got {arr.shape}")
    elif arr.ndim != 2 or arr.shape[1] != 3:
        raise TopologyInputError(f"{name} must have shape (n, 3), got {arr.shape}")
    if arr.shape[-2] < 2:
        raise TopologyInputError(f"{name} needs at least 2 points, got {arr.shape[-2]}")
    if not np.isfinite(arr).all():
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        raise TopologyInputError(f"{name} holds {bad} non-finite (NaN or inf) coordinate(s)")
    return arr


def _curve(x: ArrayLike, name: str, closed: bool) -> NDArray[np.float64]:
    """(n, 3) points; a closed curve gets its first point appended (n segments)."""
    pts = _as_points(x, name)
    if closed:
        pts = np.concatenate([pts, pts[:1]], axis=0)
    return pts


# --------------------------------------------------------------------------------------------
# Vectorised writhe matrix
# --------------------------------------------------------------------------------------------


def _normalise_scene(p: NDArray[np.float64], q: NDArray[np.float64]):
    """Centre and scale both curves together (the GLI is invariant; conditioning improves)."""
    both = np.concatenate([p, q], axis=0)
    centre = 0.5 * (both.max(axis=0) + both.min(axis=0))
    scale = float(np.abs(both - centre).max())
    if scale == 0.0:
        return None
    return (p - centre) / scale, (q - centre) / scale


def _writhe_matrix_points(p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """T of the open polylines through points p (n, 3) and q (m, 3): shape (n-1, m-1)."""
    n, m = p.shape[0], q.shape[0]
    out = np.zeros((n - 1, m - 1))
    scene = _normalise_scene(p, q)
    if scene is None:
        return out
    p, q = scene
    a = p[1:] - p[:-1]
    b = q[1:] - q[:-1]
    # det[a_i, b_j, Q_j - P_i] = -(a_i . (Q_j x b_j) + (P_i x a_i) . b_j): Plucker product.
    pl_a = np.concatenate([a, np.cross(p[:-1], a)], axis=1)
    pl_b = np.concatenate([np.cross(q[:-1], b), b], axis=1)
    thr_a = (_COPLANAR_TOL**2) * np.einsum("ij,ij->i", a, a)
    len2_b = np.einsum("ij,ij->i", b, b)
    px, py, pz = (np.ascontiguousarray(p[:, k]) for k in range(3))
    qx, qy, qz = (np.ascontiguousarray(q[:, k]) for k in range(3))
    rows = max(1, _BLOCK_ELEMENTS // m)
    for i0 in range(0, n - 1, rows):
        i1 = min(n - 1, i0 + rows)  # segments i0..i1-1 use points i0..i1
        # Corner vectors D = Q_j - P_i for points i0..i1, unit vectors U and inverse lengths.
        dx = qx[None, :] - px[i0 : i1 + 1, None]
        dy = qy[None, :] - py[i0 : i1 + 1, None]
        dz = qz[None, :] - pz[i0 : i1 + 1, None]
        r2 = dx * dx
        r2 += dy * dy
        r2 += dz * dz
        inv = r2 + _R2_FLOOR
        np.sqrt(inv, out=inv)
        np.divide(1.0, inv, out=inv)
        dx *= inv
        dy *= inv
        dz *= inv
        # Dot products of neighbouring unit corners: H along b (j, j+1), V along a (i, i+1),
        # G on the diagonal (i, j)-(i+1, j+1).
        hd = dx[:, :-1] * dx[:, 1:]
        hd += dy[:, :-1] * dy[:, 1:]
        hd += dz[:, :-1] * dz[:, 1:]
        vd = dx[:-1] * dx[1:]
        vd += dy[:-1] * dy[1:]
        vd += dz[:-1] * dz[1:]
        gd = dx[:-1, :-1] * dx[1:, 1:]
        gd += dy[:-1, :-1] * dy[1:, 1:]
        gd += dz[:-1, :-1] * dz[1:, 1:]
        gd += 1.0
        # Triangle (A, B, C): d1 = 1 + A.B + A.C + B.C ; triangle (A, C, E): d2 = 1 + A.C + C.E + A.E
        d1 = hd[:-1] + vd[:, 1:]
        d1 += gd
        d2 = hd[1:] + vd[:, :-1]
        d2 += gd
        i_a, i_b, i_c, i_e = inv[:-1, :-1], inv[:-1, 1:], inv[1:, 1:], inv[1:, :-1]
        det = pl_a[i0:i1] @ pl_b.T  # = -det[a, b, A] (sign handled below)
        # Coplanar mask: det^2 <= tol^2 |a|^2 |b|^2 (unit-size scene)
        thr = np.multiply.outer(thr_a[i0:i1], len2_b)
        # sign(det) / (2 pi), 0 where coplanar
        sgn = np.copysign(_INV_2PI, det)
        sgn *= np.greater(det * det, thr)
        # n1 = |det| iA iB iC, n2 = |det| iA iC iE ; numerator n1 d2 + n2 d1, denominator d1 d2 - n1 n2
        g = np.abs(det)
        g *= i_a
        g *= i_c
        num = d2 * i_b
        num += d1 * i_e
        num *= g
        np.abs(num, out=num)
        den = d1
        den *= d2
        g *= g
        g *= i_b
        g *= i_e
        den -= g
        t = np.arctan2(num, den, out=num)  # Omega / 2
        # T = sign(det_plucker) Omega / (4 pi) = -sign(det[a, b, A]) Omega / (4 pi)
        np.multiply(t, sgn, out=out[i0:i1])
    return out
