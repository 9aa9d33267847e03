"""The simulator protocol for more than dressing: a worker process serving the toy world (tests/toy_world.py: discrete
actions, an image observation, a stream of its own) answers info, reset/step and rollouts over Zenoh."""

import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from common import keys, messages
from common.bus import ZenohBus
from common.client import WorkerPool
from common.messages import convert, core_pb2, sim_pb2
from common.queries import call
from common.service import ServiceError
from tests.integration.conftest import REPO, stop_process, wait_alive, wait_until


@pytest.fixture
def toy_worker(router, tmp_path):
    session, endpoint = router
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "services.simulator", "--connect", endpoint, "--instance", "toy-0",
                             "--plugins", "tests.toy_world", "--worlds", "toy", "--camera-hz", "20"], cwd=tmp_path, env=env)
    try:
        wait_alive(session, "simulator", "toy-0", timeout=60, proc=proc)
        yield ZenohBus(session, owns_session=False)
    finally:
        stop_process(proc)


def _q(bus, topic, req, reply):
    return call(bus, keys.queryable("simulator", "toy-0", topic), req, reply, timeout_s=30)[0]


def test_a_discrete_world_with_images_works_over_the_wire(toy_worker, router):
    bus = toy_worker
    session, _ = router
    got = []
    done = threading.Event()

    def on_sample(s):
        got.append(messages.decode(s.payload.to_bytes(), str(s.encoding), core_pb2.Scalars).values["position"])
        if len(got) >= 5:
            done.set()

    # Declared first: the worker learns of it while the queries below run.
    sub = session.declare_subscriber(keys.stream("simulator", "toy-0", keys.Topic.SCALARS), on_sample)
    info = _q(bus, keys.Topic.INFO, sim_pb2.InfoRequest(), sim_pb2.WorldInfo)
    (spec,) = info.specs
    assert list(info.worlds) == ["toy"] and spec.actions.discrete == 3 and list(spec.actions.labels) == ["stay", "left", "right"]
    assert [(o.name, o.image) for o in spec.observations] == [("image", "rgb8"), ("position", "")]
    assert list(spec.streams) == [keys.Topic.SCALARS] and spec.control_dt_ns == 50_000_000

    r = _q(bus, keys.Topic.RESET, sim_pb2.ResetRequest(world="toy", seed=0, params={"goal": 3}), sim_pb2.StepResult)
    img = convert.image_array(r.images["image"])
    assert img.shape == (8, 8, 3) and img.dtype == np.uint8 and (img[:, 0] == 255).all() and (img[:, 3] == (0, 200, 0)).all()
    for expect in (1, 2):
        r = _q(bus, keys.Topic.STEP, sim_pb2.StepRequest(action=[2]), sim_pb2.StepResult)
        assert convert.tensor_array(r.observations["position"]) == expect and not r.done
    r = _q(bus, keys.Topic.STEP, sim_pb2.StepRequest(action=[2]), sim_pb2.StepResult)
    assert r.done and r.success and r.reward == 1.0 and (convert.image_array(r.images["image"])[:, 3] == 255).all()
    for bad, fragment in (([5], "index in [0, 3)"), ([1.5], "index in [0, 3)"), ([1, 1], "shape (1,)")):
        with pytest.raises(ServiceError) as e:
            _q(bus, keys.Topic.STEP, sim_pb2.StepRequest(action=bad), sim_pb2.StepResult)
        assert e.value.code == "validation" and fragment in str(e.value)

    # A rollout: the episode ends at the goal, before the trajectory does; the world's stream (one frame a
    # control step at 20 Hz) is published.
    try:
        req = sim_pb2.RolloutRequest(world="toy", seed=1, render=True, params={"goal": 4},
                                     trajectory=sim_pb2.Trajectory(dof=1, positions=[2.0] * 10))
        with WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult, timeout_s=30) as pool:
            res = pool.submit(req).result(30)
        assert res.steps == 4 and res.success and res.metrics["final_position"] == 4.0
        assert list(res.series["position"].values) == [1.0, 2.0, 3.0, 4.0] and list(res.series["position"].shape) == []
        assert res.trajectory.dt_ns == 50_000_000  # the request said 0: the world's own period
        wait_until(done.is_set, 10, "the toy world's stream")
        assert got[:5] == [0.0, 1.0, 2.0, 3.0, 4.0]
    finally:
        sub.undeclare()
    with pytest.raises(ServiceError, match="dt 1000 ns != world control period 50000000 ns"):
        _q(bus, keys.Topic.ROLLOUT, sim_pb2.RolloutRequest(world="toy", trajectory=sim_pb2.Trajectory(dof=1, dt_ns=1000, positions=[1.0])),
           sim_pb2.RolloutResult)
    with pytest.raises(ServiceError, match="no scripted demonstrator"):
        _q(bus, keys.Topic.ROLLOUT, sim_pb2.RolloutRequest(world="toy", demonstration=True), sim_pb2.RolloutResult)
