"""Queries: what a handler knows of the query it answers (QueryContext), and the one-shot client ``call``.

A Valet bus sends every query with its caller's timeout (``timeout_ms`` in the selector), so a
handler knows its deadline: a long handler (a rollout) calls :meth:`QueryContext.check` once per
unit of work and stops with an error reply when its service is stopping (``shutdown``) or its caller
has given up (``timeout``), instead of running on unanswered past the launcher's grace.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from typing import TYPE_CHECKING, Callable, TypeVar

from google.protobuf.message import Message

from common import messages
from common.bus import TIMEOUT_PARAMETER, Bus, RawQuery, RawReply
from common.errors import ServiceError
from common.messages import core_pb2

if TYPE_CHECKING:
    from common.service import Service

M = TypeVar("M", bound=Message)

_log = logging.getLogger("valet.queries")

_SHORTEST_TIMEOUT_S = 0.001
"""the least timeout a query of this bus carries (:func:`common.bus.with_timeout` rounds up to 1 ms)"""


class QueryContext:
    """What a query handler learns besides the request: the key it was asked on, its deadline, whether to give up."""

    __slots__ = ("key", "service", "received_s", "_query", "_deadline")

    def __init__(self, key: str, service: "Service", query: RawQuery | None = None, *, received_s: float | None = None,
                 timeout_s: float | None = None):
        self.key = key
        self.service = service
        self.received_s = time.monotonic() if received_s is None else received_s
        """when the query arrived, monotonic seconds"""
        self._query = query
        self._deadline = None if timeout_s is None else self.received_s + timeout_s

    @property
    def deadline(self) -> float:
        """Monotonic seconds after which the caller no longer waits (``math.inf``: it named no timeout)."""
        if self._deadline is None:
            self._deadline = math.inf
            if self._query is not None:
                raw = self._query.parameters.get(TIMEOUT_PARAMETER)
                try:
                    ms = float(raw) if raw is not None else math.nan
                except ValueError:
                    ms = math.nan  # a malformed parameter: treated as no deadline
                if math.isfinite(ms) and ms > 0:
                    self._deadline = self.received_s + ms / 1000.0
        return self._deadline

    @property
    def remaining_s(self) -> float:
        return self.deadline - time.monotonic()

    @property
    def stopping(self) -> bool:
        return self.service.stopping

    @property
    def cancelled(self) -> bool:
        """The service is stopping or the caller's deadline has passed: the work should stop."""
        return self.service.stopping or time.monotonic() >= self.deadline

    def check(self) -> None:
        """Raise the error reply a cancelled query gets (``shutdown`` or ``timeout``); return otherwise."""
        if self.service.stopping:
            raise ServiceError("shutdown", f"{self.service.name}/{self.service.instance} is shutting down")
        now = time.monotonic()
        if self._deadline is None and now - self.received_s < _SHORTEST_TIMEOUT_S:
            return  # no caller of this bus gives up sooner: the selector's parameters need not be parsed yet
        if now >= self.deadline:
            raise ServiceError("timeout", f"the caller's deadline on {self.key} has passed")


def error_of(reply: RawReply) -> ServiceError:
    """The :class:`ServiceError` an error reply carries (a Zenoh-level error, e.g. its ``Timeout``, as ``timeout``)."""
    try:
        e = messages.decode(reply.payload, reply.encoding, core_pb2.ErrorReply)
        return ServiceError(e.code or "error", e.message)
    except messages.DecodeError:
        text = reply.payload[:200].decode("utf-8", "replace")
        return ServiceError("timeout" if text == "Timeout" else "error", text)


def call(bus: Bus, selector: str, req: Message, reply_type: type[M], *, timeout_s: float) -> list[M]:
    """Query ``selector`` on ``bus``; decoded ok replies, or :class:`ServiceError` naming the cause."""
    payload, enc = messages.encode(req)
    replies: list[RawReply] = bus.get(selector, payload, enc, timeout_s)
    ok = [messages.decode(r.payload, r.encoding, reply_type) for r in replies if r.ok]
    if ok:
        return ok
    errs = [r for r in replies if not r.ok]
    if errs:
        raise error_of(errs[0])
    raise ServiceError("timeout", f"no reply from {selector} within {timeout_s} s")


class HandlerThreads:
    """``workers`` threads that run the query handlers submitted to them, in order of arrival.

    Written here instead of ``concurrent.futures.ThreadPoolExecutor`` because the hand-off is the
    worker pool's largest cost over an inline handler: threads started once, reading a
    ``queue.SimpleQueue``, skip the executor's future, idle semaphore and thread-count check per
    submit (with it the pool's round trip came under the 1.5x goal; README, "Transport";
    ``benchmarks/transport.py``). Handlers catch their own errors (a query is answered whatever
    happens); one that raises anyway is logged and its thread goes on.
    """

    _STOP = object()

    def __init__(self, workers: int, name: str):
        self._workers = workers
        self._name = name
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._closed = False

    def submit(self, fn: Callable[..., None], *args: object) -> None:
        """Queue ``fn(*args)``; ``RuntimeError`` once :meth:`shutdown` was called (the work would never run)."""
        with self._lock:  # a put after the stop markers would never be taken
            if self._closed:
                raise RuntimeError(f"{self._name}: shut down")
            if not self._threads:  # started on first use: a service built and never queried holds no threads
                for i in range(self._workers):
                    t = threading.Thread(target=self._run, name=f"{self._name}_{i}", daemon=True)
                    t.start()
                    self._threads.append(t)
            self._queue.put((fn, args))

    def _run(self) -> None:
        get = self._queue.get
        while True:
            item = get()
            if item is self._STOP:
                return
            fn, args = item
            try:
                fn(*args)
            except Exception:
                _log.exception("query handler raised past its own error handling")

    def shutdown(self, timeout_s: float | None = None) -> None:
        """Refuse new work, run what is queued, and return when every thread has ended (or ``timeout_s`` passed)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            for _ in self._threads:
                self._queue.put(self._STOP)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        for t in self._threads:
            t.join(None if deadline is None else max(0.0, deadline - time.monotonic()))
