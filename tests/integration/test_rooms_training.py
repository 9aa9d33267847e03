"""``valet learner rl`` as a real process: hg-DAgger/DQN in the rooms world, killed (SIGKILL) after a checkpoint and
started again, ends with the curve of an uninterrupted run, and streams that curve into a Rerun recording."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from services.learner import rooms_experiment
from tests import rrd_tools
from tests.integration.conftest import wait_until

WORLD = ("episode_s=10", "randomize_layout=0", "randomize_start=0")  # 200-step episodes on the seed's map
BUDGET, EVERY = 1200, 400


def _cmd(out, rrd):
    return [sys.executable, "-m", "deploy.cli", "learner", "rl", "--method", "hg-dqn", "--seed", "1", "--budget",
            str(BUDGET), "--checkpoint-every", str(EVERY), "--out", str(out), "--rrd", str(rrd), "--world-params", *WORLD]


@pytest.mark.slow  # 26 s in the latest fresh-clone run; the default run checks resuming in-process (test_hierarchy.py)
def test_a_killed_run_resumes_to_the_uninterrupted_curve_and_streams_it_to_rerun(tmp_path):
    out, rrd = tmp_path / "run", tmp_path / "curve.rrd"
    ckpt = out / "checkpoints" / f"hg-dqn-s1-b{BUDGET}.pkl"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    first = subprocess.Popen(_cmd(out, rrd), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        wait_until(lambda: ckpt.exists() or first.poll() is not None, 120, "the first checkpoint")
        assert first.poll() is None, first.stdout.read()  # killed mid-run, not after it
        os.kill(first.pid, signal.SIGKILL)
    finally:
        first.wait(30)
    assert not (out / f"hg-dqn-s1-b{BUDGET}.json").exists()
    again = subprocess.run(_cmd(out, rrd), capture_output=True, text=True, timeout=300, env=env)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "hg-dqn seed 1:" in again.stdout and "90 % not reached" in again.stdout
    resumed = json.loads((out / f"hg-dqn-s1-b{BUDGET}.json").read_text())

    plain = {"out": str(tmp_path / "whole"), "budget": BUDGET, "workers": 0, "obs_mode": "symbolic",
             "world_params": {"episode_s": 10.0, "randomize_layout": 0.0, "randomize_start": 0.0}}
    whole = rooms_experiment.run_one("hg-dqn", 1, plain)  # no checkpoint to find: uninterrupted
    for key in ("steps", "returns", "success", "labels", "subgoals"):
        assert resumed[key] == whole[key], key
    assert whole["steps"][-1] >= BUDGET and whole["labels"][-1] > 0

    # the resumed run streamed its episodes (those after the checkpoint) against the low-level samples
    rec = rrd_tools.read(rrd)
    got = rec.times["/rooms/hg-dqn/s1/return"]["low_level_samples"]
    assert len(got) >= 1 and rec.rows["/rooms/hg-dqn/s1/success"] == rec.rows["/rooms/hg-dqn/s1/labels"] == len(got)
    assert np.all(np.diff(np.asarray(got, dtype=np.int64)) > 0)
