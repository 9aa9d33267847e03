"""One transport CLI surface for every process: flags/TOML in, ``zenoh.Config`` out.

Every service and tool takes the same flags (zenoh-python examples' common helper):
``--mode``, ``--connect``, ``--listen``, ``--namespace`` and ``--cfg KEY:VALUE`` (a JSON5 value inserted at a Zenoh
config path). Multicast scouting is off unless asked for, so that tests on loopback never find a
stranger's session; the link lease is short so that a hung peer is detected in about a second.
``--credentials FILE`` names a file holding the process's Zenoh user and password (user/password
authentication), so that no password shows on a command line (deploy/security/README.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import zenoh

from common.keys import DEFAULT_NAMESPACE

DEFAULT_ROUTER_PORT = 7447


class TransportError(ValueError):
    """A transport flag or config entry Zenoh does not accept."""


@dataclass(frozen=True)
class TransportConfig:
    """How a process joins the Zenoh network."""

    mode: Literal["peer", "client", "router"] = "peer"
    """Zenoh session mode."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to, e.g. tcp/127.0.0.1:7447."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on; empty: Zenoh's default for the mode (a peer listens on a free port)."""
    namespace: str = DEFAULT_NAMESPACE
    """First segment of every key, so two systems can share one network."""
    cfg: tuple[str, ...] = ()
    """Extra Zenoh config entries as KEY:VALUE, VALUE in JSON5 (e.g. 'transport/shared_memory/enabled:false')."""
    scouting: bool = False
    """Enable multicast scouting (off: peers are found only through connect/listen endpoints)."""
    lease_ms: int = 1000
    """Link lease, milliseconds: a peer silent this long is declared gone (liveliness tokens drop)."""
    credentials: Path | None = None
    """File holding this process's Zenoh user and password as one 'user:password' line (a role's file of
    'valet security keystore'); none: no user/password authentication."""

    def with_connect(self, *endpoints: str) -> "TransportConfig":
        """A copy that also connects to ``endpoints``."""
        return replace(self, connect=tuple(dict.fromkeys(self.connect + endpoints)))

    def to_args(self) -> list[str]:
        """Command-line flags that rebuild this config in a child process (the launcher uses it)."""
        args = ["--mode", self.mode, "--namespace", self.namespace, "--lease-ms", str(self.lease_ms)]
        if self.connect:
            args += ["--connect", *self.connect]
        if self.listen:
            args += ["--listen", *self.listen]
        if self.cfg:
            args += ["--cfg", *self.cfg]
        if self.scouting:
            args += ["--scouting"]
        if self.credentials is not None:
            args += ["--credentials", str(self.credentials)]
        return args


def read_credentials(path: Path) -> tuple[str, str]:
    """The (user, password) of a credentials file: one 'user:password' line, the format of a line of the
    router's dictionary file. :class:`TransportError` for a file that is missing or not of that form."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise TransportError(f"credentials file {path}: {exc.strerror}") from None
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    user, sep, password = lines[0].partition(":") if len(lines) == 1 else ("", "", "")
    if not (sep and user.strip() and password.strip()):
        raise TransportError(f"credentials file {path}: expected one 'user:password' line")
    return user.strip(), password.strip()


def _insert(conf: zenoh.Config, path: str, value: object) -> None:
    try:
        conf.insert_json5(path, json.dumps(value))
    except Exception as exc:  # zenoh raises its own ZError for bad paths/values
        raise TransportError(f"zenoh config {path}={value!r}: {exc}") from None


def zenoh_config(t: TransportConfig) -> zenoh.Config:
    """Build the ``zenoh.Config`` for ``t``; :class:`TransportError` names a bad entry."""
    conf = zenoh.Config()
    _insert(conf, "mode", t.mode)
    if t.connect:
        _insert(conf, "connect/endpoints", list(t.connect))
    if t.listen:
        _insert(conf, "listen/endpoints", list(t.listen))
    _insert(conf, "scouting/multicast/enabled", bool(t.scouting))
    if not t.scouting:
        # Gossip still lets peers find each other through the router they share.
        _insert(conf, "scouting/gossip/enabled", True)
    # Lease and keep-alive: 4 keep-alives per lease (Zenoh's default ratio) detect a hung peer in ~lease.
    _insert(conf, "transport/link/tx/lease", int(t.lease_ms))
    _insert(conf, "transport/link/tx/keep_alive", 4)
    # A blocking put or query to a peer whose link is dead waits for queue space at most a lease, then its link
    # closes: with Zenoh's default (5 s) a worker whose host's cable was pulled stayed alive (its liveliness
    # token) for about 12 s, not the lease (tests/integration/test_hosts.py, -m slow).
    _insert(conf, "transport/link/tx/queue/congestion_control/block/wait_before_close", int(t.lease_ms) * 1000)
    # Every sample gets a Zenoh timestamp: the logger records it as log time.
    _insert(conf, "timestamping/enabled", True)
    if t.credentials is not None:
        user, password = read_credentials(t.credentials)
        _insert(conf, "transport/auth/usrpwd/user", user)
        _insert(conf, "transport/auth/usrpwd/password", password)
    for entry in t.cfg:
        key, sep, raw = entry.partition(":")
        if not sep or not key:
            raise TransportError(f"--cfg expects KEY:VALUE, got {entry!r}")
        try:
            conf.insert_json5(key, raw)
        except Exception as exc:
            raise TransportError(f"zenoh config {key}={raw}: {exc}") from None
    return conf


def open_session(t: TransportConfig) -> zenoh.Session:
    """Open a Zenoh session for ``t`` (the caller closes it, ideally with ``with``)."""
    return zenoh.open(zenoh_config(t))


def flush(session: zenoh.Session, selector: str, timeout_s: float = 2.0) -> int:
    """Return once every sample this session put so far has reached the queryables of ``selector``.

    ``Session.close`` drops what is still queued: a peer that puts a burst of small samples and
    closes at once loses the end of it (``pytest -m slow tests/integration/test_transport.py``
    shows the loss, the default test its fix). Neither a liveliness query (a declaration, sent at control
    priority, ahead of the data) nor a query nobody answers (the session knows there is no route
    and answers itself) waits for the queue. A query that every service answers does: it travels
    at data priority behind the samples on each link, and a service answers it on the thread that
    delivered the samples before it, so its last reply means they are all in. Every Valet service
    answers ``keys.any_ping``; the caller names the selector. Bounded by ``timeout_s``; a dead peer
    makes it return, never raise. Returns the number of replies.
    """
    n = 0
    try:
        for _ in session.get(selector, target=zenoh.QueryTarget.ALL, congestion_control=zenoh.CongestionControl.BLOCK,
                             timeout=timeout_s):
            n += 1
    except zenoh.ZError:
        pass
    return n


def loopback(port: int) -> str:
    """The TCP loopback endpoint of ``port``."""
    return f"tcp/127.0.0.1:{port}"


def timestamp_ns(ts: "zenoh.Timestamp | None") -> int | None:
    """A Zenoh timestamp as unix nanoseconds (None stays None)."""
    return None if ts is None else int(ts.get_time_as_ntp64().as_nanos())


__all__ = ["TransportConfig", "TransportError", "zenoh_config", "open_session", "read_credentials", "flush", "loopback",
           "timestamp_ns"]
