"""3D linear inverted pendulum closed forms: initial CoM state and support point in, CoM trajectory, orbital
energy, walk primitives, footsteps and the target-reaching foot placement out.

Yu, Zhang & Bo 2018 (after Kajita et al. 2001, "The 3D linear inverted pendulum mode"); the foot
modification follows Kajita's textbook ("Introduction to Humanoid Robotics", sec. 4.2). Units: metres,
seconds; every function broadcasts over leading array axes.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import ArrayLike, NDArray

GRAVITY = 9.81
"""metres per second squared"""


def time_constant(com_height: float, g: float = GRAVITY) -> float:
    """Tc = sqrt(z_c / g), seconds (Yu 2018, eq. 6-7)."""
    if not np.isfinite(com_height) or com_height <= 0:
        raise ValueError(f"com_height: {com_height} m must be a positive finite height")
    return float(np.sqrt(com_height / g))


def lipm_state(x0: ArrayLike, v0: ArrayLike, t: ArrayLike, tc: float,
               p: ArrayLike = 0.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(x(t), v(t)) of one LIPM axis from (x0, v0) about the support point p (Yu 2018, eq. 7):
    x(t) = p + (x0 - p) cosh(t/Tc) + Tc v0 sinh(t/Tc)."""
    x0, v0, t, p = (np.asarray(a, dtype=np.float64) for a in (x0, v0, t, p))
    c, s = np.cosh(t / tc), np.sinh(t / tc)
    d = x0 - p
    return p + d * c + tc * v0 * s, d / tc * s + v0 * c


def orbital_energy(x: ArrayLike, v: ArrayLike, tc: float, p: ArrayLike = 0.0) -> NDArray[np.float64]:
    """E = v^2 / 2 - (x - p)^2 / (2 Tc^2), m^2/s^2, conserved along a LIPM trajectory (Kajita 2001, eq. 12)."""
    x, v, p = (np.asarray(a, dtype=np.float64) for a in (x, v, p))
    return 0.5 * v * v - 0.5 * ((x - p) / tc) ** 2


def walk_primitive(half_step: ArrayLike, half_width: ArrayLike, t_sup: float,
                   tc: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """End state ((x_bar, y_bar), (vx_bar, vy_bar)) of the symmetric walk primitive about its support point
    (Yu 2018, eq. 8 and 11): it ends at (x_bar, y_bar) = half the way to the next foot and starts at
    (-x_bar, y_bar) with velocity (vx_bar, -vy_bar); vx_bar = x_bar (C + 1) / (Tc S), vy_bar = y_bar (C - 1) / (Tc S),
    C = cosh(T/Tc), S = sinh(T/Tc). Arrays (..., 2) each."""
    c, s = np.cosh(t_sup / tc), np.sinh(t_sup / tc)
    xb = np.asarray(half_step, dtype=np.float64)
    yb = np.asarray(half_width, dtype=np.float64)
    return (np.stack(np.broadcast_arrays(xb, yb), -1),
            np.stack(np.broadcast_arrays(xb * (c + 1) / (tc * s), yb * (c - 1) / (tc * s)), -1))


def footsteps(step_lengths: ArrayLike, step_width: float, turn: float = 0.0) -> NDArray[np.float64]:
    """(K, 3) sole centres (x, y, yaw) on the ground, K = steps + 2 (Yu 2018, eq. 9-10, with Kajita's rotation of
    each step by its heading for a turning walk).

    Rows 0 and 1 are the standing feet (right, left; the midpoint at the origin); row k + 2 is where the k-th
    swing lands, so even rows are right feet and odd rows left feet. A walking frame advances by step_lengths[k]
    along its heading and turns by `turn` per step (the last step keeps the heading, so the walk ends with the
    feet parallel); each foot lands at that frame's origin + R(heading) (0, +-step_width / 2).

    Cached on the arguments' values (a fresh copy is returned): a plan and each of its replans ask for the same
    footsteps, and the lookup and copy are faster than the small numpy calls (`python benchmarks/gait.py --stages`
    times both).
    """
    s = np.asarray(step_lengths, dtype=np.float64).reshape(-1)
    if np.ndim(step_width) or np.ndim(turn):
        return _footsteps(s, step_width, turn)
    return _cached_footsteps(s.tobytes(), float(step_width), float(turn)).copy()


@functools.lru_cache(maxsize=64)
def _cached_footsteps(lengths: bytes, step_width: float, turn: float) -> NDArray[np.float64]:
    return _footsteps(np.frombuffer(lengths, dtype=np.float64), step_width, turn)


def _footsteps(s: NDArray, step_width, turn) -> NDArray[np.float64]:
    n = s.size
    heading = np.zeros(n + 2)
    heading[2:] = turn * np.minimum(np.arange(1, n + 1), max(n - 1, 0)).astype(np.float64)
    # the frame's origin moves along the previous heading: cumulative sum of rotated step vectors
    prev = heading[1:-1]  # heading[1] is 0: the first step goes along the standing heading
    origin = np.zeros((n + 2, 2))
    origin[2:, 0] = s * np.cos(prev)
    origin[2:, 1] = s * np.sin(prev)
    np.cumsum(origin[2:], axis=0, out=origin[2:])
    side = np.where(np.arange(n + 2) % 2 == 0, -0.5, 0.5) * step_width  # right (even) at -w/2
    out = np.empty((n + 2, 3))
    out[:, 0] = origin[:, 0] - side * np.sin(heading)
    out[:, 1] = origin[:, 1] + side * np.cos(heading)
    out[:, 2] = heading
    return out


def modified_placement(x_i: ArrayLike, v_i: ArrayLike, x_d: ArrayLike, v_d: ArrayLike, t_sup: float, tc: float,
                       a: float = 10.0, b: float = 1.0) -> NDArray[np.float64]:
    """Support point p* that brings the step from its initial state (x_i, v_i) closest to the target end state
    (x_d, v_d), minimising a (x_d - x_f)^2 + b (v_d - v_f)^2 (Kajita's textbook, eq. 4.59; Kajita 2001):
    p* = -a (C - 1) / D (x_d - C x_i - Tc S v_i) - b S / (Tc D) (v_d - S / Tc x_i - C v_i),
    D = a (C - 1)^2 + b (S / Tc)^2."""
    x_i, v_i, x_d, v_d = (np.asarray(q, dtype=np.float64) for q in (x_i, v_i, x_d, v_d))
    c, s = np.cosh(t_sup / tc), np.sinh(t_sup / tc)
    d = a * (c - 1) ** 2 + b * (s / tc) ** 2
    return (-a * (c - 1) / d * (x_d - c * x_i - tc * s * v_i)
            - b * s / (tc * d) * (v_d - s / tc * x_i - c * v_i))


def cart_table_zmp(com: ArrayLike, com_acc: ArrayLike, com_height: float, g: float = GRAVITY) -> NDArray[np.float64]:
    """ZMP of the cart-table model, p = x - (z_c / g) x'' (Yu 2018, eq. 12; Kajita 2003, eq. 5)."""
    return np.asarray(com, dtype=np.float64) - com_height / g * np.asarray(com_acc, dtype=np.float64)
