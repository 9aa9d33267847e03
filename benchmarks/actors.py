"""Benchmark hg-DAgger/Q's actors: a whole episode acted on a simulator worker from network weights (one rollout
query, ``RolloutRequest.policy``) against the same episode stepped over the wire (a ``reset`` query, then one
``step`` query a control step, the networks acting in this process), and acting in this process (no wire).

    python benchmarks/actors.py              # 10 rounds
    python benchmarks/actors.py --rounds 20 --episode-s 10

Starts deploy/systems/rooms_workers.toml (a router and two simulator workers serving the rooms world) and uses
one worker. Each round runs every case once, in an order rotated per round, on the same episode job (fixed
networks, exploration rates, seeds: every case acts the same steps); the table gives low-level steps a second,
medians and [min, max] over rounds, and each case's ratio to the step-wise one. The faster way is what
``services.learner.actors.WorkerActors`` uses.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

try:
    from services.learner import actors, hierarchy
except ImportError:  # run from a checkout without the editable install
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from services.learner import actors, hierarchy

import report

from common import keys
from common.messages import convert, sim_pb2
from common.queries import call
from deploy.launch import system_workers
from services.simulator.rooms.gym_env import RoomsEnv
from services.simulator.rooms.params import RoomsParams

SYSTEM = Path(__file__).resolve().parents[1] / "deploy" / "systems" / "rooms_workers.toml"


class WireEnv:
    """The rooms world stepped over Zenoh: reset and step queries to one worker (the State API's observations)."""

    subgoals = ("axe", "log", "door", "gold")

    def __init__(self, bus, instance: str, params: dict[str, float]):
        self.bus, self.params = bus, params
        self.reset_key = keys.queryable("simulator", instance, keys.Topic.RESET)
        self.step_key = keys.queryable("simulator", instance, keys.Topic.STEP)

    @staticmethod
    def _obs(r: sim_pb2.StepResult) -> np.ndarray:
        o = r.observations
        return np.concatenate([convert.tensor_array(o["symbolic"]).ravel(), convert.tensor_array(o["vector"])]).astype(np.float32)

    @staticmethod
    def _info(r: sim_pb2.StepResult) -> dict:
        flags = convert.tensor_array(r.observations["flags"]) > 0.5
        return {"subgoals": tuple(bool(f) for f in flags), "task_success": r.success}

    def reset(self, *, seed: int):
        r = call(self.bus, self.reset_key, sim_pb2.ResetRequest(world="rooms", seed=seed, params=self.params),
                 sim_pb2.StepResult, timeout_s=30)[0]
        return self._obs(r), self._info(r)

    def step(self, action: int):
        r = call(self.bus, self.step_key, sim_pb2.StepRequest(action=[float(action)]), sim_pb2.StepResult, timeout_s=30)[0]
        info = self._info(r)
        return self._obs(r), r.reward, bool(r.success), bool(r.done and not r.success), info


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--episode-s", type=float, default=10.0, help="episode length, simulated seconds (0.05 s a step)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    params = {"episode_s": a.episode_s}
    local = RoomsEnv(params=RoomsParams(**params), obs_mode="symbolic")
    hg = hierarchy.HgDaggerQ(lambda: local, seed=0, config=hierarchy.HgConfig(segment_steps=10_000))
    job = hg.jobs(0)[0]
    times: dict[str, list[float]] = {"policy rollout (one query)": [], "step-wise over the wire": [], "in-process": []}
    steps = {}
    with system_workers(SYSTEM, 1) as pool:
        bus = pool.bus
        instance = sorted(pool.stats().workers)[0]
        key = keys.queryable("simulator", instance, keys.Topic.ROLLOUT)
        wire = WireEnv(bus, instance, params)
        req = actors.job_request(job, world="rooms", params=params)

        def remote():
            return call(bus, key, req, sim_pb2.RolloutResult, timeout_s=120)[0].steps

        cases = {"policy rollout (one query)": remote,
                 "step-wise over the wire": lambda: hierarchy.act(wire, job).steps,
                 "in-process": lambda: hierarchy.act(local, job).steps}
        for f in cases.values():
            f()  # warm: networks built, world made on the worker
        names = list(cases)
        for r in range(a.rounds):
            for name in names[r % len(names):] + names[:r % len(names)]:
                t0 = time.perf_counter()
                steps[name] = cases[name]()
                times[name].append(time.perf_counter() - t0)
    if len(set(steps.values())) != 1:
        print(f"the cases acted different episodes: {steps}", file=sys.stderr)
        return 1
    n = next(iter(steps.values()))
    base = statistics.median(times["step-wise over the wire"])
    print(f"\nrooms episode of {n} steps, {a.rounds} rounds (steps/s: median [min, max]; ratio: median time of step-wise / case)")
    shown = {}
    for name, ts in times.items():
        rates = [n / t for t in ts]
        median, span = f"{statistics.median(rates):,.0f}", f"[{min(rates):,.0f}, {max(rates):,.0f}]"
        ratio = f"x{base / statistics.median(ts):.1f}"
        shown[name] = (f"{median} {span}", ratio)
        print(f"  {name:28s} {median:>10} {span}  {ratio}")
    wire, _ = shown.pop("step-wise over the wire")
    report.emit("actors", [report.Row(f"{n}-step rooms episode, {name} vs stepped over the wire, steps/s", rate, wire, ratio,
                                      "", None) for name, (rate, ratio) in shown.items()])
    return 0


if __name__ == "__main__":
    sys.exit(main())
