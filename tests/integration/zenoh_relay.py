"""A Zenoh router between two networks, for tests: the transport flags in, a router that routes between them out.

``python -m tests.integration.zenoh_relay --mode router --listen E1 --connect E2`` runs until SIGINT or SIGTERM.
The emulated-hosts test runs it on host A, listening on a unix socket (a file, which the test's session reaches
from outside A's network namespace) and connected to A's router over TCP: the test sees the hosts' network without
an interface of its own in it.
"""

from __future__ import annotations

import signal
import sys
import threading

import tyro

from common.transport import TransportConfig, TransportError, open_session


def main(argv: list[str] | None = None) -> int:
    t = tyro.cli(TransportConfig, args=argv, prog="zenoh_relay", config=(tyro.conf.OmitArgPrefixes,))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = open_session(t)
    except TransportError as exc:
        print(f"zenoh_relay: {exc}", file=sys.stderr)
        return 2
    with session:
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
