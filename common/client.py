"""WorkerPool: requests in, replies out, spread over the live instances of one service.

Workers are found by their liveliness tokens (``<ns>/alive/<service>/*``), not by configuration,
so a process started on any host adds capacity the moment its token appears. The pool keeps
every live worker busy (``per_worker`` requests in flight each) and:

- re-sends at once, elsewhere, every request of a worker whose token goes (``kill -9``: the
  router notices in milliseconds; a hung worker at its 1 s lease), and every request answered
  ``busy`` or ``shutdown``;
- re-sends every request in flight when the routers of its session change: a query routed through
  a router that died, or sent while it was away, was seen never to be answered, nor finished, while
  the worker's token stayed live over a direct peer link (the launcher restarting the router under a
  running system, tests/integration/test_faults.py);
- hands every other error reply (``validation``, ``diverged``, ...) to the caller unchanged, as a
  :class:`~common.errors.ServiceError` on the future;
- completes every future exactly once: a reply that arrives after its request was re-sent
  elsewhere (or already answered) is dropped and counted (``late``);
- fails a request with ``unavailable`` when no worker has been live for ``wait_workers_s``, or
  when it was re-sent ``max_attempts`` times.

Its counters (per worker: done, re-sent, in flight; totals; throughput) go into the status of the
service that declared it (:meth:`common.service.Service.worker_pool`) or are read with
:meth:`WorkerPool.stats`.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
from concurrent.futures import Future
from typing import Generic, Iterable, Iterator, TypeVar

from google.protobuf.message import Message

from common import keys, messages
from common.bus import Bus, PendingGet, RawReply
from common.errors import ServiceError
from common.queries import error_of

M = TypeVar("M", bound=Message)

RESEND_CODES = frozenset({"busy", "shutdown"})
"""error replies that mean "not now, not here": the request goes to another worker"""
BUSY_BACKOFF_S = 0.05
"""a worker that answered busy (or lost a request without answering) gets no work for this long"""
RATE_WINDOW_S = 10.0
"""throughput is measured over the completions of this window, seconds"""
ROUTER_CHECK_S = 0.25
"""while requests are in flight, the dispatcher looks this often at the session's routers"""


class PoolFuture(Future, Generic[M]):
    """A :class:`concurrent.futures.Future` of one request; once done, ``worker`` names who answered."""

    def __init__(self) -> None:
        super().__init__()
        self.worker = ""
        """instance that answered (or gave the error), "" when no worker did"""
        self.attempts = 0
        """times the request was sent (1 unless it was re-sent)"""


@dataclasses.dataclass
class WorkerStats:
    """What the pool knows of one worker."""

    instance: str
    alive: bool = True
    draining: bool = False
    """it answered ``shutdown``: no work until its token comes back"""
    inflight: int = 0
    sent: int = 0
    done: int = 0
    """requests it answered for good (a result or an error handed to the caller)"""
    resent: int = 0
    """requests taken back from it and sent elsewhere (its token went, it was busy or stopping)"""
    late: int = 0
    """replies it sent after its request had been re-sent or answered (dropped)"""


@dataclasses.dataclass(frozen=True)
class PoolStats:
    workers: dict[str, WorkerStats]
    submitted: int
    completed: int
    failed: int
    resent: int
    late: int
    pending: int
    inflight: int
    per_s: float
    """completions per second over the last RATE_WINDOW_S"""

    @property
    def alive(self) -> list[str]:
        return sorted(w.instance for w in self.workers.values() if w.alive)


class _Job:
    __slots__ = ("payload", "encoding", "future", "attempts", "last_worker", "done")

    def __init__(self, payload: bytes, encoding: str, future: PoolFuture):
        self.payload = payload
        self.encoding = encoding
        self.future = future
        self.attempts = 0
        self.last_worker = ""
        self.done = False


class _Attempt:
    __slots__ = ("job", "worker", "replies", "stale", "settled", "pending")

    def __init__(self, job: _Job, worker: WorkerStats):
        self.job = job
        self.worker = worker
        self.replies: list[RawReply] = []
        self.stale = False
        """re-sent elsewhere, answered already, or consumed: its replies no longer complete the job"""
        self.settled = False
        """its answer (or the query's end) was handled: what comes after is ignored"""
        self.pending: PendingGet | None = None


class WorkerPool(Generic[M]):
    """Queries spread over the live instances of ``service`` on their ``queryable``; see the module docstring."""

    def __init__(
        self,
        bus: Bus,
        *,
        service: str,
        queryable: str,
        reply_type: type[M],
        timeout_s: float,
        per_worker: int = 1,
        namespace: str = keys.DEFAULT_NAMESPACE,
        max_attempts: int = 8,
        wait_workers_s: float = 30.0,
    ):
        if per_worker < 1:
            raise ValueError(f"per_worker must be >= 1, got {per_worker}")
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.bus = bus
        self.service = service
        self.queryable = queryable
        self.reply_type = reply_type
        self.timeout_s = float(timeout_s)
        self.per_worker = per_worker
        self.namespace = namespace
        self.max_attempts = max_attempts
        self.wait_workers_s = wait_workers_s
        self._cv = threading.Condition()
        self._workers: dict[str, WorkerStats] = {}
        self._inflight: dict[str, set[_Attempt]] = {}
        self._refused_until: dict[str, float] = {}
        self._pending: collections.deque[_Job] = collections.deque()
        self._submitted = self._completed = self._failed = self._resent = self._late = 0
        self._completions: collections.deque[float] = collections.deque()
        self._no_worker_since = time.monotonic()
        self._routers = bus.routers()
        self._routers_checked = time.monotonic()
        self._closed = False
        self._thread = threading.Thread(target=self._dispatch_loop, name=f"pool-{service}-{queryable}", daemon=True)
        self._thread.start()
        self._watch = bus.watch_alive(keys.any_alive(service, ns=namespace), self._on_token)

    # ------------------------------------------------------------- public
    def submit(self, request: Message) -> PoolFuture[M]:
        """Queue ``request`` for the next free worker; the future holds its reply or its ServiceError."""
        payload, encoding = messages.encode(request)
        fut: PoolFuture[M] = PoolFuture()
        with self._cv:
            if self._closed:
                raise RuntimeError(f"worker pool of {self.service}/{self.queryable} is closed")
            self._pending.append(_Job(payload, encoding, fut))
            self._submitted += 1
            self._cv.notify_all()
        return fut

    def map(self, requests: Iterable[Message], *, timeout: float | None = None) -> Iterator[M]:
        """Submit every request at once; yield their replies in order (raising a failed one's ServiceError)."""
        futures = [self.submit(r) for r in requests]

        def results() -> Iterator[M]:
            for f in futures:
                yield f.result(timeout)

        return results()

    def workers(self) -> list[str]:
        """Instances whose tokens are live now."""
        with self._cv:
            return sorted(i for i, w in self._workers.items() if w.alive)

    def wait_for_workers(self, n: int, timeout_s: float) -> bool:
        """Block until at least ``n`` workers are live (or ``timeout_s`` passes)."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while sum(w.alive for w in self._workers.values()) < n:
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return False
                self._cv.wait(left)
            return True

    def stats(self) -> PoolStats:
        with self._cv:
            now = time.monotonic()
            self._trim_rate(now)
            workers = {i: dataclasses.replace(w, inflight=len(self._inflight[i])) for i, w in self._workers.items()}
            return PoolStats(
                workers=workers, submitted=self._submitted, completed=self._completed, failed=self._failed,
                resent=self._resent, late=self._late, pending=len(self._pending),
                inflight=sum(len(s) for s in self._inflight.values()), per_s=len(self._completions) / RATE_WINDOW_S,
            )

    def metrics(self, prefix: str = "") -> dict[str, float]:
        """The counters as status metrics (``<prefix>completed``, ``<prefix>worker/<instance>/done``, ...)."""
        s = self.stats()
        m = {f"{prefix}{k}": float(getattr(s, k)) for k in
             ("submitted", "completed", "failed", "resent", "late", "pending", "inflight", "per_s")}
        m[f"{prefix}workers"] = float(len(s.alive))
        for inst, w in s.workers.items():
            for k in ("done", "resent", "inflight", "late"):
                m[f"{prefix}worker/{inst}/{k}"] = float(getattr(w, k))
        return m

    def close(self) -> None:
        """Stop: every unfinished future fails with ``shutdown``; the watch and the dispatcher end."""
        with self._cv:
            if self._closed:
                return
            self._closed = True
            jobs = list(self._pending)
            self._pending.clear()
            attempts = [a for s in self._inflight.values() for a in s]
            for a in attempts:
                a.stale = True
                jobs.append(a.job)
            for s in self._inflight.values():
                s.clear()
            for j in jobs:
                j.done = True
            self._cv.notify_all()
        for j in jobs:
            j.future.set_exception(ServiceError("shutdown", f"worker pool of {self.service}/{self.queryable} closed"))
        for a in attempts:
            if a.pending is not None:
                try:
                    a.pending.cancel()
                except Exception:
                    pass
        try:
            self.bus.undeclare(self._watch)
        except Exception:
            pass
        if threading.current_thread() is not self._thread:
            self._thread.join(5.0)

    def __enter__(self) -> "WorkerPool[M]":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------- liveliness
    def _on_token(self, key: str, alive: bool) -> None:
        try:
            instance = keys.parse(key).instance
        except keys.KeyError_:
            return
        failures: list[tuple[_Job, ServiceError]] = []
        with self._cv:
            if self._closed:
                return
            w = self._workers.get(instance)
            if alive:
                if w is None:
                    w = self._workers[instance] = WorkerStats(instance)
                    self._inflight[instance] = set()
                w.alive, w.draining = True, False
                self._refused_until.pop(instance, None)
            elif w is not None:
                w.alive = False
                # Its requests go elsewhere now; a reply that still comes from it is late.
                for a in list(self._inflight[instance]):
                    self._requeue_locked(a, f"{instance} went away", failures)
                self._inflight[instance].clear()
                if not any(x.alive and not x.draining for x in self._workers.values()):
                    self._no_worker_since = time.monotonic()
            self._cv.notify_all()
        _fail(failures)

    # ------------------------------------------------------------ dispatch
    def _usable_locked(self, now: float) -> list[WorkerStats]:
        return [
            w for w in self._workers.values()
            if w.alive and not w.draining and self._refused_until.get(w.instance, 0.0) <= now
            and len(self._inflight[w.instance]) < self.per_worker
        ]

    def _assign_locked(self, now: float) -> list[_Attempt]:
        sends = []
        while self._pending:
            free = self._usable_locked(now)
            if not free:
                break
            job = self._pending[0]
            # Elsewhere than last time if possible, then the least loaded, then the least used.
            w = min(free, key=lambda x: (x.instance == job.last_worker, len(self._inflight[x.instance]), x.sent, x.instance))
            self._pending.popleft()
            a = _Attempt(job, w)
            job.attempts += 1
            job.last_worker = w.instance
            job.future.attempts = job.attempts
            w.sent += 1
            self._inflight[w.instance].add(a)
            sends.append(a)
        return sends

    def _next_wakeup_locked(self, now: float) -> float:
        waits = [t - now for t in self._refused_until.values() if t > now]
        if self._pending and not any(w.alive and not w.draining for w in self._workers.values()):
            waits.append(self._no_worker_since + self.wait_workers_s - now)
        return max(0.001, min(waits)) if waits else 1.0

    def _expire_locked(self, now: float) -> list[_Job]:
        """Jobs that waited ``wait_workers_s`` with no live worker: failed."""
        if not self._pending or any(w.alive and not w.draining for w in self._workers.values()):
            return []
        if now - self._no_worker_since < self.wait_workers_s:
            return []
        jobs = list(self._pending)
        self._pending.clear()
        for j in jobs:
            j.done = True
            self._failed += 1
        return jobs

    def _routers_changed_locked(self, routers: frozenset[str]) -> list[tuple[_Job, ServiceError]]:
        """Every request in flight back in line if the session's routers changed since the last look: one went
        (a query routed through it is lost), or one came (a query sent while it was away took a dead route)."""
        failures: list[tuple[_Job, ServiceError]] = []
        before, self._routers = self._routers, routers
        if routers != before:
            gone, came = before - routers, routers - before
            why = (f"router {min(gone)[:8]} went away" if gone else f"router {min(came)[:8]} came") + \
                " (a query routed meanwhile may never be answered)"
            for attempts in self._inflight.values():
                for a in list(attempts):
                    self._requeue_locked(a, why, failures)
                attempts.clear()
        return failures

    def _dispatch_loop(self) -> None:
        while True:
            failures: list[tuple[_Job, ServiceError]] = []
            if time.monotonic() - self._routers_checked >= ROUTER_CHECK_S:
                # Outside the lock: the session's info call waits on Zenoh, whose callback threads wait on the lock.
                routers = self.bus.routers()
                self._routers_checked = time.monotonic()
                with self._cv:
                    failures = self._routers_changed_locked(routers)
            with self._cv:
                while True:
                    if self._closed:
                        return
                    now = time.monotonic()
                    expired = self._expire_locked(now)
                    sends = self._assign_locked(now)
                    if sends or expired or failures:
                        break
                    wait = self._next_wakeup_locked(now)
                    if any(self._inflight.values()):
                        due = self._routers_checked + ROUTER_CHECK_S - now
                        if due <= 0:
                            break  # time to look at the routers
                        wait = min(wait, due)
                    self._cv.wait(wait)
            _fail(failures)
            for j in expired:
                j.future.set_exception(ServiceError(
                    "unavailable", f"no live {self.service} worker for {self.wait_workers_s:g} s"))
            for a in sends:
                self._send(a)

    def _send(self, a: _Attempt) -> None:
        selector = keys.queryable(self.service, a.worker.instance, self.queryable, ns=self.namespace)
        try:
            a.pending = self.bus.get_async(selector, a.job.payload, a.job.encoding, self.timeout_s,
                                           lambda r: self._on_reply(a, r), lambda: self._on_done(a))
        except Exception as exc:  # the session is closing, or refused the query: as if lost
            failures: list[tuple[_Job, ServiceError]] = []
            with self._cv:
                if not a.stale:
                    self._inflight[a.worker.instance].discard(a)
                    self._refused_until[a.worker.instance] = time.monotonic() + BUSY_BACKOFF_S
                    self._requeue_locked(a, f"query to {a.worker.instance} failed: {exc}", failures)
                self._cv.notify_all()
            _fail(failures)

    # ------------------------------------------------------------- replies
    def _requeue_locked(self, a: _Attempt, why: str, failures: list[tuple[_Job, ServiceError]]) -> None:
        """Take ``a``'s job back and put it first in line; after max_attempts it joins ``failures``
        (which the caller fails once it has let go of the lock: a future's callbacks may call the pool)."""
        a.stale = True
        a.worker.resent += 1
        self._resent += 1
        job = a.job
        if job.done:
            return
        if job.attempts >= self.max_attempts:
            job.done = True
            self._failed += 1
            failures.append((job, ServiceError("unavailable", f"request sent {job.attempts} times without an answer; last: {why}")))
            return
        self._pending.appendleft(job)

    def _on_reply(self, a: _Attempt, reply: RawReply) -> None:
        """A worker's queryable answers once: its first reply settles ``a`` at once. The query's own end may come
        much later: after a router restart, a query also routed through the new router was seen to end only at
        its timeout, long after the worker's reply."""
        a.replies.append(reply)
        if reply.ok or error_of(reply).code != "timeout":
            self._on_done(a)

    def _on_done(self, a: _Attempt) -> None:
        """``a`` is answered, or its query is finished (replies in ``a.replies``): complete, re-send or drop."""
        with self._cv:
            if a.settled:
                return
            a.settled = True
            if a.stale:
                if any(r.ok or error_of(r).code != "timeout" for r in a.replies):
                    a.worker.late += 1
                    self._late += 1
                return
            a.stale = True
            self._inflight[a.worker.instance].discard(a)
        ok = next((r for r in a.replies if r.ok), None)
        result: M | None = None
        error: ServiceError | None = None
        retry = ""
        if ok is not None:
            try:
                result = messages.decode(ok.payload, ok.encoding, self.reply_type)  # type: ignore[assignment]
            except messages.DecodeError as exc:
                error = ServiceError(exc.code, f"reply of {a.worker.instance}: {exc}")
        elif a.replies:
            error = error_of(a.replies[0])
            if error.code in RESEND_CODES:
                retry, error = error.code, None
        else:
            retry = "lost"  # finished without a reply: its queryable went away
        job = a.job
        if retry:
            failures: list[tuple[_Job, ServiceError]] = []
            with self._cv:
                if retry == "shutdown":
                    a.worker.draining = True
                else:
                    self._refused_until[a.worker.instance] = time.monotonic() + BUSY_BACKOFF_S
                self._requeue_locked(a, f"{a.worker.instance} answered {retry}", failures)
                self._cv.notify_all()
            _fail(failures)
            return
        with self._cv:
            if job.done:  # completed meanwhile (e.g. failed by close)
                return
            job.done = True
            a.worker.done += 1
            if error is None:
                self._completed += 1
                self._completions.append(time.monotonic())
            else:
                self._failed += 1
            self._cv.notify_all()
        job.future.worker = a.worker.instance
        if error is None:
            job.future.set_result(result)
        else:
            job.future.set_exception(error)

    def _trim_rate(self, now: float) -> None:
        while self._completions and self._completions[0] < now - RATE_WINDOW_S:
            self._completions.popleft()


def _fail(failures: list[tuple[_Job, ServiceError]]) -> None:
    for job, error in failures:
        job.future.set_exception(error)
