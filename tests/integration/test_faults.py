"""Faults during the main job: its system (router, logger, two simulator workers, learner, perception, estimator)
under ``valet launch`` while the learner's run on start goes on. In turn: kill -9 of a worker, SIGSTOP of the other
(its token goes within about the lease, its rollout is sent elsewhere, the launcher kills it as hung), kill -9 of
the learner (it resumes its run from the checkpoint), of the router (every service reconnects, none is restarted,
the run goes on), then of the logger (its file recovers to within 100 ms of the kill), perception and the
estimator. The run ends with every rollout of its budget counted once, and Ctrl-C leaves no process behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import psutil
import zenoh
from mcap.reader import make_reader

from common import keys, messages
from common.messages import core_pb2, learner_pb2
from common.transport import TransportConfig, loopback, open_session
from services.logger.recover import recover
from tests.integration.conftest import free_port, launched, logger_table, publisher, wait_until, write_system

HUNG_S = 4.0
"""the launcher's --hung-s here: how long a running child may be without its token"""
POPULATION, BUDGET = 16, 160
"""the learner's run: 10 CEM iterations in the PCA space (its fit takes milliseconds; the time goes to rollouts)"""
SERVICES = {"logger-0": "logger", "sim-0": "simulator", "sim-1": "simulator", "learner-0": "learner",
            "perception-0": "perception", "estimator-0": "estimator"}


def _system(tmp_path, port):
    services = logger_table(tmp_path / "rec", rrd=False, flush_ms=50) + f"""
[services.simulator]
instance_prefix = "sim"
replicas = 2
[services.learner]
replicas = 1
[services.learner.config]
run_on_start = true
space = "pca"
latent_dim = 2
budget = {BUDGET}
population = {POPULATION}
elites = 4
workers = 2
checkpoint_dir = "{tmp_path / 'ckpt'}"
[services.perception]
replicas = 1
[services.estimator]
replicas = 1
[services.estimator.config]
model = "esf-topology"
"""
    return write_system(tmp_path / "main.toml", port, services)


def _pids(launcher: subprocess.Popen) -> dict[str, int]:
    """Instance name -> pid of each of the launcher's children (the router is ``router-0``)."""
    out = {}
    for p in psutil.Process(launcher.pid).children():
        try:
            argv = p.cmdline()
        except psutil.Error:  # killed: gone, or not yet reaped by the launcher
            continue
        if "--instance" in argv:
            out[argv[argv.index("--instance") + 1]] = p.pid
    return out


class Watch:
    """What a peer session of the test sees: liveliness events and the learner's progress and policy."""

    def __init__(self, session: zenoh.Session):
        self.lock = threading.Lock()
        self.alive: set[str] = set()
        self.dropped: dict[str, float] = {}
        self.progress: list[learner_pb2.LearningProgress] = []
        self.policies: list[learner_pb2.LearnedPolicy] = []
        self._handles = [
            session.liveliness().declare_subscriber(keys.any_alive(), self._on_token, history=True),
            session.declare_subscriber(keys.stream("learner", "learner-0", keys.Topic.PROGRESS), self._on(
                self.progress, learner_pb2.LearningProgress)),
            session.declare_subscriber(keys.stream("learner", "learner-0", keys.Topic.POLICY), self._on(
                self.policies, learner_pb2.LearnedPolicy)),
        ]

    def _on_token(self, sample: zenoh.Sample) -> None:
        inst = str(sample.key_expr).rsplit("/", 1)[1]
        with self.lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(inst)
            else:
                self.alive.discard(inst)
                self.dropped[inst] = time.monotonic()

    def _on(self, into: list, cls):
        def cb(sample: zenoh.Sample) -> None:
            msg = messages.decode(sample.payload.to_bytes(), str(sample.encoding), cls)
            with self.lock:
                into.append(msg)
        return cb

    def is_alive(self, inst: str) -> bool:
        with self.lock:
            return inst in self.alive

    def iteration(self) -> int:
        with self.lock:
            return self.progress[-1].iteration if self.progress else 0

    def close(self) -> None:
        for h in self._handles:
            h.undeclare()


def _kill_and_wait_back(launcher, watch: Watch, inst: str, timeout: float = 120.0) -> int:
    """kill -9 ``inst``; returns the pid of the process the launcher started in its place, once its token is back."""
    old = _pids(launcher)[inst]
    os.kill(old, signal.SIGKILL)
    return _wait_back(launcher, watch, inst, old, timeout)


def _wait_back(launcher, watch: Watch, inst: str, old: int, timeout: float = 120.0) -> int:
    new = wait_until(lambda: (p := _pids(launcher).get(inst)) not in (None, old) and p, timeout, f"{inst} restarted")
    wait_until(lambda: watch.is_alive(inst), timeout, f"{inst}'s token back")
    return new


def _pump(session, key: str, stop: threading.Event, sent: list) -> None:
    """500 Hz of small messages, each stamped with its wall send time (at most 30 s)."""
    pub = publisher(session, key, core_pb2.Blob, block=False)
    seq, t_end = 0, time.monotonic() + 30
    while not stop.is_set() and time.monotonic() < t_end:
        now = time.time_ns()
        pub.put(core_pb2.Blob(stamp_ns=now, seq=seq, data=b"x" * 32).SerializeToString())
        sent.append((seq, now))
        seq += 1
        time.sleep(0.002)
    pub.undeclare()


def _blobs(path, key) -> set[int]:
    with open(path, "rb") as f:
        return {messages.decode(m.data, "application/protobuf;valet.Blob").seq for _, c, m in make_reader(f).iter_messages()
                if c.topic == key}


def test_the_main_job_survives_a_kill_of_every_service_a_hung_worker_and_a_router_restart(tmp_path):
    port = free_port()
    system = _system(tmp_path, port)
    iterations = BUDGET // POPULATION
    log = tmp_path / "launch.log"
    with launched(system, tmp_path, "--hung-s", str(HUNG_S), output=log) as launcher, \
            open_session(TransportConfig(connect=(loopback(port),))) as session:
        watch = Watch(session)
        try:
            wait_until(lambda: all(watch.is_alive(i) for i in SERVICES) or launcher.poll() is not None, 120,
                       "every service live")
            assert launcher.poll() is None, launcher.stdout.read()
            wait_until(lambda: watch.iteration() >= 1, 120, "the run's first iteration")

            # A worker killed in the middle of an iteration: the launcher restarts it.
            _kill_and_wait_back(launcher, watch, "sim-0")
            assert watch.iteration() < iterations - 3, "the run ended before the faults"

            # The other one stopped (SIGSTOP) while it runs a rollout: its token goes at its lease; the learner's
            # pool sends its rollout elsewhere; the launcher kills it as hung and starts another.
            at = watch.iteration()
            wait_until(lambda: watch.iteration() > at, 60, "an iteration to begin")
            time.sleep(0.3)  # into the iteration: both workers hold a rollout
            hung = _pids(launcher)["sim-1"]
            t_stop = time.monotonic()
            os.kill(hung, signal.SIGSTOP)
            wait_until(lambda: not watch.is_alive("sim-1"), 10, "sim-1's token to go")
            detected_s = watch.dropped["sim-1"] - t_stop
            assert detected_s < 3.0, f"a stopped worker was found out after {detected_s:.1f} s (lease 1 s)"
            stopped_in = watch.iteration() + 1

            # The learner killed meanwhile: restarted with --restarts 1, it takes the run up from its checkpoint.
            before = watch.iteration()
            assert before < iterations - 2, "the run ended before the learner was killed"
            _kill_and_wait_back(launcher, watch, "learner-0")
            _wait_back(launcher, watch, "sim-1", hung)
            assert "--restarts" in psutil.Process(_pids(launcher)["learner-0"]).cmdline()
            wait_until(lambda: watch.iteration() > before + 1, 120, "the resumed run to iterate")

            # The router: the launcher restarts it; every service reconnects by itself (a client sees only what
            # reaches the router), and none is restarted for it.
            services = {i: p for i, p in _pids(launcher).items() if i != "router-0"}
            router = _pids(launcher)["router-0"]
            t_router = time.monotonic()
            os.kill(router, signal.SIGKILL)
            wait_until(lambda: _pids(launcher).get("router-0") not in (None, router), 30, "the router restarted")

            def all_back():
                try:
                    with open_session(TransportConfig(mode="client", connect=(loopback(port),))) as client:
                        got = {str(r.ok.key_expr).rsplit("/", 1)[1]
                               for r in client.liveliness().get(keys.any_alive(), timeout=1.0) if r.ok is not None}
                except zenoh.ZError:  # not listening yet
                    return False
                return set(SERVICES) | {"router-0"} <= got
            wait_until(all_back, 30, "every service back at the new router", period=0.2)
            reconnect_s = time.monotonic() - t_router
            assert {i: p for i, p in _pids(launcher).items() if i != "router-0"} == services
            assert watch.iteration() < iterations, "the run ended before the router was restarted"

            # The logger killed under a 500 Hz stream (its file recovers everything older than 100 ms before the
            # kill), and perception and the estimator with it.
            probe = keys.stream("client", "client-0", "blob")
            stop, sent = threading.Event(), []
            pump = threading.Thread(target=_pump, args=(session, probe, stop, sent))
            pump.start()
            wait_until(lambda: len(sent) > 500, 30, "1 s of the probe stream")
            old = {i: _pids(launcher)[i] for i in ("logger-0", "perception-0", "estimator-0")}
            t_kill = time.time_ns()
            for pid in old.values():
                os.kill(pid, signal.SIGKILL)
            for inst, pid in old.items():
                _wait_back(launcher, watch, inst, pid)
            stop.set()
            pump.join()

            # The run ends: every iteration once, every rollout of the budget counted once.
            wait_until(lambda: watch.policies, 240, "the learned policy")
            with watch.lock:
                progress = list(watch.progress)
            assert sorted({p.iteration for p in progress}) == list(range(1, iterations + 1))
            assert progress[-1].rollouts == BUDGET and watch.policies[0].rollouts == BUDGET
            assert sum(p.resent for p in progress if p.iteration >= stopped_in) >= 1  # the stopped worker's rollout
            everyone = {p.pid for p in psutil.Process(launcher.pid).children(recursive=True)}
        except BaseException:
            print(f"iteration {watch.iteration()}; the launcher's last lines:\n" + "\n".join(log.read_text().splitlines()[-60:]))
            raise
        finally:
            watch.close()
    launcher.send_signal(signal.SIGINT)
    assert launcher.wait(timeout=90) == 0
    out = log.read_text()
    for inst in ("sim-0", "learner-0", "logger-0", "perception-0", "estimator-0", "router-0"):
        assert f"/{inst} exited with -9; restart 1" in out, inst
    assert "simulator/sim-1 has been without its liveliness token" in out and "killing it as hung" in out
    still = [pid for pid in everyone if psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE]
    assert still == []

    files = sorted((tmp_path / "rec").glob("*.mcap"))
    assert len(files) == 2  # the killed logger's, and its successor's (finished at Ctrl-C)
    fixed = tmp_path / "fixed.mcap"
    stats = recover(files[0], fixed)
    assert stats.truncated
    got = _blobs(fixed, probe)
    must = [seq for seq, t in sent if t < t_kill - 100_000_000]
    assert len(must) > 400 and [s for s in must if s not in got] == [], "messages older than 100 ms before the kill lost"
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "mcap", "recover", str(files[0]), str(tmp_path / "cli.mcap")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and f"recovered {stats.messages} messages" in r.stdout
    with open(files[1], "rb") as f:
        topics = {c.topic for _, c, _ in make_reader(f).iter_messages()}
    assert keys.stream("learner", "learner-0", keys.Topic.POLICY) in topics
    print(f"stopped worker found out in {detected_s:.2f} s; every service back at a restarted router in {reconnect_s:.1f} s")
