"""Rerun streamer: decoded Valet/Foxglove messages in, Rerun archetypes out (live viewer, server, .rrd).

Entity paths mirror keys (``common.keys.entity_path``: ``sim-0/camera/kinect/depth``). Depth
images log as ``DepthImage`` with their metre scale, colour as ``Image``, point clouds and markers
as ``Points3D``, transforms as ``Transform3D`` (one entity per child frame under the tf key),
camera calibration as ``Pinhole``, and the scalar fields of status, progress and task state as
``Scalars``. Timelines: ``log_time`` (Zenoh timestamp) and ``stamp`` (the message's own time).
"""

from __future__ import annotations

import numpy as np
import rerun as rr
from google.protobuf.message import Message

from common import keys
from common.messages import convert

_STATUS_SCALARS = ("received", "published", "errors", "queries", "received_per_s", "published_per_s")

# RawImage encodings -> how Rerun shows them (depth images with their metre scale)
_IMAGE_KINDS = {"32FC1": "depth", "16UC1": "depth", "mono16": "depth", "bgr8": "bgr"}


class RerunStreamer:
    """Logs messages to one Rerun recording with any of: a live viewer, a gRPC server, an .rrd file."""

    def __init__(self, *, application_id: str = "valet", connect: str = "", serve: bool = False, rrd_path: str = ""):
        self.rec = rr.RecordingStream(application_id)
        sinks = []
        if connect:
            sinks.append(rr.GrpcSink(connect))
        if rrd_path:
            sinks.append(rr.FileSink(rrd_path))
        if sinks:
            self.rec.set_sinks(*sinks)
        self.serve_url = rr.serve_grpc(recording=self.rec) if serve else ""
        self.logged = 0
        self.skipped = 0

    def shows(self, schema: str) -> bool:
        """Whether messages of ``schema`` (full name) have a Rerun view."""
        return hasattr(self, "_log_" + schema.replace(".", "_"))

    def log(self, key: str, msg: Message, *, log_time_ns: int) -> bool:
        """Log one message at its entity path; False if its type has no Rerun view (it is still in the MCAP)."""
        entity = keys.entity_path(key)
        self.rec.set_time("log_time", timestamp=np.datetime64(log_time_ns, "ns"))
        stamp = convert.stamp_ns(msg)
        if stamp is not None:
            self.rec.set_time("stamp", duration=np.timedelta64(stamp, "ns"))
        name = msg.DESCRIPTOR.full_name
        handler = getattr(self, "_log_" + name.replace(".", "_"), None)
        if handler is None:
            self.skipped += 1
            return False
        handler(entity, msg)
        self.logged += 1
        return True

    # -- Foxglove schemas
    def _log_foxglove_RawImage(self, entity: str, msg) -> None:
        arr = convert.image_array(msg)
        kind = _IMAGE_KINDS.get(msg.encoding)
        if kind == "depth":
            self.rec.log(entity, rr.DepthImage(arr, meter=1.0 / convert.DEPTH_SCALE_M[msg.encoding]))
        elif kind == "bgr":
            self.rec.log(entity, rr.Image(arr[..., ::-1].copy()))
        else:
            self.rec.log(entity, rr.Image(arr))

    def _log_foxglove_CameraCalibration(self, entity: str, msg) -> None:
        if len(msg.K) == 9:
            self.rec.log(entity, rr.Pinhole(image_from_camera=convert.intrinsics(msg), resolution=[msg.width, msg.height]))

    def _log_foxglove_PointCloud(self, entity: str, msg) -> None:
        self.rec.log(entity, rr.Points3D(convert.cloud_points(msg)))

    def _log_foxglove_FrameTransforms(self, entity: str, msg) -> None:
        for t in msg.transforms:
            q = t.rotation
            self.rec.log(
                f"{entity}/{t.child_frame_id}",
                rr.Transform3D(
                    translation=[t.translation.x, t.translation.y, t.translation.z],
                    quaternion=rr.Quaternion(xyzw=[q.x, q.y, q.z, q.w]),
                ),
            )

    def _log_foxglove_JointState(self, entity: str, msg) -> None:
        self._scalars(entity, dict(zip(msg.name, msg.position)))

    def _log_foxglove_JointStates(self, entity: str, msg) -> None:
        self._scalars(entity, {j.name: j.position for j in msg.joints})

    # -- Valet schemas
    def _log_valet_Status(self, entity: str, msg) -> None:
        values = {f: float(getattr(msg, f)) for f in _STATUS_SCALARS}
        values.update(msg.metrics)
        self._scalars(entity, values)

    def _log_valet_Scalars(self, entity: str, msg) -> None:
        self._scalars(entity, dict(msg.values))

    def _log_valet_TopologyState(self, entity: str, msg) -> None:
        values = dict(zip(msg.names, msg.values))
        values["reward"] = msg.reward
        self._scalars(entity, values)

    def _log_valet_MarkerSet(self, entity: str, msg) -> None:
        pts = np.asarray(msg.positions, dtype=np.float64).reshape(-1, 3)
        vis = np.asarray(msg.visible, dtype=bool) if len(msg.visible) == len(pts) else np.ones(len(pts), bool)
        labels = [n for n, v in zip(msg.names, vis) if v] if len(msg.names) == len(pts) else None
        self.rec.log(entity, rr.Points3D(pts[vis], labels=labels, radii=0.01))

    def _scalars(self, entity: str, values: dict[str, float]) -> None:
        for k, v in values.items():
            self.rec.log(f"{entity}/{k}", rr.Scalars(float(v)))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
