"""Heavy work off the Zenoh thread, and stopping in the middle of long work (real processes on loopback).

1. A service whose input handler takes 50 ms a sample, fed at 100 Hz: with a ``latest`` input its ping, its status
   and its other input are not delayed, and it works on frames at most about one handler period old. Run
   ``inline`` (zenoh-python calls each subscription's callback on a thread of its own, through an unbounded
   channel), the ping is not delayed either, but the handler falls further behind with every frame: the test's
   contrast.
2. SIGTERM during a 30 s rollout: the caller gets an error reply (``shutdown``) at once, so does a rollout queued
   behind it, and the worker exits 0 within the launcher's grace.
"""

import os
import signal
import statistics
import subprocess
import sys
import threading
import time

import numpy as np
import zenoh

from common import keys, messages
from common.bus import ZenohBus
from common.messages import core_pb2, sim_pb2
from common.queries import call
from common.service import ServiceError
from tests.integration.conftest import REPO, publisher, spawn_service, stop_process, wait_alive, wait_until


def _ping_ms(session, instance, timeout_s: float = 2.0) -> float:
    """Round trip of a ping, milliseconds (the timeout's length when it got no answer in time)."""
    t0 = time.perf_counter()
    replies = list(session.get(keys.queryable("slow", instance, keys.Topic.PING), timeout=timeout_s))
    ok = any(r.ok is not None for r in replies)
    return (time.perf_counter() - t0) * 1e3 if ok else timeout_s * 1e3


def _run(router, tmp_path, mode: str, seconds: float = 3.0) -> dict:
    session, endpoint = router
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
    inst = f"slow-{mode}"
    proc = subprocess.Popen([sys.executable, "-m", "tests.slow_service", "--connect", endpoint, "--instance", inst,
                             "--input-mode", mode, "--log-level", "warning"], cwd=tmp_path, env=env)
    statuses: list[float] = []
    sub = session.declare_subscriber(keys.status("slow", inst), lambda s: statuses.append(time.monotonic()))
    frames = publisher(session, keys.stream("src", "src-0", "frames"), core_pb2.Scalars, block=False)
    ticks = publisher(session, keys.stream("src", "src-0", "ticks"), core_pb2.Scalars, block=False)
    try:
        wait_alive(session, "slow", inst, timeout=60, proc=proc)
        wait_until(lambda: frames.matching_status.matching and ticks.matching_status.matching, 10, "the service's subscriptions")
        stop = threading.Event()
        sent = {"ticks": 0}

        def feed():  # 100 Hz of each, for `seconds`
            t_next = time.monotonic()
            end = t_next + seconds
            i = 0
            while not stop.is_set() and time.monotonic() < end:
                frames.put(core_pb2.Scalars(stamp_ns=time.time_ns()).SerializeToString())
                ticks.put(core_pb2.Scalars(stamp_ns=time.time_ns()).SerializeToString())
                sent["ticks"] += 1
                i += 1
                t_next += 0.01
                time.sleep(max(0.0, t_next - time.monotonic()))

        feeder = threading.Thread(target=feed)
        t_start = time.monotonic()
        feeder.start()
        time.sleep(0.3)  # let the stream settle in
        pings = []
        while feeder.is_alive():
            pings.append(_ping_ms(session, inst))
            time.sleep(0.05)
        feeder.join()
        t_end = time.monotonic()
        wait_until(lambda: _metrics(session, inst)["ticks"] >= sent["ticks"], 30, "every tick")
        m = _metrics(session, inst)
        in_run = [t for t in statuses if t_start <= t <= t_end]
        gaps = np.diff([t_start, *in_run, t_end])
        return {"ping_p95_ms": float(np.percentile(pings, 95)), "pings": len(pings), "status_gap_s": float(gaps.max()),
                "sent_ticks": sent["ticks"], **m}
    finally:
        sub.undeclare()
        frames.undeclare()
        ticks.undeclare()
        stop_process(proc)


def _metrics(session, inst) -> dict:
    """The service's status metrics, from its ping (inline, it answers once the backlog of frames is through)."""

    def ask():
        ok = [x for x in session.get(keys.queryable("slow", inst, keys.Topic.PING), timeout=5.0) if x.ok is not None]
        return ok and dict(messages.decode(ok[0].ok.payload.to_bytes(), str(ok[0].ok.encoding), core_pb2.Status).metrics)

    return wait_until(ask, 60, f"a ping answer from {inst}")


def test_a_50ms_handler_on_a_100hz_stream_does_not_delay_ping_status_or_other_inputs(router, tmp_path):
    latest = _run(router, tmp_path, "latest")
    assert latest["ping_p95_ms"] < 25.0, latest  # a handler period is 50 ms: pings do not wait for it
    assert latest["status_gap_s"] < 0.75, latest  # 4 Hz status kept its pace
    assert latest["ticks"] == latest["sent_ticks"], latest  # the other input lost nothing
    assert latest["tick_delay_p95_ms"] < 25.0, latest
    assert latest["frames_handled"] >= 20 and latest["input/frames/skipped"] >= 100, latest
    assert latest["frame_age_max_ms"] < 150.0, latest  # it works on the newest frame: at most a handler period old
    inline = _run(router, tmp_path, "inline")
    # The contrast: inline, every frame waits its turn and the backlog grows (50 ms of work per 10 ms of stream).
    assert inline["frame_age_max_ms"] > 1000.0 and inline["frame_age_max_ms"] > 10 * latest["frame_age_max_ms"], (inline, latest)


def _ping_status(session, instance) -> core_pb2.Status:
    replies = [r for r in session.get(keys.queryable("simulator", instance, keys.Topic.PING), timeout=5.0) if r.ok is not None]
    return messages.decode(replies[0].ok.payload.to_bytes(), str(replies[0].ok.encoding), core_pb2.Status) if replies else None


def test_sigterm_during_a_30s_rollout_answers_the_caller_and_exits_within_the_grace(router, tmp_path):
    session, endpoint = router
    proc = spawn_service("simulator", "--connect", endpoint, "--instance", "sim-0", cwd=tmp_path)
    try:
        wait_alive(session, "simulator", "sim-0", timeout=120, proc=proc)
        bus = ZenohBus(session, owns_session=False)
        reset = call(bus, keys.queryable("simulator", "sim-0", keys.Topic.RESET), sim_pb2.ResetRequest(world="dressing"),
                     sim_pb2.StepResult, timeout_s=60)[0]
        start = np.asarray(reset.observations["ctrl"].values)
        # 1,500 control steps of the 512-vertex shirt: about 30 s of work here and more on a slower machine.
        long = sim_pb2.RolloutRequest(world="dressing", params={"episode_s": 60.0},
                                      trajectory=sim_pb2.Trajectory(dof=14, positions=np.tile(start, (1500, 1)).ravel().tolist()))
        outcome = {}

        def ask(name):
            t0 = time.monotonic()
            try:
                call(bus, keys.queryable("simulator", "sim-0", keys.Topic.ROLLOUT), long, sim_pb2.RolloutResult, timeout_s=120)
                outcome[name] = ("ok", time.monotonic())
            except ServiceError as exc:
                outcome[name] = (exc.code, time.monotonic(), str(exc), time.monotonic() - t0)

        first = threading.Thread(target=ask, args=("running",))
        first.start()
        wait_until(lambda: (_ping_status(session, "sim-0") or core_pb2.Status()).metrics.get("busy") == 1.0, 60, "the rollout running")
        second = threading.Thread(target=ask, args=("queued",))
        second.start()
        time.sleep(0.3)  # the second query reaches the worker and waits behind the first
        t_term = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        first.join(30)
        second.join(30)
        rc = proc.wait(timeout=20)  # the launcher's grace
        t_exit = time.monotonic()
        assert rc == 0
        assert outcome["running"][0] == "shutdown" and outcome["queued"][0] == "shutdown", outcome
        assert outcome["running"][1] - t_term < 2.0, outcome  # within a control step or so, not after 30 s
        assert t_exit - t_term < 10.0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
