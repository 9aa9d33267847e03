"""The perception pipeline's point-cloud stages against PCL 1.13 on the clouds of rendered dressing frames.

The synthetic shapes of test_descriptors_pcl.py check the definitions; these check the clouds the service
really sees: the masked Kinect depth of the T-shirt (5,000-6,000 points), its outlier removal and voxel
grid (about 2,000 points), and the descriptors of the zero-mean cloud seen from the camera.
"""

from __future__ import annotations


import numpy as np
import pytest

from services.perception import descriptors
from services.perception.pipeline import Frame, Pipeline, PipelineParams
from tests.pcl import PclReference, reference_for_tests
from tests.perception_frames import rendered_frames

P = PipelineParams()


@pytest.fixture(scope="module")
def pcl() -> PclReference:
    return reference_for_tests()


@pytest.fixture(scope="module")
def stages():
    out = []
    for f in rendered_frames():
        pipe = Pipeline(P)
        r = pipe.process(Frame(f.rgb, f.depth, f.K, f.stamp_ns))
        raw = pipe.deproject(f.depth, r.mask > 0, f.K)
        inliers = descriptors.statistical_outlier_removal(raw, k=P.sor_k, std_mul=P.sor_std_mul)
        cloud = descriptors.voxel_grid(inliers, leaf=P.leaf_m)
        centroid = cloud.astype(np.float64).mean(axis=0)
        out.append((f.step, raw, inliers, cloud, (cloud - centroid).astype(np.float32), tuple(-centroid)))
    return out


def _rows(a: np.ndarray) -> set[tuple]:
    return set(map(tuple, np.asarray(a, np.float32).round(6).tolist()))


def test_outlier_removal_and_voxel_grid_keep_what_pcl_keeps(pcl, stages):
    for step, raw, inliers, cloud, _, _ in stages:
        assert len(raw) > 4000
        ref = pcl.stage("sor", raw, k=P.sor_k, std_mul=P.sor_std_mul).output
        assert len(ref) == len(inliers) and _rows(ref) == _rows(inliers), f"step {step}"
        ref_v = pcl.stage("voxel", inliers, leaf=P.leaf_m).output
        assert len(ref_v) == len(cloud), f"step {step}"
        assert np.abs(np.sort(ref_v, axis=0) - np.sort(cloud, axis=0)).max() < 1e-6


def test_vfh_and_esf_of_the_shirt_match_pcl(pcl, stages):
    for step, _, _, _, centred, viewpoint in stages:
        ours = descriptors.vfh(centred, radius=P.normal_radius_m, viewpoint=viewpoint)
        ref = pcl.stage("vfh", centred, radius=P.normal_radius_m, viewpoint=viewpoint).output
        diff = np.abs(ours - ref)
        assert diff.max() <= 0.1 and diff.sum() <= 0.5, f"step {step}: max {diff.max():.3f}, sum {diff.sum():.3f}"
        assert ours[263:].sum() > 99.0  # the viewpoint part: the camera, seen from the zero-mean cloud
        same = descriptors.esf(centred, seed=7)
        ref_same = pcl.stage("esf", centred, seed=7).output
        assert np.abs(same - ref_same / ref_same.sum()).sum() < 1e-5, f"step {step}: same draws, same histogram"
        other = pcl.stage("esf", centred, seed=8).output
        l1 = np.abs(same - other / other.sum()).sum()
        assert l1 <= 0.12, f"step {step}: ESF against PCL with other draws: L1 {l1:.3f}"
