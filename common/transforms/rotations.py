"""Rotation matrices: angles or 3 x 3 arrays in, checked SO(3) matrices, skew matrices and rotated vectors out."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._kernels import _affine_single, _as_f64, _BLOCK, _elem_mat, _index_str
from .conventions import ORTHO_TOL, TransformError


def _so3_error_rows(*m: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-matrix max deviation from SO(3).

    Rows r0, r1 unit and orthogonal, and r2 = r0 × r1, is equivalent to R Rᵀ = I with
    det R = +1 (Rekleitis, slide 5) and costs half of forming R Rᵀ and det R.
    """
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    e = np.abs(m00 * m00 + m01 * m01 + m02 * m02 - 1.0)
    np.maximum(e, np.abs(m10 * m10 + m11 * m11 + m12 * m12 - 1.0), out=e)
    np.maximum(e, np.abs(m00 * m10 + m01 * m11 + m02 * m12), out=e)
    np.maximum(e, np.abs(m01 * m12 - m02 * m11 - m20), out=e)
    np.maximum(e, np.abs(m02 * m10 - m00 * m12 - m21), out=e)
    np.maximum(e, np.abs(m00 * m11 - m01 * m10 - m22), out=e)
    return e


def _raise_not_rotation(m: NDArray[np.float64], name: str, index: str, atol: float) -> None:
    m = m.reshape(3, 3)
    where = f"{name}{index}" if index else name
    if not np.isfinite(m).all():
        raise TransformError(f"{where} contains NaN or infinity")
    det = float(np.linalg.det(m))
    dev = float(np.abs(m @ m.T - np.eye(3)).max())
    if dev <= max(atol, 1e-3) and det < 0:
        raise TransformError(f"{where} is a reflection, not a rotation: det = {det:.6g} (must be +1)")
    raise TransformError(
        f"{where} is not a rotation matrix: max |R Rᵀ - I| = {dev:.3g}, det = {det:.6g} "
        f"(tolerance {atol:g}; use project_to_so3 for drifted matrices)"
    )


def _check_so3_block(m9: NDArray[np.float64], atol: float, name: str, offset: int, lead: tuple[int, ...]) -> None:
    e = _so3_error_rows(*m9.T)
    ok = e <= atol  # NaN compares False, so non-finite input fails here too
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        _raise_not_rotation(m9[i], name, _index_str(offset + i, lead), atol)


def validate_rotation_matrix(R: ArrayLike, *, atol: float = ORTHO_TOL, name: str = "R") -> NDArray[np.float64]:
    """Return ``R`` as float64 (..., 3, 3) if every matrix is in SO(3) to ``atol``.

    Raises TransformError naming the first offending matrix: wrong shape, NaN/inf,
    a reflection (det -1) or not orthonormal.
    """
    a = _as_f64(R, name, (3, 3), finite=False)
    lead = a.shape[:-2]
    m9 = a.reshape(-1, 9)
    for s in range(0, m9.shape[0], _BLOCK):
        _check_so3_block(m9[s : s + _BLOCK], atol, name, s, lead)
    return a


def is_rotation_matrix(R: ArrayLike, *, atol: float = ORTHO_TOL) -> NDArray[np.bool_]:
    """Boolean (...) array: which matrices are in SO(3) to ``atol`` (shape errors still raise)."""
    a = _as_f64(R, "R", (3, 3), finite=False)
    m9 = a.reshape(-1, 9)
    with np.errstate(invalid="ignore", over="ignore"):
        ok = _so3_error_rows(*m9.T) <= atol
    return ok.reshape(a.shape[:-2])


def _rot_axis(angle: ArrayLike, axis: int, degrees: bool) -> NDArray[np.float64]:
    a = _as_f64(angle, "angle", ())
    if degrees:
        a = np.deg2rad(a)
    c, s = np.cos(a), np.sin(a)
    e = _elem_mat(axis, c, s, -s)
    out = np.empty(a.shape + (3, 3))
    for i in range(3):
        for j in range(3):
            out[..., i, j] = e[i][j]
    return out


def rot_x(angle: ArrayLike, *, degrees: bool = False) -> NDArray[np.float64]:
    """Rotation by ``angle`` about x, shape angle.shape + (3, 3) (Rekleitis, slide 8)."""
    return _rot_axis(angle, 0, degrees)


def rot_y(angle: ArrayLike, *, degrees: bool = False) -> NDArray[np.float64]:
    """Rotation by ``angle`` about y, shape angle.shape + (3, 3) (Rekleitis, slide 8)."""
    return _rot_axis(angle, 1, degrees)


def rot_z(angle: ArrayLike, *, degrees: bool = False) -> NDArray[np.float64]:
    """Rotation by ``angle`` about z, shape angle.shape + (3, 3) (Rekleitis, slide 8)."""
    return _rot_axis(angle, 2, degrees)


def project_to_so3(M: ArrayLike) -> NDArray[np.float64]:
    """Closest rotation (Frobenius norm) to each nearly-orthonormal 3 x 3 matrix.

    R = U diag(1, 1, det(U Vᵀ)) Vᵀ from M = U Σ Vᵀ (the Kabsch / Umeyama 1991 eq. 39-40
    construction), so a matrix with det < 0 also maps to a proper rotation.
    """
    a = _as_f64(M, "M", (3, 3))
    u, _, vt = np.linalg.svd(a)
    d = np.where(np.linalg.det(u @ vt) < 0.0, -1.0, 1.0)
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def skew(v: ArrayLike) -> NDArray[np.float64]:
    """[v×]: (..., 3) -> (..., 3, 3) with skew(a) @ b == cross(a, b)."""
    a = _as_f64(v, "v", (3,))
    out = np.zeros(a.shape[:-1] + (3, 3))
    x, y, z = a[..., 0], a[..., 1], a[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def vee(W: ArrayLike, *, atol: float = 1e-9) -> NDArray[np.float64]:
    """Inverse of :func:`skew`; raises if W is not skew-symmetric to ``atol``."""
    a = _as_f64(W, "W", (3, 3))
    if not (np.abs(a + np.swapaxes(a, -1, -2)) <= atol).all():
        raise TransformError("W is not skew-symmetric (W + Wᵀ != 0)")
    return np.stack([a[..., 2, 1], a[..., 0, 2], a[..., 1, 0]], axis=-1)


def rotate_vectors(R: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """R @ v for rotation matrices (..., 3, 3) and vectors (..., 3), broadcasting."""
    r = validate_rotation_matrix(R)
    x = _as_f64(v, "v", (3,))
    if r.ndim == 2:
        return _affine_single(r, None, x)  # see _affine_single for why not x @ r.T
    return np.einsum("...ij,...j->...i", r, x)
