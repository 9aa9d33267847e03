"""``valet learner rooms``: the seed's experiment (Fujimura & Kaneko 2018, sec. 5) in the rooms world.

    valet learner rooms [--seeds 5] [--budget 300000] [--methods dqn drqn hg-dqn hg-drqn] [--workers 0]
                        [--plot docs/rooms_curves.png] [--rrd out/learner/rooms/curves.rrd]

Flat DQN and DRQN (on the task's reward) and hg-DAgger/DQN and hg-DAgger/DRQN
(``services.learner.hierarchy``) each learn the two-room task for ``--seeds`` seeds within ``--budget``
low-level samples; flat DAgger (the low-level expert labels every visited state) gives the labels baseline.
Each (method, seed) runs in its own process (``--processes`` at a time, one torch thread each), writes its
curve to ``--out`` as it finishes and checkpoints every round, so a killed experiment resumes where it was.
``--workers N`` starts N simulator workers (``deploy/systems/rooms_workers.toml``) that act the hierarchical
agents' episodes (Ape-X actors); the curve is the same as with in-process acting.

The table (Markdown, to the terminal and ``--out``/table.md): goal success rate and external reward over the
last 100 episodes at the budget (mean +- std over seeds), the samples at which the trailing-100 success first
reached 90 %, the high-level labels aggregated by then, and the share of the last 100 episodes that reached
each subgoal. The flat agents are the subgoal learners' own (``HgConfig(flat=True)``: the same DQN/DRQN, 10-step
returns, exploration and actors) on the task's reward, so that only the hierarchy differs.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import multiprocessing
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

REPO = Path(__file__).resolve().parents[2]
OUT = REPO / "out" / "learner" / "rooms"
SYSTEM = REPO / "deploy" / "systems" / "rooms_workers.toml"
METHODS = ("dqn", "drqn", "hg-dqn", "hg-drqn")
TARGET = 0.9
WINDOW = 100


@dataclass
class RoomsArgs:
    """The seed's comparison in the rooms world: flat DQN/DRQN against hg-DAgger/DQN and hg-DAgger/DRQN."""

    methods: tuple[str, ...] = (*METHODS, "dagger")
    """what to run: dqn, drqn, hg-dqn, hg-drqn and dagger (flat DAgger, the labels baseline)"""
    seeds: int = 5
    budget: int = 300_000
    """low-level samples (environment steps) a run may use"""
    report: bool = False
    """run nothing: the table and figure of the results already in --out"""
    dagger_iterations: int = 20
    processes: int = 2
    """runs at a time (one process each)"""
    workers: int = 0
    """simulator workers acting the hierarchical agents' episodes (0: they act in the run's process)"""
    out: Path = OUT
    plot: Path | None = None
    """write the curves' figure here (PNG)"""
    rrd: Path | None = None
    """stream the curves into this Rerun recording (.rrd) as the runs finish"""
    obs_mode: str = "symbolic"
    world_params: tuple[str, ...] = ("randomize_layout=0", "randomize_start=0")
    """rooms world parameters, NAME=VALUE (default: the seed's map, its fixed layout and start)"""


def make_env(obs_mode: str = "symbolic", params: dict[str, float] | None = None):
    from services.simulator.rooms.gym_env import RoomsEnv
    from services.simulator.rooms.params import RoomsParams

    return RoomsEnv(params=RoomsParams(**(params or {})), obs_mode=obs_mode)


def run_one(method: str, seed: int, args: dict, *, progress: bool = False, on_episode=None) -> dict:
    """One (method, seed) run (in its own process when the experiment runs it); its curve as plain data.

    ``on_episode(samples, external_return, success, labels)`` follows the run episode by episode (the Rerun
    stream); ``progress`` shows a progress bar of the low-level samples."""
    import torch

    torch.set_num_threads(1)
    from services.learner import hierarchy

    out = Path(args["out"])
    ckpt = out / "checkpoints" / f"{method}-s{seed}-b{args['budget']}.pkl"
    ckpt.parent.mkdir(parents=True, exist_ok=True)
    params = args["world_params"]
    t0 = time.perf_counter()
    flat = not method.startswith("hg-")
    actors, close = None, lambda: None
    if args["workers"]:
        actors, close = _worker_actors(args["workers"], params, args["obs_mode"])
    bar = _bar(method, args["budget"]) if progress else None
    env = (lambda: hierarchy.FlatTask(make_env(args["obs_mode"], params))) if flat else (lambda: make_env(args["obs_mode"], params))
    low = hierarchy.SUBGOAL_DQN if method.endswith("dqn") and not method.endswith("drqn") else hierarchy.SUBGOAL_DRQN
    if flat:  # one learner explores for the whole task: a sixth of the budget (rl-baselines3-zoo's 16 %)
        low = dataclasses.replace(low, exploration_steps=max(low.exploration_steps, args["budget"] // 6))
    config = hierarchy.HgConfig(low=method.removeprefix("hg-"), flat=flat, segment_steps=1_000_000 if flat else 200,
                                low_config=low)
    try:
        agent = hierarchy.HgDaggerQ(env, seed=seed, config=config, actors=actors)
        report = None if on_episode is None else (
            lambda ep, hg: on_episode(hg.samples, ep.external_return, ep.success, hg.labels))
        curve = agent.run(args["budget"], checkpoint=ckpt, checkpoint_every=args.get("checkpoint_every", 25_000),
                          on_episode=report,
                          progress=None if bar is None else (lambda n: bar[0].update(bar[1], completed=n)))
    finally:
        if bar is not None:
            bar[0].stop()
        close()
    result = {"steps": curve.steps, "returns": curve.returns, "success": curve.success, "labels": curve.labels,
              "subgoals": [list(s) for s in curve.subgoals], "segments": agent.goal_stats.tolist()}
    result.update(method=method, seed=seed, wall_s=time.perf_counter() - t0, budget=args["budget"])
    return result


def _bar(name: str, total: int):
    bar = Progress(TextColumn(name), BarColumn(), MofNCompleteColumn(), TextColumn("low-level samples"),
                   TimeElapsedColumn())
    bar.start()
    return bar, bar.add_task(name, total=total)


def _worker_actors(n: int, params: dict[str, float], obs_mode: str):
    from deploy.launch import system_workers
    from services.learner.actors import WorkerActors

    ctx = system_workers(SYSTEM, n)
    pool = ctx.__enter__()
    return WorkerActors(pool, params=params, observation=obs_mode), lambda: ctx.__exit__(None, None, None)


def run_dagger(seed: int, args: dict) -> dict:
    import torch

    torch.set_num_threads(1)
    from services.learner import hierarchy
    from services.simulator.rooms import tasks

    expert = tasks.Expert()
    t0 = time.perf_counter()
    res = hierarchy.flat_dagger(lambda: make_env(args["obs_mode"], args["world_params"]),
                                lambda env, g: expert.action(env.unwrapped.core, g), seed=seed,
                                iterations=args["dagger_iterations"], target=TARGET, eval_episodes=10)
    return dict(res, method="dagger", seed=seed, wall_s=time.perf_counter() - t0)


# ---------------------------------------------------------------------- summary
def first_reach(result: dict, target: float = TARGET, window: int = WINDOW) -> tuple[int | None, int | None]:
    """(samples, labels) when the trailing-``window`` success first reached ``target`` (None, None: never)."""
    s = np.asarray(result["success"], dtype=np.float64)
    if len(s) < window:
        return None, None
    trail = np.convolve(s, np.ones(window) / window, mode="valid")
    hit = np.flatnonzero(trail >= target - 1e-12)
    if not hit.size:
        return None, None
    i = int(hit[0]) + window - 1
    return int(result["steps"][i]), int(result["labels"][i])


def _ms(values: list[float], fmt: str = "{:.2f}") -> str:
    if not values:
        return "n/a"
    a = np.asarray(values, dtype=np.float64)
    return f"{fmt.format(a.mean())} +- {fmt.format(a.std())}"


def table(results: list[dict], dagger: list[dict], subgoals: tuple[str, ...]) -> str:
    rows = ["| method | seeds | success (last 100) | external reward (last 100) | expert labels | reached 90 % | "
            "samples to 90 % | labels to 90 % | " + " | ".join(f"{g} (last 100)" for g in subgoals) + " |",
            "|---|---|---|---|---|---|---|---|" + "---|" * len(subgoals)]
    for m in METHODS:
        rs = [r for r in results if r["method"] == m]
        if not rs:
            continue
        succ = [float(np.mean(r["success"][-WINDOW:])) for r in rs]
        ret = [float(np.mean(r["returns"][-WINDOW:])) for r in rs]
        reach = [first_reach(r) for r in rs]
        hit = [x for x in reach if x[0] is not None]
        sub = np.asarray([np.mean(np.asarray(r["subgoals"][-WINDOW:], dtype=np.float64), axis=0) for r in rs])
        subs = [_ms(sub[:, g].tolist()) for g in range(len(subgoals))]
        hg = m.startswith("hg-")
        labels = _ms([r["labels"][-1] for r in rs], "{:.0f}") if hg else "none"
        labels_hit = _ms([h[1] for h in hit], "{:.0f}") if hg else "none"
        rows.append(f"| {m} | {len(rs)} | {_ms(succ)} | {_ms(ret)} | {labels} | {len(hit)}/{len(rs)} | "
                    f"{_ms([h[0] for h in hit], '{:.0f}')} | {labels_hit} | " + " | ".join(subs) + " |")
    if dagger:
        reached = [d for d in dagger if d["success_rate"] and d["success_rate"][-1] >= TARGET]
        rows.append(f"| flat DAgger (low-level labels, every visited state) | {len(dagger)} | last evaluation: "
                    f"{_ms([d['success_rate'][-1] for d in dagger])} | | {_ms([d['labels'][-1] for d in dagger], '{:.0f}')} | "
                    f"{len(reached)}/{len(dagger)} | | {_ms([d['labels'][-1] for d in reached], '{:.0f}')} |"
                    + " |" * len(subgoals))
    return "\n".join(rows)


def plot(results: list[dict], path: Path, budget: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.linspace(0, budget, 61)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for m in METHODS:
        rs = [r for r in results if r["method"] == m]
        if not rs:
            continue
        for ax, key in zip(axes, ("success", "returns")):
            ys = []
            for r in rs:
                v = np.asarray(r[key], dtype=np.float64)
                trail = np.array([v[max(0, i - WINDOW + 1):i + 1].mean() for i in range(len(v))]) if len(v) else v
                ys.append(np.interp(grid, r["steps"], trail, left=np.nan) if len(v) else np.full_like(grid, np.nan))
            y = np.asarray(ys)
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # before a run's first episode: no value yet
                mean, std = np.nanmean(y, axis=0), np.nanstd(y, axis=0)
            ax.plot(grid, mean, label=m)
            ax.fill_between(grid, mean - std, mean + std, alpha=0.2)
    axes[0].set(xlabel="low-level samples", ylabel=f"goal success (trailing {WINDOW})", ylim=(-0.05, 1.05))
    axes[1].set(xlabel="low-level samples", ylabel=f"external reward (trailing {WINDOW})")
    axes[0].legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _stream(rec, result: dict) -> None:
    import rerun as rr

    base = f"rooms/{result['method']}/s{result['seed']}"
    steps = np.asarray(result["steps"], dtype=np.int64)
    if not len(steps):
        return
    success = np.asarray(result["success"], dtype=np.float64)
    trail = np.array([success[max(0, i - WINDOW + 1):i + 1].mean() for i in range(len(success))])
    for name, values in (("return", np.asarray(result["returns"], dtype=np.float64)), ("success", trail),
                         ("labels", np.asarray(result["labels"], dtype=np.float64))):
        rec.send_columns(f"{base}/{name}", indexes=[rr.TimeColumn("low_level_samples", sequence=steps)],
                         columns=rr.Scalars.columns(scalars=values))


def main(args: RoomsArgs, console: Console) -> dict:
    from services.simulator.rooms.tasks import SUBGOALS
    from services.simulator.service import parse_assignments

    bad = [m for m in args.methods if m not in (*METHODS, "dagger")]
    if bad:
        raise ValueError(f"methods: unknown {bad} (known: {', '.join(METHODS)}, dagger)")
    if args.seeds < 1 or args.budget < 1:
        raise ValueError("seeds and budget must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    plain = {"out": str(args.out), "budget": args.budget, "workers": args.workers, "obs_mode": args.obs_mode,
             "world_params": parse_assignments(args.world_params), "dagger_iterations": args.dagger_iterations}
    todo = [(m, s) for s in range(args.seeds) for m in args.methods]
    results: list[dict] = []
    rec = None
    if args.rrd:
        import rerun as rr

        rec = rr.RecordingStream("valet-rooms")
        args.rrd.parent.mkdir(parents=True, exist_ok=True)
        rec.set_sinks(rr.FileSink(str(args.rrd)))

    def path(m: str, s: int) -> Path:  # flat DAgger runs its iterations whatever the budget
        return args.out / (f"{m}-s{s}.json" if m == "dagger" else f"{m}-s{s}-b{args.budget}.json")

    ctx = multiprocessing.get_context("spawn")
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console) as bar, \
            concurrent.futures.ProcessPoolExecutor(max_workers=args.processes, mp_context=ctx) as pool:
        task = bar.add_task("rooms runs", total=len(todo))
        futures = {}
        for m, s in todo:
            if path(m, s).exists():
                results.append(json.loads(path(m, s).read_text()))
                bar.advance(task)
                continue
            if args.report:
                continue
            fut = pool.submit(run_dagger, s, plain) if m == "dagger" else pool.submit(run_one, m, s, plain)
            futures[fut] = (m, s)
        for fut in concurrent.futures.as_completed(futures):
            m, s = futures[fut]
            r = fut.result()
            path(m, s).write_text(json.dumps(r))
            results.append(r)
            bar.advance(task)
            console.log(f"{m} seed {s}: {r.get('wall_s', 0):.0f} s")
            if rec is not None and m != "dagger":
                _stream(rec, r)
    flat = [r for r in results if r["method"] != "dagger"]
    dagger = [r for r in results if r["method"] == "dagger"]
    md = table(flat, dagger, SUBGOALS)
    (args.out / "table.md").write_text(md + "\n")
    console.print(md, soft_wrap=True, markup=False)
    if args.plot:
        plot(flat, args.plot, args.budget)
    if rec is not None:
        rec.flush()
    return {"results": flat, "dagger": dagger, "table": md}


@dataclass
class RlArgs:
    """One learning run in the rooms world: a progress bar, the curve streamed to Rerun, a checkpoint that resumes."""

    method: str = "hg-dqn"
    """dqn, drqn, hg-dqn or hg-drqn"""
    seed: int = 0
    budget: int = 300_000
    """low-level samples"""
    workers: int = 0
    """simulator workers acting the hierarchical agents' episodes (0: in this process)"""
    out: Path = OUT
    """the curve (JSON) and the checkpoint (checkpoints/) go here; a run whose checkpoint exists resumes"""
    checkpoint_every: int = 25_000
    """low-level samples between checkpoints"""
    rrd: Path | None = None
    """stream the curve into this Rerun recording"""
    connect: str = ""
    """stream the curve to this Rerun viewer (its gRPC address, e.g. rerun+http://127.0.0.1:9876/proxy)"""
    obs_mode: str = "symbolic"
    world_params: tuple[str, ...] = ("randomize_layout=0", "randomize_start=0")
    """rooms world parameters, NAME=VALUE (default: the seed's map, its fixed layout and start)"""


def rl_main(args: RlArgs, console: Console) -> dict:
    import rerun as rr

    from services.simulator.service import parse_assignments

    if args.method not in METHODS:
        raise ValueError(f"method: unknown {args.method!r} (known: {', '.join(METHODS)})")
    if args.budget < 1:
        raise ValueError(f"budget: must be >= 1, got {args.budget}")
    args.out.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("valet-rooms")
    sinks = ([rr.FileSink(str(args.rrd))] if args.rrd else []) + ([rr.GrpcSink(args.connect)] if args.connect else [])
    if sinks:
        rec.set_sinks(*sinks)
    base = f"rooms/{args.method}/s{args.seed}"
    window: list[bool] = []

    def stream(samples: int, ret: float, success: bool, labels: int) -> None:
        window.append(success)
        rec.set_time("low_level_samples", sequence=samples)
        rec.log(f"{base}/return", rr.Scalars(ret))
        rec.log(f"{base}/success", rr.Scalars(float(np.mean(window[-WINDOW:]))))
        rec.log(f"{base}/labels", rr.Scalars(float(labels)))

    if args.checkpoint_every < 1:
        raise ValueError(f"checkpoint_every: must be >= 1, got {args.checkpoint_every}")
    plain = {"out": str(args.out), "budget": args.budget, "workers": args.workers, "obs_mode": args.obs_mode,
             "world_params": parse_assignments(args.world_params), "checkpoint_every": args.checkpoint_every}
    r = run_one(args.method, args.seed, plain, progress=True, on_episode=stream if sinks else None)
    path = args.out / f"{args.method}-s{args.seed}-b{args.budget}.json"
    path.write_text(json.dumps(r))
    rec.flush()
    samples, labels = first_reach(r)
    console.print(f"{args.method} seed {args.seed}: {len(r['returns'])} episodes, success (last {WINDOW}) "
                  f"{np.mean(r['success'][-WINDOW:]):.2f}, external reward (last {WINDOW}) {np.mean(r['returns'][-WINDOW:]):.2f}, "
                  + (f"90 % reached at {samples} samples with {labels} labels" if samples is not None else "90 % not reached")
                  + f"; curve: {path}")
    return r


def cli(argv: list[str], console: Console) -> None:
    main(tyro.cli(RoomsArgs, args=argv, prog="valet learner rooms"), console)


def rl_cli(argv: list[str], console: Console) -> None:
    rl_main(tyro.cli(RlArgs, args=argv, prog="valet learner rl"), console)
