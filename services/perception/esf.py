"""ESF: an (N, 3) float cloud in metres in -> PCL 1.13's 640-bin Ensemble of Shape Functions (float64, sum 1) out.

Follows PCL 1.13's ``pcl::ESFEstimation`` (features/impl/esf.hpp) step for step, in float32 where
PCL computes in float, with PCL's order of float operations (Eigen's SSE sums included), so that
with the same seed it gives PCL's histogram bin for bin (checked against PCL 1.13 in the tests):

1. ``scale_points_unit_sphere``: subtract the float centroid, scale by 32 / (largest distance from
   it), so the cloud fills a sphere of radius 32 voxels in a 64^3 grid.
2. ``voxelize9``: mark every point's voxel and its 26 neighbours occupied.
3. ``computeESF``: draw 20,000 point triples with glibc ``rand() % N``; reject repeated indices,
   triangles with Heron's s(s-a)(s-b)(s-c) <= 0.001 voxel^4 and angles whose acosf is NaN; for each
   triple bin the three angles (A3, weighted by the voxel count of the opposite side / 32), the
   square root of the area (D3) and the three side lengths (D2), each split into in / out / mixed
   by Bresenham walks (``lci``) through the occupancy grid, plus the in-fraction of the mixed sides
   (the D2 ratio histogram). D2 and D3 are binned against the largest sampled value.
4. Weight the 10 histograms (A3 and D3 in/out 0.5, D3 mixed 1, D2 in 0.5, D2 out/mixed 2, ratio 1),
   concatenate, normalise to sum 1.

The random draws use a re-implementation of glibc's ``srand``/``rand`` (the additive-feedback
TYPE_3 generator): ``seed`` is the argument PCL would pass to ``srand`` (taken mod 2^32; as in
glibc, 0 and 1 give the same draws). PCL itself passes ``time(nullptr)``, so this module draws the
triples PCL draws in second ``seed``, and two seeds give two samples of the same distribution.

Speed: the sampling loop, the line walks and the binning are three numba kernels (one core).
The walk reads the minor-axis moves from a table (``_walk_table``) and the angle bins come from a
lookup table built from acosf itself (``_angle_tables``), both exact replacements of PCL's
arithmetic, not approximations.

Bad input raises ValueError with one line (the perception service catches it and publishes an
empty result); there is no empty-result return. Raised for: wrong shape or dtype, fewer than 3
points (empty included), NaN or inf, coordinates beyond float32, fewer than 3 distinct points,
all points collinear, and clouds so close to degenerate that 50 draws per sample (1,000,000 in
all) do not yield 20,000 valid triples. PCL's sampling loop has no bound: it spins forever on 1 or
2 points (every triple repeats an index), on fewer than 3 distinct points and on collinear clouds
whose coordinates are exact after scaling (every Heron product is exactly 0, every triple is
rejected); a collinear cloud whose coordinates round does finish in PCL, with a histogram made of
float32 rounding noise (triangles of spurious area). We raise for every cloud within 7.5e-6 of its
radius of one line (where PCL's own area rule rejects every triple in exact arithmetic), before
sampling. (An empty cloud makes PCL return no signature at all.)
"""

from __future__ import annotations

import math
import operator

import numba
import numpy as np

BINS = 64  # PCL 1.13 features/impl/esf.hpp: binsize = 64
GRID = 64  # PCL 1.13 features/esf.h: GRIDSIZE 64 (voxels per axis)
GRID_H = GRID // 2  # GRIDSIZE_H: the cloud is scaled to a sphere of radius 32 voxels
SAMPLES = 20_000  # PCL 1.13 esf.hpp: sample_size = 20000 triples
MAX_DRAWS_PER_SAMPLE = 50  # our bound on the rejection sampling (PCL has none); ~1.00 draws/sample on real clouds
OUTPUT_SIZE = 10 * BINS

# PCL 1.13 esf.hpp: a triple is rejected when Heron's s(s-a)(s-b)(s-c) <= 0.001f (voxel^4).
_MIN_HERON = 0.001
# Every point within this distance (voxels) of one line makes every triangle's area at most
# 2 * 64 * d + 2 * d^2 < sqrt(0.001) voxel^2, so PCL's own rule rejects every triple: the cloud is
# collinear as far as ESF is concerned (7.5e-6 of the cloud's radius).
_COLLINEAR_TOL = math.sqrt(_MIN_HERON) / 130.0

# PCL 1.13 esf.hpp: weights[10] = {0.5, 0.5, 0.5, 0.5, 0.5, 1, 1, 2, 2, 2}, and h_in and
# h_mix_ratio are further multiplied by 0.5. Output order: A3 in/out/mix, D3 in/out/mix,
# D2 in/out/mix, D2 ratio.
_WEIGHTS = np.repeat(np.array([0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 0.5 * 1.0, 2.0, 2.0, 0.5 * 2.0]), BINS)

_OK, _FEW_DISTINCT, _BAD_RANGE, _COLLINEAR = 0, 1, 2, 3  # _scaled_cloud status


@numba.njit(cache=True)
def _glibc_srand(seed):
    """glibc ``srand(seed)`` for the TYPE_3 generator: (31 state words, front index, rear index).

    Park-Miller LCG (16807 * word mod 2^31 - 1, computed as glibc does in an int32_t) fills the 31
    words, the front pointer starts 3 words ahead of the rear (rand_sep = 3), then 310 outputs are
    discarded. ``rand()`` is then r[front] += r[rear] (mod 2^32), returned >> 1.
    """
    state = np.empty(31, dtype=np.int64)
    if seed == 0:
        seed = 1  # glibc: "We must make sure the seed is not 0."
    word = seed - 4294967296 if seed >= 2147483648 else seed  # glibc holds it in an int32_t
    state[0] = seed
    for i in range(1, 31):
        # C division truncates towards zero (word is negative for seeds >= 2^31).
        hi = abs(word) // 127773
        if word < 0:
            hi = -hi
        lo = word - hi * 127773
        word = 16807 * lo - 2836 * hi
        if word < 0:
            word += 2147483647
        state[i] = word
    front = 3
    rear = 0
    for _ in range(310):
        state[front] = (state[front] + state[rear]) & 0xFFFFFFFF
        front += 1
        rear += 1
        if front >= 31:
            front = 0
        elif rear >= 31:
            rear = 0
    return state, front, rear


@numba.njit(cache=True)
def _glibc_rand_sequence(seed, count):
    """The first ``count`` values of glibc ``rand()`` after ``srand(seed)`` (for tests)."""
    state, front, rear = _glibc_srand(seed)
    out = np.empty(count, dtype=np.int64)
    for k in range(count):
        val = (state[front] + state[rear]) & 0xFFFFFFFF
        state[front] = val
        front += 1
        rear += 1
        if front >= 31:
            front = 0
        elif rear >= 31:
            rear = 0
        out[k] = val >> 1
    return out


def _walk_table() -> np.ndarray:
    """Minor-axis steps of PCL's Bresenham walk: entry (l, m, j) = 1 if step j moves the minor axis.

    PCL 1.13 esf.hpp ``lci`` moves a minor axis when its error term err > 0, err starting at 2m - l
    and changing by +2m per step and -2l per minor move (l = major extent, m = minor extent). By
    induction the minor offset after j steps is ceil((2mj - l) / 2l) = floor((2mj + l - 1) / 2l),
    a function of (l, m, j) alone, so the walk reads its moves from this table instead of carrying
    error terms (checked against the error-term walk in the tests).
    Flat uint8 (64 * 64 * 64), index (l * 64 + m) * 64 + j, for 1 <= j < l <= 63, m <= l.
    """
    l = np.arange(GRID).reshape(-1, 1, 1)
    m = np.arange(GRID).reshape(1, -1, 1)
    j = np.arange(GRID).reshape(1, 1, -1)
    offset = (2 * m * j + l - 1) // np.maximum(2 * l, 1)
    moves = np.zeros_like(offset)
    moves[:, :, 1:] = offset[:, :, 1:] - offset[:, :, :-1]
    moves = np.where((m <= l) & (j < l), moves, 0)
    return np.ascontiguousarray(moves.astype(np.uint8).ravel())


_WALK = _walk_table()


@numba.njit(cache=True)
def _angle_bin(d):
    """PCL 1.13 esf.hpp: th = (int) pcl_round(acos(|dot|) / (pi/2) * 63), float; -1 for NaN (|dot| > 1)."""
    pih = np.float32(math.pi) / np.float32(2.0)
    t = np.float32(math.acos(abs(d))) / pih * np.float32(63.0)  # acosf, the libm call PCL makes
    if not (t == t):
        # acosf of |dot| > 1 (rounding) is NaN; PCL's (int) cast gives INT_MIN and rejects the triple.
        return -1
    return int(math.floor(t + np.float32(0.5)))  # pcl_round(float): floor(x + 0.5f) for x >= 0


ANGLE_CELLS = 4096  # cells of |dot| in [0, 1] for the angle-bin lookup; each holds at most one bin edge


@numba.njit(cache=True)
def _angle_tables(cells):
    """Lookup tables that give ``_angle_bin`` without calling acosf: (top, edge, ok).

    The bin falls as |dot| grows, so in cell c = (int)(|dot| * cells) it is top[c] + (|dot| < edge[c]):
    top[c] = the bin at the cell's largest float, edge[c] = the smallest float of the cell already
    in bin top[c] (-1 when the whole cell is). Built from acosf itself (bisection on the float32 bit
    patterns), so the lookup matches PCL's acosf bin for bin. ok = False if some cell holds more
    than one bin edge (then the caller keeps calling acosf).
    """
    top = np.zeros(cells + 1, dtype=np.int64)
    edge = np.full(cells + 1, np.float32(-1.0), dtype=np.float32)
    box = np.zeros(1, dtype=np.float32)
    bits = box.view(np.uint32)
    ok = True
    for c in range(cells + 1):
        lo = np.float32(c) / np.float32(cells)  # exact: cells is a power of two
        box[0] = np.float32(c + 1) / np.float32(cells) if c < cells else np.float32(1.0)
        if c < cells:
            bits[0] -= np.uint32(1)  # the largest float32 below the next cell
        hi = box[0]
        t_hi = _angle_bin(hi)
        t_lo = _angle_bin(lo)
        top[c] = t_hi
        if t_lo == t_hi:
            continue
        if t_lo != t_hi + 1:
            ok = False
            continue
        box[0] = lo
        lo_bits = bits[0]
        box[0] = hi
        hi_bits = bits[0]
        while hi_bits - lo_bits > 1:  # invariant: bin(lo) = t_hi + 1, bin(hi) = t_hi
            mid = lo_bits + (hi_bits - lo_bits) // np.uint32(2)
            bits[0] = mid
            if _angle_bin(box[0]) == t_hi:
                hi_bits = mid
            else:
                lo_bits = mid
        bits[0] = hi_bits
        edge[c] = box[0]
    return top, edge, ok


_ANGLE_TOP, _ANGLE_EDGE, _ANGLE_TABLE_OK = _angle_tables(ANGLE_CELLS)


@numba.njit(cache=True)
def _scaled_cloud(pts, collinear_tol):
    """PCL 1.13 esf.hpp scale_points_unit_sphere: (status, flat float32 xyz scaled to radius 32).

    compute3DCentroid into an Eigen::Vector4f (float sums in point order, divided by N),
    demeanPointCloud in float, distance to the origin with euclideanDistance ((x^2 + y^2) + z^2 in
    float), scale = 1.0f / max_distance * 32, transformPointCloud (x * scale, exact otherwise).
    Also rejects clouds with fewer than 3 distinct points or all points on one line.
    """
    n_pts = pts.shape[0]
    xyz = np.empty(3 * n_pts, dtype=np.float32)
    # At least 3 distinct points (in float32, as PCL holds them), else every triangle is flat.
    j = -1
    for i in range(1, n_pts):
        if pts[i, 0] != pts[0, 0] or pts[i, 1] != pts[0, 1] or pts[i, 2] != pts[0, 2]:
            j = i
            break
    if j < 0:
        return _FEW_DISTINCT, xyz
    k = -1
    for i in range(j + 1, n_pts):
        if (pts[i, 0] != pts[0, 0] or pts[i, 1] != pts[0, 1] or pts[i, 2] != pts[0, 2]) and (
            pts[i, 0] != pts[j, 0] or pts[i, 1] != pts[j, 1] or pts[i, 2] != pts[j, 2]
        ):
            k = i
            break
    if k < 0:
        return _FEW_DISTINCT, xyz

    cx = np.float32(0.0)
    cy = np.float32(0.0)
    cz = np.float32(0.0)
    for i in range(n_pts):
        cx += pts[i, 0]
        cy += pts[i, 1]
        cz += pts[i, 2]
    fn = np.float32(n_pts)
    cx /= fn
    cy /= fn
    cz /= fn
    max_d = np.float32(0.0)
    for i in range(n_pts):
        x = pts[i, 0] - cx
        y = pts[i, 1] - cy
        z = pts[i, 2] - cz
        xyz[3 * i] = x
        xyz[3 * i + 1] = y
        xyz[3 * i + 2] = z
        d = np.float32(math.sqrt(x * x + y * y + z * z))
        if d > max_d:
            max_d = d
    scale = np.float32(1.0) / max_d * np.float32(32.0)
    if not (max_d > 0.0) or not math.isfinite(max_d) or not math.isfinite(scale):
        return _BAD_RANGE, xyz
    for i in range(3 * n_pts):
        xyz[i] = xyz[i] * scale

    # Collinear: every point within collinear_tol voxels of the line through point 0 and the point
    # farthest from it. PCL rejects every triple of such a cloud and never leaves its loop.
    far = 0
    far_d = 0.0
    for i in range(n_pts):
        ex = np.float64(xyz[3 * i]) - xyz[0]
        ey = np.float64(xyz[3 * i + 1]) - xyz[1]
        ez = np.float64(xyz[3 * i + 2]) - xyz[2]
        d2 = ex * ex + ey * ey + ez * ez
        if d2 > far_d:
            far_d = d2
            far = i
    if far_d == 0.0:
        return _COLLINEAR, xyz
    norm = math.sqrt(far_d)
    ux = (np.float64(xyz[3 * far]) - xyz[0]) / norm
    uy = (np.float64(xyz[3 * far + 1]) - xyz[1]) / norm
    uz = (np.float64(xyz[3 * far + 2]) - xyz[2]) / norm
    off = 0.0
    for i in range(n_pts):
        ex = np.float64(xyz[3 * i]) - xyz[0]
        ey = np.float64(xyz[3 * i + 1]) - xyz[1]
        ez = np.float64(xyz[3 * i + 2]) - xyz[2]
        qx = ey * uz - ez * uy
        qy = ez * ux - ex * uz
        qz = ex * uy - ey * ux
        off = max(off, qx * qx + qy * qy + qz * qz)
    if math.sqrt(off) <= collinear_tol:
        return _COLLINEAR, xyz
    return _OK, xyz


@numba.njit(cache=True)
def _voxelize(xyz):
    """Voxel (x, y, z) per point and PCL 1.13 esf.hpp voxelize9's occupancy grid (flat, (x * 64 + y) * 64 + z).

    Voxel = c < 0 ? floor(c) + GRIDSIZE_H : ceil(c) + GRIDSIZE_H - 1 per axis; every point's voxel
    and its 26 neighbours inside the grid are occupied. Clamped to the grid: float rounding of the
    scale can put the farthest point at 32.000004, which PCL turns into index 64 and reads past
    its grid; we keep it in the last voxel.
    """
    n_pts = xyz.shape[0] // 3
    vox = np.empty(3 * n_pts, dtype=np.int64)
    for i in range(3 * n_pts):
        c = xyz[i]
        v = math.floor(c) + GRID_H if c < 0.0 else math.ceil(c) + GRID_H - 1
        vox[i] = min(max(v, 0), GRID - 1)
    lut = np.zeros(64 * 64 * 64, dtype=np.uint8)
    for i in range(n_pts):
        vx = vox[3 * i]
        vy = vox[3 * i + 1]
        vz = vox[3 * i + 2]
        for ax in range(max(vx - 1, 0), min(vx + 2, 64)):
            for ay in range(max(vy - 1, 0), min(vy + 2, 64)):
                base = (ax * 64 + ay) * 64
                for az in range(max(vz - 1, 0), min(vz + 2, 64)):
                    lut[base + az] = 1
    return vox, lut


@numba.njit(cache=True)
def _sample(xyz, seed, samples, max_draws, angle_top, angle_edge, use_table):
    """PCL 1.13 esf.hpp computeESF's sampling loop: (accepted, triples, angle bins, D2 and D3 values).

    Draws triples with glibc rand() % N until ``samples`` pass PCL's tests or ``max_draws`` are spent.
    Per accepted sample s: point indices tri[3s:3s+3], angle bins th[3s:3s+3] (PCL's th1, th2, th3:
    the angles at p1, p3, p2, folded into [0, 90] degrees by PCL's |dot|), side lengths
    d2[3s:3s+3] (1-2, 1-3, 2-3) and d3[s] = sqrt(area).
    """
    n_pts = xyz.shape[0] // 3
    U = np.uint64
    tri = np.empty(3 * samples, dtype=np.int64)
    th = np.empty(3 * samples, dtype=np.int64)
    d2v = np.empty(3 * samples, dtype=np.float32)
    d3v = np.empty(samples, dtype=np.float32)
    state, front, rear = _glibc_srand(seed)
    inv_n = 1.0 / n_pts
    half = np.float32(0.5)
    one = np.float32(1.0)
    min_heron = np.float32(0.001)
    fcells = np.float32(angle_top.shape[0] - 1)
    accepted = 0
    draws = 0
    i1 = 0
    i2 = 0
    i3 = 0
    dots = np.empty(3, dtype=np.float32)
    bins = np.empty(3, dtype=np.int64)
    while accepted < samples and draws < max_draws:
        draws += 1
        # PCL 1.13 esf.hpp: index = rand() % maxindex, three draws per attempt, even when rejected.
        for t in range(3):
            val = (state[U(front)] + state[U(rear)]) & 0xFFFFFFFF
            state[U(front)] = val
            front += 1
            rear += 1
            if front >= 31:
                front = 0
            elif rear >= 31:
                rear = 0
            r = val >> 1
            # r % n_pts without a 64-bit division: the double quotient is off by at most one.
            idx = r - int(r * inv_n) * n_pts
            if idx < 0:
                idx += n_pts
            elif idx >= n_pts:
                idx -= n_pts
            if t == 0:
                i1 = idx
            elif t == 1:
                i2 = idx
            else:
                i3 = idx
        if i1 == i2 or i1 == i3 or i2 == i3:
            continue
        o1 = U(3 * i1)
        o2 = U(3 * i2)
        o3 = U(3 * i3)
        p1x, p1y, p1z = xyz[o1], xyz[o1 + U(1)], xyz[o1 + U(2)]
        p2x, p2y, p2z = xyz[o2], xyz[o2 + U(1)], xyz[o2 + U(2)]
        p3x, p3y, p3z = xyz[o3], xyz[o3 + U(1)], xyz[o3 + U(2)]
        # v21 = p2 - p1, v31 = p3 - p1, v23 = p2 - p3 (Eigen::Vector4f, w = 0). Eigen's SSE
        # reduction sums a Vector4f as (x + z) + (y + w), so norms and dots use that order.
        ax_, ay_, az_ = p2x - p1x, p2y - p1y, p2z - p1z
        bx_, by_, bz_ = p3x - p1x, p3y - p1y, p3z - p1z
        cx_, cy_, cz_ = p2x - p3x, p2y - p3y, p2z - p3z
        a = np.float32(math.sqrt((ax_ * ax_ + az_ * az_) + ay_ * ay_))
        b = np.float32(math.sqrt((bx_ * bx_ + bz_ * bz_) + by_ * by_))
        c = np.float32(math.sqrt((cx_ * cx_ + cz_ * cz_) + cy_ * cy_))
        s = (a + b + c) * half
        heron = s * (s - a) * (s - b) * (s - c)
        # PCL 1.13 esf.hpp: if (s * (s-a) * (s-b) * (s-c) <= 0.001f) reject.
        if heron <= min_heron:
            continue
        ax_, ay_, az_ = ax_ / a, ay_ / a, az_ / a  # Eigen normalize(): v /= sqrt(squaredNorm)
        bx_, by_, bz_ = bx_ / b, by_ / b, bz_ / b
        cx_, cy_, cz_ = cx_ / c, cy_ / c, cz_ / c
        # PCL 1.13 esf.hpp: th1 = angle(v21, v31), th2 = angle(v23, v31), th3 = angle(v23, v21);
        # a triple with any bin outside [0, 64) (NaN from |dot| > 1) is rejected.
        dots[0] = abs((ax_ * bx_ + az_ * bz_) + ay_ * by_)
        dots[1] = abs((cx_ * bx_ + cz_ * bz_) + cy_ * by_)
        dots[2] = abs((cx_ * ax_ + cz_ * az_) + cy_ * ay_)
        bad = False
        for t in range(3):
            d = dots[U(t)]
            if d > one:
                bad = True
            elif use_table:
                cell = U(int(d * fcells))  # exact: fcells is a power of two
                bins[U(t)] = angle_top[cell] + (1 if d < angle_edge[cell] else 0)
            else:
                bins[U(t)] = _angle_bin(d)
                bad = bad or bins[U(t)] < 0 or bins[U(t)] >= 64
        if bad:
            continue
        o = U(3 * accepted)
        tri[o] = i1
        tri[o + U(1)] = i2
        tri[o + U(2)] = i3
        th[o] = bins[0]
        th[o + U(1)] = bins[1]
        th[o + U(2)] = bins[2]
        # D2: pcl::euclideanDistance, (dx^2 + dy^2) + dz^2 with d = second - first, in float.
        ex, ey, ez = p2x - p1x, p2y - p1y, p2z - p1z
        d2v[o] = np.float32(math.sqrt(ex * ex + ey * ey + ez * ez))
        ex, ey, ez = p3x - p1x, p3y - p1y, p3z - p1z
        d2v[o + U(1)] = np.float32(math.sqrt(ex * ex + ey * ey + ez * ez))
        ex, ey, ez = p3x - p2x, p3y - p2y, p3z - p2z
        d2v[o + U(2)] = np.float32(math.sqrt(ex * ex + ey * ey + ez * ez))
        # D3 = sqrt(sqrt(Heron)) = sqrt(area).
        d3v[U(accepted)] = np.float32(math.sqrt(np.float32(math.sqrt(heron))))
        accepted += 1
    return accepted, tri, th, d2v, d3v


@numba.njit(cache=True)
def _lines_and_classes(samples, tri, th, vox, lut, walk):
    """PCL 1.13 esf.hpp lci on the sides 1-2, 1-3, 2-3 of each triple, and what computeESF makes of it.

    Returns (counts, side classes (3 * samples), triple classes (samples)); counts (10, 64) holds
    the A3 rows (0-2, voxel counts / 32) and the D2 ratio row (9) so far.
    lci is a 3-D Bresenham along the dominant axis (ties: x, then y, then z) that visits max(l, 1)
    voxels, l = steps on that axis: the start voxel and the l - 1 after it, so the end voxel is not
    looked at. The minor-axis moves come from ``walk`` (see _walk_table).
    """
    U = np.uint64
    half = np.float32(0.5)
    f63 = np.float32(63.0)
    counts = np.zeros((10, 64), dtype=np.float64)
    a3 = np.zeros(3 * 64, dtype=np.int64)  # sums of voxel counts; PCL adds count / 32.0f (exact)
    side_cls = np.empty(3 * samples, dtype=np.int64)
    tri_cls = np.empty(samples, dtype=np.int64)
    line_in = np.empty(3, dtype=np.int64)
    line_n = np.empty(3, dtype=np.int64)
    for sample in range(samples):
        o = U(3 * sample)
        for side in range(3):
            # sides in PCL's order: (p1, p2), (p1, p3), (p2, p3)
            u = U(3 * tri[o + U(1 if side == 2 else 0)])
            w = U(3 * tri[o + U(1 if side == 0 else 2)])
            ux, uy, uz = vox[u], vox[u + U(1)], vox[u + U(2)]
            dx = vox[w] - ux
            dy = vox[w + U(1)] - uy
            dz = vox[w + U(2)] - uz
            lx = abs(dx)
            ly = abs(dy)
            lz = abs(dz)
            # Flat grid index (x * 64 + y) * 64 + z: a step moves 4096 on x, 64 on y, 1 on z.
            sx = -4096 if dx < 0 else 4096
            sy = -64 if dy < 0 else 64
            sz = -1 if dz < 0 else 1
            if lx >= ly and lx >= lz:
                major, s_major, m_a, s_a, m_b, s_b = lx, sx, ly, sy, lz, sz
            elif ly >= lx and ly >= lz:
                major, s_major, m_a, s_a, m_b, s_b = ly, sy, lx, sx, lz, sz
            else:
                major, s_major, m_a, s_a, m_b, s_b = lz, sz, ly, sy, lx, sx
            pos = U((ux * 64 + uy) * 64 + uz)
            inside = np.int64(lut[pos])
            row_a = U((major * 64 + m_a) * 64)
            row_b = U((major * 64 + m_b) * 64)
            us_major = U(s_major)  # two's complement: adding U(-k) subtracts k
            us_a = U(s_a)
            us_b = U(s_b)
            for step in range(1, major):
                pos += us_major + U(walk[row_a + U(step)]) * us_a + U(walk[row_b + U(step)]) * us_b
                inside += lut[pos]
            count = max(major, 1)
            # PCL 1.13 esf.hpp lci: in (0) if voxel_in >= voxelcount - 1, out (1) if voxel_in <= 7,
            # else mixed (2), whose in-fraction goes to the ratio histogram:
            # h_mix_ratio[pcl_round(ratio * 63)]++ with ratio = (float) voxel_in / voxelcount.
            if inside >= count - 1:
                cls = 0
            elif inside <= 7:
                cls = 1
            else:
                cls = 2
                counts[9, U(int(math.floor(np.float32(inside) / np.float32(count) * f63 + half)))] += 1.0
            side_cls[o + U(side)] = cls
            line_in[U(side)] = inside
            line_n[U(side)] = count
        # PCL 1.13 esf.hpp: the triple is out when its three lines hold <= 21 occupied voxels
        # together, in when fewer than 4 of their voxels are empty, else mixed. A3: each angle
        # weighted by the voxel count of the side opposite it (th1 <- side 2-3, th2 <- 1-2, th3 <- 1-3).
        in_sum = line_in[0] + line_in[1] + line_in[2]
        n_sum = line_n[0] + line_n[1] + line_n[2]
        if in_sum <= 21:
            cls = 1
        elif n_sum - in_sum < 4:
            cls = 0
        else:
            cls = 2
        tri_cls[U(sample)] = cls
        a3[U(64 * cls + th[o])] += line_n[2]
        a3[U(64 * cls + th[o + U(1)])] += line_n[0]
        a3[U(64 * cls + th[o + U(2)])] += line_n[1]
    for cls in range(3):
        for t in range(64):
            counts[cls, t] = a3[64 * cls + t] / 32.0
    return counts, side_cls, tri_cls


@numba.njit(cache=True)
def _bin_lengths(counts, d2v, side_cls, d3v, tri_cls):
    """PCL 1.13 esf.hpp: D2 and D3 binned against the largest sampled value, index =
    (int) pcl_round(v / max * 63) in float, into counts rows 3-5 (D3) and 6-8 (D2) by class."""
    half = np.float32(0.5)
    f63 = np.float32(63.0)
    maxd2 = np.float32(0.0)
    for i in range(d2v.shape[0]):
        maxd2 = max(maxd2, d2v[i])
    maxd3 = np.float32(0.0)
    for i in range(d3v.shape[0]):
        maxd3 = max(maxd3, d3v[i])
    for i in range(d3v.shape[0]):
        b3 = int(math.floor(d3v[i] / maxd3 * f63 + half))
        if 0 <= b3 < 64:
            counts[3 + tri_cls[i], b3] += 1.0
    for i in range(d2v.shape[0]):
        counts[6 + side_cls[i], int(math.floor(d2v[i] / maxd2 * f63 + half))] += 1.0
    return counts


def _as_cloud(points: np.ndarray) -> np.ndarray:
    """``points`` as C-contiguous (N, 3) float32 (PCL's PointXYZ); ValueError for shape, dtype, count, NaN/inf."""
    arr = np.asarray(points)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"esf: points must have shape (N, 3), got {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"esf: points must be real numbers, got dtype {arr.dtype}")
    if len(arr) < 3:
        raise ValueError(f"esf: need at least 3 points for a triangle, got {len(arr)}")
    if not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr).all(axis=1)).sum())
        raise ValueError(f"esf: {bad} of {len(arr)} points are NaN or inf")
    with np.errstate(over="ignore"):  # values beyond float32 become inf here and are caught next
        pts = np.ascontiguousarray(arr, dtype=np.float32)
    if not np.isfinite(pts).all():
        raise ValueError("esf: coordinates exceed the float32 range PCL computes in")
    return pts


def esf(points: np.ndarray, *, seed: int) -> np.ndarray:
    """PCL 1.13's ``ESFEstimation`` histogram of ``points`` ((N, 3) metres): (640,) float64 summing to 1.

    Ten 64-bin histograms in PCL's order: A3 in/out/mixed, D3 in/out/mixed, D2 in/out/mixed,
    D2 ratio, weighted as PCL weights them. ``seed`` seeds the glibc-compatible generator that draws
    the 20,000 triples (PCL seeds it with ``time(nullptr)``); the same seed repeats exactly.
    Degenerate clouds, on which PCL never returns, raise ValueError (see the module docstring).
    """
    seed = operator.index(seed) & 0xFFFFFFFF  # srand takes an unsigned int
    pts = _as_cloud(points)
    status, xyz = _scaled_cloud(pts, _COLLINEAR_TOL)
    if status == _FEW_DISTINCT:
        raise ValueError(f"esf: need at least 3 distinct points, the {len(pts)} points have fewer")
    if status == _BAD_RANGE:
        raise ValueError("esf: the cloud's extent is zero or beyond the float32 range PCL computes in")
    if status == _COLLINEAR:
        raise ValueError(f"esf: all {len(pts)} points are collinear, so every triangle is flat")
    max_draws = MAX_DRAWS_PER_SAMPLE * SAMPLES
    accepted, tri, th, d2v, d3v = _sample(xyz, seed, SAMPLES, max_draws, _ANGLE_TOP, _ANGLE_EDGE, _ANGLE_TABLE_OK)
    if accepted < SAMPLES:
        raise ValueError(
            f"esf: only {accepted} of {SAMPLES} non-flat point triples in {max_draws} draws"
            " (cloud nearly collinear or mostly duplicate points)"
        )
    vox, lut = _voxelize(xyz)
    counts, side_cls, tri_cls = _lines_and_classes(SAMPLES, tri, th, vox, lut, _WALK)
    counts = _bin_lengths(counts, d2v, side_cls, d3v, tri_cls)
    hist = counts.ravel() * _WEIGHTS
    # PCL 1.13 esf.hpp: hist[i] /= sum(hist).
    return hist / hist.sum()
