"""plan_walk / replan / check_limits: ZMP feasibility at 1 ms, swing boundary conditions, validation errors."""

import dataclasses

import numpy as np
import pytest

from common import biped
from services.gait import ik, planner, preview, support, swing
from services.gait.planner import GaitPlan, WalkParams, check_limits, plan_walk, replan

BASE = dict(steps=6, step_length=0.05, step_width=0.074, period=0.5, com_height=0.21, double_support=0.2,
            swing_height=0.03, dt=0.005)
MARGIN = 0.005  # metres inside the support polygon


@pytest.fixture(scope="module")
def walk() -> GaitPlan:
    return plan_walk(**BASE, method="preview")


@pytest.mark.parametrize("turn", [0.0, 0.15])
def test_zmp_inside_the_support_polygon_at_1ms(turn):
    p = plan_walk(**{**BASE, "dt": 0.001}, turn=turn, method="preview", with_joints=False)
    assert support.inside_share(p.zmp_ref, p.t, p, MARGIN) == 1.0
    assert support.inside_share(p.zmp, p.t, p, MARGIN) == 1.0
    assert set(np.unique(p.support)) == {0, 1, 2}


def test_plan_shape_and_end_state(walk):
    n = walk.t.size
    assert walk.com.shape == walk.com_vel.shape == walk.left_ankle.shape == walk.pelvis.shape == (n, 3)
    assert walk.zmp.shape == walk.zmp_ref.shape == (n, 2) and walk.joints.shape == (n, biped.N_JOINTS)
    assert walk.footsteps.shape == (BASE["steps"] + 2, 3) and walk.support.dtype == np.int8
    assert walk.support[0] == walk.support[-1] == 2
    np.testing.assert_allclose(walk.com[-1, :2], walk.footsteps[-2:, :2].mean(0), atol=2e-3)
    assert np.linalg.norm(walk.com_vel[-1]) < 0.01
    with pytest.raises(ValueError):
        walk.com[0, 0] = 1.0  # read-only


def test_plan_starts_in_the_standing_pose(walk):
    joints, pelvis = biped.standing_pose(BASE["com_height"], BASE["step_width"])
    np.testing.assert_allclose(walk.posture[0], joints, atol=1e-5)
    np.testing.assert_allclose(walk.joints[0], joints, atol=1e-5)  # the world starts holding the bare pose
    np.testing.assert_allclose(walk.pelvis[0], pelvis, atol=1e-6)


def test_whole_body_com_equals_plan(walk):
    fk = biped.center_of_mass(walk.posture, walk.pelvis, ik.yaw_rotation(walk.pelvis_yaw))
    assert np.abs(fk - walk.com).max() < 1e-6
    for side, ankle in (("left", walk.left_ankle), ("right", walk.right_ankle)):
        pos, _ = biped.sole_pose(walk.posture, side, walk.pelvis, ik.yaw_rotation(walk.pelvis_yaw))
        np.testing.assert_allclose(pos + [0, 0, biped.ANKLE_TO_SOLE], ankle, atol=1e-9)


def test_servo_targets_add_the_feed_forward_faded_in(walk):
    tau = np.clip(walk.torque, -biped.SERVO_TORQUE, biped.SERVO_TORQUE)
    fade = preview.smoothstep(walk.t / walk.params.period)
    np.testing.assert_allclose(walk.joints, walk.posture + fade[:, None] * tau / biped.SERVO_KP, atol=1e-12)
    assert np.all(walk.joints[walk.t >= walk.params.period] == walk.posture[walk.t >= walk.params.period]
                  + tau[walk.t >= walk.params.period] / biped.SERVO_KP)
    # the stance knee holds the crouch up (extending torque < 0); the swing leg's hip pitch swings it both ways
    knee, hip = biped.JOINT_NAMES.index("LKNEE"), biped.JOINT_NAMES.index("LLEG_Y")
    assert np.all(walk.torque[walk.support == 0, knee] < -0.5)
    swinging = walk.torque[walk.support == 1, hip]
    assert swinging.min() < -2.0 and swinging.max() > 1.0
    assert plan_walk(**BASE, with_joints=False).torque is None


def test_cart_table_zmp_is_consistent(walk):
    acc = np.gradient(walk.com_vel[:, :2], walk.params.dt, axis=0)
    z = walk.com[:, :2] - 0.21 / 9.81 * acc
    assert np.abs(z - walk.zmp)[5:-5].max() < 2e-3


@pytest.mark.parametrize("method", ["polynomial", "bspline"])
def test_swing_boundary_conditions(method):
    s = np.array([0.0, 1e-4, 0.5, 1 - 1e-4, 1.0])
    start = np.tile([0.0, -0.037, 0.0], (5, 1))
    end = np.tile([0.1, -0.037, 0.2], (5, 1))
    pos, yaw = swing.swing_ankle(s, start, end, 0.03, method)
    np.testing.assert_allclose(pos[[0, 2, 4]], [[0, -0.037, 0], [0.05, -0.037, 0.03], [0.1, -0.037, 0]], atol=1e-12)
    h = 1e-4  # zero velocity and acceleration: the ends move by O(h^3)
    assert np.abs(pos[1] - pos[0]).max() < 1e-9 and np.abs(pos[3] - pos[4]).max() < 1e-9
    profile = swing.polynomial_profile if method == "polynomial" else swing.bspline_profile
    ss = np.linspace(0, 1, 2001)
    hz, z = profile(ss)
    assert z.max() == pytest.approx(1.0, abs=1e-6) and abs(ss[np.argmax(z)] - 0.5) < 1e-3
    for ends in (np.array([0.0, h, 2 * h]), np.array([1.0, 1 - h, 1 - 2 * h])):
        for f in profile(ends):  # velocity and acceleration by differences: O(h^2) and O(h) when they vanish
            vel, acc = (f[1] - f[0]) / h, (f[2] - 2 * f[1] + f[0]) / h ** 2
            assert abs(vel) < 1e-5 and abs(acc) < 0.1


def test_swing_foot_lifts_during_single_support(walk):
    single = walk.support != 2
    for side, ankle in ((0, walk.left_ankle), (1, walk.right_ankle)):
        swinging = single & (walk.support != side)
        assert np.all(ankle[~swinging, 2] == pytest.approx(biped.ANKLE_TO_SOLE))
        assert ankle[swinging, 2].max() == pytest.approx(biped.ANKLE_TO_SOLE + 0.03, abs=1e-4)


def test_lipm_method_and_footstep_override():
    p = plan_walk(**BASE, method="lipm", with_joints=False)
    assert p.support[0] == 2 and set(np.unique(p.support[p.t < 3.0])) == {0, 1, 2}
    # modified footsteps converge to the nominal ones
    nominal = plan_walk(**BASE, method="preview", with_joints=False).footsteps
    np.testing.assert_allclose(p.footsteps[-2:, :2], nominal[-2:, :2], atol=0.01)
    assert np.abs(p.footsteps[:, :2] - nominal[:, :2]).max() < 0.03
    fs = np.array(p.footsteps)
    fs[4, 1] -= 0.005
    q = plan_walk(**BASE, method="preview", footsteps=fs, with_joints=False)
    np.testing.assert_allclose(q.footsteps, fs)


def test_replan_continuity(walk):
    k = 400
    t = float(walk.t[k])
    same = replan(walk, t=t, com=walk.com[k], com_vel=walk.com_vel[k])
    np.testing.assert_allclose(same.com, walk.com[k:], atol=1e-9)
    kicked = replan(walk, t=t, com=walk.com[k] + [0.004, -0.003, 0], com_vel=walk.com_vel[k])
    assert kicked.t[0] == t and np.abs(kicked.com[0, :2] - walk.com[k, :2] - [0.004, -0.003]).max() < 1e-12
    np.testing.assert_allclose(kicked.footsteps, walk.footsteps)
    assert np.abs(kicked.com[-1] - walk.com[-1]).max() < 1e-3  # the disturbance dies out
    assert np.abs(np.diff(kicked.com[:, :2], axis=0)).max() < 0.01
    lip = plan_walk(**BASE, method="lipm", with_joints=False)
    k = 300
    r = replan(lip, t=float(lip.t[k]), com=lip.com[k], com_vel=lip.com_vel[k])
    np.testing.assert_allclose(r.com[:200], lip.com[k:k + 200], atol=1e-6)


def test_check_limits_reports_fast_joints_and_saturated_servos(walk):
    # the default walk's swing asks a little more torque than the 5 Nm servos give, and nothing else
    assert all("SERVO_TORQUE" in m for m in check_limits(walk))
    fast = dataclasses.replace(walk, posture=np.array(walk.posture) * np.where(np.arange(walk.t.size) % 2, 1.0, 1.3)[:, None])
    msgs = check_limits(fast)
    assert any("SERVO_SPEED" in m for m in msgs) and any("outside" in m for m in msgs)
    weak = dataclasses.replace(walk, torque=np.array(walk.torque) * 3.0)
    assert any(m.startswith("LKNEE") and "SERVO_TORQUE" in m for m in check_limits(weak))


@pytest.mark.parametrize("change, name", [
    ({"period": 0.0}, "period"), ({"period": -0.5}, "period"), ({"period": float("nan")}, "period"),
    ({"double_support": 0.9}, "double_support"), ({"double_support": -0.1}, "double_support"),
    ({"step_length": 0.30}, "step_length"), ({"step_length": float("inf")}, "step_length"),
    ({"step_length": [0.05, 0.05]}, "step_length"), ({"steps": 0}, "steps"), ({"steps": 10 ** 6}, "steps"),
    ({"steps": 2.5}, "steps"), ({"dt": 0.003}, "dt"), ({"dt": 0.0}, "dt"), ({"com_height": 0.5}, "com_height"),
    ({"step_width": 0.01}, "step_width"), ({"swing_height": -0.01}, "swing_height"), ({"turn": 2.0}, "turn"),
    ({"method": "mpc"}, "method"), ({"swing": "spline"}, "swing"), ({"preview_s": 0.0}, "preview_s"),
    ({"footsteps": np.zeros((3, 3))}, "footsteps"),
    ({"period": 10.0, "dt": 1e-5, "preview_s": 1.0}, "samples"),  # found by tests/fuzz.py: minutes of planning
])
def test_bad_input_raises_value_error_naming_it(change, name):
    with pytest.raises(ValueError, match=name):
        plan_walk(**{**BASE, **change}, with_joints=False)


def test_reach_message_is_specific():
    with pytest.raises(ValueError, match=r"step_length: 0.30 m is beyond the leg's reach \(at most 0\.\d\d m"):
        WalkParams(step_length=0.30)


def test_replan_rejects_bad_state(walk):
    with pytest.raises(ValueError, match="com_vel"):
        replan(walk, t=1.0, com=walk.com[0], com_vel=[np.nan, 0.0])
    with pytest.raises(ValueError, match="t:"):
        replan(walk, t=-1.0, com=walk.com[0], com_vel=walk.com_vel[0])


def test_signed_distance():
    square = support.sole_corners(0.0, 0.0, 0.0)
    d = support.signed_distance([[0, 0], [0.06, 0], [0.07, 0]], square)
    np.testing.assert_allclose(d, [0.035, 0.0, -0.01], atol=1e-12)
    assert planner.max_step_length(0.21, 0.074) > 0.05
