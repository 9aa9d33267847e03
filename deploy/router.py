"""``valet router``: a system's Zenoh router as a process of its own, which ``valet launch`` supervises.

The router is the one process every other joins through (and, with ``[security]``, the one that checks
them), so it gets what every service gets from the launcher: a restart when it dies. Its services and
commands reconnect to the new one by themselves; Zenoh retries a connect endpoint that went away
(tests/integration/test_faults.py restarts it under a running system). It announces itself with the
liveliness token ``<ns>/alive/router/<instance>``, so that the launcher sees when it is up again.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass, replace

import tyro

from common import keys
from common.runner import fail
from common.service import install_stop_signals
from common.transport import TransportConfig, TransportError, open_session

SERVICE = "router"
"""The service segment of the router's liveliness token."""


@dataclass(frozen=True)
class RouterArgs:
    """Run a Zenoh router that announces itself with a liveliness token."""

    instance: str = "router-0"
    """Instance name (the last segment of its liveliness token)."""
    transport: TransportConfig = TransportConfig(mode="router")
    """Where it listens (--listen), its namespace, lease and extra Zenoh entries (--cfg)."""


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(RouterArgs, args=argv, prog="valet router", config=(tyro.conf.OmitArgPrefixes,))
    transport = replace(args.transport, mode="router")
    stop = threading.Event()
    install_stop_signals(stop)
    try:
        session = open_session(transport)
    except TransportError as exc:
        fail("valet router", f"transport error: {exc}")
    except Exception as exc:  # zenoh cannot listen: the port is taken, the endpoint is malformed
        fail("valet router", f"cannot listen on {', '.join(transport.listen) or 'the default endpoint'}: "
                             f"{str(exc).splitlines()[0]}", code=1)
    with session:
        token = session.liveliness().declare_token(keys.alive(SERVICE, args.instance, ns=transport.namespace))
        stop.wait()
        token.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
