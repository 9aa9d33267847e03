"""The Service base: declared inputs, outputs, queryables and worker pools over a :class:`~common.bus.Bus`.

In: samples and queries on declared keys (decoded, validated). Out: declared streams, replies,
a liveliness token ``<ns>/alive/<service>/<instance>`` and a ``valet.Status`` every second.

Contract: publishing on an undeclared key raises :class:`UndeclaredKeyError`. An input or query
that fails to decode or validate is counted, logged once per cause with the key and the reason,
answered with ``reply_err`` (a ``valet.ErrorReply``) when it is a query, and never stops the
service. Heavy input handlers run on a thread of the service (``mode="queue"`` or ``"latest"``,
:mod:`common.inputs`), never on Zenoh's delivery thread. On SIGINT/SIGTERM the worker pools are
closed, queries in flight are told to stop (:class:`~common.queries.QueryContext`) and answered,
queued ones refused, input queues drained, files closed.

The pieces live in their own modules and are importable from here as before: errors
(:mod:`common.errors`), validation (:mod:`common.validation`), input modes (:mod:`common.inputs`),
query context and ``call`` (:mod:`common.queries`).
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import signal
import socket
import threading
import time
from collections import Counter
from typing import Any, Callable, ClassVar, Generic, Literal, TypeVar

from google.protobuf.message import Message

from common import keys, messages
from common.bus import Bus, RawQuery, RawSample
from common.client import WorkerPool
from common.errors import ServiceError, UndeclaredKeyError, ValidationError
from common.inputs import DEFAULT_QUEUE_BYTES, BoundedQueue, Input, InputMode, input_name
from common.messages import core_pb2
from common.queries import HandlerThreads, QueryContext, call
from common.validation import can_hold_floats, check_finite

log = logging.getLogger("valet")

M = TypeVar("M", bound=Message)

DEFAULT_MAX_PAYLOAD = 32 * 1024 * 1024
"""bytes; larger inputs and queries are rejected before decoding (cause ``size``)."""
MAX_LOGGED_CAUSES = 1000
"""(cause, key) pairs whose first rejection :meth:`Service.record_error` logs; later new ones are only counted"""


def _no_schema(encoding: str) -> None:
    """The schema lookup of an input that takes one type or raw bytes: anything but its own encoding goes
    the slow way (:meth:`Service._decode`)."""
    return None


class Output(Generic[M]):
    """A declared stream: the only way a service publishes."""

    def __init__(self, service: "Service", key: str, msg_type: type[M], publisher):
        self.key = key
        self.msg_type = msg_type
        self._service = service
        self._pub = publisher

    def publish(self, msg: M) -> None:
        if type(msg) is not self.msg_type:
            raise TypeError(f"{self.key} carries {self.msg_type.DESCRIPTOR.full_name}, not {msg.DESCRIPTOR.full_name}")
        self._pub.put(msg.SerializeToString())
        self._service._published = next(self._service._published_counter)

    def wait_matched(self, timeout_s: float) -> bool:
        """Wait until some subscriber matches this key (e.g. a logger), at most ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while not self._pub.matched():
            if time.monotonic() >= deadline or self._service.stopping:
                return False
            time.sleep(0.02)
        return True


class Service:
    """Base of every Valet service. Subclasses set ``name`` (and ``config_class``) and declare in ``__init__``.

    Every service is built as ``cls(bus, config, *, instance=..., namespace=...)``; the base keeps
    ``config``.
    """

    name: ClassVar[str] = "service"
    config_class: ClassVar[type | None] = None
    """the frozen config dataclass the service is built from (``common.runner.service_main`` parses it)"""

    def __init__(
        self,
        bus: Bus,
        config: Any = None,
        *,
        instance: str,
        namespace: str = keys.DEFAULT_NAMESPACE,
        status_period_s: float = 1.0,
        max_payload_bytes: int = DEFAULT_MAX_PAYLOAD,
        restarts: int = 0,
    ):
        self.bus = bus
        self.config = config
        self.instance = instance
        self.namespace = namespace
        self.status_period_s = status_period_s
        self.max_payload_bytes = max_payload_bytes
        self.restarts = restarts
        """How many times a supervisor (``valet launch``) restarted this instance before: a service that starts work
        on its own takes it up where its predecessor left it when this is above 0 (the learner's run on start)."""
        self.flush_timeout_s = 2.0
        """How long :meth:`stop` waits for the other services to read what this one published (0: not at all)."""
        self.host = socket.gethostname()
        self.state = "starting"
        self._t0 = time.monotonic()
        self._lock = threading.Lock()
        # Hot-path counters: itertools.count's next() is atomic under the GIL, so no lock per sample.
        self._received_counter = itertools.count(1)
        self._published_counter = itertools.count(1)
        self._received = 0
        self._published = 0
        self._queries = 0
        self._errors: Counter[str] = Counter()
        self._last_error = ""
        self._logged_causes: set[tuple[str, str]] = set()
        self._outputs: dict[str, Output] = {}
        self._inputs: list[Input] = []
        self._pools: list[WorkerPool] = []
        self._handles: list[object] = []
        self._handler_threads: list[HandlerThreads] = []
        self._inflight = 0
        self._inflight_zero = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._status_thread: threading.Thread | None = None
        self._rate_mark = (time.monotonic(), 0, 0)
        self.log = logging.getLogger(f"valet.{self.name}.{instance}")
        self.status_output = self.output(keys.Topic.STATUS, core_pb2.Status)
        # Raw and inline (no decode, no counting, answered even while stopping): a health check
        # for tools and the barrier another stopping service flushes against (Service.stop).
        self._handles.append(self.bus.queryable(self.key(keys.Topic.PING), self._on_ping))

    # ------------------------------------------------------------------ keys
    def key(self, topic: str) -> str:
        """The full key of one of this instance's topics."""
        return keys.stream(self.name, self.instance, topic, ns=self.namespace)

    # ---------------------------------------------------------- declarations
    def output(self, topic: str, msg_type: type[M], *, drop_when_congested: bool = False) -> Output[M]:
        """Declare a stream on ``<ns>/<name>/<instance>/<topic>``.

        By default a slow subscriber slows the publisher (Zenoh congestion control BLOCK) so that
        recordings are complete; ``drop_when_congested`` favours freshness instead.
        """
        key = self.key(topic)
        if key in self._outputs:
            raise ValueError(f"{key} declared twice")
        pub = self.bus.publisher(key, messages.encoding_of(msg_type), block=not drop_when_congested)
        out = Output(self, key, msg_type, pub)
        self._outputs[key] = out
        return out

    def publish(self, topic: str, msg: Message) -> None:
        """Publish on a declared topic; :class:`UndeclaredKeyError` for any other."""
        out = self._outputs.get(self.key(topic))
        if out is None:
            raise UndeclaredKeyError(f"{self.name}/{self.instance} did not declare {self.key(topic)}")
        out.publish(msg)

    def input(
        self,
        key_expr: str,
        handler: Callable[[Message, RawSample], None],
        msg_type: type[Message] | None = None,
        *,
        validate: Callable[[Message], None] | None = check_finite,
        raw: bool = False,
        mode: InputMode = "inline",
        max_bytes: int = DEFAULT_QUEUE_BYTES,
        when_full: Literal["block", "drop"] = "block",
        name: str | None = None,
    ) -> Input:
        """Subscribe to ``key_expr``; ``handler(msg, sample)`` gets decoded, validated messages.

        ``msg_type`` None accepts any registered schema. ``raw`` skips decoding: the handler gets
        ``(None, sample)`` after the encoding and size checks only. Samples are decoded and
        validated on the delivery thread (a bad one is counted at once); ``mode`` says where the
        handler runs (:mod:`common.inputs`): ``inline`` on that thread, ``queue`` (bounded by
        ``max_bytes``; ``when_full`` blocks or drops) or ``latest`` on a thread of the service.
        ``name`` labels the input's counters in the status metrics (``input/<name>/dropped``).
        """
        inp = Input(self, key_expr, handler, name=name or input_name(key_expr, self.namespace), mode=mode,
                    max_bytes=max_bytes, when_full=when_full)
        deliver = inp.deliver
        by_encoding = messages.BY_ENCODING
        max_bytes_in = self.max_payload_bytes
        if validate is check_finite and msg_type is not None and not can_hold_floats(msg_type):
            validate = None  # no float anywhere in the schema: nothing to check, a call less a sample

        received = self._received_counter
        record_error = self.record_error
        # Fast path for the common case (the expected schema, small enough): the checks of _decode written
        # out, one string comparison for an input of one type (benchmarks/sample_path.py); any other sample
        # goes through _decode, which raises with the cause.
        expected = None if raw or msg_type is None else messages.encoding_of(msg_type)
        lookup = _no_schema if raw or msg_type is not None else by_encoding.get

        def on_sample(sample: RawSample) -> None:
            try:
                payload = sample.payload
                encoding = sample.encoding
                cls = msg_type if encoding == expected else lookup(encoding)
                msg = None
                if cls is not None and len(payload) <= max_bytes_in:
                    try:
                        msg = cls.FromString(payload)
                    except Exception:
                        pass
                if msg is None:
                    msg = self._decode(sample.key, payload, encoding, msg_type, validate, raw)
                else:
                    if validate is not None:
                        validate(msg)
                    self._received = next(received)
                deliver(msg, sample)
            except ServiceError as exc:
                record_error(exc.code, sample.key, str(exc))
            except Exception as exc:  # a handler bug must not kill the subscriber thread
                record_error("handler", sample.key, f"{type(exc).__name__}: {exc}")
                self.log.debug("input handler failed", exc_info=True)

        inp.handle = self.bus.subscribe(key_expr, on_sample)
        self._inputs.append(inp)
        if self.state == "running":
            inp.start()
        return inp

    def _handle_input(self, handler, msg, sample: RawSample) -> None:
        """Run an input handler off the delivery thread (queue/latest modes), errors counted as inline."""
        try:
            handler(msg, sample)
        except ServiceError as exc:
            self.record_error(exc.code, sample.key, str(exc))
        except Exception as exc:
            self.record_error("handler", sample.key, f"{type(exc).__name__}: {exc}")
            self.log.debug("input handler failed", exc_info=True)

    def undeclare(self, handle: object) -> None:
        """Drop a subscription or queryable early (e.g. to stop intake before draining a queue)."""
        if isinstance(handle, Input):
            if handle in self._inputs:
                self._inputs.remove(handle)
                self.bus.undeclare(handle.handle)
                handle.close(10.0)
            return
        if handle in self._handles:
            self._handles.remove(handle)
            self.bus.undeclare(handle)

    def queryable(
        self,
        name: str,
        handler: Callable[[Message, QueryContext], Message],
        request_type: type[Message],
        *,
        workers: int = 1,
        max_pending: int = 64,
        validate: Callable[[Message], None] | None = check_finite,
    ) -> str:
        """Declare a queryable ``<ns>/<name>/<instance>/<name>`` answered by ``handler``.

        ``workers`` >= 1 runs the handler on a pool of that many threads (long handlers: a rollout
        must not hold a Zenoh thread); ``workers=0`` runs it inline on the Zenoh thread, for
        handlers of microseconds (measured: saves the thread hand-off, about 40 us a query).
        The handler returns the reply message or raises :class:`ServiceError`; every query is
        answered exactly once, with a reply or an error reply, even while shutting down. A query
        that waited in the pool until its service began stopping, or past its caller's deadline,
        is refused (``shutdown``, ``timeout``) without running; a long handler calls
        ``ctx.check()`` to stop in the middle.
        """
        key = self.key(name)
        pool = HandlerThreads(workers, f"{self.name}-{name}") if workers > 0 else None
        if pool is not None:
            self._handler_threads.append(pool)
        pending = threading.Semaphore(max_pending)

        def run(q: RawQuery, req: Message, received_s: float) -> None:
            try:
                ctx = QueryContext(q.key, self, q, received_s=received_s)
                if pool is not None:
                    ctx.check()  # waited for a thread: refused if the service stopped or the caller gave up
                reply = handler(req, ctx)
                payload, enc = messages.encode(reply)
                q.reply(key, payload, enc)
            except ServiceError as exc:
                self._reply_error(q, exc.code, str(exc))
            except Exception as exc:
                self._reply_error(q, "handler", f"{type(exc).__name__}: {exc}")
                self.log.debug("query handler failed", exc_info=True)
            finally:
                self._finish_query(q)
                pending.release()

        def on_query(q: RawQuery) -> None:
            received_s = time.monotonic()
            with self._lock:
                self._inflight += 1
            submitted = False
            try:
                if self.stopping:
                    raise ServiceError("shutdown", f"{self.name}/{self.instance} is shutting down")
                if q.payload is None:
                    raise ServiceError("decode", f"query on {q.key} has no payload (expected {request_type.DESCRIPTOR.full_name})")
                req = self._decode(q.key, q.payload, q.encoding, request_type, validate, False)
                if not pending.acquire(blocking=False):
                    raise ServiceError("busy", f"{max_pending} queries already pending on {key}")
                if pool is None:
                    submitted = True  # run() finishes the query
                    run(q, req, received_s)
                    return
                try:
                    pool.submit(run, q, req, received_s)
                except RuntimeError:  # pool shut down between the check and the submit
                    pending.release()
                    raise ServiceError("shutdown", f"{self.name}/{self.instance} is shutting down") from None
                submitted = True
            except ServiceError as exc:
                self._reply_error(q, exc.code, str(exc))
            finally:
                if not submitted:
                    self._finish_query(q)

        self._handles.append(self.bus.queryable(key, on_query))
        return key

    def worker_pool(self, service: str, queryable: str, reply_type: type[M], *, timeout_s: float, **kw) -> WorkerPool[M]:
        """Declare a pool of the live instances of ``service``, queried on ``queryable`` (a ``calls`` edge of the graph).

        Its counters join this service's status metrics under ``pool/<service>/<queryable>/``;
        :meth:`stop` closes it first, so a handler waiting on it is released. ``kw`` goes to
        :class:`common.client.WorkerPool`.
        """
        pool = WorkerPool(self.bus, service=service, queryable=queryable, reply_type=reply_type, timeout_s=timeout_s,
                          namespace=self.namespace, **kw)
        self._pools.append(pool)
        return pool

    @property
    def calls(self) -> list[str]:
        """``<service>/<queryable>`` of every worker pool this service declared (the graph's ``calls``)."""
        return [f"{p.service}/{p.queryable}" for p in self._pools]

    # ------------------------------------------------------------- decoding
    def _decode(self, key, payload, encoding, msg_type, validate, raw) -> Message | None:
        if len(payload) > self.max_payload_bytes:
            raise ServiceError("size", f"payload of {len(payload)} bytes exceeds {self.max_payload_bytes}")
        try:
            if raw:
                messages.schema_name(encoding)
                msg = None
            else:
                msg = messages.decode(payload, encoding, msg_type)
        except messages.DecodeError as exc:
            raise ServiceError(exc.code, str(exc)) from None
        if msg is not None and validate is not None:
            validate(msg)
        self._received = next(self._received_counter)
        return msg

    # ----------------------------------------------------------- accounting
    def record_error(self, code: str, key: str, reason: str) -> None:
        """Count an error by cause; log the first one of each (cause, key) once, one line, for the first
        ``MAX_LOGGED_CAUSES`` pairs (a storm on ever new keys must not grow the log without bound)."""
        reason = reason[:300]  # a reason may quote what the sender sent: the status carries it every second
        with self._lock:
            self._errors[code] += 1
            self._last_error = f"{code} {key}: {reason}"
            first = (code, key) not in self._logged_causes and len(self._logged_causes) < MAX_LOGGED_CAUSES
            if first:
                self._logged_causes.add((code, key))
            last = first and len(self._logged_causes) == MAX_LOGGED_CAUSES
        if first:
            self.log.warning("rejected (%s) on %s: %s [further ones counted in status]", code, key, reason)
        if last:
            self.log.warning("rejections of %d causes and keys logged: the next new ones are counted in status only",
                             MAX_LOGGED_CAUSES)

    def _reply_error(self, q: RawQuery, code: str, message: str) -> None:
        self.record_error(code, q.key, message)
        err = core_pb2.ErrorReply(code=code, message=message, key=q.key)
        try:
            q.reply_err(*messages.encode(err))
        except Exception as exc:  # the querier may be gone; nothing more to do
            self.log.debug("reply_err failed: %s", exc)

    def _finish_query(self, q: RawQuery) -> None:
        try:
            q.finish()
        finally:
            with self._lock:
                self._queries += 1
                self._inflight -= 1
                if self._inflight == 0:
                    self._inflight_zero.notify_all()

    @property
    def errors(self) -> dict[str, int]:
        with self._lock:
            return dict(self._errors)

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def metrics(self) -> dict[str, float]:
        """Service-specific gauges for the status message (override; the base adds inputs' and pools')."""
        return {}

    def status(self) -> core_pb2.Status:
        now = time.monotonic()
        with self._lock:
            t_prev, rx_prev, tx_prev = self._rate_mark
            dt = max(now - t_prev, 1e-9)
            msg = core_pb2.Status(
                stamp_ns=time.time_ns(),
                service=self.name,
                instance=self.instance,
                host=self.host,
                pid=os.getpid(),
                state=self.state,
                uptime_ns=int((now - self._t0) * 1e9),
                received=self._received,
                published=self._published + 1,  # this status message included
                errors=sum(self._errors.values()),
                last_error=self._last_error,
                received_per_s=(self._received - rx_prev) / dt,
                published_per_s=(self._published - tx_prev) / dt,
                queries=self._queries,
            )
            msg.error_counts.update(self._errors)
            self._rate_mark = (now, self._received, self._published)
        for inp in list(self._inputs):
            msg.metrics.update(inp.metrics())
        for pool in list(self._pools):
            msg.metrics.update(pool.metrics(prefix=f"pool/{pool.service}/{pool.queryable}/"))
        msg.metrics.update(self.metrics())
        return msg

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Go live: input threads, liveliness token, first status, status thread. Call after declaring."""
        self.state = "running"
        for inp in self._inputs:
            inp.start()
        self.status_output.publish(self.status())
        self._handles.append(self.bus.token(keys.alive(self.name, self.instance, ns=self.namespace)))
        self._status_thread = threading.Thread(target=self._status_loop, name="status", daemon=True)
        self._status_thread.start()
        self.on_start()
        self.log.info("%s/%s running (pid %d)", self.name, self.instance, os.getpid())

    def _status_loop(self) -> None:
        while not self._stop.wait(self.status_period_s):
            try:
                self.status_output.publish(self.status())
            except Exception as exc:
                self.record_error("status", self.status_output.key, str(exc))

    def _on_ping(self, q: RawQuery) -> None:
        try:
            q.reply(self.key(keys.Topic.PING), *messages.encode(self.status()))
        except Exception as exc:  # the querier may be gone
            self.log.debug("ping reply failed: %s", exc)
        finally:
            q.finish()

    def on_start(self) -> None:
        """Hook: the service is live (override to start worker threads)."""

    def on_stop(self) -> None:
        """Hook: queries are answered and inputs drained; close files here (override)."""

    def tick(self) -> None:
        """Hook: called about every 10 ms by :meth:`run` on the main thread (override for loops)."""

    def run(self, *, max_seconds: float = 0.0, stop: threading.Event | None = None) -> None:
        """Block until ``stop`` is set, :meth:`request_stop` is called, or ``max_seconds`` pass (0: no limit)."""
        deadline = time.monotonic() + max_seconds if max_seconds > 0 else math.inf
        while not self._stop.is_set() and (stop is None or not stop.is_set()) and time.monotonic() < deadline:
            self.tick()
            self._stop.wait(self.tick_period_s)

    tick_period_s: ClassVar[float] = 0.01

    def request_stop(self) -> None:
        self._stop.set()

    def stop(self, *, drain_timeout_s: float = 10.0) -> None:
        """Stop within about ``drain_timeout_s`` (the launcher's grace is 20 s).

        In order: refuse new queries; close the worker pools (what a handler waits on fails with
        ``shutdown``); answer the queries in flight (each long handler sees ``ctx.cancelled`` and
        stops within one unit of work) and refuse those still queued; stop intake and handle what
        the input queues hold; ``on_stop`` (files); a final status, a flush so that the other
        services have read everything published, then drop the token.
        """
        self.state = "stopping"
        self._stop.set()
        deadline = time.monotonic() + drain_timeout_s
        for pool in self._pools:
            try:
                pool.close()
            except Exception as exc:
                self.log.debug("pool close failed: %s", exc)
        with self._lock:
            self._inflight_zero.wait_for(lambda: self._inflight == 0, timeout=max(0.0, deadline - time.monotonic()))
        for threads in self._handler_threads:
            threads.shutdown()
        for inp in self._inputs:  # returns once every sample already received is handed to the input
            try:
                self.bus.undeclare(inp.handle)
            except Exception as exc:
                self.log.debug("undeclare failed: %s", exc)
        for inp in self._inputs:
            if not inp.close(max(0.5, deadline - time.monotonic())):
                self.log.warning("input %s still busy at stop", inp.name)
        try:
            self.on_stop()
        finally:
            try:
                self.status_output.publish(self.status())
            except Exception:
                pass
            # Session.close drops what is still queued: wait until every live service has read
            # what this one published (common.transport.flush), bounded.
            try:
                if self.flush_timeout_s > 0:
                    self.bus.flush(keys.any_ping(ns=self.namespace), self.flush_timeout_s)
            except Exception as exc:
                self.log.debug("flush failed: %s", exc)
            for h in reversed(self._handles):
                try:
                    self.bus.undeclare(h)
                except Exception as exc:
                    self.log.debug("undeclare failed: %s", exc)
            self._handles.clear()
            self.log.info("%s/%s stopped", self.name, self.instance)

    # -------------------------------------------------------------- clients
    def request(self, selector: str, req: Message, reply_type: type[M], *, timeout_s: float) -> list[M]:
        """Query ``selector``; return the decoded ok replies, raise :class:`ServiceError` if every replier failed."""
        return call(self.bus, selector, req, reply_type, timeout_s=timeout_s)


def install_stop_signals(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (main thread only); the service then shuts down cleanly."""

    def handler(signum, _frame):
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


__all__ = [
    "DEFAULT_MAX_PAYLOAD",
    "BoundedQueue",
    "Input",
    "Output",
    "QueryContext",
    "Service",
    "ServiceError",
    "UndeclaredKeyError",
    "ValidationError",
    "call",
    "check_finite",
    "install_stop_signals",
]
