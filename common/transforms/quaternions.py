"""Quaternions (Hamilton or JPL): matrices or quaternions in, unit quaternions, products, slerp and matrices out."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._kernels import (
    _as_f64,
    _BLOCK,
    _canonical_own,
    _canonicalise_rows,
    _convention,
    _from_ham,
    _index_str,
    _store,
    _to_ham,
)
from .conventions import ORTHO_TOL, UNIT_TOL, Convention, TransformError
from .rotations import _check_so3_block


def _check_unit_block(q4: NDArray[np.float64], name: str, offset: int, lead: tuple[int, ...]) -> NDArray[np.float64]:
    """Norms of quaternion rows; raises if any is not 1 to UNIT_TOL (or is NaN/inf)."""
    n = np.sqrt(np.einsum("ij,ij->i", q4, q4))
    ok = np.abs(n - 1.0) <= UNIT_TOL
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        where = f"{name}{_index_str(offset + i, lead)}"
        if not np.isfinite(q4[i]).all():
            raise TransformError(f"{where} contains NaN or infinity")
        raise TransformError(
            f"{where} is not a unit quaternion: |q| = {n[i]:.12g} (tolerance {UNIT_TOL:g}); "
            "call quat_normalize first"
        )
    return n


# Shepperd (1978): 4w² = 1 + tr, 4x² = 1 + 2 R00 - tr, ...; divide by the largest so the
# other components come from well-conditioned off-diagonal sums and differences.
# Columns of V below: 0..3 = 1+tr, 1+2R00-tr, 1+2R11-tr, 1+2R22-tr; 4 = R21-R12,
# 5 = R02-R20, 6 = R10-R01, 7 = R01+R10, 8 = R02+R20, 9 = R12+R21. Row c of _SHEPPERD
# lists the columns forming 4·q_c·(w, x, y, z) when q_c is the largest component.
_SHEPPERD = np.array([[0, 4, 5, 6], [4, 1, 7, 8], [5, 7, 2, 9], [6, 8, 9, 3]])


def _mat_quat_block(
    m9: NDArray[np.float64], atol: float, name: str, offset: int, lead: tuple[int, ...],
    out4: NDArray[np.float64], *, canonical: bool,
) -> None:
    _check_so3_block(m9, atol, name, offset, lead)
    b = m9.shape[0]
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m9.T
    V = np.empty((10, b))
    tr = m00 + m11 + m22
    np.add(tr, 1.0, out=V[0])
    np.subtract(2.0 * m00 + 1.0, tr, out=V[1])
    np.subtract(2.0 * m11 + 1.0, tr, out=V[2])
    np.subtract(2.0 * m22 + 1.0, tr, out=V[3])
    np.subtract(m21, m12, out=V[4])
    np.subtract(m02, m20, out=V[5])
    np.subtract(m10, m01, out=V[6])
    np.add(m01, m10, out=V[7])
    np.add(m02, m20, out=V[8])
    np.add(m12, m21, out=V[9])
    choice = V[:4].argmax(axis=0)
    q = V[_SHEPPERD[choice].T, np.arange(b)]  # (4, b) = 4 q_c (w, x, y, z)
    # Normalising by the norm (not by 4 q_c) also gives a unit quaternion for the
    # slightly non-orthonormal matrices accepted within ORTHO_TOL.
    q /= np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if canonical:
        _canonicalise_rows(q[0], q[1], q[2], q[3])
    out4[:] = q.T


def matrix_to_quat(R: ArrayLike, *, convention: Convention, canonical: bool = True) -> NDArray[np.float64]:
    """Unit quaternions (..., 4) in ``convention`` of rotation matrices (validated).

    Shepperd's method (1978) in cache-sized blocks; canonical sign unless
    ``canonical=False``. Hand-written: 3-5x faster than scipy's ``from_matrix`` at 1e6,
    whose validation takes a LAPACK determinant and a Gram matrix per input.
    """
    conv = _convention(convention)
    a = _as_f64(R, "R", (3, 3), finite=False)
    lead = a.shape[:-2]
    m9 = a.reshape(-1, 9)
    out = np.empty((m9.shape[0], 4))
    for s in range(0, m9.shape[0], _BLOCK):
        _mat_quat_block(m9[s : s + _BLOCK], ORTHO_TOL, "R", s, lead, out[s : s + _BLOCK], canonical=canonical)
    return _from_ham(out.reshape(lead + (4,)), conv, canonical=canonical)


def _quat_mat_block(
    qh: NDArray[np.float64], name: str, offset: int, lead: tuple[int, ...], out9: NDArray[np.float64]
) -> None:
    n = _check_unit_block(qh, name, offset, lead)
    w, x, y, z = qh.T
    # s = 2/|q|² makes the matrix exactly orthonormal for the tiny norm errors accepted.
    s = 2.0 / (n * n)
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    # R(q) = (w² - |v|²) I + 2 v vᵀ + 2 w [v×] for q = (w, v), ij = k (Rekleitis slide 19).
    _store(out9, (
        1.0 - (yy + zz), xy - wz, xz + wy,
        xy + wz, 1.0 - (xx + zz), yz - wx,
        xz - wy, yz + wx, 1.0 - (xx + yy),
    ))  # fmt: skip


def quat_to_matrix(q: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4).

    Hamilton: R = (w² - |v|²) I + 2 v vᵀ + 2 w [v×]. JPL: C = (2w² - 1) I - 2 w [v×] +
    2 v vᵀ (Trawny & Roumeliotis 2005); evaluated as the Hamilton formula of
    (w, -v), which is the same expression. Hand-written: 1.2-1.3x faster than scipy's
    ``from_quat(q).as_matrix()`` at 1e6 and also checks |q| instead of normalising.
    """
    conv = _convention(convention)
    qh = _to_ham(_as_f64(q, "q", (4,), finite=False), conv)
    lead = qh.shape[:-1]
    flat = qh.reshape(-1, 4)
    out = np.empty((flat.shape[0], 9))
    for s in range(0, flat.shape[0], _BLOCK):
        _quat_mat_block(flat[s : s + _BLOCK], "q", s, lead, out[s : s + _BLOCK])
    return out.reshape(lead + (3, 3))


def quat_identity(*, convention: Convention) -> NDArray[np.float64]:
    """The identity rotation: (1, 0, 0, 0) Hamilton, (0, 0, 0, 1) JPL."""
    return _from_ham(np.array([1.0, 0.0, 0.0, 0.0]), _convention(convention))


def _ham_mul(p: NDArray[np.float64], q: NDArray[np.float64], w: int = 0) -> NDArray[np.float64]:
    """Hamilton product of (..., 4) arrays, broadcasting; the scalar is at index ``w``
    (0: (w, x, y, z); 3: (x, y, z, w)) and the output keeps that layout."""
    v = (1, 2, 3) if w == 0 else (0, 1, 2)
    pw, px, py, pz = p[..., w], p[..., v[0]], p[..., v[1]], p[..., v[2]]
    qw, qx, qy, qz = q[..., w], q[..., v[0]], q[..., v[1]], q[..., v[2]]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., w] = pw * qw - px * qx - py * qy - pz * qz
    out[..., v[0]] = pw * qx + px * qw + py * qz - pz * qy
    out[..., v[1]] = pw * qy - px * qz + py * qw + pz * qx
    out[..., v[2]] = pw * qz + px * qy - py * qx + pz * qw
    return out


def quat_multiply(q: ArrayLike, p: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """Quaternion product q ⊗ p in ``convention`` (any quaternions; broadcasting).

    In both conventions the product composes like the matrices: R(q ⊗ p) = R(q) R(p).
    Hamilton (ij = k): (q_w p_w - q·p, q_w p + p_w q + q × p). JPL (ij = -k):
    (q_4 p + p_4 q - q × p, q_4 p_4 - q·p) (Trawny & Roumeliotis 2005), which is the
    Hamilton formula with the factors swapped, p ⊗ q, on the same components
    (Sommer et al. 2018, "Why and how to avoid the flipped quaternion multiplication").
    """
    conv = _convention(convention)
    a = _as_f64(q, "q", (4,))
    b = _as_f64(p, "p", (4,))
    try:
        np.broadcast_shapes(a.shape, b.shape)
    except ValueError:
        raise TransformError(f"q and p do not broadcast: {a.shape} vs {b.shape}") from None
    if conv == "hamilton":
        return _ham_mul(a, b, 0)
    return _ham_mul(b, a, 3)


def quat_conjugate(q: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """Conjugate: vector part negated (same formula in both conventions, scalar in place)."""
    conv = _convention(convention)
    out = _as_f64(q, "q", (4,)).copy()
    if conv == "hamilton":
        out[..., 1:] *= -1.0
    else:
        out[..., :3] *= -1.0
    return out


def quat_inverse(q: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """q⁻¹ = q* / |q|² (any non-zero quaternion)."""
    a = _as_f64(q, "q", (4,))
    n2 = np.einsum("...i,...i->...", a, a)
    if not (n2 > 0).all():
        raise TransformError("cannot invert a zero quaternion")
    return quat_conjugate(a, convention=convention) / n2[..., None]


def quat_normalize(q: ArrayLike) -> NDArray[np.float64]:
    """q / |q| (convention-agnostic); raises for a zero quaternion."""
    a = _as_f64(q, "q", (4,))
    n = np.sqrt(np.einsum("...i,...i->...", a, a))
    if not (n > 0).all():
        raise TransformError("cannot normalise a zero quaternion")
    return a / n[..., None]


def quat_canonical(q: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """Choose the sign of q (q and -q are one rotation): scalar > 0; if the scalar is
    exactly 0, the first non-zero of x, y, z (in this convention's components) > 0."""
    conv = _convention(convention)
    return _canonical_own(_as_f64(q, "q", (4,)), conv)


def quat_rotate(q: ArrayLike, v: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """R(q) v for unit q (..., 4) and vectors (..., 3), broadcasting.

    Hamilton: q ⊗ (0, v) ⊗ q*; JPL: q ⊗ (v, 0) ⊗ q⁻¹ with the JPL product (Trawny &
    Roumeliotis 2005) - both equal the matrix of q, by its convention, times v.
    """
    conv = _convention(convention)
    qh = _to_ham(_as_f64(q, "q", (4,)), conv)
    x = _as_f64(v, "v", (3,))
    n = np.sqrt(np.einsum("...i,...i->...", qh, qh))
    if not (np.abs(n - 1.0) <= UNIT_TOL).all():
        raise TransformError(
            f"q is not a unit quaternion (|q| up to {np.abs(n - 1).max():.3g} from 1); call quat_normalize first"
        )
    qh = qh / n[..., None]
    w, u = qh[..., :1], qh[..., 1:]
    # v' = v + 2w (u × v) + 2 u × (u × v): the sandwich product expanded.
    t = 2.0 * np.cross(u, x)
    return x + w * t + np.cross(u, t)


def quat_slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """Shortest-path spherical linear interpolation (Shoemake 1985), broadcasting.

    t = 0 gives q0, t = 1 gives ±q1; t outside [0, 1] extrapolates along the same
    geodesic. Convention-independent in components (JPL = conjugate, an isometry), so
    the same formula serves both; ``convention`` is only checked.
    """
    _convention(convention)
    a = _as_f64(q0, "q0", (4,))
    b = _as_f64(q1, "q1", (4,))
    tt = _as_f64(t, "t", ())[..., None]
    for name, arr in (("q0", a), ("q1", b)):
        n = np.sqrt(np.einsum("...i,...i->...", arr, arr))
        if not (np.abs(n - 1.0) <= UNIT_TOL).all():
            raise TransformError(f"{name} is not a unit quaternion; call quat_normalize first")
    a = quat_normalize(a)
    b = quat_normalize(b)
    dot = np.einsum("...i,...i->...", a, b)[..., None]
    b = np.where(dot < 0.0, -b, b)  # q1 and -q1 are one rotation: take the short arc
    # Angle between a and b on S³ from atan2 of chord lengths: accurate at 0 and π/2,
    # where acos(dot) loses half the digits.
    om = 2.0 * np.arctan2(np.linalg.norm(a - b, axis=-1, keepdims=True), np.linalg.norm(a + b, axis=-1, keepdims=True))
    so = np.sin(om)
    small = om < 1e-8  # sin(x)/x = 1 - x²/6: linear weights are exact to 1e-17 there
    safe = np.where(small, 1.0, so)
    wa = np.where(small, 1.0 - tt, np.sin((1.0 - tt) * om) / safe)
    wb = np.where(small, tt, np.sin(tt * om) / safe)
    out = wa * a + wb * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def quat_angle_between(q: ArrayLike, p: ArrayLike, *, convention: Convention) -> NDArray[np.float64]:
    """Angle in [0, π] of the rotation taking q to p (geodesic distance on SO(3))."""
    conv = _convention(convention)
    a = quat_normalize(_to_ham(_as_f64(q, "q", (4,)), conv))
    b = quat_normalize(_to_ham(_as_f64(p, "p", (4,)), conv))
    a[..., 1:] *= -1.0
    r = _ham_mul(a, b)
    return 2.0 * np.arctan2(np.linalg.norm(r[..., 1:], axis=-1), np.abs(r[..., 0]))


def hamilton_to_jpl(q: ArrayLike) -> NDArray[np.float64]:
    """JPL (x, y, z, w) quaternion of the same rotation (same matrix): (-x, -y, -z, w)."""
    return _from_ham(_as_f64(q, "q", (4,)), "jpl")


def jpl_to_hamilton(q: ArrayLike) -> NDArray[np.float64]:
    """Hamilton (w, x, y, z) quaternion of the same rotation (same matrix) as a JPL one."""
    return _to_ham(_as_f64(q, "q", (4,)), "jpl")
