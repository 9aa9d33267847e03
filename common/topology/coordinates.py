"""Two curves in; their writhe matrix, linking integral and topology coordinates (writhe, centers, density) out."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._kernels import _CENTER_EPS, _COPLANAR_TOL, _curve, _writhe_matrix_points


class TopologyCoordinates(NamedTuple):
    """Topology coordinates of two curves (Ho & Komura 2009), see :func:`topology_coordinates`."""

    writhe: float
    center_a: float
    center_b: float
    density: float


# --------------------------------------------------------------------------------------------
# Reference: one segment pair, Klenin & Langowski 2000 method 1a, literally
# --------------------------------------------------------------------------------------------


def gli_segment_pair(p1: ArrayLike, p2: ArrayLike, p3: ArrayLike, p4: ArrayLike) -> float:
    """GLI of segment p1->p2 with segment p3->p4 (Klenin & Langowski 2000, eqs. 13-16).

    The reference formula, one pair at a time: with r_kl = p_l - p_k and normalised normals
    n1 = r13 x r14, n2 = r14 x r24, n3 = r24 x r23, n4 = r23 x r13,
    Omega* = asin(n1.n2) + asin(n2.n3) + asin(n3.n4) + asin(n4.n1) and
    GLI = Omega* sign((r34 x r12) . r13) / (4 pi). Coplanar pairs (within the module's
    tolerance, with the pair's largest corner distance as the extent L) give 0; arcsine
    arguments are clipped to [-1, 1]; zero normals stay zero.
    """
    p1, p2, p3, p4 = (np.asarray(p, dtype=np.float64) for p in (p1, p2, p3, p4))
    r12, r34 = p2 - p1, p4 - p3
    r13, r14, r23, r24 = p3 - p1, p4 - p1, p3 - p2, p4 - p2
    triple = float(np.dot(np.cross(r34, r12), r13))
    extent = max(float(np.linalg.norm(r)) for r in (r13, r14, r23, r24))
    if abs(triple) <= _COPLANAR_TOL * float(np.linalg.norm(r12) * np.linalg.norm(r34)) * extent:
        return 0.0
    normals = []
    for u, v in ((r13, r14), (r14, r24), (r24, r23), (r23, r13)):
        c = np.cross(u, v)
        norm = float(np.linalg.norm(c))
        normals.append(c / norm if norm > 0.0 else c * 0.0)
    omega = 0.0
    for k in range(4):
        omega += math.asin(min(1.0, max(-1.0, float(np.dot(normals[k], normals[(k + 1) % 4])))))
    return math.copysign(omega, triple) / (4.0 * math.pi)


def writhe_matrix(
    curve_a: ArrayLike, curve_b: ArrayLike, *, closed_a: bool = False, closed_b: bool = False
) -> NDArray[np.float64]:
    """Writhe matrix T_ij = GLI(segment i of a, segment j of b), exact per pair, never NaN.

    curve_a (n, 3) and curve_b (m, 3) are polylines; ``closed_*`` adds the segment from the
    last point back to the first. Shape (n-1, m-1) for open curves (n, resp. m, segments when
    closed). ``T.sum()`` is :func:`gli`. Every |T_ij| <= 1/2.
    """
    p = _curve(curve_a, "curve_a", closed_a)
    q = _curve(curve_b, "curve_b", closed_b)
    return _writhe_matrix_points(p, q)


def gli(
    curve_a: ArrayLike, curve_b: ArrayLike, *, closed_a: bool = False, closed_b: bool = False
) -> float:
    """Gauss linking integral of two polylines (open or closed), exact per segment pair.

    1/(4 pi) int int (g1 - g2) . (dg1 x dg2) / |g1 - g2|^3; the linking number when both are
    closed; symmetric in a and b; sign flips when either is reversed.
    """
    return float(writhe_matrix(curve_a, curve_b, closed_a=closed_a, closed_b=closed_b).sum())


def _centers_density(t: NDArray[np.float64]) -> TopologyCoordinates:
    n, m = t.shape
    w = float(t.sum())
    weights = np.abs(t)
    total = float(weights.sum())
    u = (np.arange(n) + 0.5) / n
    v = (np.arange(m) + 0.5) / m
    pa = weights.sum(axis=1)
    pb = weights.sum(axis=0)
    c_a = (float(pa @ u) + 0.5 * _CENTER_EPS) / (total + _CENTER_EPS)
    c_b = (float(pb @ v) + 0.5 * _CENTER_EPS) / (total + _CENTER_EPS)
    if total > 0.0:
        s_a = math.sqrt(max(0.0, float(pa @ (u - c_a) ** 2) / total))
        s_b = math.sqrt(max(0.0, float(pb @ (v - c_b) ** 2) / total))
        d = (s_a - s_b) / (s_a + s_b) if s_a + s_b > 0.0 else 0.0
    else:
        d = 0.0
    return TopologyCoordinates(w, c_a, c_b, d)


def topology_coordinates(
    curve_a: ArrayLike, curve_b: ArrayLike, *, closed_a: bool = False, closed_b: bool = False
) -> TopologyCoordinates:
    """Writhe, centers and density of two curves, from their writhe matrix T (n x m segments).

    With segment positions u_i = (i + 1/2) / n along a and v_j = (j + 1/2) / m along b (the
    segment index normalised to (0, 1); resample a curve uniformly for arc-length meaning),
    weights W_ij = |T_ij| and total |W| = sum W_ij:

    * writhe    w   = sum_ij T_ij                                  (= GLI(a, b))
    * centers   c_a = (sum_ij W_ij u_i + eps/2) / (|W| + eps),  c_b likewise with v_j,
      in [0, 1]: where along each curve the twist is concentrated (eps = 1e-12 makes the
      center 0.5 when the curves do not twist at all);
    * density   d   = (s_a - s_b) / (s_a + s_b), s_a^2 = sum_ij W_ij (u_i - c_a)^2 / |W|
      (s_b likewise): in [-1, 1], how the twist spreads over the matrix scaled to a square.
      d > 0: the twist spreads along a and sits at one place of b, a winds around b (a ring
      around a long line gives about +0.5, the line's 1/s^3 tails keep it from +1); d < 0:
      b winds around a; d near 0: both wind around each other (two entwined helices). 0 when
      there is no twist.

    Ho & Komura 2009 define the center as the |T|-weighted mean position in the writhe
    matrix and the density from how the twist spreads over it, horizontally (a winds around
    b), vertically (b around a) or diagonally (both); the seeds give no formula for d, so the
    normalised spread difference above is this module's definition of it.
    """
    t = writhe_matrix(curve_a, curve_b, closed_a=closed_a, closed_b=closed_b)
    return _centers_density(t)
