"""``valet rollout``: rollout requests in (one per seed), results over every live simulator worker out.

    valet rollout [--connect E] --world W (--demonstration | --trajectory FILE) [--param K=V ...]
                  [--seeds A-B] [--out FILE.jsonl]

Runs the rollouts through a :class:`~common.client.WorkerPool` (every live worker busy, a dead
worker's rollouts re-sent), shows a progress bar, prints a results table and writes one JSON line
per rollout: episode id, seed, worker, steps, total reward, success, and ``sha256``, a digest of
the result with its worker and wall-time fields cleared, so that two runs (or two workers) can be
compared. Exit status: 0 when every rollout ran, 1 when one did not (an error reply, no worker),
2 for bad arguments (checked against a live worker's ``info`` before anything runs).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from concurrent.futures import wait
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from common import keys
from common.bus import ZenohBus
from common.client import WorkerPool
from common.messages import sim_pb2
from common.queries import call
from common.service import ServiceError
from common.transport import TransportConfig, TransportError, open_session
from services.simulator.service import parse_assignments


@dataclass(frozen=True)
class RolloutArgs:
    """Run rollouts over every live simulator worker: one per seed; a table, and one JSON line per rollout."""

    world: str
    """World to run (a name the workers serve: dressing, ...)."""
    demonstration: bool = False
    """Run the world's scripted demonstration."""
    trajectory: Path | None = None
    """Actions to run instead: a .npy array (T, A), or a text/CSV file with one row per control step."""
    param: tuple[str, ...] = ()
    """World parameters, NAME=VALUE (e.g. shoulder_inclination_deg=70 cloth_spacing_m=0.04)."""
    seeds: str = "0"
    """Seeds, one rollout each: A-B (inclusive), A, or A,B,C."""
    out: Path | None = None
    """Write one JSON line per rollout here."""
    render: bool = False
    """Render and stream the world's sensors while running (for a recorder)."""
    timeout_s: float = 600.0
    """Longest a rollout may take on its worker, seconds."""
    wait_workers_s: float = 30.0
    """How long to wait for a live worker before giving up, seconds."""
    per_worker: int = 1
    """Rollouts in flight per worker."""
    transport: TransportConfig = TransportConfig()
    """The transport flags of every service (--connect, --listen, --mode, --namespace, --cfg)."""


class ArgumentError(ValueError):
    """A bad argument: exit status 2, one line."""


def parse_seeds(text: str) -> list[int]:
    """``"0-3"`` -> [0, 1, 2, 3]; ``"5"``; ``"1,4,9"``."""
    out: list[int] = []
    try:
        for part in filter(None, (p.strip() for p in text.split(","))):
            lo, sep, hi = part.partition("-")
            a = int(lo)
            b = int(hi) if sep else a
            if a < 0 or b < a:
                raise ValueError
            out.extend(range(a, b + 1))
    except ValueError:
        raise ArgumentError(f"--seeds: expected A-B, A or A,B,C with 0 <= A <= B, got {text!r}") from None
    if not out or len(out) > 100_000:
        raise ArgumentError(f"--seeds: between 1 and 100000 seeds, got {len(out)}")
    return out


def load_trajectory(path: Path) -> np.ndarray:
    """(T, A) float64 actions from a .npy or text/CSV file; ArgumentError naming the problem."""
    try:
        if path.suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        else:
            arr = np.loadtxt(path, delimiter="," if path.suffix == ".csv" else None, ndmin=2)
        arr = np.asarray(arr, dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise ArgumentError(f"--trajectory {path}: {exc}") from None
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise ArgumentError(f"--trajectory {path}: expected rows of actions (T, A), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ArgumentError(f"--trajectory {path}: holds non-finite values")
    return arr


def result_digest(res: sim_pb2.RolloutResult) -> str:
    """SHA-256 of a result with the fields that name where and how fast it ran (worker, wall time) cleared."""
    r = sim_pb2.RolloutResult()
    r.CopyFrom(res)
    r.worker = ""
    r.wall_time_s = 0.0
    return hashlib.sha256(r.SerializeToString(deterministic=True)).hexdigest()


def requests(args: RolloutArgs, seeds: list[int], traj: np.ndarray | None, params: dict[str, float]) -> list[sim_pb2.RolloutRequest]:
    out = []
    for seed in seeds:
        req = sim_pb2.RolloutRequest(world=args.world, seed=seed, params=params, render=args.render,
                                     demonstration=args.demonstration, episode_id=f"{args.world}-{seed}")
        if traj is not None:
            req.trajectory.dof = traj.shape[1]
            req.trajectory.positions.extend(traj.ravel().tolist())
        out.append(req)
    return out


def check_against_worker(bus: ZenohBus, pool: WorkerPool, args: RolloutArgs, traj: np.ndarray | None) -> None:
    """The world and the trajectory's width against what a live worker serves (ArgumentError when wrong)."""
    worker = pool.workers()[0]
    info = call(bus, keys.queryable("simulator", worker, keys.Topic.INFO, ns=args.transport.namespace),
                sim_pb2.InfoRequest(), sim_pb2.WorldInfo, timeout_s=10.0)[0]
    if args.world not in info.worlds:
        raise ArgumentError(f"--world: {worker} serves {', '.join(info.worlds)}, not {args.world!r}")
    spec = info.specs[list(info.worlds).index(args.world)]
    if traj is not None and traj.shape[1] != spec.actions.size:
        raise ArgumentError(f"--trajectory: {args.world} takes {spec.actions.size} values per action, the file has {traj.shape[1]}")
    if args.demonstration and not spec.demonstration:
        raise ArgumentError(f"--demonstration: {args.world} has no scripted demonstration")


def run(args: RolloutArgs, console: Console) -> int:
    if args.demonstration == (args.trajectory is not None):
        raise ArgumentError("give exactly one of --demonstration and --trajectory FILE")
    if args.per_worker < 1 or not args.timeout_s > 0 or args.wait_workers_s < 0:
        raise ArgumentError("--per-worker must be >= 1, --timeout-s > 0 and --wait-workers-s >= 0")
    seeds = parse_seeds(args.seeds)
    try:
        params = parse_assignments(args.param)
    except ValueError as exc:
        raise ArgumentError(f"--param: {exc}") from None
    traj = load_trajectory(args.trajectory) if args.trajectory is not None else None
    try:
        session = open_session(args.transport)
    except TransportError as exc:
        raise ArgumentError(str(exc)) from None
    bus = ZenohBus(session)
    pool = WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult,
                      timeout_s=args.timeout_s, per_worker=args.per_worker, namespace=args.transport.namespace,
                      wait_workers_s=args.wait_workers_s)
    try:
        if not pool.wait_for_workers(1, args.wait_workers_s):
            console.print(f"valet rollout: no live simulator worker within {args.wait_workers_s:g} s", style="red")
            return 1
        check_against_worker(bus, pool, args, traj)
        reqs = requests(args, seeds, traj, params)
        t0 = time.monotonic()
        futures = [pool.submit(r) for r in reqs]
        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=console, transient=False) as progress:
            task = progress.add_task("rollouts", total=len(futures))
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=0.2)
                st = pool.stats()
                progress.update(task, advance=len(done),
                                description=f"rollouts on {len(st.alive)} worker(s), {st.resent} re-sent")
        elapsed = time.monotonic() - t0
        return report(args, reqs, futures, pool, elapsed, console)
    finally:
        pool.close()
        bus.close()


def report(args, reqs, futures, pool: WorkerPool, elapsed: float, console: Console) -> int:
    table = Table(title=f"valet rollout: {args.world}, {len(reqs)} rollout(s)")
    for col in ("episode", "seed", "worker", "steps", "total reward", "success", "wall s", "sha256"):
        table.add_column(col, justify="right" if col in ("seed", "steps", "total reward", "wall s") else "left")
    lines, failed = [], 0
    for req, fut in zip(reqs, futures):
        exc = fut.exception()
        if exc is None:
            res = fut.result()
            digest = result_digest(res)
            lines.append({"episode_id": res.episode_id, "seed": int(res.seed), "worker": res.worker, "steps": int(res.steps),
                          "total_reward": float(res.total_reward), "success": bool(res.success), "sha256": digest,
                          "wall_time_s": float(res.wall_time_s), "attempts": fut.attempts})
            table.add_row(res.episode_id, str(res.seed), res.worker, str(res.steps), f"{res.total_reward:.3f}",
                          "yes" if res.success else "no", f"{res.wall_time_s:.2f}", digest[:12])
        else:
            failed += 1
            code = getattr(exc, "code", type(exc).__name__)
            lines.append({"episode_id": req.episode_id, "seed": int(req.seed), "worker": fut.worker,
                          "error": {"code": code, "message": str(exc)}})
            table.add_row(req.episode_id, str(req.seed), fut.worker or "-", "-", "-", f"[red]{code}[/red]", "-", str(exc)[:40])
    console.print(table)
    st = pool.stats()
    per_worker = ", ".join(f"{w.instance} {w.done}" for w in st.workers.values() if w.done or w.alive)
    console.print(f"{len(reqs) - failed} of {len(reqs)} ran in {elapsed:.1f} s ({(len(reqs) - failed) / max(elapsed, 1e-9):.2f}/s); "
                  f"per worker: {per_worker}; re-sent {st.resent}, late replies dropped {st.late}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("w") as f:
            for line in lines:
                f.write(json.dumps(line) + "\n")
        console.print(f"wrote {args.out}")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(RolloutArgs, args=argv, prog="valet rollout", config=(tyro.conf.OmitArgPrefixes,))
    console = Console(stderr=True)
    try:
        return run(args, console)
    except ArgumentError as exc:
        print(f"valet rollout: {exc}", file=sys.stderr)
        return 2
    except ServiceError as exc:
        print(f"valet rollout: {exc.code}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("valet rollout: interrupted", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
