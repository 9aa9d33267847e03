"""Rollout benchmark: the WorkerPool against direct calls to one worker, and 1 against 2 workers, in one run.

    python benchmarks/rollouts.py [--rollouts 4] [--rounds 8] [--steps 40]
    python benchmarks/rollouts.py --learner [--rounds 6]

Three simulator worker processes join a router in this process: one in namespace ``bench1``,
two in ``bench2`` (a worker idles when it has no work, so the namespaces keep the 1-worker and
2-worker measurements apart without starting and stopping processes). Each round runs, in an
order that rotates from round to round:

- ``direct``: ``--rollouts`` rollouts sent one after another with ``call`` to the one worker;
- ``pool1``: the same rollouts through a ``WorkerPool`` over that one worker;
- ``pool2``: the same rollouts through a ``WorkerPool`` over the two workers.

Reported: rollouts/s of each (median of the rounds), the pool's overhead against direct calls
(the median over rounds of pool1 / direct - 1, with its range; goal <= 2%) and the speed-up of
two workers (median of pool1 / pool2 with its range; goal >= 1.8x on 2 cores). The machine's
speed drifts between rounds by more than 2%, so the overhead is also measured inside each run,
where drift cancels: the time a run takes over the workers' own rollout time (``wall_time_s``
of each result), minus 1, for direct calls and for the pool.

``--learner``: the learner's rollouts/s with 1 and 2 workers and its overhead against the WorkerPool alone. Each
round runs, in rotating order, one CEM iteration of a learner run (``services.learner.run.Run.step``: 50
candidates asked, turned into 351-step joint trajectories through the PCA space, sent, told, checkpointed)
over the 1-worker and the 2-worker pool, and the same 50 requests through each pool alone (``pool.map``).
Reported: rollouts/s of each (medians), the learner's overhead (median over rounds of learner / pool - 1,
with its range; goal < 2%), the same inside each iteration (its time over its wait on the pool, minus 1:
drift cancels), and the scaling efficiency of the second worker (median of rate2 / (2 rate1); goal >= 0.9).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # as the launcher gives every service: no BLAS thread fights

import numpy as np  # noqa: E402

import report  # noqa: E402
from common import keys  # noqa: E402
from common.bus import ZenohBus  # noqa: E402
from common.client import WorkerPool  # noqa: E402
from common.messages import sim_pb2  # noqa: E402
from common.queries import call  # noqa: E402
from common.testing import free_port  # noqa: E402
from common.transport import TransportConfig, loopback, open_session  # noqa: E402

PARAMS = {"cloth_spacing_m": 0.04}
"""the 305-vertex shirt: about 1 s of work for 40 control steps here"""


def requests(start: np.ndarray, n: int, steps: int) -> list[sim_pb2.RolloutRequest]:
    out = []
    for i in range(n):
        rng = np.random.default_rng(i)
        wiggle = 0.05 * np.sin(np.linspace(0, np.pi, steps))[:, None] * rng.standard_normal(start.shape)[None, :]
        traj = sim_pb2.Trajectory(dof=start.size, positions=(start[None, :] + wiggle).ravel().tolist())
        out.append(sim_pb2.RolloutRequest(world="dressing", seed=i, params=PARAMS, trajectory=traj, episode_id=f"b-{i}"))
    return out


def spread(xs: list[float], fmt: str = "{:+.1%}") -> str:
    return f"{fmt.format(statistics.median(xs))} (rounds {fmt.format(min(xs))} to {fmt.format(max(xs))})"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rollouts", type=int, default=4, help="rollouts per measurement")
    ap.add_argument("--rounds", type=int, default=8, help="rounds of the three measurements, order rotating")
    ap.add_argument("--steps", type=int, default=40, help="control steps per rollout (20 ms each)")
    ap.add_argument("--learner", action="store_true", help="measure the learner over the pools instead")
    args = ap.parse_args()

    endpoint = loopback(free_port())
    router = open_session(TransportConfig(mode="router", listen=(endpoint,)))
    bus = ZenohBus(router, owns_session=False)
    procs = []
    pools: dict[str, WorkerPool] = {}
    try:
        for ns, inst in (("bench1", "sim-0"), ("bench2", "sim-1"), ("bench2", "sim-2")):
            procs.append(subprocess.Popen([sys.executable, "-m", "services.simulator", "--connect", endpoint, "--instance", inst,
                                           "--namespace", ns, "--log-level", "warning"]))
        for ns, n in (("bench1", 1), ("bench2", 2)):
            pools[ns] = WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult,
                                   timeout_s=600, namespace=ns)
            if not pools[ns].wait_for_workers(n, 120):
                raise RuntimeError(f"{n} worker(s) of {ns} did not come up")
        if args.learner:
            learner_rounds(pools, args.rounds)
            return
        reset = call(bus, keys.queryable("simulator", "sim-0", keys.Topic.RESET, ns="bench1"),
                     sim_pb2.ResetRequest(world="dressing", params=PARAMS), sim_pb2.StepResult, timeout_s=120)[0]
        reqs = requests(np.asarray(reset.observations["ctrl"].values), args.rollouts, args.steps)
        for ns in ("bench1", "bench2"):
            list(pools[ns].map(reqs[:2], timeout=600))  # warm-up: every worker builds its world
        direct_key = keys.queryable("simulator", "sim-0", keys.Topic.ROLLOUT, ns="bench1")

        def direct() -> list[sim_pb2.RolloutResult]:
            return [call(bus, direct_key, r, sim_pb2.RolloutResult, timeout_s=600)[0] for r in reqs]

        measure = {"direct": direct, "pool1": lambda: list(pools["bench1"].map(reqs, timeout=600)),
                   "pool2": lambda: list(pools["bench2"].map(reqs, timeout=600))}
        times: dict[str, list[float]] = {k: [] for k in measure}
        inside: dict[str, list[float]] = {"direct": [], "pool1": []}
        work: dict[str, list[float]] = {"pool1": [], "pool2": []}  # the workers' own seconds per rollout
        order = list(measure)
        for r in range(args.rounds):
            for name in order[r % 3:] + order[: r % 3]:
                t0 = time.perf_counter()
                results = measure[name]()
                dt = time.perf_counter() - t0
                times[name].append(dt)
                if name in inside:
                    inside[name].append(dt / sum(x.wall_time_s for x in results) - 1)
                if name in work:
                    work[name].append(sum(x.wall_time_s for x in results) / len(results))
        st = pools["bench2"].stats()
    finally:
        for p in pools.values():
            p.close()
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(60)
        router.close()

    overhead = [p / d - 1 for p, d in zip(times["pool1"], times["direct"])]
    speedup = [a / b for a, b in zip(times["pool1"], times["pool2"])]
    pool_extra = [p - d for p, d in zip(inside["pool1"], inside["direct"])]
    slowdown = [b / a for a, b in zip(work["pool1"], work["pool2"])]
    busy = [n_ * w / (2 * t) for n_, w, t in zip([args.rollouts] * args.rounds, work["pool2"], times["pool2"])]
    n = args.rollouts
    print(f"\n{n} rollouts of {args.steps} control steps (dressing, {PARAMS}) per measurement; {args.rounds} rounds in rotating order")
    print("\n| measurement | time (median) | rollouts/s | against |\n|---|---|---|---|")
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"| direct calls to one worker | {med['direct']:.2f} s | {n / med['direct']:.3f} | baseline |")
    print(f"| WorkerPool, 1 worker | {med['pool1']:.2f} s | {n / med['pool1']:.3f} | {spread(overhead)} vs direct (goal <= +2%) |")
    print(f"| WorkerPool, 2 workers | {med['pool2']:.2f} s | {n / med['pool2']:.3f} | "
          f"{spread(speedup, '{:.2f}x')} vs 1 worker (goal >= 1.8x) |")
    print("\nOverhead measured inside each run (time of the run / the workers' own rollout time - 1; drift cancels):\n")
    print("| path | overhead |\n|---|---|")
    print(f"| direct calls | {spread(inside['direct'])} |")
    print(f"| WorkerPool, 1 worker | {spread(inside['pool1'])} |")
    print(f"| the pool beyond direct calls | {spread(pool_extra, '{:+.2%}')} (goal <= +2%) |")
    print("\nWhat limits two workers (per round, medians): the speed-up is 2 x (a rollout's time alone / its time with two "
          "running) x the share of the run both workers are busy\n")
    print("| factor | value |\n|---|---|")
    print(f"| a rollout's own time with two running / alone | {spread(slowdown, '{:.3f}x')} |")
    print(f"| share of the 2-worker run both workers are busy | {spread(busy, '{:.1%}')} |")
    print(f"\n2-worker pool: {st.completed} completed, per worker " +
          ", ".join(f"{w.instance} {w.done}" for w in st.workers.values()) + f", re-sent {st.resent}")
    report.emit("rollouts", [
        report.Row(f"{n} dressing rollouts: WorkerPool over 1 worker vs direct calls to it, s", f"{med['pool1']:.2f} s",
                   f"{med['direct']:.2f} s", spread(overhead), "<= +2%", max(overhead) <= 0.02),
        report.Row(f"{n} dressing rollouts: WorkerPool over 2 workers vs over 1, rollouts/s", f"{n / med['pool2']:.3f}",
                   f"{n / med['pool1']:.3f}", spread(speedup, "{:.2f}x"), ">= 1.8x", min(speedup) >= 1.8),
        report.Row("the pool's overhead beyond direct calls, inside each run (run time / the workers' own - 1)",
                   spread(inside["pool1"]), spread(inside["direct"]), spread(pool_extra, "{:+.2%}"), "<= +2%",
                   max(pool_extra) <= 0.02),
    ])


def learner_rounds(pools: dict[str, WorkerPool], rounds: int) -> None:
    import tempfile

    import torch

    from services.learner.run import Run, RunSpec

    torch.set_num_threads(1)

    class Recording(Run):
        """A run that keeps the requests of its latest iteration, for the pool alone to send again."""

        def requests(self, u):
            self.sent = super().requests(u)
            return self.sent

        def _results(self, requests):
            t0 = time.perf_counter()
            out = super()._results(requests)
            self.waited = time.perf_counter() - t0
            return out

    spec = RunSpec(space="pca", budget=50 * (rounds + 1), population=50, workers=1)
    runs: dict[str, Recording] = {}
    ckpt = Path(tempfile.mkdtemp(prefix="valet-bench-"))
    for ns in ("bench1", "bench2"):
        runs[ns] = Recording(spec, pools[ns], checkpoint=ckpt / f"{ns}.ckpt")
        runs[ns].prepare()
        list(pools[ns].map(runs[ns].requests(np.zeros((2, runs[ns].policy.size))), timeout=600))  # warm-up
    times: dict[str, list[float]] = {k: [] for k in ("learner1", "pool1", "learner2", "pool2")}
    inside: dict[str, list[float]] = {"1": [], "2": []}

    def learner(ns: str) -> None:
        t0 = time.perf_counter()
        runs[ns].step()
        dt = time.perf_counter() - t0
        times[f"learner{ns[-1]}"].append(dt)
        inside[ns[-1]].append(dt / runs[ns].waited - 1)  # the learner's own work over its wait on the pool

    def pool_alone(ns: str) -> None:
        reqs = runs[ns].sent  # the latest iteration's 50 requests (before the first: the warm-up's, topped up)
        reqs = (reqs * spec.population)[: spec.population]
        t0 = time.perf_counter()
        list(pools[ns].map(reqs, timeout=600))
        times[f"pool{ns[-1]}"].append(time.perf_counter() - t0)

    steps = [lambda: learner("bench1"), lambda: pool_alone("bench1"), lambda: learner("bench2"), lambda: pool_alone("bench2")]
    for r in range(rounds):
        for k in range(4):
            steps[(r + k) % 4]()
    med = {k: statistics.median(v) for k, v in times.items()}
    n = spec.population
    over1 = [a / b - 1 for a, b in zip(times["learner1"], times["pool1"])]
    over2 = [a / b - 1 for a, b in zip(times["learner2"], times["pool2"])]
    eff = [a / (2 * b) for a, b in zip(times["learner1"], times["learner2"])]
    print(f"\nLearner: one CEM iteration ({n} rollouts, PCA space, 351-step trajectories without cloth) per measurement; "
          f"{rounds} rounds in rotating order")
    print("\n| measurement | time (median) | rollouts/s | against |\n|---|---|---|---|")
    print(f"| WorkerPool alone, 1 worker | {med['pool1']:.2f} s | {n / med['pool1']:.2f} | baseline |")
    print(f"| learner, 1 worker | {med['learner1']:.2f} s | {n / med['learner1']:.2f} | {spread(over1, '{:+.2%}')} vs the pool alone (goal < +2%) |")
    print(f"| WorkerPool alone, 2 workers | {med['pool2']:.2f} s | {n / med['pool2']:.2f} | baseline |")
    print(f"| learner, 2 workers | {med['learner2']:.2f} s | {n / med['learner2']:.2f} | {spread(over2, '{:+.2%}')} vs the pool alone (goal < +2%) |")
    print(f"\nScaling efficiency of the second worker (learner, rate2 / (2 rate1)): {spread(eff, '{:.3f}')} (goal >= 0.9)")
    print("\nThe learner's overhead measured inside each iteration, where drift cancels (its whole iteration over the time "
          "it waited on the pool's replies, minus 1: asking, decoding 50 trajectories, building the requests, telling, "
          "the checkpoint):\n")
    print(f"| 1 worker | {spread(inside['1'], '{:+.2%}')} |\n|---|---|\n| 2 workers | {spread(inside['2'], '{:+.2%}')} |")
    report_rows = []
    for w, workers, over in (("1", "1 worker", over1), ("2", "2 workers", over2)):
        report_rows += [
            report.Row(f"one CEM iteration ({n} rollouts) over {workers}: learner vs the WorkerPool alone, s",
                       f"{med['learner' + w]:.2f} s", f"{med['pool' + w]:.2f} s", spread(over, "{:+.2%}"), "< +2%", max(over) < 0.02),
            report.Row(f"the learner's overhead over {workers}, inside each iteration (its time / its wait on the pool - 1)",
                       spread(inside[w], "{:+.2%}"), "", "", "< +2%", max(inside[w]) < 0.02),
        ]
    report_rows.append(report.Row("scaling efficiency of the learner's second worker, rate2 / (2 rate1)", spread(eff, "{:.3f}"),
                                  "", "", ">= 0.9", min(eff) >= 0.9))
    report.emit("rollouts", report_rows)


if __name__ == "__main__":
    main()
