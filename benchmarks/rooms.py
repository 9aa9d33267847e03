"""Benchmark the rooms world: RoomsCore steps per second with the symbolic view and with the first-person image
(32 and 84 px), RoomsWorld.step (the State API), against a baseline in the same process: raw kinematic stepping of
the same MuJoCo model (set the agent's qpos + mujoco.mj_kinematics, no observation).

    python benchmarks/rooms.py              # 10 rounds
    python benchmarks/rooms.py --rounds 20
    python benchmarks/rooms.py --explore    # instead: how often random segments reach each subgoal

Every case steps a fixed, pre-drawn sequence of uniformly random actions (episodes that end are reset, the reset
counted in the time); the baseline moves the agent along the same kind of random walk in qpos. Each round times
every case once, in an order rotated per round; the table gives the medians and [min, max] ranges of steps per
second (time.perf_counter). A run takes ~20-40 s on 2 shared cores.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

try:
    from services.simulator.rooms import model as rooms_model
    from services.simulator.rooms.core import RoomsCore
    from services.simulator.rooms.env import RoomsWorld
    from services.simulator.rooms.params import RoomsParams
except ImportError:  # run from a checkout without the editable install
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from services.simulator.rooms import model as rooms_model
    from services.simulator.rooms.core import RoomsCore
    from services.simulator.rooms.env import RoomsWorld
    from services.simulator.rooms.params import RoomsParams

import report  # noqa: E402

ACTIONS = np.random.default_rng(0).integers(0, 7, 20_000).tolist()


def core_case(params: RoomsParams, n: int):
    core = RoomsCore(params)
    core.reset(0)
    core.step(0)  # builds the renderer when rendering
    acts = ACTIONS[:n]

    def run() -> float:
        core.reset(0)
        t = time.perf_counter()
        for a in acts:
            _, _, term, trunc, _ = core.step(a)
            if term or trunc:
                core.reset(1)
        return n / (time.perf_counter() - t)

    return run


def world_case(n: int):
    world = RoomsWorld()
    acts = ACTIONS[:n]

    def run() -> float:
        s = world.reset(0)
        t = time.perf_counter()
        for a in acts:
            s = world.step(s, a)
            if s.done:
                s = world.reset(1)
        return n / (time.perf_counter() - t)

    return run


def baseline_case(n: int):
    """Raw kinematic stepping: the agent's qpos (x, y, yaw) moved along a random walk, then mj_kinematics."""
    m = rooms_model.build(48)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    moves = rng.normal(0.0, 0.1, (n, 3)).tolist()
    qpos = d.qpos

    def run() -> float:
        x, y, yaw = 3.0, 4.5, 0.0
        t = time.perf_counter()
        for dx, dy, dyaw in moves:
            x, y, yaw = x + dx, y + dy, yaw + dyaw
            qpos[0] = x
            qpos[1] = y
            qpos[2] = yaw
            mujoco.mj_kinematics(m, d)
        return n / (time.perf_counter() - t)

    return run


def explore(seeds: int, steps: int) -> None:
    """For each subgoal: from the state where the scripted expert has done the subgoals before it (seed's map and
    randomised), a random segment of ``steps`` steps; the share of seeds whose segment reached the subgoal, with
    one-step random actions (plain epsilon-greedy at epsilon 1) and with actions held Zipf(2) steps (at most 30:
    hg-DAgger/Q's ``Explorer``)."""
    from services.learner.hierarchy import Explorer
    from services.simulator.rooms.tasks import SUBGOALS, Expert

    class Uniform:  # Explorer's view of a policy at epsilon 1: a uniform action (as rl.Policy.act draws it)
        recurrent, n_actions = False, 7

        @staticmethod
        def act(obs, epsilon, rng):
            return int(rng.integers(7))

    print(f"random {steps}-step segments from the expert's subgoal start states, {seeds} seeds each: share reaching the subgoal")
    for name, params in (("seed's map (fixed layout and start)", RoomsParams(randomize_layout=False, randomize_start=False)),
                         ("randomised layout and start", RoomsParams())):
        core, expert = RoomsCore(params), Expert(params)
        rows = []
        for mu in (0.0, 2.0):
            rates = []
            for g in range(len(SUBGOALS)):
                wins = 0
                for seed in range(seeds):
                    core.reset(seed)
                    flags = [False] * len(SUBGOALS)
                    while not all(flags[:g]):
                        _, _, _, _, info = core.step(expert.action(core, flags.index(False)))
                        flags = list(info["subgoals"])
                    ex = Explorer(np.random.default_rng([seed, g]), mu=mu, max_repeat=30)
                    for _ in range(steps):
                        _, _, term, trunc, info = core.step(ex(Uniform, None, 1.0))
                        if info["subgoals"][g] or term or trunc:
                            break
                    wins += bool(info["subgoals"][g])
                rates.append(wins / seeds)
            rows.append(("held Zipf(2)" if mu else "one step") + ": " + ", ".join(
                f"{g} {r:.0%}" for g, r in zip(SUBGOALS, rates)))
        print(f"  {name}:\n    " + "\n    ".join(rows))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--explore", action="store_true", help="measure random exploration instead of speed")
    ap.add_argument("--seeds", type=int, default=100, help="--explore: seeds a subgoal")
    args = ap.parse_args()
    if args.explore:
        explore(args.seeds, 200)
        return
    cases = {
        "RoomsCore, symbolic view": core_case(RoomsParams(), 5000),
        "RoomsCore, image 32 px": core_case(RoomsParams(render=True, image_px=32), 300),
        "RoomsCore, image 84 px": core_case(RoomsParams(render=True, image_px=84), 300),
        "RoomsWorld.step (State API, symbolic)": world_case(2000),
        "baseline: qpos + mj_kinematics, no obs": baseline_case(20000),
    }
    names = list(cases)
    results: dict[str, list[float]] = {k: [] for k in names}
    t0 = time.perf_counter()
    for r in range(args.rounds):
        order = names[r % len(names):] + names[:r % len(names)]
        for k in order:
            results[k].append(cases[k]())
    wall = time.perf_counter() - t0
    print(f"rooms benchmark: {args.rounds} rounds, {wall:.1f} s, steps per second (median [min, max])")
    width = max(len(k) for k in names)
    shown = {}
    for k in names:
        v = results[k]
        median, span = f"{statistics.median(v):,.0f}", f"[{min(v):,.0f}, {max(v):,.0f}]"
        shown[k] = f"{median} {span}"
        print(f"  {k:<{width}}  {median:>10}  {span}")
    base = "baseline: qpos + mj_kinematics, no obs"
    base_median = statistics.median(results[base])
    report.emit("rooms", [report.Row(f"{k} vs raw kinematic stepping (qpos + mj_kinematics, no observation), steps/s", shown[k],
                                     shown[base], report.ratio(statistics.median(results[k]), base_median), "", None)
                          for k in names if k != base])


if __name__ == "__main__":
    main()
