"""Axis-angle and rotation vectors (exp / log maps) in, matrices, quaternions and rotation angles out, and back."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation as _Rotation

from ._kernels import _as_f64, _BLOCK, _canonicalise_rows, _convention, _from_ham, _store, _to_ham
from .conventions import Convention, TransformError
from .quaternions import _check_unit_block, matrix_to_quat, quat_angle_between


def _rotvec_quat_block(rv: NDArray[np.float64], out4: NDArray[np.float64]) -> None:
    x, y, z = rv.T
    th = np.sqrt(x * x + y * y + z * z)
    half = 0.5 * th
    small = th < 1e-3
    # sin(θ/2)/θ; its Taylor series 1/2 - θ²/48 + θ⁴/3840 is exact to 1e-22 below 1e-3,
    # where the division would lose digits (and is 0/0 at θ = 0).
    th2 = th * th
    k = np.where(small, 0.5 - th2 / 48.0 + th2 * th2 / 3840.0, np.sin(half) / np.where(small, 1.0, th))
    w = np.cos(half)
    qx, qy, qz = k * x, k * y, k * z
    _canonicalise_rows(w, qx, qy, qz)
    _store(out4, (w, qx, qy, qz))


def rotvec_to_quat(rotvec: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """Canonical unit quaternion of the rotation by |r| about r/|r| (exp map)."""
    conv = _convention(convention)
    a = _as_f64(rotvec, "rotvec", (3,))
    lead = a.shape[:-1]
    flat = a.reshape(-1, 3)
    out = np.empty((flat.shape[0], 4))
    for s in range(0, flat.shape[0], _BLOCK):
        _rotvec_quat_block(flat[s : s + _BLOCK], out[s : s + _BLOCK])
    return _from_ham(out.reshape(lead + (4,)), conv, canonical=True)


def _quat_rotvec_block(qh: NDArray[np.float64], out3: NDArray[np.float64]) -> None:
    w, x, y, z = (c.copy() for c in qh.T)
    _canonicalise_rows(w, x, y, z)  # w >= 0, so θ = 2 atan2(|v|, w) lies in [0, π]
    nv = np.sqrt(x * x + y * y + z * z)
    small = nv < 1e-8
    # θ/|v| = 2 atan(|v|/w)/|v| = (2/w)(1 - (|v|/w)²/3 + ...) for small |v| (w ≈ 1).
    f = np.where(small, (2.0 / w) * (1.0 - nv * nv / (3.0 * w * w)), 2.0 * np.arctan2(nv, w) / np.where(small, 1.0, nv))
    _store(out3, (f * x, f * y, f * z))


def quat_to_rotvec(q: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """Rotation vector θ n, θ in [0, π], of unit quaternions (log map)."""
    conv = _convention(convention)
    qh = _to_ham(_as_f64(q, "q", (4,), finite=False), conv)
    lead = qh.shape[:-1]
    flat = qh.reshape(-1, 4)
    out = np.empty((flat.shape[0], 3))
    for s in range(0, flat.shape[0], _BLOCK):
        blk = flat[s : s + _BLOCK]
        n = _check_unit_block(blk, "q", s, lead)
        _quat_rotvec_block(blk / n[:, None], out[s : s + _BLOCK])
    return out.reshape(lead + (3,))


def rotvec_to_matrix(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Rodrigues: R = I + sin θ [n×] + (1 - cos θ) [n×]² for r = θ n (Rekleitis, slide 17).

    Delegated to scipy's ``Rotation.from_rotvec(r).as_matrix()`` (half-angle quaternion
    with a Taylor series near θ = 0): it measured ~10% faster than a fused blocked numpy
    kernel here (66 vs 73 ms at 1e6). Input is validated here first (a few ms).
    """
    a = _as_f64(rotvec, "rotvec", (3,))
    return np.asarray(_Rotation.from_rotvec(a).as_matrix(), dtype=np.float64)


def matrix_to_rotvec(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector (θ in [0, π]) of rotation matrices (validated)."""
    return quat_to_rotvec(matrix_to_quat(R, convention="hamilton"), convention="hamilton")


def so3_exp(omega: ArrayLike) -> NDArray[np.float64]:
    """exp: so(3) -> SO(3) for ω given as a 3-vector (same as :func:`rotvec_to_matrix`)."""
    return rotvec_to_matrix(omega)


def so3_log(R: ArrayLike) -> NDArray[np.float64]:
    """log: SO(3) -> so(3) as a 3-vector, |ω| in [0, π] (same as :func:`matrix_to_rotvec`)."""
    return matrix_to_rotvec(R)


def axis_angle_to_matrix(axis: ArrayLike, angle: ArrayLike, *, degrees: bool = False) -> NDArray[np.float64]:
    """Rotation by ``angle`` about ``axis`` (normalised here; zero axis raises)."""
    ax = _as_f64(axis, "axis", (3,))
    an = _as_f64(angle, "angle", ())
    if degrees:
        an = np.deg2rad(an)
    n = np.linalg.norm(ax, axis=-1, keepdims=True)
    if not (n > 0).all():
        raise TransformError("axis must be non-zero")
    try:
        rv = ax / n * an[..., None]
    except ValueError:
        raise TransformError(f"axis {ax.shape} and angle {an.shape} do not broadcast") from None
    return rotvec_to_matrix(rv)


def matrix_to_axis_angle(R: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(unit axis (..., 3), angle in [0, π]). For the identity the axis is (1, 0, 0)."""
    rv = matrix_to_rotvec(R)
    th = np.linalg.norm(rv, axis=-1)
    zero = th == 0.0
    axis = rv / np.where(zero, 1.0, th)[..., None]
    axis[zero] = (1.0, 0.0, 0.0)
    return axis, th


def rotation_angle(R: ArrayLike) -> NDArray[np.float64]:
    """Rotation angle in [0, π] of each matrix (|log R|)."""
    q = matrix_to_quat(R, convention="hamilton")
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def angle_between(R1: ArrayLike, R2: ArrayLike) -> NDArray[np.float64]:
    """Geodesic distance in [0, π] between rotation matrices: angle of R1ᵀ R2."""
    return quat_angle_between(
        matrix_to_quat(R1, convention="hamilton"), matrix_to_quat(R2, convention="hamilton"), convention="hamilton"
    )
