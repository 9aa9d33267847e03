"""Scripted demonstrator: kinematics of the demonstration, and full dressing episodes (cloth stability, success)."""

from __future__ import annotations

import concurrent.futures
import multiprocessing

import mujoco
import numpy as np
import pytest

from services.simulator.dressing import constants as c
from services.simulator.dressing import demonstrator, kinematics, task
from services.simulator.dressing.env import DressingWorld
from services.simulator.dressing.params import ESTIMATOR_POSTURES, LEARNER_SHOULDER_DEG, DressingParams
from services.simulator.rollout import run_rollout

LEARNER_POSTURES = [(30.0, s) for s in LEARNER_SHOULDER_DEG]
ALL_POSTURES = sorted(set(LEARNER_POSTURES) | set(ESTIMATOR_POSTURES))
STRETCH_BOUND = 2.5
"""largest edge length / rest length allowed during a demonstration (measured: <= 2.3, at the grasped vertices)"""
P99_STRETCH_BOUND = 1.5
"""bound on the 99th percentile of edge stretch over the cloth"""


def test_demonstration_is_deterministic_smooth_and_reachable() -> None:
    p = DressingParams()
    traj = demonstrator.demo_trajectory(p)
    assert traj.shape == (351, 14) and not traj.flags.writeable
    assert demonstrator.demo_trajectory(DressingParams()) is traj  # cached
    assert np.abs(np.diff(traj, axis=0)).max() < 0.1  # rad per 20 ms control step
    assert demonstrator.tracking_error(p) < 1e-3
    kin = demonstrator._kinematics()
    assert (traj >= kin.lo - 1e-9).all() and (traj <= kin.hi + 1e-9).all()
    np.testing.assert_array_equal(demonstrator.start_pose(p), traj[0])
    times, joints = demonstrator.via_points(p)
    assert len(times) == len(demonstrator.KEYFRAME_NAMES) - 1
    for t, q in zip(times, joints):
        np.testing.assert_array_equal(q, traj[int(round(t / p.control_dt_s))])
    # The first row puts the grippers on the back-hem grasp vertices.
    g = demonstrator.grasp_points(p.head_inclination_deg, p.shoulder_inclination_deg, p.cloth_spacing_m)
    at = kin.forward(traj[0])
    for side in c.SIDES:
        np.testing.assert_allclose(at[side], g[side], atol=1e-3)


def test_demonstration_recomputed_from_scratch_is_bit_identical() -> None:
    p = DressingParams(shoulder_inclination_deg=70.0)
    first = demonstrator.demo_trajectory(p).copy()
    demonstrator._trajectory_cached.cache_clear()
    demonstrator._kinematics.cache_clear()
    np.testing.assert_array_equal(demonstrator.demo_trajectory(p), first)


@pytest.mark.parametrize("head,shoulder", ALL_POSTURES)
def test_demonstration_keeps_the_robot_clear_of_the_mannequin(head: float, shoulder: float) -> None:
    p = DressingParams(head_inclination_deg=head, shoulder_inclination_deg=shoulder, cloth=False)
    w = DressingWorld(p)
    m = w.model
    d = mujoco.MjData(m)
    qadr = [m.joint(n).qposadr[0] for n in c.JOINT_NAMES]
    robot = [g for g in range(m.ngeom) if m.geom_contype[g] == c.BIT_ROBOT]
    body = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(c.MANNEQUIN).id]
    closest = np.inf
    for q in demonstrator.demo_trajectory(p)[::5]:
        d.qpos[qadr] = q
        mujoco.mj_kinematics(m, d)
        for g in robot:
            for h in body:
                closest = min(closest, mujoco.mj_geomDistance(m, d, g, h, 0.2, None))
    assert closest > 0.02


def _episode(p: DressingParams) -> dict:
    """Run the demonstration in `p`; stability statistics every 5 steps and the outcome, as plain data (picklable)."""
    w = DressingWorld(p)
    stats = {"stretch": 0.0, "p99": 0.0, "pen": 0.0, "finite": True, "slipped": ()}

    def watch(state) -> None:
        stats["slipped"] = state.info["slipped"]
        if state.step % 5:
            return
        d = state.data
        r = d.flexedge_length / w.model.flexedge_length0
        stats["stretch"] = max(stats["stretch"], float(r.max()))
        stats["p99"] = max(stats["p99"], float(np.percentile(r, 99)))
        stats["pen"] = max(stats["pen"], task.body_penetration(d.flexvert_xpos, w.scene.landmarks))
        stats["finite"] &= bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())

    out = run_rollout(w, p, 0, w.demonstration(p), on_step=watch)
    stats.update(steps=out.steps, sim_time_ns=out.sim_time_ns, success=out.success, metrics=dict(out.metrics),
                 via=np.asarray(out.reward_terms["via_points"]), topology=np.asarray(out.series["topology"]))
    return stats


def _check(stats: dict) -> None:
    assert stats["steps"] == 351 and stats["sim_time_ns"] == 7_020_000_000
    assert stats["finite"]
    assert stats["slipped"] == ()  # the grippers never lose the shirt
    assert stats["stretch"] < STRETCH_BOUND, stats
    assert stats["p99"] < P99_STRETCH_BOUND, stats
    assert stats["pen"] < 0.01, stats  # no vertex inside the body
    assert {k: stats["metrics"][f"success/{k}"] for k in ("collar", "left_sleeve", "right_sleeve", "dressed")} == {
        "collar": 1.0, "left_sleeve": 1.0, "right_sleeve": 1.0, "dressed": 1.0}
    assert stats["success"]
    # Via-point rewards were collected at the keyframes and are small (the demonstration is its own reference).
    via = stats["via"]
    assert np.count_nonzero(via) == len(demonstrator.KEYFRAME_NAMES) - 1 and via.min() > -0.05
    # The topology coordinates tell the story: the sleeves' writhe goes from about 0 to about 1.
    topo = stats["topology"]
    assert topo[0, 6] < 0.3 and topo[-1, 6] > 0.9
    assert topo[0, 0] + topo[0, 3] < 0.2


def _posture_episode(posture: tuple[float, float]) -> dict:
    head, shoulder = posture
    return _episode(DressingParams(head_inclination_deg=head, shoulder_inclination_deg=shoulder))


DEFAULT_POSTURES = [(30.0, 65.0), (45.0, 80.0)]
"""the default run's postures: both head inclinations and the ends of the shoulder's range, one round of two
processes (the other five of the seven cost three rounds more: they run with -m slow)"""
OTHER_POSTURES = [p for p in ALL_POSTURES if p not in DEFAULT_POSTURES]


def _episodes(postures: list[tuple[float, float]]) -> dict:
    """The demonstration of each posture on the 512-vertex shirt, two processes at a time (2 cores)."""
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that may hold threads
    with concurrent.futures.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        return dict(zip(postures, pool.map(_posture_episode, postures)))


@pytest.fixture(scope="module")
def every_posture() -> dict:
    return _episodes(DEFAULT_POSTURES)


@pytest.fixture(scope="module")
def other_postures() -> dict:
    return _episodes(OTHER_POSTURES)


def test_demonstration_dresses_the_coarse_shirt() -> None:
    """One full episode on the coarse shirt (305 vertices)."""
    _check(_episode(DressingParams(cloth_spacing_m=0.04)))


@pytest.mark.parametrize("head,shoulder", DEFAULT_POSTURES)
def test_demonstration_dresses_every_posture(every_posture, head: float, shoulder: float) -> None:
    """Learner postures (shoulder 65-80, head 30) and the estimator's (head 30 and 45), on the 512-vertex shirt."""
    _check(every_posture[(head, shoulder)])


@pytest.mark.slow
@pytest.mark.parametrize("head,shoulder", OTHER_POSTURES)
def test_demonstration_dresses_the_other_postures(other_postures, head: float, shoulder: float) -> None:
    _check(other_postures[(head, shoulder)])


@pytest.mark.slow
def test_demonstration_dresses_with_self_collision() -> None:
    _check(_episode(DressingParams(cloth_selfcollide=True)))


def test_kinematics_round_trip() -> None:
    kin = kinematics.Kinematics()
    q = kinematics.NOMINAL + 0.1
    target = kin.forward(q)
    q2, err = kin.solve(target, kinematics.NOMINAL, iterations=200)
    assert err < 1e-4
    for side, pos in kin.forward(q2).items():
        np.testing.assert_allclose(pos, target[side], atol=1e-4)
