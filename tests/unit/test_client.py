"""WorkerPool on a fake bus: workers found by tokens, kept busy, re-sends on death/busy/shutdown, exactly-once futures."""

import threading
import time

import pytest

from common import keys, messages
from common.client import WorkerPool
from common.messages import core_pb2
from common.queries import QueryContext
from common.service import Service, ServiceError
from common.testing import FakeBus


class Worker(Service):
    """Answers ``work`` with the request's stamp and its own name; ``mode`` makes it misbehave."""

    name = "worker"

    def __init__(self, bus, instance, *, threads=4):
        super().__init__(bus, None, instance=instance, status_period_s=3600)
        self.mode = "ok"
        self.gate = threading.Event()
        self.gate.set()
        self.seen: list[int] = []
        self.holding = threading.Event()
        self.queryable("work", self._work, core_pb2.Scalars, workers=threads)

    def _work(self, req: core_pb2.Scalars, ctx: QueryContext) -> core_pb2.Scalars:
        self.seen.append(req.stamp_ns)
        self.holding.set()
        if not self.gate.wait(30):
            raise ServiceError("handler", "gate never opened")
        if self.mode == "busy":
            raise ServiceError("busy", "too much")
        if self.mode == "shutdown":
            raise ServiceError("shutdown", "stopping")
        if self.mode == "invalid" or "bad" in req.values:
            raise ServiceError("validation", f"request {req.stamp_ns} is bad")
        return core_pb2.Scalars(stamp_ns=req.stamp_ns, values={"answer": 2.0 * req.stamp_ns})

    def kill(self) -> None:
        """As kill -9: the token goes, what it holds is never answered."""
        self.gate.clear()
        self.bus.drop_token(keys.alive(self.name, self.instance))
        self.bus.undeclare(next(h for h in self._handles if h[0] == "qbl" and h[1][0].endswith("/work")))


@pytest.fixture
def bus():
    return FakeBus()


def start_workers(bus, *names, **kw):
    out = []
    for n in names:
        w = Worker(bus, n, **kw)
        w.start()
        out.append(w)
    return out


def make_pool(bus, **kw):
    kw.setdefault("timeout_s", 10.0)
    return WorkerPool(bus, service="worker", queryable="work", reply_type=core_pb2.Scalars, **kw)


def req(i, **values):
    return core_pb2.Scalars(stamp_ns=i, values=values)


def test_every_request_answered_once_spread_over_the_live_workers(bus):
    a, b = start_workers(bus, "w-0", "w-1")
    with make_pool(bus, per_worker=2) as pool:
        assert pool.workers() == ["w-0", "w-1"]
        results = list(pool.map([req(i) for i in range(40)], timeout=20))
        assert [r.stamp_ns for r in results] == list(range(40))
        assert all(r.values["answer"] == 2.0 * r.stamp_ns for r in results)
        st = pool.stats()
        assert st.completed == 40 and st.failed == 0 and st.resent == 0 and st.late == 0
        assert st.workers["w-0"].done + st.workers["w-1"].done == 40
        assert st.workers["w-0"].done >= 5 and st.workers["w-1"].done >= 5  # both kept busy
        assert sorted(a.seen + b.seen) == list(range(40))  # each request ran once


def test_a_dead_workers_requests_are_resent_elsewhere_and_its_late_reply_dropped(bus):
    a, b = start_workers(bus, "w-0", "w-1", threads=1)
    a.gate.clear()  # w-0 will hold its request
    with make_pool(bus) as pool:
        futures = [pool.submit(req(i)) for i in range(6)]
        assert a.holding.wait(5)
        held = a.seen[0]
        a.bus.drop_token(keys.alive("worker", "w-0"))  # it dies holding `held`
        for f in futures:
            assert f.result(10).stamp_ns in range(6)
        assert all(f.worker == "w-1" for f in futures if f.result().stamp_ns == held)
        st = pool.stats()
        assert st.resent == 1 and st.workers["w-0"].resent == 1 and st.completed == 6
        assert st.alive == ["w-1"]
        a.gate.set()  # the "dead" worker answers after all: dropped and counted, the future already done
        deadline = time.monotonic() + 5
        while pool.stats().late == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert pool.stats().late == 1 and pool.stats().workers["w-0"].late == 1
        assert [f.result().stamp_ns for f in futures] == list(range(6))
        assert sorted(b.seen) == list(range(6))


def test_requests_in_flight_are_resent_when_a_router_of_the_session_goes(bus):
    # A query routed through a router that dies is never answered, while the worker's token stays live.
    bus.router_ids = {"r-old"}
    a, b = start_workers(bus, "w-0", "w-1", threads=1)
    a.gate.clear()  # w-0 holds its request: its reply is the one the dead router would have lost
    with make_pool(bus) as pool:
        futures = [pool.submit(req(i)) for i in range(4)]
        assert a.holding.wait(5)
        held = a.seen[0]
        time.sleep(0.5)  # the routers unchanged: nothing is re-sent
        assert pool.stats().resent == 0 and not futures[held].done()
        bus.router_ids = {"r-new"}  # restarted: a new id
        assert futures[held].result(5).stamp_ns == held and futures[held].worker == "w-1"
        assert [f.result(5).stamp_ns for f in futures] == list(range(4))
        st = pool.stats()
        assert st.completed == 4 and st.resent >= 1 and st.workers["w-0"].resent == 1 and st.alive == ["w-0", "w-1"]
        a.gate.set()


def test_busy_and_shutdown_replies_are_resent_validation_errors_returned(bus):
    a, b = start_workers(bus, "w-0", "w-1", threads=1)
    a.mode = "busy"
    with make_pool(bus) as pool:
        assert [r.stamp_ns for r in pool.map([req(i) for i in range(4)], timeout=10)] == [0, 1, 2, 3]
        assert pool.stats().workers["w-0"].resent >= 1 and pool.stats().workers["w-0"].done == 0
        a.mode = "shutdown"
        b.gate.clear()  # w-1 holds one request, so w-0 must take the next once its busy back-off ends
        futures = [pool.submit(req(i)) for i in range(4, 8)]
        deadline = time.monotonic() + 5
        while not pool.stats().workers["w-0"].draining and time.monotonic() < deadline:
            time.sleep(0.01)
        assert pool.stats().workers["w-0"].draining  # no more work for it until its token comes back
        b.gate.set()
        assert [f.result(10).stamp_ns for f in futures] == [4, 5, 6, 7] and all(f.worker == "w-1" for f in futures)
        with pytest.raises(ServiceError) as e:
            pool.submit(req(9, bad=1.0)).result(10)
        assert e.value.code == "validation" and "request 9 is bad" in str(e.value)
        assert pool.stats().failed == 1


def test_a_worker_that_appears_gets_work_at_once(bus):
    (a,) = start_workers(bus, "w-0", threads=1)
    a.gate.clear()
    with make_pool(bus) as pool:
        futures = [pool.submit(req(i)) for i in range(3)]
        assert a.holding.wait(5)
        (b,) = start_workers(bus, "w-1", threads=1)  # w-0 holds request 0; the new one takes the next
        assert futures[1].result(5).stamp_ns == 1 and futures[1].worker == "w-1"
        a.gate.set()
        assert [f.result(5).stamp_ns for f in futures] == [0, 1, 2]
        assert pool.stats().workers["w-1"].done >= 1


def test_no_live_worker_fails_with_unavailable_and_close_fails_the_rest(bus):
    pool = make_pool(bus, wait_workers_s=0.2)
    f = pool.submit(req(1))
    with pytest.raises(ServiceError) as e:
        f.result(5)
    assert e.value.code == "unavailable" and "no live worker worker for 0.2 s" in str(e.value)
    (a,) = start_workers(bus, "w-0")
    a.gate.clear()
    g = pool.submit(req(2))
    assert a.holding.wait(5)
    pool.close()
    with pytest.raises(ServiceError) as e:
        g.result(5)
    assert e.value.code == "shutdown"
    with pytest.raises(RuntimeError, match="closed"):
        pool.submit(req(3))
    a.gate.set()


def test_a_request_that_every_worker_loses_fails_after_max_attempts(bus):
    workers = start_workers(bus, "w-0", "w-1", threads=1)
    for w in workers:
        w.gate.clear()
    with make_pool(bus, max_attempts=2) as pool:
        f = pool.submit(req(1))
        for w in workers:
            assert w.holding.wait(5)
            w.bus.drop_token(keys.alive("worker", w.instance))
        with pytest.raises(ServiceError) as e:
            f.result(5)
        assert e.value.code == "unavailable" and "2 times" in str(e.value)
    for w in workers:
        w.gate.set()


def test_a_service_reports_its_pools_in_status_and_the_query_carries_its_timeout(bus):
    start_workers(bus, "w-0")

    class Caller(Service):
        name = "caller"

        def __init__(self, bus):
            super().__init__(bus, None, instance="caller-0", status_period_s=3600)
            self.pool = self.worker_pool("worker", "work", core_pb2.Scalars, timeout_s=7.5)

    c = Caller(bus)
    c.start()
    assert c.calls == ["worker/work"]
    assert c.pool.submit(req(5)).result(5).stamp_ns == 5
    m = c.status().metrics
    assert m["pool/worker/work/completed"] == 1 and m["pool/worker/work/worker/w-0/done"] == 1
    assert m["pool/worker/work/workers"] == 1
    c.stop()
    with pytest.raises(RuntimeError):
        c.pool.submit(req(6))
    seen = {}

    class Deadline(Service):
        name = "deadline"

        def __init__(self, bus):
            super().__init__(bus, None, instance="d-0", status_period_s=3600)
            self.queryable("q", self._q, core_pb2.Scalars)

        def _q(self, r, ctx):
            seen["left"] = ctx.remaining_s
            seen["cancelled"] = ctx.cancelled
            return r

    d = Deadline(bus)
    d.start()
    bus.get(keys.queryable("deadline", "d-0", "q"), *messages.encode(req(1)), timeout_s=3.0)
    assert 2.0 < seen["left"] <= 3.0 and not seen["cancelled"]
    d.stop()
