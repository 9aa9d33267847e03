"""Point-cloud filters and global shape descriptors: pure functions on (N, 3) float arrays in metres.

Defined as PCL 1.13 computes them, quirks included (Koganti et al., IROS 2015, section III-C, uses PCL's
StatisticalOutlierRemoval, VoxelGrid, VFHEstimation and ESFEstimation). The kernels live in their own
modules (`cloud_filters`, `vfh`, `esf`); this module is the public API and re-exports them.
"""

from services.perception.cloud_filters import statistical_outlier_removal, voxel_grid
from services.perception.esf import esf
from services.perception.vfh import estimate_normals, vfh

__all__ = ["esf", "estimate_normals", "statistical_outlier_removal", "vfh", "voxel_grid"]


def warm_up() -> float:
    """Run every kernel once on a small cloud, so the first camera frame does not wait for numba; seconds taken.

    The kernels are compiled on first use and cached beside their modules (``cache=True``): about a
    second to load from the cache, longer the first time on a fresh checkout.
    """
    import time

    import numpy as np

    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    u, v = np.meshgrid(np.linspace(-0.1, 0.1, 12), np.linspace(-0.1, 0.1, 12))
    pts = np.stack([u.ravel(), v.ravel(), 1.0 + 0.05 * u.ravel() ** 2], 1) + rng.normal(0, 1e-3, (144, 3))
    inliers = statistical_outlier_removal(pts, k=8, std_mul=1.0)
    cloud = voxel_grid(inliers, leaf=0.01)
    centred = cloud - cloud.mean(axis=0)
    vfh(centred, radius=0.03, viewpoint=(0.0, 0.0, -1.0))
    esf(centred, seed=0)
    return time.perf_counter() - t0
