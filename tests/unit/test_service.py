"""The Service base on a fake bus: declarations, decoding, validation, errors, status, shutdown."""

import logging
import math
import threading
import time

import pytest

from common import keys, messages
from common.messages import core_pb2, sim_pb2
from common.service import Service, ServiceError, UndeclaredKeyError, call, check_finite
from common.testing import FakeBus


class Echo(Service):
    name = "echo"

    def __init__(self, bus, **kw):
        super().__init__(bus, instance="echo-0", **kw)
        self.out = self.output("scalars", core_pb2.Scalars)
        self.seen = []
        self.input(keys.stream("src", "src-0", "scalars"), self._on_scalars, core_pb2.Scalars)
        self.release = threading.Event()
        self.release.set()
        self.entered = threading.Event()
        self.queryable("double", self._double, core_pb2.Scalars)
        self.queryable("inline", self._double, core_pb2.Scalars, workers=0)

    def _on_scalars(self, msg, sample):
        self.seen.append(msg)
        self.out.publish(msg)

    def _double(self, req, ctx):
        self.entered.set()
        self.release.wait(10)
        if "fail" in req.values:
            raise ServiceError("validation", "asked to fail")
        if "boom" in req.values:
            raise RuntimeError("bug")
        return core_pb2.Scalars(values={k: 2 * v for k, v in req.values.items()})


@pytest.fixture
def svc():
    bus = FakeBus()
    s = Echo(bus, status_period_s=3600)
    s.start()
    yield s
    s.stop()


SRC = keys.stream("src", "src-0", "scalars")


def put(bus, key, msg):
    bus.put(key, *messages.encode(msg))


def test_declares_token_status_and_queryable(svc):
    bus = svc.bus
    assert keys.alive("echo", "echo-0") in bus.tokens
    assert keys.status("echo", "echo-0") in bus.publishers
    assert any(k == keys.queryable("echo", "echo-0", "double") for k, _ in bus.queryables)
    first = messages.decode(bus.published(keys.status("echo", "echo-0"))[0].payload, bus.publishers[keys.status("echo", "echo-0")])
    assert first.state == "running" and first.service == "echo"


def test_publish_on_undeclared_key_is_refused(svc):
    with pytest.raises(UndeclaredKeyError):
        svc.publish("not-declared", core_pb2.Scalars())
    with pytest.raises(TypeError):
        svc.out.publish(core_pb2.Status())
    svc.publish("scalars", core_pb2.Scalars(stamp_ns=5))
    assert len(svc.bus.published(svc.out.key)) == 1


def test_valid_input_is_delivered_and_forwarded(svc):
    put(svc.bus, SRC, core_pb2.Scalars(stamp_ns=7, values={"a": 1.0}))
    assert [m.stamp_ns for m in svc.seen] == [7]
    assert messages.decode(svc.bus.published(svc.out.key)[0].payload, messages.encoding_of(core_pb2.Scalars)).values["a"] == 1.0


def test_bad_inputs_are_counted_by_cause_logged_once_and_service_keeps_serving(svc, caplog):
    caplog.set_level(logging.WARNING)
    bus = svc.bus
    for _ in range(3):
        bus.put(SRC, b"\xff\xfe\xfd", "application/protobuf;valet.Scalars")  # corrupt
    bus.put(SRC, b"abc", "text/plain")  # wrong encoding
    bus.put(SRC, b"abc", "application/protobuf;no.Such")  # unknown schema
    put(bus, SRC, core_pb2.Status())  # wrong type
    put(bus, SRC, core_pb2.Scalars(values={"x": math.nan}))  # NaN
    svc.max_payload_bytes = 1024
    bus.put(SRC, b"\x00" * 4096, "application/protobuf;valet.Scalars")  # too large
    put(bus, SRC, core_pb2.Scalars(stamp_ns=9))  # still served
    assert svc.errors == {"decode": 3, "encoding": 1, "schema": 1, "type": 1, "validation": 1, "size": 1}
    assert [m.stamp_ns for m in svc.seen] == [9]
    decode_lines = [r for r in caplog.records if "(decode)" in r.getMessage()]
    assert len(decode_lines) == 1 and SRC in decode_lines[0].getMessage()
    assert all(r.exc_info is None for r in caplog.records)
    st = svc.status()
    assert st.errors == 8 and st.error_counts["decode"] == 3 and "size" in st.last_error


def test_a_storm_of_rejections_on_ever_new_keys_logs_a_bounded_number_of_lines(svc, caplog):
    from common.service import MAX_LOGGED_CAUSES

    caplog.set_level(logging.WARNING)
    for i in range(MAX_LOGGED_CAUSES + 200):
        svc.record_error("decode", f"valet/src/src-{i}/scalars", "x" * 10_000)
    assert svc.errors == {"decode": MAX_LOGGED_CAUSES + 200}
    assert len(caplog.records) == MAX_LOGGED_CAUSES + 1 and "counted in status only" in caplog.records[-1].getMessage()
    assert len(svc.status().last_error) < 400  # a reason quoting what the sender sent is cut


def test_queries_reply_ok_or_error_never_silence(svc):
    key = keys.queryable("echo", "echo-0", "double")
    ok = call(svc.bus, key, core_pb2.Scalars(values={"a": 2.0}), core_pb2.Scalars, timeout_s=5)
    assert ok[0].values["a"] == 4.0
    with pytest.raises(ServiceError) as e:
        call(svc.bus, key, core_pb2.Scalars(values={"fail": 1.0}), core_pb2.Scalars, timeout_s=5)
    assert e.value.code == "validation" and "asked to fail" in str(e.value)
    with pytest.raises(ServiceError) as e:
        call(svc.bus, key, core_pb2.Scalars(values={"boom": 1.0}), core_pb2.Scalars, timeout_s=5)
    assert e.value.code == "handler" and "RuntimeError" in str(e.value)
    for payload, enc, code in [(b"\x01\x02garbage", messages.encoding_of(core_pb2.Scalars), "decode"),
                               (None, "", "decode"),
                               (b"xx", "application/protobuf;nope.Nope", "schema")]:
        replies = svc.bus.query(key, payload, enc)
        assert len(replies) == 1 and not replies[0].ok
        err = messages.decode(replies[0].payload, replies[0].encoding, core_pb2.ErrorReply)
        assert err.code == code and err.key == key
    assert svc.status().queries == 6


def test_stop_answers_queries_in_flight_and_refuses_new_ones():
    bus = FakeBus()
    s = Echo(bus, status_period_s=3600)
    s.start()
    key = keys.queryable("echo", "echo-0", "double")
    s.release.clear()
    result = {}
    t = threading.Thread(target=lambda: result.setdefault("r", bus.query(key, *messages.encode(core_pb2.Scalars(values={"a": 1.0})), timeout_s=10)))
    t.start()
    stopper = threading.Thread(target=s.stop)
    assert s.entered.wait(5)  # the query is in flight: its handler runs (a queued one would be refused)
    stopper.start()
    threading.Event().wait(0.1)
    late = bus.query(key, *messages.encode(core_pb2.Scalars(values={"a": 1.0})), timeout_s=1)
    s.release.set()
    t.join(10)
    stopper.join(10)
    assert result["r"][0].ok  # the one in flight got its answer
    # a query arriving while stopping is refused with a reason
    assert len(late) == 1 and not late[0].ok
    assert messages.decode(late[0].payload, late[0].encoding, core_pb2.ErrorReply).code == "shutdown"
    assert keys.alive("echo", "echo-0") not in bus.tokens


def test_check_finite_walks_nested_and_repeated_fields():
    req = sim_pb2.RolloutRequest(world="dressing", params={"a": 1.0})
    req.trajectory.positions.extend([0.0, 1.0, 2.0])
    check_finite(req)
    req.trajectory.positions.append(math.inf)
    with pytest.raises(ServiceError, match="trajectory.positions"):
        check_finite(req)
    with pytest.raises(ServiceError, match="params"):
        check_finite(sim_pb2.RolloutRequest(params={"b": math.nan}))


def test_inputs_of_any_type_one_type_and_raw_bytes_each_take_their_own_and_count_the_rest():
    """The three schema checks of an input (any registered type, one type, raw bytes) on one bus."""

    class Three(Service):
        name = "three"

        def __init__(self, bus):
            super().__init__(bus, instance="three-0", status_period_s=3600)
            self.got = {"any": [], "blob": [], "raw": []}
            self.input("valet/src/*/any", lambda m, s: self.got["any"].append(m), name="any")
            self.input("valet/src/*/blob", lambda m, s: self.got["blob"].append(m), core_pb2.Blob, name="blob")
            self.input("valet/src/*/raw", lambda m, s: self.got["raw"].append((m, s.payload)), raw=True, name="raw")

    bus = FakeBus()
    svc = Three(bus)
    svc.start()
    try:
        put(bus, "valet/src/a/any", core_pb2.Scalars(values={"x": 1.0}))
        put(bus, "valet/src/a/any", core_pb2.Blob(seq=2))
        put(bus, "valet/src/a/any", core_pb2.Scalars(values={"x": math.inf}))  # validation
        bus.put("valet/src/a/any", b"abc", "application/protobuf;no.Such")  # schema
        put(bus, "valet/src/a/blob", core_pb2.Blob(seq=3))
        put(bus, "valet/src/a/blob", core_pb2.Scalars())  # type
        bus.put("valet/src/a/blob", b"\xff\xfe", messages.encoding_of(core_pb2.Blob))  # decode
        put(bus, "valet/src/a/raw", core_pb2.Blob(seq=4))
        bus.put("valet/src/a/raw", b"abc", "text/plain")  # encoding
        assert [type(m).__name__ for m in svc.got["any"]] == ["Scalars", "Blob"]
        assert [m.seq for m in svc.got["blob"]] == [3]
        assert svc.got["raw"] == [(None, core_pb2.Blob(seq=4).SerializeToString())]
        assert svc.errors == {"validation": 1, "schema": 1, "type": 1, "decode": 1, "encoding": 1}
        assert svc.status().received == 4
    finally:
        svc.stop()


def test_status_counts_and_rates(svc):
    for i in range(5):
        put(svc.bus, SRC, core_pb2.Scalars(stamp_ns=i))
    st = svc.status()
    assert st.received == 5 and st.published >= 6 and st.received_per_s > 0 and st.pid > 0 and st.uptime_ns > 0


def test_inline_queryable_answers_on_the_calling_thread(svc):
    key = keys.queryable("echo", "echo-0", "inline")
    assert call(svc.bus, key, core_pb2.Scalars(values={"a": 3.0}), core_pb2.Scalars, timeout_s=5)[0].values["a"] == 6.0
    with pytest.raises(ServiceError) as e:
        call(svc.bus, key, core_pb2.Scalars(values={"fail": 1.0}), core_pb2.Scalars, timeout_s=5)
    assert e.value.code == "validation"
    assert svc.status().queries == 2 and svc._inflight == 0


def test_ping_answers_status_even_while_stopping_and_stop_flushes_after_the_last_publish():
    bus = FakeBus()
    s = Echo(bus, status_period_s=3600)
    s.start()
    ping = keys.queryable("echo", "echo-0", keys.Topic.PING)
    (reply,) = bus.query(ping, None, "")
    assert reply.ok and messages.decode(reply.payload, reply.encoding, core_pb2.Status).state == "running"
    n_status = len(bus.published(keys.status("echo", "echo-0")))
    order = []

    def flush(selector, timeout_s):
        (r,) = bus.query(ping, None, "")  # as the flush reaches this service's own ping
        state = messages.decode(r.payload, r.encoding, core_pb2.Status).state
        order.append(("flush", selector, len(bus.published(keys.status("echo", "echo-0"))), state))

    bus.flush = flush
    s.stop()
    # the flush came after the final status, went to every service's ping queryable, and was answered
    assert order == [("flush", keys.any_ping(), n_status + 1, "stopping")]
    assert s.errors == {} and s.status().queries == 0  # pings are not counted as the service's work


class Slow(Service):
    """Inputs in each mode with a handler that waits on a gate (a stand-in for 50 ms of work)."""

    name = "slow"

    def __init__(self, bus, **kw):
        super().__init__(bus, None, instance="slow-0", status_period_s=3600)
        self.gate = threading.Event()
        self.threads: list[str] = []
        self.seen: dict[str, list[int]] = {"queue": [], "drop": [], "latest": []}
        self.input(SRC, self._make("queue"), core_pb2.Scalars, mode="queue", name="q")
        self.input(keys.stream("src", "src-0", "drop"), self._make("drop"), core_pb2.Scalars, mode="queue",
                   when_full="drop", max_bytes=30, name="d")
        self.input(keys.stream("src", "src-0", "latest"), self._make("latest"), core_pb2.Scalars, mode="latest", name="l")

    def _make(self, kind):
        def handler(msg, sample):
            self.threads.append(threading.current_thread().name)
            self.gate.wait(10)
            if msg.stamp_ns == 13:
                raise RuntimeError("bug on 13")
            self.seen[kind].append(msg.stamp_ns)
        return handler


def test_queue_and_latest_inputs_run_off_the_delivery_thread_count_drops_and_drain_on_stop():
    bus = FakeBus()
    s = Slow(bus)
    s.start()
    payload = lambda i: messages.encode(core_pb2.Scalars(stamp_ns=i, values={"v": 1.0}))  # noqa: E731  ~12 bytes
    t0 = time.monotonic()
    for i in range(10, 15):
        bus.put(SRC, *payload(i))  # returns at once although the handler is blocked
        bus.put(keys.stream("src", "src-0", "drop"), *payload(i))
        bus.put(keys.stream("src", "src-0", "latest"), *payload(i))
    assert time.monotonic() - t0 < 1.0
    m = s.status().metrics
    assert m["input/d/dropped"] >= 2  # 30 bytes hold two samples while the handler waits
    assert m["input/l/skipped"] >= 3  # only the newest waits; the one in the handler is not skipped
    assert m["input/q/dropped"] == 0 and m["input/q/queued_bytes"] > 0
    s.gate.set()
    s.stop()  # drains: every queued sample handled before stop returns
    assert s.seen["queue"] == [10, 11, 12, 14]  # 13 raised: counted, the next one handled
    assert 1 <= s.errors["handler"] <= 3 and set(s.errors) == {"handler"}
    assert s.seen["latest"][-1] == 14 and len(s.seen["latest"]) <= 2
    after = s.status().metrics
    assert after["input/d/handled"] + after["input/d/dropped"] == 5 and after["input/q/handled"] == 5
    assert after["input/l/handled"] + after["input/l/skipped"] == 5
    assert all(t.startswith("input-") for t in s.threads)


def test_a_query_that_waited_past_stop_is_refused_and_a_long_handler_sees_cancelled():
    bus = FakeBus()
    seen = {}

    class Long(Service):
        name = "long"

        def __init__(self, bus):
            super().__init__(bus, None, instance="long-0", status_period_s=3600)
            self.started = threading.Event()
            self.queryable("run", self._run, core_pb2.Scalars, workers=1)

        def _run(self, req, ctx):
            self.started.set()
            while True:  # a rollout: one unit of work, then a check
                time.sleep(0.01)
                try:
                    ctx.check()
                except ServiceError as exc:
                    seen["code"] = exc.code
                    raise

    s = Long(bus)
    s.start()
    key = keys.queryable("long", "long-0", "run")
    replies = {}
    threads = [threading.Thread(target=lambda i=i: replies.setdefault(i, bus.query(key, *messages.encode(core_pb2.Scalars()), timeout_s=10)))
               for i in range(2)]
    threads[0].start()
    assert s.started.wait(5)
    threads[1].start()  # waits behind the first for the only thread
    time.sleep(0.05)
    t0 = time.monotonic()
    s.stop()
    for t in threads:
        t.join(10)
    assert time.monotonic() - t0 < 2.0
    codes = sorted(messages.decode(r[0].payload, r[0].encoding, core_pb2.ErrorReply).code for r in replies.values())
    assert codes == ["shutdown", "shutdown"] and seen["code"] == "shutdown"


def test_handler_threads_run_in_order_survive_a_raising_handler_and_finish_their_queue_at_shutdown(caplog):
    from common.queries import HandlerThreads

    pool = HandlerThreads(1, "t")
    done: list[int] = []
    release = threading.Event()
    pool.submit(release.wait, 10)  # holds the only thread while the rest queue up
    for i in range(5):
        pool.submit(done.append, i)
    pool.submit(lambda: 1 / 0)
    pool.submit(done.append, 5)
    assert done == []
    release.set()
    with caplog.at_level(logging.ERROR, logger="valet.queries"):
        pool.shutdown(timeout_s=10)  # returns once what was queued before it has run
    assert done == [0, 1, 2, 3, 4, 5]
    assert any("ZeroDivisionError" in (r.exc_text or "") for r in caplog.records)
    with pytest.raises(RuntimeError):
        pool.submit(done.append, 6)
    assert not any(t.name.startswith("t_") for t in threading.enumerate())


def test_a_query_context_parses_the_callers_timeout_only_once_the_shortest_could_have_passed():
    from common.queries import QueryContext

    class Query:
        reads = 0

        @property
        def parameters(self):
            Query.reads += 1
            return {"timeout_ms": "5"}

    class Owner:
        stopping, name, instance = False, "svc", "svc-0"

    q = Query()
    QueryContext("k", Owner(), q, received_s=time.monotonic() + 3600).check()  # it has waited less than 1 ms
    assert Query.reads == 0
    QueryContext("k", Owner(), q, received_s=time.monotonic() - 0.002).check()  # its 5 ms have not passed
    with pytest.raises(ServiceError) as info:
        QueryContext("k", Owner(), q, received_s=time.monotonic() - 0.01).check()
    assert info.value.code == "timeout" and Query.reads == 2
