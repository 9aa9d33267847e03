"""Per-call costs on the hot paths, timed in one process against their baselines.

    python benchmarks/sample_path.py

1. One received 64 B ``Blob`` sample: the raw Zenoh callback (copy the payload, parse it) against
   the Service base's subscriber path (sample adapter, encoding check, schema lookup, parse,
   validation, counters, handler call), both called on the same stored ``zenoh.Sample``.
2. One publish: ``serialize + put`` against ``Output.publish`` (a put that does nothing, so only
   the Python around it is timed).
3. MuJoCo's warning counters on the dressing world's data: iterating ``d.warning`` against the
   array view ``d.warning.number``.
"""

from __future__ import annotations

import os
import sys
import time
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import zenoh  # noqa: E402

import report  # noqa: E402
from common import keys, messages  # noqa: E402
from common.bus import ZenohBus, _ZenohSample  # noqa: E402
from common.messages import core_pb2  # noqa: E402
from common.service import Service  # noqa: E402
from common.transport import TransportConfig, open_session  # noqa: E402

N = 200_000
COMPARED = (
    ("one received 64 B sample: the Service base's subscriber path vs the raw Zenoh callback, us a call",
     "Service subscriber path", "raw subscriber callback"),
    ("one 64 B publish: Output.publish vs serialize + put (the put a no-op), us a call",
     "Output.publish (put a no-op)", "raw serialize + put (put a no-op)"),
    ("MuJoCo's warning counters: the array view d.warning.number vs iterating d.warning, us a call",
     "d.warning.number.copy()", "iterate d.warning (one pass)"),
)
"""the rows of ``python -m benchmarks``'s table: (figure, ours, baseline), the last two keys of the costs below"""


def per_call_us(fn, n: int = N, repeat: int = 5) -> float:
    return min(timeit.repeat(fn, number=n, repeat=repeat)) / n * 1e6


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


def sample_costs() -> dict[str, float]:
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

        def service_cb(smp):
            on_sample(_ZenohSample(smp))

        def raw_cb(smp):
            core_pb2.Blob.FromString(smp.payload.to_bytes())

        src = _Source(ZenohBus(s, owns_session=False))
        src.out._pub = _NullPublisher()
        null = _NullPublisher()
        return {
            "raw subscriber callback": per_call_us(lambda: raw_cb(sample)),
            "Service subscriber path": per_call_us(lambda: service_cb(sample)),
            "raw serialize + put (put a no-op)": per_call_us(lambda: null.put(msg.SerializeToString())),
            "Output.publish (put a no-op)": per_call_us(lambda: src.out.publish(msg)),
        }


def warning_costs() -> dict[str, float]:
    from services.simulator import world as worlds

    d = worlds.make_world("dressing").reset(0).data
    return {
        "iterate d.warning (one pass)": per_call_us(lambda: [w.number for w in d.warning], n=2000),
        "d.warning.number.copy()": per_call_us(lambda: d.warning.number.copy(), n=20000),
    }


def main() -> None:
    print("\n| call | us per call (best of 5) |\n|---|---|")
    costs = {**sample_costs(), **warning_costs()}
    for name, us in costs.items():
        print(f"| {name} | {us:.2f} |")
    report.emit("sample_path", [report.Row(figure, f"{costs[ours]:.2f}", f"{costs[base]:.2f}", report.ratio(costs[ours], costs[base]),
                                           "", None) for figure, ours, base in COMPARED])
    os._exit(0)  # the stored sample outlives its session; skip the interpreter's teardown


if __name__ == "__main__":
    main()
