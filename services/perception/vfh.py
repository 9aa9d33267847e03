"""Normals and VFH: an (N, 3) float cloud in metres in -> PCL 1.13's normals (N, 3) or its 308-bin VFH (float64) out.

Follows PCL 1.13's ``pcl::NormalEstimation`` (radius search) and ``pcl::VFHEstimation`` (default
options) step for step, in float32 wherever PCL computes in float, so that bins agree with PCL's:

Normals (features/impl/normal_3d.hpp, features/normal_3d.h, common/impl/centroid.hpp,
common/impl/eigen.hpp):

1. Neighbours of each point: every point whose float32 squared distance, summed as FLANN's
   ``L2_Simple`` sums it (dx^2, then + dy^2, then + dz^2), is strictly below ``float(radius^2)``;
   the point itself is one of them.
2. Fewer than 3 neighbours: the normal and the curvature are NaN.
3. ``computeMeanAndCovarianceMatrix``: float sums of the neighbours' coordinates and products,
   shifted by the first neighbour (the query point, since PCL's KdTree returns them sorted by
   distance), divided by the count; covariance = E[xy] - E[x]E[y]. PCL adds them in order of
   distance, we in grid order: the last bits of the normals differ (<= ~1e-6), the VFH bins did not
   on any test cloud, and no per-point sort is paid for (a sorted version was bit-identical to PCL
   and ~20% slower).
4. ``eigen33``: scale the matrix by its largest |entry|, the smallest root of the characteristic
   cubic in closed form (0 when |det| < FLT_EPSILON or the root comes out <= 0: PCL then solves the
   quadratic and takes its root 0), the eigenvector = the longest cross product of two rows of
   (scaled matrix - root * I), divided by its length. Curvature = |lambda0 / trace|.
   A neighbourhood of coincident points gives 0/0: a NaN normal and curvature 0, as in PCL.
5. ``flipNormalTowardsViewpoint``: flip when (viewpoint - point) . n < 0 (float).

VFH (features/impl/vfh.hpp, features/src/pfh.cpp ``computePairFeatures``):

0. Points whose normal is undefined (NaN in any component) are left out first: PCL's VFH would
   bin every normal it is given, and a NaN one goes through floor(NaN) -> integer (undefined).
   N below is the number of points kept.
1. Centroid: float mean of the points, with w = 1. Normal centroid: float mean of the normals,
   *not* renormalised (nor are given normals).
2. For every point, ``computePairFeatures(centroid, normal centroid, point, normal)`` -> f1 (an angle
   in [-pi, pi]), f2, f3 (cosines in [-1, 1]), f4 (a distance); a point exactly at the centroid, or
   whose offset from it is parallel to the frame's first normal, is skipped (but still counted in the
   normalisation).
3. Each of f1, f2, f3 goes to bin floor(45 * (f + pi) / (2 pi)), clamped to [0, 44]: f2 and f3 therefore
   only reach bins 15..29. Each point adds 100 / (N - 1) (float), so each sums to 100 N / (N - 1).
4. f4 is not binned: VFH's size component is off by default, so bins 135..179 stay 0.
5. Viewpoint part: d = (viewpoint - centroid) with the centroid's w = 1 left in, i.e. the 4-vector
   (vx - cx, vy - cy, vz - cz, -1), normalised as a 4-vector; each normal (w = 0) goes to bin
   floor(128 * (n . d + 1) / 2), clamped to [0, 127], adding 100 / N, so this part sums to 100. The
   -1 shrinks n . d by 1 / sqrt(1 + |viewpoint - centroid|^2): a plane seen head-on from 1 m peaks
   at bin 109, not 127.

Output order: f1 (45), f2 (45), f3 (45), f4 (45, zeros), viewpoint (128), as PCL's VFHSignature308.

Coordinates, viewpoint and normals are rounded to float32 first, as a pcl::PointXYZ / pcl::Normal
cloud stores them. The neighbour search is a uniform grid (cells of one radius) in numba with PCL's
exact float32 inclusion rule, not scipy's cKDTree: its pair query alone (query_pairs, ~2.8 ms for
1,500 points here) takes longer than the whole 2.7 ms budget.

Bad input raises ValueError with one line (the perception service catches it and publishes an
empty result): points not of shape (N, 3), empty, fewer than 3 points, NaN or inf coordinates or
beyond float32, all points collinear or coincident, a radius that is not a positive finite number,
a viewpoint that is not 3 finite numbers; for ``vfh`` also normals not of shape (N, 3) or with inf,
and fewer than 3 points with a defined normal (which covers all normals undefined). PCL itself
would return NaN normals for < 3 points, arbitrary normals for a collinear cloud, and a VFH for 2.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from services.perception.cloud_filters import cell_starts

NR_BINS_F = 45  # PCL 1.13 features/vfh.h: nr_bins_f_ ({45, 45, 45, 45})
NR_BINS_VP = 128  # PCL 1.13 features/vfh.h: nr_bins_vp_ (128)
OUTPUT_SIZE = 4 * NR_BINS_F + NR_BINS_VP  # 308, pcl::VFHSignature308
MIN_NEIGHBOURS = 3  # PCL 1.13 features/normal_3d.h computePointNormal: indices.size () < 3 -> NaN

_F32_MAX = float(np.finfo(np.float32).max)
# A cloud whose points all lie within this fraction of its size or coordinates (or of 1 mm, the
# largest) of one line is collinear: float32 rounding alone moves points off a line by ~6e-8 of
# their magnitude.
_COLLINEAR_REL_TOL = 1e-6

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_FHALF = np.float32(0.5)
_FNAN = np.float32(np.nan)
_FLT_EPS = np.float32(np.finfo(np.float32).eps)  # Eigen::NumTraits<float>::epsilon ()
_FLT_MIN = np.float32(np.finfo(np.float32).tiny)  # std::numeric_limits<float>::min ()
# PCL 1.13 common/impl/eigen.hpp computeRoots: s_inv3 = Scalar (1.0 / 3.0), s_sqrt3 = std::sqrt (Scalar (3.0))
_S_INV3 = np.float32(1.0 / 3.0)
_S_SQRT3 = np.float32(math.sqrt(np.float32(3.0)))
# PCL 1.13 features/vfh.h: d_pi_ (1.0f / (2.0f * static_cast<float> (M_PI))), a float used in double arithmetic
_D_PI = float(np.float32(1.0) / (np.float32(2.0) * np.float32(math.pi)))


# ---------------------------------------------------------------------------------------------
# Neighbour grid


@numba.njit(cache=True, error_model="numpy")
def _build_grid(pts, cell):
    """Points sorted into cubic cells of side ``cell`` (m): (order, cell_start, cell coords, dims)."""
    n = pts.shape[0]
    lo = np.empty(3)
    hi = np.empty(3)
    for a in range(3):
        lo[a] = pts[0, a]
        hi[a] = pts[0, a]
    for i in range(n):
        for a in range(3):
            v = np.float64(pts[i, a])
            if v < lo[a]:
                lo[a] = v
            if v > hi[a]:
                hi[a] = v
    # Cells no smaller than needed to keep the dense grid within ~8 cells per point: a sparse cloud
    # gets bigger cells (more candidates per query, still exact, since candidates are distance-tested).
    extent = max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])
    cell = max(cell, extent * 1e-6)  # at most ~1e6 cells per axis, so cell keys fit in int64
    dims = np.empty(3, np.int64)
    for _ in range(64):
        total = 1
        for a in range(3):
            dims[a] = np.int64(math.floor((hi[a] - lo[a]) / cell)) + 1
            total *= dims[a]
        if total <= 8 * n + 4096:
            break
        cell *= 1.5
    cx = np.empty((n, 3), np.int64)
    key = np.empty(n, np.int64)
    for i in range(n):
        for a in range(3):
            c = np.int64(math.floor((np.float64(pts[i, a]) - lo[a]) / cell))
            cx[i, a] = min(max(c, 0), dims[a] - 1)
        key[i] = (cx[i, 0] * dims[1] + cx[i, 1]) * dims[2] + cx[i, 2]
    start = cell_starts(key, dims[0] * dims[1] * dims[2])
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):  # counting sort, stable: ascending point index within each cell
        order[fill[key[i]]] = i
        fill[key[i]] += 1
    return order, start, cx, dims


# ---------------------------------------------------------------------------------------------
# eigen33 (float32)


@numba.njit(cache=True, error_model="numpy")
def _smallest_root(m00, m01, m02, m11, m12, m22):
    """Smallest eigenvalue of the symmetric (already scaled) float32 matrix, as PCL finds it."""
    # PCL 1.13 common/impl/eigen.hpp computeRoots: characteristic x^3 - c2 x^2 + c1 x - c0 = 0,
    # each term evaluated left to right in float.
    c0 = m00 * m11 * m22 + _F2 * m01 * m02 * m12 - m00 * m12 * m12 - m11 * m02 * m02 - m22 * m01 * m01
    c1 = m00 * m11 - m01 * m01 + m00 * m22 - m02 * m02 + m11 * m22 - m12 * m12
    if abs(c0) < _FLT_EPS:
        # computeRoots2: roots (0) = 0 (the quadratic's other roots are never used for the normal)
        return _F0
    c2 = m00 + m11 + m22
    c2_over_3 = c2 * _S_INV3
    a_over_3 = (c1 - c2 * c2_over_3) * _S_INV3
    if a_over_3 > _F0:
        a_over_3 = _F0
    half_b = _FHALF * (c0 + c2_over_3 * (_F2 * c2_over_3 * c2_over_3 - c1))
    q = half_b * half_b + a_over_3 * a_over_3 * a_over_3
    if q > _F0:
        q = _F0
    rho = math.sqrt(-a_over_3)
    theta = math.atan2(math.sqrt(-q), half_b) * _S_INV3
    cos_theta = math.cos(theta)
    sin_theta = math.sin(theta)
    r0 = c2_over_3 + _F2 * rho * cos_theta
    r1 = c2_over_3 - rho * (cos_theta + _S_SQRT3 * sin_theta)
    r2 = c2_over_3 - rho * (cos_theta - _S_SQRT3 * sin_theta)
    # Sort increasing, with PCL's swaps on >= (only the smallest matters here).
    if r0 >= r1:
        r0, r1 = r1, r0
    if r1 >= r2:
        r1, r2 = r2, r1
        if r0 >= r1:
            r0, r1 = r1, r0
    if r0 <= _F0:
        # "eigenval for symmetric positive semi-definite matrix can not be negative": computeRoots2 -> 0
        return _F0
    return r0


@numba.njit(cache=True, error_model="numpy")
def _eigen33(m00, m01, m02, m11, m12, m22):
    """PCL 1.13 common/impl/eigen.hpp eigen33 (value, vector form): (lambda0, nx, ny, nz), float32."""
    scale = max(abs(m00), abs(m01), abs(m02), abs(m11), abs(m12), abs(m22))
    if scale <= _FLT_MIN:
        scale = _F1
    s00 = m00 / scale
    s01 = m01 / scale
    s02 = m02 / scale
    s11 = m11 / scale
    s12 = m12 / scale
    s22 = m22 / scale
    root = _smallest_root(s00, s01, s02, s11, s12, s22)
    eigenvalue = root * scale
    s00 -= root
    s11 -= root
    s22 -= root
    # getLargest3x3Eigenvector: rows r0 = (s00 s01 s02), r1 = (s01 s11 s12), r2 = (s02 s12 s22);
    # Eigen's cross is (a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0).
    ax = s01 * s12 - s02 * s11  # r0 x r1
    ay = s02 * s01 - s00 * s12
    az = s00 * s11 - s01 * s01
    bx = s01 * s22 - s02 * s12  # r0 x r2
    by = s02 * s02 - s00 * s22
    bz = s00 * s12 - s01 * s02
    cx = s11 * s22 - s12 * s12  # r1 x r2
    cy = s12 * s02 - s01 * s22
    cz = s01 * s12 - s11 * s02
    # rowwise ().norm (): Eigen's unrolled 3-term sum is a0 + (a1 + a2); maxCoeff keeps the first maximum.
    la = math.sqrt(ax * ax + (ay * ay + az * az))
    lb = math.sqrt(bx * bx + (by * by + bz * bz))
    lc = math.sqrt(cx * cx + (cy * cy + cz * cz))
    if la >= lb and la >= lc:
        return eigenvalue, ax / la, ay / la, az / la
    if lb >= lc:
        return eigenvalue, bx / lb, by / lb, bz / lb
    return eigenvalue, cx / lc, cy / lc, cz / lc


# ---------------------------------------------------------------------------------------------
# Normal estimation


@numba.njit(cache=True, error_model="numpy")
def _point_normal(cand_x, cand_y, cand_z, nb, count, qx, qy, qz, vp):
    """Normal and curvature of the point q from its neighbours cand_*[nb[:count]] (float32)."""
    # PCL 1.13 common/impl/centroid.hpp computeMeanAndCovarianceMatrix: nine float sums of the
    # neighbours shifted by K = the first neighbour PCL's sorted KdTree returns, which is the query
    # point itself (distance 0; a coincident duplicate has the same coordinates), divided by the
    # count. (PCL's default tree, when none is set, is unsorted: K is then some other neighbour.)
    # PCL adds them in order of distance; we add them in grid order, which changes only the last
    # bits of the normals (<= ~1e-6 on the test clouds; the VFH bins were identical) and saves a
    # per-point sort (~20% of the run time).
    kx = qx
    ky = qy
    kz = qz
    a0 = _F0
    a1 = _F0
    a2 = _F0
    a3 = _F0
    a4 = _F0
    a5 = _F0
    a6 = _F0
    a7 = _F0
    a8 = _F0
    for t in range(count):
        c = nb[t]
        x = cand_x[c] - kx
        y = cand_y[c] - ky
        z = cand_z[c] - kz
        a0 += x * x
        a1 += x * y
        a2 += x * z
        a3 += y * y
        a4 += y * z
        a5 += z * z
        a6 += x
        a7 += y
        a8 += z
    c = np.float32(count)
    a0 /= c
    a1 /= c
    a2 /= c
    a3 /= c
    a4 /= c
    a5 /= c
    a6 /= c
    a7 /= c
    a8 /= c
    m00 = a0 - a6 * a6
    m01 = a1 - a6 * a7
    m02 = a2 - a6 * a8
    m11 = a3 - a7 * a7
    m12 = a4 - a7 * a8
    m22 = a5 - a8 * a8
    eigenvalue, nx, ny, nz = _eigen33(m00, m01, m02, m11, m12, m22)
    # PCL 1.13 features/impl/feature.hpp solvePlaneParameters: curvature = |lambda0 / trace|
    eig_sum = m00 + m11 + m22
    curv = abs(eigenvalue / eig_sum) if eig_sum != _F0 else _F0
    # PCL 1.13 features/normal_3d.h flipNormalTowardsViewpoint (float form)
    cos_theta = (vp[0] - qx) * nx + (vp[1] - qy) * ny + (vp[2] - qz) * nz
    if cos_theta < _F0:
        nx = -nx
        ny = -ny
        nz = -nz
    return nx, ny, nz, curv


@numba.njit(cache=True, error_model="numpy")
def _normals_kernel(pts, radius, vp):
    """(normals (N, 3) float32, curvature (N,) float32) for float32 points, PCL's NormalEstimation."""
    n = pts.shape[0]
    normals = np.empty((n, 3), np.float32)
    curvature = np.empty(n, np.float32)
    # PCL 1.13 kdtree/impl/kdtree_flann.hpp radiusSearch: static_cast<float>(radius * radius)
    r2 = np.float32(radius * radius)
    # Cells a little over one radius wide, so float rounding of the cell coordinates never hides a
    # neighbour that PCL's float distance test accepts.
    order, start, cxyz, dims = _build_grid(pts, radius * (1.0 + 1e-4))
    # Every query in a cell shares one candidate list (the points of the 3 x 3 x 3 cells around it),
    # gathered once into flat arrays so the distance loop is a single vectorisable pass.
    cand_x = np.empty(n, np.float32)
    cand_y = np.empty(n, np.float32)
    cand_z = np.empty(n, np.float32)
    d2 = np.empty(n, np.float32)
    nb = np.empty(n + 1, np.int64)
    ncell = dims[0] * dims[1] * dims[2]
    for cell in range(ncell):
        if start[cell] == start[cell + 1]:
            continue
        ix = cell // (dims[1] * dims[2])
        iy = (cell // dims[2]) % dims[1]
        iz = cell % dims[2]
        z0 = max(iz - 1, 0)
        z1 = min(iz + 2, dims[2])
        m = 0
        for ox in range(max(ix - 1, 0), min(ix + 2, dims[0])):
            for oy in range(max(iy - 1, 0), min(iy + 2, dims[1])):
                base = (ox * dims[1] + oy) * dims[2]
                for k in range(start[base + z0], start[base + z1]):  # z-neighbouring cells are contiguous
                    j = order[k]
                    cand_x[m] = pts[j, 0]
                    cand_y[m] = pts[j, 1]
                    cand_z[m] = pts[j, 2]
                    m += 1
        for q in range(start[cell], start[cell + 1]):
            i = order[q]
            qx = pts[i, 0]
            qy = pts[i, 1]
            qz = pts[i, 2]
            for t in range(m):  # one vectorisable pass
                # flann L2_Simple: diff = a - b; result += diff * diff, in float
                dx = qx - cand_x[t]
                dy = qy - cand_y[t]
                dz = qz - cand_z[t]
                e = dx * dx
                e += dy * dy
                e += dz * dz
                d2[t] = e
            count = 0
            for t in range(m):  # branch-free compaction of the neighbours
                nb[count] = t
                # flann RadiusResultSet::addPoint: if (dist < radius_) -- strict
                count += d2[t] < r2
            if count < MIN_NEIGHBOURS:
                normals[i, 0] = _FNAN
                normals[i, 1] = _FNAN
                normals[i, 2] = _FNAN
                curvature[i] = _FNAN
                continue
            nx, ny, nz, curv = _point_normal(cand_x, cand_y, cand_z, nb, count, qx, qy, qz, vp)
            normals[i, 0] = nx
            normals[i, 1] = ny
            normals[i, 2] = nz
            curvature[i] = curv
    return normals, curvature


# ---------------------------------------------------------------------------------------------
# VFH


@numba.njit(cache=True, error_model="numpy")
def _dot4(ax, ay, az, aw, bx, by, bz, bw):
    """Eigen's SSE dot of two Vector4f: (a0 b0 + a2 b2) + (a1 b1 + a3 b3), in float."""
    return (ax * bx + az * bz) + (ay * by + aw * bw)


@numba.njit(cache=True, error_model="numpy")
def _feature_bin(f, nr_bins):
    """PCL 1.13 features/impl/vfh.hpp: floor (nr_bins * ((f + M_PI) * d_pi_)) in double, clamped."""
    x = nr_bins * ((np.float64(f) + math.pi) * _D_PI)
    if not x >= 0.0:  # below the range, or NaN (absurd normals only; C++ would cast NaN, UB): bin 0
        return 0
    return min(math.floor(x), nr_bins - 1)


@numba.njit(cache=True, error_model="numpy")
def _pair_features(p1x, p1y, p1z, n1x, n1y, n1z, p2x, p2y, p2z, n2x, n2y, n2z):
    """PCL 1.13 features/src/pfh.cpp computePairFeatures in float: (ok, f1, f2, f3)."""
    dx = p2x - p1x
    dy = p2y - p1y
    dz = p2z - p1z
    f4 = math.sqrt(_dot4(dx, dy, dz, _F0, dx, dy, dz, _F0))
    if f4 == _F0:
        return False, _F0, _F0, _F0
    angle1 = _dot4(n1x, n1y, n1z, _F0, dx, dy, dz, _F0) / f4
    angle2 = _dot4(n2x, n2y, n2z, _F0, dx, dy, dz, _F0) / f4
    # "Make sure the same point is selected as 1 and 2 for each pair": std::acos on floats (acosf);
    # NaN (|angle| > 1 by rounding) compares false, as in C++.
    if math.acos(abs(angle1)) > math.acos(abs(angle2)):
        n1x, n1y, n1z, n2x, n2y, n2z = n2x, n2y, n2z, n1x, n1y, n1z
        dx = -dx
        dy = -dy
        dz = -dz
        f3 = -angle2
    else:
        f3 = angle1
    # Darboux frame: u = n1, v = dp x u / |dp x u|, w = u x v (Eigen cross3)
    vx = dy * n1z - dz * n1y
    vy = dz * n1x - dx * n1z
    vz = dx * n1y - dy * n1x
    v_norm = math.sqrt(_dot4(vx, vy, vz, _F0, vx, vy, vz, _F0))
    if v_norm == _F0:
        return False, _F0, _F0, _F0
    vx /= v_norm
    vy /= v_norm
    vz /= v_norm
    wx = n1y * vz - n1z * vy
    wy = n1z * vx - n1x * vz
    wz = n1x * vy - n1y * vx
    f2 = _dot4(vx, vy, vz, _F0, n2x, n2y, n2z, _F0)
    f1 = math.atan2(_dot4(wx, wy, wz, _F0, n2x, n2y, n2z, _F0), _dot4(n1x, n1y, n1z, _F0, n2x, n2y, n2z, _F0))
    return True, f1, f2, f3


@numba.njit(cache=True, error_model="numpy")
def _vfh_kernel(pts, nrm, vp):
    """PCL 1.13 VFHEstimation::computeFeature with default options, for float32 points and normals."""
    n = pts.shape[0]
    # compute3DCentroid (dense cloud): float sums in index order, divided by float (N); w = 1
    cx = _F0
    cy = _F0
    cz = _F0
    for i in range(n):
        cx += pts[i, 0]
        cy += pts[i, 1]
        cz += pts[i, 2]
    fn = np.float32(n)
    cx /= fn
    cy /= fn
    cz /= fn
    # Normal centroid: float mean of the (finite) normals, left unnormalised.
    ncx = _F0
    ncy = _F0
    ncz = _F0
    for i in range(n):
        ncx += nrm[i, 0]
        ncy += nrm[i, 1]
        ncz += nrm[i, 2]
    ncx /= fn
    ncy /= fn
    ncz /= fn

    hist = np.zeros(OUTPUT_SIZE, np.float32)
    # computePointSPFHSignature: hist_incr = 100.0f / static_cast<float> (indices.size () - 1)
    incr = np.float32(100.0) / np.float32(n - 1)
    for i in range(n):
        ok, f1, f2, f3 = _pair_features(
            cx, cy, cz, ncx, ncy, ncz, pts[i, 0], pts[i, 1], pts[i, 2], nrm[i, 0], nrm[i, 1], nrm[i, 2]
        )
        if not ok:
            continue
        hist[_feature_bin(f1, NR_BINS_F)] += incr
        hist[NR_BINS_F + _feature_bin(f2, NR_BINS_F)] += incr
        hist[2 * NR_BINS_F + _feature_bin(f3, NR_BINS_F)] += incr
        # f4: size_component_ is false by default, so hist_incr_size_component = 0 and it is never binned.

    # Viewpoint component: d_vp_p = viewpoint (w = 0) - centroid (w = 1), normalised as a Vector4f.
    dx = vp[0] - cx
    dy = vp[1] - cy
    dz = vp[2] - cz
    dw = _F0 - _F1
    sq = _dot4(dx, dy, dz, dw, dx, dy, dz, dw)
    if sq > _F0:  # Eigen normalize (): divides by the norm only when the squared norm is > 0
        norm = math.sqrt(sq)
        dx /= norm
        dy /= norm
        dz /= norm
        dw /= norm
    # hist_incr = 100.0 / static_cast<double> (indices_->size ()), stored in a float
    vp_incr = np.float32(100.0 / n)
    base = 4 * NR_BINS_F
    for i in range(n):
        d = _dot4(nrm[i, 0], nrm[i, 1], nrm[i, 2], _F0, dx, dy, dz, dw)
        x = (np.float64(d) + 1.0) * 0.5 * NR_BINS_VP  # alpha * hist_vp_.size (), in double
        fi = min(math.floor(x), NR_BINS_VP - 1) if x >= 0.0 else 0  # clamped (NaN: 0, as above)
        hist[base + fi] += vp_incr
    return hist.astype(np.float64)


# ---------------------------------------------------------------------------------------------
# Validation and public API


_OK, _NOT_FINITE, _BEYOND_F32, _COLLINEAR = 0, 1, 2, 3


@numba.njit(cache=True, error_model="numpy")
def _prepare(arr):
    """float64 (N, 3) -> (float32 copy, status): finite, within float32, not all on one line."""
    n = arr.shape[0]
    pts = np.empty((n, 3), np.float32)
    big = 0.0
    for i in range(n):
        for a in range(3):
            v = arr[i, a]
            if not math.isfinite(v):
                return pts, _NOT_FINITE
            big = max(big, abs(v))
    if big > _F32_MAX:
        return pts, _BEYOND_F32
    for i in range(n):
        for a in range(3):
            pts[i, a] = np.float32(arr[i, a])
    # Collinear (or coincident): the line through point 0 and the point farthest from it passes
    # within the tolerance of every point. (If all points lie within t of some line, they lie within
    # ~6 t of this one, so the test is the same up to that factor.)
    ax = np.float64(pts[0, 0])
    ay = np.float64(pts[0, 1])
    az = np.float64(pts[0, 2])
    far = 0.0
    bx = ax
    by = ay
    bz = az
    for i in range(n):
        dx = pts[i, 0] - ax
        dy = pts[i, 1] - ay
        dz = pts[i, 2] - az
        d = dx * dx + dy * dy + dz * dz
        if d > far:
            far = d
            bx = np.float64(pts[i, 0])
            by = np.float64(pts[i, 1])
            bz = np.float64(pts[i, 2])
    length = math.sqrt(far)
    tol = _COLLINEAR_REL_TOL * max(big, length, 1e-3)
    if length == 0.0:
        return pts, _COLLINEAR
    ux = (bx - ax) / length
    uy = (by - ay) / length
    uz = (bz - az) / length
    for i in range(n):
        dx = pts[i, 0] - ax
        dy = pts[i, 1] - ay
        dz = pts[i, 2] - az
        along = dx * ux + dy * uy + dz * uz
        ex = dx - along * ux
        ey = dy - along * uy
        ez = dz - along * uz
        if ex * ex + ey * ey + ez * ez > tol * tol:
            return pts, _OK
    return pts, _COLLINEAR


def _as_cloud(points, who: str) -> np.ndarray:
    """Validated float32 (N, 3) copy of the cloud, as a pcl::PointXYZ cloud would hold it."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{who}: points must be an (N, 3) array of numbers ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{who}: points must have shape (N, 3), got {arr.shape}")
    n = arr.shape[0]
    if n == 0:
        raise ValueError(f"{who}: the cloud is empty")
    if n < 3:
        raise ValueError(f"{who}: need at least 3 points, got {n}")
    pts, status = _prepare(np.ascontiguousarray(arr))
    if status == _NOT_FINITE:
        raise ValueError(f"{who}: points contain NaN or inf")
    if status == _BEYOND_F32:
        raise ValueError(f"{who}: coordinates beyond the float32 range")
    if status == _COLLINEAR:
        raise ValueError(f"{who}: all points are collinear or coincide, so normals are undefined")
    return pts


def _as_radius(radius, who: str) -> float:
    try:
        r = float(radius)
    except (TypeError, ValueError):
        raise ValueError(f"{who}: radius must be a number, got {radius!r}") from None
    if not (math.isfinite(r) and r > 0.0):
        raise ValueError(f"{who}: radius must be a positive finite number of metres, got {radius!r}")
    return r


def _as_viewpoint(viewpoint, who: str) -> np.ndarray:
    try:
        vp = np.asarray(viewpoint, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{who}: viewpoint must be 3 numbers, got {viewpoint!r}") from None
    if vp.shape != (3,) or not np.isfinite(vp).all() or np.abs(vp).max() > _F32_MAX:
        raise ValueError(f"{who}: viewpoint must be 3 finite numbers (float32 range), got {viewpoint!r}")
    return vp.astype(np.float32)  # PCL's setViewPoint takes floats


def estimate_normals_with_curvature(
    points, *, radius: float, viewpoint=(0.0, 0.0, 0.0)
) -> tuple[np.ndarray, np.ndarray]:
    """PCL 1.13 NormalEstimation with setRadiusSearch (radius, metres): ((N, 3) normals, (N,) curvature), float64.

    Rows are NaN where PCL's are (fewer than 3 neighbours within the radius, the point included;
    or a neighbourhood of coincident points, whose curvature is then 0). Normals face ``viewpoint``
    (metres). Raises ValueError on bad input (see the module docstring).
    """
    who = "estimate_normals"
    r = _as_radius(radius, who)
    pts = _as_cloud(points, who)
    vp = _as_viewpoint(viewpoint, who)
    normals, curvature = _normals_kernel(pts, r, vp)
    return normals.astype(np.float64), curvature.astype(np.float64)


def estimate_normals(points, *, radius: float, viewpoint=(0.0, 0.0, 0.0)) -> np.ndarray:
    """PCL 1.13 NormalEstimation with setRadiusSearch (radius, metres): (N, 3) float64 unit normals.

    NaN rows where PCL gives NaN (fewer than 3 neighbours within the radius, the point included).
    Each normal is flipped to face ``viewpoint`` (metres). Raises ValueError on bad input.
    """
    who = "estimate_normals"
    r = _as_radius(radius, who)
    pts = _as_cloud(points, who)
    vp = _as_viewpoint(viewpoint, who)
    normals, _ = _normals_kernel(pts, r, vp)
    return normals.astype(np.float64)


def vfh(points, *, radius: float = 0.03, viewpoint=(0.0, 0.0, 0.0), normals=None) -> np.ndarray:
    """PCL 1.13 VFHEstimation (defaults) of the cloud: (308,) float64 = f1, f2, f3, f4 (45 each), viewpoint (128).

    ``normals`` (N, 3): used as given (PCL does not renormalise them); rows with NaN are undefined.
    Without it they are ``estimate_normals(points, radius=radius, viewpoint=viewpoint)`` (radius in
    metres; it is used for nothing else). Points with an undefined normal are left out, as PCL's
    VFH needs. f1..f3 each sum to 100 M / (M - 1) over the M points kept (less 100 / (M - 1) per
    point at the centroid), f4 is all zeros, the viewpoint part sums to 100.
    Raises ValueError on bad input, including fewer than 3 points with a defined normal.
    """
    who = "vfh"
    r = _as_radius(radius, who)
    pts = _as_cloud(points, who)
    vp = _as_viewpoint(viewpoint, who)
    if normals is None:
        nrm, _ = _normals_kernel(pts, r, vp)
    else:
        try:
            given = np.asarray(normals, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("vfh: normals must be an (N, 3) array of numbers") from None
        if given.shape != pts.shape:
            raise ValueError(f"vfh: normals must have the points' shape {pts.shape}, got {given.shape}")
        with np.errstate(over="ignore"):  # beyond float32 becomes inf, refused next
            nrm = np.ascontiguousarray(given, dtype=np.float32)  # a pcl::Normal holds floats
        if np.isinf(nrm).any():
            raise ValueError("vfh: normals contain inf or exceed float32 (use NaN rows for undefined normals)")
    defined = ~np.isnan(nrm).any(axis=1)
    kept = int(defined.sum())
    if kept < 3:
        raise ValueError(f"vfh: need at least 3 points with a defined normal, got {kept}")
    if kept < len(pts):
        pts = np.ascontiguousarray(pts[defined])
        nrm = np.ascontiguousarray(nrm[defined])
    return _vfh_kernel(pts, nrm, vp)
