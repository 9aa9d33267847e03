"""Clouds of known geometry for the PCL comparison tests (and anyone else): about 1,500 points at ~1 cm
spacing with a little noise, in front of a camera at the origin looking down +z (z from ~0.9 to ~1.3 m),
float32 (N, 3) in metres, from a seeded numpy RNG (same seed, same cloud).

Each surface is sampled on a jittered ~1 cm grid in its own coordinates (the sphere cap on a jittered
Fibonacci spiral; jitter +-3 mm, so that neighbour distances do not tie and points do not sit on voxel
or radius boundaries by construction), then moved off the surface by Gaussian noise of `noise` metres
(1 mm by default) along the surface normal.
`outliers=n` adds n points scattered uniformly in the cloud's bounding box grown by 10 cm: the sparse
ones that StatisticalOutlierRemoval should remove and whose normals PCL cannot estimate.
"""

from __future__ import annotations

import numpy as np

SPACING = 0.01


def _grid(rng, nu: int, nv: int, du: float, dv: float):
    u, v = np.meshgrid((np.arange(nu) - (nu - 1) / 2) * du, (np.arange(nv) - (nv - 1) / 2) * dv, indexing="ij")
    u = u.ravel() + rng.uniform(-0.3, 0.3, u.size) * du
    v = v.ravel() + rng.uniform(-0.3, 0.3, v.size) * dv
    return u, v


def _finish(rng, pts: np.ndarray, normals: np.ndarray, noise: float, outliers: int) -> np.ndarray:
    pts = pts + normals * rng.normal(0.0, noise, (len(pts), 1))
    if outliers:
        lo, hi = pts.min(0) - 0.1, pts.max(0) + 0.1
        pts = np.concatenate([pts, rng.uniform(lo, hi, (outliers, 3))])
        pts = pts[rng.permutation(len(pts))]
    return pts.astype(np.float32)


def plane(seed: int = 0, *, noise: float = 0.001, outliers: int = 0) -> np.ndarray:
    """A 39 x 39 cm plane at z ~ 1 m, tilted about both axes (z = 1 + 0.3 x + 0.1 y)."""
    rng = np.random.default_rng(seed)
    u, v = _grid(rng, 39, 39, SPACING, SPACING)
    tu, tv = np.array([1.0, 0.0, 0.3]), np.array([0.0, 1.0, 0.1])
    tu, tv = tu / np.linalg.norm(tu), tv / np.linalg.norm(tv)
    n = np.cross(tu, tv)
    n /= np.linalg.norm(n)
    pts = np.array([0.0, 0.0, 1.0]) + u[:, None] * tu + v[:, None] * tv
    return _finish(rng, pts, np.broadcast_to(n, pts.shape), noise, outliers)


def fold(seed: int = 0, *, angle_deg: float = 120.0, noise: float = 0.001, outliers: int = 0) -> np.ndarray:
    """Two 20 x 38 cm planes meeting at a vertical ridge 1.1 m away that points at the camera, `angle_deg`
    between them (a folded sheet of cloth)."""
    rng = np.random.default_rng(seed)
    u, v = _grid(rng, 40, 38, SPACING, SPACING)  # u: arc length across the ridge, v: along it (y)
    half = np.radians(angle_deg) / 2
    side = np.where(u < 0, -1.0, 1.0)
    # each half goes away from the camera: direction (side * sin(half), 0, cos(half)) from the ridge
    x = np.abs(u) * np.sin(half) * side
    z = 1.1 + np.abs(u) * np.cos(half)
    pts = np.stack([x, v, z], 1)
    normals = np.stack([-side * np.cos(half), np.zeros_like(u), np.full_like(u, np.sin(half))], 1)
    return _finish(rng, pts, normals, noise, outliers)


def tube(seed: int = 0, *, radius: float = 0.1, noise: float = 0.001, outliers: int = 0) -> np.ndarray:
    """The camera-facing half of a cylinder of `radius` with its axis along y at z = 1.3 m (a sleeve seen
    from the side), 48 cm long."""
    rng = np.random.default_rng(seed)
    n_arc = int(round(np.pi * radius / SPACING))
    u, v = _grid(rng, n_arc, 48, np.pi * radius / n_arc, SPACING)
    theta = u / radius  # -pi/2 .. pi/2 around the axis, 0 facing the camera
    normals = np.stack([np.sin(theta), np.zeros_like(u), -np.cos(theta)], 1)
    pts = np.array([0.0, 0.0, 1.3]) + radius * normals + v[:, None] * np.array([0.0, 1.0, 0.0])
    return _finish(rng, pts, normals, noise, outliers)


def sphere_cap(
    seed: int = 0, *, radius: float = 0.25, n: int = 1500, noise: float = 0.001, outliers: int = 0
) -> np.ndarray:
    """The camera-facing cap of a sphere of `radius` centred at z = 1.3 m, n points at ~1 cm spacing
    (a Fibonacci spiral, jittered)."""
    rng = np.random.default_rng(seed)
    cap = n * SPACING**2 / (2 * np.pi * radius**2)  # 1 - cos(alpha): the cap's share of the sphere / 2
    i = np.arange(n) + 0.5
    cos_polar = 1 - cap * i / n  # uniform in area
    az = np.pi * (1 + 5**0.5) * i + rng.uniform(-0.3, 0.3, n) * SPACING / radius
    cos_polar = np.clip(cos_polar + rng.uniform(-0.3, 0.3, n) * SPACING * cap / radius, -1, 1)
    sin_polar = np.sqrt(1 - cos_polar**2)
    normals = np.stack([sin_polar * np.cos(az), sin_polar * np.sin(az), -cos_polar], 1)
    pts = np.array([0.0, 0.0, 1.3]) + radius * normals
    return _finish(rng, pts, normals, noise, outliers)


def collinear() -> np.ndarray:
    """129 points exactly on a 2 m line along x at z = 1 m (x = k / 64, k = -64..64). PCL's ESF centres
    the cloud (the centroid is exactly (0, 0, 1)) and scales it by 32 / 1 m, so every coordinate, distance
    and Heron product it forms is exact and every triangle has zero area: its sampling loop never ends.
    (A collinear cloud whose coordinates round does not hang: rounding gives the triangles tiny areas.)"""
    x = np.arange(-64, 65) / 64.0
    return np.stack([x, np.zeros_like(x), np.ones_like(x)], 1).astype(np.float32)


CLOUDS = {"plane": plane, "fold": fold, "tube": tube, "sphere_cap": sphere_cap}
