"""Our point-cloud filters and descriptors (services/perception/descriptors.py) against PCL 1.13 itself, run on
the same clouds through the reference harness in tests/pcl (see its docstring for what PCL does).

PCL comes from Debian's packages (scripts/setup.sh test installs them as root); when it cannot be built
the tests fail if we are root with apt-get (setup should have installed it) and skip otherwise.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tests.pcl import PclReference, PclTimeout, clouds, reference_for_tests

CLOUD_NAMES = list(clouds.CLOUDS)
OUTLIERS = 30  # sparse points scattered around each cloud: SOR removes them, their normals are NaN
SOR = dict(k=50, std_mul=1.0)
LEAF = 0.02
RADIUS = 0.03
VIEWPOINT = (0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def pcl() -> PclReference:
    return reference_for_tests()


@pytest.fixture(scope="module")
def ours():
    from services.perception import descriptors

    return descriptors


@functools.cache
def cloud(name: str, outliers: int = 0) -> np.ndarray:
    return clouds.CLOUDS[name](seed=CLOUD_NAMES.index(name), outliers=outliers)


@functools.cache
def pcl_normals(ref: PclReference, name: str, outliers: int) -> np.ndarray:
    return ref.stage("normals", cloud(name, outliers), radius=RADIUS, viewpoint=VIEWPOINT).output


def _rows(a: np.ndarray) -> set[tuple]:
    return set(map(tuple, np.asarray(a, np.float32).tolist()))


@pytest.mark.parametrize("name", CLOUD_NAMES)
def test_sor_keeps_the_points_pcl_keeps(pcl, ours, name):
    pts = cloud(name, OUTLIERS)
    want = pcl.stage("sor", pts, **SOR).output
    got = ours.statistical_outlier_removal(pts, **SOR)
    assert len(want) < len(pts), "the outliers should go"
    missing, extra = _rows(want) - _rows(got), _rows(got) - _rows(want)
    assert not missing and not extra, f"{len(missing)} points PCL keeps are dropped, {len(extra)} it drops are kept"


@pytest.mark.parametrize("name", CLOUD_NAMES)
def test_voxel_grid_gives_pcls_centroids(pcl, ours, name):
    pts = cloud(name, OUTLIERS)
    want = pcl.stage("voxel", pts, leaf=LEAF).output
    got = np.asarray(ours.voxel_grid(pts, leaf=LEAF), np.float64)
    assert got.shape == want.shape
    # Matched as sets, to float32 precision (1e-6 m: ~8 ulp at 1.5 m; PCL's float sums run in an order
    # set by an unstable sort).
    dist, idx = cKDTree(want).query(got)
    assert len(set(idx.tolist())) == len(want), "two of our centroids match the same PCL centroid"
    assert dist.max() <= 1e-6, f"max centroid distance {dist.max():.3g} m"


@pytest.mark.parametrize("name", CLOUD_NAMES)
def test_normals_match_pcl(pcl, ours, name):
    pts = cloud(name, OUTLIERS)
    want = pcl_normals(pcl, name, OUTLIERS)
    got = np.asarray(ours.estimate_normals(pts, radius=RADIUS, viewpoint=VIEWPOINT))
    nan_want, nan_got = np.isnan(want).any(1), np.isnan(got).any(1)
    assert nan_want.any(), "some outliers should have no normal"
    assert np.array_equal(nan_want, nan_got), f"NaN rows: PCL {nan_want.sum()}, ours {nan_got.sum()}"
    err = np.abs(got[~nan_want] - want[~nan_want]).max(1)
    assert err.max() <= 1e-4, f"{(err > 1e-4).sum()} of {len(err)} normals off by up to {err.max():.3g}"


@pytest.mark.parametrize("normals", ["given", "estimated"])
@pytest.mark.parametrize("name", CLOUD_NAMES)
def test_vfh_matches_pcl(pcl, ours, name, normals):
    pts = cloud(name, OUTLIERS)
    given = pcl_normals(pcl, name, OUTLIERS) if normals == "given" else None
    want = pcl.stage("vfh", pts, radius=RADIUS, viewpoint=VIEWPOINT, normals=given).output
    got = np.asarray(ours.vfh(pts, radius=RADIUS, viewpoint=VIEWPOINT, normals=given))
    assert got.shape == want.shape == (308,)
    diff = np.abs(got - want)
    worst = int(diff.argmax())
    assert diff.max() <= 0.1 and diff.sum() <= 0.5, (
        f"max bin diff {diff.max():.3g} (bin {worst}: ours {got[worst]:.4g}, PCL {want[worst]:.4g}),"
        f" sum {diff.sum():.3g}"
    )


@pytest.mark.parametrize("name", CLOUD_NAMES)
def test_esf_close_to_pcl(pcl, ours, name):
    pts = cloud(name)
    a = pcl.stage("esf", pts, seed=1).output.astype(np.float64)
    b = pcl.stage("esf", pts, seed=2).output.astype(np.float64)
    got = np.asarray(ours.esf(pts, seed=1), np.float64)
    a, b, got = a / a.sum(), b / b.sum(), got / got.sum()
    l1, spread = np.abs(got - a).sum(), np.abs(a - b).sum()
    assert l1 <= 0.12, f"L1 ours vs PCL (seed 1) {l1:.4f}; PCL seed 1 vs seed 2 {spread:.4f}"


def test_esf_seed_repeats_and_differs(pcl):
    pts = cloud("fold")
    a, b, c = (pcl.stage("esf", pts, seed=s) for s in (7, 7, 8))
    assert a.info["time_calls"] >= 1, "PCL's time() call did not reach our hook"
    assert np.array_equal(a.output, b.output)
    assert not np.array_equal(a.output, c.output)
    assert abs(float(a.output.sum()) - 1) < 1e-5  # PCL normalises ESF to sum 1 itself


def test_esf_on_a_degenerate_cloud_times_out_instead_of_hanging(pcl):
    t0 = time.monotonic()
    with pytest.raises(PclTimeout, match="collinear"):
        pcl.stage("esf", clouds.collinear(), seed=1, timeout=2.0)
    assert time.monotonic() - t0 < 6.0


def test_pipeline_runs_every_stage(pcl):
    pts = cloud("tube", OUTLIERS)
    p = pcl.pipeline(pts, k=50, std_mul=1.0, leaf=0.01, radius=RADIUS, viewpoint=VIEWPOINT, seed=3, repeat=2)
    out = p.outputs
    assert len(out["voxel"]) <= len(out["sor"]) < len(pts)
    assert out["demean"].shape == out["voxel"].shape == out["normals"].shape
    assert np.abs(out["demean"].mean(0)).max() < 1e-4
    assert out["vfh"].shape == (308,) and out["esf"].shape == (640,)
    assert set(p.ms) >= {"sor", "voxel", "demean", "normals", "vfh", "esf", "total"}
    assert all(len(v) == 2 for v in p.times.values()) and p.ms["total"] > 0
