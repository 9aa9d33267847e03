"""Transport benchmark: the Service base against raw Zenoh in the same run, and sustained logger recording.

    python benchmarks/transport.py [--quick]

1. Pub/sub throughput (64 B and 1 MiB payloads), publisher and subscriber sessions joined through a
   router, all in this process: raw ``zenoh`` put/callback vs ``Service`` output/input (encode,
   decode, validation, counters), in rounds of rotating order. Goal: >= 0.8x raw.
2. Query round trip: raw queryable vs a ``Service`` queryable (decode, validation, encode), answered
   inline and on its worker pool, taking turns query by query. Goal: median <= 1.5x raw.
3. Logger: a logger process records two 30 Hz 512x424 RGB-D cameras (rgb8 + 32FC1 each) and a
   1 kHz small-message stream for ``--seconds``; reports loss and the logger's CPU time per frame.
4. The Rerun view's cost: a logger process records the dressing world's own camera frames (the
   rendered demonstration's first ``--view-frames``, every stream of a frame) with the .rrd: the logger
   of commit BEFORE_VIEW (run from a temporary git worktree: the view before the scene), today's logger
   with raw images, then JPEG + PNG-16 without and with the scene. Goals: compressed images and the
   scene cost no more than the view before them; the scene adds <= 20%.
   ``--view-only`` runs this table alone.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # as the launcher gives every service: no BLAS thread fights

import numpy as np  # noqa: E402
import psutil  # noqa: E402
import zenoh  # noqa: E402
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

import report  # noqa: E402
from common import keys, messages  # noqa: E402
from common.bus import ZenohBus  # noqa: E402
from common.messages import core_pb2  # noqa: E402
from common.service import Service, call  # noqa: E402
from common.testing import free_port  # noqa: E402
from common.transport import TransportConfig, loopback, open_session  # noqa: E402



def _bus(session) -> ZenohBus:
    return ZenohBus(session, owns_session=False)  # the benchmark closes its sessions


class Source(Service):
    name = "bench"

    def __init__(self, bus):
        super().__init__(bus, instance="src-0", status_period_s=3600)
        self.out = self.output("blob", core_pb2.Blob)


class Sink(Service):
    name = "bench"

    def __init__(self, bus, key):
        super().__init__(bus, instance="sink-0", status_period_s=3600)
        self.count = 0
        self.done = threading.Event()
        self.target = 0
        self.input(key, self._on, core_pb2.Blob)
        self.queryable("echo", lambda req, ctx: req, core_pb2.Blob, workers=0)  # inline: a cheap handler
        self.queryable("echo_pool", lambda req, ctx: req, core_pb2.Blob, workers=1)  # worker pool: long handlers

    def _on(self, msg, sample):
        self.count += 1
        if self.count >= self.target:
            self.done.set()


def throughput(size: int, n: int, endpoint: str, rounds: int = 2, bursts: int = 10) -> dict[str, object]:
    """Messages/s of ``size`` payload bytes, by mode, in ``rounds`` rounds of ``n`` messages a mode; the
    median over rounds, and ``ratios``, the service/raw ratio of each round.

    Each round opens a fresh pair of sessions with all three modes declared, on keys of their own; the
    modes then take turns burst by burst (``bursts`` of ``n // bursts`` messages each, in rotating
    order), and a mode's rate is its messages over its summed burst times. Turns of tens of ms: the
    rate of one burst moves 2x from one to the next on these shared cores (85-323 k msg/s for raw
    zenoh in one trial), so modes run far apart in time measure the machine more than the code.

    ``bytes``: raw zenoh putting one pre-serialized payload, the callback only counting (Zenoh's
    ceiling). ``raw``: raw zenoh doing what a service must do, serialize each message and parse
    it on receipt. ``service``: the Service base (adds the declared-key check, schema lookup,
    finite-value validation and counters). The goal is stated against ``raw``.
    """
    data = os.urandom(size)
    payload = core_pb2.Blob(seq=1, data=data).SerializeToString()
    msg = core_pb2.Blob(seq=1, data=data)
    m = max(1, n // bursts)
    modes = ["bytes", "raw", "service"]
    rates: dict[str, list[float]] = {mode: [] for mode in modes}
    encoding = zenoh.Encoding(messages.encoding_of(core_pb2.Blob))
    for r in range(rounds):
        with open_session(TransportConfig(connect=(endpoint,))) as a, open_session(TransportConfig(connect=(endpoint,))) as b:
            runners, closers = {}, []
            for mode in ("bytes", "raw"):
                key = keys.stream("bench", f"{mode}-0", "blob")
                state = {"count": 0, "target": 0, "done": threading.Event()}
                parse = mode == "raw"

                def on(s, state=state, parse=parse):
                    if parse:
                        core_pb2.Blob.FromString(s.payload.to_bytes())
                    state["count"] += 1
                    if state["count"] >= state["target"]:
                        state["done"].set()

                sub = b.declare_subscriber(key, on)
                pub = a.declare_publisher(key, encoding=encoding, congestion_control=zenoh.CongestionControl.BLOCK)
                _wait_matching(pub)

                def burst(state=state, pub=pub, parse=parse) -> float:
                    state["done"].clear()
                    state["target"] = state["count"] + m
                    t0 = time.perf_counter()
                    for _ in range(m):
                        pub.put(msg.SerializeToString() if parse else payload)
                    assert state["done"].wait(120), f"got {state['count']} of {state['target']}"
                    return time.perf_counter() - t0

                runners[mode] = burst
                closers += [sub.undeclare, pub.undeclare]
            src, sink = Source(_bus(a)), Sink(_bus(b), keys.stream("bench", "src-0", "blob"))
            src.start()
            sink.start()
            _wait_matching(src.out._pub._pub)

            def service_burst(src=src, sink=sink) -> float:
                sink.done.clear()
                sink.target = sink.count + m
                t0 = time.perf_counter()
                for _ in range(m):
                    src.out.publish(msg)
                assert sink.done.wait(120), f"service: got {sink.count} of {sink.target}"
                return time.perf_counter() - t0

            runners["service"] = service_burst
            for fn in runners.values():  # warm-up
                fn()
            spent = dict.fromkeys(modes, 0.0)
            for i in range(bursts):
                k = (r + i) % 3
                for mode in modes[k:] + modes[:k]:
                    spent[mode] += runners[mode]()
            for mode in modes:
                rates[mode].append(m * bursts / spent[mode])
            src.stop()
            sink.stop()
            for close in closers:
                close()
    out: dict[str, object] = {mode: statistics.median(rates[mode]) for mode in modes}
    out["ratios"] = [sv / raw for raw, sv in zip(rates["raw"], rates["service"])]
    return out


def _wait_matching(pub: zenoh.Publisher, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.1)


def query_latency(n: int, endpoint: str, rounds: int = 10) -> dict[str, object]:
    """Round trips (s) of ``n`` queries of each kind with a 64 B request: a raw queryable, a Service
    queryable answered inline, one answered on its worker pool.

    The kinds take turns query by query, in rotating order (a drift of the machine's speed hits
    them alike); query ``i`` belongs to round ``i % rounds``. Per kind: the median round trip;
    ``ratios``: per round, the kind's median over raw's median in that round."""
    req = core_pb2.Blob(seq=1, data=os.urandom(64))
    payload, enc = messages.encode(req)
    names = ("raw", "inline", "pool")
    times: dict[str, list[float]] = {k: [] for k in names}
    with open_session(TransportConfig(connect=(endpoint,))) as a, open_session(TransportConfig(connect=(endpoint,))) as b:
        raw_key = keys.queryable("bench", "raw-0", "echo")

        def on_query(q):
            q.reply(raw_key, q.payload.to_bytes(), encoding=q.encoding)

        qbl = b.declare_queryable(raw_key, on_query)
        sink = Sink(_bus(b), keys.stream("bench", "none-0", "blob"))
        sink.start()
        time.sleep(0.3)
        bus = _bus(a)
        encoding = zenoh.Encoding(enc)
        inline_key, pool_key = sink.key("echo"), sink.key("echo_pool")

        def raw() -> None:
            replies = list(a.get(raw_key, payload=payload, encoding=encoding, timeout=5))
            assert replies and replies[0].ok is not None

        def inline() -> None:
            assert call(bus, inline_key, req, core_pb2.Blob, timeout_s=5)[0] == req

        def pool() -> None:
            assert call(bus, pool_key, req, core_pb2.Blob, timeout_s=5)[0] == req

        kinds = {"raw": raw, "inline": inline, "pool": pool}
        for fn in kinds.values():  # warm-up
            fn()
        for i in range(n):
            for name in names[i % 3:] + names[: i % 3]:
                t0 = time.perf_counter()
                kinds[name]()
                times[name].append(time.perf_counter() - t0)
        sink.stop()
        qbl.undeclare()
    out: dict[str, object] = {k: statistics.median(v) for k, v in times.items()}
    base = [statistics.median(times["raw"][r::rounds]) for r in range(rounds)]
    for k in ("inline", "pool"):
        out[f"{k}_ratios"] = [statistics.median(times[k][r::rounds]) / b for r, b in enumerate(base)]
    return out


def _start_logger(endpoint: str, session: zenoh.Session, extra: list[str], *, tree: Path | None = None) -> tuple[Path, subprocess.Popen]:
    """A logger process recording into a fresh directory, once its liveliness token is up (``tree``: the
    checkout whose code it runs; default this one)."""
    tmp = Path(tempfile.mkdtemp(prefix="valet-bench-"))
    args = [sys.executable, "-m", "services.logger", "--connect", endpoint, "--output-dir", str(tmp), "--log-level", "warning"]
    env = dict(os.environ, PYTHONPATH=str(tree or Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen(args + extra, cwd=tmp, env=env)
    token = keys.alive("logger", "logger-0")
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if any(r.ok is not None for r in session.liveliness().get(token, timeout=1)):
            break
        time.sleep(0.05)
    return tmp, proc


def _wait_recorded(session: zenoh.Session, expected: int, timeout_s: float = 60.0) -> None:
    ctl = keys.queryable("logger", "logger-0", keys.Topic.CONTROL)
    bus = _bus(session)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = call(bus, ctl, core_pb2.LoggerControl(command="status"), core_pb2.LoggerState, timeout_s=5)[0]
        if st.messages >= expected:
            break
        time.sleep(0.1)


def logger_load(seconds: float, endpoint: str, session: zenoh.Session, *, rrd: bool) -> dict[str, float]:
    """Run a logger process under 2 x 30 Hz RGB-D + 1 kHz small messages; loss and CPU per frame."""
    tmp, proc = _start_logger(endpoint, session, [] if rrd else ["--no-rrd"])
    try:
        enc_img = zenoh.Encoding(messages.encoding_of(RawImage))
        cc = zenoh.CongestionControl.BLOCK
        pubs = {}
        for cam in ("cam-0", "cam-1"):
            for topic in (keys.Topic.CAMERA_RGB, keys.Topic.CAMERA_DEPTH):
                k = keys.stream("bench", cam, topic)
                pubs[k] = session.declare_publisher(k, encoding=enc_img, congestion_control=cc)
        k_small = keys.stream("bench", "imu-0", "blob")
        p_small = session.declare_publisher(k_small, encoding=zenoh.Encoding(messages.encoding_of(core_pb2.Blob)), congestion_control=cc)
        rng = np.random.default_rng(0)
        depth = RawImage(width=512, height=424, encoding="32FC1", step=2048,
                         data=rng.uniform(0.5, 4, (424, 512)).astype(np.float32).tobytes()).SerializeToString()
        rgb = RawImage(width=512, height=424, encoding="rgb8", step=1536,
                       data=rng.integers(0, 255, (424, 512, 3), dtype=np.uint8).tobytes()).SerializeToString()
        cpu0 = psutil.Process(proc.pid).cpu_times()
        sent_frames = sent_small = 0
        t0 = time.monotonic()
        next_frame = next_small = t0
        while time.monotonic() - t0 < seconds:
            now = time.monotonic()
            while next_small <= now:
                p_small.put(core_pb2.Blob(seq=sent_small, data=b"s" * 32).SerializeToString())
                sent_small += 1
                next_small += 0.001
            if next_frame <= now:
                for k, p in pubs.items():
                    p.put(depth if k.endswith("depth") else rgb)
                sent_frames += 4
                next_frame += 1 / 30
            time.sleep(0.0005)
        wall = time.monotonic() - t0
        expected = sent_frames + sent_small
        _wait_recorded(session, expected)
        cpu1 = psutil.Process(proc.pid).cpu_times()
        proc.send_signal(signal.SIGINT)
        proc.wait(120)
        recorded = 0
        for f in tmp.glob("*.mcap"):
            with open(f, "rb") as fh:
                for _, ch, _m in make_reader(fh).iter_messages():
                    recorded += ch.topic.startswith(keys.stream("bench", "x", "y")[: len("valet/bench/")])
        cpu = (cpu1.user + cpu1.system) - (cpu0.user + cpu0.system)
        for p in pubs.values():
            p.undeclare()
        p_small.undeclare()
        return {"wall_s": wall, "frames": sent_frames, "small": sent_small, "expected": expected, "recorded": recorded,
                "cpu_s": cpu, "cpu_ms_per_frame": 1000 * cpu / max(1, sent_frames), "cpu_share": cpu / wall,
                "mb": sum(f.stat().st_size for f in tmp.glob("*.mcap")) / 1e6}
    finally:
        if proc.poll() is None:
            proc.kill()


BEFORE_VIEW = "5e23211"
"""the last commit before the Rerun view's second round: its logger is the baseline ("today")"""
VIEW_VARIANTS = {
    f"the logger of {BEFORE_VIEW} (raw images, no scene)": (None, False),
    "raw images, no scene": (["--rrd-images", "raw"], False),
    "JPEG + PNG-16, no scene": ([], False),
    "JPEG + PNG-16 + scene": ([], True),
}


def dressing_frames(n: int) -> list[list[tuple[str, str, bytes]]]:
    """The first ``n`` camera frames of the rendered dressing demonstration: per frame, (topic, encoding, payload)."""
    from services.simulator.rollout import run_rollout
    from services.simulator.world import make_world

    world = make_world("dressing", render=True)
    frames: list[list[tuple[str, str, bytes]]] = []

    def on_frame(f):
        if len(frames) < n:
            frames.append([(t, *reversed(messages.encode(m))) for t, m in world.stream_messages(f)])

    traj = world.demonstration()
    run_rollout(world, None, 0, traj[: max(2, int(n * (1 / 15) / world.params.control_dt_s) + 2)], on_frame=on_frame,
                frame_every_ns=int(1e9 / 15))
    return frames


def logger_view_cost(frames, endpoint: str, session: zenoh.Session, variant: str, before: Path) -> float:
    """Logger CPU (ms) per camera frame of the dressing world, with the .rrd, for one VIEW_VARIANTS entry."""
    extra, scene = VIEW_VARIANTS[variant]
    tmp, proc = _start_logger(endpoint, session, extra or [], tree=before if extra is None else None)
    try:
        pubs = {}
        for frame in frames[:1]:
            for topic, enc, _ in frame:
                if scene or topic != keys.Topic.SCENE:
                    pubs[topic] = session.declare_publisher(keys.stream("simulator", "sim-0", topic), encoding=zenoh.Encoding(enc),
                                                            congestion_control=zenoh.CongestionControl.BLOCK)
        for p in pubs.values():
            _wait_matching(p)
        cpu0 = psutil.Process(proc.pid).cpu_times()
        sent = 0
        for frame in frames:  # at 30 Hz: the logger keeps up, so the CPU is its work, not a backlog
            t = time.monotonic()
            for topic, _, payload in frame:
                if topic in pubs:
                    pubs[topic].put(payload)
                    sent += 1
            time.sleep(max(0.0, 1 / 30 - (time.monotonic() - t)))
        _wait_recorded(session, sent)
        time.sleep(0.5)  # the Rerun thread trails the MCAP writer by its queue
        cpu1 = psutil.Process(proc.pid).cpu_times()
        for p in pubs.values():
            p.undeclare()
        return 1000 * ((cpu1.user + cpu1.system) - (cpu0.user + cpu0.system)) / len(frames)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(120)
        except subprocess.TimeoutExpired:
            proc.kill()


def view_table(endpoint: str, session: zenoh.Session, *, n_frames: int, rounds: int) -> list[report.Row]:
    """Print the view-cost table; its rows with goals for the benchmark table."""
    frames = dressing_frames(n_frames)
    names = list(VIEW_VARIANTS)
    cost: dict[str, list[float]] = {v: [] for v in names}
    repo = Path(__file__).resolve().parents[1]
    before = Path(tempfile.mkdtemp(prefix="valet-before-")) / "tree"
    subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", str(before), BEFORE_VIEW], check=True, capture_output=True)
    try:
        for r in range(rounds):
            for v in names[r % len(names):] + names[: r % len(names)]:
                cost[v].append(logger_view_cost(frames, endpoint, session, v, before))
    finally:
        subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(before)], capture_output=True)
    base, full, noscene = (cost[names[0]], cost[names[3]], cost[names[2]])
    print(f"\nLogger CPU per dressing camera frame, MCAP + .rrd ({len(frames)} frames at 30 Hz, {rounds} rounds, rotating order;"
          " median (range); ratio: median of the per-round ratios)")
    print(f"\n| logger, .rrd content | logger CPU per frame | ratio to the logger of {BEFORE_VIEW} | goal |\n|---|---|---|---|")
    for v in names:
        ratios = [a / b for a, b in zip(cost[v], base)]
        goal = {names[0]: "baseline", names[3]: "<= 1.0x"}.get(v, "")
        print(f"| {v} | {statistics.median(cost[v]):.2f} ms ({min(cost[v]):.2f}-{max(cost[v]):.2f}) | "
              f"{statistics.median(ratios):.2f}x ({min(ratios):.2f}-{max(ratios):.2f}) | {goal} |")
    scene = [a / b for a, b in zip(full, noscene)]
    print(f"| the scene's share (with / without it) | | {statistics.median(scene):.2f}x ({min(scene):.2f}-{max(scene):.2f}) | <= 1.2x |")
    against = [a / b for a, b in zip(full, base)]

    def ms(v: list[float]) -> str:
        return f"{statistics.median(v):.2f} ms ({min(v):.2f}-{max(v):.2f})"

    return [report.Row(f"logger CPU per dressing camera frame with the .rrd: JPEG + PNG-16 + scene vs the logger of {BEFORE_VIEW}",
                       ms(full), ms(base), f"{statistics.median(against):.2f}x ({min(against):.2f}-{max(against):.2f})",
                       "<= 1.0x", max(against) <= 1.0),
            report.Row("logger CPU per dressing camera frame with the .rrd: with the scene vs without it",
                       ms(full), ms(noscene), f"{statistics.median(scene):.2f}x ({min(scene):.2f}-{max(scene):.2f})",
                       "<= 1.2x", max(scene) <= 1.2)]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller counts (for a smoke run)")
    ap.add_argument("--seconds", type=float, default=10.0, help="logger load duration")
    ap.add_argument("--rounds", type=int, default=6, help="rounds of each throughput comparison")
    ap.add_argument("--view-only", action="store_true", help="only the logger's Rerun-view cost table")
    ap.add_argument("--view-frames", type=int, default=60, help="dressing camera frames per view-cost round")
    ap.add_argument("--view-rounds", type=int, default=5, help="rounds of the view-cost table")
    args = ap.parse_args()
    port = free_port()
    endpoint = loopback(port)
    router = open_session(TransportConfig(mode="router", listen=(endpoint,)))
    try:
        if args.view_only:
            report.emit("transport", view_table(endpoint, router, n_frames=20 if args.quick else args.view_frames,
                                                rounds=2 if args.quick else args.view_rounds))
            return
        n_small, n_big, n_q = (5000, 100, 300) if args.quick else (50_000, 1000, 2000)
        rows = []
        r = throughput(64, n_small, endpoint, rounds=args.rounds)
        rows.append(("pub/sub 64 B", f"{r['bytes']:,.0f} msg/s", f"{r['raw']:,.0f} msg/s", f"{r['service']:,.0f} msg/s", r["ratios"], ">= 0.8"))
        r = throughput(1 << 20, n_big, endpoint, rounds=args.rounds)
        mb = 1.048576
        rows.append(("pub/sub 1 MiB", f"{r['bytes'] * mb:,.0f} MB/s", f"{r['raw'] * mb:,.0f} MB/s", f"{r['service'] * mb:,.0f} MB/s", r["ratios"], ">= 0.8"))
        q = query_latency(n_q, endpoint)
        rows.append(("query RTT median, inline handler", "", f"{q['raw'] * 1e6:,.0f} us", f"{q['inline'] * 1e6:,.0f} us", q["inline_ratios"], "<= 1.5"))
        rows.append(("query RTT median, worker pool", "", f"{q['raw'] * 1e6:,.0f} us", f"{q['pool'] * 1e6:,.0f} us", q["pool_ratios"], "<= 1.5"))
        print(f"\nThroughput: median of {args.rounds} rounds (rotating order); query round trips: {n_q} of each kind, taking turns"
              " query by query in rotating order, in 10 rounds; ratio: median of the per-round ratios (their range)")
        print("\n| measurement | raw zenoh, bytes only | raw zenoh + protobuf (baseline) | Service base | ratio to baseline | goal |")
        print("|---|---|---|---|---|---|")
        for name, a, b, c, ratios, goal in rows:
            spread = f" ({min(ratios):.2f}-{max(ratios):.2f})" if len(ratios) > 1 else ""
            print(f"| {name} | {a} | {b} | {c} | {statistics.median(ratios):.2f}x{spread} | {goal} |")
        secs = min(args.seconds, 3.0) if args.quick else args.seconds
        print("\n| logger load | seconds | image frames | small msgs | recorded / sent | lost | logger CPU per frame | logger CPU share | MCAP MB |\n|---|---|---|---|---|---|---|---|---|")
        for rrd in (False, True):
            r = logger_load(secs, endpoint, router, rrd=rrd)
            label = "MCAP + .rrd" if rrd else "MCAP only"
            print(f"| {label} | {r['wall_s']:.1f} | {r['frames']} | {r['small']} | {r['recorded']} / {r['expected']} | "
                  f"{r['expected'] - r['recorded']} | {r['cpu_ms_per_frame']:.2f} ms | {100 * r['cpu_share']:.0f}% | {r['mb']:.0f} |")
        view_rows = view_table(endpoint, router, n_frames=20 if args.quick else args.view_frames, rounds=2 if args.quick else args.view_rounds)
        figures = {"pub/sub 64 B": "64 B pub/sub, Service base vs raw zenoh + protobuf, msgs/s",
                   "pub/sub 1 MiB": "1 MiB pub/sub, Service base vs raw zenoh + protobuf, MB/s",
                   "query RTT median, inline handler": "query round trip (median), Service inline handler vs a raw queryable, us",
                   "query RTT median, worker pool": "query round trip (median), Service worker-pool handler vs a raw queryable, us"}
        report_rows = []
        for name, _, baseline, service, ratios, goal in rows:
            bound = float(goal.split()[1])  # ">= 0.8": every round's ratio at least 0.8
            met = min(ratios) >= bound if goal.startswith(">=") else max(ratios) <= bound
            span = f" ({min(ratios):.2f}-{max(ratios):.2f})" if len(ratios) > 1 else ""
            report_rows.append(report.Row(figures[name], service, baseline, f"{statistics.median(ratios):.2f}x{span}", goal, met))
        report.emit("transport", report_rows + view_rows)
    finally:
        router.close()


if __name__ == "__main__":
    main()
