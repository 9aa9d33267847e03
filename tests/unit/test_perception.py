"""The perception pipeline on rendered dressing frames (segmentation as ground truth), its bad input, and the service on a fake bus."""

import time

import numpy as np
import pytest
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from common import keys, messages
from common.messages import convert, core_pb2, perception_pb2
from common.testing import FakeBus
from services.perception.pipeline import CalibrationError, Frame, FrameError, Pipeline, PipelineParams, grow_box
from services.perception.service import PerceptionConfig, PerceptionService
from tests.perception_frames import rendered_frames

MIN_IOU = 0.85
"""the mask (back-projection in the CAMshift box, valid depth) against the segmentation's cloth pixels"""


@pytest.fixture(scope="module")
def frames():
    return rendered_frames()


def _frame(f, **kw):
    return Frame(kw.get("rgb", f.rgb).copy(), kw.get("depth", f.depth).copy(), f.K, f.stamp_ns)


def _iou(mask, truth):
    m = mask > 0
    return (m & truth).sum() / max(1, (m | truth).sum())


def test_mask_matches_the_segmentation_and_the_cloud_is_the_seeds_size(frames):
    pipe = Pipeline()
    for f in frames:
        r = pipe.process(_frame(f))
        iou = _iou(r.mask, f.cloth)
        assert iou >= MIN_IOU, f"step {f.step}: mask IoU {iou:.3f} < {MIN_IOU}"
        x, y, w, h = grow_box(r.box, pipe.p.box_margin, f.cloth.shape)
        ys, xs = np.nonzero(f.cloth)
        # the masked region (the track box and its margin) covers the cloth
        inside = ((xs >= x) & (xs < x + w) & (ys >= y) & (ys < y + h)).mean()
        assert inside > 0.97, f"step {f.step}: box {r.box} and margin hold {inside:.1%} of the cloth pixels"
        assert 500 <= len(r.cloud) <= 2500, f"step {f.step}: {len(r.cloud)} points after the voxel grid"
        assert r.raw_points >= r.inlier_points > len(r.cloud)
        assert r.esf is not None and r.esf.shape == (640,) and abs(r.esf.sum() - 1) < 1e-6
        assert r.vfh is not None and r.vfh.shape == (308,)
        assert r.empty_reason == ""
        # the cloud lies where the segmented cloth is: its centroid within 5 cm of the truth's
        v, u = np.nonzero(f.cloth & (f.depth > 0))
        z = f.depth[v, u]
        truth = np.stack([(u - f.K[0, 2]) * z / f.K[0, 0], (v - f.K[1, 2]) * z / f.K[1, 1], z], 1).mean(0)
        assert np.linalg.norm(r.centroid - truth) < 0.05
        assert set(r.timings_ms) >= {"backproject", "camshift", "mask_deproject", "outlier_removal", "voxel_grid",
                                     "zero_mean", "normals_vfh", "esf", "total"}


def test_the_track_is_lost_without_the_shirt_and_reseeded_when_it_returns(frames):
    f = frames[1]
    pipe = Pipeline()
    assert pipe.process(_frame(f)).tracking
    rgb = f.rgb.copy()
    rgb[f.cloth] = (90, 90, 90)  # the shirt painted grey: no hue to back-project
    gone = pipe.process(_frame(f, rgb=rgb))
    assert gone.esf is None and not gone.tracking and gone.empty_reason
    assert gone.mask.sum() == 0 and len(gone.cloud) == 0
    back = pipe.process(_frame(f))
    assert back.esf is not None and _iou(back.mask, f.cloth) >= MIN_IOU and pipe.lost >= 1


def test_invalid_depth_is_dropped_not_deprojected(frames):
    f = frames[0]
    depth = f.depth.copy()
    ys, xs = np.nonzero(f.cloth)
    third = len(ys) // 3
    depth[ys[:third], xs[:third]] = np.nan
    depth[ys[third:2 * third], xs[third:2 * third]] = np.inf
    depth[ys[2 * third:2 * third + 50], xs[2 * third:2 * third + 50]] = 9.0  # beyond the Kinect's range
    r = Pipeline().process(_frame(f, depth=depth))
    assert r.raw_points <= len(ys) - 2 * third - 50
    assert r.raw_points > 0 and np.isfinite(r.cloud).all()
    assert not r.mask[ys[:2 * third], xs[:2 * third]].any()


def test_all_depth_invalid_gives_an_empty_result_then_the_next_frame_works(frames):
    f = frames[0]
    pipe = Pipeline()
    r = pipe.process(_frame(f, depth=np.zeros_like(f.depth)))
    assert r.esf is None and r.raw_points == 0 and "valid depth" in r.empty_reason
    assert pipe.process(_frame(f)).esf is not None


@pytest.mark.parametrize("bad", ["depth_shape", "rgb_channels", "rgb_dtype", "intrinsics"])
def test_a_malformed_frame_is_refused_and_changes_nothing(frames, bad):
    f = frames[0]
    pipe = Pipeline()
    first = pipe.process(_frame(f))
    frame = _frame(f)
    if bad == "depth_shape":
        frame.depth = frame.depth[:-1]
    elif bad == "rgb_channels":
        frame.rgb = frame.rgb[..., :2]
    elif bad == "rgb_dtype":
        frame.rgb = frame.rgb.astype(np.float32)
    else:
        frame.K = np.full((3, 3), np.nan)
    with pytest.raises(FrameError):
        pipe.process(frame)
    again = pipe.process(_frame(f))
    assert again.box == first.box or _iou(again.mask, f.cloth) >= MIN_IOU


def test_calibration_from_a_box_and_without_the_shirt_in_view(frames):
    f = frames[0]
    pipe = Pipeline()
    ys, xs = np.nonzero(f.cloth)
    box = (int(xs.min()), int(ys.min()), int(np.ptp(xs)) + 1, int(np.ptp(ys)) + 1)
    assert pipe.calibrate(_frame(f), box) == box
    assert pipe.model.pixels > 1000
    r = pipe.process(_frame(f))
    assert _iou(r.mask, f.cloth) >= MIN_IOU
    empty_corner = (0, 0, 40, 40)  # the dark background: nothing saturated to learn from
    assert not f.cloth[:40, :40].any()
    hist = pipe.model.hist.copy()
    with pytest.raises(CalibrationError, match="coloured pixels"):
        pipe.calibrate(_frame(f), empty_corner)
    assert np.array_equal(pipe.model.hist, hist)  # the failed calibration kept the model
    with pytest.raises(CalibrationError, match="outside"):
        pipe.calibrate(_frame(f), (5000, 5000, 10, 10))
    rgb = f.rgb.copy()
    rgb[f.cloth] = (90, 90, 90)
    with pytest.raises(CalibrationError, match="in view"):
        Pipeline().calibrate(_frame(f, rgb=rgb))


def test_a_frame_without_the_shirt_before_any_model_is_empty(frames):
    f = frames[0]
    rgb = f.rgb.copy()
    rgb[f.cloth] = (90, 90, 90)
    pipe = Pipeline()
    r = pipe.process(_frame(f, rgb=rgb))
    assert r.esf is None and "colour model" in r.empty_reason
    assert pipe.process(_frame(f)).esf is not None  # learned from the first frame that shows it


def test_bad_params_name_the_field():
    with pytest.raises(ValueError, match="hue_prior_deg"):
        PipelineParams(hue_prior_deg=(250.0, 200.0)).validate()
    with pytest.raises(ValueError, match="leaf_m"):
        PipelineParams(leaf_m=0.0).validate()
    with pytest.raises(ValueError, match="source"):
        PerceptionConfig(source="bad/name").validate()


# ------------------------------------------------------------------ the service on a fake bus
SIM = "sim-0"


def _put_frame(bus, f, *, stamp=None, rgb=None, depth=None, encoding="rgb8", parts=("depth", "rgb", "info")):
    t = f.stamp_ns if stamp is None else stamp
    msgs = {
        "depth": convert.image_message(f.depth if depth is None else depth, encoding="32FC1", frame_id=f.frame_id, stamp_ns=t),
        "rgb": convert.image_message(f.rgb if rgb is None else rgb, encoding=encoding, frame_id=f.frame_id, stamp_ns=t),
        "info": convert.calibration(f.K, f.depth.shape[1], f.depth.shape[0], frame_id=f.frame_id, stamp_ns=t),
    }
    for part in parts:
        payload, enc = messages.encode(msgs[part])
        bus.put(keys.stream("simulator", SIM, f"{keys.Topic.CAMERA_PREFIX}/{part}"), payload, enc)


def _wait(pred, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


@pytest.fixture
def service():
    bus = FakeBus()
    svc = PerceptionService(bus, PerceptionConfig(), instance="perception-0")
    svc.start()
    yield bus, svc
    svc.stop(drain_timeout_s=5.0)


def _outputs(bus, topic, cls):
    return [cls.FromString(s.payload) for s in bus.published(keys.stream("perception", "perception-0", topic))]


def test_service_publishes_cloud_features_and_mask_per_frame_with_its_stamp(frames, service):
    bus, svc = service
    for i, f in enumerate(frames):
        _put_frame(bus, f, stamp=1_000 + i)
    _wait(lambda: len(_outputs(bus, keys.Topic.FEATURES, perception_pb2.ClothFeatures)) == len(frames))
    feats = _outputs(bus, keys.Topic.FEATURES, perception_pb2.ClothFeatures)
    clouds = _outputs(bus, keys.Topic.CLOUD, PointCloud)
    masks = _outputs(bus, keys.Topic.MASK, RawImage)
    assert [m.stamp_ns for m in feats] == [1_000, 1_001, 1_002]
    assert [convert.stamp_ns(m) for m in clouds] == [1_000, 1_001, 1_002]
    assert [convert.stamp_ns(m) for m in masks] == [1_000, 1_001, 1_002]
    for feat, cloud, mask, f in zip(feats, clouds, masks, frames):
        assert len(feat.esf) == 640 and len(feat.vfh) == 308 and feat.source == SIM
        assert feat.points == len(convert.cloud_points(cloud)) and cloud.frame_id == f.frame_id
        assert _iou(convert.image_array(mask), f.cloth) >= MIN_IOU
        assert feat.timings_ms["total"] > 0


def test_service_skips_a_malformed_frame_counts_it_and_processes_the_next(frames, service):
    bus, svc = service
    f = frames[0]
    _put_frame(bus, f, stamp=10, rgb=f.rgb[:, :, 0].copy(), encoding="mono8")  # wrong encoding
    _put_frame(bus, f, stamp=11, depth=f.depth[:-4].copy())  # depth smaller than its calibration
    _put_frame(bus, f, stamp=12, parts=("depth", "rgb"))  # never completed: no output
    _put_frame(bus, f, stamp=13)
    _wait(lambda: len(_outputs(bus, keys.Topic.FEATURES, perception_pb2.ClothFeatures)) == 1)
    assert [m.stamp_ns for m in _outputs(bus, keys.Topic.FEATURES, perception_pb2.ClothFeatures)] == [13]
    assert svc.errors.get("frame", 0) == 2


def test_calibrate_query_answers_with_the_model_or_a_coded_error(frames, service):
    bus, svc = service
    sel = keys.queryable("perception", "perception-0", keys.Topic.CALIBRATE)
    payload, enc = messages.encode(perception_pb2.CalibrateRequest())
    (reply,) = bus.query(sel, payload, enc)
    err = messages.decode(reply.payload, reply.encoding)
    assert isinstance(err, core_pb2.ErrorReply) and err.code == "state"
    _put_frame(bus, frames[0], stamp=5)
    _wait(lambda: len(_outputs(bus, keys.Topic.FEATURES, perception_pb2.ClothFeatures)) == 1)
    ys, xs = np.nonzero(frames[0].cloth)
    box = perception_pb2.PixelBox(x=int(xs.min()), y=int(ys.min()), width=int(np.ptp(xs)) + 1, height=int(np.ptp(ys)) + 1)
    payload, enc = messages.encode(perception_pb2.CalibrateRequest(source=SIM, box=box))
    (reply,) = bus.query(sel, payload, enc)
    ok = messages.decode(reply.payload, reply.encoding)
    assert isinstance(ok, perception_pb2.CalibrateReply) and ok.box == box and ok.pixels > 1000 and ok.stamp_ns == 5
    assert len(ok.histogram) == PerceptionConfig().hist_bins
    payload, enc = messages.encode(perception_pb2.CalibrateRequest(box=perception_pb2.PixelBox(x=0, y=0, width=40, height=40)))
    (reply,) = bus.query(sel, payload, enc)
    err = messages.decode(reply.payload, reply.encoding)
    assert isinstance(err, core_pb2.ErrorReply) and err.code == "calibration" and "coloured pixels" in err.message
    _put_frame(bus, frames[1], stamp=6)  # still serving, with the model learned from the box
    _wait(lambda: len(_outputs(bus, keys.Topic.FEATURES, perception_pb2.ClothFeatures)) == 2)
    assert len(_outputs(bus, keys.Topic.FEATURES, perception_pb2.ClothFeatures)[-1].esf) == 640


def test_a_collinear_cloud_gives_an_empty_result_with_the_reason_and_the_next_frame_works(frames):
    f = frames[0]
    pipe = Pipeline()
    assert pipe.process(_frame(f)).esf is not None
    # only one image row of the shirt has depth, all at one distance: its points lie on one line
    depth = np.zeros_like(f.depth)
    ys, xs = np.nonzero(f.cloth)
    row = int(np.median(ys))
    cols = xs[ys == row]
    depth[row, cols] = 1.8
    r = pipe.process(_frame(f, depth=depth))
    assert r.esf is None and r.vfh is None and "collinear" in r.empty_reason, r.empty_reason
    assert len(r.cloud) >= pipe.p.min_points  # the cloud itself is kept and published
    assert pipe.process(_frame(f)).esf is not None


def test_voxel_grid_refuses_a_leaf_too_small_for_int32_voxel_indices():
    from services.perception.descriptors import voxel_grid

    # 3e6 voxels a side: the product (2.7e19) wraps an int64, so the check must not be in integers
    with pytest.raises(ValueError, match="too small"):
        voxel_grid(np.array([[0.0, 0.0, 0.0], [3000.0, 3000.0, 3000.0]]), leaf=1e-3)
    assert voxel_grid(np.zeros((0, 3)), leaf=0.01).shape == (0, 3)
