"""Per-call costs on the hot paths, timed in one process against their baselines.

    python benchmarks/sample_path.py [--rounds 9]

1. One received 64 B ``Blob`` sample: the raw Zenoh callback (copy the payload, parse it) against
   the Service base's subscriber path as its subscription runs it (the loop of
   ``common.bus._drain``: sample adapter, encoding check, schema lookup, parse, validation,
   counters, handler call), both on the same stored ``zenoh.Sample``; and a part of the adapter,
   ``str`` of a ``zenoh.Encoding`` against comparing two.
2. One publish: ``serialize + put`` against ``Output.publish`` (a put that does nothing, so only
   the Python around it is timed).
3. MuJoCo's warning counters on the dressing world's data: iterating ``d.warning`` against the
   array view ``d.warning.number``.

Each pair is timed in short rounds whose order rotates; printed: the median time a call, and the
median of the per-round ratios with their range.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import os
import statistics
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh  # noqa: E402

import report  # noqa: E402
from common import keys, messages  # noqa: E402
from common.bus import ZenohBus, _drain  # noqa: E402
from common.messages import core_pb2  # noqa: E402
from common.service import Service  # noqa: E402
from common.transport import TransportConfig, open_session  # noqa: E402

N = 50_000
"""calls a round"""
COMPARED = (
    ("one received 64 B sample: the Service base's subscriber path vs the raw Zenoh callback, us a call",
     "Service subscriber path", "raw subscriber callback"),
    ("a subscription's encoding check: comparing two zenoh.Encoding vs str of one, us a call",
     "sample.encoding == a stored Encoding", "str(sample.encoding)"),
    ("one 64 B publish: Output.publish vs serialize + put (the put a no-op), us a call",
     "Output.publish (put a no-op)", "raw serialize + put (put a no-op)"),
    ("MuJoCo's warning counters: the array view d.warning.number vs iterating d.warning, us a call",
     "d.warning.number.copy()", "iterate d.warning (one pass)"),
)
"""the rows of ``python -m benchmarks``'s table: (figure, ours, baseline), keys of the timers below"""


def per_call_us(fn, n: int = N) -> float:
    """us a call of ``fn``, over ``n`` calls (one round)."""
    t0 = time.perf_counter()
    for _ in itertools.repeat(None, n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


class _Replay:
    """A subscriber whose channel gives one stored sample ``n`` times, then says it is closed: what
    :func:`common.bus._drain` reads, so that the whole loop a subscription runs is timed."""

    def __init__(self, sample: zenoh.Sample, n: int):
        self.handler = self
        self.try_recv = functools.partial(next, itertools.repeat(sample, n), None)

    def recv(self):
        sample = self.try_recv()
        if sample is None:
            raise zenoh.ZError("closed")
        return sample


def drain_us(sample: zenoh.Sample, callback, n: int = N) -> float:
    """us a sample of the subscription loop handing ``n`` copies of ``sample`` to ``callback`` (one round)."""
    sub = _Replay(sample, n)
    t0 = time.perf_counter()
    _drain(sub, callback, threading.Event())  # type: ignore[arg-type]
    return (time.perf_counter() - t0) / n * 1e6


class _Sink(Service):
    name = "bench"

    def __init__(self, bus, key):
        super().__init__(bus, instance="sink-0", status_period_s=3600)
        self.count = 0
        self.input(key, self._on, core_pb2.Blob)

    def _on(self, msg, sample):
        self.count += 1


class _Source(Service):
    name = "bench"

    def __init__(self, bus):
        super().__init__(bus, instance="src-0", status_period_s=3600)
        self.out = self.output("blob", core_pb2.Blob)


class _NullPublisher:
    def put(self, payload: bytes) -> None:
        pass


def in_rounds(timers: dict[str, Callable[[], float]], rounds: int) -> dict[str, list[float]]:
    """Each timer's result (us a call) in ``rounds`` rounds, the timers' order rotating round by round."""
    names = list(timers)
    out: dict[str, list[float]] = {name: [] for name in names}
    for r in range(rounds):
        k = r % len(names)
        for name in names[k:] + names[:k]:
            out[name].append(timers[name]())
    return out


def sample_costs(rounds: int) -> dict[str, list[float]]:
    key = keys.stream("bench", "src-0", "blob")
    with open_session(TransportConfig()) as s:
        stored: list[zenoh.Sample] = []
        sub = s.declare_subscriber(key, stored.append)
        msg = core_pb2.Blob(seq=1, data=os.urandom(64))
        s.put(key, msg.SerializeToString(), encoding=zenoh.Encoding(messages.encoding_of(core_pb2.Blob)))
        deadline = time.monotonic() + 5
        while not stored and time.monotonic() < deadline:
            time.sleep(0.01)
        sub.undeclare()
        sample = stored[0]

        # the Service's per-sample callback, fed as ZenohBus.subscribe feeds it
        bus = ZenohBus(s, owns_session=False)
        captured = []
        bus.subscribe = lambda key_expr, callback: captured.append(callback)  # type: ignore[method-assign]
        _Sink(bus, key)
        on_sample = captured[0]

        def raw_cb(smp):
            core_pb2.Blob.FromString(smp.payload.to_bytes())

        src = _Source(ZenohBus(s, owns_session=False))
        src.out._pub = _NullPublisher()
        null = _NullPublisher()
        encoding, same = sample.encoding, zenoh.Encoding(messages.encoding_of(core_pb2.Blob))
        return in_rounds({
            "str(sample.encoding)": lambda: per_call_us(lambda: str(encoding)),
            "sample.encoding == a stored Encoding": lambda: per_call_us(lambda: encoding == same),
            "raw subscriber callback": lambda: per_call_us(lambda: raw_cb(sample)),
            "Service subscriber path": lambda: drain_us(sample, on_sample),
            "raw serialize + put (put a no-op)": lambda: per_call_us(lambda: null.put(msg.SerializeToString())),
            "Output.publish (put a no-op)": lambda: per_call_us(lambda: src.out.publish(msg)),
        }, rounds)


def warning_costs(rounds: int) -> dict[str, list[float]]:
    from services.simulator import world as worlds

    d = worlds.make_world("dressing").reset(0).data
    return in_rounds({
        "iterate d.warning (one pass)": lambda: per_call_us(lambda: [w.number for w in d.warning], n=500),
        "d.warning.number.copy()": lambda: per_call_us(lambda: d.warning.number.copy(), n=5000),
    }, rounds)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=9, help="rounds of each timing, in rotating order")
    args = ap.parse_args()
    costs = {**sample_costs(args.rounds), **warning_costs(args.rounds)}
    print(f"\n{args.rounds} rounds, rotating order: the median us a call; ratio: the median of the per-round ratios (their range)")
    print("\n| call | baseline | us a call | baseline's us a call | ratio |\n|---|---|---|---|---|")
    rows = []
    for figure, ours, base in COMPARED:
        ratios = [a / b for a, b in zip(costs[ours], costs[base])]
        ratio = f"{statistics.median(ratios):.3g}x ({min(ratios):.3g}-{max(ratios):.3g})"
        mine, theirs = f"{statistics.median(costs[ours]):.2f}", f"{statistics.median(costs[base]):.2f}"
        print(f"| {ours} | {base} | {mine} | {theirs} | {ratio} |")
        rows.append(report.Row(figure, mine, theirs, ratio, "", None))
    report.emit("sample_path", rows)
    os._exit(0)  # the stored sample outlives its session; skip the interpreter's teardown


if __name__ == "__main__":
    main()
