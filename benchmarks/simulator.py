"""Simulator benchmark: physics through the worker against raw ``mujoco.mj_step`` on the same model, in one run.

    python benchmarks/simulator.py [--steps 100] [--rounds 6]

1. Steps/s of the dressing world's physics (cloth on): raw ``mj_step`` loop on the world's model,
   the in-process rollout (``run_rollout``: world.step with divergence checks, rewards, topology),
   and the same rollout through a worker process over Zenoh (query round trip), in rounds that
   rotate their order; times are medians of the rounds and each is compared with raw by the
   median of per-round ratios (goal: the worker within 5% of raw). The machine's speed drifts by
   more than that between runs, so the overheads are also measured inside each round's
   rollouts, where drift cancels: the world's (time outside mj_step over time inside it, in a
   rollout of its own) and the service's (query round trip over the worker's own time); their
   product is formed within each round and reported as the median over rounds with its range.
2. Render rate of the Kinect camera (512x424): depth, RGB, RGB + depth + segmentation.

Rollouts/s with 1 and 2 workers, through the WorkerPool in rotated rounds, are in benchmarks/rollouts.py.
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # as the launcher gives every service: no BLAS thread fights

import services.simulator  # noqa: E402,F401  (chooses MuJoCo's offscreen backend before mujoco loads)
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import zenoh  # noqa: E402

import report  # noqa: E402
from common import keys, messages  # noqa: E402
from common.messages import sim_pb2  # noqa: E402
from common.testing import free_port  # noqa: E402
from common.transport import TransportConfig, loopback, open_session  # noqa: E402
from services.simulator import world as worlds  # noqa: E402
from services.simulator.rollout import run_rollout  # noqa: E402



def trajectory(start: np.ndarray, steps: int, i: int = 0) -> np.ndarray:
    rng = np.random.default_rng(i)
    wiggle = 0.05 * np.sin(np.linspace(0, np.pi, steps))[:, None] * rng.standard_normal(start.shape)[None, :]
    return start[None, :] + wiggle


def best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def _timed_query(router, instance: str, req) -> float:
    """Run one rollout on a worker; what the query adds over the worker's own rollout time."""
    t0 = time.perf_counter()
    result = rollout_query(router, instance, req)
    return (time.perf_counter() - t0) / result.wall_time_s - 1


def outside_physics_share(w, params, traj) -> float:
    """Time one in-process rollout spends outside ``mj_step``, as a share of the time inside it.

    Both are measured within the same rollout, step by step, so the machine's drifting speed
    (10-30% between runs here, more than the overhead) cancels out.
    """
    real = mujoco.mj_step
    inside = [0.0]

    def timed(m, d):
        t = time.perf_counter()
        real(m, d)
        inside[0] += time.perf_counter() - t

    mujoco.mj_step = timed
    try:
        t0 = time.perf_counter()
        run_rollout(w, params, 0, traj)
        return (time.perf_counter() - t0 - inside[0]) / inside[0]
    finally:
        mujoco.mj_step = real


def wait_workers(session, n: int, timeout: float = 120.0) -> list[str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        live = sorted(str(r.ok.key_expr) for r in session.liveliness().get(keys.any_alive("simulator"), timeout=1) if r.ok is not None)
        if len(live) >= n:
            return [keys.parse(k).instance for k in live]
        time.sleep(0.1)
    raise RuntimeError(f"{n} workers did not come up")


def rollout_query(session, instance: str, req: sim_pb2.RolloutRequest) -> sim_pb2.RolloutResult:
    payload, enc = messages.encode(req)
    replies = list(session.get(keys.queryable("simulator", instance, keys.Topic.ROLLOUT), payload=payload,
                               encoding=zenoh.Encoding(enc), timeout=600))
    ok = [r.ok for r in replies if r.ok is not None]
    if not ok:
        raise RuntimeError(f"rollout failed on {instance}: {replies[0].err.payload.to_bytes()[:200] if replies else 'no reply'}")
    return messages.decode(ok[0].payload.to_bytes(), str(ok[0].encoding), sim_pb2.RolloutResult)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100, help="control steps per rollout (20 ms each)")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of each render measurement (best kept)")
    ap.add_argument("--rounds", type=int, default=6, help="interleaved rounds of raw / in-process / worker")
    args = ap.parse_args()

    w = worlds.make_world("dressing")
    params = w.params
    state = w.reset(0)
    start = np.asarray(state.obs["ctrl"], dtype=np.float64)
    traj = trajectory(start, args.steps)
    substeps = params.substeps
    n_phys = args.steps * substeps

    # 1a. raw mj_step on the world's own model and post-reset data
    def raw():
        d = copy.copy(state.data)
        m = w.model
        for t in range(args.steps):
            d.ctrl[:] = traj[t]
            for _ in range(substeps):
                mujoco.mj_step(m, d)


    # 1c. through a worker process (started first, so that 1a-1c interleave: the machine's
    # speed drifts by more than the differences measured here)
    port = free_port()
    endpoint = loopback(port)
    router = open_session(TransportConfig(mode="router", listen=(endpoint,)))
    procs = []
    try:
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
        for i in range(1):
            procs.append(subprocess.Popen([sys.executable, "-m", "services.simulator", "--connect", endpoint, "--instance", f"sim-{i}",
                                           "--log-level", "warning"], env=env))
        workers = wait_workers(router, 1)
        req = sim_pb2.RolloutRequest(world="dressing", seed=0, trajectory=sim_pb2.Trajectory(dof=14, positions=traj.ravel().tolist()))
        rollout_query(router, workers[0], req)  # warm-up: builds the world in the worker
        runs: dict[str, list[float]] = {"raw": [], "inproc": [], "service": []}
        service_shares: list[float] = []
        world_shares: list[float] = []
        # Rounds rotate the order of the three (the machine's speed drifts between runs by more
        # than the differences measured): each ratio below is the median over rounds of a
        # ratio formed within one round.
        measure = {
            "raw": raw,
            "inproc": lambda: run_rollout(w, params, 0, traj),  # 1b. in-process (with its reset)
            "service": lambda: service_shares.append(_timed_query(router, workers[0], req)),
        }
        order = ["raw", "inproc", "service"]
        for r in range(args.rounds):
            for name in order[r % 3:] + order[: r % 3]:
                t0 = time.perf_counter()
                measure[name]()
                runs[name].append(time.perf_counter() - t0)
            world_shares.append(outside_physics_share(w, params, traj))  # in the same round as its service share
        t_raw, t_inproc, t_service = (statistics.median(runs[k]) for k in ("raw", "inproc", "service"))
        ratio_in = [b / a for a, b in zip(runs["raw"], runs["inproc"])]
        ratio_sv = [b / a for a, b in zip(runs["raw"], runs["service"])]
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(60)
        router.close()

    # 3. render rate
    rw = worlds.make_world("dressing", render=True, segmentation=True)
    rs = rw.reset(0)
    sens = rw._setup.sensors  # the world's sensor rig (one Renderer per process, reused)
    rng = np.random.default_rng(0)
    from services.simulator.dressing.sensors import renderer_for

    r = renderer_for(rw.model)
    n_frames = 30

    def depth_only():
        r.enable_depth_rendering()
        for _ in range(n_frames):
            r.update_scene(rs.data, camera=sens.camera_id)
            r.render()
        r.disable_depth_rendering()

    def rgb_only():
        for _ in range(n_frames):
            r.update_scene(rs.data, camera=sens.camera_id)
            r.render()

    def full():
        for _ in range(n_frames):
            sens.render(rs.data, rng)

    fps_depth = n_frames / best(depth_only, args.repeats)
    fps_rgb = n_frames / best(rgb_only, args.repeats)
    fps_full = n_frames / best(full, args.repeats)

    sim_s = args.steps * params.control_dt_s
    print(f"\ndressing world, cloth on ({w.model.nflexvert} vertices), {args.steps} control steps x {substeps} substeps "
          f"= {sim_s:.1f} s simulated; {args.rounds} rounds in rotating order; times: median of the rounds; "
          f"against raw: median of the rounds' ratios")
    print("\n| measurement | time | physics steps/s | real-time factor | against |\n|---|---|---|---|---|")
    def spread(xs):
        return f"{100 * (statistics.median(xs) - 1):+.1f}% (rounds: {100 * (min(xs) - 1):+.1f} to {100 * (max(xs) - 1):+.1f}%)"

    print(f"| raw mujoco.mj_step loop | {t_raw:.2f} s | {n_phys / t_raw:,.0f} | {sim_s / t_raw:.2f}x | baseline |")
    print(f"| in-process rollout (reset + world.step) | {t_inproc:.2f} s | {n_phys / t_inproc:,.0f} | "
          f"{sim_s / t_inproc:.2f}x | {spread(ratio_in)} vs raw |")
    print(f"| rollout through a worker (Zenoh query) | {t_service:.2f} s | {n_phys / t_service:,.0f} | "
          f"{sim_s / t_service:.2f}x | {spread(ratio_sv)} vs raw (goal <= 5%) |")
    both = [(1 + a) * (1 + b) - 1 for a, b in zip(world_shares, service_shares)]

    def pct(xs):
        return f"{100 * statistics.median(xs):.1f}% (rounds {100 * min(xs):.1f} to {100 * max(xs):.1f}%)"

    print("\nOverheads measured within each round's rollouts (immune to the machine's drift); medians of the rounds:\n")
    print("| overhead | share |\n|---|---|")
    print(f"| world: time outside mj_step (checks, rewards, topology, reset) / time inside | {pct(world_shares)} |")
    print(f"| service: query round trip / the worker's own rollout time - 1 | {pct(service_shares)} |")
    print(f"| worker against raw mj_step, both together (formed within each round) | {pct(both)} (goal <= 5%) |")
    print(f"\n| render 512x424 | frames/s |\n|---|---|\n| depth | {fps_depth:.0f} |\n| RGB | {fps_rgb:.0f} |\n"
          f"| RGB + depth + segmentation (sensor model) | {fps_full:.1f} sets/s |")
    rollout = f"{args.steps}-step dressing rollout"
    report.emit("simulator", [
        report.Row(f"{rollout} in-process (reset + world.step) vs a raw mj_step loop, s", f"{t_inproc:.2f} s", f"{t_raw:.2f} s",
                   spread(ratio_in), "", None),
        report.Row(f"{rollout} through a worker (Zenoh query) vs a raw mj_step loop, s", f"{t_service:.2f} s", f"{t_raw:.2f} s",
                   spread(ratio_sv), "<= +5%", max(ratio_sv) <= 1.05),
        report.Row("the worker against raw mj_step, overheads inside each round (the world's x the service's)", pct(both), "", "",
                   "<= 5%", max(both) <= 0.05),
    ])


if __name__ == "__main__":
    main()
