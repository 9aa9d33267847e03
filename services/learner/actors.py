"""Ape-X actors on simulator workers: hg-DAgger/Q's episode jobs as rollout requests, their episodes as results.

A job (``HgDaggerQ.jobs``: the round's networks as weights, exploration rates, the run's seed and the
episode's index) becomes a ``valet.RolloutRequest`` whose ``policy`` holds the networks
(``valet.NetworkPolicy``); the worker rebuilds them (:func:`job_from_request`, which refuses anything
malformed with a ValueError naming it), runs :func:`services.learner.hierarchy.act` on the world's
Gymnasium environment and answers with the episode's segments (:func:`fill_result`), which the learner
turns back into an ``Episode`` (:func:`episode_from_result`). ``WorkerActors`` spreads a round over the live
workers through the service base's ``WorkerPool`` and returns the episodes in job order, so the learning
curve does not depend on how many workers ran them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from common.client import WorkerPool
from common.errors import ServiceError
from common.messages import convert, sim_pb2
from services.learner import hierarchy

MAX_NETWORKS = 16
"""subgoal networks a request may carry"""
MAX_WEIGHTS = 4_000_000
"""parameters a network may hold (a 256x256 MLP on a 300-value observation has about 150k)"""


def _network(spec: Mapping[str, Any], weights: Mapping[str, np.ndarray]) -> sim_pb2.Network:
    net = sim_pb2.Network(spec_json=json.dumps(spec, sort_keys=True))
    for name, w in weights.items():
        net.weights[name].CopyFrom(convert.array(np.asarray(w, dtype=np.float32)))
    return net


def job_request(job: Mapping[str, Any], *, world: str, params: Mapping[str, float] | None = None,
                observation: str = "symbolic", episode_id: str = "") -> sim_pb2.RolloutRequest:
    """The rollout request of one episode job."""
    meta = job["meta"]
    pol = sim_pb2.NetworkPolicy(epsilon=list(job["epsilons"]), kappa=float(job["kappa"]),
                                segment_steps=int(job["segment_steps"]), run_seed=int(job["seed"]),
                                repeat_mu=float(job["repeat_mu"]), max_repeat=int(job["max_repeat"]),
                                index=int(job["index"]), observation=observation)
    pol.low.extend(_network(job["low_spec"], w) for w in job["low_weights"])
    pol.meta.CopyFrom(_network({"kind": "meta", "obs_dim": int(meta["obs_dim"]), "n_goals": int(meta["n_goals"]),
                                "hidden": int(meta["hidden"])}, meta["weights"]))
    return sim_pb2.RolloutRequest(world=world, seed=int(job["seed"]), params=dict(params or {}), policy=pol,
                                  episode_id=episode_id or f"act-{job['seed']}-{job['index']}")


def _weights(net: sim_pb2.Network, what: str) -> dict[str, np.ndarray]:
    out, total = {}, 0
    for name, arr in net.weights.items():
        try:
            w = convert.array_value(arr)
        except ValueError as exc:
            raise ValueError(f"{what} weight {name!r}: {exc}") from None
        total += w.size
        if total > MAX_WEIGHTS:
            raise ValueError(f"{what} holds more than {MAX_WEIGHTS} parameters")
        if not np.isfinite(w).all():
            raise ValueError(f"{what} weight {name!r} holds non-finite values")
        out[name] = w
    return out


def _spec(net: sim_pb2.Network, what: str) -> dict:
    try:
        spec = json.loads(net.spec_json)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} spec is not JSON: {exc.msg}") from None
    if not isinstance(spec, dict):
        raise ValueError(f"{what} spec is not a JSON object")
    return spec


def job_from_request(req: sim_pb2.RolloutRequest, n_subgoals: int) -> dict:
    """The episode job a rollout request carries; ValueError naming the first thing wrong with it."""
    pol = req.policy
    if not 1 <= len(pol.low) <= MAX_NETWORKS:
        raise ValueError(f"policy: expected 1 to {MAX_NETWORKS} low networks, got {len(pol.low)}")
    if not pol.HasField("meta"):
        raise ValueError("policy: a meta-controller network is required (flat policies act in the learner)")
    if len(pol.low) != n_subgoals:
        raise ValueError(f"policy: {len(pol.low)} low networks for a world with {n_subgoals} subgoals")
    if len(pol.epsilon) != len(pol.low) or not all(math.isfinite(e) and 0.0 <= e <= 1.0 for e in pol.epsilon):
        raise ValueError(f"policy: epsilon needs one value in [0, 1] per low network, got {list(pol.epsilon)}")
    if not (math.isfinite(pol.kappa) and pol.kappa > 0):
        raise ValueError(f"policy: kappa must be > 0, got {pol.kappa}")
    if pol.segment_steps < 1 or pol.max_repeat < 1:
        raise ValueError("policy: segment_steps and max_repeat must be >= 1")
    if not (math.isfinite(pol.repeat_mu) and (pol.repeat_mu == 0 or pol.repeat_mu > 1)):
        raise ValueError(f"policy: repeat_mu must be 0 or > 1, got {pol.repeat_mu}")
    specs = [_spec(n, f"low network {i}") for i, n in enumerate(pol.low)]
    if any(s != specs[0] for s in specs):
        raise ValueError("policy: the low networks' specs differ")
    meta = _spec(pol.meta, "meta network")
    try:
        m = {"obs_dim": int(meta["obs_dim"]), "n_goals": int(meta["n_goals"]), "hidden": int(meta["hidden"])}
    except (KeyError, TypeError, ValueError):
        raise ValueError("meta network spec needs integer obs_dim, n_goals and hidden") from None
    if m["n_goals"] != n_subgoals:
        raise ValueError(f"meta network chooses among {m['n_goals']} subgoals; the world has {n_subgoals}")
    m["weights"] = _weights(pol.meta, "meta network")
    return {"seed": int(pol.run_seed), "index": int(pol.index), "kappa": float(pol.kappa),
            "segment_steps": int(pol.segment_steps), "repeat_mu": float(pol.repeat_mu),
            "max_repeat": int(pol.max_repeat), "epsilons": list(pol.epsilon), "low_spec": specs[0],
            "low_weights": [_weights(n, f"low network {i}") for i, n in enumerate(pol.low)], "meta": m}


def fill_result(res: sim_pb2.RolloutResult, ep: hierarchy.Episode) -> None:
    """Write an episode into a rollout result."""
    res.steps = ep.steps
    res.total_reward = ep.external_return
    res.success = ep.success
    res.subgoals.extend(ep.subgoals)
    for seg in ep.segments:
        res.segments.add(goal=seg.goal, flags=list(seg.flags), observations=convert.array(seg.obs),
                         actions=seg.actions.tolist(), pseudo_rewards=seg.pseudo.tolist(), success=seg.success,
                         truncated=seg.truncated, rewards=seg.rewards.tolist())


def episode_from_result(res: sim_pb2.RolloutResult, index: int) -> hierarchy.Episode:
    """The episode of a policy rollout's result (ValueError when its segments are inconsistent)."""
    segments = []
    for i, s in enumerate(res.segments):
        obs = np.array(convert.array_value(s.observations), dtype=np.float32)
        t = len(s.actions)
        if obs.shape[0] != t + 1 or len(s.pseudo_rewards) != t or len(s.rewards) != t:
            raise ValueError(f"segment {i}: {t} actions, {obs.shape[0]} observations, {len(s.pseudo_rewards)} pseudo-rewards")
        segments.append(hierarchy.Segment(int(s.goal), tuple(s.flags), obs, np.asarray(s.actions, dtype=np.int64),
                                          np.asarray(s.pseudo_rewards, dtype=np.float32),
                                          np.asarray(s.rewards, dtype=np.float32), bool(s.success), bool(s.truncated)))
    return hierarchy.Episode(index, segments, float(res.total_reward), int(res.steps), bool(res.success), tuple(res.subgoals))


class WorkerActors:
    """hg-DAgger/Q's actors: a round's jobs as rollouts over the live simulator workers, episodes back in job order."""

    def __init__(self, pool: WorkerPool, *, world: str = "rooms", params: Mapping[str, float] | None = None,
                 observation: str = "symbolic", timeout_s: float = 600.0):
        self.pool, self.world, self.params, self.observation = pool, world, dict(params or {}), observation
        self.timeout_s = timeout_s

    def __call__(self, jobs: list[dict]) -> Callable[[], list[hierarchy.Episode]]:
        """Send the jobs out now; the returned function waits for their episodes (in job order)."""
        reqs = [job_request(j, world=self.world, params=self.params, observation=self.observation) for j in jobs]
        futures = [self.pool.submit(r) for r in reqs]

        def wait() -> list[hierarchy.Episode]:
            out = []
            for job, f in zip(jobs, futures):
                try:
                    res = f.result(timeout=self.timeout_s)
                except ServiceError as exc:
                    raise RuntimeError(f"episode {job['index']}: {exc}") from None
                out.append(episode_from_result(res, int(job["index"])))
            return out

        return wait
