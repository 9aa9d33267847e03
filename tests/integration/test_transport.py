"""Transport behaviour between real processes: what a stopping service published is delivered."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from common import keys
from common.bus import ZenohBus
from common.messages import core_pb2
from common.service import Service
from common.testing import free_port
from common.transport import TransportConfig, loopback, open_session

from .conftest import REPO

# A service that publishes n samples as fast as it can and stops, as every service stops
# (runner.run_service: stop, then close the session). argv: endpoint, n, flush timeout.
CHILD = r"""
import sys
from common.bus import ZenohBus
from common.messages import core_pb2
from common.service import Service
from common.transport import TransportConfig, open_session

class Burst(Service):
    name = "burst"
    def __init__(self, bus):
        super().__init__(bus, instance="burst-0", status_period_s=3600)
        self.out = self.output("blob", core_pb2.Blob)

bus = ZenohBus(open_session(TransportConfig(connect=(sys.argv[1],))))
svc = Burst(bus)
svc.flush_timeout_s = float(sys.argv[3])
svc.start()
if not svc.out.wait_matched(30):
    sys.exit("no subscriber")
msg = core_pb2.Blob(data=bytes(48))
for i in range(int(sys.argv[2])):
    msg.seq = i
    svc.out.publish(msg)
svc.stop()
bus.close()
"""


class Sink(Service):
    name = "sink"

    def __init__(self, bus):
        super().__init__(bus, instance="sink-0", status_period_s=3600)
        self.seqs: list[int] = []
        self.input(keys.stream("burst", "burst-0", "blob"), lambda m, s: self.seqs.append(m.seq), core_pb2.Blob)


def _runs(flush_timeout_s: float, runs: int, n: int) -> list[int]:
    """How many samples the sink missed in each run."""
    endpoint = loopback(free_port())
    missed = []
    with open_session(TransportConfig(mode="router", listen=(endpoint,))):
        bus = ZenohBus(open_session(TransportConfig(connect=(endpoint,))))
        sink = Sink(bus)
        sink.start()
        try:
            for _ in range(runs):
                sink.seqs.clear()
                subprocess.run([sys.executable, "-c", CHILD, endpoint, str(n), str(flush_timeout_s)], cwd=REPO,
                               check=True, timeout=120)
                # the publisher has exited; give the sink's thread a moment for what it already read
                deadline = time.monotonic() + 2.0
                while len(sink.seqs) < n and time.monotonic() < deadline:
                    time.sleep(0.01)
                assert sink.seqs == sorted(sink.seqs), "out of order"
                missed.append(n - len(sink.seqs))
        finally:
            sink.stop()
            bus.close()
    return missed


def test_a_stopping_service_delivers_everything_it_published():
    """Service.stop flushes against every service's ping queryable before the session closes:
    every sample of a 50,000-sample burst arrives, in every run."""
    assert _runs(flush_timeout_s=5.0, runs=4, n=50_000) == [0, 0, 0, 0]


@pytest.mark.slow
def test_without_the_flush_a_closing_session_loses_its_tail():
    """The reason for the flush: with it disabled, some runs lose the end of the burst."""
    missed = _runs(flush_timeout_s=0.0, runs=6, n=50_000)
    assert any(m > 0 for m in missed), missed


def test_a_subscription_lives_until_undeclared_and_survives_its_callbacks_errors():
    """ZenohBus.subscribe: its samples keep coming when the caller drops the handle (as with Zenoh's callback
    subscribers), a callback that raises does not end it, and after ``undeclare`` returns nothing more is
    handled."""
    import gc

    endpoint = loopback(free_port())
    key = keys.stream("burst", "burst-0", "blob")
    with open_session(TransportConfig(mode="router", listen=(endpoint,))):
        pub_bus = ZenohBus(open_session(TransportConfig(connect=(endpoint,))))
        sub_bus = ZenohBus(open_session(TransportConfig(connect=(endpoint,))))
        try:
            kept, dropped = [], []

            def on_kept(s):
                kept.append(core_pb2.Blob.FromString(s.payload).seq)
                if len(kept) == 3:
                    raise RuntimeError("a callback's bug")

            handle = sub_bus.subscribe(key, on_kept)
            sub_bus.subscribe(key, lambda s: dropped.append(core_pb2.Blob.FromString(s.payload).seq))
            gc.collect()  # the second handle is gone
            pub = pub_bus.publisher(key, "application/protobuf;valet.Blob", block=True)
            deadline = time.monotonic() + 10
            while not pub.matched() and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.2)
            for i in range(10):
                pub.put(core_pb2.Blob(seq=i).SerializeToString())
            deadline = time.monotonic() + 10
            while (len(kept) < 10 or len(dropped) < 10) and time.monotonic() < deadline:
                time.sleep(0.01)
            assert kept == list(range(10)) and dropped == list(range(10))
            sub_bus.undeclare(handle)
            for i in range(10, 20):
                pub.put(core_pb2.Blob(seq=i).SerializeToString())
            deadline = time.monotonic() + 10
            while len(dropped) < 20 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert dropped == list(range(20)) and kept == list(range(10))
        finally:
            pub_bus.close()
            sub_bus.close()


def test_a_subscription_names_each_samples_encoding_when_they_change_from_sample_to_sample():
    """ZenohBus names a sample's encoding by the last one seen while it does not change: interleaved
    encodings on one subscription must each arrive under their own name."""
    endpoint = loopback(free_port())
    encodings = ["application/protobuf;valet.Blob", "application/protobuf;valet.Scalars", "text/plain",
                 "application/protobuf;valet.Blob", "application/octet-stream"]
    with open_session(TransportConfig(mode="router", listen=(endpoint,))):
        pub_bus = ZenohBus(open_session(TransportConfig(connect=(endpoint,))))
        sub_bus = ZenohBus(open_session(TransportConfig(connect=(endpoint,))))
        try:
            got: list[tuple[str, str, bytes]] = []
            sub_bus.subscribe("valet/enc/**", lambda s: got.append((s.key, s.encoding, s.payload)))
            pubs = [pub_bus.publisher(f"valet/enc/p{i}", enc, block=True) for i, enc in enumerate(encodings)]
            deadline = time.monotonic() + 10
            while not all(p.matched() for p in pubs) and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.2)
            order = [0, 0, 1, 2, 2, 3, 0, 4, 1, 3, 4, 4, 2]
            for n, i in enumerate(order):
                pubs[i].put(b"%d" % n)
                time.sleep(0.002)  # one sample at a time as well as backlogs: both ways through the loop
            for n, i in enumerate(order):
                pubs[i].put(b"%d" % (n + len(order)))
            deadline = time.monotonic() + 10
            while len(got) < 2 * len(order) and time.monotonic() < deadline:
                time.sleep(0.01)
            expected = {(f"valet/enc/p{i}", encodings[i], b"%d" % n) for n, i in enumerate(order + order)}
            assert len(got) == 2 * len(order) and set(got) == expected
        finally:
            pub_bus.close()
            sub_bus.close()
