"""Operations: SIGTERM stops a logger and a launched system cleanly; replay keeps time; rotation on command; the live table.

Real Zenoh sessions in real processes on loopback (the router fixture, or the launcher's router),
real MCAP files read back with the mcap reader. Every wait is bounded and waits on a token, a reply
or a sample; the one sleep paces a steady publisher.
"""

import io
import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rich.console import Console

from common import keys, messages
from common.bus import ZenohBus
from common.config import load_system
from common.messages import core_pb2
from common.service import call
from common.transport import TransportConfig, flush, loopback, open_session
from deploy.launch import Launcher
from services.logger.recorder import McapRecorder
from tests.integration.conftest import (
    free_port, launched, logger_state, logger_table, publisher, spawn_service, wait_alive, wait_until, write_system,
)

CLI = "deploy.cli"  # the module tests/integration/conftest.py's `launched` runs
BLOB_KEY = keys.stream("client", "client-0", "blob")
SYNTH_TABLE = """
[services.synth]
replicas = 1
[services.synth.config]
rate_hz = 2.0
scalar_rate_hz = 10.0
"""


def _finished(path: Path) -> list[tuple[str, bytes]]:
    """(topic, payload) of every message of a finished MCAP, in file order; fails if the file has no summary."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        try:
            summary = reader.get_summary()
        except McapError as exc:  # a cut file: where the footer should be, the reader finds junk
            raise AssertionError(f"{path} is not finished: {type(exc).__name__}: {exc}") from None
        assert summary is not None and summary.statistics is not None, f"{path} is not finished (no summary)"
        out = [(c.topic, m.data) for _, c, m in reader.iter_messages(log_time_order=False)]
    assert summary.statistics.message_count == len(out), f"{path}: summary counts {summary.statistics.message_count}, holds {len(out)}"
    return out


def _blob_seqs(path: Path, key: str = BLOB_KEY) -> list[int]:
    enc = messages.encoding_of(core_pb2.Blob)
    return [messages.decode(data, enc, core_pb2.Blob).seq for topic, data in _finished(path) if topic == key]


def _control(session, command: str, instance: str = "logger-0") -> core_pb2.LoggerState:
    replies = call(ZenohBus(session, owns_session=False), keys.queryable("logger", instance, keys.Topic.CONTROL),
                   core_pb2.LoggerControl(command=command), core_pb2.LoggerState, timeout_s=10.0)
    assert len(replies) == 1, f"{len(replies)} replies to {command!r}"
    return replies[0]


def _still_running(procs: dict[int, float]) -> list[int]:
    """Pids of ``{pid: create_time}`` that still run as the same process (not a zombie, not a reused pid)."""
    left = []
    for pid, created in procs.items():
        try:
            p = psutil.Process(pid)
            if p.create_time() == created and p.status() != psutil.STATUS_ZOMBIE:
                left.append(pid)
        except psutil.NoSuchProcess:
            pass
    return left


# ----------------------------------------------------------------- 1. SIGTERM
@pytest.mark.parametrize("queue_mb", [
    pytest.param(None, id="default-queue"),
    # a 2 MiB write queue: intake is back-pressured (blocked on the writer) when the signal comes; samples
    # delivered after undeclare once hung this case forever (common/bus.py: undeclare waits for the drop)
    pytest.param(2, id="back-pressured"),
])
def test_sigterm_logger_exits_0_with_a_finished_file_holding_every_message(router, tmp_path, queue_mb):
    session, endpoint = router
    rec = tmp_path / "rec"
    n = 100 if queue_mb is None else 40
    extra = () if queue_mb is None else ("--queue-mb", str(queue_mb))
    proc = spawn_service("logger", "--connect", endpoint, "--output-dir", str(rec), "--no-rrd", *extra, cwd=tmp_path)
    try:
        wait_alive(session, "logger", "logger-0", proc=proc)
        pub = publisher(session, BLOB_KEY, core_pb2.Blob)
        # 1 MiB each, distinct, built first so that the burst is fast: the logger is still taking it
        # in and writing it when the signal comes
        burst = [core_pb2.Blob(stamp_ns=i + 1, seq=i, data=i.to_bytes(4, "little") * 262144).SerializeToString() for i in range(n)]
        for payload in burst:
            pub.put(payload)
        # The barrier every Valet service relies on (common.transport.flush): once the logger answered
        # its ping, every sample put before it has reached the logger; SIGTERM must then lose none.
        assert flush(session, keys.any_ping(), timeout_s=10.0) >= 1
        proc.send_signal(signal.SIGTERM)
        t_signal = time.monotonic()
        try:
            rc = proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            rc = None
        took = time.monotonic() - t_signal
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert rc is not None, f"the logger did not exit within {took:.0f} s of SIGTERM"
    assert rc == 0
    files = sorted(rec.glob("*.mcap"))
    assert len(files) == 1
    seqs = _blob_seqs(files[0])
    missing = sorted(set(range(n)) - set(seqs))
    assert seqs == list(range(n)), (
        f"{len(seqs)} of {n} recorded; missing {len(missing)}: {missing[:3]}...{missing[-3:]} "
        "(sent, and flushed to the logger, before SIGTERM)"
    )


def test_sigterm_to_launcher_stops_every_child_and_exits_0(tmp_path):
    port = free_port()
    system = write_system(tmp_path / "sys.toml", port, logger_table(tmp_path / "rec", rrd=False) + SYNTH_TABLE)
    with launched(system, tmp_path) as proc:
        with open_session(TransportConfig(connect=(loopback(port),))) as s:
            wait_alive(s, "logger", "logger-0", timeout=90, proc=proc)
            wait_alive(s, "synth", "synth-0", timeout=90, proc=proc)
            wait_until(lambda: logger_state(s).messages > 10, 30, "the logger to record the synthetic source")
            children = {p.pid: p.create_time() for p in psutil.Process(proc.pid).children(recursive=True)}
        assert len(children) == 3  # the router, the logger, the source
        proc.send_signal(signal.SIGTERM)  # the launcher alone, not its process group
        t_signal = time.monotonic()
        try:
            rc = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            rc = None
        took = time.monotonic() - t_signal
        left = _still_running(children)
        for pid in left:  # so that reading the shared stdout pipe below cannot hang
            psutil.Process(pid).kill()
    assert left == [], f"children left running after SIGTERM: {left}"
    out = proc.stdout.read()
    assert rc == 0, out
    assert took < 45, f"launcher took {took:.1f} s to stop after SIGTERM"
    # the clean path ran: the launcher asked the logger for its files, and the logger finished them
    recorded = [line.split("recorded: ", 1)[1].rsplit(" (", 1)[0] for line in out.splitlines() if line.startswith("recorded: ")]
    assert len(recorded) == 1 and recorded[0].endswith(".mcap"), out
    topics = {t for t, _ in _finished(Path(recorded[0]))}
    assert keys.stream("synth", "synth-0", keys.Topic.SCALARS) in topics


# ---------------------------------------------------------- 2. replay pacing
GAPS_MS = (20, 60, 100)  # log-time gaps, cycled: 30 gaps of 60 ms on average, a 1.8 s recording
N_PACED = 31


def _paced_recording(directory: Path) -> tuple[Path, str, list[float]]:
    """An MCAP of N_PACED `valet.Scalars` at known log times (the logger's own recorder); its path, key, offsets in s."""
    key = keys.stream("client", "client-0", keys.Topic.SCALARS)
    rec = McapRecorder(directory, rotate_bytes=0)
    t0 = t = 1_700_000_000 * 10**9  # unix ns
    offsets = []
    for i in range(N_PACED):
        if i:
            t += GAPS_MS[(i - 1) % len(GAPS_MS)] * 1_000_000
        offsets.append((t - t0) / 1e9)
        rec.write(key, "valet.Scalars", core_pb2.Scalars(stamp_ns=t, values={"i": float(i)}).SerializeToString(),
                  log_time_ns=t, publish_time_ns=t)
    rec.close()
    return rec.files[0], key, offsets


def _replay_into(session, endpoint: str, path: Path, key: str, rate: float) -> list[tuple[float, int]]:
    """Run ``valet replay --rate`` while subscribed to ``key``; (monotonic arrival s, value i) of each sample."""
    got: list[tuple[float, int]] = []
    enc = messages.encoding_of(core_pb2.Scalars)

    def on_sample(sample):
        got.append((time.monotonic(), int(messages.decode(sample.payload.to_bytes(), enc, core_pb2.Scalars).values["i"])))

    sub = session.declare_subscriber(key, on_sample)
    # a Valet service answers ping: the replay's closing flush then waits until every sample is here
    ping = session.declare_queryable(keys.queryable("client", "client-0", keys.Topic.PING), lambda q: q.reply(q.key_expr, b""))
    try:
        r = subprocess.run([sys.executable, "-m", CLI, "replay", str(path), "--rate", str(rate), "--wait-s", "10",
                            "--connect", endpoint], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert f"replayed {N_PACED} messages" in r.stdout
        wait_until(lambda: len(got) >= N_PACED, 10, f"{N_PACED} replayed samples")
    finally:
        ping.undeclare()
        sub.undeclare()
    assert [i for _, i in got] == list(range(N_PACED))
    return got


def test_replay_paces_by_log_time_over_rate(router, tmp_path):
    session, endpoint = router
    path, key, offsets = _paced_recording(tmp_path / "paced")
    log_span = offsets[-1]
    assert 1.5 <= log_span <= 2.0
    for rate in (1.0, 2.0):
        got = _replay_into(session, endpoint, path, key, rate)
        arrivals = [t - got[0][0] for t, _ in got]
        span = arrivals[-1]
        assert 0.75 * log_span / rate <= span <= 1.25 * log_span / rate, f"rate {rate}: span {span:.3f} s, log span {log_span:.3f} s"
        # least-squares slope of arrival against log time: 1/rate
        mx, my = statistics.fmean(offsets), statistics.fmean(arrivals)
        slope = sum((x - mx) * (y - my) for x, y in zip(offsets, arrivals)) / sum((x - mx) ** 2 for x in offsets)
        assert abs(slope * rate - 1) < 0.15, f"rate {rate}: arrival/log slope {slope:.3f}, expected {1 / rate:.3f}"
        # each kind of gap keeps its length over rate (median of its 10 occurrences)
        gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
        medians = []
        for k, gap_ms in enumerate(GAPS_MS):
            want = gap_ms / 1000 / rate
            med = statistics.median(gaps[k::len(GAPS_MS)])
            medians.append(med)
            assert abs(med - want) <= 0.25 * want + 0.005, f"rate {rate}: {gap_ms} ms gaps arrive {med * 1000:.1f} ms apart, expected {want * 1000:.1f}"
        assert medians == sorted(medians)
    got = _replay_into(session, endpoint, path, key, 0.0)
    span0 = got[-1][0] - got[0][0]
    assert span0 < 0.1 * log_span, f"rate 0 took {span0:.3f} s for a {log_span:.3f} s recording"


# ------------------------------------------------------------------ 3. rotation
def test_rotate_twice_through_control_splits_the_stream_into_three_files(router, tmp_path):
    session, endpoint = router
    rec = tmp_path / "rec"
    proc = spawn_service("logger", "--connect", endpoint, "--output-dir", str(rec), "--no-rrd", cwd=tmp_path)
    pub = publisher(session, BLOB_KEY, core_pb2.Blob)
    stop = threading.Event()
    sent = [0]

    def pump():  # a steady ~500 Hz stream, bounded at 30 s
        t_end = time.monotonic() + 30
        while not stop.is_set() and time.monotonic() < t_end:
            pub.put(core_pb2.Blob(stamp_ns=time.time_ns(), seq=sent[0], data=b"r" * 64).SerializeToString())
            sent[0] += 1
            time.sleep(0.002)

    pumper = threading.Thread(target=pump)
    states = []
    try:
        wait_alive(session, "logger", "logger-0", proc=proc)
        pumper.start()
        for _ in range(2):
            mark = logger_state(session).messages
            wait_until(lambda: logger_state(session).messages >= mark + 200, 30, "200 more messages recorded")
            states.append(_control(session, "rotate"))
        mark = logger_state(session).messages
        wait_until(lambda: logger_state(session).messages >= mark + 200, 30, "200 more messages recorded")
        stop.set()
        pumper.join(timeout=10)
        assert not pumper.is_alive()
        assert flush(session, keys.any_ping(), timeout_s=10.0) >= 1
        final = _control(session, "status")
    finally:
        stop.set()
        if pumper.is_alive():
            pumper.join(timeout=10)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=60)
    assert rc == 0
    assert [len(s.files) for s in states] == [2, 3]
    assert [s.mcap_path for s in states] == [states[0].files[1], states[1].files[2]]
    assert list(final.files) == list(states[1].files)
    files = [Path(f) for f in final.files]
    assert sorted(rec.glob("*.mcap")) == sorted(files)
    per_file = [_blob_seqs(f) for f in files]
    n = sent[0]
    assert all(len(s) >= 100 for s in per_file), [len(s) for s in per_file]
    for a, b in zip(per_file, per_file[1:]):
        assert not set(a) & set(b), "a message recorded in two files"
        assert a[-1] < b[0]
    together = [seq for s in per_file for seq in s]
    assert together == list(range(n)), f"{len(together)} of {n} recorded; first missing {sorted(set(range(n)) - set(together))[:5]}"


# ---------------------------------------------------------- 4. the live table
COLUMNS = ("service", "instance", "host", "pid", "state", "restarts", "msgs/s", "errors")


def _rows(launcher: Launcher) -> dict[tuple[str, str], dict[str, str]]:
    """The launcher's live table, rendered as `valet launch` shows it, parsed back into its body rows."""
    console = Console(record=True, width=200, file=io.StringIO())
    console.print(launcher.table())
    lines = console.export_text().splitlines()
    header = next(line for line in lines if "service" in line and "instance" in line)
    assert [c.strip() for c in header.strip("┃ ").split("┃")] == list(COLUMNS)
    rows = {}
    for line in lines:
        cells = [c.strip() for c in line.split("│")]
        if len(cells) == len(COLUMNS) + 2:
            row = dict(zip(COLUMNS, cells[1:-1]))
            rows[(row["service"], row["instance"])] = row
    return rows


def _numeric(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def test_live_table_shows_running_rows_then_a_restart(tmp_path):
    port = free_port()
    system = load_system(write_system(tmp_path / "sys.toml", port, logger_table(tmp_path / "rec", rrd=False) + SYNTH_TABLE))
    launcher = Launcher(system, grace_s=20)
    try:
        launcher.start_all()
        assert launcher.wait_ready(60) == []
        pids = {(c.service, c.instance): c.proc.pid for c in launcher.children}
        assert set(pids) == {("router", "router-0"), ("logger", "logger-0"), ("synth", "synth-0")}

        def steady(want_pids):
            launcher.supervise_once()
            rows = _rows(launcher)
            ok = set(rows) == set(want_pids) and all(
                r["state"] == "running" and r["pid"] == str(want_pids[k])
                and (k[0] == "router" or _numeric(r["msgs/s"]) and float(r["msgs/s"]) >= 1)  # the router sends no status
                for k, r in rows.items())
            return rows if ok else None

        rows = wait_until(lambda: steady(pids), 30, "every row running with a msgs/s value")
        for k, r in rows.items():
            assert psutil.Process(int(r["pid"])).is_running()
            assert r["host"] == socket.gethostname()
            assert r["restarts"] == "0" and r["errors"] == ("-" if k[0] == "router" else "0")

        old = pids[("synth", "synth-0")]
        os.kill(old, signal.SIGKILL)

        def synth_row(state):
            launcher.supervise_once()
            r = _rows(launcher)[("synth", "synth-0")]
            return r if r["state"] == state else None

        r = wait_until(lambda: synth_row("restarting"), 15, "synth-0 shown restarting")
        assert r["restarts"] == "1" and r["pid"] == "-"
        assert _rows(launcher)[("logger", "logger-0")]["state"] == "running"

        child = next(c for c in launcher.children if c.instance == "synth-0")

        def respawned():
            launcher.supervise_once()
            return child.proc.pid if child.proc is not None else None

        new = wait_until(respawned, 15, "synth-0 respawned")
        assert new != old
        rows = wait_until(lambda: steady({**pids, ("synth", "synth-0"): new}), 60, "synth-0 running again")
        assert rows[("synth", "synth-0")]["restarts"] == "1"
        assert rows[("logger", "logger-0")]["restarts"] == "0"
        assert child.status is not None and child.status.pid == new  # the row's numbers come from the new process
        assert "services.synth" in " ".join(psutil.Process(new).cmdline())
        assert psutil.Process(new).cmdline()[-2:] == ["--restarts", "1"]  # told it was restarted
    finally:
        launcher.stop_all()
        launcher.close()
    assert all(c.proc is None or c.proc.poll() is not None for c in launcher.children)
