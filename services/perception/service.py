"""Perception service: the simulator's Kinect streams in -> the T-shirt's cloud, ESF/VFH features and mask out.

In: ``<ns>/<source>/*/camera/kinect/{depth,rgb,info}`` (``foxglove.RawImage`` ``32FC1`` metres with
0 = invalid and ``rgb8``, ``foxglove.CameraCalibration``) of every camera worker. A frame is the
three messages of one stamp from one worker; it runs through :class:`~services.perception.pipeline.Pipeline`
(one per worker, on the service's input thread, never on Zenoh's) once all three have arrived.
Out, stamped with the frame's stamp: ``cloud`` (``foxglove.PointCloud``, the voxel grid's
centroids in the camera's optical frame), ``features`` (``valet.ClothFeatures``: ESF, VFH, point
counts, the track box, per-stage timings) and ``mask`` (``foxglove.RawImage`` ``mono8``).
Every complete frame gives one message on each, an empty cloud and descriptors with the reason
when the T-shirt is not seen. Queryable ``calibrate`` relearns the colour model from a box of
the latest frame. A frame of the wrong size or encoding is counted (cause ``frame``), logged
once and skipped; the next good frame is processed.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from common import keys
from common.bus import Bus, RawSample
from common.errors import ServiceError
from common.messages import convert, perception_pb2
from common.queries import QueryContext
from common.service import Service
from services.perception import descriptors
from services.perception.pipeline import CalibrationError, Frame, FrameError, Pipeline, PipelineParams, Result

_PARTS = ("depth", "rgb", "info")
"""the streams of one camera that make a frame"""
PENDING_FRAMES = 8
"""incomplete frames kept per worker (a part lost in transit must not hold memory forever)"""


@dataclass(frozen=True)
class PerceptionConfig(PipelineParams):
    """Perception: the T-shirt's point cloud and shape descriptors from a Kinect-like RGB-D stream."""

    source: str = "simulator"
    """service whose workers' ``camera/kinect`` streams are processed"""
    queue_mb: float = 64.0
    """frames waiting for the pipeline, megabytes; when full the camera's publisher waits (no frame is lost)"""

    def validate(self) -> None:
        super().validate()
        try:
            keys.stream(self.source, "x", "x")
        except ValueError as exc:
            raise ValueError(f"source: {exc}") from None
        if not self.queue_mb > 0:
            raise ValueError(f"queue_mb: must be > 0, got {self.queue_mb}")


class _Camera:
    """One worker's camera: its pipeline, the parts of frames not yet complete and the latest frame."""

    def __init__(self, params: PipelineParams):
        self.pipeline = Pipeline(params)
        self.pending: OrderedDict[int, dict[str, object]] = OrderedDict()
        self.latest: Frame | None = None
        self.frame_id = ""


class PerceptionService(Service):
    name = "perception"
    config_class = PerceptionConfig

    def __init__(self, bus: Bus, config: PerceptionConfig | None = None, **kw):
        config = config or PerceptionConfig()
        config.validate()
        # One OpenCV thread: the process shares its cores with the simulator and the logger, and the
        # images are small (a 512x424 HSV conversion is 0.7 ms on one thread here).
        cv2.setNumThreads(1)
        super().__init__(bus, config, **kw)
        self.cloud = self.output(keys.Topic.CLOUD, PointCloud)
        self.features = self.output(keys.Topic.FEATURES, perception_pb2.ClothFeatures)
        self.mask = self.output(keys.Topic.MASK, RawImage)
        self._cameras: dict[str, _Camera] = {}
        self._last_source = ""
        self._cameras_lock = threading.Lock()  # cameras' pipelines: the input thread and `calibrate`
        self.frames = 0
        self.empty = 0
        self._total_ms = 0.0
        self.input(keys.any_instance_under(config.source, keys.Topic.CAMERA_PREFIX, ns=self.namespace), self._on_part,
                   None, mode="queue", max_bytes=int(config.queue_mb * 1e6), when_full="block", name="camera")
        self.queryable(keys.Topic.CALIBRATE, self._on_calibrate, perception_pb2.CalibrateRequest)
        # Subscribed first: frames that arrive while the kernels load wait in the input's queue.
        self.log.info("descriptor kernels ready in %.1f s", descriptors.warm_up())

    # ----------------------------------------------------------------- input
    def _on_part(self, msg, sample: RawSample) -> None:
        parts = keys.parse(sample.key)
        part = parts.topic.rsplit("/", 1)[-1]
        if part not in _PARTS:
            return  # another stream of the camera (none today): not ours
        want = CameraCalibration if part == "info" else RawImage
        if type(msg) is not want:
            raise ServiceError("type", f"{part} carries {msg.DESCRIPTOR.full_name}, expected {want.DESCRIPTOR.full_name}")
        stamp = convert.stamp_ns(msg) or 0
        with self._cameras_lock:
            cam = self._cameras.get(parts.instance)
            if cam is None:
                cam = self._cameras[parts.instance] = _Camera(self.config)
            slot = cam.pending.setdefault(stamp, {})
            slot[part] = msg
            if len(slot) < len(_PARTS):
                while len(cam.pending) > PENDING_FRAMES:
                    cam.pending.popitem(last=False)
                return
            del cam.pending[stamp]
            # parts of older stamps will never complete: the stream moved on
            for old in [s for s in cam.pending if s < stamp]:
                del cam.pending[old]
            frame = self._frame(slot, stamp)
            cam.latest = frame
            cam.frame_id = slot["info"].frame_id or slot["depth"].frame_id
            self._last_source = parts.instance
            try:
                result = cam.pipeline.process(frame)
            except FrameError as exc:
                raise ServiceError("frame", str(exc)) from None
        self._publish(parts.instance, cam.frame_id, result)

    @staticmethod
    def _frame(parts: dict, stamp: int) -> Frame:
        depth_msg, rgb_msg, info = parts["depth"], parts["rgb"], parts["info"]
        if rgb_msg.encoding != "rgb8":
            raise ServiceError("frame", f"rgb encoding {rgb_msg.encoding!r} (expected rgb8)")
        try:
            depth = convert.depth_metres(depth_msg)
            rgb = convert.image_array(rgb_msg)
            K = convert.intrinsics(info)
        except ValueError as exc:
            raise ServiceError("frame", str(exc)) from None
        if (info.width, info.height) != (depth.shape[1], depth.shape[0]):
            raise ServiceError("frame", f"calibration is {info.width}x{info.height}, depth {depth.shape[1]}x{depth.shape[0]}")
        frame = Frame(rgb, depth, K, stamp)
        try:
            frame.check()
        except FrameError as exc:
            raise ServiceError("frame", str(exc)) from None
        return frame

    def _publish(self, source: str, frame_id: str, r: Result) -> None:
        self.frames += 1
        self._total_ms += r.timings_ms.get("total", 0.0)
        if r.esf is None:
            self.empty += 1
        x, y, w, h = r.box
        feat = perception_pb2.ClothFeatures(
            stamp_ns=r.stamp_ns, source=source, frame_id=frame_id, points=len(r.cloud), raw_points=r.raw_points,
            inlier_points=r.inlier_points, box=perception_pb2.PixelBox(x=x, y=y, width=w, height=h), tracking=r.tracking,
            centroid=[float(v) for v in r.centroid], timings_ms=r.timings_ms, empty_reason=r.empty_reason)
        if r.esf is not None and r.vfh is not None:
            feat.esf.extend(r.esf.tolist())
            feat.vfh.extend(r.vfh.tolist())
        self.cloud.publish(convert.point_cloud(r.cloud, frame_id=frame_id, stamp_ns=r.stamp_ns))
        self.mask.publish(convert.image_message(r.mask, encoding="mono8", frame_id=frame_id, stamp_ns=r.stamp_ns))
        self.features.publish(feat)

    # ----------------------------------------------------------------- query
    def _on_calibrate(self, req: perception_pb2.CalibrateRequest, ctx: QueryContext) -> perception_pb2.CalibrateReply:
        with self._cameras_lock:
            source = req.source or self._last_source
            cam = self._cameras.get(source)
            if cam is None or cam.latest is None:
                heard = ", ".join(sorted(self._cameras)) or "none"
                raise ServiceError("state", f"calibrate: no frame from {source or 'any camera'} yet (heard: {heard})")
            b = req.box
            box = (b.x, b.y, b.width, b.height) if b.width > 0 and b.height > 0 else None
            try:
                learned = cam.pipeline.calibrate(cam.latest, box)
            except CalibrationError as exc:
                raise ServiceError("calibration", f"calibrate: {exc}") from None
            model = cam.pipeline.model
            x, y, w, h = learned
            return perception_pb2.CalibrateReply(
                source=source, box=perception_pb2.PixelBox(x=x, y=y, width=w, height=h), pixels=model.pixels,
                histogram=[float(v) for v in np.asarray(model.hist).ravel()], stamp_ns=cam.latest.stamp_ns)

    def metrics(self) -> dict[str, float]:
        lost = sum(c.pipeline.lost for c in self._cameras.values())
        return {"frames": float(self.frames), "empty": float(self.empty), "track_lost": float(lost),
                "mean_total_ms": self._total_ms / self.frames if self.frames else 0.0}
