"""hg-DAgger/Q's actors on real simulator workers (Ape-X): the rooms world's episodes acted in two worker processes
from network weights sent over Zenoh give the learner the same curve as acting in its own process; malformed
policies are refused by name and the workers keep serving."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from common import keys
from common.bus import ZenohBus
from common.client import WorkerPool
from common.messages import convert, sim_pb2
from common.queries import call
from common.service import ServiceError
from services.learner import actors, hierarchy, rl
from services.simulator.rooms.gym_env import RoomsEnv
from tests.integration.conftest import retrying

torch.set_num_threads(1)
SMALL = rl.DQNConfig(learning_starts=200, train_every=8, gradient_steps=1, batch_size=32, hidden=(32, 32),
                     exploration_steps=5000)
CONFIG = hierarchy.HgConfig(low_config=SMALL, episodes_per_round=2, segment_steps=150)
PARAMS = {"episode_s": 15.0}  # 300 steps an episode: short rounds


def _env():
    from services.simulator.rooms.params import RoomsParams

    return RoomsEnv(params=RoomsParams(**PARAMS), obs_mode="symbolic")


def test_worker_actors_give_the_learner_the_in_process_curve_and_bad_policies_are_refused(router, system):
    session, _ = router
    bus = ZenohBus(session, owns_session=False)
    for i in range(2):
        system("simulator", f"actor-{i}", "--worlds", "rooms")
    here = hierarchy.HgDaggerQ(_env, seed=4, config=CONFIG)
    expected = here.run(1500)
    with WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult,
                    timeout_s=120) as pool:
        assert pool.wait_for_workers(2, 60)
        remote = hierarchy.HgDaggerQ(_env, seed=4, config=CONFIG, actors=actors.WorkerActors(pool, params=PARAMS))
        got = remote.run(1500)
        st = pool.stats()
    assert got.steps == expected.steps and got.returns == expected.returns and got.labels == expected.labels
    assert all(st.workers[w].done >= 1 for w in ("actor-0", "actor-1"))  # both workers acted

    # bad policies: refused by name, counted, and the worker keeps serving
    key = keys.queryable("simulator", "actor-0", keys.Topic.ROLLOUT)
    good = actors.job_request(here.jobs(0)[0], world="rooms", params=PARAMS)

    def refused(req) -> str:
        with pytest.raises(ServiceError) as err:
            retrying(lambda: call(bus, key, req, sim_pb2.RolloutResult, timeout_s=60))
        assert err.value.code == "validation", err.value
        return str(err.value)

    few = sim_pb2.RolloutRequest()
    few.CopyFrom(good)
    del few.policy.low[1:]
    assert "low networks" in refused(few)
    nan = sim_pb2.RolloutRequest()
    nan.CopyFrom(good)
    name = next(iter(nan.policy.low[0].weights))
    w = np.array(convert.array_value(nan.policy.low[0].weights[name]))
    w.flat[0] = np.nan
    nan.policy.low[0].weights[name].CopyFrom(convert.array(w))
    assert "non-finite" in refused(nan)
    short = sim_pb2.RolloutRequest()
    short.CopyFrom(good)
    short.policy.low[0].weights[name].data = b"\0" * 3
    assert "bytes" in refused(short)
    junk = sim_pb2.RolloutRequest()
    junk.CopyFrom(good)
    junk.policy.low[0].spec_json = "{not json"
    assert "JSON" in refused(junk)
    eps = sim_pb2.RolloutRequest()
    eps.CopyFrom(good)
    eps.policy.epsilon[0] = 2.0
    assert "epsilon" in refused(eps)
    res = retrying(lambda: call(bus, key, good, sim_pb2.RolloutResult, timeout_s=60))[0]
    ep = actors.episode_from_result(res, 0)
    assert ep.steps == res.steps > 0 and sum(s.steps for s in ep.segments) == ep.steps
    assert json.loads(good.policy.low[0].spec_json) == here.agents[0].policy_spec()
