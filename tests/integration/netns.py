"""Emulated hosts for multi-host tests: names in, Linux network namespaces on one private /24 out, all removed after.

:func:`emulated_hosts` makes one network namespace per host (``valet-<pid>-<host>``) and a switch namespace
(``valet-<pid>-hub``) holding a bridge; each host's ``eth0`` is a veth whose other end is a port of that bridge, so
the hosts reach each other on ``10.X.Y.0/24`` and nothing else (no interface, address or route is added to the
namespace the tests run in). :meth:`Network.link` pulls a host's cable (its switch port down) and plugs it back;
:meth:`Network.popen` runs a command on a host (``ip netns exec``).

Everything is deleted at exit, after a failed test too: first the processes still inside the namespaces, then the
namespaces (a veth goes with its namespace, the bridge with the switch's). Namespaces that an earlier run left
behind (``valet-<pid>-*`` of a pid that is gone) are deleted on the way in. It needs root (CAP_SYS_ADMIN) and
iproute2; where a namespace cannot be made, the calling test is skipped with the reason.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import os
import signal
import subprocess
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import pytest

PREFIX = "valet"
"""first part of every namespace name: ``<PREFIX>-<pid>-<host>``"""
HUB = "hub"
"""host name of the switch namespace"""
IP_TIMEOUT_S = 10.0
"""one ``ip`` command's limit, seconds"""


class NetnsError(RuntimeError):
    """An ``ip`` command failed; the message holds the command and its stderr."""


@dataclass(frozen=True)
class Host:
    """One emulated host."""

    name: str
    netns: str
    """its network namespace"""
    address: str
    """its IPv4 address on eth0"""
    port: str
    """its switch port (the bridge side of its veth, in the switch namespace)"""


@dataclass(frozen=True)
class Network:
    """The hosts of :func:`emulated_hosts` and the switch between them."""

    hosts: dict[str, Host]
    hub: str
    """the switch's namespace"""
    subnet: ipaddress.IPv4Network

    def __getitem__(self, name: str) -> Host:
        return self.hosts[name]

    def argv(self, host: str, argv: Sequence[str]) -> list[str]:
        """``argv`` as a command line that runs it on ``host``."""
        return ["ip", "netns", "exec", self.hosts[host].netns, *argv]

    def popen(self, host: str, argv: Sequence[str], **kw) -> subprocess.Popen:
        """Start ``argv`` on ``host`` (``kw`` go to Popen); ``ip netns exec`` execs it, so the pid is the command's."""
        return subprocess.Popen(self.argv(host, argv), **kw)

    def link(self, host: str, *, up: bool) -> None:
        """Plug ``host``'s cable in (``up``) or pull it out: its switch port up or down (its own eth0 is untouched)."""
        _ip("-n", self.hub, "link", "set", "dev", self.hosts[host].port, "up" if up else "down")


def _ip(*args: str) -> str:
    """Run ``ip ARGS``; its stdout, or :class:`NetnsError` with its stderr."""
    try:
        r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=IP_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NetnsError(f"ip {' '.join(args)}: {exc}") from None
    if r.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {r.stderr.strip() or f'exit status {r.returncode}'}")
    return r.stdout


def _namespaces() -> list[str]:
    return [line.split()[0] for line in _ip("netns", "list").splitlines() if line.strip()]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _delete(netns: str) -> None:
    """Kill what still runs in ``netns``, then delete it (a namespace with a process in it outlives its name)."""
    with contextlib.suppress(NetnsError):
        for pid in _ip("netns", "pids", netns).split():
            with contextlib.suppress(ProcessLookupError):
                os.kill(int(pid), signal.SIGKILL)
    with contextlib.suppress(NetnsError):
        _ip("netns", "delete", netns)


def remove_stale(prefix: str = PREFIX) -> list[str]:
    """Delete the ``<prefix>-<pid>-*`` namespaces of pids that no longer run (an earlier run killed before its
    clean-up); returns their names."""
    stale = []
    for ns in _namespaces():
        parts = ns.split("-")
        if len(parts) >= 3 and parts[0] == prefix and parts[1].isdigit() and not _pid_alive(int(parts[1])):
            _delete(ns)
            stale.append(ns)
    return stale


def _in_use() -> list[ipaddress.IPv4Network]:
    """The IPv4 networks of this namespace's addresses and routes (the default route aside)."""
    nets = []
    for entry in json.loads(_ip("-j", "-4", "addr", "show") or "[]"):
        for a in entry.get("addr_info", []):
            nets.append(ipaddress.ip_network(f"{a['local']}/{a['prefixlen']}", strict=False))
    for r in json.loads(_ip("-j", "-4", "route", "show", "table", "all") or "[]"):
        if r.get("dst") not in (None, "default"):
            nets.append(ipaddress.ip_network(r["dst"], strict=False))
    return nets


def free_subnet(seed: int) -> ipaddress.IPv4Network:
    """A 10.X.Y.0/24 that overlaps no address or route of this namespace, the first after one picked by ``seed``."""
    used = _in_use()
    for k in range(256 * 256):
        i = (seed + k) % (256 * 256)
        net = ipaddress.ip_network(f"10.{i // 256}.{i % 256}.0/24")
        if not any(net.overlaps(u) for u in used):
            return net
    raise NetnsError("no free 10.X.Y.0/24")


def _make(net: Network) -> None:
    _ip("netns", "add", net.hub)
    _ip("-n", net.hub, "link", "add", "br0", "type", "bridge")
    _ip("-n", net.hub, "link", "set", "dev", "br0", "up")
    for h in net.hosts.values():
        _ip("netns", "add", h.netns)
        # Both ends made in their namespaces at once: the veth never appears in the tests' namespace.
        _ip("link", "add", "eth0", "netns", h.netns, "type", "veth", "peer", "name", h.port, "netns", net.hub)
        _ip("-n", net.hub, "link", "set", "dev", h.port, "master", "br0")
        _ip("-n", net.hub, "link", "set", "dev", h.port, "up")
        _ip("-n", h.netns, "link", "set", "dev", "lo", "up")
        _ip("-n", h.netns, "addr", "add", f"{h.address}/{net.subnet.prefixlen}", "dev", "eth0")
        _ip("-n", h.netns, "link", "set", "dev", "eth0", "up")


@contextlib.contextmanager
def emulated_hosts(names: Sequence[str], *, prefix: str = PREFIX) -> Iterator[Network]:
    """Hosts ``names`` on one switch (see the module docstring); skips the calling test where namespaces cannot
    be made, deletes them all at exit."""
    if len(set(names)) != len(names) or HUB in names or not 1 <= len(names) <= 250:
        raise ValueError(f"host names must be distinct, not {HUB!r}, 1 to 250 of them: {list(names)}")
    pid = os.getpid()
    try:
        remove_stale(prefix)
        subnet = free_subnet(pid)
    except NetnsError as exc:  # no iproute2
        pytest.skip(f"emulated hosts need iproute2: {exc}")
    addresses = list(subnet.hosts())
    net = Network(
        hosts={n: Host(n, f"{prefix}-{pid}-{n}", str(addresses[i]), f"port-{i}") for i, n in enumerate(names)},
        hub=f"{prefix}-{pid}-{HUB}", subnet=subnet,
    )
    try:
        try:
            _make(net)
        except NetnsError as exc:  # not root, no CAP_SYS_ADMIN, or a kernel without veth or bridges
            pytest.skip(f"emulated hosts need network namespaces with veth and bridge links (root): {exc}")
        yield net
    finally:
        for ns in [h.netns for h in net.hosts.values()] + [net.hub]:
            _delete(ns)


__all__ = ["Host", "Network", "NetnsError", "emulated_hosts", "free_subnet", "remove_stale"]
