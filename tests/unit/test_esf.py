"""ESF (services.perception.esf): properties of PCL 1.13's Ensemble of Shape Functions on clouds of known geometry.

Clouds come from tests/pcl/clouds.py (~1,500 points at ~1 cm spacing) plus a few built here. No
expected histogram is copied from our own output: the checks are invariances, separations, closed
forms, glibc's documented rand() values, a literal transcription of PCL's lci walk, and, when the
PCL reference program can be built, PCL itself.
"""

from __future__ import annotations

import ctypes
import ctypes.util

import numpy as np
import pytest

from services.perception import esf as esf_mod
from services.perception.esf import esf
from tests.pcl import clouds as C

SHAPES = ("plane", "fold", "tube", "sphere_cap")
# PCL 1.13 esf.hpp weights per 64-bin row (h_in and h_mix_ratio carry an extra 0.5).
ROW_WEIGHTS = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 0.5, 2.0, 2.0, 1.0])


def l1(a, b) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).sum())


def raw_rows(h: np.ndarray) -> np.ndarray:
    """(10, 64) histogram rows with PCL's weights taken out (counts up to one common factor)."""
    return h.reshape(10, 64) / ROW_WEIGHTS[:, None]


def merged(h: np.ndarray, rows: slice) -> np.ndarray:
    """One shape function with its in/out/mixed split merged, normalised to sum 1."""
    r = raw_rows(h)[rows].sum(0)
    return r / r.sum()


def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rot_z @ rot_y @ rot_x


@pytest.fixture(scope="module")
def clouds() -> dict[str, np.ndarray]:
    return {name: C.CLOUDS[name](0).astype(np.float64) for name in SHAPES}


@pytest.fixture(scope="module")
def hists(clouds) -> dict[str, list[np.ndarray]]:
    """Four seeds per shape."""
    return {name: [esf(pts, seed=s) for s in (1, 2, 3, 4)] for name, pts in clouds.items()}


# ---- output and seeding --------------------------------------------------------------------------------
@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", SHAPES)
def test_shape_dtype_and_sum(hists, name):
    h = hists[name][0]
    assert h.shape == (640,) and h.dtype == np.float64
    assert np.isfinite(h).all() and (h >= 0).all()
    assert h.sum() == pytest.approx(1.0, abs=1e-12)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", SHAPES)
def test_same_seed_repeats_other_seed_differs_a_little(clouds, hists, name):
    first = hists[name][0]
    assert np.array_equal(esf(clouds[name], seed=1), first)
    for other in hists[name][1:]:
        assert not np.array_equal(other, first)
        # PCL against itself with different draws: 0.05-0.08 on these clouds
        assert l1(other, first) < 0.15


@pytest.mark.timeout(60)
def test_seed_is_srands_unsigned_int(clouds):
    pts = clouds["plane"]
    h1 = esf(pts, seed=1)
    assert np.array_equal(esf(pts, seed=0), h1)  # glibc: srand(0) is srand(1)
    assert np.array_equal(esf(pts, seed=2**32 + 1), h1)  # srand takes an unsigned int
    assert np.array_equal(esf(pts, seed=-1), esf(pts, seed=2**32 - 1))
    with pytest.raises(TypeError):
        esf(pts, seed=1.5)


@pytest.mark.timeout(30)
def test_glibc_rand_known_values():
    # glibc's documented sequence after srand(1) (the C standard's "rand() without srand").
    assert list(esf_mod._glibc_rand_sequence(1, 5)) == [1804289383, 846930886, 1681692777, 1714636915, 1957747793]
    assert list(esf_mod._glibc_rand_sequence(0, 3)) == list(esf_mod._glibc_rand_sequence(1, 3))


@pytest.mark.timeout(30)
def test_glibc_rand_matches_libc_when_it_is_glibc():
    name = ctypes.util.find_library("c")
    libc = ctypes.CDLL(name) if name else None
    if libc is None or not hasattr(libc, "gnu_get_libc_version"):
        pytest.skip("not glibc")
    for seed in (1, 42, 2**31 - 1, 2**31, 2**31 + 5, 4_000_000_000, 2**32 - 1):
        libc.srand(ctypes.c_uint(seed))
        expected = [libc.rand() for _ in range(1000)]
        assert list(esf_mod._glibc_rand_sequence(seed, 1000)) == expected, seed


# ---- the exact replacements inside the kernels ----------------------------------------------------------
def pcl_lci(lut: np.ndarray, a, b) -> tuple[int, int]:
    """PCL 1.13 esf.hpp lci transcribed literally (error terms and all): (voxel_in, voxelcount)."""
    act = list(a)
    d = [b[i] - a[i] for i in range(3)]
    inc = [-1 if v < 0 else 1 for v in d]
    ext = [abs(v) for v in d]
    l, m, n = ext
    if l >= m and l >= n:
        major, minors = 0, (1, 2)
    elif m >= l and m >= n:
        major, minors = 1, (0, 2)
    else:
        major, minors = 2, (1, 0)
    err = [2 * ext[minors[0]] - ext[major], 2 * ext[minors[1]] - ext[major]]
    count = inside = 0
    for _ in range(1, ext[major]):
        count += 1
        inside += int(lut[act[0], act[1], act[2]] == 1)
        for k in range(2):
            if err[k] > 0:
                act[minors[k]] += inc[minors[k]]
                err[k] -= 2 * ext[major]
            err[k] += 2 * ext[minors[k]]
        act[major] += inc[major]
    count += 1
    inside += int(lut[act[0], act[1], act[2]] == 1)
    return inside, count


@pytest.mark.timeout(60)
def test_walk_table_matches_bresenham_error_terms():
    table = esf_mod._WALK.reshape(64, 64, 64).astype(np.int64)
    for l in range(1, 64):
        for m in range(l + 1):
            err, offset, got = 2 * m - l, 0, []
            for _ in range(1, l):
                if err > 0:
                    offset += 1
                    err -= 2 * l
                err += 2 * m
                got.append(offset)
            assert list(np.cumsum(table[l, m, 1:l])) == got, (l, m)


@pytest.mark.timeout(60)
def test_line_walks_and_classes_match_pcl_lci():
    rng = np.random.default_rng(7)
    lut = (rng.random((64, 64, 64)) < 0.8).astype(np.uint8)
    lut[rng.random((64, 64, 64)) < 0.1] = 0
    n_pts, samples = 90, 400
    vox = np.concatenate([rng.integers(0, 64, (n_pts // 2, 3)), rng.integers(28, 36, (n_pts - n_pts // 2, 3))])
    tri = np.stack([rng.choice(n_pts, 3, replace=False) for _ in range(samples)]).ravel()
    th = rng.integers(0, 64, 3 * samples)
    counts, side_cls, tri_cls = esf_mod._lines_and_classes(
        samples, tri.astype(np.int64), th.astype(np.int64), vox.ravel().astype(np.int64), lut.ravel(), esf_mod._WALK
    )
    ratio = np.zeros(64)
    a3 = np.zeros((3, 64))
    for s in range(samples):
        i1, i2, i3 = tri[3 * s : 3 * s + 3]
        sides = [pcl_lci(lut, vox[i1], vox[i2]), pcl_lci(lut, vox[i1], vox[i3]), pcl_lci(lut, vox[i2], vox[i3])]
        for e, (vin, cnt) in enumerate(sides):
            cls = 0 if vin >= cnt - 1 else 1 if vin <= 7 else 2
            assert side_cls[3 * s + e] == cls
            if cls == 2:
                ratio[int(np.floor(np.float32(vin) / np.float32(cnt) * np.float32(63) + np.float32(0.5)))] += 1
        vin_sum, cnt_sum = sum(v for v, _ in sides), sum(c for _, c in sides)
        cls = 1 if vin_sum <= 21 else 0 if cnt_sum - vin_sum < 4 else 2
        assert tri_cls[s] == cls
        for angle, opposite in zip(th[3 * s : 3 * s + 3], (2, 0, 1)):
            a3[cls, angle] += sides[opposite][1] / 32.0
    assert np.array_equal(counts[9], ratio)
    assert np.array_equal(counts[:3], a3)


@pytest.mark.timeout(60)
def test_angle_lookup_matches_acosf():
    assert esf_mod._ANGLE_TABLE_OK
    rng = np.random.default_rng(3)
    edges = esf_mod._ANGLE_EDGE[esf_mod._ANGLE_EDGE >= 0]
    assert len(edges) == 63  # one edge between each pair of the 64 bins
    near = (edges.view(np.uint32)[:, None] + np.arange(-3, 4, dtype=np.int64)[None, :].astype(np.uint32)).ravel()
    d = np.concatenate([rng.random(20000).astype(np.float32), near.view(np.float32), np.float32([0.0, 1.0])])
    cells = (d * np.float32(esf_mod.ANGLE_CELLS)).astype(np.int64)
    looked_up = esf_mod._ANGLE_TOP[cells] + (d < esf_mod._ANGLE_EDGE[cells])
    direct = np.array([esf_mod._angle_bin(np.float32(x)) for x in d])
    assert np.array_equal(looked_up, direct)


# ---- invariances ---------------------------------------------------------------------------------------
@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", SHAPES)
def test_translation_and_uniform_scale(clouds, hists, name):
    # PCL centres the cloud and scales it to radius 32 voxels: only float rounding changes.
    pts, first = clouds[name], hists[name][0]
    assert l1(esf(pts + np.array([5.0, -3.0, 2.0]), seed=1), first) < 0.01
    assert l1(esf(pts * 3.0, seed=1), first) < 0.01
    assert l1(esf(pts * 0.01, seed=1), first) < 0.01


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", SHAPES)
def test_rotation(clouds, hists, name):
    pts, first = clouds[name], hists[name][0]
    rotated = esf(pts @ rotation(0.5, -0.9, 1.2).T, seed=1)
    # Same seed, same triples: distances and areas do not change, so the D2 and D3 shape functions
    # (classes merged) agree but for rounding.
    assert l1(merged(rotated, slice(6, 9)), merged(first, slice(6, 9))) < 0.01
    assert l1(merged(rotated, slice(3, 6)), merged(first, slice(3, 6))) < 0.01
    # The voxel grid is axis-aligned, so the in/out/mixed split and the A3 weights move with the
    # rotation (PCL too: 0.25 on the fold, 0.12 on the sphere cap); still less than a change of shape.
    spread = max(l1(h, first) for h in hists[name][1:])
    limit = 2 * spread if name == "plane" else 0.4
    assert l1(rotated, first) < limit


@pytest.mark.timeout(60)
def test_shapes_are_further_apart_than_reruns(hists):
    spread = max(l1(h, hs[0]) for hs in hists.values() for h in hs[1:])
    for i, a in enumerate(SHAPES):
        for b in SHAPES[i + 1 :]:
            assert l1(hists[a][0], hists[b][0]) > 4 * spread, (a, b)


# ---- closed forms ---------------------------------------------------------------------------------------
def square_distance_pdf(r: np.ndarray) -> np.ndarray:
    """Density of the distance between two uniform points of the unit square."""
    out = np.zeros_like(r)
    a = r <= 1
    out[a] = 2 * r[a] * (np.pi - 4 * r[a] + r[a] ** 2)
    b = (r > 1) & (r <= np.sqrt(2))
    q = r[b]
    out[b] = 2 * q * (4 * np.sqrt(q * q - 1) - (q * q + 2 - np.pi) - 4 * np.arccos(1 / q))
    return out


@pytest.mark.timeout(60)
def test_d2_of_a_square_is_the_square_distance_law_not_a_lines():
    rng = np.random.default_rng(0)
    u = np.arange(39) * 0.01
    grid = np.stack(np.meshgrid(u, u, indexing="ij"), -1).reshape(-1, 2)
    square = np.c_[grid + rng.uniform(-0.003, 0.003, grid.shape), np.full(len(grid), 1.0)]
    d2 = merged(esf(square, seed=5), slice(6, 9))
    # PCL bins d / (largest sampled d) * 63; the largest of 60,000 sampled pairs falls a little
    # short of the diagonal, so fit that one scale.
    r = np.linspace(0, np.sqrt(2), 200_001)
    pdf = square_distance_pdf(r)

    def binned(max_d):
        h = np.bincount(np.clip(np.floor(r / max_d * 63 + 0.5).astype(int), 0, 63), weights=pdf, minlength=64)
        return h / h.sum()

    best = min(l1(binned(f * np.sqrt(2)), d2) for f in np.linspace(0.92, 1.0, 17))
    line = 2 * (1 - np.arange(64) / 63)  # distance law of a segment, against its length
    assert best < 0.1
    assert l1(line / line.sum(), d2) > 0.35


@pytest.mark.timeout(60)
def test_in_ratio_of_a_solid_and_a_hollow_cloud():
    # A solid cube sampled densely enough that the dilated voxels leave no hole: every line between
    # two of its points stays in occupied voxels, so every side and every triple is "in".
    g = np.arange(16) * 0.01
    cube = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    cube = cube + np.random.default_rng(1).uniform(-2e-4, 2e-4, cube.shape)
    rows = raw_rows(esf(cube, seed=1))
    assert rows[6].sum() > 0 and rows[7:10].sum() == 0  # D2: all in, no out, no mixed, empty ratio
    # D3 and A3: no mixed triple. The few "out" ones are PCL's small-triangle rule: a triple whose
    # three sides visit <= 21 voxels in all is out even when every one of them is occupied.
    assert rows[5].sum() == 0 and rows[2].sum() == 0
    assert rows[4].sum() < 0.01 * rows[3].sum()
    # A hollow sphere: a chord leaves the 3-voxel shell unless its sagitta c^2 / 8R stays below
    # ~1.5 voxels, i.e. c < ~0.6 R, which holds for c^2 / 4R^2 < ~10% of the chords.
    n = 1500
    i = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    shell = 0.2 * np.c_[np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)]
    d2 = raw_rows(esf(shell, seed=1))[6:9].sum(1)
    d2 = d2 / d2.sum()
    assert d2[0] < 0.12 and d2[1] > 0.75


# ---- bad input: never hangs, one-line ValueError --------------------------------------------------------
def _line(n: int = 1500) -> np.ndarray:
    d = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    return np.outer(np.linspace(-0.5, 0.5, n), d) + np.array([0.1, 0.2, 1.0])


BAD = {
    "1-d": (np.zeros(9), "shape"),
    "two columns": (np.zeros((10, 2)), "shape"),
    "3-d array": (np.zeros((10, 3, 1)), "shape"),
    "strings": (np.array([["a", "b", "c"]] * 5), "real numbers"),
    "complex": (np.ones((5, 3), dtype=complex), "real numbers"),
    "empty": (np.zeros((0, 3)), "at least 3 points"),
    "one point": (np.ones((1, 3)), "at least 3 points"),
    "two points": (np.array([[0.0, 0, 1], [0.1, 0, 1]]), "at least 3 points"),
    "three equal points": (np.ones((3, 3)), "distinct"),
    "1500 points, 2 places": (np.r_[np.zeros((750, 3)), np.ones((750, 3))], "distinct"),
    "NaN": (np.r_[C.plane(0)[:-1], [[np.nan, 0, 1]]], "NaN or inf"),
    "inf": (np.r_[C.plane(0)[:-1], [[0, np.inf, 1]]], "NaN or inf"),
    "beyond float32": (np.r_[C.plane(0)[:-1], [[1e39, 0, 1]]], "float32"),
    "collinear on an axis (exact: PCL hangs)": (C.collinear(), "collinear"),
    "collinear, any direction (PCL: rounding noise)": (_line(), "collinear"),
    "3 distinct, 1497 copies (PCL: ~20 min)": (np.r_[np.zeros((1497, 3)), np.eye(3)], "non-flat point triples"),
}


@pytest.mark.timeout(10)
@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_raises_one_line(case):
    points, words = BAD[case]
    with pytest.raises(ValueError, match=words) as err:
        esf(points, seed=1)
    assert "\n" not in str(err.value)


@pytest.mark.timeout(10)
def test_nearly_collinear_cloud_finishes():
    # 1 um off a 1 m line: past the collinear test, mostly rejected triples; PCL finishes too
    # (same histogram, see the PCL test), so we return it rather than raise.
    pts = _line() + np.random.default_rng(0).normal(0, 1e-6, (1500, 3))
    h = esf(pts, seed=1)
    assert h.shape == (640,) and h.sum() == pytest.approx(1.0)


@pytest.mark.timeout(10)
def test_three_points_and_other_dtypes():
    tri = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.1, 1.0]])
    h = esf(tri, seed=1)
    assert h.sum() == pytest.approx(1.0)
    assert np.array_equal(esf(tri.astype(np.float32), seed=1), h)
    assert np.array_equal(esf(tri.tolist(), seed=1), h)
    assert esf((tri * 100).astype(np.int32), seed=1).sum() == pytest.approx(1.0)


# ---- against PCL 1.13 itself, when its reference program can be built ------------------------------------
@pytest.fixture(scope="module")
def pcl():
    from tests.pcl import PclReference, PclUnavailable

    try:
        return PclReference.build()
    except PclUnavailable as e:
        pytest.skip(f"PCL reference unavailable: {e}")


def _pcl_esf(pcl, points, seed):
    out = np.asarray(pcl.stage("esf", points, seed=seed, timeout=30).output, dtype=np.float64)
    return out / out.sum()


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", SHAPES)
def test_same_seed_gives_pcls_histogram(pcl, clouds, name):
    # With srand(seed) in both, the same triples are drawn and every bin agrees; the difference left
    # is PCL's float32 output.
    pts = clouds[name].astype(np.float32)
    assert l1(esf(pts, seed=11), _pcl_esf(pcl, pts, 11)) < 1e-5


@pytest.mark.timeout(120)
def test_nearly_degenerate_and_rotated_clouds_match_pcl(pcl, clouds):
    line = (_line() + np.random.default_rng(0).normal(0, 1e-6, (1500, 3))).astype(np.float32)
    assert l1(esf(line, seed=3), _pcl_esf(pcl, line, 3)) < 1e-5
    fold = (clouds["fold"] @ rotation(0.5, -0.9, 1.2).T).astype(np.float32)
    assert l1(esf(fold, seed=4), _pcl_esf(pcl, fold, 4)) < 1e-5
