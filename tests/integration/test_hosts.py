"""Three emulated hosts (network namespaces on one switch, tests/integration/netns.py): host A runs the router, the
learner and the logger; hosts B and C run simulator workers that join with ``valet launch --connect``. A training
run spreads its rollouts over B and C; B's cable is pulled mid-run: the learner's pool sees B's workers go, re-sends
what they held, and the run ends with every rollout counted once and the policy of a fault-free run, bit for bit.
With the cable back, B's workers rejoin and get work in the next run (the fault-free one). That test takes about
2 minutes on 2 busy cores (``-m slow``); the default run checks the emulated network itself.

The test's own session reaches the hosts through a second Zenoh router on A (tests/integration/zenoh_relay.py),
connected to A's router over TCP and listening on a unix socket, so no interface is added outside the namespaces.
The run is started with the learner's train query rather than ``valet train``: for 10-20 s after the cut, queries
through the routers get no final reply, and ``valet train`` gives up on the one status query that times out meanwhile.
Needs root; skipped otherwise.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import pytest

from common import keys, messages
from common.bus import ZenohBus
from common.messages import core_pb2, learner_pb2
from common.queries import call
from common.transport import DEFAULT_ROUTER_PORT, TransportConfig, open_session
from tests.integration.conftest import REPO, alive_keys, logger_state, retrying, stop_or_kill, wait_alive, wait_until
from tests.integration.netns import Network, emulated_hosts

WORKERS = {"b": ("b-sim-0", "b-sim-1"), "c": ("c-sim-0",)}
DEMOS = 4
"""demonstrations a run asks for first: the learner's default postures and the target (65, 70, 75, 80 deg)"""
POPULATION, BUDGET = 12, 24
"""two CEM iterations of 12 cloth-free rollouts in a 2-D PCA space (about 0.2 s a rollout)"""
POOL = "pool/simulator/rollout/"
"""prefix of the learner's pool counters in its status metrics"""


def _system(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _host_a(tmp: Path, endpoint: str) -> Path:
    return _system(tmp / "host-a.toml", f"""
[system]
name = "host-a"
duration_s = 0.0
ready_timeout_s = 120.0

[router]
listen = ["{endpoint}"]

[services.logger]
replicas = 1
[services.logger.config]
output_dir = "{tmp / 'rec'}"
rrd = false

[services.learner]
replicas = 1
[services.learner.config]
checkpoint_dir = "{tmp / 'ckpt'}"
""")


def _workers(tmp: Path, host: str) -> Path:
    names = ", ".join(f'"{w}"' for w in WORKERS[host])
    return _system(tmp / f"host-{host}.toml", f"""
[system]
name = "host-{host}"
ready_timeout_s = 120.0

[services.simulator]
instances = [{names}]
""")


class Hosts:
    """The processes of the test on the emulated hosts; :meth:`stop` ends them, the learner's hosts last."""

    def __init__(self, net: Network, tmp: Path):
        self.net, self.tmp = net, tmp
        self.env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))  # the tests package is not installed
        self.procs: list[tuple[subprocess.Popen, Path]] = []

    def start(self, host: str, name: str, *argv: str) -> subprocess.Popen:
        """``python -m ARGV`` on ``host``, its output in ``<tmp>/<name>.log``."""
        log = self.tmp / f"{name}.log"
        with open(log, "w") as out:
            p = self.net.popen(host, [sys.executable, "-m", *argv], cwd=self.tmp, env=self.env, stdout=out,
                               stderr=subprocess.STDOUT)
        self.procs.append((p, log))
        return p

    def launch(self, host: str, system: Path, *argv: str) -> subprocess.Popen:
        return self.start(host, f"launch-{host}", "deploy.cli", "launch", str(system), "--table", "False", "--grace-s", "10",
                          "--log-level", "warning", *argv)

    def logs(self) -> str:
        return "\n".join(f"--- {log.name}\n{log.read_text()[-3000:]}" for _, log in self.procs)

    def stop(self) -> None:
        for p, _ in reversed(self.procs):  # workers and the train command before host A
            stop_or_kill(p)


@pytest.fixture
def hosts(tmp_path):
    """Hosts a, b and c, and the test's processes on them (stopped before the namespaces go)."""
    with emulated_hosts(["a", "b", "c"]) as net:
        h = Hosts(net, tmp_path)
        try:
            yield h
        finally:
            h.stop()


def _pool(bus: ZenohBus) -> dict[str, float]:
    """The learner's pool counters, now (its status, asked with a ping), without their prefix."""
    st = retrying(lambda: call(bus, keys.queryable("learner", "learner-0", keys.Topic.PING), learner_pb2.LearnerStatusRequest(),
                               core_pb2.Status, timeout_s=10)[0], timeout=60)
    return {k[len(POOL):]: v for k, v in st.metrics.items() if k.startswith(POOL)}


def _done(m: dict[str, float], host: str) -> float:
    return sum(m.get(f"worker/{w}/done", 0.0) for w in WORKERS[host])


def _policy(path: Path) -> learner_pb2.LearnedPolicy:
    msg = learner_pb2.LearnedPolicy()
    msg.ParseFromString(path.read_bytes())
    return msg


def test_hosts_reach_each_other_until_a_cable_is_pulled_and_leave_nothing_behind():
    """The fixture itself: TCP from B to A over the switch, none while B's cable is out, again once it is back; a
    namespace of a dead run is removed on the way in, and every namespace of this one on the way out."""
    stale = f"valet-{_dead_pid()}-a"
    subprocess.run(["ip", "netns", "add", stale], capture_output=True, timeout=10)
    with emulated_hosts(["a", "b"]) as net:
        assert stale not in _namespaces()
        assert {h.netns for h in net.hosts.values()} | {net.hub} <= set(_namespaces())
        port = 7447
        server = net.popen("a", [sys.executable, "-c", _ECHO, net["a"].address, str(port)], stdout=subprocess.PIPE, text=True)
        try:
            assert server.stdout.readline().strip() == "listening"
            assert _reaches(net, "b", net["a"].address, port)
            net.link("b", up=False)
            assert not _reaches(net, "b", net["a"].address, port)
            net.link("b", up=True)
            wait_until(lambda: _reaches(net, "b", net["a"].address, port), 30, "B to reach A again")
        finally:
            server.kill()
            server.wait()
        names = {h.netns for h in net.hosts.values()} | {net.hub}
    assert not names & set(_namespaces())


_ECHO = """
import socket, sys
s = socket.create_server((sys.argv[1], int(sys.argv[2])))
print("listening", flush=True)
while True:
    s.accept()[0].close()
"""
"""a TCP server on host A that accepts and closes every connection"""


def _reaches(net: Network, host: str, address: str, port: int) -> bool:
    """Whether ``host`` opens a TCP connection to ``address:port`` within a second."""
    code = f"import socket; socket.create_connection(({address!r}, {port}), timeout=1.0).close()"
    return subprocess.run(net.argv(host, [sys.executable, "-c", code]), capture_output=True, timeout=30).returncode == 0


def _namespaces() -> list[str]:
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def _dead_pid() -> int:
    """A pid that no process has (the highest free one below the kernel's limit)."""
    pid = int(Path("/proc/sys/kernel/pid_max").read_text()) - 1
    while Path(f"/proc/{pid}").exists():
        pid -= 1
    return pid


@pytest.mark.slow
def test_a_host_cut_off_mid_run_loses_no_rollout_and_rejoins(hosts, tmp_path):
    """About 2 minutes on 2 busy cores (process start-up, the learner's demonstrations, a run on C alone)."""
    net = hosts.net
    router = f"tcp/{net['a'].address}:{DEFAULT_ROUTER_PORT}"
    relay = tmp_path / "relay.sock"
    host_a = hosts.launch("a", _host_a(tmp_path, router))
    launchers = {h: hosts.launch(h, _workers(tmp_path, h), "--connect", router) for h in WORKERS}
    hosts.start("a", "relay", "tests.integration.zenoh_relay", "--mode", "router", "--listen", f"unixsock-stream/{relay}",
                "--connect", router)
    wait_until(relay.exists, 60, "the relay's unix socket")

    with contextlib.closing(open_session(TransportConfig(mode="client", connect=(f"unixsock-stream/{relay}",)))) as session, \
            ThreadPoolExecutor(1) as runner:
        bus = ZenohBus(session, owns_session=False)

        def train(run: str) -> Future:
            """The learner's train query for ``run``, answered when the run ends."""
            req = learner_pb2.PolicyTrainRequest(space="pca", latent_dim=2, population=POPULATION, budget=BUDGET, workers=3,
                                                 run=run, wait=True)
            return runner.submit(call, bus, keys.queryable("learner", "learner-0", keys.Topic.TRAIN), req,
                                 learner_pb2.PolicyTrainReply, timeout_s=300)

        for service, inst, proc in [("learner", "learner-0", host_a), ("logger", "logger-0", host_a),
                                    *(("simulator", w, launchers[h]) for h, ws in WORKERS.items() for w in ws)]:
            wait_alive(session, service, inst, timeout=120, proc=proc)
        progress: list[learner_pb2.LearningProgress] = []
        bus.subscribe(keys.stream("learner", "learner-0", keys.Topic.PROGRESS),
                      lambda s: progress.append(messages.decode(s.payload, s.encoding, learner_pb2.LearningProgress)))

        # The run with the cut: B's cable is pulled once its demonstrations are in and a B worker holds a rollout.
        cut = train("cut")

        def under_way() -> dict[str, float] | None:
            m = _pool(bus)
            b_busy = sum(m.get(f"worker/{w}/inflight", 0.0) for w in WORKERS["b"])
            ok = m.get("completed", 0) >= DEMOS + 2 and b_busy > 0 and _done(m, "b") > 0 and _done(m, "c") > 0
            return m if ok else None

        at_cut = wait_until(lambda: under_way() or cut.done(), 180, "rollouts on B and C, one in flight on B")
        assert not cut.done(), cut.exception() or hosts.logs()
        net.link("b", up=False)
        gone = {keys.alive("simulator", w) for w in WORKERS["b"]}
        wait_until(lambda: not gone & alive_keys(session), 30, "B's workers to be seen gone")
        assert cut.result(timeout=300)[0].iterations == BUDGET // POPULATION
        after_cut = _pool(bus)
        status = call(bus, keys.queryable("learner", "learner-0", keys.Topic.STATUS), learner_pb2.LearnerStatusRequest(),
                      learner_pb2.LearnerStatus, timeout_s=10)[0]

        # The cable back: B's workers rejoin, and the fault-free run has work for them.
        net.link("b", up=True)
        wait_until(lambda: gone <= alive_keys(session), 60, "B's workers to rejoin")
        wait_until(lambda: _pool(bus).get("workers") == 3, 30, "the learner's pool to see B's workers again")
        train("reference").result(timeout=300)
        after_reference = _pool(bus)
        assert logger_state(session).messages > 0

    # Both hosts worked before the cut; B's held rollouts went to C; every rollout was answered once.
    assert _done(at_cut, "b") > 0 and _done(at_cut, "c") > 0
    assert sum(after_cut.get(f"worker/{w}/resent", 0.0) for w in WORKERS["b"]) >= 1
    assert after_cut["completed"] == after_cut["submitted"] == DEMOS + BUDGET
    assert after_cut["failed"] == 0 and after_cut["pending"] == after_cut["inflight"] == 0
    assert status.state == "done" and status.rollouts == BUDGET
    by_run = {r: [p for p in progress if p.run == r] for r in ("cut", "reference")}
    assert [p.rollouts for p in by_run["cut"]] == [POPULATION, BUDGET] and sum(p.resent for p in by_run["cut"]) >= 1
    # The fault-free run: nothing re-sent, B's rejoined workers among those that did it.
    assert [p.rollouts for p in by_run["reference"]] == [POPULATION, BUDGET]
    assert sum(p.resent for p in by_run["reference"]) == 0
    assert _done(after_reference, "b") > _done(after_cut, "b")
    assert after_reference["completed"] == after_reference["submitted"] == 2 * (DEMOS + BUDGET)
    # The same policy, bit for bit, whoever ran its rollouts.
    cut_policy, reference = _policy(tmp_path / "ckpt" / "cut.policy.pb"), _policy(tmp_path / "ckpt" / "reference.policy.pb")
    assert cut_policy.best_reward == reference.best_reward
    assert list(cut_policy.parameters) == list(reference.parameters)
    assert list(cut_policy.trajectory.positions) == list(reference.trajectory.positions)
