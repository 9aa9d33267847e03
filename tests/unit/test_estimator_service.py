"""The estimator service on a fake bus: features in, cloth states out; bad features and queries answered, not fatal."""

import time

import numpy as np
import pytest

from common import keys, messages, topology
from common.messages import core_pb2, estimator_pb2, perception_pb2
from common.testing import FakeBus
from services.estimator.model import ModelFile, SharedGPLVM, SharedGPLVMConfig
from services.estimator.service import EstimatorConfig, EstimatorService

T = 40


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    rng = np.random.default_rng(0)
    u = np.linspace(0, 1, T)
    s, pz = np.sin(2 * np.pi * u), np.linspace(-1, 1, T)
    Y = np.tanh(np.stack([s, np.cos(3 * np.pi * u)], 1) @ rng.normal(size=(2, 30))) + 0.05 * rng.normal(size=(T, 30))
    Z = np.tanh(np.stack([s, pz], 1) @ rng.normal(size=(2, 12))) + 0.05 * rng.normal(size=(T, 12))
    m = SharedGPLVM(Y, Z, SharedGPLVMConfig(shared_dim=1, private_y_dim=1, private_z_dim=1, iterations=40)).fit()
    path = tmp_path_factory.mktemp("model") / "model.pt"
    ModelFile(m, "esf", "topology", {}).save(path)
    return path, Y, Z


def _features(stamp, esf=(), vfh=()):
    return perception_pb2.ClothFeatures(stamp_ns=stamp, source="sim-0", esf=list(esf), vfh=list(vfh))


def _put(bus, msg):
    payload, enc = messages.encode(msg)
    bus.put(keys.stream("perception", "perception-0", keys.Topic.FEATURES), payload, enc)


def _states(bus):
    return [estimator_pb2.ClothState.FromString(s.payload)
            for s in bus.published(keys.stream("estimator", "estimator-0", keys.Topic.CLOTH_STATE))]


def _wait(pred, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_features_become_cloth_states_and_bad_ones_are_counted(model_path):
    path, Y, Z = model_path
    bus = FakeBus()
    svc = EstimatorService(bus, EstimatorConfig(model=str(path)), instance="estimator-0")
    svc.start()
    try:
        _put(bus, _features(1, esf=Y[0]))
        _wait(lambda: len(_states(bus)) == 1)
        _put(bus, _features(2))  # no descriptors (a lost track): counted, no state
        _wait(lambda: svc.no_descriptors == 1)  # a `latest` input: one frame at a time, or the newest replaces it
        _put(bus, _features(3, esf=Y[0][:10]))  # another length: refused
        _wait(lambda: svc.errors.get("features") == 1)
        nan = Y[1].copy()
        nan[7] = np.nan
        _put(bus, _features(5, esf=nan))  # NaN: refused by the input's validation, counted
        _wait(lambda: svc.errors.get("validation") == 1)
        _put(bus, _features(4, esf=Y[1]))
        _wait(lambda: len(_states(bus)) == 2)
        first, second = _states(bus)
        assert [first.stamp_ns, second.stamp_ns] == [1, 4] and first.method == "temporal" and first.kind == "esf"
        assert list(first.names) == list(topology.POSE_NAMES) and len(first.values) == 12 and len(first.latent) == 3
        assert np.sqrt(((np.array(first.values) - Z[0]) ** 2).mean()) < 0.5 * Z.std()
        assert svc.errors.get("features") == 1 and svc.errors.get("validation") == 1 and svc.no_descriptors == 1
    finally:
        svc.stop(drain_timeout_s=5.0)


def test_infer_answers_a_map_state_or_a_coded_error(model_path):
    path, Y, _ = model_path
    bus = FakeBus()
    svc = EstimatorService(bus, EstimatorConfig(model=str(path)), instance="estimator-0")
    sel = keys.queryable("estimator", "estimator-0", keys.Topic.INFER)

    def ask(req):
        (reply,) = bus.query(sel, *messages.encode(req))
        return messages.decode(reply.payload, reply.encoding)

    ok = ask(estimator_pb2.InferRequest(kind="esf", features=Y[5].tolist()))
    assert isinstance(ok, estimator_pb2.ClothState) and ok.method == "map" and len(ok.values) == 12
    bad = ask(estimator_pb2.InferRequest(kind="vfh", features=[0.0] * 308))
    assert isinstance(bad, core_pb2.ErrorReply) and bad.code == "features" and "reads esf features of length 30" in bad.message
    svc.stop(drain_timeout_s=5.0)
    bare = EstimatorService(FakeBus(), EstimatorConfig(), instance="estimator-0")
    (reply,) = bare.bus.query(sel, *messages.encode(estimator_pb2.InferRequest(kind="esf", features=[0.0])))
    err = messages.decode(reply.payload, reply.encoding)
    assert err.code == "state" and "no model" in err.message
    bare.stop(drain_timeout_s=5.0)


def test_a_missing_or_foreign_model_file_is_a_config_error(tmp_path):
    with pytest.raises(ValueError, match="model: no such file"):
        EstimatorConfig(model=str(tmp_path / "none.pt")).validate()
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="model: .*not a model file"):
        EstimatorService(FakeBus(), EstimatorConfig(model=str(tmp_path / "junk.pt")), instance="estimator-0")


def test_train_fits_a_model_on_recordings_and_serves_it_and_a_bad_request_keeps_the_old(model_path, tmp_path):
    from tests.unit.test_estimator_dataset import _record

    path, Y, _ = model_path
    rec = tmp_path / "trial.mcap"
    _record(rec, (12, 10))
    bus = FakeBus()
    svc = EstimatorService(bus, EstimatorConfig(model=str(path)), instance="estimator-0")
    sel = keys.queryable("estimator", "estimator-0", keys.Topic.TRAIN)

    def train(**kw):
        (reply,) = bus.query(sel, *messages.encode(estimator_pb2.TrainRequest(**kw)), timeout_s=120.0)
        return messages.decode(reply.payload, reply.encoding)

    svc.start()
    try:
        bad = train(recordings=[str(tmp_path / "none.mcap")])
        assert isinstance(bad, core_pb2.ErrorReply) and bad.code == "validation" and "no such file" in bad.message
        empty = tmp_path / "empty.mcap"
        from mcap_protobuf.writer import Writer
        with open(empty, "wb") as f:
            Writer(f).finish()
        bad = train(recordings=[str(empty)])
        assert bad.code == "validation" and "holds no perception features" in bad.message
        assert svc.model.kind == "esf" and svc.model.feature_length == Y.shape[1]  # the old model still serves
        _put(bus, _features(1, esf=Y[0]))
        _wait(lambda: len(_states(bus)) == 1)
        ok = train(recordings=[str(rec)], kind="vfh", pose="markers", iterations=20, out=str(tmp_path / "m.pt"))
        assert isinstance(ok, estimator_pb2.TrainReply) and ok.frames == 22 and ok.kind == "vfh" and ok.pose == "markers"
        assert ModelFile.load(tmp_path / "m.pt").kind == "vfh" and ok.metrics["frames"] == 22
        _put(bus, _features(2, esf=Y[0], vfh=np.random.default_rng(1).random(308)))
        _wait(lambda: len(_states(bus)) == 2)
        state = _states(bus)[-1]
        assert state.kind == "vfh" and state.pose == "markers" and len(state.values) == 36 and svc.trained == 1
    finally:
        svc.stop(drain_timeout_s=5.0)
