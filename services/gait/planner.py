"""Walk planning: WalkParams in, a GaitPlan out (footsteps, CoM, cart-table ZMP and its reference, swing ankles,
pelvis, the 21 joint angles of the posture, their torques and the servo targets, sampled every dt); `replan`
re-solves the CoM from a measured state.

method="preview": Kajita 2003 ZMP preview control with double support (services.gait.preview);
method="lipm": the seed's piecewise analytic 3D LIPM (Yu 2018, eq. 7-11) with instantaneous support exchange and
Kajita's target-reaching foot modification (services.gait.lipm), ending in a preview-controlled stand.
The joints sent to the servos are the posture plus the feed-forward of its inverse dynamics (services.gait.ik).
Units: metres, seconds, radians, newton metres.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from common import biped
from services.gait import ik, lipm, preview, swing as swing_mod

MAX_STEPS = 1000
MAX_SAMPLES = 200_000
"""longest plan, samples (twice MAX_STEPS steps of 0.5 s at 5 ms): a request must not ask for minutes of planning"""
MAX_TURN = 0.5
"""radians per step"""
_LEG_MARGIN = 0.95
"""share of LEG_REACH a plan may stretch the leg to (keeps the knee off its singularity)"""
LEFT, RIGHT, BOTH = 0, 1, 2


@functools.lru_cache(maxsize=64)
def max_step_length(com_height: float, step_width: float) -> float:
    """Longest step (metres) the legs reach at this CoM height: with the CoM midway between the feet each ankle
    lies half a step from its hip, at the standing pose's hip height."""
    joints, pelvis = biped.standing_pose(com_height, step_width)
    h = pelvis[2] - biped.ANKLE_TO_SOLE
    lateral = step_width / 2 - biped.HIP_Y
    reach2 = (_LEG_MARGIN * biped.LEG_REACH) ** 2 - h * h - lateral ** 2
    return float(2 * np.sqrt(max(reach2, 0.0)))


def _finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: {value!r} is not a number") from None
    if not np.isfinite(v):
        raise ValueError(f"{name}: {value} is not finite")
    return v


@dataclasses.dataclass(frozen=True)
class WalkParams:
    """One walk's parameters, validated on construction."""

    steps: int = 12
    """single-support steps (the last one brings the feet side by side), count"""
    step_length: float | tuple[float, ...] = 0.05
    """forward advance of each landing past the stance foot, metres; a float: that for every step but the last
    (which closes, 0), a sequence: one per step"""
    step_width: float = 0.074
    """lateral distance between the sole centres, metres"""
    period: float = 0.5
    """one step (double + single support), seconds"""
    com_height: float = 0.21
    """constant CoM height above the ground, metres"""
    double_support: float = 0.2
    """share of the period on both feet, in [0, 0.9) (ignored by method "lipm": instantaneous exchange)"""
    swing_height: float = 0.03
    """swing sole apex above the ground at mid-swing, metres"""
    dt: float = 0.005
    """sample period, seconds (must divide the period)"""
    turn: float = 0.0
    """yaw change per step, radians (positive: turning left)"""
    method: str = "preview"
    """"preview" (Kajita 2003 preview control, double support) or "lipm" (analytic LIPM, Yu 2018)"""
    preview_s: float = 1.2
    """preview horizon, seconds"""
    footsteps: tuple[tuple[float, float, float], ...] | None = None
    """(steps + 2) sole centres (x, y, yaw) overriding the generated ones: rows 0, 1 the standing right and left
    feet, row k + 2 the k-th landing; metres, radians"""
    swing: str = "polynomial"
    """swing profile: "polynomial" (Yu 2018, eq. 13-20) or "bspline\""""
    with_joints: bool = True
    """solve the leg IK and the whole-body CoM correction"""

    def __post_init__(self) -> None:
        if isinstance(self.steps, bool) or not isinstance(self.steps, (int, np.integer)):
            raise ValueError(f"steps: {self.steps!r} is not an integer")
        if not 1 <= self.steps <= MAX_STEPS:
            raise ValueError(f"steps: {self.steps} is outside [1, {MAX_STEPS}]")
        period = _finite("period", self.period)
        if period <= 0 or period > 10:
            raise ValueError(f"period: {period} s must be in (0, 10]")
        dt = _finite("dt", self.dt)
        if dt <= 0 or dt > period / 4:
            raise ValueError(f"dt: {dt} s must be in (0, period / 4 = {period / 4:g}]")
        if abs(period / dt - round(period / dt)) > 1e-6:
            raise ValueError(f"dt: {dt} s does not divide the period {period} s")
        if (self.steps + 2) * round(period / dt) > MAX_SAMPLES:
            raise ValueError(f"dt: {self.steps} steps of {period} s every {dt} s exceed {MAX_SAMPLES} samples")
        ds = _finite("double_support", self.double_support)
        if not 0 <= ds < 0.9:
            raise ValueError(f"double_support: {ds} is outside [0, 0.9)")
        zc = _finite("com_height", self.com_height)
        if not 0.12 <= zc <= 0.25:
            raise ValueError(f"com_height: {zc} m is outside [0.12, 0.25] m, the legs' range")
        w = _finite("step_width", self.step_width)
        lo, hi = 2 * biped.FOOT_SIZE[1], 4 * biped.HIP_Y
        if not lo <= w <= hi:
            raise ValueError(f"step_width: {w} m is outside [{lo:.3f}, {hi:.3f}] m (soles apart, hips' reach)")
        h = _finite("swing_height", self.swing_height)
        if not 0 <= h <= 0.1:
            raise ValueError(f"swing_height: {h} m is outside [0, 0.1] m")
        turn = _finite("turn", self.turn)
        if abs(turn) > MAX_TURN:
            raise ValueError(f"turn: {turn} rad per step is beyond +-{MAX_TURN} rad")
        ps = _finite("preview_s", self.preview_s)
        if not dt <= ps <= 5.0:
            raise ValueError(f"preview_s: {ps} s is outside [dt, 5] s")
        if self.method not in ("preview", "lipm"):
            raise ValueError(f"method: {self.method!r} is not 'preview' or 'lipm'")
        if self.swing not in swing_mod.METHODS:
            raise ValueError(f"swing: {self.swing!r} is not one of {swing_mod.METHODS}")
        reach = max_step_length(zc, w)
        lengths = self.step_lengths
        if lengths.size != self.steps:
            raise ValueError(f"step_length: {lengths.size} values for {self.steps} steps")
        if not np.all(np.isfinite(lengths)):
            raise ValueError("step_length: holds NaN or inf")
        worst = float(np.max(np.abs(lengths)))
        if worst > reach:
            raise ValueError(f"step_length: {worst:.2f} m is beyond the leg's reach (at most {reach:.2f} m at "
                             f"com_height {zc:.2f} m)")
        if self.footsteps is not None:
            fs = np.asarray(self.footsteps, dtype=np.float64) if _numeric(self.footsteps) else None
            if fs is None or fs.shape != (self.steps + 2, 3):
                raise ValueError(f"footsteps: must be ({self.steps + 2}, 3) numbers (x, y, yaw), steps + 2 rows")
            if not np.all(np.isfinite(fs)):
                raise ValueError("footsteps: holds NaN or inf")
            d = np.linalg.norm(np.diff(fs[:, :2], axis=0), axis=1)
            if np.any(d > reach + w):
                raise ValueError(f"footsteps: consecutive feet {float(d.max()):.2f} m apart, beyond the leg's reach "
                                 f"(at most {reach + w:.2f} m)")

    @property
    def step_lengths(self) -> NDArray[np.float64]:
        """(steps,) advance of each landing, metres."""
        if isinstance(self.step_length, (Sequence, np.ndarray)):
            try:
                return np.asarray(self.step_length, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise ValueError(f"step_length: {self.step_length!r} is not a sequence of numbers") from None
        s = _finite("step_length", self.step_length)
        return np.array([s] * (self.steps - 1) + [0.0])

    @property
    def single_support(self) -> float:
        """seconds on one foot per step"""
        return self.period if self.method == "lipm" else self.period * (1 - self.double_support)

    @property
    def tc(self) -> float:
        """LIPM time constant sqrt(z_c / g), seconds"""
        return lipm.time_constant(self.com_height)


def _numeric(x: object) -> bool:
    try:
        np.asarray(x, dtype=np.float64)
        return True
    except (TypeError, ValueError):
        return False


@dataclasses.dataclass(frozen=True)
class GaitPlan:
    """A planned walk, sampled every params.dt; all arrays read-only; metres, seconds, radians."""

    t: NDArray[np.float64]
    """(T,) sample times"""
    com: NDArray[np.float64]
    """(T, 3) planned CoM"""
    com_vel: NDArray[np.float64]
    """(T, 3)"""
    zmp: NDArray[np.float64]
    """(T, 2) cart-table ZMP of the planned CoM (Yu 2018, eq. 12)"""
    zmp_ref: NDArray[np.float64]
    """(T, 2) ZMP reference"""
    footsteps: NDArray[np.float64]
    """(K, 3) sole centres (x, y, yaw): standing right, standing left, then each landing"""
    left_ankle: NDArray[np.float64]
    """(T, 3) left ankle joint position"""
    right_ankle: NDArray[np.float64]
    left_yaw: NDArray[np.float64]
    """(T,) left sole yaw"""
    right_yaw: NDArray[np.float64]
    pelvis: NDArray[np.float64]
    """(T, 3) pelvis (BODY frame) position (CoM-corrected when params.with_joints; else the standing offset)"""
    pelvis_yaw: NDArray[np.float64]
    """(T,)"""
    joints: NDArray[np.float64] | None
    """(T, 21) servo targets in common.biped.JOINT_NAMES order: `posture` plus the feed-forward torque / SERVO_KP
    that holds it under load (ik.servo_targets), faded in over the first period (the world starts holding the bare
    standing pose); None without params.with_joints"""
    support: NDArray[np.int8]
    """(T,) 0 left foot, 1 right foot, 2 both"""
    params: WalkParams
    com_acc: NDArray[np.float64] | None = None
    """(T, 3) planned CoM acceleration"""
    posture: NDArray[np.float64] | None = None
    """(T, 21) joint angles of the planned motion (leg IK and the whole-body CoM correction): FK of these puts the
    soles on their trajectories and the CoM on `com` (None without params.with_joints)"""
    torque: NDArray[np.float64] | None = None
    """(T, 21) joint torques the planned motion needs (ik.joint_torques), newton metres (None without
    params.with_joints)"""

    def __post_init__(self) -> None:
        for name in _PLAN_FIELDS:
            v = getattr(self, name)
            if isinstance(v, np.ndarray):
                v.flags.writeable = False


_PLAN_FIELDS = tuple(f.name for f in dataclasses.fields(GaitPlan))


# --- the timeline -----------------------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class _Timeline:
    starts: NDArray      # (P,) phase start times
    durations: NDArray   # (P,)
    zmp_from: NDArray    # (P, 2)
    zmp_to: NDArray      # (P, 2)
    support: NDArray     # (P,) int8
    swing_start: NDArray  # (steps,) lift-off times
    swing_time: float
    total: float


def _timeline(p: WalkParams, fs: NDArray) -> _Timeline:
    """Phases of a preview plan: stand (one period), shift onto the first stance (one period), then per step a
    double-support transfer (after the first) and a single support, the closing shift to the final midpoint (one
    period) and a final stand (one period) for the CoM to settle. The timing is `_phase_times`' (cached); only
    the ZMP end points come from the footsteps."""
    xy = fs[:, :2]
    n = p.steps
    pt = _phase_times(n, p.period, p.double_support, p.single_support)
    rows = pt.durations.size
    frm, to = np.empty((rows, 2)), np.empty((rows, 2))
    frm[0] = to[0] = frm[1] = xy[:2].mean(0)
    to[1] = xy[1]
    frm[-2] = xy[n]
    to[-2] = frm[-1] = to[-1] = xy[n:n + 2].mean(0)
    frm[pt.single] = to[pt.single] = xy[1:n + 1]
    if pt.transfer.size:
        frm[pt.transfer], to[pt.transfer] = xy[1:n], xy[2:n + 1]
    return _Timeline(pt.starts, pt.durations, frm, to, pt.support, pt.swing_start, pt.swing_time, pt.total)


@dataclasses.dataclass(frozen=True)
class _PhaseTimes:
    starts: NDArray       # (P,) phase start times
    durations: NDArray    # (P,)
    support: NDArray      # (P,) int8
    single: NDArray       # (steps,) row of each step's single support
    transfer: NDArray     # rows of the double-support transfers
    swing_start: NDArray  # (steps,) lift-off times
    swing_time: float
    total: float


@functools.lru_cache(maxsize=64)
def _phase_times(n: int, period: float, double_support: float, single_support: float) -> _PhaseTimes:
    """`_timeline`'s timing, which depends on the parameters only; arrays read-only."""
    t_ds, t_ss = period * double_support, single_support
    per = 2 if t_ds > 0 else 1  # rows per step: (transfer,) single support; step 1 has no transfer
    m = per * n - (per - 1)
    k = np.arange(1, n + 1)
    single = 2 + per * (k - 1)  # row of step k's single support
    rows = 4 + m
    dur = np.empty(rows)
    sup = np.full(rows, BOTH, dtype=np.int8)
    dur[:2] = dur[-2:] = period
    dur[single] = t_ss
    sup[single] = np.where(k % 2, LEFT, RIGHT)  # stance footsteps[k]: odd rows are left feet
    tr = single[1:] - 1 if per == 2 and n > 1 else np.zeros(0, dtype=single.dtype)
    dur[tr] = t_ds
    starts = np.zeros(rows)
    np.cumsum(dur[:-1], out=starts[1:])
    out = _PhaseTimes(starts, dur, sup, single, tr, starts[single], t_ss, float(dur.sum()))
    for f in dataclasses.fields(out):
        v = getattr(out, f.name)
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
    return out


@dataclasses.dataclass(frozen=True)
class _Sampling:
    t: NDArray        # (T,) sample times
    phase: NDArray    # (T,) phase of each sample (preview.zmp_reference's index)
    ramp: NDArray     # (T,) smoothstep of the phase fraction (preview.zmp_reference's s, smooth=True)
    support: NDArray  # (T,) int8


@functools.lru_cache(maxsize=64)
def _sampling(n: int, period: float, double_support: float, single_support: float, dt: float) -> _Sampling:
    """The preview plan's samples and, per sample, what depends on the timing only (cached, read-only): the
    phase index and the smoothstep of preview.zmp_reference (the same operations, so the same bits) and the
    support."""
    pt = _phase_times(n, period, double_support, single_support)
    t = np.arange(int(round(pt.total / dt)) + 1) * dt  # `_samples`
    i = np.searchsorted(pt.starts, t, side="right")
    i -= 1
    np.maximum(i, 0, out=i)
    s = t - pt.starts.take(i)
    s /= pt.durations.take(i)
    j = np.searchsorted(pt.starts, t + 1e-9, side="right")  # `_support`
    j -= 1
    out = _Sampling(t, i, preview.smoothstep(s), pt.support.take(np.maximum(j, 0, out=j)))
    for f in dataclasses.fields(out):
        getattr(out, f.name).flags.writeable = False
    return out


def _samples(p: WalkParams, total: float) -> NDArray[np.float64]:
    return np.arange(int(round(total / p.dt)) + 1) * p.dt


def _support(tl: _Timeline, t: NDArray) -> NDArray[np.int8]:
    i = np.searchsorted(tl.starts, t + 1e-9, side="right")
    i -= 1
    return tl.support.take(np.maximum(i, 0, out=i))


def _feet(p: WalkParams, fs: NDArray, t: NDArray, swing_start: NDArray, swing_time: float):
    """Sole trajectories (pos (T, 3), yaw (T,)) of the left and right foot: at rest on their footsteps, the k-th
    swing (footsteps[k] -> footsteps[k + 2]) from swing_start[k] over swing_time; t a run of `_samples`.

    The same operations as swing.swing_ankle on the same operands (so the same bits), with everything that does not
    depend on the footsteps (which swing each sample is in, its phase and the swing profile) taken from
    `_swing_phases`' cache (about half the time of the uncached form for the 12-support walk in development
    runs; `python benchmarks/gait.py --stages` times the stages)."""
    out = {}
    n = p.steps
    key = (n, p.swing, float(swing_time), swing_start.tobytes(), t.size, float(t[0]), float(t[-1]))
    for side, parity in (("left", 1), ("right", 0)):
        k, k_end, rest, h, z = _swing_phases(key, parity, t, swing_start)
        # per footstep, then gathered: the difference and the yaw wrap of (steps + 2) rows, not of T
        d = fs.take(k_end, axis=0)
        d -= fs
        dyaw = d[:, 2] + np.pi
        dyaw %= 2 * np.pi
        dyaw -= np.pi
        pos = np.empty((t.size, 3))
        for j in (0, 1):
            np.multiply(h, d[:, j].take(k), out=pos[:, j])
            pos[:, j] += fs[:, j].take(k)
        np.multiply(z, p.swing_height, out=pos[:, 2])
        yaw = h * dyaw.take(k)
        yaw += fs[:, 2].take(k)
        pos[rest] = (fs[parity, 0], fs[parity, 1], 0.0)
        yaw[rest] = fs[parity, 2]
        out[side] = (pos, yaw)
    return out


_PHASES: dict = {}
"""`_swing_phases`' cache, at most _PHASES_MAX entries (oldest dropped first)"""
_PHASES_MAX = 64


def _swing_phases(key: tuple, parity: int, t: NDArray, swing_start: NDArray):
    """(swinging footstep row k (T,), its landing row (steps + 2,) indexed by row, rest samples, horizontal and
    height profiles (T,)) of one foot, read-only, cached on `key` (steps, swing method, swing_time, swing_start's
    bytes, and t's size, first and last sample, which fix a run of `_samples`)."""
    hit = _PHASES.get((key, parity))
    if hit is not None:
        return hit
    n, method, swing_time = key[0], key[1], key[2]
    ks = np.arange(parity, n, 2)  # swing k moves footsteps[k]: right feet are even rows, so they swing on even k
    j = np.searchsorted(swing_start[ks], t, side="right") - 1
    rest = np.flatnonzero(j < 0)
    if ks.size:
        k = ks.take(np.maximum(j, 0))
        s = t - swing_start.take(k)
        s /= swing_time
        np.clip(s, 0.0, 1.0, out=s)
    else:
        k, s = np.zeros(t.size, dtype=np.intp), np.zeros_like(t)
    h, z = (swing_mod.polynomial_profile if method == "polynomial" else swing_mod.bspline_profile)(s)
    h, z = np.asarray(h, dtype=np.float64), np.asarray(z, dtype=np.float64)
    k_end = np.minimum(np.arange(n + 2) + 2, n + 1)  # row r's landing: footsteps[r + 2], the last row held
    hit = (k, k_end, rest, h, z)
    for a in hit:
        a.flags.writeable = False
    if len(_PHASES) >= _PHASES_MAX:
        _PHASES.pop(next(iter(_PHASES)))
    _PHASES[(key, parity)] = hit
    return hit


def _ankle(sole: NDArray, yaw: NDArray, cos_sin: tuple[NDArray, NDArray] | None = None) -> NDArray:
    """Ankle joint above a flat sole centre (FOOT_CENTER_X ahead of the ankle along the foot's yaw); `cos_sin`
    (cos(yaw), sin(yaw)) when already known."""
    a = sole.copy()
    if biped.FOOT_CENTER_X:  # a zero offset moves nothing (x - 0 * c is x): no trigonometry then
        c, s = cos_sin if cos_sin is not None else (np.cos(yaw), np.sin(yaw))
        a[:, 0] -= biped.FOOT_CENTER_X * c
        a[:, 1] -= biped.FOOT_CENTER_X * s
    a[:, 2] += biped.ANKLE_TO_SOLE
    return a


_STAND_OFFSET = ik._STAND_PELVIS - biped.center_of_mass(ik._STAND_JOINTS, ik._STAND_PELVIS)


def _assemble(p: WalkParams, t, com, vel, acc, zmp_ref, fs, support, feet, ankles=None) -> GaitPlan:
    """The GaitPlan from the CoM (T, 2 each), the reference and the sole trajectories; `ankles` (left, right)
    when the ankles are already known (replan)."""
    n = t.size
    com3, vel3, acc3 = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    com3[:, :2], com3[:, 2], vel3[:, :2], acc3[:, :2] = com, p.com_height, vel, acc
    zmp = lipm.cart_table_zmp(com, acc, p.com_height)  # Yu 2018, eq. 12
    (lpos, lyaw), (rpos, ryaw) = feet["left"], feet["right"]
    # each yaw's cosine and sine once (with `_ankle`'s skip, about half of _assemble's time in development runs);
    # feet that never turn (a straight walk) need none: sin 0 = 0, cos 0 = 1 and arctan2(0, 2) = 0 exactly, so the same bits
    straight = not (lyaw.any() or ryaw.any())
    if straight:
        lcs = rcs = (1.0, 0.0)
        pyaw = np.zeros(n)
    else:
        lcs, rcs = (np.cos(lyaw), np.sin(lyaw)), (np.cos(ryaw), np.sin(ryaw))
        pyaw = np.arctan2(lcs[1] + rcs[1], lcs[0] + rcs[0])  # the feet's mean heading
    posture = torque = None
    if p.with_joints:
        posture, pelvis = ik.com_correction(com3, pyaw, lpos, lyaw, rpos, ryaw)
        torque = ik.joint_torques(posture, pelvis, pyaw, _left_load(support, zmp, lpos, rpos), p.dt)
        joints = ik.servo_targets(posture, torque, preview.smoothstep(t / p.period))
    else:
        pelvis = com3.copy()
        if straight:  # c = 1, s = 0: c * a - s * b is a and s * a + c * b is b, exactly
            pelvis[:, 0] += _STAND_OFFSET[0]
            pelvis[:, 1] += _STAND_OFFSET[1]
        else:
            c, s = np.cos(pyaw), np.sin(pyaw)
            pelvis[:, 0] += c * _STAND_OFFSET[0] - s * _STAND_OFFSET[1]
            pelvis[:, 1] += s * _STAND_OFFSET[0] + c * _STAND_OFFSET[1]
        pelvis[:, 2] += _STAND_OFFSET[2]
        joints = None
    la, ra = ankles if ankles is not None else (_ankle(lpos, lyaw, lcs), _ankle(rpos, ryaw, rcs))
    return GaitPlan(t=t, com=com3, com_vel=vel3, zmp=zmp, zmp_ref=zmp_ref, footsteps=fs,
                    left_ankle=la, right_ankle=ra, left_yaw=lyaw, right_yaw=ryaw,
                    pelvis=pelvis, pelvis_yaw=pyaw, joints=joints, support=support, params=p, com_acc=acc3,
                    posture=posture, torque=torque)


def _left_load(support: NDArray, zmp: NDArray, left: NDArray, right: NDArray) -> NDArray[np.float64]:
    """(T,) share of the ground's load on the left sole: all of it on one stance foot; in double support where the
    planned ZMP lies along the segment from the right sole centre (0) to the left one (1)."""
    seg = left[:, :2] - right[:, :2]
    along = np.einsum("ij,ij->i", zmp - right[:, :2], seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12)
    return np.where(support == LEFT, 1.0, np.where(support == RIGHT, 0.0, np.clip(along, 0.0, 1.0)))


def _soles(ankle: NDArray, yaw: NDArray) -> NDArray:
    """Inverse of `_ankle`."""
    s = ankle.copy()
    if biped.FOOT_CENTER_X:  # as in `_ankle`: a zero offset moves nothing
        s[:, 0] += biped.FOOT_CENTER_X * np.cos(yaw)
        s[:, 1] += biped.FOOT_CENTER_X * np.sin(yaw)
    s[:, 2] -= biped.ANKLE_TO_SOLE
    return s


# --- preview ----------------------------------------------------------------------------------------------------

def _plan_preview(p: WalkParams, fs: NDArray) -> GaitPlan:
    tl = _timeline(p, fs)
    sm = _sampling(p.steps, p.period, p.double_support, p.single_support, p.dt)
    t = sm.t
    # preview.zmp_reference(t, tl.starts, tl.zmp_from, tl.zmp_to, tl.durations, smooth=True) with its per-sample
    # phase and smoothstep from the cache: the same operations on the same operands, so the same bits
    ref = (tl.zmp_to - tl.zmp_from).take(sm.phase, axis=0)
    ref *= sm.ramp[:, None]
    ref += tl.zmp_from.take(sm.phase, axis=0)
    # standing at rest over the feet's midpoint
    x, _ = preview.track(ref, dt=p.dt, com_height=p.com_height, preview_s=p.preview_s)
    feet = _feet(p, fs, t, tl.swing_start, tl.swing_time)
    return _assemble(p, t, x[:, 0], x[:, 1], x[:, 2], ref, fs, sm.support, feet)


# --- analytic LIPM ----------------------------------------------------------------------------------------------

def _heading_frame(yaw: float) -> NDArray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _lipm_targets(p: WalkParams, fs: NDArray) -> tuple[NDArray, NDArray]:
    """Target end state (position, velocity) (steps + 1, 2) of each step n = 1..steps (row n): the walk primitive
    ending midway between the stance footsteps[n] and the next footsteps[n + 1] (Yu 2018, eq. 8, 11)."""
    n = p.steps
    pos = np.zeros((n + 1, 2))
    vel = np.zeros((n + 1, 2))
    for k in range(1, n + 1):
        half = (fs[k + 1, :2] - fs[k, :2]) / 2
        r = _heading_frame(float(np.angle(np.exp(1j * fs[k, 2]) + np.exp(1j * fs[k + 1, 2]))))
        loc = r.T @ half
        _, v = lipm.walk_primitive(loc[0], loc[1], p.period, p.tc)
        pos[k] = fs[k, :2] + half
        vel[k] = r @ v
    return pos, vel


def _lipm_supports(p: WalkParams, fs_nominal: NDArray, x0: NDArray, v0: NDArray, first: int,
                   remaining: float, fs: NDArray, current: NDArray | None = None
                   ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Support points (ZMP) of phases first..steps and each phase's initial state, from the state (x0, v0) with
    `remaining` seconds left in phase `first` (whose support point is `current` when given); phase 0 is the
    both-feet stand, phase n the stance footsteps[n]. Each support point is Kajita's target-reaching placement
    (textbook eq. 4.59) for that step's walk-primitive end state: the landing foot is put there, except on a foot
    already on the ground (phase 1's stance), where it becomes a ZMP offset inside the sole. Returns
    (supports (P, 2), x_init (P, 2), v_init (P, 2), footsteps with the modified landings)."""
    tc, n = p.tc, p.steps
    tgt_x, tgt_v = _lipm_targets(p, fs_nominal)
    fs = fs.copy()
    sup, xs, vs = [], [], []
    x, v = x0.astype(np.float64), v0.astype(np.float64)
    for ph in range(first, n + 1):
        dur = remaining if ph == first else p.period
        if ph == first and current is not None:
            q = np.asarray(current, dtype=np.float64)
        elif ph == 0:
            # the stand: the ZMP that best starts step 1's primitive, whose start mirrors its end (Yu 2018, eq. 8):
            # position stance - (end - stance) along the heading, lateral velocity reversed
            r = _heading_frame(fs[1, 2])
            loc_x = r.T @ (tgt_x[1] - fs[1, :2])
            loc_v = r.T @ tgt_v[1]
            start_x = fs[1, :2] + r @ np.array([-loc_x[0], loc_x[1]])
            start_v = r @ np.array([loc_v[0], -loc_v[1]])
            q = lipm.modified_placement(x, v, start_x, start_v, dur, tc)
            mid = fs[:2, :2].mean(0)
            q = _clip_to(q, mid, fs[:2, 2].mean(), np.array([biped.FOOT_SIZE[0], p.step_width / 2 + biped.FOOT_SIZE[1]]))
        else:
            q = lipm.modified_placement(x, v, tgt_x[ph], tgt_v[ph], dur, tc)  # Kajita 2001 / textbook eq. 4.59
            if ph == 1:
                q = _clip_to(q, fs[1, :2], fs[1, 2], np.array(biped.FOOT_SIZE[:2]))
            else:
                fs[ph, :2] = q
        sup.append(q), xs.append(x), vs.append(v)
        x, v = lipm.lipm_state(x, v, dur, tc, q)  # Yu 2018, eq. 7
    return np.array(sup), np.array(xs), np.array(vs), fs


def _clip_to(q: NDArray, centre: NDArray, yaw: float, half: NDArray, margin: float = 0.01) -> NDArray:
    """q moved into the rectangle of half extents `half` - margin about centre, turned by yaw."""
    r = _heading_frame(float(yaw))
    return centre + r @ np.clip(r.T @ (q - centre), -(half - margin), half - margin)


def _plan_lipm(p: WalkParams, fs_nominal: NDArray, t0: float = 0.0, x0=None, v0=None,
               fs: NDArray | None = None, current: NDArray | None = None) -> GaitPlan:
    n, tc, T = p.steps, p.tc, p.period
    fs = fs_nominal.copy() if fs is None else fs
    settle = 2 * T
    total = (n + 1) * T + settle
    t = _samples(p, total)
    if x0 is None:
        x0, v0 = fs[:2, :2].mean(0), np.zeros(2)
    first = min(int(t0 // T), n + 1)
    if first <= n:
        sup, xs, vs, fs = _lipm_supports(p, fs_nominal, x0, v0, first, (first + 1) * T - t0, fs, current)
        starts = np.concatenate([[t0], (np.arange(first + 1, n + 1)) * T])
    else:
        sup, xs, vs, starts = np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
    t = t[int(round(t0 / p.dt)):]
    com = np.empty((t.size, 2))
    vel, acc, ref = np.empty_like(com), np.empty_like(com), np.empty_like(com)
    in_lipm = t < (n + 1) * T - 1e-9
    if starts.size:
        i = np.clip(np.searchsorted(starts, t[in_lipm] + 1e-9, side="right") - 1, 0, starts.size - 1)
        tau = (t[in_lipm] - starts[i])[:, None]
        cx, cv = lipm.lipm_state(xs[i], vs[i], tau, tc, sup[i])  # Yu 2018, eq. 7
        com[in_lipm], vel[in_lipm] = cx, cv
        acc[in_lipm] = (cx - sup[i]) / tc ** 2  # x'' = (x - p) / Tc^2
        ref[in_lipm] = sup[i]
        xe, ve = lipm.lipm_state(xs[-1], vs[-1], (n + 1) * T - starts[-1], tc, sup[-1])
        ae = (xe - sup[-1]) / tc ** 2
        te = (n + 1) * T
    else:
        xe, ve, ae, te = x0, v0, np.zeros(2), t0
    # the final stand: preview control (Kajita 2003) from the last step's end state, its ZMP reference moving from
    # the last support point to the final feet's midpoint over one period (the quintic to rest it replaces put the
    # planned ZMP of a 20-step walk at y = 0.107 m, outside the last left sole centred near y = 0.037 m, and every
    # perturbed run fell there; with preview control 8 of 8 walked)
    mid_end = fs[n:n + 2, :2].mean(0)
    rest = ~in_lipm
    if np.any(rest):
        z0 = sup[-1] if starts.size else xe
        ref[rest] = preview.zmp_reference(t[rest], np.array([te]), z0[None], mid_end[None], np.array([T]))
        x, _ = preview.track(ref[rest], dt=p.dt, com_height=p.com_height, preview_s=p.preview_s)
        x, _ = preview.shift_state(x, 0, np.stack([xe, ve, ae]), dt=p.dt, com_height=p.com_height,
                                   preview_s=p.preview_s)
        com[rest], vel[rest], acc[rest] = x[:, 0], x[:, 1], x[:, 2]
    tl_sup = np.array([BOTH] + [LEFT if k % 2 else RIGHT for k in range(1, n + 1)] + [BOTH], dtype=np.int8)
    ph = np.clip(np.floor((t + 1e-9) / T).astype(int), 0, n + 1)
    support = tl_sup[ph]
    feet = _feet(p, fs, t, np.arange(1, n + 1) * T, T)
    return _assemble(p, t, com, vel, acc, ref, fs, support, feet)


# --- public API -------------------------------------------------------------------------------------------------

def plan_walk(*, steps: int, step_length: float | Sequence[float], step_width: float, period: float,
              com_height: float, double_support: float, swing_height: float, dt: float, turn: float = 0.0,
              method: str = "lipm", preview_s: float = 1.2, footsteps=None, swing: str = "polynomial",
              with_joints: bool = True) -> GaitPlan:
    """Plan a walk from standing (the standing_pose) to standing, `steps` single-support steps long."""
    if isinstance(step_length, (Sequence, np.ndarray)) and not isinstance(step_length, str):
        step_length = tuple(float(s) if _numeric(s) else s for s in step_length)
    if footsteps is not None and _numeric(footsteps):
        footsteps = tuple(map(tuple, np.asarray(footsteps, dtype=np.float64).tolist()))
    p = WalkParams(steps=steps, step_length=step_length, step_width=step_width, period=period,
                   com_height=com_height, double_support=double_support, swing_height=swing_height, dt=dt, turn=turn,
                   method=method, preview_s=preview_s, footsteps=footsteps, swing=swing, with_joints=with_joints)
    return plan(p)


def plan(p: WalkParams) -> GaitPlan:
    """`plan_walk` from a WalkParams."""
    fs = (np.asarray(p.footsteps, dtype=np.float64) if p.footsteps is not None
          else lipm.footsteps(p.step_lengths, p.step_width, p.turn))
    return _plan_preview(p, fs) if p.method == "preview" else _plan_lipm(p, fs)


def replan(plan: GaitPlan, *, t: float, com, com_vel) -> GaitPlan:
    """The rest of `plan` from time t (seconds, a sample of it) with the CoM re-solved from the measured state
    com (2 or 3,), com_vel (2 or 3,) (metres, m/s): footsteps already landed are kept; method "preview" keeps all
    footsteps and adds the free response of the state difference (acceleration as planned); method "lipm" re-runs
    the analytic steps and re-places the landings still to come (Kajita's modification)."""
    p = plan.params
    t = _finite("t", t)
    if not plan.t[0] <= t <= plan.t[-1]:
        raise ValueError(f"t: {t} s is outside the plan's [{plan.t[0]:g}, {plan.t[-1]:g}] s")
    c = np.asarray(com, dtype=np.float64).reshape(-1)[:2]
    v = np.asarray(com_vel, dtype=np.float64).reshape(-1)[:2]
    if c.size != 2 or not np.all(np.isfinite(c)):
        raise ValueError(f"com: {com!r} must be 2 or 3 finite numbers")
    if v.size != 2 or not np.all(np.isfinite(v)):
        raise ValueError(f"com_vel: {com_vel!r} must be 2 or 3 finite numbers")
    k0 = int(round((t - plan.t[0]) / p.dt))
    if p.method == "lipm":
        nominal = (np.asarray(p.footsteps, dtype=np.float64) if p.footsteps is not None
                   else lipm.footsteps(p.step_lengths, p.step_width, p.turn))
        return _plan_lipm(p, nominal, float(plan.t[k0]), c, v, np.array(plan.footsteps), plan.zmp_ref[k0])
    s = slice(k0, None)
    x = np.stack([plan.com[s, :2], plan.com_vel[s, :2], plan.com_acc[s, :2]], 1)
    x_new = np.stack([c, v, plan.com_acc[k0, :2]])  # the acceleration is not measured: kept as planned
    rest, _ = preview.shift_state(x, 0, x_new, dt=p.dt, com_height=p.com_height, preview_s=p.preview_s)
    la, ra = plan.left_ankle[s], plan.right_ankle[s]
    feet = {"left": (_soles(la, plan.left_yaw[s]) if p.with_joints else la, plan.left_yaw[s]),
            "right": (_soles(ra, plan.right_yaw[s]) if p.with_joints else ra, plan.right_yaw[s])}
    return _assemble(p, plan.t[s], rest[:, 0], rest[:, 1], rest[:, 2], plan.zmp_ref[s], plan.footsteps,
                     plan.support[s], feet, ankles=(la, ra))


def check_limits(plan: GaitPlan) -> list[str]:
    """What a plan asks beyond the servos, one line each ([] if nothing): posture angles outside the joint ranges,
    posture speeds beyond SERVO_SPEED, and torques beyond SERVO_TORQUE (where the servo saturates and the
    feed-forward is clipped)."""
    if plan.joints is None:
        return ["joints: the plan has none (with_joints=False)"]
    out = []
    q = plan.posture if plan.posture is not None else plan.joints
    speed = np.abs(np.diff(q, axis=0)) / plan.params.dt
    tau = np.abs(plan.torque) if plan.torque is not None else None
    for i, name in enumerate(biped.JOINT_NAMES):
        lo, hi = biped.LINKS[i + 1].range
        below, above = q[:, i] < lo, q[:, i] > hi
        if np.any(below | above):
            k = int(np.flatnonzero(below | above)[0])
            out.append(f"{name}: {q[k, i]:.3f} rad at t = {plan.t[k]:.3f} s is outside [{lo:.2f}, {hi:.2f}] rad")
        if speed.shape[0] and speed[:, i].max() > biped.SERVO_SPEED:
            k = int(np.argmax(speed[:, i]))
            out.append(f"{name}: {speed[k, i]:.2f} rad/s at t = {plan.t[k]:.3f} s exceeds SERVO_SPEED "
                       f"{biped.SERVO_SPEED:.2f} rad/s")
        if tau is not None and tau[:, i].max() > biped.SERVO_TORQUE:
            k = int(np.argmax(tau[:, i]))
            share = float(np.mean(tau[:, i] > biped.SERVO_TORQUE))
            out.append(f"{name}: {tau[k, i]:.2f} Nm at t = {plan.t[k]:.3f} s exceeds SERVO_TORQUE "
                       f"{biped.SERVO_TORQUE:g} Nm ({share:.1%} of the samples; the feed-forward is clipped there)")
    return out
