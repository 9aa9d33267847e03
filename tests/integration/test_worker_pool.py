"""The WorkerPool over real simulator processes on loopback: 24 rollouts on 3 workers, one killed (kill -9) and one
hung (SIGSTOP) while each holds a request, a fourth started mid-run; every request answered exactly once, with the
result of the fault-free run, bit for bit."""

import os
import signal
import threading
import time

import numpy as np
import pytest

from common import keys
from common.bus import ZenohBus
from common.client import WorkerPool
from common.messages import sim_pb2
from common.queries import call
from common.service import ServiceError
from services.simulator.rollout_cli import result_digest
from tests.integration.conftest import spawn_service, stop_process, wait_alive, wait_until

# A short, cheap episode: coarse cloth, 0.4 s of motion (about 0.5 s of work on this machine).
PARAMS = {"cloth_spacing_m": 0.05, "settle_s": 0.1}
STEPS = 20
N = 24


def _trajectory(start: np.ndarray, i: int) -> sim_pb2.Trajectory:
    rng = np.random.default_rng(i)
    wiggle = 0.05 * np.sin(np.linspace(0, np.pi, STEPS))[:, None] * rng.standard_normal(start.shape)[None, :]
    return sim_pb2.Trajectory(dof=start.size, positions=(start[None, :] + wiggle).ravel().tolist())


def _requests(start):
    return [sim_pb2.RolloutRequest(world="dressing", seed=i, params=PARAMS, trajectory=_trajectory(start, i), episode_id=f"ep-{i}")
            for i in range(N)]


@pytest.fixture
def workers(router, tmp_path):
    session, endpoint = router
    procs = {}

    def start(inst):
        procs[inst] = spawn_service("simulator", "--connect", endpoint, "--instance", inst, "--log-level", "warning", cwd=tmp_path)
        return procs[inst]

    try:
        yield start, procs
    finally:
        for p in procs.values():
            if p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)
                try:
                    stop_process(p, timeout=30)
                except Exception:
                    p.kill()
                    p.wait()


def _hold(pool, inst, timeout=60):
    """Wait until the pool has a request in flight on ``inst`` (and the worker says it is running one)."""
    wait_until(lambda: pool.stats().workers.get(inst) is not None and pool.stats().workers[inst].inflight > 0, timeout,
               f"{inst} holding a request")


def test_pool_survives_a_killed_and_a_hung_worker_and_feeds_a_new_one(router, workers):
    session, _ = router
    start, procs = workers
    for inst in ("sim-0", "sim-1", "sim-2"):
        start(inst)
    for inst in ("sim-0", "sim-1", "sim-2"):
        wait_alive(session, "simulator", inst, timeout=120, proc=procs[inst])
    bus = ZenohBus(session, owns_session=False)
    reset = call(bus, keys.queryable("simulator", "sim-0", keys.Topic.RESET), sim_pb2.ResetRequest(world="dressing", seed=0, params=PARAMS),
                 sim_pb2.StepResult, timeout_s=60)[0]
    start_pose = np.asarray(reset.observations["ctrl"].values)
    assert start_pose.shape == (14,)
    reqs = _requests(start_pose)

    with WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult, timeout_s=120) as pool:
        assert pool.wait_for_workers(3, 30)
        # The fault-free run: the reference digests.
        reference = [result_digest(r) for r in pool.map(reqs, timeout=300)]
        assert len(set(reference)) == N  # every request is its own rollout
        before = pool.stats()
        assert before.resent == 0 and all(before.workers[i].done > 0 for i in ("sim-0", "sim-1", "sim-2"))

        # The run with faults.
        futures = [pool.submit(r) for r in reqs]
        _hold(pool, "sim-1")
        os.kill(procs["sim-1"].pid, signal.SIGKILL)
        _hold(pool, "sim-2")
        os.kill(procs["sim-2"].pid, signal.SIGSTOP)  # hung: found out at its 1 s lease
        start("sim-3")  # joins mid-run
        wait_alive(session, "simulator", "sim-3", timeout=120, proc=procs["sim-3"])
        results = [f.result(300) for f in futures]
        st = pool.stats()

    assert [r.episode_id for r in results] == [f"ep-{i}" for i in range(N)]
    assert [result_digest(r) for r in results] == reference  # same result, bit for bit, whoever ran it
    # The pool took back what each faulty worker held (checked, not assumed) and sent it elsewhere.
    assert st.workers["sim-1"].resent >= 1 and st.workers["sim-2"].resent >= 1
    assert not st.workers["sim-1"].alive and not st.workers["sim-2"].alive
    assert st.workers["sim-3"].done >= 1  # the worker that joined mid-run was given work
    by = [f.worker for f in futures]
    assert "sim-3" in by and all(w in ("sim-0", "sim-1", "sim-2", "sim-3") for w in by)
    assert st.completed == 2 * N and st.failed == 0
    # every request answered exactly once: one completed future each, each with its own episode
    assert sum(w.done for w in st.workers.values()) == 2 * N


def test_the_same_request_on_two_workers_gives_the_same_result_and_bad_ones_are_refused(router, workers):
    session, _ = router
    start, procs = workers
    for inst in ("sim-0", "sim-1"):
        start(inst)
    for inst in ("sim-0", "sim-1"):
        wait_alive(session, "simulator", inst, timeout=120, proc=procs[inst])
    bus = ZenohBus(session, owns_session=False)

    def rollout(inst, req):
        return call(bus, keys.queryable("simulator", inst, keys.Topic.ROLLOUT), req, sim_pb2.RolloutResult, timeout_s=120)[0]

    demo = sim_pb2.RolloutRequest(world="dressing", seed=3, demonstration=True, params={**PARAMS, "cloth": 0.0}, episode_id="d")
    a, b = rollout("sim-0", demo), rollout("sim-1", demo)
    assert a.worker == "sim-0" and b.worker == "sim-1" and a.steps == b.steps == 351
    assert result_digest(a) == result_digest(b)
    assert list(a.rewards) == list(b.rewards) and a.series["joint_pos"].values == b.series["joint_pos"].values
    with WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult, timeout_s=60) as pool:
        pool.wait_for_workers(2, 30)
        bad = sim_pb2.RolloutRequest(world="dressing", seed=1, params={"no_such": 1.0}, trajectory=sim_pb2.Trajectory(dof=14, positions=[0.0] * 14))
        with pytest.raises(ServiceError) as e:
            pool.submit(bad).result(60)
        assert e.value.code == "validation" and "no_such" in str(e.value)  # handed back unchanged, not re-sent
        wrong = sim_pb2.RolloutRequest(world="dressing", seed=1, trajectory=sim_pb2.Trajectory(dof=3, positions=[0.0] * 9))
        with pytest.raises(ServiceError, match="dof 3"):
            pool.submit(wrong).result(60)
        assert pool.stats().resent == 0 and pool.stats().failed == 2
        assert pool.submit(demo).result(120).steps == 351  # and the workers keep serving
