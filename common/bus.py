"""The bus a service talks through: raw bytes and encoding strings in and out of Zenoh.

:class:`ZenohBus` wraps a ``zenoh.Session``; ``common.testing.FakeBus`` is the in-process twin
that unit tests use (dora's MockNode). The service base and the worker pool only ever see this
interface, so their logic runs and is tested without a network.

Every query a bus sends names its timeout in the selector (``<key>?timeout_ms=<ms>``), so the
queryable knows when its caller gives up (``QueryContext.deadline``).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Callable, Mapping, Protocol

import zenoh

from common.transport import flush, timestamp_ns

_log = logging.getLogger("valet.bus")

TIMEOUT_PARAMETER = "timeout_ms"
"""selector parameter of every query: how long its caller waits, milliseconds"""


class RawSample:
    """One received sample: key, payload bytes, encoding string, Zenoh timestamp (unix ns).

    A slotted class rather than a frozen dataclass: it is built once per sample on the hot path,
    and a frozen dataclass's ``__init__`` costs about 1 us more (measured, benchmarks/transport.py).
    """

    __slots__ = ("key", "payload", "encoding", "timestamp_ns")

    def __init__(self, key: str, payload: bytes, encoding: str, timestamp_ns: int | None):
        self.key = key
        self.payload = payload
        self.encoding = encoding
        self.timestamp_ns = timestamp_ns

    def __repr__(self) -> str:
        return f"RawSample({self.key!r}, {len(self.payload)} bytes, {self.encoding!r})"


@dataclass(frozen=True)
class RawReply:
    """One reply to a query: ``ok`` False means the replier answered with ``reply_err``.

    ``key`` is the replier's key (empty for an error reply, and for Zenoh's own ``Timeout``).
    """

    ok: bool
    key: str
    payload: bytes
    encoding: str


class RawQuery(Protocol):
    key: str
    payload: bytes | None
    encoding: str

    @property
    def parameters(self) -> Mapping[str, str]:
        """The selector's parameters (``timeout_ms`` among them when a Valet bus sent it)."""
        ...

    def reply(self, key: str, payload: bytes, encoding: str) -> None: ...
    def reply_err(self, payload: bytes, encoding: str) -> None: ...
    def finish(self) -> None: ...


class RawPublisher(Protocol):
    def put(self, payload: bytes) -> None: ...
    def matched(self) -> bool: ...
    def close(self) -> None: ...


class PendingGet(Protocol):
    """A query sent with :meth:`Bus.get_async`: ``cancel`` stops waiting for its replies."""

    def cancel(self) -> None: ...


class Bus(Protocol):
    """What the service base and the worker pool need from a transport."""

    def publisher(self, key: str, encoding: str, *, block: bool) -> RawPublisher: ...
    def subscribe(self, key_expr: str, callback: Callable[[RawSample], None]) -> object: ...
    def queryable(self, key_expr: str, callback: Callable[[RawQuery], None]) -> object: ...
    def token(self, key: str) -> object: ...
    def watch_alive(self, key_expr: str, callback: Callable[[str, bool], None]) -> object:
        """Call ``callback(token_key, alive)`` for every liveliness token of ``key_expr``: those
        already there (history) and each one that appears or goes later."""
        ...
    def get(self, selector: str, payload: bytes | None, encoding: str | None, timeout_s: float) -> list[RawReply]: ...
    def get_async(
        self,
        selector: str,
        payload: bytes | None,
        encoding: str | None,
        timeout_s: float,
        on_reply: Callable[[RawReply], None],
        on_done: Callable[[], None],
    ) -> PendingGet:
        """Send a query without blocking: ``on_reply`` for each reply, then ``on_done`` once
        (after the last reply, at the timeout, or when cancelled)."""
        ...
    def undeclare(self, handle: object) -> None: ...
    def flush(self, selector: str, timeout_s: float) -> int:
        """Wait until what was put so far reached every queryable of ``selector`` (a barrier)."""
        ...
    def routers(self) -> frozenset[str]:
        """Ids of the routers the session is connected to now (a restarted router has a new one)."""
        ...
    def close(self) -> None: ...


def with_timeout(selector: str, timeout_s: float) -> str:
    """``selector`` with its caller's timeout as the ``timeout_ms`` parameter."""
    sep = ";" if "?" in selector else "?"
    return f"{selector}{sep}{TIMEOUT_PARAMETER}={max(1, int(timeout_s * 1000))}"


_ENCODINGS: dict[str, zenoh.Encoding] = {}
_MAX_ENCODINGS = 1024


def _encoding(name: str) -> zenoh.Encoding:
    """``zenoh.Encoding(name)``, made once per name (making one took about 3 us on Zenoh's thread in a one-off
    trial, on each side of a query; the names are the schemas' own, a few dozen, bounded all the same)."""
    enc = _ENCODINGS.get(name)
    if enc is None:
        enc = zenoh.Encoding(name)
        if len(_ENCODINGS) < _MAX_ENCODINGS:
            _ENCODINGS[name] = enc
    return enc


class _ZenohQuery:
    """Adapter of ``zenoh.Query``: payload copied out once; ``finish`` drops it (sends the final)."""

    __slots__ = ("_q", "key", "payload", "encoding")

    def __init__(self, q: zenoh.Query):
        self._q = q
        self.key = str(q.key_expr)
        self.payload = None if q.payload is None else q.payload.to_bytes()
        self.encoding = "" if q.encoding is None else str(q.encoding)

    @property
    def parameters(self) -> Mapping[str, str]:
        return dict(self._q.parameters)  # read by the few handlers that ask (a deadline), not per query

    def reply(self, key: str, payload: bytes, encoding: str) -> None:
        self._q.reply(key, payload, encoding=_encoding(encoding))

    def reply_err(self, payload: bytes, encoding: str) -> None:
        self._q.reply_err(payload, encoding=_encoding(encoding))

    def finish(self) -> None:
        self._q.drop()


class _ZenohPublisher:
    __slots__ = ("_pub", "put")

    def __init__(self, pub: zenoh.Publisher):
        self._pub = pub
        self.put = pub.put  # the bound method itself: one Python frame less per sample

    def matched(self) -> bool:
        return bool(self._pub.matching_status.matching)

    def close(self) -> None:
        self._pub.undeclare()


class _ZenohSample:
    """A :class:`RawSample` over a ``zenoh.Sample``: payload and encoding copied out at once, key and
    timestamp converted only when read (most subscribers never read them for a valid sample). Made by
    :func:`_drain`."""

    __slots__ = ("_s", "payload", "encoding")

    def __init__(self, s: zenoh.Sample, payload: bytes, encoding: str):
        self._s = s
        self.payload = payload
        self.encoding = encoding

    @property
    def key(self) -> str:
        return str(self._s.key_expr)

    @property
    def timestamp_ns(self) -> int | None:
        return timestamp_ns(self._s.timestamp)


SUBSCRIBER_CHANNEL = 1 << 20
"""samples a subscription's channel holds before Zenoh's receive thread waits for Python (a channel takes memory
only for the samples in it: 8 KB a subscription empty)"""


class _Subscription:
    """A subscriber and the event its drain thread sets once it handed over its last sample.

    Each subscription has a channel (Zenoh's ``FifoChannel``), filled by the thread that reads the
    link, and one Python thread that empties it into the callback: the network thread never waits
    for Python while the channel has room, so a slow handler cannot stall keep-alives (a receive
    thread blocked past the 1 s lease loses its link). The drain thread takes a backlog with
    ``try_recv``, without a wait and a GIL hand-off per sample: Zenoh's callback handler, which this
    replaced, takes the GIL for each sample from its own thread (what that gains: README, "Transport";
    ``benchmarks/transport.py``).
    After ``undeclare`` the channel still gives what it holds, then says it is closed: every sample
    received is handled, then ``drained`` is set. The thread reads the channel itself
    (``Subscriber.handler``): a thread blocked in ``Subscriber.recv`` keeps the subscriber borrowed,
    and ``undeclare`` from another thread then fails.
    """

    __slots__ = ("sub", "drained")

    def __init__(self, sub: zenoh.Subscriber, drained: threading.Event):
        self.sub = sub
        self.drained = drained


class _ZenohPendingGet:
    __slots__ = ("_token",)

    def __init__(self, token: zenoh.CancellationToken):
        self._token = token

    def cancel(self) -> None:
        self._token.cancel()


class ZenohBus:
    """:class:`Bus` over a real ``zenoh.Session`` (which the bus owns and closes)."""

    def __init__(self, session: zenoh.Session, *, owns_session: bool = True):
        self.session = session
        self.owns_session = owns_session
        """False: the caller keeps the session open after :meth:`close` (tests, tools)."""

    def publisher(self, key: str, encoding: str, *, block: bool) -> RawPublisher:
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        return _ZenohPublisher(
            self.session.declare_publisher(key, encoding=zenoh.Encoding(encoding), congestion_control=cc)
        )

    def subscribe(self, key_expr: str, callback: Callable[[RawSample], None]) -> object:
        drained = threading.Event()
        sub = self.session.declare_subscriber(key_expr, zenoh.handlers.FifoChannel(SUBSCRIBER_CHANNEL))
        # the thread holds the subscriber: a channel subscriber whose object is dropped is undeclared, and a
        # caller may drop the handle and still expect its samples, as with Zenoh's callback subscribers
        threading.Thread(target=_drain, args=(sub, callback, drained), name=f"sub {key_expr}", daemon=True).start()
        return _Subscription(sub, drained)

    def queryable(self, key_expr: str, callback: Callable[[RawQuery], None]) -> object:
        return self.session.declare_queryable(key_expr, lambda q: callback(_ZenohQuery(q)))

    def token(self, key: str) -> object:
        return self.session.liveliness().declare_token(key)

    def watch_alive(self, key_expr: str, callback: Callable[[str, bool], None]) -> object:
        put = zenoh.SampleKind.PUT
        return self.session.liveliness().declare_subscriber(
            key_expr, lambda s: callback(str(s.key_expr), s.kind == put), history=True
        )

    def get(self, selector: str, payload: bytes | None, encoding: str | None, timeout_s: float) -> list[RawReply]:
        replies = self.session.get(
            with_timeout(selector, timeout_s),
            payload=payload,
            encoding=None if encoding is None else _encoding(encoding),
            timeout=timeout_s,
        )
        return [_raw_reply(r) for r in replies]

    def get_async(self, selector, payload, encoding, timeout_s, on_reply, on_done) -> PendingGet:
        token = zenoh.CancellationToken()
        self.session.get(
            with_timeout(selector, timeout_s),
            zenoh.handlers.Callback(lambda r: on_reply(_raw_reply(r)), on_done),
            payload=payload,
            encoding=None if encoding is None else _encoding(encoding),
            timeout=timeout_s,
            cancellation_token=token,
        )
        return _ZenohPendingGet(token)

    def undeclare(self, handle: object, *, timeout_s: float = 10.0) -> None:
        """Undeclare; for a subscription, return once its callback has run on every sample already
        received (at most ``timeout_s``), so that nothing is handled after this returns."""
        if isinstance(handle, _Subscription):
            handle.sub.undeclare()
            handle.drained.wait(timeout_s)
            return
        handle.undeclare()  # type: ignore[attr-defined]

    def flush(self, selector: str, timeout_s: float) -> int:
        return flush(self.session, selector, timeout_s)

    def routers(self) -> frozenset[str]:
        try:
            return frozenset(str(z) for z in self.session.info.routers_zid())
        except zenoh.ZError:  # the session is closed
            return frozenset()

    def close(self) -> None:
        if self.owns_session:
            self.session.close()


def _drain(sub: zenoh.Subscriber, callback: Callable[[RawSample], None], drained: threading.Event) -> None:
    """Hand every sample of a subscription's channel to ``callback``, in order, until it is undeclared and empty.

    The encoding is named by the last one seen: a subscription's samples nearly always share one, and
    comparing two ``zenoh.Encoding`` costs about a third of ``str`` of one (``benchmarks/sample_path.py``).
    The conversion is written out in the loop rather than called, a Python call less a sample."""
    recv, try_recv = sub.handler.recv, sub.handler.try_recv
    last_encoding: zenoh.Encoding | None = None
    name = ""
    try:
        while True:
            sample = recv()  # the GIL released while it waits
            while sample is not None:
                encoding = sample.encoding
                if encoding != last_encoding:
                    last_encoding, name = encoding, str(encoding)
                try:
                    callback(_ZenohSample(sample, sample.payload.to_bytes(), name))
                except Exception:  # a callback's bug must not end the subscription
                    _log.exception("subscriber callback failed")
                sample = try_recv()
    except zenoh.ZError:  # undeclared, and every sample handed over
        pass
    finally:
        drained.set()


def _raw_reply(r: zenoh.Reply) -> RawReply:
    if r.ok is not None:
        s = r.ok
        return RawReply(True, str(s.key_expr), s.payload.to_bytes(), str(s.encoding))
    e = r.err
    return RawReply(False, "", e.payload.to_bytes(), str(e.encoding))
