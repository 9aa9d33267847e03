"""``valet walk``: plan a walk, run it on simulator workers (perturbed runs), print its figures against the goals.

    valet walk [--steps 20] [--step-length 0.05] [--turn 0.0] [--method preview] [--runs 8] [--no-perturb]
               [--connect tcp/HOST:PORT] [--out FILE.json]

Plans with ``services.gait.planner.plan_walk`` (what the gait service's ``plan`` answers), checks the plan against
the servos' limits, then runs its joints open-loop in the walking world, one rollout a run, through a
``WorkerPool``: on the workers of ``deploy/systems/walk_workers.toml``, which it starts (and stops), or on the
live workers of a running system with ``--connect``. Run ``i`` has its friction, physics timestep and torso mass
drawn by ``services.gait.evaluate.perturbed_params(i)`` (``--no-perturb``: the nominal world). Prints one row a
run (fell, steps, speed against the plan, landing error, yaw drift, CoP inside the stance sole, ZMP RMS) and a
pass/fail line per goal over all runs. Exit status 0 when every goal is met, 1 when one is not, 2 for bad
arguments.
"""

from __future__ import annotations

import dataclasses
import json
import math
import statistics
import sys
from concurrent.futures import wait
from dataclasses import dataclass, field
from pathlib import Path

import tyro
from rich.console import Console
from rich.table import Table

from common import keys
from common.bus import ZenohBus
from common.client import WorkerPool
from common.errors import ServiceError
from common.messages import sim_pb2
from common.transport import TransportConfig, TransportError, open_session
from services.gait import evaluate
from services.gait.planner import check_limits, plan_walk
from services.gait.service import GaitConfig, result_figures, walk_request

REPO = Path(__file__).resolve().parents[2]
SYSTEM = REPO / "deploy" / "systems" / "walk_workers.toml"
_D = GaitConfig()


@dataclass(frozen=True)
class WalkArgs:
    """Plan a walk, run it in the walking world on simulator workers, and print its figures against the goals."""

    steps: int = _D.steps
    """single-support steps"""
    step_length: float = _D.step_length
    """metres"""
    step_width: float = _D.step_width
    """metres"""
    period: float = _D.period
    """seconds a step"""
    com_height: float = _D.com_height
    """metres"""
    double_support: float = _D.double_support
    """share of a period"""
    swing_height: float = _D.swing_height
    """metres"""
    turn: float = _D.turn
    """radians of yaw a step (a turning walk)"""
    method: str = _D.method
    """preview (Kajita 2003 preview control) or lipm (the seed's analytic 3D LIPM)"""
    preview_s: float = _D.preview_s
    """seconds"""
    runs: int = 8
    """rollouts, each with its own perturbed world"""
    perturb: bool = True
    """draw friction, timestep and torso mass per run (False: every run in the nominal world)"""
    feedforward: bool = True
    """send the plan's servo targets (posture + its inverse dynamics' torque / kp); False: the bare posture,
    which the servos' sag lets down (the ablation)"""
    param: tuple[str, ...] = ()
    """more walking-world parameters, NAME=VALUE (e.g. ankle_tilt_gain=0.0), applied to every run"""
    render: bool = False
    """stream the first run's world while it walks (for a recorder / Rerun)"""
    system: Path = SYSTEM
    """system file started for the workers (unless --connect names a running system's router)"""
    workers: int = 2
    """workers to wait for"""
    out: Path | None = None
    """write every run's world params and figures here (JSON)"""
    timeout_s: float = 600.0
    """one rollout's deadline, seconds"""
    transport: TransportConfig = field(default_factory=TransportConfig)
    """--connect tcp/HOST:PORT: use the live simulator workers of a running system instead of starting one"""


def _plan_kwargs(args: WalkArgs) -> dict:
    return {f: getattr(args, f) for f in ("steps", "step_length", "step_width", "period", "com_height", "double_support",
                                          "swing_height", "turn", "method", "preview_s")} | {"dt": _D.dt}


def _params(args: WalkArgs) -> dict[str, float]:
    out = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--param {item!r}: expected NAME=NUMBER") from None
        if not sep or not math.isfinite(out[name.strip()]):
            raise ValueError(f"--param {item!r}: expected NAME=NUMBER (finite)")
    return out


def run_walks(args: WalkArgs, pool: WorkerPool, console: Console) -> tuple[object, list[tuple[dict, evaluate.WalkFigures, sim_pb2.RolloutResult]]]:
    plan = plan_walk(**_plan_kwargs(args))
    for problem in check_limits(plan):
        console.print(f"[yellow]plan: {problem}[/yellow]")
    extra = _params(args)
    params = [({**(evaluate.perturbed_params(i) if args.perturb else {}), **extra}) for i in range(args.runs)]
    futures = [pool.submit(walk_request(plan, world_params=p, seed=i, render=args.render and i == 0,
                                        episode_id=f"walk/{i}", feedforward=args.feedforward))
               for i, p in enumerate(params)]
    console.print(f"{args.runs} walk(s) of {args.steps} steps on {len(pool.workers())} worker(s) ...")
    wait(futures, timeout=args.timeout_s * max(1, args.runs))
    out = []
    for p, fut in zip(params, futures):
        res = fut.result(timeout=0)
        out.append((p, result_figures(plan, res), res))
    return plan, out


def _fmt(v: float, scale: float = 1.0, digits: int = 1) -> str:
    return "-" if not math.isfinite(v) else f"{v * scale:.{digits}f}"


def report(args: WalkArgs, runs: list[tuple[dict, evaluate.WalkFigures, sim_pb2.RolloutResult]], console: Console,
           goals: evaluate.Goals = evaluate.Goals()) -> dict[str, bool]:
    t = Table(title=f"valet walk: {args.steps} steps of {args.step_length} m, turn {args.turn} rad a step ({args.method})")
    for col in ("run", "friction", "timestep ms", "torso x", "result", "steps", "speed m/s (plan)", "speed err %",
                "landing mm", "yaw deg", "CoP in sole %", "ZMP RMS mm"):
        t.add_column(col, justify="right")
    for i, (p, f, res) in enumerate(runs):
        t.add_row(str(i), _fmt(p.get("friction", math.nan), 1, 2), _fmt(p.get("timestep_s", math.nan), 1e3, 3),
                  _fmt(p.get("torso_mass_scale", math.nan), 1, 2), "[red]fell[/red]" if f.fell else "walked",
                  f"{f.steps_walked}/{f.steps_planned}", f"{_fmt(f.speed, 1, 3)} ({_fmt(f.speed_planned, 1, 3)})",
                  _fmt(f.speed_error, 100), _fmt(f.landing_error, 1e3), _fmt(f.yaw_drift_deg, 1, 2),
                  _fmt(f.cop_in_support, 100), _fmt(f.zmp_rms, 1e3))
    console.print(t)
    figs = [f for _, f, _ in runs]
    per_run = [f.passes(goals) for f in figs]

    def med(values: list[float]) -> str:
        vals = [v for v in values if math.isfinite(v)]
        return f"median {statistics.median(vals):.4g} (range {min(vals):.4g} to {max(vals):.4g})" if vals else "undefined"

    lines = {
        "walked": ("walks every step without falling", f"{sum(p['walked'] for p in per_run)} of {len(runs)} runs"),
        "speed": (f"speed within {goals.speed_error:.0%} of the plan",
                  "error % " + med([100 * f.speed_error for f in figs])),
        "landing": (f"mean landing error <= {goals.landing_error_m * 1e3:g} mm", "mm " + med([1e3 * f.landing_error for f in figs])),
        "yaw": (f"yaw drift <= {goals.yaw_drift_deg:g} deg", "deg " + med([f.yaw_drift_deg for f in figs])),
        "cop": (f"CoP inside the stance sole ({evaluate.COP_MARGIN_M * 1e3:g} mm from its edge) >= "
                f"{goals.cop_in_support:.0%} of single support",
                "% " + med([100 * f.cop_in_support for f in figs])),
        "zmp_rms": (f"measured-vs-planned ZMP RMS <= {goals.zmp_rms_m * 1e3:g} mm", "mm " + med([1e3 * f.zmp_rms for f in figs])),
    }
    passed = {}
    for name, (goal, value) in lines.items():
        ok = all(p[name] for p in per_run)
        passed[name] = ok
        console.print(f"{'[green]pass[/green]' if ok else '[red]FAIL[/red]'}  {goal}: {value}")
    return passed


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(WalkArgs, args=argv, prog="valet walk", config=(tyro.conf.OmitArgPrefixes,))
    console = Console(width=max(140, Console().width))  # the table's twelve columns need the room even in a pipe
    try:
        plan_walk(**_plan_kwargs(args), with_joints=False)  # bad arguments fail here, before anything starts
        _params(args)
        if args.runs < 1:
            raise ValueError(f"--runs: at least 1, got {args.runs}")
    except ValueError as exc:
        print(f"valet walk: {exc}", file=sys.stderr)
        return 2
    try:
        if args.transport.connect:
            transport = args.transport
            bus = ZenohBus(open_session(transport))
            try:
                with WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult,
                                timeout_s=args.timeout_s, namespace=transport.namespace) as pool:
                    if not pool.wait_for_workers(1, 30.0):
                        raise ServiceError("unavailable", f"no live simulator worker at {', '.join(transport.connect)}")
                    _, runs = run_walks(args, pool, console)
            finally:
                bus.close()
        else:
            from deploy.launch import system_workers  # the launcher pulls in deploy's graph; only this path needs it

            with system_workers(args.system, args.workers, timeout_s=args.timeout_s) as pool:
                _, runs = run_walks(args, pool, console)
    except (ServiceError, RuntimeError, ValueError) as exc:
        print(f"valet walk: {getattr(exc, 'code', 'error')}: {exc}", file=sys.stderr)
        return 1
    except TransportError as exc:
        print(f"valet walk: {exc}", file=sys.stderr)
        return 2
    passed = report(args, runs, console)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({
            "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in dataclasses.asdict(args).items()
                     if k != "transport"},
            "passed": passed,
            "runs": [{"params": p, "worker": res.worker, **dataclasses.asdict(f), "speed_error": f.speed_error}
                     for p, f, res in runs]}, indent=1, default=str))
    return 0 if all(passed.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
