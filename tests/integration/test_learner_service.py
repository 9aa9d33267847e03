"""The learner over real simulator workers on loopback: a run's streams and bad requests; a worker killed during a CEM
iteration (exactly 24 distinct rollouts, the same result); a learner killed mid-run that resumes to the same result; a
worker that answers NaN rewards and no worker at all (error replies naming the cause)."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest

from common import keys, messages
from common.bus import ZenohBus
from common.client import WorkerPool
from common.messages import learner_pb2, sim_pb2
from common.queries import call
from common.service import ServiceError
from services.learner.run import Run, RunSpec
from tests.integration.conftest import retrying, wait_until

# PCA space: its fit takes milliseconds, so the time goes to the rollouts (about 0.2 s each without cloth).
SPEC = RunSpec(space="pca", budget=100, population=50, elites=5, workers=2, latent_dim=2)


def _request(spec: RunSpec, **kw) -> learner_pb2.PolicyTrainRequest:
    return learner_pb2.PolicyTrainRequest(algorithm=spec.algorithm, space=spec.space, reward=spec.reward, budget=spec.budget,
                                          seed=spec.seed, workers=spec.workers, population=spec.population,
                                          elites=spec.elites, latent_dim=spec.latent_dim,
                                          demo_postures_deg=list(spec.demo_postures_deg), **kw)


def test_a_run_streams_progress_and_the_policy_and_refuses_bad_requests(router, system, tmp_path):
    session, endpoint = router
    bus = ZenohBus(session, owns_session=False)
    for i in range(2):
        system("simulator", f"sim-{i}")
    system("learner", "learner-0", "--checkpoint-dir", str(tmp_path / "ckpt"))
    progress, policies = [], []
    bus.subscribe(keys.stream("learner", "learner-0", keys.Topic.PROGRESS),
                  lambda s: progress.append(messages.decode(s.payload, s.encoding, learner_pb2.LearningProgress)))
    bus.subscribe(keys.stream("learner", "learner-0", keys.Topic.POLICY),
                  lambda s: policies.append(messages.decode(s.payload, s.encoding, learner_pb2.LearnedPolicy)))
    train = keys.queryable("learner", "learner-0", keys.Topic.TRAIN)
    status = keys.queryable("learner", "learner-0", keys.Topic.STATUS)

    # bad requests: each error names the field; nothing starts
    for req, code, text in [
        (_request(dataclasses.replace(SPEC, algorithm="sgd")), "validation", "algorithm: unknown 'sgd'"),
        (_request(dataclasses.replace(SPEC, budget=-1)), "validation", "budget: must be > 0"),
        (_request(dataclasses.replace(SPEC, space="vae")), "validation", "space: unknown"),
    ]:
        with pytest.raises(ServiceError) as info:
            retrying(lambda: call(bus, train, req, learner_pb2.PolicyTrainReply, timeout_s=60))
        assert info.value.code == code and text in str(info.value)
    st = call(bus, status, learner_pb2.LearnerStatusRequest(), learner_pb2.LearnerStatus, timeout_s=10)[0]
    assert st.state == "idle"

    # `valet train` starts the run and follows it to the end with its progress bar
    cli = subprocess.Popen([sys.executable, "-m", "deploy.cli", "train", "--connect", endpoint, "--space", "pca",
                            "--budget", "40", "--population", "20", "--latent-dim", "2", "--workers", "2", "--run", "story"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    try:
        wait_until(lambda: progress or cli.poll() is not None, 180, "the run's first iteration")
        with pytest.raises(ServiceError) as info:  # one run at a time
            call(bus, train, _request(SPEC, run="other"), learner_pb2.PolicyTrainReply, timeout_s=60)
        assert info.value.code == "state" and "story is running" in str(info.value)
        out, _ = cli.communicate(timeout=180)
    finally:
        if cli.poll() is None:
            cli.kill()
    assert cli.returncode == 0, out
    assert "run story: 102 parameters, 2 iterations" in out and "learned policy: best reward" in out
    wait_until(lambda: policies, 180, "the learned policy")
    assert [p.iteration for p in progress] == [1, 2]
    assert [p.rollouts for p in progress] == [20, 40]
    assert progress[1].best_so_far >= progress[0].best_so_far
    assert all(p.rollouts_per_s > 0 and p.run == "story" for p in progress)
    pol = policies[0]
    assert pol.best_reward == progress[-1].best_so_far and pol.rollouts == 40 and pol.space == "pca"
    traj = np.asarray(pol.trajectory.positions).reshape(-1, pol.trajectory.dof)
    assert traj.shape == (351, 14) and np.isfinite(traj).all()
    assert (tmp_path / "ckpt" / "story.ckpt").is_file() and (tmp_path / "ckpt" / "story.policy.pb").is_file()
    st = call(bus, status, learner_pb2.LearnerStatusRequest(), learner_pb2.LearnerStatus, timeout_s=10)[0]
    assert st.state == "done" and st.rollouts == 40 and st.best_reward == pol.best_reward
    # the learned trajectory is a valid rollout request
    res = call(bus, keys.queryable("simulator", "sim-0", keys.Topic.ROLLOUT),
               sim_pb2.RolloutRequest(world="dressing", params={"cloth": 0.0, "shoulder_inclination_deg": 75.0,
                                                                "reward_weights.action_rate": 0.0, "reward_weights.success": 0.0,
                                                                "reward_weights.topology": 0.0},
                                      trajectory=pol.trajectory), sim_pb2.RolloutResult, timeout_s=120)[0]
    assert res.total_reward == pytest.approx(pol.best_reward, abs=1e-9)


def test_a_worker_killed_during_an_iteration_changes_nothing(router, system):
    session, _ = router
    bus = ZenohBus(session, owns_session=False)
    procs = [system("simulator", f"sim-{i}") for i in range(2)]
    pool = WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult, timeout_s=300)
    try:
        spec = dataclasses.replace(SPEC, budget=24, population=24)  # one iteration of 24
        reference = Run(spec, pool)
        reference.run()
        killed = threading.Event()
        done0 = pool.stats().completed

        def kill_mid_iteration():
            # the second run: 4 demonstrations, then 10 of the iteration's 24 rollouts done
            wait_until(lambda: pool.stats().completed >= done0 + 4 + 10, 240, "the iteration under way")
            os.kill(procs[1].pid, signal.SIGKILL)
            killed.set()

        threading.Thread(target=kill_mid_iteration, daemon=True).start()
        run = Run(spec, pool)
        run.run()
        assert killed.is_set()
        assert [h.episodes for h in run.history] == [24]  # exactly 24 distinct rollouts in the iteration
        assert run.history[0].resent >= 1  # the dead worker's rollout went elsewhere
        assert run.best_reward == reference.best_reward
        np.testing.assert_array_equal(run.best_u, reference.best_u)
        assert [h.best_so_far for h in run.history] == [h.best_so_far for h in reference.history]
    finally:
        pool.close()


@pytest.mark.slow  # the default run kills the learner in test_faults.py (resumed, every rollout once) and checks the
# resumed result in-process (tests/unit/test_learner_run.py); this one adds the same result across a kill -9
def test_a_killed_learner_resumes_its_run_to_the_same_result(router, system, tmp_path):
    session, _ = router
    bus = ZenohBus(session, owns_session=False)
    for i in range(2):
        system("simulator", f"sim-{i}")
    spec = dataclasses.replace(SPEC, budget=30, population=10, elites=3)
    ckpt = str(tmp_path / "ckpt")
    learner = system("learner", "learner-0", "--checkpoint-dir", ckpt)
    progress = []
    bus.subscribe(keys.stream("learner", "learner-0", keys.Topic.PROGRESS),
                  lambda s: progress.append(messages.decode(s.payload, s.encoding, learner_pb2.LearningProgress)))
    train = keys.queryable("learner", "learner-0", keys.Topic.TRAIN)
    retrying(lambda: call(bus, train, _request(spec, run="r", resume=True), learner_pb2.PolicyTrainReply, timeout_s=120))
    wait_until(lambda: progress, 120, "the first iteration")
    os.kill(learner.pid, signal.SIGKILL)
    learner.wait()
    system("learner", "learner-0", "--checkpoint-dir", ckpt)
    reply = retrying(lambda: call(bus, train, _request(spec, run="r", resume=True, wait=True), learner_pb2.PolicyTrainReply,
                                   timeout_s=240))[0]
    assert reply.resumed and 1 <= reply.iteration <= 2 and reply.iterations == 3
    st = call(bus, keys.queryable("learner", "learner-0", keys.Topic.STATUS), learner_pb2.LearnerStatusRequest(),
              learner_pb2.LearnerStatus, timeout_s=10)[0]
    assert st.state == "done" and st.rollouts == 30
    pool = WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult, timeout_s=300)
    try:
        whole = Run(spec, pool)
        whole.run()
    finally:
        pool.close()
    assert st.best_reward == whole.best_reward


def test_nan_rewards_and_no_worker_get_error_replies_and_the_learner_keeps_serving(router, system, tmp_path):
    session, _ = router
    bus = ZenohBus(session, owns_session=False)
    system("learner", "learner-0", "--checkpoint-dir", str(tmp_path), "--wait-workers-s", "2")
    train = keys.queryable("learner", "learner-0", keys.Topic.TRAIN)
    small = dataclasses.replace(SPEC, workers=1, population=10, budget=20, demo_postures_deg=(70.0,))
    with pytest.raises(ServiceError) as info:
        retrying(lambda: call(bus, train, _request(small, run="none"), learner_pb2.PolicyTrainReply, timeout_s=60))
    assert info.value.code == "unavailable" and "simulator worker" in str(info.value)

    system("simulator", "bad-0", module="tests.nan_worker")
    with pytest.raises(ServiceError) as info:
        call(bus, train, _request(small, run="nan", wait=True), learner_pb2.PolicyTrainReply, timeout_s=120)
    assert info.value.code == "reward" and "bad-0" in str(info.value) and "non-finite reward" in str(info.value)
    st = call(bus, keys.queryable("learner", "learner-0", keys.Topic.STATUS), learner_pb2.LearnerStatusRequest(),
              learner_pb2.LearnerStatus, timeout_s=10)[0]
    assert st.state == "failed" and "non-finite reward" in st.error
    ping = call(bus, keys.queryable("learner", "learner-0", keys.Topic.PING), learner_pb2.LearnerStatusRequest(),
                messages.core_pb2.Status, timeout_s=10)[0]
    assert ping.state == "running" and ping.error_counts["reward"] >= 1 and ping.error_counts["unavailable"] >= 1


@pytest.mark.slow
def test_the_topology_reward_is_fitted_to_dressed_demonstrations_with_cloth(router, system):
    """With cloth: the target from the dressed demonstrations, and a demonstration scoring above the start state."""
    session, _ = router
    bus = ZenohBus(session, owns_session=False)
    for i in range(2):
        system("simulator", f"sim-{i}")
    pool = WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult, timeout_s=900)
    try:
        spec = dataclasses.replace(SPEC, reward="topology", budget=2, population=2, elites=1, demo_postures_deg=(70.0, 80.0))
        run = Run(spec, pool)
        run.prepare()
        reward = run.topology_reward
        collar = reward.names.index("collar_head/writhe")
        assert 0.3 < reward.target[collar] < 1.0  # a dressed collar around the head, as the demonstrations left it
        demo = run.demonstrations([75.0], cloth=True)[0]
        states = np.asarray(demo.series["topology"].values).reshape(-1, 12)
        assert demo.success and reward(states[-1]) > 0 > reward(states[0])
        run.run()
        assert run.state == "done" and np.isfinite(run.best_reward)
    finally:
        pool.close()
