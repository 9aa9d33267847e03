"""Helpers for multi-process tests: free loopback ports, system files, launched systems, waiting on tokens."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import psutil
import pytest
import zenoh

from common import keys, messages
from common.bus import ZenohBus
from common.messages import core_pb2
from common.service import ServiceError, call
from common.testing import free_port
from common.transport import TransportConfig, loopback, open_session

REPO = Path(__file__).resolve().parents[2]



def wait_until(pred, timeout: float, what: str, period: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def alive_keys(session: zenoh.Session, ns: str = keys.DEFAULT_NAMESPACE) -> set[str]:
    return {str(r.ok.key_expr) for r in session.liveliness().get(keys.any_alive(ns=ns), timeout=2.0) if r.ok is not None}


def wait_alive(session, service: str, instance: str, timeout: float = 60.0, *, proc: subprocess.Popen | None = None) -> None:
    """Wait for a liveliness token; fail at once (with the process output) if ``proc`` exits first."""
    key = keys.alive(service, instance)

    def ready():
        if proc is not None and proc.poll() is not None:
            out = proc.stdout.read() if proc.stdout else ""
            raise AssertionError(f"process exited with {proc.returncode} before {key} appeared:\n{out}")
        return key in alive_keys(session)

    wait_until(ready, timeout, f"liveliness token {key}")


def logger_state(session, instance: str = "logger-0") -> core_pb2.LoggerState:
    return call(ZenohBus(session, owns_session=False), keys.queryable("logger", instance, keys.Topic.CONTROL),
                core_pb2.LoggerControl(command="status"), core_pb2.LoggerState, timeout_s=10.0)[0]


def logger_table(out_dir: Path, **config) -> str:
    """The system-file tables of one logger recording to ``out_dir`` (extra config fields as keywords)."""
    lines = ["[services.logger]", "replicas = 1", "[services.logger.config]", f'output_dir = "{out_dir}"']
    lines += [f"{k} = {str(v).lower() if isinstance(v, bool) else v}" for k, v in config.items()]
    return "\n".join(lines) + "\n"


def write_system(path: Path, port: int, services: str, *, duration: float = 0.0) -> Path:
    path.write_text(
        f'[system]\nname = "test"\nduration_s = {duration}\nready_timeout_s = 90.0\n\n'
        f'[router]\nlisten = ["{loopback(port)}"]\n\n{services}'
    )
    return path


@contextmanager
def launched(system: Path, cwd: Path, *args: str, output: Path | None = None):
    """``valet launch SYSTEM [ARGS]`` as a subprocess, its output on ``proc.stdout`` (or in the file ``output``);
    SIGINT and wait on exit."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    out = subprocess.PIPE if output is None else open(output, "w")
    proc = subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "launch", str(system), "--table", "False", "--grace-s", "30", *args],
        cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT, text=True,
    )
    if output is not None:
        out.close()  # the child has it
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=90)
            except subprocess.TimeoutExpired:
                for child in psutil.Process(proc.pid).children(recursive=True):
                    child.kill()
                proc.kill()
                proc.wait()


def spawn_service(name: str, *args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", f"services.{name}", *args], cwd=cwd,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))


def stop_process(proc: subprocess.Popen, timeout: float = 60.0) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    return proc.wait(timeout=timeout)


def stop_or_kill(proc: subprocess.Popen, timeout: float = 30.0) -> int:
    """SIGINT, then SIGKILL if it outlives ``timeout`` (clean-up: never raises for a slow stop)."""
    try:
        return stop_process(proc, timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


@pytest.fixture
def router():
    """A Zenoh router in this process on a free loopback port; yields (session, endpoint)."""
    port = free_port()
    s = open_session(TransportConfig(mode="router", listen=(loopback(port),)))
    try:
        yield s, loopback(port)
    finally:
        s.close()


def publisher(session, key: str, msg_type, *, block: bool = True):
    return session.declare_publisher(
        key, encoding=zenoh.Encoding(messages.encoding_of(msg_type)),
        congestion_control=zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP,
    )


__all__ = ["ServiceError"]


@pytest.fixture
def system(router, tmp_path):
    """start(service, instance, *args) -> process; every process stopped after the test."""
    session, endpoint = router
    procs: list = []

    def start(service: str, instance: str, *args: str, module: str | None = None):
        argv = ("--connect", endpoint, "--instance", instance, "--log-level", "warning", *args)
        if module is None:
            p = spawn_service(service, *argv, cwd=tmp_path)
        else:
            env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))  # the tests package is not installed
            p = subprocess.Popen([sys.executable, "-m", module, *argv], cwd=tmp_path, env=env)
        procs.append(p)
        wait_alive(session, service, instance, timeout=120, proc=p)
        return p

    try:
        yield start
    finally:
        for p in procs:
            if p.poll() is None:
                try:
                    stop_process(p, timeout=30)
                except Exception:
                    p.kill()
                    p.wait()


def retrying(fn, timeout=30.0):
    """A fresh session may not reach a queryable at once (no reply): ask again until it answers."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return fn()
        except ServiceError as exc:
            if exc.code != "timeout" or time.monotonic() > deadline:
                raise
            time.sleep(0.2)
