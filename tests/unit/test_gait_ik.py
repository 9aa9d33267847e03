"""Leg IK round trips (FK of IK = target) and the whole-body CoM correction."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common import biped
from services.gait import ik
from services.simulator.walking.env import WalkingWorld
from services.simulator.walking.params import WalkingParams


@pytest.mark.parametrize("side", ["left", "right"])
def test_fk_of_ik_equals_target(side):
    rng = np.random.default_rng(7 if side == "left" else 8)
    n = 500
    idx = list(biped.LEGS[side])
    q = np.zeros((n, biped.N_JOINTS))
    # random reachable targets: FK of random joint angles inside the ranges, knee bent
    q[:, idx] = np.column_stack([rng.uniform(-0.9, 0.9, n), rng.uniform(-0.7, 0.7, n), rng.uniform(-1.5, 1.5, n),
                                 rng.uniform(0.05, 2.5, n), rng.uniform(-1.3, 1.3, n), rng.uniform(-0.7, 0.7, n)])
    pelvis = rng.normal(0.0, 0.05, (n, 3))
    rot = Rotation.from_rotvec(rng.normal(0.0, 0.3, (n, 3))).as_matrix()
    sole, sole_rot = biped.sole_pose(q, side, pelvis, rot)
    sol = biped.leg_ik(side, pelvis, rot, sole, sole_rot)
    q2 = np.zeros_like(q)
    q2[:, idx] = sol
    pos2, rot2 = biped.sole_pose(q2, side, pelvis, rot)
    assert np.abs(pos2 - sole).max() < 1e-9
    assert np.abs(rot2 - sole_rot).max() < 1e-9


def test_ik_rejects_unreachable_target():
    with pytest.raises(ValueError, match="sole_pos"):
        biped.leg_ik("left", [0, 0, 0.3], np.eye(3), [0, 0.037, 0], np.eye(3))
    with pytest.raises(ValueError, match="side"):
        biped.leg_ik("middle", [0, 0, 0.2], np.eye(3), [0, 0.037, 0], np.eye(3))


def test_standing_pose():
    joints, pelvis = biped.standing_pose(0.21, 0.074)
    np.testing.assert_allclose(biped.center_of_mass(joints, pelvis), [0, 0, 0.21], atol=1e-9)
    for side, y in (("left", 0.037), ("right", -0.037)):
        pos, rot = biped.sole_pose(joints, side, pelvis)
        np.testing.assert_allclose(pos, [0, y, 0], atol=1e-12)
        np.testing.assert_allclose(rot, np.eye(3), atol=1e-12)
    assert joints[biped.JOINT_NAMES.index("LARM_X")] > 0 > joints[biped.JOINT_NAMES.index("RARM_X")]
    assert joints[biped.JOINT_NAMES.index("WAIST")] == 0 and joints[biped.JOINT_NAMES.index("HEAD_Y")] == 0


def test_com_correction_puts_the_whole_body_com_on_the_plan():
    rng = np.random.default_rng(3)
    n = 200
    com = np.column_stack([rng.uniform(-0.02, 0.02, n), rng.uniform(-0.03, 0.03, n), np.full(n, 0.21)])
    yaw = rng.uniform(-0.3, 0.3, n)
    left = np.column_stack([rng.uniform(-0.03, 0.03, n), np.full(n, 0.037), rng.uniform(0, 0.02, n)])
    right = np.column_stack([rng.uniform(-0.03, 0.03, n), np.full(n, -0.037), np.zeros(n)])
    q, pelvis = ik.com_correction(com, yaw, left, yaw, right, yaw)
    fk = biped.center_of_mass(q, pelvis, ik.yaw_rotation(yaw))
    assert np.abs(fk - com).max() < 1e-6
    # the pelvis is not on the CoM: the legs are 1.16 of 2.78 kg
    assert np.abs(pelvis[:, 2] - com[:, 2]).min() > 0.01
    np.testing.assert_allclose(ik.fast_center_of_mass(q, pelvis, yaw), fk, atol=1e-14)


def test_feed_forward_holds_the_standing_pose_in_the_world():
    """The servos sag under the body's weight; the inverse-dynamics feed-forward cancels the sag."""
    q0, pelvis = biped.standing_pose()
    tau = ik.joint_torques(q0[None], pelvis[None], np.zeros(1), 0.5, 0.005)[0]
    knees = [biped.JOINT_NAMES.index(n) for n in ("LKNEE", "RKNEE")]
    np.testing.assert_allclose(tau[knees], tau[knees[0]])  # the load split evenly
    assert tau[knees[0]] < -0.5  # extending: the knees hold the crouch up
    legs = list(biped.LEGS["left"]) + list(biped.LEGS["right"])
    world = WalkingWorld(WalkingParams())
    sag = {}
    for name, target in (("bare", q0), ("feed-forward", ik.servo_targets(q0[None], tau[None])[0])):
        s = world.reset(0)
        for _ in range(100):  # 0.5 s
            s = world.step(s, target, donate=True)
        sag[name] = (np.abs(s.obs["joint_pos"][legs] - q0[legs]).max(), abs(s.obs["tilt"][1]))
    # measured when written: bare 0.044 rad, torso pitch 0.031 rad; feed-forward 0.0003 rad, 0.0001 rad
    assert sag["bare"][0] > 0.02 and sag["bare"][1] > 0.02
    assert sag["feed-forward"][0] < 0.002 and sag["feed-forward"][1] < 0.002


def test_unloaded_sole_carries_no_wrench():
    """With all the load on one sole the other leg holds only its own weight, and the split mirrors between the
    sides (the standing pose is symmetric)."""
    q0, pelvis = biped.standing_pose()
    q = np.tile(q0, (5, 1))
    pel = np.tile(pelvis, (5, 1))
    a = ik.joint_torques(q, pel, np.zeros(5), 1.0, 0.005)
    b = ik.joint_torques(q, pel, np.zeros(5), 0.0, 0.005)
    right = list(biped.LEGS["right"])
    left = list(biped.LEGS["left"])
    # a leg that carries nothing needs only its own weight held: far less than the loaded knee
    assert np.abs(a[:, right]).max() < 0.2 * np.abs(a[:, left]).max()
    mirror = np.array([-1, -1, 1, 1, 1, -1])  # hip z, x and ankle x turn the other way on the other side
    np.testing.assert_allclose(a[:, right], b[:, left] * mirror, atol=1e-9)
