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
    inv = np.float32(1.0) / np.float32(leaf)
    cell = np.floor(pts * inv).astype(np.int64)
    lo = cell.min(axis=0)
    span = cell.max(axis=0) - lo + 1
    if int(np.prod(span)) > np.iinfo(np.int32).max:
        # PCL warns and returns the input unchanged; a caller of this function wants to know.
        raise ValueError(f"voxel_grid: leaf {leaf} m is too small for a cloud spanning {span.tolist()} voxels")
    ijk = cell - lo
    linear = ijk[:, 0] + ijk[:, 1] * span[0] + ijk[:, 2] * (span[0] * span[1])
    voxels, inverse, counts = np.unique(linear, return_inverse=True, return_counts=True)
    out = np.empty((len(voxels), 3), np.float32)
    for axis in range(3):
        out[:, axis] = np.bincount(inverse, weights=pts[:, axis], minlength=len(voxels)) / counts
    return out


def mean_knn_distance(points: np.ndarray, k: int) -> np.ndarray:
    """(N,) float32: each point's mean distance to its ``k`` nearest other points, summed as PCL sums it.

    Exact k nearest neighbours on a uniform grid (numba) rather than scipy's cKDTree: on a
    5,640-point cloth cloud from the simulator's camera, cKDTree's query of 21 neighbours took
    31-45 ms here, the grid about 1/10 of that (``benchmarks/perception.py`` times both stages).
    The cell edge is the median k-th neighbour distance of a sample (found with cKDTree), so a
    point's 3x3x3 block usually holds its k neighbours; a point whose k-th candidate lies beyond
    what the block guarantees widens its block until it does.
    """
    n = len(points)
    sample = points[:: max(1, n // 64)]
    d_sample, _ = cKDTree(points).query(sample, k=k + 1, workers=1)
    cell = float(np.median(d_sample[:, -1]))
    lo = points.min(axis=0).astype(np.float64)
    span = points.max(axis=0).astype(np.float64) - lo
    # Keep the dense grid small (at most ~2M cells): a sparse cloud gets coarser cells, still exact.
    cell = max(cell, 1e-6, float(np.cbrt(np.prod(span + 1e-9) / 2e6)))
    return _mean_knn_grid(points, k, lo, cell)


@numba.njit(cache=True)
def _mean_knn_grid(points, k, lo, cell):
    n = points.shape[0]
    inv = 1.0 / cell
    ci = np.empty((n, 3), np.int64)
    dims = np.zeros(3, np.int64)
    for i in range(n):
        for a in range(3):
            c = int((points[i, a] - lo[a]) * inv)
            ci[i, a] = c
            if c + 1 > dims[a]:
                dims[a] = c + 1
    ncell = dims[0] * dims[1] * dims[2]
    key = ci[:, 0] + dims[0] * (ci[:, 1] + dims[1] * ci[:, 2])
    order = np.argsort(key, kind="mergesort")
    start = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        start[key[i] + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    sx = np.empty(n, np.float64)
    sy = np.empty(n, np.float64)
    sz = np.empty(n, np.float64)
    for j in range(n):
        sx[j] = points[order[j], 0]
        sy[j] = points[order[j], 1]
        sz[j] = points[order[j], 2]
    out = np.empty(n, np.float32)
    buf = np.empty(n, np.float32)
    gx0 = np.empty(3, np.int64)
    gx1 = np.empty(3, np.int64)
    for i in range(n):
        px = np.float64(points[i, 0])
        py = np.float64(points[i, 1])
        pz = np.float64(points[i, 2])
        ring = 1
        while True:
            for a in range(3):
                gx0[a] = max(ci[i, a] - ring, 0)
                gx1[a] = min(ci[i, a] + ring, dims[a] - 1)
            m = 0
            for cz in range(gx0[2], gx1[2] + 1):
                for cy in range(gx0[1], gx1[1] + 1):
                    base = dims[0] * (cy + dims[1] * cz)
                    for j in range(start[base + gx0[0]], start[base + gx1[0] + 1]):
                        dx = sx[j] - px
                        dy = sy[j] - py
                        dz = sz[j] - pz
                        buf[m] = np.float32(dx * dx + dy * dy + dz * dz)  # FLANN's float32 squared distance
                        m += 1
            # The block holds every point within `guard` of p: the distance to its nearest inner face.
            guard = 1e300
            for a in range(3):
                q = np.float64(points[i, a]) - lo[a]
                if gx0[a] > 0:
                    guard = min(guard, q - gx0[a] * cell)
                if gx1[a] < dims[a] - 1:
                    guard = min(guard, (gx1[a] + 1) * cell - q)
            if m >= k + 1:
                kth = _select(buf, m, k)  # buf[:k + 1] now holds the k + 1 smallest
                if kth <= guard * guard or guard == 1e300:
                    # The point itself (0) is among them and adds nothing: PCL's sum over k = 1..k.
                    total = 0.0
                    for t in range(k + 1):
                        total += np.sqrt(buf[t])
                    out[i] = np.float32(total / k)
                    break
            ring += 1
    return out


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
