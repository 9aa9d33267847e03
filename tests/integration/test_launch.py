"""valet launch: replay; a second host joins with --connect; a bad system file (kill -9 and restarts: test_faults.py)."""

import signal
import subprocess
import time
import sys

import pytest
from mcap.reader import make_reader

from common import keys, messages
from common.messages import core_pb2
from common.transport import TransportConfig, open_session
from tests.integration.conftest import (
    free_port, launched, logger_state, logger_table, spawn_service, stop_process, wait_alive, wait_until, write_system,
)


def _status_pid(session, service, instance):
    got = {}
    sub = session.declare_subscriber(keys.status(service, instance), lambda s: got.setdefault("s", s.payload.to_bytes()))
    try:
        wait_until(lambda: "s" in got, 10, f"status of {service}/{instance}")
    finally:
        sub.undeclare()
    return messages.decode(got["s"], messages.encoding_of(core_pb2.Status), core_pb2.Status).pid


def test_replay_republishes_a_recording(router, tmp_path):
    session, endpoint = router
    src = spawn_service("synth", "--connect", endpoint, "--rate-hz", "20", "--max-frames", "15", cwd=tmp_path)
    rec_a = spawn_service("logger", "--connect", endpoint, "--output-dir", str(tmp_path / "a"), "--no-rrd", "--instance", "logger-a", cwd=tmp_path)
    try:
        wait_alive(session, "logger", "logger-a", proc=rec_a)
        wait_alive(session, "synth", "synth-0", proc=src)
        wait_until(lambda: logger_state(session, "logger-a").messages > 15 * 5 + 30, 60, "15 frames recorded")
    finally:
        stop_process(src)
        assert stop_process(rec_a) == 0
    recorded = sorted((tmp_path / "a").glob("*.mcap"))[0]
    with open(recorded, "rb") as f:
        original = [(c.topic, s.name, m.data) for s, c, m in make_reader(f).iter_messages(log_time_order=True)
                    if c.topic.startswith(keys.stream("synth", "synth-0", "x")[:-1]) and not c.topic.endswith("/status")]
    rec_b = spawn_service("logger", "--connect", endpoint, "--output-dir", str(tmp_path / "b"), "--no-rrd", "--instance", "logger-b",
                          "--subscribe", "synth/**", cwd=tmp_path)
    try:
        wait_alive(session, "logger", "logger-b", proc=rec_b)
        r = subprocess.run([sys.executable, "-m", "deploy.cli", "replay", str(recorded), "--rate", "0", "--connect", endpoint],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        deadline = time.monotonic() + 30
        while logger_state(session, "logger-b").messages < len(original) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        assert stop_process(rec_b) == 0
    with open(sorted((tmp_path / "b").glob("*.mcap"))[0], "rb") as f:
        again = [(c.topic, s.name, m.data) for s, c, m in make_reader(f).iter_messages(log_time_order=True) if not c.topic.endswith("/status")]
    assert len(original) >= 15 * 5
    missing = [i for i, m in enumerate(original) if m not in again]
    assert sorted(again) == sorted(original), f"{len(again)} of {len(original)} replayed; missing indices {missing[:5]}...{missing[-5:]}"


def test_second_host_joins_with_connect(tmp_path):
    """`valet launch --connect` joins another launcher's router and adds only its own services."""
    port = free_port()
    main_sys = write_system(tmp_path / "main.toml", port, logger_table(tmp_path / "rec", rrd=False))
    worker_sys = tmp_path / "workers.toml"
    worker_sys.write_text('[system]\nname = "workers"\n\n[services.synth]\ninstances = ["synth-remote"]\n[services.synth.config]\nrate_hz = 5.0\n')
    with launched(main_sys, tmp_path) as main:
        with open_session(TransportConfig(connect=(f"tcp/127.0.0.1:{port}",))) as s:
            wait_alive(s, "logger", "logger-0", timeout=90, proc=main)
            second = subprocess.Popen([sys.executable, "-m", "deploy.cli", "launch", str(worker_sys), "--connect", f"tcp/127.0.0.1:{port}",
                                       "--table", "False"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            try:
                wait_alive(s, "synth", "synth-remote", timeout=90, proc=second)
                wait_until(lambda: logger_state(s).messages > 20, 30, "the first host's logger to record the second host's data")
            finally:
                second.send_signal(signal.SIGINT)
                assert second.wait(timeout=60) == 0
            state = logger_state(s)
    with open(state.files[0], "rb") as f:
        topics = {c.topic for _, c, _ in make_reader(f).iter_messages()}
    assert keys.stream("synth", "synth-remote", keys.Topic.CAMERA_DEPTH) in topics
    assert not any(t.startswith(keys.stream("synth", "synth-0", "x")[:-1]) for t in topics)


@pytest.mark.parametrize(
    "body,fragment",
    [
        ('[system]\nduration_s = "soon"\n[services.synth]\n', "system.duration_s: expected a number, got 'soon'"),  # wrong type
        ("[services.synth]\nreplica = 2\n", "services.synth.replica: unknown field"),  # unknown key
        ("[system]\nname = \"empty\"\n", "names no service"),  # the services missing
        ("[services.nosuch]\n", "services.nosuch: unknown service"),
        # a service's own config: the child names the field, the launcher adds nothing and exits as the child did
        ('[services.synth.config]\nrate_hz = "fast"\n', "services.synth.config.rate_hz: expected a number, got 'fast'"),
        ("[services.synth.config]\nrate = 5.0\n", "services.synth.config.rate: unknown field"),
    ],
)
def test_a_bad_system_file_is_one_clear_line_and_exit_2(tmp_path, body, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(f'[router]\nlisten = ["tcp/127.0.0.1:{free_port()}"]\n{body}')
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "launch", str(path), "--table", "False"], capture_output=True,
                       text=True, timeout=120)
    lines = [line for line in (r.stdout + r.stderr).splitlines() if line.strip()]
    assert r.returncode == 2 and len(lines) == 1 and fragment in lines[0], r.stdout + r.stderr
