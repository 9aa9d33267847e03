"""A gait plan and the walking world's recorded series in -> the walk's figures out (and their goals).

The figures judge a walk by more than not falling (servos strong enough to drag the feet "complete" a walk
while they slide): its speed against the plan's, where each sole landed against its footstep, the yaw it
drifted, the share of single support its measured centre of pressure spent inside the stance sole, and the
measured-against-planned ZMP RMS.

Times: a rollout's series row k is the state after control step k + 1, that is plan sample k + 1 (the
trajectory's row 0 is the plan's sample 0, the start pose).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from common import biped

SUPPORT_LEFT, SUPPORT_RIGHT, SUPPORT_BOTH = 0, 1, 2
COP_MARGIN_M = 0.005
"""how far inside the stance sole's edge the measured CoP must lie to count, metres: with the forces at the sole's
corners the CoP can never leave the sole, only reach its edge, where the foot starts to roll over it"""
SIDES = ("left", "right")


@dataclasses.dataclass(frozen=True)
class Goals:
    """What a walk must reach (the issue's physics goals)."""

    speed_error: float = 0.05
    """|measured / planned speed - 1| at most"""
    landing_error_m: float = 0.010
    """mean landing error at most, metres"""
    yaw_drift_deg: float = 1.0
    """|yaw drift| at most over the walk, degrees"""
    cop_in_support: float = 0.95
    """share of single-support time with the measured CoP inside the stance sole (COP_MARGIN_M from its edge), at
    least"""
    zmp_rms_m: float = 0.020
    """measured-against-planned ZMP RMS at most, metres"""


@dataclasses.dataclass(frozen=True)
class WalkFigures:
    fell: bool
    steps_planned: int
    steps_walked: int
    """landings the walk reached before it ended (all planned ones when it did not fall)"""
    speed: float
    """m/s, measured CoM speed along the planned direction over the walking phase"""
    speed_planned: float
    landing_error: float
    """metres, mean over the landings reached (NaN when none)"""
    yaw_drift_deg: float
    cop_in_support: float
    zmp_rms: float
    """metres, over the samples where the CoP is defined (NaN when none)"""

    @property
    def speed_error(self) -> float:
        return self.speed / self.speed_planned - 1.0 if self.speed_planned > 0 else math.nan

    def passes(self, goals: Goals = Goals()) -> dict[str, bool]:
        """Goal name -> met (NaN never meets a goal)."""
        return {
            "walked": not self.fell and self.steps_walked == self.steps_planned,
            "speed": abs(self.speed_error) <= goals.speed_error,
            "landing": self.landing_error <= goals.landing_error_m,
            "yaw": abs(self.yaw_drift_deg) <= goals.yaw_drift_deg,
            "cop": self.cop_in_support >= goals.cop_in_support,
            "zmp_rms": self.zmp_rms <= goals.zmp_rms_m,
        }


def _intervals(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the runs of True in a boolean array."""
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def landings(support: np.ndarray) -> list[tuple[str, int, int]]:
    """Every swing of a plan as (side, touch-down sample, end of the stance that follows it, exclusive)."""
    out = []
    for side, other in ((0, SUPPORT_RIGHT), (1, SUPPORT_LEFT)):
        # a foot swings while the other one alone supports
        down = support != other
        for start, end in _intervals(down):
            if start > 0:  # the first interval is the standing start, not a landing
                out.append((SIDES[side], int(start), int(end)))
    return sorted(out, key=lambda x: x[1])


def inside_sole(points: np.ndarray, soles: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(N,) bool: each point (N, 2) lies inside its sole's rectangle (N, 4: the sole centre's x, y, z, yaw) shrunk by
    `margin` metres; NaN points do not."""
    d = points - soles[:, :2]
    c, s = np.cos(soles[:, 3]), np.sin(soles[:, 3])
    fx = c * d[:, 0] + s * d[:, 1]
    fy = -s * d[:, 0] + c * d[:, 1]
    hx, hy = biped.FOOT_SIZE[0] - margin, biped.FOOT_SIZE[1] - margin
    with np.errstate(invalid="ignore"):
        return (np.abs(fx) <= hx) & (np.abs(fy) <= hy)


def _wrap(a: float) -> float:
    return float((a + math.pi) % (2 * math.pi) - math.pi)


def walk_figures(plan, series: Mapping[str, np.ndarray], *, fell: bool) -> WalkFigures:
    """The figures of one open-loop run of `plan` (its joints, one row a control step) in the walking world.

    `plan` is a ``services.gait.planner.GaitPlan`` sampled at the world's control period; `series` the
    rollout's recorded observations (com, cop, left_sole, right_sole, base_yaw), fewer rows than the plan
    when the walk ended early.
    """
    com = np.asarray(series["com"], dtype=np.float64)
    n = len(com)
    idx = np.arange(1, n + 1).clip(max=len(plan.t) - 1)  # series row k is plan sample k + 1
    support = np.asarray(plan.support)[idx]
    soles = {s: np.asarray(series[f"{s}_sole"], dtype=np.float64) for s in SIDES}
    planned_ankle = {"left": np.asarray(plan.left_ankle), "right": np.asarray(plan.right_ankle)}

    # landings: the measured sole against its planned place, halfway through the stance after touch-down
    all_landings = landings(np.asarray(plan.support))
    errors = []
    for side, down, end in all_landings:
        k = (down + end) // 2 - 1  # series row of plan sample (down + end) // 2
        if k >= n:
            break
        target = planned_ankle[side][k + 1, :2]  # the sole centre is under the ankle (FOOT_CENTER_X = 0)
        errors.append(float(np.linalg.norm(soles[side][k, :2] - target - _sole_offset(plan, side, k + 1))))
    walked = len(errors)

    # speed over the walking phase: first lift-off to last touch-down (clipped to what was run)
    single = np.flatnonzero(np.asarray(plan.support) != SUPPORT_BOTH)
    a = int(single[0]) if len(single) else 1
    b = min(int(single[-1]) + 1 if len(single) else len(plan.t) - 1, n)
    a = max(a, 1)
    speed = speed_planned = math.nan
    if b > a:
        dt = float(plan.t[b] - plan.t[a])
        planned_d = np.asarray(plan.com)[b, :2] - np.asarray(plan.com)[a, :2]
        norm = float(np.linalg.norm(planned_d))
        direction = planned_d / norm if norm > 0 else np.array([1.0, 0.0])
        speed_planned = norm / dt
        speed = float((com[b - 1, :2] - com[a - 1, :2]) @ direction) / dt

    yaw = np.asarray(series["base_yaw"], dtype=np.float64).reshape(-1)
    yaw_drift = math.degrees(_wrap(float(yaw[-1]) - float(np.asarray(plan.pelvis_yaw)[idx[-1]])))

    cop = np.asarray(series["cop"], dtype=np.float64)
    ss = support != SUPPORT_BOTH
    if ss.any():
        stance = np.where(support[:, None] == SUPPORT_LEFT, soles["left"], soles["right"])
        cop_share = float(inside_sole(cop[ss], stance[ss], COP_MARGIN_M).mean())
    else:
        cop_share = math.nan
    valid = np.isfinite(cop).all(axis=1)
    zmp = np.asarray(plan.zmp)[idx]
    zmp_rms = float(np.sqrt(np.mean(np.sum((cop[valid] - zmp[valid]) ** 2, axis=1)))) if valid.any() else math.nan
    return WalkFigures(fell=bool(fell), steps_planned=len(all_landings), steps_walked=walked, speed=speed,
                       speed_planned=speed_planned, landing_error=float(np.mean(errors)) if errors else math.nan,
                       yaw_drift_deg=yaw_drift, cop_in_support=cop_share, zmp_rms=zmp_rms)


def _sole_offset(plan, side: str, i: int) -> np.ndarray:
    """The sole centre's xy offset from the ankle at plan sample i (FOOT_CENTER_X ahead along the foot's yaw)."""
    yaw = float(np.asarray(plan.left_yaw if side == "left" else plan.right_yaw)[i])
    return biped.FOOT_CENTER_X * np.array([math.cos(yaw), math.sin(yaw)])


PERTURBATIONS = {
    "friction": (0.7, 1.3),
    "timestep_s": (0.0005, 0.001, 0.00125),
    "torso_mass_scale": (0.9, 1.1),
}
"""the ranges the physics check draws from: sole friction coefficient, physics timestep (seconds, each
dividing the 5 ms control period), and the torso's mass as a share of its nominal"""


def perturbed_params(run: int, *, seed: int = 0) -> dict[str, float]:
    """World params of perturbed run `run` (0, 1, ...): friction, timestep and torso mass drawn from PERTURBATIONS."""
    rng = np.random.default_rng([seed, run])
    lo, hi = PERTURBATIONS["friction"]
    mlo, mhi = PERTURBATIONS["torso_mass_scale"]
    steps = PERTURBATIONS["timestep_s"]
    return {"friction": float(rng.uniform(lo, hi)), "timestep_s": float(steps[run % len(steps)]),
            "torso_mass_scale": float(rng.uniform(mlo, mhi))}
