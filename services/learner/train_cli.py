"""``valet train``: start a policy-search run on a live learner and follow it with a progress bar.

    valet train [--connect tcp/127.0.0.1:7447] [--algorithm cem] [--space bgplvm] [--reward via_points]
                [--budget 1000] [--seed 0] [--workers 2] [--run NAME] [--resume]

The learner (``valet learner`` or a system that runs one: ``deploy/systems/learner.toml``) gets the workers'
demonstrations, fits the space and iterates; this command shows each iteration's rewards from the learner's
``progress`` stream and ends with the learned policy (written by the learner to its checkpoint directory).
Ctrl-C leaves the run going; ``--resume`` with the same flags continues a run whose learner was stopped.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field

import tyro
import zenoh
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from common import keys, messages
from common.bus import ZenohBus
from common.errors import ServiceError
from common.messages import learner_pb2
from common.queries import call
from common.transport import TransportConfig, TransportError, open_session


@dataclass
class TrainArgs:
    """Start a run on a live learner and follow it."""

    algorithm: str = "cem"
    """cem, fd (finite-difference policy gradient) or cmaes"""
    space: str = "bgplvm"
    """joint, pca, gplvm or bgplvm"""
    reward: str = "via_points"
    """via_points (no cloth) or topology (cloth physics)"""
    budget: int = 0
    """rollouts (0: the learner's default)"""
    seed: int = 0
    workers: int = 0
    """live workers to wait for (0: the learner's default)"""
    target_posture_deg: float = 0.0
    population: int = 0
    """rollouts an iteration (0: the learner's default, 50)"""
    latent_dim: int = 0
    run: str = ""
    resume: bool = False
    learner: str = ""
    """instance to ask ("": the first live one)"""
    timeout_s: float = 3600.0
    """give up following after this long (the run goes on)"""
    transport: TransportConfig = field(default_factory=lambda: TransportConfig(mode="peer", connect=("tcp/127.0.0.1:7447",)))


def _learner(bus: ZenohBus, ns: str, wanted: str, timeout_s: float = 15.0) -> str:
    """The instance to ask: ``wanted``, or the first live learner, once its liveliness token is seen."""
    live: set[str] = set()
    seen = threading.Event()

    def on_token(key: str, alive: bool) -> None:
        (live.add if alive else live.discard)(keys.parse(key).instance)
        seen.set()

    handle = bus.watch_alive(keys.any_alive("learner", ns=ns), on_token)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            now = sorted(live)
            if (wanted in now) if wanted else now:
                return wanted or now[0]
            seen.wait(0.2)
            seen.clear()
    finally:
        bus.undeclare(handle)
    raise ServiceError("unavailable", f"no live learner{' ' + wanted if wanted else ''} within {timeout_s:g} s")


def follow(args: TrainArgs, console: Console) -> int:
    ns = args.transport.namespace
    bus = ZenohBus(open_session(args.transport))
    try:
        inst = _learner(bus, ns, args.learner)
        req = learner_pb2.PolicyTrainRequest(algorithm=args.algorithm, space=args.space, reward=args.reward, budget=args.budget,
                                             seed=args.seed, workers=args.workers, target_posture_deg=args.target_posture_deg,
                                             population=args.population, latent_dim=args.latent_dim, run=args.run,
                                             resume=args.resume)
        progress_msgs: list[learner_pb2.LearningProgress] = []
        policies: list[learner_pb2.LearnedPolicy] = []
        lock = threading.Lock()

        def on_progress(sample) -> None:
            msg = messages.decode(sample.payload, sample.encoding, learner_pb2.LearningProgress)
            with lock:
                progress_msgs.append(msg)

        def on_policy(sample) -> None:
            msg = messages.decode(sample.payload, sample.encoding, learner_pb2.LearnedPolicy)
            with lock:
                policies.append(msg)

        bus.subscribe(keys.stream("learner", inst, keys.Topic.PROGRESS, ns=ns), on_progress)
        bus.subscribe(keys.stream("learner", inst, keys.Topic.POLICY, ns=ns), on_policy)
        console.print(f"asking learner {inst}: demonstrations from the workers, then the {args.space} space ...")
        reply = call(bus, keys.queryable("learner", inst, keys.Topic.TRAIN, ns=ns), req, learner_pb2.PolicyTrainReply,
                     timeout_s=600.0)[0]
        console.print(f"run {reply.run}: {reply.parameters} parameters, {reply.iterations} iterations"
                      + (f", resumed after {reply.iteration}" if reply.resumed else "") + f"; checkpoint {reply.checkpoint}")
        status_key = keys.queryable("learner", inst, keys.Topic.STATUS, ns=ns)
        deadline = time.monotonic() + args.timeout_s
        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=console, transient=False) as bar:
            task = bar.add_task("iterations", total=reply.iterations, completed=reply.iteration)
            while time.monotonic() < deadline:
                with lock:
                    mine = [p for p in progress_msgs if p.run == reply.run]
                    done = [p for p in policies if p.run == reply.run]
                if mine:
                    p = mine[-1]
                    bar.update(task, completed=p.iteration, description=(
                        f"best {p.best_so_far:.3f}, iteration mean {p.reward_mean:.3f}, {p.rollouts_per_s:.1f} rollouts/s"))
                if done:
                    break
                try:
                    st = call(bus, status_key, learner_pb2.LearnerStatusRequest(), learner_pb2.LearnerStatus, timeout_s=10.0)[0]
                except ServiceError as exc:  # a status answer lost (a router busy after a host dropped): ask again
                    if exc.code != "timeout":
                        raise
                    continue
                if st.run == reply.run and st.state in ("failed", "stopped"):
                    console.print(f"[red]run {reply.run} {st.state}: {st.error}[/red]")
                    return 1
                time.sleep(0.5)
            else:
                console.print(f"stopped following after {args.timeout_s:g} s; the run goes on")
                return 1
        pol = done[-1]
        console.print(f"learned policy: best reward {pol.best_reward:.4f} after {pol.rollouts} rollouts "
                      f"({pol.dims} x {pol.basis} DMP weights + goal in {pol.space} space)")
        return 0
    finally:
        bus.close()


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(TrainArgs, args=argv, prog="valet train", config=(tyro.conf.OmitArgPrefixes,))
    console = Console(stderr=True)
    try:
        return follow(args, console)
    except ServiceError as exc:
        print(f"valet train: {exc.code}: {exc}", file=sys.stderr)
        return 1
    except TransportError as exc:
        print(f"valet train: {exc}", file=sys.stderr)
        return 2
    except zenoh.ZError as exc:  # no router at --connect, or it refused these credentials
        print(f"valet train: cannot open zenoh session: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("valet train: interrupted (the run goes on)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
