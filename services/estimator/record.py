"""``valet estimator record``: the seed's dressing trials in, one MCAP recording per trial and a manifest out.

    valet estimator record [--out DIR] [--seeds 0-1] [--postures all | H:S,H:S...] [--depth-noise-m 0.0015]

Starts the system of ``deploy/systems/estimator_record.toml`` (router, logger, one rendering
simulator worker, perception on its camera), then for each posture (head, shoulder inclination;
Koganti et al. 2015: {30, 45} x {70, 75, 80} degrees) and seed (the seed draws the depth sensor's
noise) sends one rendered demonstration to the worker, waits until perception has answered every
depth frame of it, and has the logger close that trial's file. Writes ``DIR/h<H>-s<S>-seed<K>.mcap``
and ``DIR/manifest.json`` (posture, seed, steps, frames and frames with descriptors of each trial),
which ``valet estimator evaluate`` and ``benchmarks/estimator.py`` read. Bad arguments exit 2 with
one line; a trial that fails (an error reply, a stalled perception) exits 1 naming it.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import tyro
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from common import keys, messages
from common.bus import ZenohBus
from common.config import ConfigError, load_system
from common.errors import ServiceError
from common.messages import core_pb2, perception_pb2, sim_pb2
from common.queries import call
from common.transport import TransportConfig, open_session
from services.simulator.dressing.params import ESTIMATOR_POSTURES
from services.simulator.rollout_cli import parse_seeds

SYSTEM = Path(__file__).resolve().parents[2] / "deploy" / "systems" / "estimator_record.toml"
MANIFEST = "manifest.json"


@dataclass(frozen=True)
class RecordArgs:
    """Record the estimator's dressing trials: one rendered demonstration per posture and seed, one MCAP each."""

    out: Path = Path("out/estimator/recordings")
    """Directory of the trials' MCAP files and manifest.json."""
    seeds: str = "0-1"
    """Seeds per posture (each draws its own depth noise): A-B, A or A,B,C."""
    postures: str = "all"
    """Postures as HEAD:SHOULDER degrees, comma separated, or "all" (the seed's six)."""
    depth_noise_m: float = 0.0015
    """Depth noise at 1 m, metres (a Kinect's is about 1.5 mm; it grows with the distance squared)."""
    system: Path = SYSTEM
    """System file to start (a logger, a simulator and perception)."""
    timeout_s: float = 600.0
    """Longest one trial may take, seconds."""


def trial_name(head: float, shoulder: float, seed: int) -> str:
    return f"h{head:g}-s{shoulder:g}-seed{seed}"


def parse_postures(text: str) -> list[tuple[float, float]]:
    if text.strip() == "all":
        return list(ESTIMATOR_POSTURES)
    out = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        head, sep, shoulder = part.partition(":")
        try:
            if not sep:
                raise ValueError
            out.append((float(head), float(shoulder)))
        except ValueError:
            raise ValueError(f"--postures: expected HEAD:SHOULDER pairs (e.g. 30:75,45:80) or all, got {part!r}") from None
    if not out:
        raise ValueError("--postures: name at least one posture")
    return out


def read_manifest(directory: Path) -> list[dict]:
    """The trials a record run wrote (ValueError, one line, when there is no manifest)."""
    path = Path(directory) / MANIFEST
    try:
        trials = json.loads(path.read_text())["trials"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: no trial manifest ({type(exc).__name__}); run `valet estimator record --out {directory}`") from None
    for t in trials:
        t["path"] = str(Path(directory) / t["file"])
    return trials


class _Counter:
    """Depth frames sent and features answered during one trial (perception's input queues, never drops)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.depth = 0
        self.features = 0
        self.with_descriptors = 0

    def on_depth(self, _sample) -> None:
        with self.lock:
            self.depth += 1

    def on_features(self, sample) -> None:
        msg = messages.decode(sample.payload, sample.encoding, perception_pb2.ClothFeatures)
        with self.lock:
            self.features += 1
            self.with_descriptors += bool(len(msg.esf))

    def reset(self) -> None:
        with self.lock:
            self.depth = self.features = self.with_descriptors = 0


def _when_reachable(ask, *, what: str, timeout_s: float = 30.0):
    """``ask()`` once this session reaches the queryable: a fresh session may not see it at first (no reply at once)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return ask()
        except ServiceError as exc:
            if exc.code != "timeout" or time.monotonic() > deadline:
                raise RuntimeError(f"{what} does not answer: {exc}") from None
            time.sleep(0.2)


def record(args: RecordArgs, console: Console) -> list[dict]:
    from deploy.launch import Launcher  # the launcher pulls in deploy's graph; only this command needs it

    postures = parse_postures(args.postures)
    seeds = parse_seeds(args.seeds)
    if not args.depth_noise_m >= 0:
        raise ValueError(f"--depth-noise-m: must be >= 0, got {args.depth_noise_m}")
    try:
        system = load_system(args.system)
    except (ConfigError, OSError) as exc:
        raise ValueError(f"--system: {exc}") from None
    names = {s.name for s in system.services}
    if not {"logger", "simulator", "perception"} <= names:
        raise ValueError(f"--system {args.system}: needs logger, simulator and perception services, has {', '.join(sorted(names))}")
    out = args.out
    staging = out / ".logger"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True, exist_ok=True)
    logger_entry = system.service("logger")
    services = tuple(dataclasses.replace(s, args=s.args + ("--output-dir", str(staging))) if s is logger_entry else s
                     for s in system.services)
    system = dataclasses.replace(system, services=services)
    ns = system.transport.namespace
    launcher = Launcher(system, log_level="warning")
    bus = None
    trials: list[dict] = []
    try:
        launcher.start_all()
        missing = launcher.wait_ready(system.ready_timeout_s)
        if missing:
            raise RuntimeError(f"not ready within {system.ready_timeout_s:.0f} s: {', '.join(c.instance for c in missing)}")
        logger = keys.queryable("logger", system.service("logger").instances[0], keys.Topic.CONTROL, ns=ns)
        worker = system.service("simulator").instances[0]
        bus = ZenohBus(open_session(TransportConfig(mode="peer", connect=launcher.router_endpoints, namespace=ns)))
        count = _Counter()
        bus.subscribe(keys.any_instance("simulator", keys.Topic.CAMERA_DEPTH, ns=ns), count.on_depth)
        bus.subscribe(keys.any_instance("perception", keys.Topic.FEATURES, ns=ns), count.on_features)

        def control(command: str) -> core_pb2.LoggerState:
            return call(bus, logger, core_pb2.LoggerControl(command=command), core_pb2.LoggerState, timeout_s=30.0)[0]

        _when_reachable(lambda: control("status"), what="the logger")
        _when_reachable(lambda: call(bus, keys.queryable("simulator", worker, keys.Topic.INFO, ns=ns), sim_pb2.InfoRequest(),
                                     sim_pb2.WorldInfo, timeout_s=30.0), what=f"simulator {worker}")
        for f in control("stop").files:  # what the logger wrote while the system started
            Path(f).unlink(missing_ok=True)
        plan = [(h, s, seed) for h, s in postures for seed in seeds]
        with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                      console=console, transient=False) as progress:
            task = progress.add_task("trials", total=len(plan))
            for head, shoulder, seed in plan:
                name = trial_name(head, shoulder, seed)
                progress.update(task, description=f"trial {name}")
                count.reset()
                started = control("start")
                req = sim_pb2.RolloutRequest(world="dressing", seed=seed, render=True, demonstration=True, episode_id=name,
                                             params={"head_inclination_deg": head, "shoulder_inclination_deg": shoulder,
                                                     "depth_noise_m": args.depth_noise_m})
                t0 = time.monotonic()
                res = call(bus, keys.queryable("simulator", worker, keys.Topic.ROLLOUT, ns=ns), req, sim_pb2.RolloutResult,
                           timeout_s=args.timeout_s)[0]
                deadline = time.monotonic() + 120.0
                while time.monotonic() < deadline:  # perception works through its queue after the episode ends
                    with count.lock:
                        if count.depth and count.features >= count.depth:
                            break
                    time.sleep(0.1)
                else:
                    raise RuntimeError(f"trial {name}: perception answered {count.features} of {count.depth} depth frames in 120 s")
                time.sleep(0.5)  # the last features' way through the logger's queue
                stopped = control("stop")
                src = Path(started.mcap_path or stopped.files[-1])
                dst = out / f"{name}.mcap"
                shutil.move(src, dst)
                with count.lock:
                    trials.append({"file": dst.name, "head_inclination_deg": head, "shoulder_inclination_deg": shoulder,
                                   "seed": seed, "depth_noise_m": args.depth_noise_m, "steps": int(res.steps),
                                   "success": bool(res.success), "depth_frames": count.depth, "features": count.features,
                                   "with_descriptors": count.with_descriptors, "wall_s": round(time.monotonic() - t0, 1)})
                (out / MANIFEST).write_text(json.dumps({"trials": trials}, indent=1) + "\n")
                progress.advance(task)
    finally:
        if bus is not None:
            bus.close()
        launcher.stop_all()
        launcher.close()
        shutil.rmtree(staging, ignore_errors=True)
    return trials


def main(argv: list[str]) -> int:
    args = tyro.cli(RecordArgs, args=argv, prog="valet estimator record", config=(tyro.conf.OmitArgPrefixes,))
    console = Console(stderr=True)
    try:
        trials = record(args, console)
    except ValueError as exc:
        console.print(f"valet estimator record: {exc}", style="red", highlight=False)
        return 2
    except (RuntimeError, ServiceError) as exc:
        console.print(f"valet estimator record: {exc}", style="red", highlight=False)
        return 1
    for t in trials:
        print(f"{t['file']}: {t['steps']} steps, success {t['success']}, {t['with_descriptors']}/{t['depth_frames']} frames "
              f"with descriptors, {t['wall_s']} s")
    print(f"wrote {len(trials)} trials and {args.out / MANIFEST}")
    return 0
