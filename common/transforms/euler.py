"""Euler / fixed angles (12 sequences, roll/pitch/yaw) in, rotation matrices and quaternions out, and back."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._kernels import (
    _as_f64,
    _BLOCK,
    _canonicalise_rows,
    _check_intrinsic,
    _convention,
    _elem_mat,
    _from_ham,
    _mat_sym,
    _parse_seq,
    _qmul_sym,
    _store,
    _to_ham,
    _wrap,
)
from .conventions import GIMBAL_TOL, ORTHO_TOL, Convention, TransformError
from .quaternions import _check_unit_block, _mat_quat_block


def _euler_axes(seq: str, intrinsic: bool) -> tuple[tuple[int, int, int], bool]:
    """(i, j, k) for the extrinsic form R = R_k(θ3) R_j(θ2) R_i(θ1), and whether the
    user's angle order is reversed relative to (θ1, θ2, θ3).

    Extrinsic (a1 a2 a3) with angles (φ1 φ2 φ3) is R_a3(φ3) R_a2(φ2) R_a1(φ1), which is
    also intrinsic (a3 a2 a1) with angles (φ3 φ2 φ1) (Rekleitis, slide 11).
    """
    _check_intrinsic(intrinsic)
    axes = _parse_seq(seq)
    if intrinsic:
        return (axes[2], axes[1], axes[0]), True
    return axes, False


def _euler_mat_block(a3: NDArray[np.float64], axes: tuple[int, int, int], out9: NDArray[np.float64]) -> None:
    """angles (b, 3) in extrinsic order (θ1 about i first) -> R_k(θ3) R_j(θ2) R_i(θ1)."""
    if not np.isfinite(a3).all():
        raise TransformError("angles contain NaN or infinity")
    t = a3.T
    c, s = np.cos(t), np.sin(t)
    ns = np.negative(s)
    e1 = _elem_mat(axes[0], c[0], s[0], ns[0])
    e2 = _elem_mat(axes[1], c[1], s[1], ns[1])
    e3 = _elem_mat(axes[2], c[2], s[2], ns[2])
    m = _mat_sym(e3, _mat_sym(e2, e1))
    _store(out9, [m[i][j] for i in range(3) for j in range(3)])


def _euler_rows(
    angles: ArrayLike, seq: str, intrinsic: bool, degrees: bool
) -> tuple[NDArray[np.float64], tuple[int, int, int], tuple[int, ...]]:
    """Angles as (N, 3) radians in application order, the axis indices, and the leading shape."""
    axes, rev = _euler_axes(seq, intrinsic)
    a = _as_f64(angles, "angles", (3,), finite=False)
    if degrees:
        a = np.deg2rad(a)
    flat = a.reshape(-1, 3)
    return (flat[:, ::-1] if rev else flat), axes, a.shape[:-1]


def euler_to_matrix(
    angles: ArrayLike, seq: str, *, intrinsic: bool, degrees: bool = False
) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) from angles (..., 3) about the axes ``seq``.

    ``intrinsic=True``: R = R_a1(φ1) R_a2(φ2) R_a3(φ3) (moving axes, Euler angles);
    ``intrinsic=False``: R = R_a3(φ3) R_a2(φ2) R_a1(φ1) (fixed axes, fixed angles).
    Built as a product of the elementary matrices (Rekleitis, slides 8-9) without going
    through quaternions, so each entry is a short product of sines and cosines.
    Hand-written rather than scipy's ``from_euler(...).as_matrix()``: 5-8x faster at 1e6
    (scipy composes per-axis quaternions with per-element overhead).
    """
    flat, axes, lead = _euler_rows(angles, seq, intrinsic, degrees)
    out = np.empty((flat.shape[0], 9))
    for s in range(0, flat.shape[0], _BLOCK):
        _euler_mat_block(flat[s : s + _BLOCK], axes, out[s : s + _BLOCK])
    return out.reshape(lead + (3, 3))


def _euler_quat_block(a3: NDArray[np.float64], axes: tuple[int, int, int], out4: NDArray[np.float64]) -> None:
    if not np.isfinite(a3).all():
        raise TransformError("angles contain NaN or infinity")
    h = 0.5 * a3.T
    c, s = np.cos(h), np.sin(h)

    def elem(n: int):
        q = [c[n], 0, 0, 0]
        q[1 + axes[n]] = s[n]
        return q

    # Extrinsic composition: later rotations multiply on the left.
    q = _qmul_sym(elem(2), _qmul_sym(elem(1), elem(0)))
    b = a3.shape[0]
    # Fresh arrays: the canonicalisation below works in place.
    w, x, y, z = (np.full(b, float(e)) if isinstance(e, int) else np.array(e, dtype=np.float64) for e in q)
    _canonicalise_rows(w, x, y, z)
    _store(out4, (w, x, y, z))


def euler_to_quat(
    angles: ArrayLike, seq: str, *, intrinsic: bool, convention: Convention, degrees: bool = False
) -> NDArray[np.float64]:
    """Canonical unit quaternions (..., 4) in ``convention`` from Euler/fixed angles."""
    conv = _convention(convention)
    flat, axes, lead = _euler_rows(angles, seq, intrinsic, degrees)
    out = np.empty((flat.shape[0], 4))
    for s in range(0, flat.shape[0], _BLOCK):
        _euler_quat_block(flat[s : s + _BLOCK], axes, out[s : s + _BLOCK])
    return _from_ham(out.reshape(lead + (4,)), conv, canonical=True)


def _quat_euler_block(
    qh: NDArray[np.float64], axes: tuple[int, int, int], rev: bool, tol: float,
    out3: NDArray[np.float64], sing_out: NDArray[np.bool_],
) -> None:
    """Bernardes & Viollet (2022) direct quaternion -> angles, for R = R_k(θ3) R_j(θ2) R_i(θ1).

    Hamilton quaternion rows (b, 4) -> angles in the user's order, singular flags.
    """
    w, x, y, z = qh.T
    v = (x, y, z)
    i, j, k = axes
    proper = i == k
    if proper:
        k = 3 - i - j  # the axis not in the sequence
    eps = (i - j) * (j - k) * (k - i) // 2  # +1 for an even permutation (xyz), -1 odd
    if proper:
        a, b, c, d = w, v[i], v[j], v[k] * eps
    else:
        # B&V 2022 reduce Tait-Bryan to the proper case by a fixed 90° rotation about j
        # (a, b, c, d scaled by √2, which atan2 ignores); the middle angle shifts by π/2.
        a, b, c, d = w - v[j], v[i] + v[k] * eps, v[j] + w, v[k] * eps - v[i]
    # θ2 = 2 atan2(|(c, d)|, |(a, b)|) in [0, π]: accurate everywhere, unlike acos.
    th2 = 2.0 * np.arctan2(np.hypot(c, d), np.hypot(a, b))
    hs = np.arctan2(b, a)  # (θ1 + θ3) / 2
    hd = np.arctan2(d, c)  # (θ3 - θ1) / 2
    th1 = hs - hd
    th3 = hs + hd
    e3 = 1.0 if proper else float(eps)
    if not proper:
        th3 = th3 * e3
    s0 = th2 <= tol  # θ2 ≈ 0: only θ1 + e3 θ3 = 2 hs is defined
    spi = th2 >= math.pi - tol  # θ2 ≈ π: only e3 θ3 - θ1 = 2 hd is defined
    sing = s0 | spi
    if sing.any():
        if rev:  # intrinsic: the user's third angle is θ1
            th1 = np.where(sing, 0.0, th1)
            th3 = np.where(s0, e3 * 2.0 * hs, np.where(spi, e3 * 2.0 * hd, th3))
        else:  # extrinsic: the user's third angle is θ3
            th3 = np.where(sing, 0.0, th3)
            th1 = np.where(s0, 2.0 * hs, np.where(spi, -2.0 * hd, th1))
        # Snap the middle angle: the rebuilt matrix then differs from R by a rotation of
        # at most `tol` rad (the part the 2-parameter solution cannot express).
        th2 = np.where(s0, 0.0, np.where(spi, math.pi, th2))
    if not proper:
        th2 = th2 - 0.5 * math.pi
    th1 = _wrap(th1)
    th3 = _wrap(th3)
    if rev:
        _store(out3, (th3, th2, th1))
    else:
        _store(out3, (th1, th2, th3))
    sing_out[:] = sing


def quat_to_euler(
    q: ArrayLike, seq: str, *, intrinsic: bool, convention: Convention,
    degrees: bool = False, singular_tol: float = GIMBAL_TOL,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(angles (..., 3), singular (...)) from unit quaternions; see :func:`matrix_to_euler`."""
    conv = _convention(convention)
    axes, rev = _euler_axes(seq, intrinsic)
    qh = _to_ham(_as_f64(q, "q", (4,), finite=False), conv)
    lead = qh.shape[:-1]
    flat = qh.reshape(-1, 4)
    out = np.empty((flat.shape[0], 3))
    sing = np.empty(flat.shape[0], dtype=bool)
    for s in range(0, flat.shape[0], _BLOCK):
        blk = flat[s : s + _BLOCK]
        n = _check_unit_block(blk, "q", s, lead)
        _quat_euler_block(blk / n[:, None], axes, rev, singular_tol, out[s : s + _BLOCK], sing[s : s + _BLOCK])
    ang = out.reshape(lead + (3,))
    return (np.rad2deg(ang) if degrees else ang), sing.reshape(lead)


def matrix_to_euler(
    R: ArrayLike, seq: str, *, intrinsic: bool, degrees: bool = False, singular_tol: float = GIMBAL_TOL
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Inverse problem (Rekleitis, slide 10): angles (..., 3) and ``singular`` (...).

    ``euler_to_matrix(angles, seq, intrinsic=...)`` rebuilds R to machine precision
    where ``singular`` is False and to ``singular_tol`` where it is True (gimbal lock:
    middle angle within ``singular_tol`` rad of ±π/2, or of 0 / π for proper Euler;
    the third angle is then 0). Never NaN. Ranges: see the package docstring.
    """
    axes, rev = _euler_axes(seq, intrinsic)
    a = _as_f64(R, "R", (3, 3), finite=False)
    lead = a.shape[:-2]
    m9 = a.reshape(-1, 9)
    n = m9.shape[0]
    out = np.empty((n, 3))
    sing = np.empty(n, dtype=bool)
    q = np.empty((min(n, _BLOCK), 4))
    for s in range(0, n, _BLOCK):
        blk = m9[s : s + _BLOCK]
        qb = q[: blk.shape[0]]
        _mat_quat_block(blk, ORTHO_TOL, "R", s, lead, qb, canonical=False)
        _quat_euler_block(qb, axes, rev, singular_tol, out[s : s + _BLOCK], sing[s : s + _BLOCK])
    ang = out.reshape(lead + (3,))
    return (np.rad2deg(ang) if degrees else ang), sing.reshape(lead)


def rpy_to_matrix(rpy: ArrayLike, *, degrees: bool = False) -> NDArray[np.float64]:
    """(roll, pitch, yaw) -> Rz(yaw) Ry(pitch) Rx(roll) (fixed x-y-z; Rekleitis slides 9, 12-15)."""
    return euler_to_matrix(rpy, "xyz", intrinsic=False, degrees=degrees)


def matrix_to_rpy(
    R: ArrayLike, *, degrees: bool = False, singular_tol: float = GIMBAL_TOL
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(roll, pitch, yaw), singular. At pitch = ±90° (gimbal lock) yaw is set to 0."""
    return matrix_to_euler(R, "xyz", intrinsic=False, degrees=degrees, singular_tol=singular_tol)


def rpy_to_quat(rpy: ArrayLike, *, convention: Convention, degrees: bool = False) -> NDArray[np.float64]:
    """Canonical quaternion of Rz(yaw) Ry(pitch) Rx(roll)."""
    return euler_to_quat(rpy, "xyz", intrinsic=False, convention=convention, degrees=degrees)


def quat_to_rpy(
    q: ArrayLike, *, convention: Convention, degrees: bool = False, singular_tol: float = GIMBAL_TOL
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """(roll, pitch, yaw), singular from a unit quaternion."""
    return quat_to_euler(q, "xyz", intrinsic=False, convention=convention, degrees=degrees, singular_tol=singular_tol)
