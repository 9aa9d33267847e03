"""17 markers (or opening loops and mannequin markers) in; body lines and the 12-D pose vector out, by a cached plan."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._kernels import _CENTER_EPS, _COPLANAR_TOL, _INV_2PI, _R2_FLOOR, _TINY, _as_points
from .layout import (
    COLLAR,
    LEFT_SLEEVE,
    LIMB_SUBDIVISIONS,
    MANNEQUIN,
    N_MARKERS,
    POSE_DIM,
    RIGHT_SLEEVE,
    TORSO_TO_HEAD,
    TopologyInputError,
)


def body_lines(mannequin: ArrayLike) -> NDArray[np.float64]:
    """The four body lines' end points from the 5 mannequin markers: (..., 4, 2, 3).

    Order ``BODY_LINE_NAMES`` (head, body, left arm, right arm), each (start, end) in the
    dressing direction: HEAD_TOP->NECK, NECK->WAIST, LEFT_WRIST->LEFT_SHOULDER,
    RIGHT_WRIST->RIGHT_SHOULDER (NECK and WAIST derived as in the package docstring).
    """
    mk = _as_points(mannequin, "mannequin", batch=True)
    if mk.shape[-2] != len(MANNEQUIN):
        raise TopologyInputError(f"mannequin must have {len(MANNEQUIN)} markers, got {mk.shape[-2]}")
    neck, waist = _neck_waist(mk)
    head, ls, rs, lw, rw = (mk[..., k, :] for k in range(5))
    starts = np.stack([head, neck, lw, rw], axis=-2)
    ends = np.stack([neck, waist, ls, rs], axis=-2)
    return np.stack([starts, ends], axis=-2)


def _neck_waist(mk: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """NECK = mid-shoulders; WAIST = NECK - TORSO_TO_HEAD (HEAD_TOP - NECK) without its shoulder-axis part."""
    head, ls, rs = mk[..., 0, :], mk[..., 1, :], mk[..., 2, :]
    neck = 0.5 * (ls + rs)
    axis = rs - ls
    up = head - neck
    along = (up * axis).sum(-1, keepdims=True) / np.maximum((axis * axis).sum(-1, keepdims=True), _TINY)
    waist = neck - TORSO_TO_HEAD * (up - along * axis)
    return neck, waist


@dataclass(frozen=True)
class _PosePlan:
    """Fixed linear maps from the points [cloth..., HEAD_TOP, LS, RS, LW, RW, WAIST] to all pair geometry.

    ``corners_t`` (n_points, 6K): column blocks a, b, A, B, C, E (K pairs each), so that
    points^T (3, n_points) @ corners_t gives their components as contiguous rows.
    """

    corners_t: NDArray[np.float64]
    n_pairs: int
    sum_w: NDArray[np.float64]  # (K, 4): topology indicator * (-1 / (2 pi))
    abs_w: NDArray[np.float64]  # (K, 12): [indicator | cloth position | body position] / (2 pi)


@functools.lru_cache(maxsize=32)
def _pose_plan(n_collar: int, n_left: int, n_right: int, subdivisions: int) -> _PosePlan:
    n_cloth = n_collar + n_left + n_right
    n_points = n_cloth + len(MANNEQUIN) + 1  # + derived WAIST
    unit = np.eye(n_points)
    head, ls, rs, lw, rw, waist = (unit[n_cloth + k] for k in range(6))
    neck = 0.5 * (ls + rs)
    collar = list(range(0, n_collar))
    loops = (
        collar,
        collar,
        list(range(n_collar, n_collar + n_left)),
        list(range(n_collar + n_left, n_cloth)),
    )
    lines = ((head, neck), (neck, waist), (lw, ls), (rw, rs))
    rows: list[list[NDArray[np.float64]]] = [[] for _ in range(6)]
    topo, pos_cloth, pos_body = [], [], []
    for t_idx, (loop, (start, end)) in enumerate(zip(loops, lines, strict=True)):
        n_seg = len(loop)
        line_pts = [start + (end - start) * (k / subdivisions) for k in range(subdivisions + 1)]
        for i in range(n_seg):
            p0, p1 = unit[loop[i]], unit[loop[(i + 1) % n_seg]]
            for j in range(subdivisions):
                q0, q1 = line_pts[j], line_pts[j + 1]
                # a, b, A = Q_j - P_i, B = Q_j+1 - P_i, C = Q_j+1 - P_i+1, E = Q_j - P_i+1
                for r, vec in enumerate((p1 - p0, q1 - q0, q0 - p0, q1 - p0, q1 - p1, q0 - p1)):
                    rows[r].append(vec)
                topo.append(t_idx)
                pos_cloth.append((i + 0.5) / n_seg)
                pos_body.append((j + 0.5) / subdivisions)
    k_pairs = len(topo)
    corners_t = np.ascontiguousarray(np.concatenate([np.stack(r) for r in rows], axis=0).T)
    ind = np.zeros((k_pairs, 4))
    ind[np.arange(k_pairs), topo] = 1.0
    sum_w = -_INV_2PI * ind
    abs_w = _INV_2PI * np.concatenate(
        [ind, ind * np.array(pos_cloth)[:, None], ind * np.array(pos_body)[:, None]], axis=1
    )
    for arr in (corners_t, sum_w, abs_w):
        arr.setflags(write=False)
    return _PosePlan(corners_t, k_pairs, sum_w, abs_w)


# dots in the order A.B, A.C, A.E, B.C, C.E
_DEN_SUM = np.array([[1.0, 1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 1.0, 0.0, 1.0]])
_PERM = np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1], [0, 2, 1], [2, 1, 0], [1, 0, 2]])
_PERM_SIGN = np.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
_PERM_ROWS = (_PERM * 3 + np.arange(3)).T  # (3, 6): row comp*3 + vec of m9


_POSE_CHUNK_BYTES = 120_000
"""a batch is evaluated in chunks whose largest temporary (3 x 6K float64 per frame) stays
under this size: below glibc's 128 KiB mmap threshold and in cache (about 2x faster per frame)"""


def _pose_from_points(pts: NDArray[np.float64], plan: _PosePlan) -> NDArray[np.float64]:
    """pts (..., n_points, 3), checked; returns (..., 12), a batch in chunks of frames."""
    batch = pts.shape[:-2]
    n_frames = math.prod(batch)
    chunk = max(1, _POSE_CHUNK_BYTES // (3 * 6 * plan.n_pairs * 8))
    if n_frames <= chunk:
        return _pose_chunk(pts, plan)
    flat = pts.reshape((n_frames,) + pts.shape[-2:])
    out = np.empty((n_frames, POSE_DIM))
    for f0 in range(0, n_frames, chunk):
        out[f0 : f0 + chunk] = _pose_chunk(flat[f0 : f0 + chunk], plan)
    return out.reshape(batch + (POSE_DIM,))


def _pose_chunk(pts: NDArray[np.float64], plan: _PosePlan) -> NDArray[np.float64]:
    """pts (..., n_points, 3), checked; returns (..., 12). Component-major, ~60 numpy calls."""
    k = plan.n_pairs
    # centre and scale to unit size (the GLI is invariant), like the general path
    pt = np.swapaxes(pts, -1, -2)  # (..., 3, n): rows x, y, z
    pt = pt - pt.mean(axis=-1, keepdims=True)
    extent = np.abs(pt).max(axis=(-2, -1), keepdims=True)
    pt = pt / np.maximum(extent, _TINY)
    # WAIST = NECK - TORSO_TO_HEAD (up - lam axis), up = HEAD_TOP - NECK, axis = RS - LS
    head, ls, rs = pt[..., -5], pt[..., -4], pt[..., -3]
    neck = 0.5 * (ls + rs)
    up = head - neck
    axis = rs - ls
    ua = up * axis
    aa = axis * axis
    lam = (ua[..., 0] + ua[..., 1] + ua[..., 2]) / np.maximum(aa[..., 0] + aa[..., 1] + aa[..., 2], _TINY)
    waist = neck - TORSO_TO_HEAD * (up - lam[..., None] * axis)
    allp = np.concatenate([pt, waist[..., None]], axis=-1)  # (..., 3, n + 1)
    x = (allp.reshape(-1, allp.shape[-1]) @ plan.corners_t).reshape(allp.shape[:-1] + (6 * k,))  # (..., 3, 6K)
    sq = x * x
    s = sq[..., 0, :] + sq[..., 1, :] + sq[..., 2, :]  # (..., 6K): |a|^2, |b|^2, |A|^2 .. |E|^2
    inv = np.sqrt(s[..., 2 * k :] + _R2_FLOOR)
    np.divide(1.0, inv, out=inv)
    inv4 = inv.reshape(inv.shape[:-1] + (4, k))  # iA, iB, iC, iE
    u = x[..., 2 * k :].reshape(x.shape[:-1] + (4, k)) * inv4[..., None, :, :]  # (..., 3, 4, K)
    p_a = u[..., 0:1, :] * u[..., 1:4, :]  # A.B, A.C, A.E per component
    p_c = u[..., 1:3, :] * u[..., 2:4, :]  # B.C, C.E per component
    dots = np.concatenate([p_a[..., 0, :, :] + p_a[..., 1, :, :] + p_a[..., 2, :, :],
                           p_c[..., 0, :, :] + p_c[..., 1, :, :] + p_c[..., 2, :, :]], axis=-2)
    d = _DEN_SUM @ dots  # (..., 2, K): d1 - 1 = A.B + A.C + B.C, d2 - 1 = A.C + C.E + A.E
    d += 1.0
    d1, d2 = d[..., 0, :], d[..., 1, :]
    # det[a, b, A] by the six permutations of the components
    m9 = x[..., : 3 * k].reshape(x.shape[:-2] + (9, k))  # rows 3 comp + vec (a, b, A)
    f = m9[..., _PERM_ROWS, :]  # (..., 3, 6, K): a_p0, b_p1, A_p2 for the six permutations
    terms = f[..., 0, :, :] * f[..., 1, :, :]
    terms *= f[..., 2, :, :]
    det = _PERM_SIGN @ terms  # (..., K) = det[a, b, A]
    det2 = det * det
    thr = s[..., :k] * s[..., k : 2 * k]
    sgn = np.copysign(det2 > (_COPLANAR_TOL**2) * thr, det)  # 0 when coplanar
    pairs = inv4[..., 0:2, :] * inv4[..., 2:4, :]  # iA iC, iB iE
    g = np.abs(det)
    g *= pairs[..., 0, :]
    num = d2 * inv4[..., 1, :]
    num += d1 * inv4[..., 3, :]
    num *= g
    np.abs(num, out=num)
    den = d1 * d2
    g *= g
    g *= pairs[..., 1, :]
    den -= g
    t = np.arctan2(num, den, out=num)
    t *= sgn  # (..., K): sign(det) * Omega / 2; the -1/(2 pi) sits in the plan's weights
    w = t @ plan.sum_w  # (..., 4)
    np.abs(t, out=t)
    acc = (t @ plan.abs_w).reshape(w.shape[:-1] + (3, 4))  # |W|, cloth moments, body moments
    centers = (acc[..., 1:, :] + 0.5 * _CENTER_EPS) / (acc[..., :1, :] + _CENTER_EPS)
    out = np.concatenate([w[..., None, :], centers], axis=-2)  # (..., 3, 4)
    return np.swapaxes(out, -1, -2).reshape(w.shape[:-1] + (POSE_DIM,))


def pose_vector(markers: ArrayLike) -> NDArray[np.float64]:
    """The 12-D pose vector from the 17 markers, (17, 3) or batched (..., 17, 3) -> (..., 12).

    Order ``POSE_NAMES``: for collar-head, collar-body, left sleeve-left arm, right sleeve-right
    arm in turn: writhe, center on the cloth curve (the opening loop, from its marker 0),
    center on the body curve (0 at the line's start: head top, neck, wrist; 1 at its end).
    """
    pts = _as_points(markers, "markers", batch=True)
    if pts.shape[-2] != N_MARKERS:
        raise TopologyInputError(f"markers must have shape (..., {N_MARKERS}, 3), got {pts.shape}")
    return _pose_from_points(pts, _pose_plan(len(COLLAR), len(LEFT_SLEEVE), len(RIGHT_SLEEVE), LIMB_SUBDIVISIONS))


def pose_vector_from_curves(
    collar: ArrayLike,
    left_sleeve: ArrayLike,
    right_sleeve: ArrayLike,
    mannequin: ArrayLike,
    *,
    subdivisions: int = LIMB_SUBDIVISIONS,
) -> NDArray[np.float64]:
    """The 12-D pose vector from the curves given separately, each (..., k, 3), same batch shape.

    collar (>= 3 points, closed loop), left_sleeve and right_sleeve (>= 3 points each, closed
    loops, e.g. a finer cuff from the simulator mesh), mannequin (5 markers in ``MANNEQUIN``
    order). Same conventions and output as :func:`pose_vector`.
    """
    parts = []
    for name, x, min_pts in (("collar", collar, 3), ("left_sleeve", left_sleeve, 3), ("right_sleeve", right_sleeve, 3)):
        arr = _as_points(x, name, batch=True)
        if arr.shape[-2] < min_pts:
            raise TopologyInputError(f"{name} needs at least {min_pts} points, got {arr.shape[-2]}")
        parts.append(arr)
    mk = _as_points(mannequin, "mannequin", batch=True)
    if mk.shape[-2] != len(MANNEQUIN):
        raise TopologyInputError(f"mannequin must have {len(MANNEQUIN)} markers, got {mk.shape[-2]}")
    if int(subdivisions) < 1:
        raise TopologyInputError(f"subdivisions must be >= 1, got {subdivisions}")
    parts.append(mk)
    batch = {p.shape[:-2] for p in parts}
    if len(batch) != 1:
        raise TopologyInputError(f"curves must share one batch shape, got {sorted(batch)}")
    pts = np.concatenate(parts, axis=-2)
    plan = _pose_plan(parts[0].shape[-2], parts[1].shape[-2], parts[2].shape[-2], int(subdivisions))
    return _pose_from_points(pts, plan)
