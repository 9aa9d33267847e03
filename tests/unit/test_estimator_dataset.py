"""Estimator datasets read from real MCAP files: features paired with pose at one stamp, episodes as sequences."""

import numpy as np
import pytest
from mcap_protobuf.writer import Writer

from common import keys, topology
from common.messages import perception_pb2, sim_pb2
from services.estimator import dataset

SIM = "sim-0"


def _record(path, episodes, *, drop_descriptors=(), drop_pose=(), hide_marker=()):
    """Each episode: frames at 0, 20, 40 ms ...; features (ESF 640 / VFH 308), topology and markers per frame."""
    rng = np.random.default_rng(0)
    truth = []
    with open(path, "wb") as f:
        w = Writer(f)
        t_log = 1
        for e, n in enumerate(episodes):
            for i in range(n):
                stamp = i * 20_000_000
                pose = rng.normal(size=12)
                markers = rng.normal(size=(17, 3))
                visible = [not (e, i) in hide_marker or j != 3 for j in range(17)]
                feat = perception_pb2.ClothFeatures(stamp_ns=stamp, source=SIM, points=900)
                if (e, i) not in drop_descriptors:
                    feat.esf.extend(rng.random(640).tolist())
                    feat.vfh.extend(rng.random(308).tolist())
                w.write_message(keys.stream("perception", "perception-0", keys.Topic.FEATURES), feat, log_time=t_log)
                if (e, i) not in drop_pose:
                    w.write_message(keys.stream("simulator", SIM, keys.Topic.TOPOLOGY),
                                    sim_pb2.TopologyState(stamp_ns=stamp, names=list(topology.POSE_NAMES), values=pose.tolist()),
                                    log_time=t_log + 1)
                w.write_message(keys.stream("simulator", SIM, keys.Topic.MARKERS),
                                sim_pb2.MarkerSet(stamp_ns=stamp, frame_id="world", names=list(topology.MARKER_NAMES),
                                                  positions=markers.ravel().tolist(), visible=visible), log_time=t_log + 2)
                t_log += 10
                ok = (e, i) not in drop_descriptors and (e, i) not in drop_pose and (e, i) not in hide_marker
                if ok:
                    truth.append((feat, pose, markers))
        w.finish()
    return truth


def test_frames_pair_features_with_the_pose_of_their_stamp_and_episodes_are_sequences(tmp_path):
    path = tmp_path / "trial.mcap"
    truth = _record(path, (6, 5), drop_descriptors={(0, 2)}, drop_pose={(1, 0)}, hide_marker={(1, 4)})
    ds = dataset.load([path], kind="esf")
    assert len(ds) == len(truth) == 8 and ds.sequences == (5, 3)
    assert ds.skipped == {"no_descriptors": 1, "no_pose": 2, "no_features": 0}
    for k, (feat, pose, markers) in enumerate(truth):
        assert np.allclose(ds.features[k], feat.esf) and np.allclose(ds.topology[k], pose)
        assert np.allclose(ds.markers[k], markers[list(dataset.CLOTH_MARKERS)].ravel())
    assert ds.features.shape == (8, 640) and ds.markers.shape == (8, 36)
    vfh = dataset.load([path, path], kind="vfh")
    assert vfh.features.shape == (16, 308) and vfh.sequences == (5, 3, 5, 3)  # each file starts its own episodes


def test_recordings_without_features_or_of_a_bad_kind_are_refused(tmp_path):
    path = tmp_path / "trial.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.write_message(keys.stream("simulator", SIM, keys.Topic.TOPOLOGY),
                        sim_pb2.TopologyState(stamp_ns=0, names=list(topology.POSE_NAMES), values=[0.0] * 12), log_time=1)
        w.finish()
    with pytest.raises(ValueError, match="no perception features"):
        dataset.load([path])
    with pytest.raises(ValueError, match="kind"):
        dataset.load([path], kind="fpfh")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap")
    with pytest.raises(ValueError, match="not a readable MCAP"):
        dataset.load([tmp_path / "junk.mcap"])
    only_empty = tmp_path / "empty.mcap"
    _record(only_empty, (3,), drop_descriptors={(0, 0), (0, 1), (0, 2)})
    with pytest.raises(ValueError, match="no frame pairs"):
        dataset.load([only_empty])


def test_train_command_writes_a_model_from_recordings_and_refuses_bad_ones(tmp_path, capsys):
    from services.estimator.cli import main
    from services.estimator.model import ModelFile

    path = tmp_path / "trial.mcap"
    _record(path, (12, 10))
    out = tmp_path / "model.pt"
    assert main(["train", str(path), "--out", str(out), "--kind", "vfh", "--pose", "markers", "--iterations", "20"]) == 0
    assert "wrote" in capsys.readouterr().out
    model = ModelFile.load(out)
    assert model.kind == "vfh" and model.pose == "markers" and model.feature_length == 308
    assert model.metrics["frames"] == 22 and model.metrics["sequences"] == 2 and model.model.Z.shape == (22, 36)
    assert main(["train", str(tmp_path / "missing.mcap"), "--out", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main([]) == 2
