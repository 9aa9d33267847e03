"""Rigid transforms: (R, t), 4 x 4 or (t, q) poses in; checked SE(3) matrices, products, inverses, moved points out."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._kernels import _affine_single, _as_f64, _BLOCK, _store
from .conventions import ORTHO_TOL, Convention, TransformError
from .quaternions import matrix_to_quat, quat_slerp, quat_to_matrix
from .rotations import validate_rotation_matrix


def validate_transform(T: ArrayLike, *, atol: float = ORTHO_TOL, name: str = "T") -> NDArray[np.float64]:
    """Return ``T`` as float64 (..., 4, 4) if each is [[R, t], [0, 0, 0, 1]] with R in SO(3)."""
    a = _as_f64(T, name, (4, 4), finite=False)
    if not np.isfinite(a).all():
        raise TransformError(f"{name} contains NaN or infinity")
    bottom = a[..., 3, :]
    if not (np.abs(bottom - (0.0, 0.0, 0.0, 1.0)) <= atol).all():
        raise TransformError(f"{name} is not homogeneous: last row must be [0, 0, 0, 1]")
    validate_rotation_matrix(a[..., :3, :3], atol=atol, name=f"{name}[..., :3, :3]")
    return a


def make_transform(R: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """[[R, t], [0, 0, 0, 1]] (Rekleitis, slide 6); R validated, leading dims broadcast."""
    r = validate_rotation_matrix(R)
    v = _as_f64(t, "t", (3,))
    try:
        lead = np.broadcast_shapes(r.shape[:-2], v.shape[:-1])
    except ValueError:
        raise TransformError(f"R {r.shape} and t {v.shape} do not broadcast") from None
    out = np.zeros(lead + (4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = v
    out[..., 3, 3] = 1.0
    return out


def split_transform(T: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(R (..., 3, 3), t (..., 3)) copies of a validated transform."""
    a = validate_transform(T)
    return a[..., :3, :3].copy(), a[..., :3, 3].copy()


def compose_transforms(*Ts: ArrayLike) -> NDArray[np.float64]:
    """T_1 @ T_2 @ ... (so compose_transforms(T_ab, T_bc) = T_ac), broadcasting.

    Composed as R = R1 R2, t = R1 t2 + t1 with an exact [0, 0, 0, 1] last row.
    """
    if not Ts:
        raise TransformError("compose_transforms needs at least one transform")
    acc = validate_transform(Ts[0], name="T[0]").copy()
    for n, T in enumerate(Ts[1:], start=1):
        b = validate_transform(T, name=f"T[{n}]")
        try:
            lead = np.broadcast_shapes(acc.shape[:-2], b.shape[:-2])
        except ValueError:
            raise TransformError(f"transforms do not broadcast: {acc.shape} vs {b.shape}") from None
        out = np.zeros(lead + (4, 4))
        out[..., :3, :3] = acc[..., :3, :3] @ b[..., :3, :3]
        out[..., :3, 3] = np.einsum("...ij,...j->...i", acc[..., :3, :3], b[..., :3, 3]) + acc[..., :3, 3]
        out[..., 3, 3] = 1.0
        acc = out
    return acc


def invert_transform(T: ArrayLike) -> NDArray[np.float64]:
    """T⁻¹ = [[Rᵀ, -Rᵀ t], [0, 1]] (exact for rigid transforms; no matrix inverse)."""
    a = validate_transform(T)
    rt = np.swapaxes(a[..., :3, :3], -1, -2)
    out = np.zeros(a.shape)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, a[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _points_block(T16: NDArray[np.float64], p3: NDArray[np.float64], out3: NDArray[np.float64]) -> None:
    r00, r01, r02, t0, r10, r11, r12, t1, r20, r21, r22, t2 = T16[:, :12].T
    x, y, z = p3.T
    _store(out3, (
        r00 * x + r01 * y + r02 * z + t0,
        r10 * x + r11 * y + r12 * z + t1,
        r20 * x + r21 * y + r22 * z + t2,
    ))  # fmt: skip


def transform_points(T: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """R p + t for transforms (..., 4, 4) and points (..., 3), broadcasting.

    One transform and N x 3 points, and one transform per point, run blocked elementwise
    kernels; other broadcasts use einsum. Hand-written:
    ~3x faster than ``RigidTransform.from_matrix(T).apply(points)`` at 1e6 points.
    """
    a = validate_transform(T)
    p = _as_f64(points, "points", (3,))
    if a.ndim == 2:
        return _affine_single(a[:3, :3], a[:3, 3], p)
    try:
        lead = np.broadcast_shapes(a.shape[:-2], p.shape[:-1])
    except ValueError:
        raise TransformError(f"T {a.shape} and points {p.shape} do not broadcast") from None
    if a.shape[:-2] == lead and p.shape[:-1] == lead:
        t16 = a.reshape(-1, 16)
        p3 = p.reshape(-1, 3)
        out = np.empty((p3.shape[0], 3))
        for s in range(0, p3.shape[0], _BLOCK):
            _points_block(t16[s : s + _BLOCK], p3[s : s + _BLOCK], out[s : s + _BLOCK])
        return out.reshape(lead + (3,))
    return np.einsum("...ij,...j->...i", a[..., :3, :3], p) + a[..., :3, 3]


def interpolate_transforms(T0: ArrayLike, T1: ArrayLike, t: ArrayLike) -> NDArray[np.float64]:
    """Rotation by slerp, translation by lerp (as tf2 does), at fraction t (broadcasting).

    t = 0 gives T0 and t = 1 gives T1 (to rounding); other t extrapolate.
    """
    a = validate_transform(T0, name="T0")
    b = validate_transform(T1, name="T1")
    tt = _as_f64(t, "t", ())
    try:
        np.broadcast_shapes(a.shape[:-2], b.shape[:-2], tt.shape)
    except ValueError:
        raise TransformError(f"T0 {a.shape}, T1 {b.shape} and t {tt.shape} do not broadcast") from None
    qa = matrix_to_quat(a[..., :3, :3], convention="hamilton")
    qb = matrix_to_quat(b[..., :3, :3], convention="hamilton")
    q = quat_slerp(qa, qb, tt, convention="hamilton")
    tr = (1.0 - tt[..., None]) * a[..., :3, 3] + tt[..., None] * b[..., :3, 3]
    out = np.zeros(q.shape[:-1] + (4, 4))
    out[..., :3, :3] = quat_to_matrix(q, convention="hamilton")
    out[..., :3, 3] = tr
    out[..., 3, 3] = 1.0
    return out


def pose_to_transform(translation: ArrayLike, quat: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """[[R(q), t], [0, 1]] from a translation (..., 3) and unit quaternion (..., 4)."""
    return make_transform(quat_to_matrix(quat, convention=convention), translation)


def transform_to_pose(T: ArrayLike, *, convention: Convention) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(translation (..., 3), canonical quaternion (..., 4)) of transforms."""
    a = validate_transform(T)
    return a[..., :3, 3].copy(), matrix_to_quat(a[..., :3, :3], convention=convention)
