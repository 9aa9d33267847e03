"""The estimator's Rerun view on real .rrd files: the estimate beside the truth, the latent path, skips, layout."""

import logging

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

from common import keys, topology
from common.messages import estimator_pb2, sim_pb2
from services.estimator import dataset, view
from services.logger import blueprint, rerun_view
from services.logger.rerun_view import ESTIMATE_SUFFIX, RerunStreamer
from tests import rrd_tools

SIM = lambda topic: keys.stream("simulator", "sim-0", topic)  # noqa: E731
STATE = keys.stream("estimator", "estimator-0", keys.Topic.CLOTH_STATE)
BASE = "/estimator-0/cloth_state/sim-0"
WALL_NS = 1_765_000_000 * 10**9
DT = 100_000_000
MARKER_NAMES = [f"{topology.MARKER_NAMES[i]}/{a}" for i in dataset.CLOTH_MARKERS for a in "xyz"]


def _latent(i: int) -> list[float]:
    return [0.1 * i, -0.2 * i, 1.0 + i, 7.0, 8.0, 9.0]  # [x_S (2), x_Y (2), x_Z (2)]


def _state(i: int, **kw) -> estimator_pb2.ClothState:
    fields = dict(stamp_ns=i * DT, source="sim-0", pose="topology", names=list(topology.POSE_NAMES),
                  values=(np.arange(12.0) + i).tolist(), variance=0.01 * (i + 1), latent=_latent(i), method="temporal", kind="esf")
    fields.update(kw)
    return estimator_pb2.ClothState(**fields)


def _record(path, states, *, truth=True, sections=("simulator", "estimator", "logger")):
    v = RerunStreamer(rrd_path=str(path), sections=sections)
    for i, s in enumerate(states):
        t = i * DT
        if truth:
            v.log(SIM(keys.Topic.TOPOLOGY), sim_pb2.TopologyState(stamp_ns=t, names=list(topology.POSE_NAMES),
                                                                  values=(np.arange(12.0) * 2).tolist()), log_time_ns=WALL_NS + t)
        v.log(STATE, s, log_time_ns=WALL_NS + t + 1)
    v.close()
    return v


def test_topology_estimate_is_grouped_like_the_truth_with_its_variance_and_a_growing_latent_path(tmp_path):
    _record(tmp_path / "v.rrd", [_state(i) for i in range(3)])
    rec = rrd_tools.read(tmp_path / "v.rrd", values=("Scalars:scalars", "SeriesLines:names", "LineStrips3D:strips",
                                                      "LineStrips2D:strips", "Points3D:positions"))
    v = rec.values
    for k, t in enumerate(topology.TOPOLOGY_NAMES):
        est, true = v[f"{BASE}/{t}"], v[f"/sim-0/topology/{t}"]
        true_names = [n for n in true["SeriesLines:names"] if n is not None]
        assert [n for n in est["SeriesLines:names"] if n is not None] == [[q + ESTIMATE_SUFFIX for q in true_names[0]]]
        assert true_names == [["writhe", "center_cloth", "center_body"]]
        scalars = [x for x in est["Scalars:scalars"] if x is not None]
        assert scalars == [[3.0 * k + i, 3.0 * k + 1 + i, 3.0 * k + 2 + i] for i in range(3)]  # one batch a frame
        assert rec.rows[f"{BASE}/{t}"] == 3 + 1  # (+ the series names, static)
    np.testing.assert_allclose([x for x in v[f"{BASE}/variance"]["Scalars:scalars"] if x is not None], [[0.01], [0.02], [0.03]])
    assert rec.times[f"{BASE}/variance"]["sim_time"] == [np.timedelta64(i * DT, "ns") for i in range(3)]
    strips = [x for x in v[f"{BASE}/latent"]["LineStrips3D:strips"] if x is not None]
    assert [len(s[0]) for s in strips] == [1, 2, 3]  # the path grows a point a frame
    np.testing.assert_allclose(strips[-1][0], [_latent(i)[:3] for i in range(3)], rtol=1e-6)
    points = [x for x in v[f"{BASE}/latent"]["Points3D:positions"] if x is not None]
    np.testing.assert_allclose(points[-1], [_latent(2)[:3]], rtol=1e-6)  # the path's end, drawn larger
    strips_2d = [x for x in v[f"{BASE}/latent_2d"]["LineStrips2D:strips"] if x is not None]
    np.testing.assert_allclose(strips_2d[-1][0], [_latent(i)[:2] for i in range(3)], rtol=1e-6)
    assert rec.rows[f"{BASE}/latent"] == 3 + 1  # (+ its colour and size, static)
    # the layout: one tab, each topology's plot holding the estimate and the source worker's truth
    assert rrd_tools.unresolved(rec) == []
    assert (f"{BASE}/collar_head", "+ /sim-0/topology/collar_head") in rec.queries
    assert {"estimator-0: cloth state", "sim-0 collar_head: estimate and truth", "sim-0: pose variance (normalised)",
            "sim-0: latent path, dims 1-3", "sim-0: latent path, dims 1-2"} <= set(rec.names)


def test_the_latent_path_is_bounded_per_source_and_restarts_when_time_goes_back(monkeypatch):
    monkeypatch.setattr(rerun_view, "LATENT_HISTORY", 4)
    v = RerunStreamer()  # no sink: only what it logs is looked at
    for i in range(11):  # past twice the cap: the buffer has moved its points back once
        v.log(STATE, _state(i), log_time_ns=WALL_NS + i)
        v.log(STATE, _state(i, source="sim-1", latent=[float(i), 0.0]), log_time_ns=WALL_NS + i)  # a 2-D latent
    trails = v._trails
    np.testing.assert_allclose(trails["estimator-0/cloth_state/sim-0"].points, [_latent(i)[:3] for i in range(7, 11)], rtol=1e-6)
    np.testing.assert_allclose(trails["estimator-0/cloth_state/sim-1"].points[-1], [10.0, 0.0, 0.0])  # padded to 3-D
    v.log(STATE, _state(0), log_time_ns=WALL_NS + 20)  # a new episode: simulation time starts again
    assert len(trails["estimator-0/cloth_state/sim-0"].points) == 1
    assert len(trails["estimator-0/cloth_state/sim-1"].points) == 4  # the other source's path is its own
    v.close()


def test_a_marker_estimate_is_points_in_its_source_workers_world_frame(tmp_path):
    v = RerunStreamer(rrd_path=str(tmp_path / "v.rrd"), sections=("simulator", "estimator"))
    tf = FrameTransforms()
    ft = tf.transforms.add(parent_frame_id="world", child_frame_id="kinect")
    ft.rotation.w = 1.0
    v.log(SIM(keys.Topic.TF), tf, log_time_ns=WALL_NS)
    pts = np.arange(36.0).reshape(12, 3) * 0.01
    v.log(SIM(keys.Topic.MARKERS), sim_pb2.MarkerSet(frame_id="world", names=list(topology.MARKER_NAMES),
                                                     positions=np.zeros(17 * 3).tolist()), log_time_ns=WALL_NS)
    v.log(STATE, _state(0, pose="markers", names=MARKER_NAMES, values=pts.ravel().tolist()), log_time_ns=WALL_NS + 1)
    v.close()
    rec = rrd_tools.read(tmp_path / "v.rrd", values=("Points3D:positions", "Points3D:labels", "CoordinateFrame:frame"))
    m = rec.values[f"{BASE}/markers"]
    np.testing.assert_allclose([x for x in m["Points3D:positions"] if x is not None][0], pts, rtol=1e-6)
    assert [x for x in m["Points3D:labels"] if x is not None][0] == [topology.MARKER_NAMES[i] for i in dataset.CLOTH_MARKERS]
    assert m["CoordinateFrame:frame"] == [["sim-0/world"]]
    assert not any(e.startswith(f"{BASE}/collar") for e in rec.rows)  # no topology plots for a marker estimate
    assert rrd_tools.unresolved(rec) == []
    assert "sim-0: estimated and true markers" in rec.names
    assert ("/", f"+ {BASE}/markers") in rec.queries and ("/", "+ /sim-0/markers") in rec.queries


@pytest.mark.parametrize("bad, why", [
    (dict(names=list(topology.POSE_NAMES)[:11]), "11 names for 12 values"),
    (dict(values=[float("nan")] + [0.0] * 11), "1 of 12 values not finite"),
    (dict(variance=float("inf")), "1 of 1 variance not finite"),
    (dict(latent=[0.0, float("nan")]), "1 of 2 latent not finite"),
    (dict(pose="joints"), "pose 'joints' is neither"),
    (dict(pose="markers", names=MARKER_NAMES[:35], values=[0.0] * 35), "35 marker values are not (x, y, z) triples"),
    (dict(names=[], values=[]), "no values"),
])
def test_a_malformed_state_is_skipped_whole_with_its_reason_and_the_next_one_is_shown(caplog, bad, why):
    v = RerunStreamer()  # no sink: only what it logs is looked at
    with caplog.at_level(logging.WARNING, logger="valet.rerun"):
        assert v.log(STATE, _state(0, **bad), log_time_ns=WALL_NS)  # no exception
    assert not v.index.has("estimator-0") and v.skipped == 1 and v._trails == {}
    assert len(caplog.records) == 1 and why in caplog.text and "estimator-0/cloth_state" in caplog.text
    v.log(STATE, _state(1), log_time_ns=WALL_NS + 1)
    assert v.index.kind("estimator-0/cloth_state/sim-0/collar_head") == "scalars"
    v.close()


def test_a_stream_of_malformed_states_warns_once_a_decade(caplog):
    v = RerunStreamer()  # no sink: only what it logs is looked at
    with caplog.at_level(logging.WARNING, logger="valet.rerun"):
        for i in range(12):
            v.log(STATE, _state(i, variance=float("nan")), log_time_ns=WALL_NS + i)
    assert v.skipped == 12
    assert [r.getMessage().rsplit(" (", 1)[1] for r in caplog.records] == ["1 skipped there so far)", "10 skipped there so far)"]
    v.close()


def _index(*paths: tuple[str, str]) -> blueprint.EntityIndex:
    idx = blueprint.EntityIndex()
    for p, kind in paths:
        idx.add(p, kind)
    return idx


def test_panels_give_a_tab_per_estimator_that_published_a_cloth_state_and_none_otherwise():
    truth = [(f"sim-0/topology/{t}", "scalars") for t in topology.TOPOLOGY_NAMES]
    assert view.panels(_index(*truth, ("sim-0/camera/kinect/rgb", "image"), ("perception-0/features/esf", "barchart"))) == []
    est = [(f"estimator-0/cloth_state/sim-0/{t}", "scalars") for t in topology.TOPOLOGY_NAMES]
    est += [("estimator-0/cloth_state/sim-0/variance", "scalars"), ("estimator-0/cloth_state/sim-0/latent", "strips3d")]
    out = view.panels(_index(*truth, *est, ("estimator-1/status", "scalars")))
    assert [p.tab for p in out] == ["estimator-0: cloth state"]
    # a logger config naming "estimator" picks the section up, and the layout builds
    layout = blueprint.build(_index(*truth, *est), blueprint.load_sections(("simulator", "estimator", "logger")))
    assert layout is not None


def test_without_the_source_workers_truth_the_estimate_is_drawn_against_every_worker_that_has_it():
    idx = _index(("sim-1/topology/collar_head", "scalars"), ("sim-2/topology/collar_head", "scalars"),
                 ("estimator-0/cloth_state/sim-0/collar_head", "scalars"))
    assert view._truth(idx, "sim-0", "collar_head") == ["sim-1", "sim-2"]
    idx.add("sim-0/topology/collar_head", "scalars")
    assert view._truth(idx, "sim-0", "collar_head") == ["sim-0"]
    assert view._truth(_index(("estimator-0/cloth_state/sim-0/collar_head", "scalars")), "sim-0", "collar_head") == []
