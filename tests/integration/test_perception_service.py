"""Perception as its own process on real Zenoh: rendered frames in, features out; bad frames and bad queries answered, not fatal."""

import subprocess
import sys

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from common import keys
from common.bus import ZenohBus
from common.messages import convert, core_pb2, perception_pb2
from common.service import ServiceError, call
from tests.integration.conftest import REPO, publisher, stop_process, wait_alive, wait_until
from tests.perception_frames import rendered_frames

SIM = "sim-7"
"""a camera worker that is only this test's publisher"""


def _put_frame(pubs, f, stamp, *, rgb=None, rgb_encoding="rgb8", depth=None):
    msgs = {
        "depth": convert.image_message(f.depth if depth is None else depth, encoding="32FC1", frame_id=f.frame_id, stamp_ns=stamp),
        "rgb": convert.image_message(f.rgb if rgb is None else rgb, encoding=rgb_encoding, frame_id=f.frame_id, stamp_ns=stamp),
        "info": convert.calibration(f.K, f.depth.shape[1], f.depth.shape[0], frame_id=f.frame_id, stamp_ns=stamp),
    }
    for part, msg in msgs.items():
        pubs[part].put(msg.SerializeToString())


def test_perception_process_serves_frames_survives_bad_ones_and_answers_calibrate(router):
    session, endpoint = router
    frames = rendered_frames()
    got: list[perception_pb2.ClothFeatures] = []
    sub = session.declare_subscriber(keys.any_instance("perception", keys.Topic.FEATURES),
                                     lambda s: got.append(perception_pb2.ClothFeatures.FromString(s.payload.to_bytes())))
    proc = subprocess.Popen([sys.executable, "-m", "services.perception", "--connect", endpoint, "--instance", "perception-7"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_alive(session, "perception", "perception-7", proc=proc, timeout=120)
        bus = ZenohBus(session, owns_session=False)
        calibrate = keys.queryable("perception", "perception-7", keys.Topic.CALIBRATE)
        try:
            call(bus, calibrate, perception_pb2.CalibrateRequest(), perception_pb2.CalibrateReply, timeout_s=10.0)
            raise AssertionError("calibrate before any frame must fail")
        except ServiceError as exc:
            assert exc.code == "state"

        pubs = {part: publisher(session, keys.stream("simulator", SIM, f"{keys.Topic.CAMERA_PREFIX}/{part}"),
                                CameraCalibration if part == "info" else RawImage) for part in ("depth", "rgb", "info")}
        # the frames go out once perception's subscription is known here (a put before that is not delivered)
        wait_until(lambda: all(p.matching_status.matching for p in pubs.values()), 30, "perception's camera subscription")
        f = frames[0]
        nan_depth = f.depth.copy()
        nan_depth[f.cloth] = np.nan
        _put_frame(pubs, f, 1, rgb=f.rgb[:, :, 0].copy(), rgb_encoding="mono8")  # wrong encoding: skipped
        _put_frame(pubs, f, 2, depth=f.depth[:100].copy())  # wrong size: skipped
        _put_frame(pubs, f, 3, depth=nan_depth)  # the shirt's depth all NaN: an empty result, published
        _put_frame(pubs, f, 4)
        wait_until(lambda: [m.stamp_ns for m in got] == [3, 4] or proc.poll() is not None, 120,
                   "features of frames 3 and 4")
        assert [m.stamp_ns for m in got] == [3, 4], (got, proc.poll())
        assert not len(got[0].esf) and "valid depth" in got[0].empty_reason
        assert len(got[1].esf) == 640 and len(got[1].vfh) == 308 and got[1].source == SIM

        ys, xs = np.nonzero(f.cloth)
        box = perception_pb2.PixelBox(x=int(xs.min()), y=int(ys.min()), width=int(np.ptp(xs)) + 1, height=int(np.ptp(ys)) + 1)
        (reply,) = call(bus, calibrate, perception_pb2.CalibrateRequest(source=SIM, box=box), perception_pb2.CalibrateReply,
                        timeout_s=10.0)
        assert reply.box == box and reply.pixels > 1000
        try:
            call(bus, calibrate, perception_pb2.CalibrateRequest(box=perception_pb2.PixelBox(width=30, height=30)),
                 perception_pb2.CalibrateReply, timeout_s=10.0)
            raise AssertionError("a box without the shirt must be refused")
        except ServiceError as exc:
            assert exc.code == "calibration" and "coloured pixels" in str(exc)

        _put_frame(pubs, frames[1], 5)
        wait_until(lambda: len(got) == 3, 120, "features of frame 5")
        assert len(got[2].esf) == 640
        status = call(bus, keys.queryable("perception", "perception-7", keys.Topic.PING), core_pb2.Status(), core_pb2.Status,
                      timeout_s=10.0)[0]
        assert status.errors >= 2 and status.metrics["frames"] == 3 and status.metrics["empty"] == 1
        assert stop_process(proc) == 0
        out = proc.stdout.read()
        assert "Traceback" not in out and out.count("rejected (frame)") == 1, out  # one line per cause and key
    finally:
        if proc.poll() is None:
            proc.kill()
        sub.undeclare()
