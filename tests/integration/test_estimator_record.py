"""`valet estimator record` and `valet estimator train` end to end: the real system renders a trial, perception
answers every frame, the logger writes the trial's MCAP, and a model trained on it serves the features."""

import json
import subprocess
import sys

import numpy as np
import pytest

from services.estimator import dataset
from services.estimator.model import ModelFile


@pytest.mark.slow  # one rendered dressing trial: about 60 s here
def test_record_writes_one_mcap_per_trial_and_train_makes_a_model_of_it(tmp_path):
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "estimator", "record", "--out", str(tmp_path),
                        "--postures", "30:75", "--seeds", "3"], capture_output=True, text=True, timeout=500)
    assert r.returncode == 0, r.stdout + r.stderr
    trials = json.loads((tmp_path / "manifest.json").read_text())["trials"]
    assert [t["file"] for t in trials] == ["h30-s75-seed3.mcap"] and trials[0]["success"]
    t = trials[0]
    assert t["depth_frames"] >= 100 and t["features"] == t["depth_frames"] and t["with_descriptors"] >= 0.95 * t["depth_frames"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h30-s75-seed3.mcap", "manifest.json"]  # no stray logger file
    ds = dataset.load([tmp_path / "h30-s75-seed3.mcap"])
    assert len(ds) == t["with_descriptors"] and ds.sequences == (len(ds),)
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "estimator", "train", str(tmp_path / "h30-s75-seed3.mcap"),
                        "--out", str(tmp_path / "m.pt"), "--iterations", "50"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    model = ModelFile.load(tmp_path / "m.pt")
    assert model.kind == "esf" and model.metrics["frames"] == len(ds)
    poses, _, _ = model.model.track(ds.features)
    assert np.sqrt(((poses - ds.topology) ** 2).mean()) < 0.5 * ds.topology.std()
    bad = subprocess.run([sys.executable, "-m", "deploy.cli", "estimator", "record", "--postures", "30-75"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "HEAD:SHOULDER" in bad.stderr and "Traceback" not in bad.stderr
