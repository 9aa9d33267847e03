"""Walking world: the MJCF against common.biped, standing, the measured ZMP, the stabiliser's sign, determinism,
params validation, rollouts, a planned walk and streams (real MuJoCo)."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from common import biped
from common.keys import Topic
from services.gait import evaluate
from services.gait.planner import plan_walk
from services.simulator import world as world_mod
from services.simulator.rollout import run_rollout
from services.simulator.walking import constants as c
from services.simulator.walking import model as walking_model
from services.simulator.walking import streams
from services.simulator.walking.env import METRICS, SERIES, WalkingWorld
from services.simulator.walking.params import WalkingParams

STAND = WalkingParams(episode_s=2.0)


@pytest.fixture(scope="module")
def world() -> WalkingWorld:
    return WalkingWorld(STAND)


@pytest.fixture(scope="module")
def standing(world: WalkingWorld):
    """(first state, every state) of 2 s holding the start pose."""
    s0 = world.reset(0)
    states, s = [], s0
    while not s.done:
        s = world.step(s, world.start_pose)
        states.append(s)
    return s0, states


def _bodies(m: mujoco.MjModel) -> list[int]:
    return [m.body(c.body(lk.name)).id for lk in biped.LINKS]


# ----------------------------------------------------------------------------- the model against common.biped


def test_tree_matches_the_link_table() -> None:
    m = walking_model.build()
    ids = _bodies(m)
    by_id = {b: lk.id for b, lk in zip(ids, biped.LINKS)}
    mujoco_parent = [by_id.get(int(m.body_parentid[b]), 0) for b in ids]
    assert tuple(mujoco_parent) == biped.parents()
    assert m.nu == biped.N_JOINTS and m.njnt == biped.N_JOINTS + 1
    assert [m.actuator(i).name for i in range(m.nu)] == [c.actuator(n) for n in biped.JOINT_NAMES]
    assert math.isclose(float(m.body_subtreemass[ids[0]]), 2.78, abs_tol=1e-12)
    assert math.isclose(float(m.body_subtreemass[ids[0]]), biped.TOTAL_MASS, abs_tol=1e-12)
    for b, lk in zip(ids, biped.LINKS):
        np.testing.assert_allclose(m.body_ipos[b], lk.com, atol=1e-15)
        np.testing.assert_allclose(m.body_inertia[b], lk.inertia, rtol=1e-12)
        assert m.body_mass[b] == lk.mass
        if lk.axis:
            j = m.joint(c.joint(lk.name))
            np.testing.assert_allclose(m.jnt_range[j.id], lk.range)
            assert int(np.argmax(m.jnt_axis[j.id])) == biped.AXES[lk.axis]
    sole = m.geom(c.sole_geom("left"))
    np.testing.assert_allclose(m.geom_size[sole.id], biped.FOOT_SIZE)


def test_kinematics_and_com_match_biped_for_random_poses() -> None:
    m = walking_model.build()
    d = mujoco.MjData(m)
    ids = _bodies(m)
    rng = np.random.default_rng(3)
    lo = np.array([biped.link(n).range[0] for n in biped.JOINT_NAMES])
    hi = np.array([biped.link(n).range[1] for n in biped.JOINT_NAMES])
    r = m.joint(c.ROOT_JOINT).qposadr[0]
    qadr = [m.joint(c.joint(n)).qposadr[0] for n in biped.JOINT_NAMES]
    for _ in range(20):
        q = rng.uniform(lo, hi)
        base = rng.normal(0, 0.3, 3)
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        d.qpos[r:r + 3], d.qpos[r + 3:r + 7], d.qpos[qadr] = base, quat, q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        pos, R = biped.forward_kinematics(q, base, rot.reshape(3, 3))
        np.testing.assert_allclose(d.xpos[ids], pos, atol=1e-12)
        np.testing.assert_allclose(d.xmat[ids].reshape(-1, 3, 3), R, atol=1e-12)
        np.testing.assert_allclose(d.subtree_com[ids[0]], biped.center_of_mass(q, base, rot.reshape(3, 3)), atol=1e-12)
        for side in c.SIDES:
            p, _ = biped.sole_pose(q, side, base, rot.reshape(3, 3))
            np.testing.assert_allclose(d.site_xpos[m.site(c.sole_site(side)).id], p, atol=1e-12)


# ----------------------------------------------------------------------------- standing and the ZMP


def test_reset_stands_on_flat_soles(world: WalkingWorld) -> None:
    s = world.reset(0)
    assert not s.done and s.step == 0 and s.info["task_success"]
    for side in ("left_sole", "right_sole"):
        assert abs(s.obs[side][2]) < 1e-3 and abs(s.obs[side][3]) < 1e-6
    assert s.obs["support"][0] == 2 and s.obs["cop_valid"][0] == 1.0
    assert math.isclose(float(s.obs["foot_forces"].sum()), biped.TOTAL_MASS * 9.81, rel_tol=0.02)
    np.testing.assert_allclose(s.obs["left_sole"][:2], (0.0, STAND.step_width / 2), atol=2e-3)
    assert abs(s.obs["com"][2] - STAND.com_height) < 0.01


def test_stands_still_for_two_seconds(standing) -> None:
    s0, states = standing
    end = states[-1]
    assert end.sim_time_ns == 2_000_000_000 and end.done and not end.info["fell"]
    assert np.linalg.norm(end.obs["com"] - s0.obs["com"]) < 0.003
    assert max(abs(s.obs["tilt"]).max() for s in states) < 0.1
    assert all(s.obs["support"][0] == 2 for s in states)


def test_corner_cop_agrees_with_contact_cop_standing_and_leaning() -> None:
    for yaw in (None, 0.0, 90.0, 180.0):
        p = WalkingParams(episode_s=1.0) if yaw is None else WalkingParams(
            push_force_n=4.0, push_yaw_deg=yaw, push_start_s=0.1, push_duration_s=1.0, episode_s=1.0)
        w = WalkingWorld(p)
        s = w.reset(0)
        while not s.done:
            s = w.step(s, w.start_pose, donate=True)
            assert np.abs(s.obs["cop"] - s.obs["contact_cop"]).max() < 1e-3
        if yaw is not None:  # the push leans the robot that way: its CoP moves with it
            direction = np.array([math.cos(math.radians(yaw)), math.sin(math.radians(yaw))])
            assert float(s.obs["cop"] @ direction) > 0.02


# ----------------------------------------------------------------------------- the stabiliser


def _after_push(tilt_gain: float, yaw_deg: float, force_n: float, axis: int) -> tuple[bool, float]:
    """(fell, largest change of tilt[axis] (0 roll, 1 pitch) after the push) of 2 s standing, pushed at 0.5 s
    for 0.1 s towards `yaw_deg`."""
    p = WalkingParams(ankle_tilt_gain=tilt_gain, ankle_gyro_gain=0.1 * tilt_gain, push_force_n=force_n,
                      push_yaw_deg=yaw_deg, push_start_s=0.5, episode_s=2.0)
    w = WalkingWorld(p)
    s = w.reset(0)
    before, worst = None, 0.0
    while not s.done:
        s = w.step(s, w.start_pose, donate=True)
        if s.step == 99:
            before = float(s.obs["tilt"][axis])
        if before is not None:
            worst = max(worst, abs(float(s.obs["tilt"][axis]) - before))
    return bool(s.info["fell"]), worst


def test_stabiliser_sign() -> None:
    # Positive gains (the defaults' sign) recover a push better than no feedback; the opposite sign falls.
    # Measured when written: pitch change 0.037 rad with feedback, 0.051 without, fell with -0.5 (push forward);
    # 0.040 / 0.058 pushed backward; roll change 0.095 / 0.104 / 0.110 pushed sideways.
    on, off, wrong = (_after_push(g, 0.0, 10.0, 1) for g in (0.5, 0.0, -0.5))
    assert not on[0] and not off[0] and wrong[0] and on[1] < off[1]
    on, off = (_after_push(g, 180.0, 10.0, 1) for g in (0.5, 0.0))
    assert not on[0] and not off[0] and on[1] < off[1]
    on, off, wrong = (_after_push(g, 90.0, 15.0, 0) for g in (0.5, 0.0, -0.5))
    assert not on[0] and not off[0] and on[1] < off[1] < wrong[1]


def test_stabiliser_acts_on_stance_ankles_only(world: WalkingWorld) -> None:
    s = world.reset(0)
    s = world.step(s, world.start_pose)
    ankles = [biped.JOINT_NAMES.index(n) for n in ("LFOOT_Y", "LFOOT_X", "RFOOT_Y", "RFOOT_X")]
    others = np.setdiff1d(np.arange(biped.N_JOINTS), ankles)
    np.testing.assert_array_equal(s.obs["ctrl"][others], world.start_pose[others])
    w0 = WalkingWorld(dataclasses.replace(STAND, ankle_tilt_gain=0.0, ankle_gyro_gain=0.0))
    s = w0.step(w0.reset(0), w0.start_pose)
    np.testing.assert_array_equal(s.obs["ctrl"], w0.start_pose)
    beyond = w0.start_pose.copy()
    beyond[biped.JOINT_NAMES.index("LKNEE")] = -1.0  # the knee's range is [0, 2.6]
    assert w0.step(s, beyond).obs["ctrl"][biped.JOINT_NAMES.index("LKNEE")] == 0.0


# ----------------------------------------------------------------------------- determinism, params


def test_rollouts_are_deterministic_and_the_seed_drives_the_noise() -> None:
    p = WalkingParams(init_noise_rad=0.01, push_force_n=5.0, push_start_s=0.1, episode_s=0.5)
    w = WalkingWorld(p)
    traj = np.tile(w.start_pose, (100, 1))
    a, b, other = (run_rollout(w, p, seed, traj) for seed in (1, 1, 2))
    for name in SERIES:
        np.testing.assert_array_equal(a.series[name], b.series[name])
    assert not np.array_equal(a.series["com"], other.series["com"])
    s = w.reset(1)
    assert not np.array_equal(s.obs["joint_pos"], w.reset(2).obs["joint_pos"])


def test_step_does_not_modify_its_state(world: WalkingWorld) -> None:
    s0 = world.reset(0)
    qpos = s0.data.qpos.copy()
    s1 = world.step(s0, world.start_pose)
    np.testing.assert_array_equal(s0.data.qpos, qpos)
    assert s1.data is not s0.data and s1.step == 1 and s1.sim_time_ns == 5_000_000
    with pytest.raises(ValueError, match="shape"):
        world.step(s0, np.zeros(3))
    with pytest.raises(ValueError, match="non-finite"):
        world.step(s0, np.full(biped.N_JOINTS, np.nan))


@pytest.mark.parametrize("field,value", [
    ("timestep_s", 0.0), ("control_dt_s", 0.0033), ("friction", 0.0), ("torso_mass_scale", 0.0),
    ("servo_kp", -1.0), ("servo_force_nm", 0.0), ("joint_damping", -1.0), ("ankle_tilt_gain", math.nan),
    ("com_height", 0.5), ("step_width", 0.3), ("episode_s", 0.0), ("fall_tilt_deg", 120.0),
    ("push_force_n", -1.0), ("init_noise_rad", 1.0), ("render", 1.0),
])
def test_params_validation_names_the_field(field: str, value) -> None:
    with pytest.raises(ValueError, match=field):
        WalkingParams(**{field: value})


def test_params_are_scalars_and_derived_values() -> None:
    p = WalkingParams()
    assert all(isinstance(getattr(p, f.name), (int, float, bool)) for f in dataclasses.fields(p))
    assert p.substeps == 5 and p.max_steps == 4000
    assert p.reward_weights.forward_velocity == p.reward_forward_velocity


def test_registered_and_spec() -> None:
    spec = world_mod.world_spec("walking")
    assert spec.control_dt_ns == 5_000_000 and spec.actions.size == 21 and spec.render_param == "render"
    assert spec.actions.names == biped.JOINT_NAMES
    assert spec.actions.low[biped.JOINT_NAMES.index("LKNEE")] == 0.0
    assert isinstance(world_mod.make_world("walking", episode_s=1.0), WalkingWorld)


def test_falls_end_the_episode() -> None:
    p = WalkingParams(push_force_n=40.0, push_start_s=0.1, episode_s=3.0)
    out = run_rollout(WalkingWorld(p), p, 0, np.tile(biped.standing_pose()[0], (600, 1)))
    assert out.metrics["fell"] == 1.0 and not out.success and out.steps < 600
    assert out.reward_terms["alive"][-1] == 0.0


# ----------------------------------------------------------------------------- rollout and streams


def test_rollout_series_and_metrics(world: WalkingWorld) -> None:
    traj = np.tile(world.start_pose, (50, 1))
    out = run_rollout(world, STAND, 0, traj)
    spec = world.spec(STAND)
    assert out.steps == 50 and out.success and set(out.metrics) == set(METRICS)
    for name in SERIES:
        assert out.series[name].shape == (50, *spec.observation(name).shape)
    assert out.series["foot_forces"].shape == (50, 8) and out.series["support"].shape == (50, 1)
    assert set(out.reward_terms) == {"alive", "upright", "forward_velocity"}
    assert out.metrics["fell"] == 0.0 and abs(out.metrics["distance_m"]) < 0.01


def test_planned_walk_lands_where_planned_with_the_servo_feed_forward() -> None:
    """A 4-step plan walked open loop: its servo targets (posture + feed-forward) meet the walk goals in the nominal
    world, its bare posture does not (the servos sag). Measured when written: feed-forward +0.8% speed, 0.8 mm
    landing error, CoP in the sole 100%, ZMP RMS 5.5 mm; bare posture +10.6%, 18.3 mm, 75%, 41.1 mm."""
    plan = plan_walk(steps=4, step_length=0.05, step_width=0.074, period=0.5, com_height=0.21, double_support=0.2,
                     swing_height=0.03, dt=0.005, method="preview")
    w = WalkingWorld(WalkingParams())
    figures = {}
    for name, traj in (("targets", plan.joints), ("posture", plan.posture)):
        out = run_rollout(w, None, 0, np.asarray(traj))
        figures[name] = evaluate.walk_figures(plan, out.series, fell=bool(out.metrics["fell"]))
    assert all(figures["targets"].passes().values()), figures["targets"]
    assert not figures["posture"].passes()["landing"] and not figures["posture"].passes()["cop"]


def test_stream_messages_cover_the_declared_topics() -> None:
    p = dataclasses.replace(STAND, render=True)
    w = WalkingWorld(p)
    frames = []
    out = run_rollout(w, p, 0, np.tile(w.start_pose, (20, 1)), on_frame=frames.append, frame_every_ns=50_000_000)
    assert out.frames == len(frames) == 3  # at 0, 50 and 100 ms
    msgs = list(w.stream_messages(frames[0]))
    topics = [t for t, _ in msgs]
    declared = {s.topic: s.schema for s in w.spec(p).streams}
    assert set(topics) == set(declared) == {Topic.JOINTS, Topic.FOOT_FORCES, Topic.ZMP, Topic.COM, Topic.TF, Topic.SCENE}
    for topic, msg in msgs:
        assert isinstance(msg, declared[topic])
    by_topic = dict(msgs)
    assert set(by_topic[Topic.FOOT_FORCES].values) == set(c.FOOT_FORCE_NAMES)
    assert by_topic[Topic.ZMP].valid and by_topic[Topic.ZMP].frame_id == "world"
    tf = by_topic[Topic.TF].transforms
    assert (tf[0].parent_frame_id, tf[0].child_frame_id) == ("world", c.BASE) and len(tf) == len(biped.LINKS)
    scene_frames = {e.frame_id for e in by_topic[Topic.SCENE].entities}
    assert {"world", c.body("LFOOT_X"), c.body("WAIST")} <= scene_frames
    later = dict(w.stream_messages(frames[1]))
    assert Topic.SCENE not in later  # the static scene is repeated only every 2 s
    assert later[Topic.COM].stamp_ns == frames[1].stamp_ns == 50_000_000
    airborne = dict(streams.messages(dataclasses.replace(frames[1], cop=np.full(2, np.nan))))
    assert not airborne[Topic.ZMP].valid
