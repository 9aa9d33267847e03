"""services/perception/vfh.py: PCL 1.13's normals and VFH on clouds of known geometry, PCL's quirks
derived by hand from its sources, and the bad-input contract. (Agreement with PCL itself, run on the
same clouds, is tests/unit/test_descriptors_pcl.py.)"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from services.perception import vfh as V
from services.perception.vfh import estimate_normals, estimate_normals_with_curvature, vfh

RADIUS = 0.03  # m
# PCL adds the bins up in float: ~1,500 float additions near 100 drift by up to ~0.005 (one point is 0.066).
SUM_TOL = 0.01
SPACING = 0.01  # m
ORIGIN = (0.0, 0.0, 0.0)


# ---- clouds of known geometry: (points (N, 3), true unit normals (N, 3) facing the origin) -----------


def _grid(rng, nu: int, nv: int, jitter: float = 0.3):
    u, v = np.meshgrid((np.arange(nu) - (nu - 1) / 2) * SPACING, (np.arange(nv) - (nv - 1) / 2) * SPACING)
    u = u.ravel() + rng.uniform(-jitter, jitter, u.size) * SPACING
    v = v.ravel() + rng.uniform(-jitter, jitter, v.size) * SPACING
    return u, v


def plane_cloud(seed=0, normal=(0.3, -0.2, -1.0), centre=(0.05, -0.02, 1.0)):
    """A 39 x 39 cm jittered plane through `centre` with unit normal ~`normal` (facing the origin)."""
    rng = np.random.default_rng(seed)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    a = np.cross(n, [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    u, v = _grid(rng, 39, 39)
    pts = np.asarray(centre) + u[:, None] * a + v[:, None] * b
    return pts, np.broadcast_to(n, pts.shape)


def sphere_cap_cloud(seed=0, radius=0.25, centre=(0.0, 0.0, 1.3)):
    """The camera-facing cap of a sphere: a jittered 1 cm grid on the tangent plane pushed onto it."""
    rng = np.random.default_rng(seed)
    u, v = _grid(rng, 39, 39)
    d = np.stack([u, v, np.full_like(u, -radius)], 1)
    normals = d / np.linalg.norm(d, axis=1, keepdims=True)  # outward, i.e. towards the camera
    return np.asarray(centre) + radius * normals, normals, np.maximum(np.abs(u), np.abs(v))


def fold_cloud(seed=0, angle_deg=120.0):
    """Two planes meeting at a vertical ridge 1.1 m in front of the camera, `angle_deg` apart."""
    rng = np.random.default_rng(seed)
    u, v = _grid(rng, 40, 38)
    half = math.radians(angle_deg) / 2
    side = np.where(u < 0, -1.0, 1.0)
    pts = np.stack([np.abs(u) * math.sin(half) * side, v, 1.1 + np.abs(u) * math.cos(half)], 1)
    normals = np.stack([side * math.cos(half), np.zeros_like(u), np.full_like(u, -math.sin(half))], 1)
    return pts, normals, np.abs(u)  # |u|: distance from the ridge along the surface


def tube_cloud(seed=0, radius=0.1):
    """The camera-facing half of a cylinder along y at z = 1.3 m."""
    rng = np.random.default_rng(seed)
    n_arc = int(round(math.pi * radius / SPACING))
    arc = (np.arange(n_arc) - (n_arc - 1) / 2) * math.pi * radius / n_arc
    u, v = np.meshgrid(arc, (np.arange(40) - 19.5) * SPACING)
    u = u.ravel() + rng.uniform(-0.3, 0.3, u.size) * SPACING
    v = v.ravel() + rng.uniform(-0.3, 0.3, v.size) * SPACING
    theta = u / radius
    normals = np.stack([np.sin(theta), np.zeros_like(u), -np.cos(theta)], 1)
    return np.array([0.0, 0.0, 1.3]) + radius * normals + v[:, None] * [0.0, 1.0, 0.0], normals, theta, v


def head_on_plane(distance: float):
    """An exact 40 x 40 grid in the plane z = distance, centred on the z axis: no point at its centroid."""
    g = (np.arange(40) - 19.5) * SPACING
    x, y = np.meshgrid(g, g)
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, distance)], 1)


def with_outliers(pts, n=25, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = pts.min(0) - 0.2, pts.max(0) + 0.2
    return np.concatenate([pts, rng.uniform(lo, hi, (n, 3))])


def angle_deg(a, b):
    cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


CLOUDS = {
    "plane": lambda: plane_cloud()[0],
    "sphere_cap": lambda: sphere_cap_cloud()[0],
    "fold": lambda: fold_cloud()[0],
    "tube": lambda: tube_cloud()[0],
}


# ---- normals ------------------------------------------------------------------------------------------


def test_plane_normals_are_the_plane_normal_facing_the_viewpoint():
    pts, truth = plane_cloud()
    got = estimate_normals(pts, radius=RADIUS, viewpoint=ORIGIN)
    assert got.shape == pts.shape and got.dtype == np.float64
    assert not np.isnan(got).any()
    assert np.abs(got - truth).max() < 1e-4
    # From behind the plane every normal turns round (flipNormalTowardsViewpoint), and only the sign changes.
    behind = estimate_normals(pts, radius=RADIUS, viewpoint=(0.3, -0.2, 3.0))
    assert np.array_equal(behind, -got)
    assert (np.sum((np.array([0.3, -0.2, 3.0]) - pts) * behind, axis=1) >= 0).all()


def test_normals_are_unit_vectors():
    pts = sphere_cap_cloud(seed=3)[0]
    got = estimate_normals(pts, radius=RADIUS)
    assert np.abs(np.linalg.norm(got, axis=1) - 1.0).max() < 1e-6


def test_sphere_cap_normals_are_radial():
    pts, truth, grid_r = sphere_cap_cloud()
    got = estimate_normals(pts, radius=RADIUS, viewpoint=ORIGIN)
    # Away from the cap's edge the fitted plane is radial up to the jitter's asymmetry (a patch
    # centroid a few mm off the point tilts it by ~mm / R: 0.25 deg typical, < 0.9 deg seen).
    interior = grid_r < 0.19 - 0.04
    assert interior.sum() > 800
    err = angle_deg(got[interior], truth[interior])
    assert np.median(err) < 0.5 and err.max() < 1.5, f"median {np.median(err):.3f}, max {err.max():.3f} deg off radial"
    # At the edge the patch is one-sided and PCA tilts the normal (~4 deg), but it still faces the camera.
    assert (np.sum(got * truth, axis=1) > 0.99).all()


def test_fold_normals_form_the_two_plane_normals():
    pts, truth, from_ridge = fold_cloud()
    got = estimate_normals(pts, radius=RADIUS, viewpoint=ORIGIN)
    far = from_ridge > RADIUS + 0.005  # the neighbourhood lies on one plane only
    assert np.abs(got[far] - truth[far]).max() < 1e-4
    left, right = far & (pts[:, 0] < 0), far & (pts[:, 0] > 0)
    assert left.sum() > 500 and right.sum() > 500
    # the two clusters are the two planes, 60 degrees apart for a 120 degree fold
    assert abs(angle_deg(got[left][:1], got[right][:1])[0] - 60.0) < 0.01
    # near the ridge the neighbourhood straddles both planes: in between, never one of them
    near = from_ridge < 0.01
    assert (angle_deg(got[near], truth[near]) > 1.0).all()


def test_tube_normals_are_radial_and_perpendicular_to_the_axis():
    pts, truth, theta, along = tube_cloud()
    got = estimate_normals(pts, radius=RADIUS, viewpoint=ORIGIN)
    inside = (np.abs(theta) < math.pi / 2 - RADIUS / 0.1 - 0.05) & (np.abs(along) < 0.195 - RADIUS)
    assert inside.sum() > 600
    # Jittered samples on a patch this curved (r / R = 0.3) tilt the fitted plane a little: seen
    # 0.7 deg typical, 2.6 deg at worst, and up to 0.02 along the axis (y).
    err = angle_deg(got[inside], truth[inside])
    assert np.median(err) < 1.0 and err.max() < 3.5, f"median {np.median(err):.3f}, max {err.max():.3f} deg"
    assert np.median(np.abs(got[inside, 1])) < 0.01 and np.abs(got[inside, 1]).max() < 0.03


def test_curvature_is_pcls_eigenvalue_ratio():
    # For a spherical patch of radius r on a sphere of radius R, lambda0 / trace ~ r^2 / (24 R^2)
    # (heights rho^2 / 2R over a disc: variance r^4 / (48 R^2); in-plane variances r^2 / 4 each).
    pts, _, grid_r = sphere_cap_cloud(radius=0.25)
    _, curv = estimate_normals_with_curvature(pts, radius=RADIUS)
    interior = grid_r < 0.19 - 0.04
    expected = RADIUS**2 / (24 * 0.25**2)
    assert abs(np.median(curv[interior]) / expected - 1.0) < 0.3
    flat, _ = plane_cloud()
    _, curv_flat = estimate_normals_with_curvature(flat, radius=RADIUS)
    assert curv_flat.max() < 1e-5


def test_fewer_than_three_neighbours_give_nan():
    pts, _ = plane_cloud()
    lonely = np.array([[1.0, 1.0, 2.0]])
    pair = np.array([[-1.0, 1.0, 2.0], [-1.01, 1.0, 2.0]])
    triple = np.array([[1.0, -1.0, 2.0], [1.01, -1.0, 2.0], [1.0, -1.01, 2.0]])
    cloud = np.concatenate([pts, lonely, pair, triple])
    got = estimate_normals(cloud, radius=RADIUS)
    undefined = np.isnan(got).any(1)
    assert undefined.tolist() == [False] * len(pts) + [True, True, True, False, False, False]
    assert np.isnan(got[undefined]).all()  # whole rows
    _, curv = estimate_normals_with_curvature(cloud, radius=RADIUS)
    assert np.array_equal(np.isnan(curv), undefined)


def test_the_radius_is_strict_and_compared_in_float32():
    # Exact in float32: |DB| = 0.25, |DF| = 0.5, |BF| = 0.559. PCL (FLANN) keeps d^2 < float(radius^2).
    pts = np.array([[0.25, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.5, 0.0]])
    at = estimate_normals(pts, radius=0.5, viewpoint=(0, 0, 5))
    assert np.isnan(at).all()  # F sits exactly on D's sphere: left out, so D has 2 neighbours
    beyond = estimate_normals(pts, radius=0.5000001, viewpoint=(0, 0, 5))  # float(0.5000001^2) > 0.25
    assert np.isnan(beyond[[0, 2]]).all()
    assert beyond[1].tolist() == [0.0, 0.0, 1.0]


def test_coincident_neighbours_give_a_nan_normal_and_zero_curvature():
    # A zero covariance: eigen33 ends in 0 / 0 (NaN), and solvePlaneParameters sets curvature 0 for trace 0.
    pts, _ = plane_cloud()
    cloud = np.concatenate([pts, np.tile([[1.0, 1.0, 2.0]], (4, 1))])
    normals, curv = estimate_normals_with_curvature(cloud, radius=RADIUS)
    assert np.isnan(normals[-4:]).all() and (curv[-4:] == 0).all()
    assert not np.isnan(normals[:-4]).any()


def test_input_is_taken_as_float32_like_a_pcl_cloud():
    pts, _ = fold_cloud()[:2]
    as32 = pts.astype(np.float32)
    as64 = as32.astype(np.float64)
    assert np.array_equal(estimate_normals(as32, radius=RADIUS), estimate_normals(as64, radius=RADIUS))
    assert np.array_equal(vfh(as32), vfh(as32.tolist()))


def test_a_far_outlier_does_not_change_the_other_normals():
    # The outlier makes the cloud 1 km wide: the neighbour grid must grow its cells, not its memory.
    pts, _ = plane_cloud()
    cloud = np.concatenate([pts, [[1000.0, 0.0, 0.0]]])
    got = estimate_normals(cloud, radius=RADIUS)
    assert np.isnan(got[-1]).all()
    assert np.abs(got[:-1] - estimate_normals(pts, radius=RADIUS)).max() < 1e-5


# ---- VFH ----------------------------------------------------------------------------------------------


def parts(h):
    return h[:45], h[45:90], h[90:135], h[135:180], h[180:]


@pytest.mark.parametrize("name", list(CLOUDS))
@pytest.mark.parametrize("outliers", [0, 25])
def test_vfh_parts_sum_to_pcls_normalisation(name, outliers):
    pts = CLOUDS[name]()
    if outliers:
        pts = with_outliers(pts, outliers)
    kept = int((~np.isnan(estimate_normals(pts, radius=RADIUS)).any(1)).sum())
    if outliers:
        assert kept < len(pts), "the scattered outliers should have no normal"
    h = vfh(pts, radius=RADIUS, viewpoint=ORIGIN)
    assert h.shape == (308,) and h.dtype == np.float64
    f1, f2, f3, f4, view = parts(h)
    # PCL 1.13 vfh.hpp: each pair feature adds 100 / (M - 1) per point (M of them), the viewpoint bins 100 / M.
    for f in (f1, f2, f3):
        assert f.sum() == pytest.approx(100.0 * kept / (kept - 1), abs=SUM_TOL)
    assert (f4 == 0).all()  # the size component is off by default
    assert view.sum() == pytest.approx(100.0, abs=SUM_TOL)
    assert (h >= 0).all()


@pytest.mark.parametrize("name", list(CLOUDS))
def test_f2_and_f3_only_reach_the_middle_bins(name):
    # They are cosines in [-1, 1] binned with the angle formula floor(45 (f + pi) / 2 pi): bins 15..29 only.
    _, f2, f3, _, _ = parts(vfh(CLOUDS[name]()))
    for f in (f2, f3):
        assert f[:15].sum() == 0 and f[30:].sum() == 0
        assert f[15:30].sum() > 99


@pytest.mark.parametrize("distance", [0.5, 1.0, 2.0])
def test_plane_seen_head_on_fills_one_bin_per_part(distance):
    pts = head_on_plane(distance)
    m = len(pts)
    f1, f2, f3, f4, view = parts(vfh(pts, viewpoint=ORIGIN))
    # Every normal is (0, 0, -1) = the normal centroid and every offset from the centroid lies in the
    # plane, so f1 = atan2(0, 1) = 0, f2 = 0 and f3 = 0: bin floor(45 * pi / 2 pi) = 22.
    for f in (f1, f2, f3):
        assert f[22] == pytest.approx(100.0 * m / (m - 1), abs=SUM_TOL)
        assert f.sum() == pytest.approx(f[22], abs=1e-9)
    # PCL subtracts the centroid with its w = 1 from the viewpoint (w = 0) and normalises the 4-vector,
    # so n . d = D / sqrt(D^2 + 1) for a plane at distance D: bin floor(64 (1 + D / sqrt(D^2 + 1))),
    # e.g. 109 at 1 m, where a plain unit direction would give 127.
    expected = math.floor(64 * (1 + distance / math.sqrt(distance**2 + 1)))
    assert view[expected] == pytest.approx(100.0, abs=SUM_TOL)
    assert expected != 127


def test_vfh_is_unchanged_when_cloud_and_viewpoint_move_together():
    pts = CLOUDS["sphere_cap"]()
    base = vfh(pts, viewpoint=ORIGIN)
    for seed in range(3):
        rot = Rotation.random(random_state=seed).as_matrix()
        shift = np.random.default_rng(seed).uniform(-0.5, 0.5, 3)
        moved = vfh(pts @ rot.T + shift, viewpoint=shift)  # the viewpoint (origin) moved the same way
        diff = np.abs(moved - base)
        # float32 rounding moves a point across a bin edge now and then (each point is 100 / 1520)
        assert diff.max() <= 0.1 and diff.sum() <= 0.5
        # moving the cloud alone is seen: the viewpoint part changes a lot
        alone = vfh(pts @ rot.T + shift, viewpoint=ORIGIN)
        assert np.abs(alone[180:] - base[180:]).sum() > 20


def test_given_normals_equal_estimated_normals():
    pts = with_outliers(CLOUDS["fold"]())
    normals = estimate_normals(pts, radius=RADIUS, viewpoint=ORIGIN)
    assert np.array_equal(vfh(pts, radius=RADIUS, viewpoint=ORIGIN, normals=normals), vfh(pts, radius=RADIUS))


def test_points_with_undefined_normals_are_left_out():
    pts = with_outliers(CLOUDS["tube"](), 30)
    normals = estimate_normals(pts, radius=RADIUS)
    ok = ~np.isnan(normals).any(1)
    assert 0 < (~ok).sum() < 30
    assert np.array_equal(vfh(pts), vfh(pts[ok], normals=normals[ok]))
    # and a NaN in any one component makes the row undefined
    partial = normals.copy()
    partial[0, 1] = np.nan
    keep = ok.copy()
    keep[0] = False
    assert np.array_equal(vfh(pts, normals=partial), vfh(pts[keep], normals=normals[keep]))


def test_given_normals_are_used_as_given():
    # PCL neither renormalises given normals nor the normal centroid: doubling them changes the viewpoint
    # part (n . d doubles) but not f1 = atan2(w . n2, u . n2), whose arguments both double exactly.
    pts = CLOUDS["sphere_cap"]()
    normals = estimate_normals(pts, radius=RADIUS)
    a, b = vfh(pts, normals=normals), vfh(pts, normals=2 * normals)
    assert np.array_equal(a[:45], b[:45])
    assert np.abs(a[180:] - b[180:]).sum() > 50


def test_vfh_of_the_radius_uses_it_for_the_normals():
    pts = CLOUDS["sphere_cap"]()
    for r in (0.02, 0.05):
        assert np.array_equal(vfh(pts, radius=r), vfh(pts, normals=estimate_normals(pts, radius=r)))
    assert not np.array_equal(vfh(pts, radius=0.02), vfh(pts, radius=0.05))


def _features(p1, n1, p2, n2):
    f = [np.float32(x) for x in (*p1, *n1, *p2, *n2)]
    ok, f1, f2, f3 = V._pair_features(*f)
    return ok, float(f1), float(f2), float(f3)


def test_pair_features_pick_the_point_whose_normal_is_closer_to_the_line():
    # Worked by hand from PCL 1.13 pfh.cpp computePairFeatures, p1 = 0, dp = p2 - p1 = (1, 0, 0).
    # n1 = (0, 0, 1), n2 = (0.6, 0, 0.8): angle1 = 0, angle2 = 0.6, acos(0) > acos(0.6), so PCL swaps:
    # u = n2, dp = -dp, f3 = -angle2 = -0.6; v = (0, 1, 0), w = u x v = (-0.8, 0, 0.6);
    # f2 = v . n1 = 0, f1 = atan2(w . n1, u . n1) = atan2(0.6, 0.8). (Without the swap f3 would be 0.)
    ok, f1, f2, f3 = _features((0, 0, 0), (0, 0, 1), (1, 0, 0), (0.6, 0, 0.8))
    assert ok and f1 == pytest.approx(math.atan2(0.6, 0.8), abs=1e-6)
    assert f2 == pytest.approx(0.0, abs=1e-7) and f3 == pytest.approx(-0.6, abs=1e-6)
    # n1 = (0.3, 0.4, 0) (length 0.5, used as is), n2 = (0, 0, 1): angle1 = 0.3 >= angle2 = 0, no swap;
    # f3 = 0.3 (not 0.6), v = dp x n1 / |.| = (0, 0, 1), w = n1 x v = (0.4, -0.3, 0): f2 = 1, f1 = atan2(0, 0).
    ok, f1, f2, f3 = _features((0, 0, 0), (0.3, 0.4, 0), (1, 0, 0), (0, 0, 1))
    assert ok and f1 == 0.0 and f2 == pytest.approx(1.0, abs=1e-6) and f3 == pytest.approx(0.3, abs=1e-6)
    # skipped (PCL returns false): a point at the centroid, and an offset parallel to the first normal
    assert not _features((0, 0, 0), (0, 0, 1), (0, 0, 0), (0, 0, 1))[0]
    assert not _features((0, 0, 0), (1, 0, 0), (1, 0, 0), (1, 0, 0))[0]


def test_the_normal_centroid_is_not_renormalised():
    # A flat grid whose given normals alternate between two directions 60 degrees off the plane's
    # normal: their mean is (0, 0, -cos 60) = length 0.5. Every point has angle1 = 0 < |angle2|, so PCL
    # swaps and f2 = v . (mean normal), |f2| <= 0.5: bins floor(45 (f + pi) / 2 pi) = 18..26 only.
    # Renormalising the mean would reach |f2| = sin 60 = 0.87 (bins 16 and 28).
    pts = head_on_plane(1.0)
    theta = math.radians(60.0)
    i, j = np.divmod(np.arange(len(pts)), 40)
    sign = np.where((i + j) % 2 == 0, 1.0, -1.0)
    normals = np.stack([sign * math.sin(theta), np.zeros(len(pts)), np.full(len(pts), -math.cos(theta))], 1)
    f2 = vfh(pts, normals=normals)[45:90]
    assert f2[18:27].sum() == pytest.approx(f2.sum(), abs=1e-9) and f2.sum() > 99
    assert f2[:21].sum() > 10 and f2[24:].sum() > 10  # spread over that range, not piled in the middle


def test_feature_bins_follow_pcls_formula_and_clamp():
    nb = V.NR_BINS_F
    f32 = np.float32
    assert V._feature_bin(f32(0.0), nb) == 22
    assert V._feature_bin(f32(-1.0), nb) == 15 and V._feature_bin(f32(1.0), nb) == 29
    # atan2f can return -pi as a float (-3.1415927 < -M_PI): the raw index is -1, PCL clamps it to 0
    assert V._feature_bin(f32(-math.pi), nb) == 0
    assert V._feature_bin(f32(math.pi), nb) == 44
    assert V._feature_bin(f32(4.0), nb) == 44 and V._feature_bin(f32(-4.0), nb) == 0


# ---- bad input ----------------------------------------------------------------------------------------


GOOD = plane_cloud()[0]
COLLINEAR = np.stack([np.linspace(-0.3, 0.3, 61), 0.5 * np.linspace(-0.3, 0.3, 61), np.full(61, 1.0)], 1)

BAD_POINTS = [
    (np.zeros((10, 2)), "shape"),
    (np.zeros(30), "shape"),
    (np.zeros((10, 3, 1)), "shape"),
    (5.0, "shape"),
    ([["a", "b", "c"]] * 4, "numbers"),
    (np.zeros((0, 3)), "empty"),
    (GOOD[:2], "at least 3 points, got 2"),
    (np.concatenate([GOOD, [[np.nan, 0, 1]]]), "NaN or inf"),
    (np.concatenate([GOOD, [[0, np.inf, 1]]]), "NaN or inf"),
    (np.concatenate([GOOD, [[0, 0, -np.inf]]]), "NaN or inf"),
    (np.concatenate([GOOD, [[0, 0, 1e39]]]), "float32"),
    (COLLINEAR, "collinear"),
    (np.tile([[0.1, 0.2, 1.0]], (50, 1)), "collinear or coincide"),
    (np.array([[0.0, 0, 1], [0.0, 0, 1], [0.5, 0, 1]]), "collinear"),
]


@pytest.mark.parametrize("func", [estimate_normals, vfh])
@pytest.mark.parametrize(("points", "match"), BAD_POINTS)
def test_bad_points_raise_one_line_value_error(func, points, match):
    kwargs = {"radius": RADIUS}
    with pytest.raises(ValueError, match=match) as info:
        func(points, **kwargs)
    message = str(info.value)
    assert "\n" not in message and message.startswith(func.__name__ + ":")


@pytest.mark.parametrize("func", [estimate_normals, vfh])
@pytest.mark.parametrize("radius", [0.0, -0.03, float("nan"), float("inf"), "wide", None])
def test_bad_radius_raises(func, radius):
    with pytest.raises(ValueError, match="radius"):
        func(GOOD, radius=radius)


@pytest.mark.parametrize("func", [estimate_normals, vfh])
@pytest.mark.parametrize("viewpoint", [(0.0, 0.0), (0.0, 0.0, float("nan")), (0.0, float("inf"), 0.0), "origin", None])
def test_bad_viewpoint_raises(func, viewpoint):
    with pytest.raises(ValueError, match="viewpoint"):
        func(GOOD, radius=RADIUS, viewpoint=viewpoint)


def test_a_slightly_bent_line_is_not_collinear():
    # 1 mm off the line at 1 m: a (thin) surface, so normals are computed; no false alarm
    bent = COLLINEAR.copy()
    bent[30, 1] += 0.001
    assert estimate_normals(bent, radius=RADIUS).shape == bent.shape


def test_vfh_with_bad_normals_raises():
    n = estimate_normals(GOOD, radius=RADIUS)
    with pytest.raises(ValueError, match="shape"):
        vfh(GOOD, normals=n[:-1])
    with pytest.raises(ValueError, match="shape"):
        vfh(GOOD, normals=n[:, :2])
    with pytest.raises(ValueError, match="inf"):
        vfh(GOOD, normals=np.where(np.arange(len(n))[:, None] == 3, np.inf, n))
    with pytest.raises(ValueError, match="inf"):
        vfh(GOOD, normals=n * 1e39)  # beyond float32
    with pytest.raises(ValueError, match="numbers"):
        vfh(GOOD, normals="up")


def test_vfh_needs_three_points_with_a_defined_normal():
    n = estimate_normals(GOOD, radius=RADIUS)
    with pytest.raises(ValueError, match="need at least 3 points with a defined normal, got 0"):
        vfh(GOOD, normals=np.full_like(n, np.nan))
    two = np.full_like(n, np.nan)
    two[:2] = n[:2]
    with pytest.raises(ValueError, match="got 2"):
        vfh(GOOD, normals=two)
    three = two.copy()
    three[2] = n[2]
    assert vfh(GOOD, normals=three).shape == (308,)


def test_vfh_of_a_cloud_whose_normals_are_all_undefined_raises():
    # points 10 cm apart with a 3 cm radius: no point has 3 neighbours, PCL's normals are all NaN
    g = np.arange(6) * 0.1
    sparse = np.stack(np.meshgrid(g, g, g), -1).reshape(-1, 3) + [0.0, 0.0, 1.0]
    assert np.isnan(estimate_normals(sparse, radius=RADIUS)).all()
    with pytest.raises(ValueError, match="got 0"):
        vfh(sparse, radius=RADIUS)
