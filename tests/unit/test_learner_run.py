"""Policies in each space, the topology reward, run specs, and runs over a fake pool (kinematic via-point reward).

The fake pool stands in for the simulator workers (an expensive collaborator): it answers a demonstration with the
scripted demonstrator's trajectory and a rollout with the via-point reward of its trajectory's rows (the joint
targets, not the tracked joints: no physics). tests/integration/test_learner_service.py runs the real workers.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import Future

import numpy as np
import pytest

from common.client import PoolStats
from common.errors import ServiceError
from common.messages import sim_pb2
from services.learner.policy import SPACES, DmpPolicy, fit_space
from services.learner.run import TOPOLOGY_PARTS, Run, RunFailed, RunSpec, TopologyReward
from services.simulator.dressing import demonstrator
from services.simulator.dressing.params import DressingParams


def _demo(posture: float) -> np.ndarray:
    return np.asarray(demonstrator.demo_trajectory(DressingParams(cloth=False, shoulder_inclination_deg=posture)))


class KinematicPool:
    """submit() answers at once: demonstrations from the demonstrator, rollouts with a via-point reward of the rows."""

    wait_workers_s = 1.0

    def __init__(self, *, nan_after: int | None = None) -> None:
        self.sent: list[sim_pb2.RolloutRequest] = []
        self.nan_after = nan_after

    def wait_for_workers(self, n: int, timeout_s: float) -> bool:
        return True

    def stats(self) -> PoolStats:
        return PoolStats(workers={}, submitted=len(self.sent), completed=len(self.sent), failed=0, resent=0, late=0,
                         pending=0, inflight=0, per_s=0.0)

    def submit(self, req: sim_pb2.RolloutRequest) -> Future:
        self.sent.append(req)
        posture = req.params["shoulder_inclination_deg"]
        res = sim_pb2.RolloutResult(episode_id=req.episode_id, world=req.world, worker="fake-0", seed=req.seed)
        f: Future = Future()
        if req.demonstration:
            demo = _demo(posture)
            res.trajectory.CopyFrom(sim_pb2.Trajectory(dof=14, positions=demo.ravel().tolist(), dt_ns=20_000_000))
        else:
            rows = np.asarray(req.trajectory.positions).reshape(-1, req.trajectory.dof)
            times, joints = demonstrator.via_points(DressingParams(cloth=False, shoulder_inclination_deg=posture))
            steps = np.round(times / 0.02).astype(int)
            res.total_reward = -float(((rows[steps] - joints) ** 2).sum())
            if self.nan_after is not None and len(self.sent) > self.nan_after:
                res.total_reward = math.nan
        f.set_result(res)
        return f


@pytest.fixture(scope="module")
def demos() -> dict[float, np.ndarray]:
    return {p: _demo(p) for p in (65.0, 70.0, 75.0, 80.0)}


@pytest.mark.parametrize("kind", SPACES)
def test_policy_starts_at_the_start_pose_and_moves_towards_the_goal(kind, demos):
    space = fit_space(kind, [demos[p] for p in (65.0, 70.0, 80.0)], latent_dim=2, stride=9)
    target = demos[75.0]
    policy = DmpPolicy.initial(space, target, init_std=1.0, dt=0.02)
    assert policy.size == space.dims * 51  # 50 weights and a goal per searched dimension
    traj = policy.trajectories(np.zeros((2, policy.size)))
    assert traj.shape == (2, len(target), 14)
    np.testing.assert_allclose(traj[:, 0], np.broadcast_to(target[0], (2, 14)), atol=1e-9)
    # zero weights: a smooth movement that settles at the goal (the demonstration's end, through the decoder)
    end_error = np.abs(traj[0, -1] - target[-1]).max()
    assert end_error < (0.02 if kind == "joint" else 0.3), end_error
    assert np.abs(np.diff(traj[0], axis=0)).max() < 0.05  # no jump between control steps (radians a step)
    # another posture's start: the DMP starts there
    other = policy.trajectories(np.zeros((1, policy.size)), start_pose=demos[65.0][0])
    np.testing.assert_allclose(other[0, 0], demos[65.0][0], atol=1e-9)
    # a whitened unit step changes the path
    u = np.zeros((1, policy.size))
    u[0, 5] = 1.0
    assert np.abs(policy.trajectories(u)[0] - traj[0]).max() > 1e-3


def test_bgplvm_space_searches_only_its_relevant_dimensions(demos):
    space = fit_space("bgplvm", [demos[p] for p in (65.0, 70.0, 80.0)], latent_dim=3, stride=9)
    assert space.relevance is not None and len(space.relevance) == 3
    kept = space.relevance[space.active]
    assert kept.min() >= 0.01 * space.relevance.max()
    assert 1 <= space.dims <= 3


def test_topology_reward_prefers_the_dressed_state():
    names = [f"{p}" for part in TOPOLOGY_PARTS.values() for p in part] + ["collar_head/center_cloth"]
    rng = np.random.default_rng(0)
    dressed = np.array([1.0, 0.5, 0.6, 0.4, 0.9, 0.5, 0.9, 0.5, 0.2])
    start = np.zeros(9)
    series = [np.linspace(start, dressed + 0.01 * rng.standard_normal(9), 50) for _ in range(3)]
    reward = TopologyReward.fit(names, series, [True, True, False])
    np.testing.assert_allclose(reward.target, np.mean([s[-1] for s in series[:2]], axis=0))
    assert reward(dressed) > 0 > reward(start)
    assert reward(dressed) > reward(0.5 * dressed) > reward(start)
    assert reward(np.full(9, np.nan)) <= reward(start)
    with pytest.raises(ValueError, match="none ended dressed"):
        TopologyReward.fit(names, series, [False, False, False])


@pytest.mark.parametrize("field, value, match", [
    ("algorithm", "sgd", "algorithm: unknown 'sgd'"),
    ("space", "vae", "space: unknown"),
    ("reward", "distance", "reward: unknown"),
    ("budget", -1, "budget: must be > 0"),
    ("budget", 10, "budget: 10 rollouts do not fill one iteration of 50"),
    ("target_posture_deg", math.nan, "target_posture_deg: must lie in"),
    ("elites", 0, "elites: must lie in"),
    ("init_std", 0.0, "init_std: must be > 0"),
])
def test_run_spec_names_the_bad_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(RunSpec(), **{field: value}).validate()


SMALL = RunSpec(space="pca", budget=30, population=10, elites=3, workers=1)


def test_cem_run_improves_and_records_each_iteration():
    pool = KinematicPool()
    run = Run(SMALL, pool)
    run.run()
    assert run.state == "done" and len(run.history) == 3 and run.rollouts == 30
    assert [h.episodes for h in run.history] == [10, 10, 10]
    rollouts = [r for r in pool.sent if not r.demonstration]
    assert len({r.episode_id for r in rollouts}) == 30
    # every rollout of the target posture, without cloth, and only the via-point term
    assert all(r.params["shoulder_inclination_deg"] == 75.0 and r.params["cloth"] == 0.0 for r in rollouts)
    initial = Run(SMALL, KinematicPool())
    initial.prepare()
    r0 = initial.evaluate(np.zeros(initial.policy.size))[0]
    assert run.best_reward > r0
    assert [h.best_so_far for h in run.history] == sorted(h.best_so_far for h in run.history)


@pytest.mark.parametrize("algorithm", ["cem", "cmaes", "fd"])
def test_a_resumed_run_ends_with_the_uninterrupted_result(tmp_path, algorithm):
    spec = dataclasses.replace(SMALL, algorithm=algorithm)
    whole = Run(spec, KinematicPool(), checkpoint=tmp_path / "whole.ckpt")
    whole.run()
    ckpt = tmp_path / "part.ckpt"
    part = Run(spec, KinematicPool(), checkpoint=ckpt)
    part.prepare()
    part.step()  # one iteration, checkpointed; then the process "dies"
    resumed = Run(spec, KinematicPool(), checkpoint=ckpt, resume=True)
    resumed.prepare()
    assert resumed.resumed and len(resumed.history) == 1
    resumed.run()
    assert resumed.rollouts == whole.rollouts
    assert resumed.best_reward == whole.best_reward
    np.testing.assert_array_equal(resumed.best_u, whole.best_u)
    assert [h.best_so_far for h in resumed.history] == [h.best_so_far for h in whole.history]


def test_a_checkpoint_of_another_spec_is_refused(tmp_path):
    ckpt = tmp_path / "r.ckpt"
    run = Run(SMALL, KinematicPool(), checkpoint=ckpt)
    run.prepare()
    run.step()
    with pytest.raises(RunFailed, match="another run's spec") as info:
        Run(dataclasses.replace(SMALL, seed=1), KinematicPool(), checkpoint=ckpt, resume=True).prepare()
    assert info.value.code == "checkpoint"


def test_a_non_finite_reward_fails_the_run_naming_the_worker():
    run = Run(SMALL, KinematicPool(nan_after=10))  # demonstrations, then a few good rollouts, then NaN
    with pytest.raises(RunFailed, match="worker fake-0 returned a non-finite reward") as info:
        run.run()
    assert info.value.code == "reward"


def test_a_pool_error_fails_the_run_with_its_code():
    class Dead(KinematicPool):
        def submit(self, req):
            f: Future = Future()
            f.set_exception(ServiceError("unavailable", "no live simulator worker for 1 s"))
            return f

    with pytest.raises(RunFailed, match="no live simulator worker") as info:
        Run(SMALL, Dead()).prepare()
    assert info.value.code == "unavailable"
