"""The seed's two results in simulation (Koganti et al., NIPS 2016 workshop, slides 13-14), each a command:

    valet learner reconstruction [--plot docs/learner_reconstruction.png]
    valet learner curves [--seeds 5] [--budget 1000] [--plot docs/learner_curves.png]

Both start the system ``deploy/systems/learner_workers.toml`` (a router and two simulator workers) and get
every demonstration and rollout from its workers through a WorkerPool.

1. ``reconstruction``: PCA, GP-LVM and Bayesian GP-LVM (``--latent-dims``, each) trained on the
   demonstrations of three postures, tested on the fourth's: the RMS error (radians) of its 351 joint vectors
   encoded and decoded, for each held-out posture.
2. ``curves``: CEM (50 rollouts an iteration, 5 elites) with the via-point reward of the target posture in
   joint space, in the PCA space and in the Bayesian GP-LVM space, ``--seeds`` seeds each, the same budget:
   best reward against rollouts (mean and std over seeds) and the rollouts each needs to reach
   ``--target-reward``. Then each space's learned policy (seed 0's best) runs with cloth physics on the
   four postures, started from each posture's own start pose (the DMP's x0), beside the scripted
   demonstration: dressing success.

Results go to ``--out`` (JSON, written as they come); tables to the terminal (Markdown).
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import tyro
from rich.console import Console

from common.client import WorkerPool
from common.messages import sim_pb2
from services.learner import rooms_experiment
from services.learner.latent import GPLVM, PCA, BayesianGPLVM, reconstruction_rms
from services.learner.policy import DEMO_STRIDE
from services.learner.run import CLOTH_PARAMS, WORLD, Run, RunSpec, fetch_demonstrations, trajectory_message
from services.simulator.dressing.params import LEARNER_SHOULDER_DEG

REPO = Path(__file__).resolve().parents[2]
SYSTEM = REPO / "deploy" / "systems" / "learner_workers.toml"
OUT = REPO / "out" / "learner" / "experiments"


def worker_pool(system_file: Path, workers: int):
    """Start ``system_file`` (it must run simulator workers) and yield a pool over its workers; stop it after."""
    from deploy.launch import system_workers  # the launcher pulls in deploy's graph; only these commands need it

    return system_workers(system_file, workers)


# ---------------------------------------------------------------------- 1. reconstruction
MODELS = ("pca", "gplvm", "bgplvm")


def reconstruction_table(demos: dict[float, np.ndarray], latent_dims: tuple[int, ...]) -> dict:
    """RMS reconstruction error (radians) of each model and latent dimension on each held-out posture's demonstration."""
    rows: dict[str, dict] = {}
    for held in sorted(demos):
        train = np.concatenate([demos[p][::DEMO_STRIDE] for p in sorted(demos) if p != held])
        test = demos[held]
        row = rows.setdefault(f"{held:g}", {})
        for q in latent_dims:
            for name in MODELS:
                t0 = time.perf_counter()
                model = {"pca": lambda: PCA(q), "gplvm": lambda: GPLVM(q), "bgplvm": lambda: BayesianGPLVM(q, 30)}[name]().fit(train)
                fit_s = time.perf_counter() - t0
                cell = {"rms_rad": reconstruction_rms(model, test), "train_rms_rad": reconstruction_rms(model, train),
                        "fit_s": fit_s}
                if name == "bgplvm":
                    cell["relevance"] = np.asarray(model.relevance()).tolist()
                row[f"{name}/{q}"] = cell
                print(f"held-out {held:g} deg, {name} q={q}: test RMS {cell['rms_rad']:.5f} rad (fit {fit_s:.1f} s)", flush=True)
    n_train = sum(len(d[::DEMO_STRIDE]) for p, d in demos.items() if p != min(demos))
    return {"latent_dims": list(latent_dims), "train_points": int(n_train), "test_points": int(len(next(iter(demos.values())))),
            "held_out": rows}


def print_reconstruction(result: dict, console: Console) -> None:
    dims = result["latent_dims"]
    console.print(f"\nReconstruction RMS error, radians: latent spaces trained on the other three postures' demonstrations "
                  f"({result['train_points']} joint vectors, every {DEMO_STRIDE}rd sample), tested on all "
                  f"{result['test_points']} of the held-out one\n")
    head = " | ".join(f"{label} {q}-D" for q in dims for label in ("PCA", "GP-LVM", "BGPLVM"))
    console.print(f"| held-out posture | {head} |\n|---|" + "---|" * (3 * len(dims)))
    cells = [f"{m}/{q}" for q in dims for m in MODELS]
    for held, row in list(result["held_out"].items()) + [("mean", None)]:
        vals = [row[c]["rms_rad"] if row else float(np.mean([r[c]["rms_rad"] for r in result["held_out"].values()]))
                for c in cells]
        shown = []
        for k in range(0, len(vals), 3):
            low = int(np.argmin(vals[k:k + 3]))
            shown += [f"**{v:.5f}**" if j == low else f"{v:.5f}" for j, v in enumerate(vals[k:k + 3])]
        console.print(f"| {held}{' deg' if row else ''} | " + " | ".join(shown) + " |")


def plot_reconstruction(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    held = list(result["held_out"])
    dims = result["latent_dims"]
    fig, axes = plt.subplots(1, len(dims), figsize=(4.2 * len(dims), 3.6), squeeze=False)
    x = np.arange(len(held))
    for ax, q in zip(axes[0], dims):
        for k, (m, label) in enumerate(zip(MODELS, ("PCA", "GP-LVM", "BGPLVM"))):
            ax.bar(x + (k - 1) * 0.27, [1e3 * result["held_out"][h][f"{m}/{q}"]["rms_rad"] for h in held], 0.27, label=label)
        ax.set_xticks(x, [f"{h}" for h in held])
        ax.set_xlabel("held-out shoulder inclination (deg)")
        ax.set_ylabel("reconstruction RMS error (mrad)")
        ax.set_yscale("log")
        ax.set_title(f"{q}-D latent spaces")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------- 2. learning curves
def rollouts_to_reach(history: list[dict], target: float) -> int | None:
    for h in history:
        if h["best_so_far"] >= target:
            return int(h["rollouts"])
    return None


def success_table(runs: dict[str, Run], pool: WorkerPool, postures: tuple[float, ...], demos: dict[float, np.ndarray]) -> dict:
    """Each space's learned policy with cloth on each posture (from that posture's start pose), and the demonstration."""
    reqs, labels = [], []
    for space, run in runs.items():
        for p in postures:
            traj = run.best_trajectory(start_pose=demos[p][0])
            reqs.append(sim_pb2.RolloutRequest(world=WORLD, seed=0, params={"shoulder_inclination_deg": p, **CLOTH_PARAMS},
                                               trajectory=trajectory_message(traj), episode_id=f"success/{space}/{p:g}"))
            labels.append((space, p))
    for p in postures:
        reqs.append(sim_pb2.RolloutRequest(world=WORLD, seed=0, demonstration=True, episode_id=f"success/demo/{p:g}",
                                           params={"shoulder_inclination_deg": p, **CLOTH_PARAMS}))
        labels.append(("demonstration", p))
    out: dict[str, dict] = {}
    for (space, p), res in zip(labels, pool.map(reqs, timeout=1800.0)):
        out.setdefault(space, {})[f"{p:g}"] = {"success": bool(res.success),
                                              **{k: float(v) for k, v in res.metrics.items() if k.startswith("success/")}}
    return out


def print_curves(result: dict, console: Console) -> None:
    target = result["target_reward"]
    console.print(f"\nCEM ({result['population']} rollouts an iteration, {result['elites']} elites), via-point reward of the "
                  f"{result['target_posture_deg']:g} deg posture, {result['budget']} rollouts, {len(result['seeds'])} seeds; "
                  f"latent spaces from the {', '.join(f'{p:g}' for p in result['demo_postures_deg'])} deg demonstrations\n")
    console.print(f"| space | searched dims | parameters | initial reward | best reward after the budget: median (range) | "
                  f"rollouts to reach {target:g}: median (range) |\n|---|---|---|---|---|---|")
    for space, runs in result["spaces"].items():
        finals = [r["history"][-1]["best_so_far"] for r in runs]
        reach = [rollouts_to_reach(r["history"], target) for r in runs]
        got = [x for x in reach if x is not None]
        if len(got) == len(reach):
            reach_s = f"{statistics.median(got):.0f} ({min(got)} to {max(got)})"
        elif got:
            reach_s = f"{len(got)} of {len(reach)} seeds reached it ({min(got)} to {max(got)}); the others not within the budget"
        else:
            reach_s = f"not reached by any seed within {result['budget']}"
        console.print(f"| {space} | {runs[0]['dims']} | {runs[0]['parameters']} | {statistics.median(r['initial_reward'] for r in runs):.2f} | "
                      f"{statistics.median(finals):.3f} ({min(finals):.3f} to {max(finals):.3f}) | {reach_s} |")
    if result.get("success"):
        postures = list(next(iter(result["success"].values())))
        console.print("\nDressing success with cloth physics (each space's seed-0 policy, started from each posture's start pose)\n")
        console.print("| policy | " + " | ".join(f"{p} deg" for p in postures) + " |\n|---|" + "---|" * len(postures))
        for space, row in result["success"].items():
            cells = []
            for p in postures:
                r = row[p]
                parts = [k.split("/")[1] for k in ("success/collar", "success/left_sleeve", "success/right_sleeve") if r.get(k, 0) > 0.5]
                cells.append("dressed" if r["success"] else f"not dressed ({', '.join(parts) or 'no part'} on)")
            console.print(f"| {space} | " + " | ".join(cells) + " |")


def plot_curves(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for space, runs in result["spaces"].items():
        x = np.array([h["rollouts"] for h in runs[0]["history"]])
        n = min(len(r["history"]) for r in runs)
        ys = np.array([[h["best_so_far"] for h in r["history"][:n]] for r in runs])
        mean, std = ys.mean(axis=0), ys.std(axis=0)
        label = {"joint": "joint space (14-D)", "pca": "PCA latent space", "bgplvm": "BGPLVM latent space",
                 "gplvm": "GP-LVM latent space"}[space]
        ax.plot(x[:n], mean, label=f"{label}, {runs[0]['parameters']} parameters")
        ax.fill_between(x[:n], mean - std, mean + std, alpha=0.25)
    ax.axhline(result["target_reward"], color="grey", ls="--", lw=1, label=f"reward {result['target_reward']:g}")
    ax.set_xlabel("rollouts")
    ax.set_ylabel("best via-point reward (rad$^2$, negated)")
    ax.set_ylim(bottom=max(ax.get_ylim()[0], -12))
    ax.set_title(f"CEM, mean $\\pm$ std over {len(result['seeds'])} seeds")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------- commands
@dataclass
class ReconstructionArgs:
    """Reconstruction error of PCA, GP-LVM and BGPLVM on held-out postures (the seed's slide 13)."""

    latent_dims: tuple[int, ...] = (1, 3)
    system: Path = SYSTEM
    out: Path = OUT / "reconstruction.json"
    plot: Path | None = None
    """write the figure here (PNG)"""


@dataclass
class CurvesArgs:
    """CEM learning curves in joint, PCA and BGPLVM spaces, then dressing success with cloth (the seed's slide 14)."""

    seeds: int = 5
    budget: int = 1000
    spaces: tuple[str, ...] = ("joint", "pca", "bgplvm")
    target_posture_deg: float = 75.0
    target_reward: float = -1.0
    """the fixed reward whose rollouts-to-reach the table gives"""
    success: bool = True
    """run the learned policies with cloth on the four postures"""
    system: Path = SYSTEM
    workers: int = 2
    out: Path = OUT / "curves.json"
    plot: Path | None = None


def reconstruction_main(args: ReconstructionArgs, console: Console) -> dict:
    with worker_pool(args.system, 1) as pool:
        demos = fetch_demonstrations(pool, LEARNER_SHOULDER_DEG, name="reconstruction")
    if not args.latent_dims or not all(1 <= q <= 13 for q in args.latent_dims):
        raise ValueError(f"--latent-dims: each must lie in [1, 13], got {args.latent_dims}")
    result = reconstruction_table(demos, tuple(args.latent_dims))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print_reconstruction(result, console)
    if args.plot:
        plot_reconstruction(result, args.plot)
    return result


def curves_main(args: CurvesArgs, console: Console) -> dict:
    base = RunSpec(budget=args.budget, workers=args.workers, target_posture_deg=args.target_posture_deg)
    result = {"budget": args.budget, "seeds": list(range(args.seeds)), "target_reward": args.target_reward,
              "target_posture_deg": args.target_posture_deg, "demo_postures_deg": list(base.demo_postures_deg),
              "population": base.population, "elites": base.elites, "spaces": {}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cache: dict = {}
    seed0: dict[str, Run] = {}
    with worker_pool(args.system, args.workers) as pool:
        for space in args.spaces:
            for seed in range(args.seeds):
                spec = dataclasses.replace(base, space=space, seed=seed)
                t0 = time.monotonic()
                run = Run(spec, pool, space_cache=cache)
                run.prepare()
                initial = float(run.evaluate(np.zeros(run.policy.size))[0])
                run.run()
                console.print(f"{spec.name}: best {run.best_reward:.3f} after {run.rollouts} rollouts "
                              f"({time.monotonic() - t0:.0f} s, initial {initial:.3f})")
                result["spaces"].setdefault(space, []).append({
                    "seed": seed, "dims": run.policy.space.dims, "parameters": run.policy.size, "initial_reward": initial,
                    "history": [dataclasses.asdict(h) for h in run.history]})
                args.out.write_text(json.dumps(result, indent=1) + "\n")
                if seed == 0:
                    seed0[space] = run
        if args.success:
            demos = next(iter(seed0.values())).demos
            missing = [p for p in LEARNER_SHOULDER_DEG if p not in demos]
            demos.update(fetch_demonstrations(pool, missing, name="success") if missing else {})
            result["success"] = success_table(seed0, pool, LEARNER_SHOULDER_DEG, demos)
            args.out.write_text(json.dumps(result, indent=1) + "\n")
    print_curves(result, console)
    if args.plot:
        plot_curves(result, args.plot)
    return result


def main(argv: list[str]) -> int:
    torch.set_num_threads(1)  # one thread: the workers use the other cores (and two threads contend on two cores)
    console = Console()
    if not argv or argv[0] not in ("reconstruction", "curves", "rooms", "rl"):
        console.print("usage: valet learner reconstruction|curves|rooms|rl [flags] (--help for each)")
        return 2
    cmd, rest = argv[0], argv[1:]
    try:
        if cmd == "rooms":
            rooms_experiment.cli(rest, console)
        elif cmd == "rl":
            rooms_experiment.rl_cli(rest, console)
        elif cmd == "reconstruction":
            reconstruction_main(tyro.cli(ReconstructionArgs, args=rest, prog="valet learner reconstruction"), console)
        else:
            curves_main(tyro.cli(CurvesArgs, args=rest, prog="valet learner curves"), console)
    except (ValueError, RuntimeError) as exc:
        console.print(f"[red]valet learner {cmd}: {exc}[/red]")
        return 1
    return 0

