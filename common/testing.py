"""In-process twin of :class:`common.bus.ZenohBus` for unit tests: puts, subscriptions, queries, tokens.

Matching uses Zenoh's own key-expression intersection, so wildcards behave as on the wire. Every
declaration is recorded (``publishers``, ``subscriptions``, ``queryables``, ``tokens``,
``watches``) so a test can hold a service's declared graph against ``deploy/graph.toml``.
Liveliness works as on the wire: :meth:`FakeBus.watch_alive` sees the tokens already declared
and every later change; :meth:`FakeBus.drop_token` makes a token vanish as a killed peer's does.
"""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import zenoh

from common.bus import RawQuery, RawReply, RawSample, with_timeout


def split_selector(selector: str) -> tuple[str, dict[str, str]]:
    """``key?a=1;b=2`` -> (``key``, {a: 1, b: 2})."""
    key, _, params = selector.partition("?")
    out = {}
    for part in filter(None, params.split(";")):
        k, _, v = part.partition("=")
        out[k] = v
    return key, out


@dataclass
class FakeQuery:
    key: str
    payload: bytes | None
    encoding: str
    parameters: Mapping[str, str] = field(default_factory=dict)
    replies: list[RawReply] = field(default_factory=list)
    done: threading.Event = field(default_factory=threading.Event)
    on_finish: Callable[["FakeQuery"], None] | None = None

    def reply(self, key: str, payload: bytes, encoding: str) -> None:
        self.replies.append(RawReply(True, key, payload, encoding))

    def reply_err(self, payload: bytes, encoding: str) -> None:
        self.replies.append(RawReply(False, "", payload, encoding))

    def finish(self) -> None:
        if not self.done.is_set():
            self.done.set()
            if self.on_finish is not None:
                self.on_finish(self)


class _Pub:
    def __init__(self, bus: "FakeBus", key: str, encoding: str):
        self.bus, self.key, self.encoding = bus, key, encoding

    def put(self, payload: bytes) -> None:
        self.bus.put(self.key, payload, self.encoding)

    def matched(self) -> bool:
        return any(_intersects(k, self.key) for k, _ in self.bus.subscriptions)

    def close(self) -> None:
        pass


class _FakePendingGet:
    """Replies of the queries it sent, delivered when each finishes; Zenoh's ``Timeout`` if one does not in time."""

    def __init__(self, on_reply, on_done, n: int, timeout_s: float):
        self._on_reply, self._on_done = on_reply, on_done
        self._left = n
        self._lock = threading.Lock()
        self._closed = False
        self._timer = threading.Timer(timeout_s, self._timeout)
        self._timer.daemon = True
        if n == 0:
            self._close()
        else:
            self._timer.start()

    def finished(self, q: FakeQuery) -> None:
        with self._lock:
            if self._closed:
                return
            self._left -= 1
            last = self._left == 0
        for r in q.replies:
            self._on_reply(r)
        if last:
            self._close()

    def _timeout(self) -> None:
        with self._lock:
            if self._closed:
                return
        self._on_reply(RawReply(False, "", b"Timeout", "zenoh/string"))
        self._close()

    def _close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._timer.cancel()
        self._on_done()

    def cancel(self) -> None:
        self._close()


class FakeBus:
    """A bus that delivers synchronously in the caller's thread; ``sent`` keeps every put."""

    def __init__(self) -> None:
        self.router_ids: set[str] = set()
        """what :meth:`routers` answers (a test changes it to restart a router)"""
        self.publishers: dict[str, str] = {}
        self.subscriptions: list[tuple[str, Callable[[RawSample], None]]] = []
        self.queryables: list[tuple[str, Callable[[RawQuery], None]]] = []
        self.tokens: set[str] = set()
        self.watches: list[tuple[str, Callable[[str, bool], None]]] = []
        self.sent: list[RawSample] = []
        self.flushes: list[str] = []
        self.gets: list[str] = []
        """every selector queried (get and get_async), in order"""
        self._lock = threading.Lock()

    # -- Bus
    def publisher(self, key: str, encoding: str, *, block: bool) -> _Pub:
        self.publishers[key] = encoding
        return _Pub(self, key, encoding)

    def subscribe(self, key_expr: str, callback: Callable[[RawSample], None]) -> object:
        entry = (key_expr, callback)
        self.subscriptions.append(entry)
        return ("sub", entry)

    def queryable(self, key_expr: str, callback: Callable[[RawQuery], None]) -> object:
        entry = (key_expr, callback)
        self.queryables.append(entry)
        return ("qbl", entry)

    def token(self, key: str) -> object:
        with self._lock:
            new = key not in self.tokens
            self.tokens.add(key)
        if new:
            self._notify(key, True)
        return ("tok", key)

    def watch_alive(self, key_expr: str, callback: Callable[[str, bool], None]) -> object:
        entry = (key_expr, callback)
        with self._lock:
            self.watches.append(entry)
            present = [t for t in self.tokens if _intersects(key_expr, t)]
        for t in sorted(present):  # history, as Zenoh's liveliness subscriber gives it
            callback(t, True)
        return ("watch", entry)

    def undeclare(self, handle: object) -> None:
        kind, entry = handle  # type: ignore[misc]
        if kind == "sub" and entry in self.subscriptions:
            self.subscriptions.remove(entry)
        elif kind == "qbl" and entry in self.queryables:
            self.queryables.remove(entry)
        elif kind == "tok":
            self.drop_token(entry)
        elif kind == "watch" and entry in self.watches:
            self.watches.remove(entry)

    def _matching_queries(self, selector: str, payload, encoding, on_finish=None) -> list[tuple[FakeQuery, Callable]]:
        key, params = split_selector(selector)
        self.gets.append(key)
        return [
            (FakeQuery(key_expr, payload, encoding or "", params, on_finish=on_finish), cb)
            for key_expr, cb in list(self.queryables)
            if _intersects(key_expr, key)
        ]

    def get(self, selector: str, payload: bytes | None, encoding: str | None, timeout_s: float) -> list[RawReply]:
        queries = self._matching_queries(with_timeout(selector, timeout_s), payload, encoding)
        for q, cb in queries:
            cb(q)
        deadline = time.monotonic() + timeout_s
        for q, _ in queries:
            q.done.wait(max(0.0, deadline - time.monotonic()))
        return [r for q, _ in queries for r in q.replies]

    def get_async(self, selector, payload, encoding, timeout_s, on_reply, on_done) -> _FakePendingGet:
        holder: list[_FakePendingGet] = []
        queries = self._matching_queries(with_timeout(selector, timeout_s), payload, encoding,
                                         on_finish=lambda q: holder[0].finished(q))
        holder.append(_FakePendingGet(on_reply, on_done, len(queries), timeout_s))
        for q, cb in queries:
            cb(q)
        return holder[0]

    def flush(self, selector: str, timeout_s: float) -> int:
        self.flushes.append(selector)
        return len(self.get(selector, None, None, timeout_s))

    def routers(self) -> frozenset[str]:
        return frozenset(self.router_ids)

    def close(self) -> None:
        pass

    # -- test helpers
    def put(self, key: str, payload: bytes, encoding: str, *, timestamp_ns: int | None = None) -> None:
        """Deliver a sample to every matching subscription (as a remote publisher would)."""
        sample = RawSample(key, payload, encoding, time.time_ns() if timestamp_ns is None else timestamp_ns)
        with self._lock:
            self.sent.append(sample)
        for key_expr, cb in list(self.subscriptions):
            if _intersects(key_expr, key):
                cb(sample)

    def query(self, key: str, payload: bytes | None, encoding: str, *, timeout_s: float = 5.0) -> list[RawReply]:
        return self.get(key, payload, encoding, timeout_s)

    def published(self, key: str) -> list[RawSample]:
        with self._lock:
            return [s for s in self.sent if s.key == key]

    def drop_token(self, key: str) -> None:
        """The token ``key`` goes, as when its process is killed (its queries stay unanswered)."""
        with self._lock:
            present = key in self.tokens
            self.tokens.discard(key)
        if present:
            self._notify(key, False)

    def _notify(self, key: str, alive: bool) -> None:
        for key_expr, cb in list(self.watches):
            if _intersects(key_expr, key):
                cb(key, alive)


def _intersects(a: str, b: str) -> bool:
    return zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for tests and benchmarks on loopback)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
