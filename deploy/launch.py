"""``valet launch SYSTEM.toml``: a system file in; a router, supervised service processes and a status table out.

Starts a Zenoh router (``valet router``, a process of its own), then every service instance the
system file names as its own process, waits for each one's liveliness token, shows a live status
table (service, instance, host, pid, state, restarts, msgs/s, errors), restarts a crashed process
(the router too) with exponential backoff, and on Ctrl-C/SIGTERM (or after ``duration_s``) stops
everything: SIGINT to each child, SIGKILL to any that outlive the grace period. A child whose
liveliness token has been gone for ``--hung-s`` while its process runs is hung (stopped, deadlocked):
it is killed and restarted like a crashed one. A restarted service is told how many times it was
restarted (``--restarts N``), so that the learner resumes its run on start from its checkpoint.
``--connect tcp/HOST:PORT`` joins another host's router instead of starting one and runs only the
services of this system file; there a lost token may be a cut link, so nothing is killed for it.
With a ``[security]`` table the router authenticates users and applies access control, and every
process joins it as a client with its role's credentials (deploy/security/README.md).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import tyro
import zenoh
from rich.console import Console
from rich.live import Live
from rich.table import Table

from common import keys, messages
from common.config import ConfigError, SystemConfig, load_system
from common.client import WorkerPool
from common.messages import core_pb2, sim_pb2
from common.runner import CONFIG_ERROR_EXIT
from common.service import ServiceError, call
from common.transport import DEFAULT_ROUTER_PORT, TransportConfig, open_session
from common.bus import ZenohBus
from deploy import graph, router
from deploy.security import keystore
from deploy.security.acl import OPERATOR

DEFAULT_SYSTEM = "default.toml"
ROUTER_INSTANCE = "router-0"


def default_system_path() -> Path:
    """The system file embedded in the package (the quick start's main job)."""
    return Path(str(resources.files("deploy") / "systems" / DEFAULT_SYSTEM))


@dataclass(frozen=True)
class LaunchArgs:
    """Start a Valet system: router, services, supervision, status table."""

    system: tyro.conf.Positional[Path | None] = None
    """System TOML file (default: the embedded deploy/systems/default.toml)."""
    connect: tuple[str, ...] = ()
    """Join the router at these endpoints instead of starting one (a second host's workers)."""
    duration: float | None = None
    """Seconds to run, then stop cleanly (default: the system file's duration_s; 0: until Ctrl-C)."""
    table: bool | None = None
    """Show the live status table (default: when stdout is a terminal)."""
    grace_s: float = 20.0
    """Seconds a child gets to exit after SIGINT before it is killed."""
    hung_s: float = 10.0
    """Seconds a running child may be without its liveliness token before it is killed as hung and restarted
    (0: never; not with --connect)."""
    log_level: str = "info"
    """Log level passed to the services."""
    rerun_serve: bool = False
    """Serve the live recording in Rerun's web viewer (the logger prints the address); the system then runs
    on after its stop_on message, until Ctrl-C or the duration."""


@dataclass
class Child:
    service: str
    instance: str
    argv: list[str]
    restart: bool
    proc: subprocess.Popen | None = None
    restarts: int = 0
    started_at: float = 0.0
    next_start: float = 0.0
    backoff_s: float = 0.5
    state: str = "starting"
    status: core_pb2.Status | None = None
    exit_codes: list[int] = field(default_factory=list)
    lost_at: float | None = None
    """when its liveliness token went while its process ran (monotonic seconds)"""


def _die_with_parent() -> None:
    """In the child: receive SIGTERM if the launcher dies (even by kill -9), so nothing is left behind."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _connect_endpoints(listen: tuple[str, ...]) -> tuple[str, ...]:
    """Where local children reach the router: a wildcard listen address becomes loopback."""
    out = []
    for ep in listen:
        proto, _, addr = ep.partition("/")
        host, _, port = addr.rpartition(":")
        if host in ("0.0.0.0", "[::]", "::", ""):
            host = "127.0.0.1"
        out.append(f"{proto}/{host}:{port}")
    return tuple(out)


class RouterFailed(RuntimeError):
    """The router process exited or did not come up while the system started (it printed its own reason)."""


class Launcher:
    def __init__(self, system: SystemConfig, *, connect: tuple[str, ...] = (), log_level: str = "info", grace_s: float = 20.0,
                 rerun_serve: bool = False, hung_s: float = 10.0):
        self.system = system
        self.ns = system.transport.namespace
        self.grace_s = grace_s
        self.hung_s = 0.0 if connect else hung_s
        self.console = Console(stderr=True)
        self.stop_event = threading.Event()
        self._lock = threading.Lock()
        self.alive: set[str] = set()
        self.children: list[Child] = []
        # Security first: a missing keystore file is a config error before anything listens.
        security = system.security
        if connect:
            self.router_endpoints = connect
        else:
            proto = "tls" if security is not None and security.tls else "tcp"
            listen = system.router_listen or (f"{proto}/127.0.0.1:{DEFAULT_ROUTER_PORT}",)
            self.router_endpoints = _connect_endpoints(listen)
            router_cfg = keystore.router_cfg(security, ns=self.ns) if security is not None else ()
            router_transport = TransportConfig(mode="router", listen=listen, namespace=self.ns, cfg=system.transport.cfg + router_cfg,
                                               lease_ms=system.transport.lease_ms)
            self.children.append(Child(router.SERVICE, ROUTER_INSTANCE,
                                       [sys.executable, "-m", "deploy.router", "--instance", ROUTER_INSTANCE,
                                        *router_transport.to_args()], restart=True))
        self._session_transport = self.joining(OPERATOR, TransportConfig(
            mode="peer", connect=self.router_endpoints, namespace=self.ns, cfg=system.transport.cfg,
            lease_ms=system.transport.lease_ms))
        child_transport = TransportConfig(
            mode="peer",
            connect=self.router_endpoints,
            namespace=self.ns,
            cfg=system.transport.cfg,
            lease_ms=system.transport.lease_ms,
        )
        for entry in system.services:
            for inst in entry.instances:
                argv = [sys.executable, "-m", f"services.{entry.name}", "--instance", inst, "--log-level", log_level]
                if system.path is not None:
                    argv += ["--config", str(system.path)]
                argv += self.joining(entry.name, child_transport).to_args() + list(entry.args)
                if rerun_serve and entry.name == "logger":
                    argv.append("--rerun-serve")
                self.children.append(Child(entry.name, inst, argv, entry.restart))
        self.session: zenoh.Session | None = None
        self._handles: list = []
        self.stop_on_seen = threading.Event()

    @property
    def router(self) -> Child | None:
        """The router process this launcher runs (none with ``--connect``)."""
        return self.children[0] if self.children and self.children[0].service == router.SERVICE else None

    def _raise_if_router_exited(self) -> None:
        """:class:`RouterFailed` if this launcher's router process has exited (while the system starts)."""
        r = self.router
        if r is not None and r.proc is not None and r.proc.poll() is not None:
            raise RouterFailed(f"the router exited with {r.proc.returncode} while starting")

    def _join(self, deadline: float) -> None:
        """Open this launcher's session and subscribe. A client (``[security]``) cannot open before the router
        listens: it tries again until the router process is up, exits (:class:`RouterFailed`) or ``deadline``."""
        while True:
            try:
                self.session = open_session(self._session_transport)
                break
            except Exception as exc:  # zenoh: "Unable to connect to any of [...]"
                self._raise_if_router_exited()
                if self.router is None or time.monotonic() >= deadline or self.stop_event.is_set():
                    raise RouterFailed(f"cannot join the router at {', '.join(self.router_endpoints)}: "
                                       f"{str(exc).splitlines()[0]}") from None
                time.sleep(0.1)
        s = self.session
        self._handles = [s.liveliness().declare_subscriber(keys.any_alive(ns=self.ns), self._on_token, history=True),
                         s.declare_subscriber(keys.any_status(ns=self.ns), self._on_status)]
        if self.system.stop_on:
            self._handles.append(s.declare_subscriber(f"{self.ns}/{self.system.stop_on}", lambda _s: self.stop_on_seen.set()))

    def joining(self, role: str, transport: TransportConfig) -> TransportConfig:
        """How a process of ``role`` joins this system's router: ``transport`` as it is, or, with ``[security]``, as a
        client with the role's credentials (:class:`ConfigError` for a keystore that lacks them)."""
        if self.system.security is None:
            return transport
        return keystore.client_transport(self.system.security, role, transport)

    # ------------------------------------------------------------ tracking
    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(key)
            else:
                self.alive.discard(key)

    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            st = messages.decode(sample.payload.to_bytes(), str(sample.encoding), core_pb2.Status)
        except messages.DecodeError:
            return
        with self._lock:
            for c in self.children:
                if c.service == st.service and c.instance == st.instance:
                    c.status = st

    def token(self, c: Child) -> str:
        return keys.alive(c.service, c.instance, ns=self.ns)

    def is_alive(self, c: Child) -> bool:
        with self._lock:
            return self.token(c) in self.alive

    # ----------------------------------------------------------- processes
    def _spawn(self, c: Child) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # One BLAS/OpenMP thread per process unless told otherwise: on 2 busy cores, thread pools
        # of several processes fight (measured: a 1e6-point matmul went from 14 ms to 99 ms median).
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")
        argv = c.argv + (["--restarts", str(c.restarts)] if c.restarts and c is not self.router else [])
        c.proc = subprocess.Popen(argv, env=env, preexec_fn=_die_with_parent)
        c.started_at = time.monotonic()
        c.state = "starting"
        c.status = None
        c.lost_at = None

    def start_all(self) -> None:
        """Start the router (and wait until it is up: :class:`RouterFailed` if it is not within the system's
        ``ready_timeout_s``), join it, then start every service."""
        deadline = time.monotonic() + self.system.ready_timeout_s
        r = self.router
        if r is not None:
            self._spawn(r)
        self._join(deadline)
        if r is not None:
            while not self.is_alive(r):
                self._raise_if_router_exited()
                if time.monotonic() >= deadline or self.stop_event.is_set():
                    raise RouterFailed(f"the router did not come up within {self.system.ready_timeout_s:.0f} s")
                time.sleep(0.02)
        for c in self.children:
            if c is not r:
                self._spawn(c)

    def wait_ready(self, timeout_s: float) -> list[Child]:
        """Wait for every child's liveliness token; returns those that did not come up."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not self.stop_event.is_set():
            pending = [c for c in self.children if not self.is_alive(c)]
            for c in pending:
                if c.proc is not None and c.proc.poll() is not None:
                    return [c]  # exited during start-up: a config error, reported by the child itself
            if not pending:
                for c in self.children:
                    c.state = "running"
                return []
            time.sleep(0.05)
        return [c for c in self.children if not self.is_alive(c)]

    def supervise_once(self) -> None:
        now = time.monotonic()
        # A service's lost token means a hung process only while the router is up: while the router restarts every
        # token is gone, and afterwards each service gets hung_s to reconnect. The router's own is always judged.
        r = self.router
        router_up = r is not None and r.state == "running" and self.is_alive(r)
        for c in self.children:
            if c.proc is None:
                if now >= c.next_start:
                    self._spawn(c)
                continue
            rc = c.proc.poll()
            if rc is None:
                alive = self.is_alive(c)
                if c.state in ("starting", "restarting") and alive:
                    c.state = "running"
                if c.state == "running" and now - c.started_at > 30.0:
                    c.backoff_s = 0.5  # stayed up: the next crash restarts quickly again
                if c.state == "running":
                    judged = self.hung_s > 0 and (router_up or c is r)
                    c.lost_at = None if alive or not judged else (c.lost_at or now)
                    if c.lost_at is not None and now - c.lost_at >= self.hung_s:
                        self.console.log(f"{c.service}/{c.instance} has been without its liveliness token for "
                                         f"{now - c.lost_at:.0f} s while its process runs: killing it as hung")
                        c.proc.kill()
                continue
            c.exit_codes.append(rc)
            c.proc = None
            if rc == 0 or self.stop_event.is_set():
                # A clean exit is the service's own decision (or the Ctrl-C that reached the whole
                # process group before this loop saw it): not a crash, so no restart.
                c.state = "exited 0" if rc == 0 else f"exited {rc}"
                c.next_start = float("inf")
                continue
            if not c.restart:
                c.state = f"exited {rc}"
                c.next_start = float("inf")
                continue
            c.restarts += 1
            c.state = "restarting"
            c.next_start = now + c.backoff_s
            self.console.log(f"{c.service}/{c.instance} exited with {rc}; restart {c.restarts} in {c.backoff_s:.1f} s")
            c.backoff_s = min(c.backoff_s * 2, 10.0)

    def stop_all(self) -> None:
        """SIGINT every service, the recorders last: what the others publish while they drain (perception's
        last frames) still reaches the recording; then the router."""
        running = [c for c in self.children if c.proc is not None and c.proc.poll() is None]
        last = ("logger", router.SERVICE)
        for wave in ([c for c in running if c.service not in last], [c for c in running if c.service == "logger"],
                     [c for c in running if c.service == router.SERVICE]):
            self._stop(wave)

    def _stop(self, procs: list[Child]) -> None:
        deadline = time.monotonic() + self.grace_s
        for c in procs:
            # A child still starting may not have installed its handlers yet: SIGINT would end it with a
            # KeyboardInterrupt traceback, SIGTERM ends it quietly (and, once handled, as cleanly as SIGINT).
            sig = signal.SIGTERM if c.state in ("starting", "restarting") else signal.SIGINT
            c.state = "stopping"
            try:
                c.proc.send_signal(sig)  # type: ignore[union-attr]
            except ProcessLookupError:
                pass
        for c in procs:
            try:
                c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))  # type: ignore[union-attr]
            except subprocess.TimeoutExpired:
                self.console.log(f"{c.service}/{c.instance} did not stop in {self.grace_s:.0f} s: killing")
                c.proc.kill()  # type: ignore[union-attr]
                c.proc.wait()  # type: ignore[union-attr]
            c.state = "stopped"

    def close(self) -> None:
        for h in self._handles:
            try:
                h.undeclare()
            except Exception:
                pass
        if self.session is not None:
            self.session.close()

    # --------------------------------------------------------------- views
    def table(self) -> Table:
        t = Table(title=f"valet: {self.system.name} (router {', '.join(self.router_endpoints)})")
        for col in ("service", "instance", "host", "pid", "state", "restarts", "msgs/s", "errors"):
            t.add_column(col, justify="right" if col in ("pid", "restarts", "msgs/s", "errors") else "left")
        with self._lock:
            for c in self.children:
                st = c.status
                rate = f"{st.received_per_s + st.published_per_s:.0f}" if st else "-"
                t.add_row(
                    c.service,
                    c.instance,
                    st.host if st else (socket.gethostname() if c is self.router else "-"),
                    str(c.proc.pid) if c.proc else "-",
                    c.state,
                    str(c.restarts),
                    rate,
                    str(st.errors) if st else "-",
                )
        return t

    def recordings(self) -> list[str]:
        """Files the system's loggers write (asked through their control queryable)."""
        files: list[str] = []
        for c in self.children:
            if c.service != "logger":
                continue
            try:
                for st in call(ZenohBus(self.session, owns_session=False), keys.queryable("logger", c.instance, keys.Topic.CONTROL, ns=self.ns),
                               core_pb2.LoggerControl(command="status"), core_pb2.LoggerState, timeout_s=5.0):
                    files += list(st.files) + ([st.rrd_path] if st.rrd_path else [])
            except ServiceError as exc:
                self.console.log(f"logger {c.instance}: {exc}")
        return files


@contextlib.contextmanager
def system_workers(system_file: Path, workers: int, *, timeout_s: float = 900.0) -> Iterator[WorkerPool]:
    """Start ``system_file`` (it must run simulator workers) and yield a pool over its workers; stop it after.

    ValueError for a file that cannot be read or runs no simulator; RuntimeError when the system or
    ``workers`` workers are not live in time. ``timeout_s`` is each rollout's deadline.
    """
    try:
        system = load_system(system_file)
    except (ConfigError, OSError) as exc:
        raise ValueError(f"--system: {exc}") from None
    if "simulator" not in {s.name for s in system.services}:
        raise ValueError(f"--system {system_file}: runs no simulator workers")
    launcher = Launcher(system, log_level="warning")
    bus = pool = None
    try:
        launcher.start_all()
        missing = launcher.wait_ready(system.ready_timeout_s)
        if missing:
            raise RuntimeError(f"not ready within {system.ready_timeout_s:.0f} s: {', '.join(c.instance for c in missing)}")
        ns = system.transport.namespace
        bus = ZenohBus(open_session(launcher.joining(OPERATOR, TransportConfig(mode="peer", connect=launcher.router_endpoints,
                                                                               namespace=ns))))
        pool = WorkerPool(bus, service="simulator", queryable=keys.Topic.ROLLOUT, reply_type=sim_pb2.RolloutResult,
                          timeout_s=timeout_s, namespace=ns)
        if not pool.wait_for_workers(workers, 60.0):
            raise RuntimeError(f"fewer than {workers} simulator workers live")
        yield pool
    finally:
        if pool is not None:
            pool.close()
        if bus is not None:
            bus.close()
        launcher.stop_all()
        launcher.close()


def run(args: LaunchArgs) -> int:
    path = args.system or default_system_path()
    try:
        system = load_system(path)
    except ConfigError as exc:
        print(f"valet launch: config error: {exc}", file=sys.stderr)
        return 2
    if not system.services:
        print(f"valet launch: {path} names no service", file=sys.stderr)
        return 2
    known = graph.services()
    unknown = [s.name for s in system.services if s.name not in known]
    if unknown:
        print(f"valet launch: config error: services.{unknown[0]}: unknown service (known: {', '.join(sorted(known))})",
              file=sys.stderr)
        return 2
    duration = system.duration_s if args.duration is None else args.duration
    try:
        launcher = Launcher(system, connect=args.connect, log_level=args.log_level, grace_s=args.grace_s,
                            rerun_serve=args.rerun_serve, hung_s=args.hung_s)
    except ConfigError as exc:  # the [security] table names a file that is missing or malformed
        print(f"valet launch: config error: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum, _frame):
        launcher.stop_event.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    show_table = sys.stdout.isatty() if args.table is None else args.table
    code = 0
    files: list[str] = []
    try:
        try:
            launcher.start_all()
        except RouterFailed as exc:  # the router printed why (a port taken, a bad endpoint)
            print(f"valet launch: {exc}", file=sys.stderr)
            return 1
        missing = launcher.wait_ready(system.ready_timeout_s)
        if missing and not launcher.stop_event.is_set():
            exited = [c for c in missing if c.proc is not None and c.proc.poll() is not None]
            if exited and exited[0].proc.returncode == CONFIG_ERROR_EXIT:
                return CONFIG_ERROR_EXIT  # the service printed its one line naming the field (common.runner)
            if exited:
                c = exited[0]
                print(f"valet launch: {c.service}/{c.instance} exited with {c.proc.returncode} while starting", file=sys.stderr)
                code = 1
                return code
            names = ", ".join(f"{c.service}/{c.instance}" for c in missing)
            print(f"valet launch: not ready within {system.ready_timeout_s:.0f} s: {names}", file=sys.stderr)
            code = 1
            return code
        print(f"valet launch: {system.name}: {len(launcher.children)} processes ready "
              f"(router {', '.join(launcher.router_endpoints)})", flush=True)
        deadline = time.monotonic() + duration if duration > 0 else float("inf")
        if args.rerun_serve:
            deadline = float("inf") if args.duration is None else deadline
        served = False
        live = Live(launcher.table(), console=Console(), refresh_per_second=2, transient=False) if show_table else None
        if live:
            live.start()
        try:
            while not launcher.stop_event.is_set() and time.monotonic() < deadline:
                if launcher.stop_on_seen.is_set() and args.rerun_serve and not served:
                    served = True
                    print(f"valet launch: {system.stop_on} reported: serving the recording until Ctrl-C", flush=True)
                if launcher.stop_on_seen.is_set() and not args.rerun_serve:
                    print(f"valet launch: {system.stop_on} reported: stopping", flush=True)
                    time.sleep(1.0)  # let the last samples reach the logger
                    break
                launcher.supervise_once()
                if live:
                    live.update(launcher.table())
                launcher.stop_event.wait(0.1)
        finally:
            if live:
                live.update(launcher.table())
                live.stop()
        files = launcher.recordings()
    finally:
        launcher.stop_all()
        launcher.close()
    for f in files:
        if Path(f).exists():
            print(f"recorded: {f} ({Path(f).stat().st_size / 1e6:.1f} MB)")
    return code


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(LaunchArgs, args=argv, prog="valet launch")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
