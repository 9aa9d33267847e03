"""``valet rollout`` against live workers: the table, one JSON line per rollout, digests that repeat, exit codes 0/1/2."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.integration.conftest import spawn_service, stop_process, wait_alive


def _rollout(endpoint, *args, cwd, timeout=300):
    return subprocess.run([sys.executable, "-m", "deploy.cli", "rollout", "--connect", endpoint, *args],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def two_workers(router, tmp_path):
    session, endpoint = router
    procs = [spawn_service("simulator", "--connect", endpoint, "--instance", f"sim-{i}", "--log-level", "warning", cwd=tmp_path)
             for i in range(2)]
    try:
        for i, p in enumerate(procs):
            wait_alive(session, "simulator", f"sim-{i}", timeout=120, proc=p)
        yield endpoint
    finally:
        for p in procs:
            stop_process(p)


def test_rollout_command_runs_over_the_workers_and_writes_comparable_lines(two_workers, tmp_path):
    endpoint = two_workers
    common = ["--world", "dressing", "--demonstration", "--param", "cloth=0", "--seeds", "0-3"]
    first = _rollout(endpoint, *common, "--out", str(tmp_path / "a.jsonl"), cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert "valet rollout: dressing, 4 rollout(s)" in first.stderr and "4 of 4 ran" in first.stderr
    lines = [json.loads(x) for x in (tmp_path / "a.jsonl").read_text().splitlines()]
    assert [x["seed"] for x in lines] == [0, 1, 2, 3] and [x["episode_id"] for x in lines] == [f"dressing-{i}" for i in range(4)]
    assert all(x["steps"] == 351 and x["worker"] in ("sim-0", "sim-1") and len(x["sha256"]) == 64 for x in lines)
    assert {x["worker"] for x in lines} == {"sim-0", "sim-1"}  # both kept busy
    second = _rollout(endpoint, *common, "--out", str(tmp_path / "b.jsonl"), cwd=tmp_path)
    assert second.returncode == 0, second.stderr
    again = [json.loads(x) for x in (tmp_path / "b.jsonl").read_text().splitlines()]
    assert [x["sha256"] for x in again] == [x["sha256"] for x in lines]  # whichever worker ran it

    # A trajectory from a file; one that the world cannot take; bad arguments: exit 2, one line each.
    np.save(tmp_path / "hold.npy", np.zeros((5, 14)))
    ok = _rollout(endpoint, "--world", "dressing", "--trajectory", str(tmp_path / "hold.npy"), "--param", "cloth=0", cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    np.save(tmp_path / "narrow.npy", np.zeros((5, 3)))
    for args, fragment in [
        (["--world", "dressing", "--trajectory", str(tmp_path / "narrow.npy")], "takes 14 values per action, the file has 3"),
        (["--world", "moon", "--demonstration"], "not 'moon'"),
        (["--world", "dressing", "--demonstration", "--seeds", "5-1"], "--seeds"),
        (["--world", "dressing"], "exactly one of --demonstration and --trajectory"),
        (["--world", "dressing", "--demonstration", "--param", "cloth"], "NAME=VALUE"),
    ]:
        r = _rollout(endpoint, *args, cwd=tmp_path)
        assert r.returncode == 2 and fragment in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
    # A rollout that the worker refuses: it did not run, exit 1, the line says why.
    bad = _rollout(endpoint, "--world", "dressing", "--demonstration", "--param", "shoulder_inclination_deg=10",
                   "--out", str(tmp_path / "c.jsonl"), cwd=tmp_path)
    assert bad.returncode == 1 and "Traceback" not in bad.stderr
    (line,) = [json.loads(x) for x in (tmp_path / "c.jsonl").read_text().splitlines()]
    assert line["error"]["code"] == "validation" and "shoulder_inclination_deg" in line["error"]["message"]


def test_rollout_command_without_workers_exits_1(router, tmp_path):
    _, endpoint = router
    r = _rollout(endpoint, "--world", "dressing", "--demonstration", "--wait-workers-s", "0.5", cwd=tmp_path, timeout=60)
    assert r.returncode == 1 and "no live simulator worker" in r.stderr and "Traceback" not in r.stderr
