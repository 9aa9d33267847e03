"""Support polygons of a gait plan: the plan and sample times in, each sample's polygon (the stance sole rectangle,
or the convex hull of both soles) and signed distances of points to it out.

Used for the ZMP feasibility goal and by the walk evaluation on the measured CoP.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from common.biped import FOOT_CENTER_X, FOOT_SIZE

if TYPE_CHECKING:
    from services.gait.planner import GaitPlan

_CORNERS = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) * FOOT_SIZE[:2]


def sole_corners(x: ArrayLike, y: ArrayLike, yaw: ArrayLike) -> NDArray[np.float64]:
    """(..., 4, 2) corners of the sole rectangle (FOOT_SIZE) centred at (x, y), rotated by yaw, counter-clockwise."""
    x, y, yaw = (np.asarray(a, dtype=np.float64) for a in (x, y, yaw))
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    cx, cy = _CORNERS[:, 0], _CORNERS[:, 1]
    return np.stack([x[..., None] + c * cx - s * cy, y[..., None] + s * cx + c * cy], -1)


def convex_hull(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """(M, 2) counter-clockwise hull of (P, 2) points (Andrew's monotone chain)."""
    pts = sorted(map(tuple, np.round(points, 12)))
    def half(seq):
        out: list = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out
    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1])


def signed_distance(points: ArrayLike, polygon: ArrayLike) -> NDArray[np.float64]:
    """(N,) signed distance of points (N, 2) to a convex counter-clockwise polygon (M, 2), metres: positive inside
    (distance to the nearest edge line), negative outside (minus the distance to the polygon)."""
    p = np.asarray(points, dtype=np.float64)
    v = np.asarray(polygon, dtype=np.float64)
    a, b = v, np.roll(v, -1, axis=0)
    e = b - a
    ln = np.linalg.norm(e, axis=1)
    rel = p[:, None, :] - a[None]
    inward = (e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]) / ln  # > 0 left of each edge
    inside = inward.min(axis=1)
    tpar = np.clip(np.einsum("nmi,mi->nm", rel, e) / ln ** 2, 0.0, 1.0)
    outside = np.linalg.norm(rel - tpar[..., None] * e[None], axis=-1).min(axis=1)
    return np.where(inside >= 0, inside, -outside)


def polygons(plan: GaitPlan, times: ArrayLike) -> list[NDArray[np.float64]]:
    """The support polygon at each time (nearest plan sample): stance sole, or the hull of both soles."""
    k = _samples(plan, times)
    out = []
    for i in k:
        out.append(_polygon(plan, int(i)))
    return out


def _samples(plan: GaitPlan, times: ArrayLike) -> NDArray[np.int64]:
    t = np.asarray(times, dtype=np.float64)
    dt = plan.params.dt
    return np.clip(np.rint((t - plan.t[0]) / dt).astype(np.int64), 0, plan.t.size - 1)


def _feet(plan: GaitPlan, k: NDArray[np.int64]) -> tuple[NDArray, NDArray]:
    """Sole corners (N, 4, 2) of the left and right foot at plan samples k (ankle above sole centre)."""
    out = []
    for pos, yaw in ((plan.left_ankle, plan.left_yaw), (plan.right_ankle, plan.right_yaw)):
        x = pos[k, 0] + FOOT_CENTER_X * np.cos(yaw[k])
        y = pos[k, 1] + FOOT_CENTER_X * np.sin(yaw[k])
        out.append(sole_corners(x, y, yaw[k]))
    return out[0], out[1]


def _polygon(plan: GaitPlan, k: int) -> NDArray[np.float64]:
    left, right = _feet(plan, np.array([k]))
    sup = int(plan.support[k])
    if sup == 0:
        return left[0]
    if sup == 1:
        return right[0]
    return convex_hull(np.concatenate([left[0], right[0]]))


def support_distance(points: ArrayLike, times: ArrayLike, plan: GaitPlan) -> NDArray[np.float64]:
    """(N,) signed distance of points (N, 2) at times (N,) to the plan's support polygon then, metres
    (positive inside). Samples are grouped by plan sample so each polygon is built once."""
    p = np.asarray(points, dtype=np.float64)
    k = _samples(plan, times)
    out = np.empty(p.shape[0])
    # single support: one rectangle per sample, vectorised; double support: hull per distinct sample
    left, right = _feet(plan, k)
    sup = plan.support[k]
    for side, corners in ((0, left), (1, right)):
        m = sup == side
        if np.any(m):
            out[m] = _rect_distance(p[m], corners[m])
    # double support: both feet rest, so the hull changes only between phases; one hull per distinct foot pair
    ds = np.flatnonzero(sup == 2)
    if ds.size:
        key = np.round(np.concatenate([left[ds].reshape(-1, 8), right[ds].reshape(-1, 8)], 1), 9)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        for j in range(uniq.shape[0]):
            m = ds[inv.reshape(-1) == j]
            out[m] = signed_distance(p[m], convex_hull(uniq[j].reshape(8, 2)))
    return out


def _rect_distance(p: NDArray, corners: NDArray) -> NDArray:
    """Signed distance of p (N, 2) to per-sample rectangles (N, 4, 2) (counter-clockwise)."""
    a, b = corners, np.roll(corners, -1, axis=1)
    e = b - a
    ln = np.linalg.norm(e, axis=-1)
    rel = p[:, None, :] - a
    inward = (e[..., 0] * rel[..., 1] - e[..., 1] * rel[..., 0]) / ln
    inside = inward.min(axis=1)
    tpar = np.clip(np.einsum("nmi,nmi->nm", rel, e) / ln ** 2, 0.0, 1.0)
    outside = np.linalg.norm(rel - tpar[..., None] * e, axis=-1).min(axis=1)
    return np.where(inside >= 0, inside, -outside)


def inside_share(points: ArrayLike, times: ArrayLike, plan: GaitPlan, margin: float = 0.0) -> float:
    """Share (0..1) of points (N, 2) at times (N,) inside the plan's support polygon shrunk by margin metres."""
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points: shape {p.shape} is not (N, 2)")
    if t.shape != (p.shape[0],):
        raise ValueError(f"times: shape {t.shape} does not match points' {p.shape[0]} samples")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(t))):
        raise ValueError("points, times: hold NaN or inf")
    if p.shape[0] == 0:
        raise ValueError("points: no samples")
    return float(np.mean(support_distance(p, t, plan) >= margin))
