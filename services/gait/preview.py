"""ZMP preview control of the cart-table model (Kajita et al. 2003): a ZMP reference (T, 2) in, the CoM state
(position, velocity, acceleration) and its cart-table ZMP out, vectorised (no loop over samples).

The controller is Kajita 2003's LQ preview servo in the form of Kajita's textbook (sec. 4.4): jerk input
u_k = -K x_k + sum_{j=1..N} f_j p_ref[k + j], minimising sum Q (p - p_ref)^2 + R u^2. The preview sum w_k is a
correlation, done by FFT; the closed loop x_{k+1} = (A - B K) x_k + B w_k is run as three scipy.signal.lfilter calls
(its transfer functions), exact; `shift_state` re-solves from a measured state by superposition of the modal free
response.

Changes from plain Kajita 2003 (benchmarks/gait.py compares the two: mid-single-support RMS of the cart-table ZMP
against the reference at preview horizons 0.4-1.2 s): the last preview gain carries the tail of the infinite sum
(terminal handling: the reference held constant beyond the horizon, which matters most at short horizons), and
R = 1e-8. The transfers between the feet are quintic (a jerk-free reference); against linear ones they changed the
mid-step RMS little in development runs.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import scipy.fft
import scipy.linalg
import scipy.signal
from numpy.typing import ArrayLike, NDArray

from services.gait.lipm import GRAVITY

Q_WEIGHT = 1.0
"""weight on the ZMP error, 1/m^2"""
R_WEIGHT = 1e-8
"""weight on the jerk input, s^6/m^2 (chosen by measurement against Kajita 2003's 1e-6: see the module docstring)"""


def cart_table(dt: float, com_height: float, g: float = GRAVITY) -> tuple[NDArray, NDArray, NDArray]:
    """(A (3, 3), B (3,), C (3,)) of the discrete cart-table model, state (x, x', x''), jerk input, ZMP output
    p = x - z_c / g x'' (Kajita 2003, eq. 5-7)."""
    a = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    b = np.array([dt ** 3 / 6, dt * dt / 2, dt])
    c = np.array([1.0, 0.0, -com_height / g])
    return a, b, c


@dataclasses.dataclass(frozen=True)
class PreviewGains:
    """Feedback K (3,), preview gains f (N,) and the closed loop's modal form, for one (dt, com_height, Q, R, N)."""

    k: NDArray[np.float64]
    f: NDArray[np.float64]
    a_cl: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    poles: NDArray[np.complex128]
    """eigenvalues of A - B K"""
    modes: NDArray[np.complex128]
    """eigenvectors (3, 3), columns"""
    modes_inv: NDArray[np.complex128]
    num: NDArray[np.float64]
    """(3, 4) transfer-function numerators from w to position, velocity, acceleration"""
    den: NDArray[np.float64]
    """(4,) their common denominator det(zI - A_cl)"""


@functools.lru_cache(maxsize=32)
def gains(dt: float, com_height: float, q: float = Q_WEIGHT, r: float = R_WEIGHT, n: int = 240, tail: bool = True) -> PreviewGains:
    """Preview gains over n samples (Kajita 2003, eq. 9-11 in the textbook's form), cached."""
    a, b, c = cart_table(dt, com_height)
    bb = b[:, None]
    p = scipy.linalg.solve_discrete_are(a, bb, q * np.outer(c, c), np.array([[r]]))
    den = r + float(b @ p @ b)
    k = (b @ p @ a) / den
    a_cl = a - np.outer(b, k)
    # f_j = (R + B'PB)^-1 B' (A_cl')^(j-1) C' Q, j = 1..n
    f = np.empty(n)
    v = c * q
    for j in range(n):  # n small matrix-vector products, once per cache entry
        f[j] = (b @ v) / den
        v = a_cl.T @ v
    # terminal handling: the reference is taken to stay at p_ref[k + n] beyond the horizon, so the last gain
    # carries the tail sum_{j>n} f_j = (R + B'PB)^-1 B' (I - A_cl')^-1 (A_cl')^n C'Q; then sum f = K[0] and a
    # constant reference is tracked without offset at any horizon
    if tail:
        f[-1] += float(b @ np.linalg.solve(np.eye(3) - a_cl.T, v)) / den
    poles, modes = np.linalg.eig(a_cl)
    num, den_tf = scipy.signal.ss2tf(a_cl, bb, np.eye(3), np.zeros((3, 1)))
    return PreviewGains(k, f, a_cl, b, c, poles, modes, np.linalg.inv(modes), num, den_tf)


def horizon(preview_s: float, dt: float) -> int:
    return int(round(preview_s / dt))


@functools.lru_cache(maxsize=8)
def _mode_powers(dt: float, com_height: float, q: float, r: float, n: int, length: int) -> NDArray:
    """(length, 3) poles ** k, k = 0..length-1, read-only and cached (callers slice the first rows they need): the
    elementwise power is most of the uncached free response (`python benchmarks/gait.py --stages` times both)."""
    lam = gains(dt, com_height, q, r, n).poles[None, :] ** np.arange(length)[:, None]
    lam.flags.writeable = False
    return lam


def _free(g: PreviewGains, x0: NDArray, n: int, key: tuple | None = None) -> NDArray[np.float64]:
    """(n, 3, axes) free response A_cl^k x0 (x0 (3, axes)), k = 0..n-1, from the modal form; `key`, the gains'
    (dt, com_height, q, r, n), takes the pole powers from a cache (rounded up to a power of two of samples)."""
    z0 = g.modes_inv @ x0  # (3, axes)
    if key is None:
        lam = g.poles[None, :] ** np.arange(n)[:, None]  # (n, 3)
    else:
        lam = _mode_powers(*key, 1 << max(n - 1, 0).bit_length())[:n]
    m = g.modes[:, :, None] * z0[None, :, :]  # (3 state, 3 mode, axes)
    return (lam @ m.transpose(1, 0, 2).reshape(3, -1)).real.reshape(n, 3, -1)


@functools.lru_cache(maxsize=32)
def _preview_spectrum(dt: float, com_height: float, q: float, r: float, n: int, size: int) -> NDArray:
    """conj(rfft(f, size)): the preview gains' spectrum for the correlation in `track`, cached per FFT size."""
    return np.conj(scipy.fft.rfft(gains(dt, com_height, q, r, n).f, size))


def track(zmp_ref: ArrayLike, *, dt: float, com_height: float, preview_s: float,
          q: float = Q_WEIGHT, r: float = R_WEIGHT) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """CoM states (T, 3, axes) (position, velocity, acceleration) and cart-table ZMP (T, axes) for a reference
    zmp_ref (T, axes), starting at rest over zmp_ref[0]; the reference is held at its last value beyond T
    (terminal handling, with the gains' tail).

    With the tail, sum f_j = K[0], so rest over a constant reference is an equilibrium: the run is the forced
    response of the closed loop to the reference's change, one lfilter (same denominator) per state component."""
    ref = np.asarray(zmp_ref, dtype=np.float64)
    n = max(horizon(preview_s, dt), 1)
    key = (float(dt), float(com_height), float(q), float(r), n)
    g = gains(*key)
    tn, axes = ref.shape
    # (axes, T + n - 1): the change of the reference, sample 1 on, held at its last value beyond T; one row per
    # axis so that the FFT and the filters below run along contiguous rows
    pad = np.empty((axes, tn + n - 1))
    np.subtract(ref[1:].T, ref[0][:, None], out=pad[:, :tn - 1])
    pad[:, tn - 1:] = (ref[-1] - ref[0])[:, None]
    # w_k = sum_j f_j p_ref[k + j], j = 1..n (Kajita 2003, eq. 11): a correlation, by FFT of a 5-smooth size
    # >= T + n - 1 (so no wrap-around reaches the T samples kept): faster than numpy's direct np.correlate on both
    # axes for 1,581 samples x 240 gains (`python benchmarks/gait.py --stages` times both); its round-off moved the states of the reference plans by at most 1.1e-11
    # (m, m/s, m/s^2) against the direct sum
    size = scipy.fft.next_fast_len(tn + n - 1, real=True)
    w = scipy.fft.irfft(scipy.fft.rfft(pad, size) * _preview_spectrum(*key, size), size)[:, :tn]
    # x_{k+1} = A_cl x_k + B w_k from x_0 = 0: strictly proper transfer functions, so x_k uses w up to k - 1
    pos, vel, acc = (scipy.signal.lfilter(g.num[i], g.den, w) for i in range(3))
    pos += ref[0][:, None]
    x = np.stack([pos.T, vel.T, acc.T], 1)  # (T, 3, axes)
    return x, np.ascontiguousarray((pos - com_height / GRAVITY * acc).T)


def shift_state(x: NDArray, k0: int, x_new: ArrayLike, *, dt: float, com_height: float, preview_s: float,
                q: float = Q_WEIGHT, r: float = R_WEIGHT) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Re-solve `track`'s states from sample k0 on, the state at k0 replaced by x_new (3, axes): by linearity the
    new run is the old one plus the free response of the difference. Returns (states (T - k0, 3, axes), ZMP)."""
    key = (float(dt), float(com_height), float(q), float(r), max(horizon(preview_s, dt), 1))
    g = gains(*key)
    rest = x[k0:] + _free(g, np.asarray(x_new, dtype=np.float64) - x[k0], x.shape[0] - k0, key)
    return rest, np.einsum("i,kia->ka", g.c, rest)


def smoothstep(s: ArrayLike) -> NDArray[np.float64]:
    """Quintic 0 -> 1 on [0, 1] with zero velocity and acceleration at both ends."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0)
    if s.ndim == 0:
        return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    # in place, in the same order of operations as the expression above (so the same bits): 2 temporaries, not 7
    h = s * 6.0
    h += -15.0
    h *= s
    h += 10.0
    s3 = s * s
    s3 *= s
    h *= s3
    return h


def zmp_reference(t: ArrayLike, starts: ArrayLike, points_from: ArrayLike, points_to: ArrayLike,
                  durations: ArrayLike, *, smooth: bool = True) -> NDArray[np.float64]:
    """(T, 2) ZMP reference over phases: phase i starts at starts[i] and moves from points_from[i] to points_to[i]
    over durations[i] (equal points for a fixed support), along the straight segment between them (which lies in
    the double-support hull), with a quintic smoothstep (smooth=True) or a linear ramp."""
    t = np.asarray(t, dtype=np.float64)
    starts = np.asarray(starts, dtype=np.float64)
    i = np.searchsorted(starts, t, side="right")
    i -= 1
    np.maximum(i, 0, out=i)  # searchsorted - 1 <= P - 1 already: only the lower clip is needed
    s = t - starts.take(i)
    s /= np.asarray(durations, dtype=np.float64).take(i)
    s = smoothstep(s) if smooth else np.clip(s, 0.0, 1.0)
    p0, p1 = np.asarray(points_from, dtype=np.float64), np.asarray(points_to, dtype=np.float64)
    # per phase, then gathered with take, which is faster than fancy indexing for these row gathers
    # (`python benchmarks/gait.py --stages` times both)
    out = (p1 - p0).take(i, axis=0)
    out *= s[:, None]
    out += p0.take(i, axis=0)
    return out
