"""Shared private kernels: raw input in, checked float64 arrays, symbolic elementary products and blocked loops out."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .conventions import SEQUENCES, TransformError


# Rows per block in the elementwise kernels. 1e6 x 3 x 3 float64 is 72 MB; working on
# ~8k rows at a time keeps every temporary in L2, which measured ~3x faster than
# whole-array numpy on the reference machine (memory-bandwidth bound otherwise).
_BLOCK = 8192
_TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------- helpers


def _as_f64(x: ArrayLike, name: str, tail: tuple[int, ...], *, finite: bool = True) -> NDArray[np.float64]:
    """float64 array with trailing shape ``tail``; a clear error otherwise."""
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged lists and the like
        raise TransformError(f"{name}: cannot be read as an array ({exc})") from None
    if a.dtype.kind not in "iuf":
        raise TransformError(f"{name} must be real numbers; got dtype {a.dtype}")
    a = a.astype(np.float64, copy=False)
    k = len(tail)
    if a.ndim < k or a.shape[a.ndim - k :] != tail:
        want = "(..., " + ", ".join(map(str, tail)) + ")" if tail else "any shape"
        raise TransformError(f"{name} must have shape {want}; got {a.shape}")
    if finite and not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0]
        raise TransformError(f"{name} contains NaN or infinity (at index {tuple(int(i) for i in bad)})")
    return a


def _index_str(flat: int, lead: tuple[int, ...]) -> str:
    if not lead:
        return ""
    return str(tuple(int(i) for i in np.unravel_index(flat, lead)))


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap angles to [-π, π] with scipy's formula, so both wrap the same way."""
    return np.remainder(a + math.pi, _TWO_PI) - math.pi


def _convention(convention: str) -> str:
    c = convention.lower() if isinstance(convention, str) else None
    if c not in ("hamilton", "jpl"):
        raise TransformError(
            f"unknown quaternion convention {convention!r}; use 'hamilton' (w, x, y, z) or 'jpl' (x, y, z, w)"
        )
    return c


def _to_ham(q: NDArray[np.float64], conv: str) -> NDArray[np.float64]:
    """Hamilton (w, x, y, z) of the same rotation (same matrix) as ``q`` in ``conv``."""
    if conv == "hamilton":
        return q
    # JPL (x, y, z, w) and Hamilton give the same matrix when the vector parts are
    # opposite: C(q) = (2w²-1)I - 2w[v×] + 2vvᵀ (Trawny & Roumeliotis 2005, "rotation
    # matrix" section) vs R(q) = (2w²-1)I + 2w[v×] + 2vvᵀ.
    out = np.empty(q.shape)
    out[..., 0] = q[..., 3]
    np.negative(q[..., :3], out=out[..., 1:])
    return out


def _from_ham(q: NDArray[np.float64], conv: str, *, canonical: bool = False) -> NDArray[np.float64]:
    """``q`` (Hamilton) in ``conv``. With ``canonical``, q is already canonical as a
    Hamilton quaternion; for JPL only rows with a zero scalar (the tie-break, applied to
    the JPL components themselves) can need re-signing."""
    if conv == "hamilton":
        return q
    out = np.empty(q.shape)
    out[..., 3] = q[..., 0]
    np.negative(q[..., 1:], out=out[..., :3])
    if canonical and (out[..., 3] == 0).any():
        out = _canonical_own(out, conv)
    return out


def _canonical_own(q: NDArray[np.float64], conv: str) -> NDArray[np.float64]:
    """Canonical sign in the convention's own components (scalar > 0, else first
    non-zero of x, y, z > 0)."""
    order = [0, 1, 2, 3] if conv == "hamilton" else [3, 0, 1, 2]
    rows = q.reshape(-1, 4)[:, order].T.copy()
    _canonicalise_rows(rows[0], rows[1], rows[2], rows[3])
    out = np.empty(rows.shape[::-1])
    out[:, order] = rows.T
    return out.reshape(q.shape)


def _parse_seq(seq: str) -> tuple[int, int, int]:
    if not isinstance(seq, str) or seq.lower() not in SEQUENCES:
        raise TransformError(
            f"unknown rotation sequence {seq!r}: expected three axis letters with no two "
            f"consecutive equal, one of {' '.join(SEQUENCES)} (upper case accepted; say "
            "intrinsic=True/False separately)"
        )
    return tuple("xyz".index(ch) for ch in seq.lower())  # type: ignore[return-value]


def _check_intrinsic(intrinsic: bool) -> None:
    if not isinstance(intrinsic, (bool, np.bool_)):
        raise TransformError(f"intrinsic must be True (Euler, moving axes) or False (fixed axes); got {intrinsic!r}")


# Symbolic-product helpers: entries are the Python ints 0 / 1 or numpy arrays, so the
# products of the sparse elementary matrices/quaternions skip the zeros at trace time.
_Sym = int | np.ndarray  # a structural 0 or 1, or an array of values


def _mul(a: _Sym, b: _Sym) -> _Sym:
    if isinstance(a, int) and a == 0 or isinstance(b, int) and b == 0:
        return 0
    if isinstance(a, int):
        return b
    if isinstance(b, int):
        return a
    return a * b


def _lin(terms: list[tuple[int, _Sym, _Sym]]) -> _Sym:
    """sum(sign * a * b) over (sign, a, b), skipping structural zeros."""
    acc = 0
    for sign, a, b in terms:
        p = _mul(a, b)
        if isinstance(p, int) and p == 0:
            continue
        if isinstance(acc, int) and acc == 0:
            acc = p if sign > 0 else (-p if isinstance(p, int) else np.negative(p))
        else:
            acc = acc + p if sign > 0 else acc - p
    return acc


def _mat_sym(A: list[list[_Sym]], B: list[list[_Sym]]) -> list[list[_Sym]]:
    return [[_lin([(1, A[i][k], B[k][j]) for k in range(3)]) for j in range(3)] for i in range(3)]


def _elem_mat(axis: int, c: _Sym, s: _Sym, ns: _Sym) -> list[list[_Sym]]:
    # Rekleitis, slide 8: single-axis rotation matrices.
    if axis == 0:
        return [[1, 0, 0], [0, c, ns], [0, s, c]]
    if axis == 1:
        return [[c, 0, s], [0, 1, 0], [ns, 0, c]]
    return [[c, ns, 0], [s, c, 0], [0, 0, 1]]


def _qmul_sym(p: list[_Sym], q: list[_Sym]) -> list[_Sym]:
    """Hamilton product (w, x, y, z) of symbolic quaternions (ij = k)."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return [
        _lin([(1, pw, qw), (-1, px, qx), (-1, py, qy), (-1, pz, qz)]),
        _lin([(1, pw, qx), (1, px, qw), (1, py, qz), (-1, pz, qy)]),
        _lin([(1, pw, qy), (-1, px, qz), (1, py, qw), (1, pz, qx)]),
        _lin([(1, pw, qz), (1, px, qy), (-1, py, qx), (1, pz, qw)]),
    ]


def _store(out_cols: NDArray[np.float64], entries: tuple[_Sym, ...] | list[_Sym]) -> None:
    for k, e in enumerate(entries):
        out_cols[:, k] = e


def _canonicalise_rows(
    w: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64], z: NDArray[np.float64]
) -> None:
    """In place: make (w, x, y, z) rows canonical (w > 0, or first non-zero of x, y, z > 0)."""
    key = w
    if not w.all():  # exact zeros are rare; only then pay for the tie-break
        key = w.copy()
        for comp in (x, y, z):
            zero = key == 0
            if not zero.any():
                break
            key[zero] = comp[zero]
    neg = key < 0
    if neg.any():
        for comp in (w, x, y, z):
            np.negative(comp, out=comp, where=neg)


def _affine_single(
    R: NDArray[np.float64], t: NDArray[np.float64] | None, p: NDArray[np.float64]
) -> NDArray[np.float64]:
    """R p (+ t) for one 3 x 3 R and points (..., 3), blockwise with scalar coefficients.

    Not ``p @ R.T``: that tiny-k GEMM goes to multithreaded OpenBLAS, which measured
    9-30 ms alone but up to 420 ms (median 99 ms) for 1e6 points when the 2 cores were
    shared with other processes; this kernel stayed at ~14 ms either way.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    t0, t1, t2 = (0.0, 0.0, 0.0) if t is None else t.tolist()
    flat = p.reshape(-1, 3)
    out = np.empty(flat.shape)
    for s in range(0, flat.shape[0], _BLOCK):
        x, y, z = flat[s : s + _BLOCK].T
        o = out[s : s + _BLOCK]
        o[:, 0] = r00 * x + r01 * y + r02 * z + t0
        o[:, 1] = r10 * x + r11 * y + r12 * z + t1
        o[:, 2] = r20 * x + r21 * y + r22 * z + t2
    return out.reshape(p.shape)
