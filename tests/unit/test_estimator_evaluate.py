"""The seed's Table I experiment end to end on small synthetic trials written as real MCAP files: train on one
posture, test on another, MAP / exhaustive / temporal rows, the manifest and the table."""

import json

import numpy as np
import pytest
from mcap_protobuf.writer import Writer

from common import keys, topology
from common.messages import perception_pb2, sim_pb2
from services.estimator import dataset, evaluate, record

SIM = "sim-0"
FRAMES = 30


def _trial(path, posture, seed):
    """A dressing-like trial: every value a smooth function of the progress u in [0, 1] and of the posture."""
    rng = np.random.default_rng(seed)
    mix_f = np.random.default_rng(100).normal(size=(3, 640))
    mix_p = np.random.default_rng(101).normal(size=(3, 12))
    mix_m = np.random.default_rng(102).normal(size=(3, 51))
    with open(path, "wb") as f:
        w = Writer(f)
        for i, u in enumerate(np.linspace(0.0, 1.0, FRAMES)):
            stamp = i * 66_000_000
            basis = np.array([np.sin(np.pi * u), np.cos(np.pi * u), 0.02 * (posture - 75.0)])
            esf = np.abs(np.tanh(basis @ mix_f)) + 0.01 * rng.random(640)
            pose = np.tanh(basis @ mix_p)
            markers = 0.3 * np.tanh(basis @ mix_m)
            w.write_message(keys.stream("perception", "perception-0", keys.Topic.FEATURES),
                            perception_pb2.ClothFeatures(stamp_ns=stamp, source=SIM, esf=esf.tolist(), vfh=esf[:308].tolist()),
                            log_time=10 * i + 1)
            w.write_message(keys.stream("simulator", SIM, keys.Topic.TOPOLOGY),
                            sim_pb2.TopologyState(stamp_ns=stamp, names=list(topology.POSE_NAMES), values=pose.tolist()),
                            log_time=10 * i + 2)
            w.write_message(keys.stream("simulator", SIM, keys.Topic.MARKERS),
                            sim_pb2.MarkerSet(stamp_ns=stamp, frame_id="world", names=list(topology.MARKER_NAMES),
                                              positions=markers.tolist(), visible=[True] * 17), log_time=10 * i + 3)
        w.finish()


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    d = tmp_path_factory.mktemp("recordings")
    trials = []
    for head, shoulder in ((30.0, 75.0), (45.0, 80.0)):
        for seed in (0, 1):
            name = record.trial_name(head, shoulder, seed)
            _trial(d / f"{name}.mcap", shoulder, seed)
            trials.append({"file": f"{name}.mcap", "head_inclination_deg": head, "shoulder_inclination_deg": shoulder, "seed": seed})
    (d / record.MANIFEST).write_text(json.dumps({"trials": trials}))
    return d


def test_table_one_trains_on_one_posture_and_tests_on_the_others(recordings, tmp_path):
    args = evaluate.EvaluateArgs(recordings=recordings, kinds=("esf",), poses=("topology", "markers"), iterations=40,
                                 out=tmp_path, plot=tmp_path / "trial.png", plot_trial="h45-s80-seed0")
    results = evaluate.run(args, log=lambda _line: None)
    assert results["train_trials"] == ["h30-s75-seed0.mcap", "h30-s75-seed1.mcap"]
    assert results["test_trials"] == ["h45-s80-seed0.mcap", "h45-s80-seed1.mcap"]
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    assert saved["rows"].keys() == {"esf-topology", "esf-markers"}
    for key, row in saved["rows"].items():
        assert row["frames_train"] == 2 * FRAMES and row["frames_test"] == 2 * FRAMES
        assert set(row["train"]) == set(row["test"]) == {"map", "exhaustive", "temporal"}
        # exhaustive search chooses among MAP's candidates by the truth: never worse
        assert row["train"]["exhaustive"] <= row["train"]["map"] + 1e-9 and row["test"]["exhaustive"] <= row["test"]["map"] + 1e-9
        assert (tmp_path / "models" / f"{key}.pt").is_file()
    topo = saved["rows"]["esf-topology"]
    # the filter follows the training trajectory: far better than guessing the training trials' mean pose
    train = dataset.load([recordings / f for f in results["train_trials"]])
    test = dataset.load([recordings / f for f in results["test_trials"]])
    guess = np.sqrt(((test.topology - train.topology.mean(axis=0)) ** 2).mean())
    assert topo["test"]["temporal"] < 0.5 * guess, (topo["test"], guess)
    assert saved["rows"]["esf-markers"]["test"]["temporal"] > 1.0  # millimetres: markers are scaled
    table = evaluate.table(saved).splitlines()
    assert table[0].startswith("| model | Train MAP | Train Exhaustive | Train Temporal | Test MAP | Test Exhaustive | Test Temporal")
    assert [line.split(" | ")[0] for line in table[2:]] == ["| ESF -> Marker (mm)", "| ESF -> TopCoord"]
    assert "| 0.778 / 0.235 |" in table[3]  # the seed's numbers beside ours
    assert (tmp_path / "trial.png").stat().st_size > 10_000


def test_a_missing_manifest_or_posture_is_one_line(recordings, tmp_path):
    with pytest.raises(ValueError, match="no trial manifest"):
        evaluate.run(evaluate.EvaluateArgs(recordings=tmp_path), log=lambda _line: None)
    with pytest.raises(ValueError, match="need trials of the training posture 30:70"):
        evaluate.run(evaluate.EvaluateArgs(recordings=recordings, train="30:70"), log=lambda _line: None)
    with pytest.raises(ValueError, match="HEAD:SHOULDER"):
        record.parse_postures("30-75")
    assert record.parse_postures("all") == [(30.0, 70.0), (30.0, 75.0), (30.0, 80.0), (45.0, 70.0), (45.0, 75.0), (45.0, 80.0)]
