"""The walk's figures against plans whose "measurements" are known: the plan itself, a slid foot, a slow walk,
a fall, a lost centre of pressure."""

import math

import numpy as np
import pytest

from services.gait import evaluate
from services.gait.planner import plan_walk

KW = dict(steps=6, step_length=0.05, step_width=0.074, period=0.5, com_height=0.21, double_support=0.2,
          swing_height=0.03, dt=0.005, method="preview")


@pytest.fixture(scope="module")
def plan():
    return plan_walk(**KW, with_joints=False)


def _perfect(plan):
    """What a walk that follows its plan exactly records (series row k = plan sample k + 1)."""
    def sole(side):
        ankle, yaw = (plan.left_ankle, plan.left_yaw) if side == "left" else (plan.right_ankle, plan.right_yaw)
        return np.c_[np.asarray(ankle)[1:, :2], np.zeros(len(plan.t) - 1), np.asarray(yaw)[1:]]
    return {"com": np.asarray(plan.com)[1:].copy(), "cop": np.asarray(plan.zmp)[1:].copy(),
            "left_sole": sole("left"), "right_sole": sole("right"), "base_yaw": np.asarray(plan.pelvis_yaw)[1:, None].copy()}


def test_a_walk_that_follows_its_plan_meets_every_goal(plan):
    f = evaluate.walk_figures(plan, _perfect(plan), fell=False)
    assert f.steps_planned == KW["steps"]  # every single-support swing (the last one closes the feet)
    assert f.steps_walked == f.steps_planned
    assert f.landing_error < 1e-9 and abs(f.speed_error) < 1e-9 and abs(f.yaw_drift_deg) < 1e-9
    assert f.zmp_rms < 1e-12 and f.cop_in_support == 1.0
    assert all(f.passes().values())
    assert f.speed_planned == pytest.approx(KW["steps"] * KW["step_length"] / (KW["steps"] * KW["period"]), rel=0.3)


def test_a_slid_foot_shows_as_landing_error_and_a_slow_walk_as_speed_error(plan):
    s = _perfect(plan)
    s["right_sole"][:, 0] -= 0.03  # the right foot lands 3 cm short every time
    f = evaluate.walk_figures(plan, s, fell=False)
    rights = sum(1 for side, _, _ in evaluate.landings(np.asarray(plan.support)) if side == "right")
    assert f.landing_error == pytest.approx(0.03 * rights / f.steps_planned, rel=1e-6)
    assert not f.passes()["landing"]
    s = _perfect(plan)
    s["com"][:, :2] = s["com"][0, :2] + 0.5 * (s["com"][:, :2] - s["com"][0, :2])  # half the planned progress
    f = evaluate.walk_figures(plan, s, fell=False)
    assert f.speed_error == pytest.approx(-0.5, abs=1e-9) and not f.passes()["speed"]


def test_a_fall_counts_the_steps_reached_and_a_lost_cop_counts_outside(plan):
    s = {k: v[: len(v) // 2] for k, v in _perfect(plan).items()}
    f = evaluate.walk_figures(plan, s, fell=True)
    assert 0 < f.steps_walked < f.steps_planned and not f.passes()["walked"]
    s = _perfect(plan)
    single = np.flatnonzero(np.asarray(plan.support)[1:] != evaluate.SUPPORT_BOTH)
    s["cop"][single[: len(single) // 4]] = np.nan
    f = evaluate.walk_figures(plan, s, fell=False)
    assert f.cop_in_support == pytest.approx(1 - len(single[: len(single) // 4]) / len(single))
    assert math.isfinite(f.zmp_rms)  # over the samples where the CoP is defined


def test_perturbations_are_drawn_from_their_ranges_and_reproducible():
    runs = [evaluate.perturbed_params(i) for i in range(8)]
    assert runs == [evaluate.perturbed_params(i) for i in range(8)]
    assert len({r["friction"] for r in runs}) == 8
    for r in runs:
        lo, hi = evaluate.PERTURBATIONS["friction"]
        assert lo <= r["friction"] <= hi and r["timestep_s"] in evaluate.PERTURBATIONS["timestep_s"]
        assert 0.005 / r["timestep_s"] == pytest.approx(round(0.005 / r["timestep_s"]))
