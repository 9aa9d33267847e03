"""Swing-ankle trajectories: lift-off and touch-down poses and the sample times in, ankle positions out, with zero
velocity and acceleration at both ends (Yu 2018, eq. 13-20), vectorised over samples.

Horizontal motion follows the quintic smoothstep 10 s^3 - 15 s^4 + 6 s^5 (Yu 2018, eq. 15-16, 19); the height
follows 64 H s^3 (1 - s)^3, the degree-6 polynomial with z = z' = z'' = 0 at both ends and its apex H at mid-swing
(Yu 2018, eq. 14, 17-18, 20). The "bspline" option interpolates the same key points (Yu 2018, eq. 13-14) with a
quintic B-spline clamped to zero velocity and acceleration at both ends (scipy.interpolate.make_interp_spline).
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.interpolate
from numpy.typing import ArrayLike, NDArray

METHODS = ("polynomial", "bspline")


def polynomial_profile(s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(horizontal fraction 0 -> 1, height fraction 0 -> 1 -> 0) at swing phase s in [0, 1]."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    if s.ndim == 0:
        return s * s * s * (10.0 + s * (-15.0 + 6.0 * s)), 64.0 * (s * (1.0 - s)) ** 3
    # in place: h in the same order of operations as the scalar branch (the same bits); z = 64 u u u, within an
    # ulp of 64 u ** 3, because u * u * u is faster than u ** 3 (`python benchmarks/gait.py --stages` times both)
    h = s * 6.0
    h += -15.0
    h *= s
    h += 10.0
    z = s * s
    z *= s
    h *= z
    u = 1.0 - s
    u *= s
    z = u * u
    z *= u
    z *= 64.0
    return h, z


@functools.lru_cache(maxsize=1)
def _splines() -> tuple[scipy.interpolate.BSpline, scipy.interpolate.BSpline]:
    clamp = ([(1, 0.0), (2, 0.0)], [(1, 0.0), (2, 0.0)])
    knots = np.array([0.0, 0.5, 1.0])
    return (scipy.interpolate.make_interp_spline(knots, [0.0, 0.5, 1.0], k=5, bc_type=clamp),
            scipy.interpolate.make_interp_spline(knots, [0.0, 1.0, 0.0], k=5, bc_type=clamp))


def bspline_profile(s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """As `polynomial_profile`, from the clamped quintic B-splines through lift-off, mid-swing and touch-down."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    hs, zs = _splines()
    return hs(s), zs(s)


def swing_ankle(s: ArrayLike, start: ArrayLike, end: ArrayLike, swing_height: float,
                method: str = "polynomial") -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(positions (N, 3), yaw (N,)) of the swing sole at phases s (N,) from start (N, 3: x, y, yaw) to end (N, 3),
    lifted by swing_height (metres) at mid-swing; yaw turns along the shorter way."""
    if method not in METHODS:
        raise ValueError(f"swing: {method!r} is not one of {METHODS}")
    h, z = (polynomial_profile if method == "polynomial" else bspline_profile)(s)
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    d = end - start  # one (N, 3) difference, then column views of it
    dyaw = d[..., 2] + np.pi
    dyaw %= 2 * np.pi
    dyaw -= np.pi
    h = np.asarray(h)
    out = np.empty(np.broadcast_shapes(h.shape, d.shape[:-1]) + (3,))
    # column by column: h[:, None] times the (N, 3)[:, :2] view runs numpy's inner loop 2 elements at a time
    # (slower than two column passes: `python benchmarks/gait.py --stages` times both)
    for j in (0, 1):
        np.multiply(h, d[..., j], out=out[..., j])
        out[..., j] += start[..., j]
    np.multiply(z, swing_height, out=out[..., 2])
    yaw = h * dyaw
    yaw += start[..., 2]
    return out, yaw
