"""Hostile input on a launched system (tests/fuzz.py): no crash, no hang, every rejection counted in status."""

from __future__ import annotations

import threading
from pathlib import Path

import psutil
import pytest

from common import keys
from common.transport import TransportConfig, loopback, open_session
from tests import fuzz
from tests.integration.conftest import free_port, launched, logger_table, wait_alive, write_system

SERVICES = {"logger": "logger-0", "simulator": "sim-0", "perception": "perception-0", "estimator": "estimator-0",
            "learner": "learner-0"}


def fuzz_system(tmp_path: Path, port: int, *, gait: bool) -> Path:
    """The cheapest system with every service that has inputs or queryables (gait: the planner too): nothing runs
    on start, the learner's runs find no workers (a valid ``train`` answers ``unavailable`` at once instead of
    running for minutes)."""
    gait_table = "\n[services.gait]\n[services.gait.config]\nwait_workers_s = 0.2\nrollout_timeout_s = 20.0\n"
    return write_system(tmp_path / "fuzz.toml", port, logger_table(tmp_path / "rec", rrd=False) + f"""
[services.simulator]
instance_prefix = "sim"
[services.simulator.config]
max_steps = 200

[services.perception]

[services.estimator]
[services.estimator.config]
model = "esf-topology"

[services.learner]
[services.learner.config]
workers_service = "nobody"
wait_workers_s = 0.2
checkpoint_dir = "{tmp_path / 'learner'}"
""" + (gait_table if gait else ""))


@pytest.fixture
def fuzzed_system(request, tmp_path):
    """A launched fuzz system (with gait when parametrized True): yields (session, launcher process, its output
    lines, the service instances); stops it after."""
    gait = getattr(request, "param", False)
    services = {**SERVICES, "gait": "gait-0"} if gait else SERVICES
    port = free_port()
    with launched(fuzz_system(tmp_path, port, gait=gait), tmp_path) as proc:
        out: list[str] = []
        reader = threading.Thread(target=lambda: out.extend(proc.stdout), daemon=True)  # the children log to this pipe
        reader.start()
        with open_session(TransportConfig(connect=(loopback(port),))) as session:
            for service, inst in services.items():
                wait_alive(session, service, inst, timeout=120, proc=proc)
            yield session, proc, out, services


def _children(proc) -> dict[int, str]:
    return {p.pid: " ".join(p.cmdline()[2:5]) for p in psutil.Process(proc.pid).children(recursive=True)}


def _check(session, proc, out: list[str], services: dict[str, str], report: fuzz.Report, children: dict[int, str]) -> None:
    assert not report.problems, report.summary()
    # every instance was sent input it had to refuse, and counted it (a shortfall is one of the problems)
    assert {f"{s}/{i}" for s, i in services.items()} <= {name for name, n in report.owed.items() if n > 0}, report.summary()
    assert proc.poll() is None and _children(proc) == children, "a service process was replaced"
    assert not any("exited with" in line for line in out), "".join(out[-40:])  # the launcher restarted nothing
    for service, inst in services.items():
        assert fuzz.ping(session, service, inst, keys.DEFAULT_NAMESPACE, 2.0) is not None, f"{service}/{inst} does not answer ping"
    assert not any("Traceback" in line for line in out), "".join(out[-80:])
    assert len(out) < 1500, f"{len(out)} lines logged: the log must stay bounded under a storm"


def _fuzz_and_check(fuzzed_system, *, messages: int, seed: int, burst: int, huge: int) -> None:
    session, proc, out, services = fuzzed_system
    children = _children(proc)
    report = fuzz.run(session, messages_total=messages, seed=seed, burst=burst, huge=huge)
    print(report.summary())
    assert report.messages == messages
    _check(session, proc, out, services, report, children)


def test_hostile_input_crashes_nothing_and_every_rejection_is_counted(fuzzed_system):
    _fuzz_and_check(fuzzed_system, messages=400, seed=1, burst=100, huge=2)


@pytest.mark.slow
@pytest.mark.parametrize("fuzzed_system", [True], indirect=True, ids=["with-gait"])
def test_ten_thousand_hostile_messages(fuzzed_system):
    _fuzz_and_check(fuzzed_system, messages=10_000, seed=2, burst=500, huge=16)
