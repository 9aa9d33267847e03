"""Point-cloud filters: (N, 3) points in metres in -> PCL 1.13's StatisticalOutlierRemoval and VoxelGrid out.

Both follow PCL 1.13 (filters/impl/statistical_outlier_removal.hpp, filters/impl/voxel_grid.hpp)
step for step, in float32 where PCL computes in float, so that the same cloud keeps the same
points and gives the same centroids.
"""

from __future__ import annotations

import numba
import numpy as np
from scipy.spatial import cKDTree


def as_points(points: np.ndarray, *, name: str) -> np.ndarray:
    """``points`` as a C-contiguous (N, 3) float32 array; ValueError for a wrong shape or non-finite values."""
    arr = np.asarray(points)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: points must have shape (N, 3), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name}: points must be numbers, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: {int((~np.isfinite(arr).all(axis=1)).sum())} of {len(arr)} points are not finite")
    return arr


def statistical_outlier_removal(points: np.ndarray, *, k: int, std_mul: float) -> np.ndarray:
    """The points whose mean distance to their ``k`` nearest neighbours is at most mean + ``std_mul`` * std.

    As PCL's ``StatisticalOutlierRemoval`` (``setMeanK(k)``, ``setStddevMulThresh(std_mul)``): the
    search asks for k + 1 neighbours because the query point is its own nearest; distances are
    float32 square roots summed in double; the mean and the sample standard deviation (n - 1) are
    taken over all points; a point is dropped when its distance is strictly above the threshold.
    A cloud of k points or fewer has too few neighbours for the statistic: ValueError (PCL reads
    past its neighbour list there). Returns (M, 3) float32, in the input's order.
    """
    pts = as_points(points, name="statistical_outlier_removal")
    if k < 1:
        raise ValueError(f"statistical_outlier_removal: k must be >= 1, got {k}")
    if not np.isfinite(std_mul):
        raise ValueError(f"statistical_outlier_removal: std_mul must be finite, got {std_mul}")
    if len(pts) <= k:
        raise ValueError(f"statistical_outlier_removal: need more than k={k} points, got {len(pts)}")
    mean_d = mean_knn_distance(pts, k)
    n = len(mean_d)
    total = float(mean_d.astype(np.float64).sum())
    sq = float((mean_d * mean_d).astype(np.float64).sum())  # PCL squares in float, sums in double
    mean = total / n
    std = np.sqrt(max((sq - total * total / n) / (n - 1), 0.0)) if n > 1 else 0.0
    return pts[mean_d <= mean + std_mul * std]


def voxel_grid(points: np.ndarray, *, leaf: float) -> np.ndarray:
    """One centroid per occupied ``leaf``-sized cube (metres), as PCL's ``VoxelGrid`` with ``setLeafSize(leaf, leaf, leaf)``.

    Voxel (i, j, k) = floor(p * (1 / leaf)) in float32, minus the cloud's lowest such index;
    centroids come out in order of the linear index i + j * nx + k * nx * ny, as PCL sorts them.
    Empty input gives an empty (0, 3) result. Returns (V, 3) float32.
    """
    pts = as_points(points, name="voxel_grid")
    if not (np.isfinite(leaf) and leaf > 0):
        raise ValueError(f"voxel_grid: leaf must be a positive length in metres, got {leaf}")
    if len(pts) == 0:
        return np.zeros((0, 3), np.float32)
    out, span = _voxel_grid(pts, np.float32(1.0) / np.float32(leaf), np.iinfo(np.int32).max)
    if out is None:
        # PCL warns and returns the input unchanged; a caller of this function wants to know.
        raise ValueError(f"voxel_grid: leaf {leaf} m is too small for a cloud spanning {span.tolist()} voxels")
    return out


@numba.njit(cache=True)
def _voxel_grid(pts, inv, max_cells):
    """The whole stage in one compiled call (four calls cost 0.1-0.2 ms more in dispatch and copies here).

    The voxels come in PCL's order (ascending linear index) from a stable radix sort on 11-bit digits:
    on a cloth's 5,600 points in 140,000 voxels numpy's argsort took 0.16 ms, a counting sort over the
    voxels 0.24 ms, numba's own argsort 4x numpy's; np.unique + np.bincount for the stage 1.5 ms.
    """
    cell, lo, hi = _voxel_cells(pts, inv)
    span = hi - lo + 1
    if np.float64(span[0]) * span[1] * span[2] > max_cells:  # in float: the int64 product can wrap
        return None, span
    linear = _linear(cell, lo, span)
    return _voxel_centroids(pts, linear, _radix_order(linear, span[0] * span[1] * span[2] - 1)), span


@numba.njit(cache=True)
def cell_starts(key, ncell):
    """(ncell + 1,) offsets: the points of cell c are positions start[c]:start[c + 1] of the order by ``key``."""
    start = np.zeros(ncell + 1, np.int64)
    for i in range(len(key)):
        start[key[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    return start


@numba.njit(cache=True)
def _radix_order(keys, top):
    """The stable order that sorts non-negative ``keys`` (all <= ``top``): LSD radix sort, 11 bits a pass."""
    n = len(keys)
    order = np.arange(n)
    spare = np.empty(n, np.int64)
    count = np.empty(2049, np.int64)
    shift = 0
    while (top >> shift) > 0 or shift == 0:
        count[:] = 0
        for i in range(n):
            count[((keys[order[i]] >> shift) & 2047) + 1] += 1
        for d in range(2048):
            count[d + 1] += count[d]
        for i in range(n):
            d = (keys[order[i]] >> shift) & 2047
            spare[count[d]] = order[i]
            count[d] += 1
        order, spare = spare, order
        shift += 11
    return order


@numba.njit(cache=True)
def _voxel_cells(pts, inv):
    """floor(p * inv) per axis in float32, as PCL; and its min and max over the cloud (numpy's axis
    reductions on an (N, 3) array took 0.45 ms of the stage's 1.1 ms here)."""
    n = pts.shape[0]
    cell = np.empty((n, 3), np.int64)
    lo = np.full(3, np.iinfo(np.int64).max, np.int64)
    hi = np.full(3, np.iinfo(np.int64).min, np.int64)
    for i in range(n):
        for a in range(3):
            c = np.int64(np.floor(pts[i, a] * inv))
            cell[i, a] = c
            lo[a] = min(lo[a], c)
            hi[a] = max(hi[a], c)
    return cell, lo, hi


@numba.njit(cache=True)
def _linear(cell, lo, span):
    n = cell.shape[0]
    out = np.empty(n, np.int64)
    for i in range(n):
        out[i] = (cell[i, 0] - lo[0]) + (cell[i, 1] - lo[1]) * span[0] + (cell[i, 2] - lo[2]) * (span[0] * span[1])
    return out


@numba.njit(cache=True)
def _voxel_centroids(pts, linear, order):
    n = len(order)
    out = np.empty((n, 3), np.float32)
    v = 0
    i = 0
    while i < n:
        key = linear[order[i]]
        sx = np.float32(0.0)
        sy = np.float32(0.0)
        sz = np.float32(0.0)
        j = i
        while j < n and linear[order[j]] == key:  # PCL's CentroidPoint: a float32 sum, then / count
            sx += pts[order[j], 0]
            sy += pts[order[j], 1]
            sz += pts[order[j], 2]
            j += 1
        c = np.float32(j - i)
        out[v, 0] = sx / c
        out[v, 1] = sy / c
        out[v, 2] = sz / c
        v += 1
        i = j
    return out[:v].copy()

def mean_knn_distance(points: np.ndarray, k: int) -> np.ndarray:
    """(N,) float32: each point's mean distance to its ``k`` nearest other points, summed as PCL sums it.

    Exact k nearest neighbours on a uniform grid (numba) rather than a k-d tree: on a 5,640-point
    cloth cloud from the simulator's camera, scipy's cKDTree took 31-45 ms for 21 neighbours here and
    PCL's FLANN tree is as slow (``benchmarks/perception.py`` times both). The points of one cell share
    their 3x3x3 block of candidates, gathered once into contiguous arrays, so the distances are one
    vectorised loop per point; the cell edge is the 90th percentile of a sample's k-th neighbour
    distance, so the block almost always holds a point's k neighbours with room to prove it (the
    k-th distance is within the block's nearest face); a point where it does not widens its own
    block until it does.
    """
    n = len(points)
    sample = points[:: max(1, n // 64)]
    d_sample, _ = cKDTree(points).query(sample, k=min(k + 1, n), workers=1)
    cell = float(np.percentile(d_sample[:, -1], 90))
    lo = points.min(axis=0).astype(np.float64)
    span = points.max(axis=0).astype(np.float64) - lo
    # Keep the dense grid small (at most ~2M cells): a sparse cloud gets coarser cells, still exact.
    cell = max(cell, 1e-6, float(np.cbrt(np.prod(span + 1e-9) / 2e6)))
    cells = np.minimum(((points - lo) * (1.0 / cell)).astype(np.int64), np.iinfo(np.int32).max)
    dims = cells.max(axis=0) + 1
    key = cells[:, 0] + dims[0] * (cells[:, 1] + dims[1] * cells[:, 2])
    return _mean_knn_grid(points, k, lo, cell, cells, dims, key, np.argsort(key, kind="stable"))


@numba.njit(cache=True)
def _gather(cx, cy, cz, ring, dims, start, sx, sy, sz, bx, by, bz):
    """Copy the points of the cells within ``ring`` of (cx, cy, cz) into bx, by, bz; returns their count."""
    m = 0
    x0, x1 = max(cx - ring, 0), min(cx + ring, dims[0] - 1)
    for zc in range(max(cz - ring, 0), min(cz + ring, dims[2] - 1) + 1):
        for yc in range(max(cy - ring, 0), min(cy + ring, dims[1] - 1) + 1):
            base = dims[0] * (yc + dims[1] * zc)
            for j in range(start[base + x0], start[base + x1 + 1]):
                bx[m] = sx[j]
                by[m] = sy[j]
                bz[m] = sz[j]
                m += 1
    return m


@numba.njit(cache=True)
def _guard(p, c, ring, dims, lo, cell):
    """Distance from p to the nearest inner face of its block (inf when the block spans the whole grid)."""
    g = np.inf
    for a in range(3):
        q = np.float64(p[a]) - lo[a]
        if c[a] - ring > 0:
            g = min(g, q - (c[a] - ring) * cell)
        if c[a] + ring < dims[a] - 1:
            g = min(g, (c[a] + ring + 1) * cell - q)
    return g


@numba.njit(cache=True)
def _mean_knn_grid(points, k, lo, cell, cells, dims, key, order):
    n = points.shape[0]
    start = cell_starts(key, dims[0] * dims[1] * dims[2])
    sx = np.empty(n, np.float32)
    sy = np.empty(n, np.float32)
    sz = np.empty(n, np.float32)
    for j in range(n):
        sx[j] = points[order[j], 0]
        sy[j] = points[order[j], 1]
        sz[j] = points[order[j], 2]
    out = np.empty(n, np.float32)
    bx = np.empty(n, np.float32)
    by = np.empty(n, np.float32)
    bz = np.empty(n, np.float32)
    d2 = np.empty(n, np.float32)
    j0 = 0
    while j0 < n:
        c0 = cells[order[j0]]
        j1 = j0
        while j1 < n and key[order[j1]] == key[order[j0]]:
            j1 += 1
        m = _gather(c0[0], c0[1], c0[2], 1, dims, start, sx, sy, sz, bx, by, bz)
        prev_r = -1.0  # the previous point of this cell: its k-th distance bounds this one's
        qx = qy = qz = 0.0
        for jj in range(j0, j1):
            i = order[jj]
            px, py, pz = points[i, 0], points[i, 1], points[i, 2]
            # Triangle inequality: the k + 1 points within prev_r of the previous point q lie within
            # prev_r + |p - q| of p, so nothing farther can be among p's k + 1 nearest. Keeping only
            # candidates inside that radius makes the selection 3-4x shorter.
            bound = np.inf
            if prev_r >= 0.0:
                bound = prev_r + np.sqrt((px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2)
                bound = bound * (1.0 + 1e-5) + 1e-9  # float32 distances against a float64 bound
            ring = 1
            mm = m
            while True:
                if mm >= k + 1:
                    # Only candidates within the guard sphere can be proven nearest: keep those (FLANN's
                    # float32 squared distances); k + 1 of them or more and the k + 1 smallest are exact.
                    g = _guard(points[i], c0, ring, dims, lo, cell)
                    inside = _within(bx, by, bz, mm, px, py, pz, np.float32(min(min(g, bound) ** 2, 3.0e38)), d2)
                    if inside < k + 1 and bound < g:  # rounding at the bound: take the whole guard sphere
                        inside = _within(bx, by, bz, mm, px, py, pz, np.float32(min(g * g, 3.0e38)), d2)
                    if inside >= k + 1:
                        kth = _select(d2, inside, k)  # d2[:k + 1] now holds the k + 1 smallest
                        # The point itself (0) is among them and adds nothing: PCL's sum over k = 1..k.
                        total = 0.0
                        for t in range(k + 1):
                            total += np.sqrt(d2[t])
                        out[i] = np.float32(total / k)
                        prev_r = np.sqrt(np.float64(kth))
                        qx, qy, qz = px, py, pz
                        break
                ring += 1  # this point's k-th neighbour may lie beyond the block: widen it (own copy)
                bound = np.inf
                mm = _gather(c0[0], c0[1], c0[2], ring, dims, start, sx, sy, sz, bx, by, bz)
            if ring > 1:
                m = _gather(c0[0], c0[1], c0[2], 1, dims, start, sx, sy, sz, bx, by, bz)  # the cell's block again
        j0 = j1
    return out


@numba.njit(cache=True)
def _within(bx, by, bz, m, px, py, pz, r2, d2):
    """Squared distances (float32) from p of the candidates within r2, packed into d2; returns their count."""
    inside = 0
    for t in range(m):
        dx = bx[t] - px
        dy = by[t] - py
        dz = bz[t] - pz
        dd = dx * dx + dy * dy + dz * dz
        d2[inside] = dd
        inside += 1 if dd <= r2 else 0
    return inside


@numba.njit(cache=True)
def _select(a, m, k):
    """Reorder a[:m] so that a[k] is its k-th smallest and a[:k] the smaller ones (quickselect, in place); return a[k].

    numba's np.partition allocates and measured ~3 us a call, more than the search around it.
    """
    lo = 0
    hi = m - 1
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i = lo
        j = hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]
