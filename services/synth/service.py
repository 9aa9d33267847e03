"""Synthetic sensor source: a clock in; a depth + colour camera, calibration, point cloud, tf and scalars out.

A sphere orbits in front of a 512x424 Kinect-v2-like pinhole camera over a back wall; the
service publishes what that camera would see (metres, ``32FC1``), its colour image (``rgb8``),
the sphere's surface as a point cloud, the camera and sphere frames, and a few scalar signals.
It is the sample data of the foundation's main job until the simulator streams real worlds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from common import keys
from common.bus import Bus
from common.messages import convert, core_pb2
from common.service import Service

WIDTH, HEIGHT = 512, 424
FX = FY = 365.0  # pixels; Kinect v2 depth camera, about 70.6 x 60 deg field of view
K = np.array([[FX, 0.0, WIDTH / 2], [0.0, FY, HEIGHT / 2], [0.0, 0.0, 1.0]])
CAMERA_FRAME = "camera"
WORLD_FRAME = "world"
SPHERE_FRAME = "sphere"


@dataclass(frozen=True)
class SynthConfig:
    """Synthetic sensor source."""

    rate_hz: float = 30.0
    """Camera frame rate, Hz."""
    scalar_rate_hz: float = 100.0
    """Rate of the scalar signals, Hz."""
    max_frames: int = 0
    """Stop publishing camera frames after this many (0: no limit)."""
    wall_m: float = 2.0
    """Distance of the back wall from the camera, metres."""

    def validate(self) -> None:
        if not 0 < self.rate_hz <= 1000:
            raise ValueError(f"rate_hz: must be in (0, 1000], got {self.rate_hz}")
        if not 0 < self.scalar_rate_hz <= 10000:
            raise ValueError(f"scalar_rate_hz: must be in (0, 10000], got {self.scalar_rate_hz}")
        if self.wall_m <= 0.5:
            raise ValueError(f"wall_m: must be > 0.5, got {self.wall_m}")


def render(t: float, wall_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Depth (H, W) float32 metres, rgb (H, W, 3) uint8, sphere points (N, 3), sphere centre at time ``t`` s."""
    centre = np.array([0.4 * math.cos(t), 0.2 * math.sin(t), 1.2])
    radius = 0.25
    u = (np.arange(WIDTH) - WIDTH / 2 + 0.5) / FX
    v = (np.arange(HEIGHT) - HEIGHT / 2 + 0.5) / FY
    d = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((HEIGHT, WIDTH))), axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    # ray-sphere intersection: |s d - c|^2 = r^2
    b = d @ centre
    disc = b * b - (centre @ centre - radius * radius)
    hit = disc > 0
    s = np.where(hit, b - np.sqrt(np.where(hit, disc, 0.0)), np.inf)
    z_sphere = s * d[..., 2]
    depth = np.where(hit, z_sphere, wall_m).astype(np.float32)
    rgb = np.empty((HEIGHT, WIDTH, 3), np.uint8)
    rgb[...] = (60, 60, 70)
    rgb[hit] = (220, 80, 40)
    pts = (d[hit] * s[hit][:, None])[::4]
    return depth, rgb, pts, centre


class SynthService(Service):
    name = "synth"
    config_class = SynthConfig

    def __init__(self, bus: Bus, config: SynthConfig, *, instance: str = "synth-0", namespace: str = keys.DEFAULT_NAMESPACE, **kw):
        super().__init__(bus, config, instance=instance, namespace=namespace, **kw)
        self.depth = self.output(keys.Topic.CAMERA_DEPTH, RawImage)
        self.rgb = self.output(keys.Topic.CAMERA_RGB, RawImage)
        self.info = self.output(keys.Topic.CAMERA_INFO, CameraCalibration)
        self.points = self.output(keys.Topic.POINTS, PointCloud)
        self.tf = self.output(keys.Topic.TF, FrameTransforms)
        self.scalars = self.output(keys.Topic.SCALARS, core_pb2.Scalars)
        self.frames = 0
        self._t_start = time.monotonic()
        self._next_frame = self._t_start
        self._next_scalar = self._t_start

    def tick(self) -> None:
        now = time.monotonic()
        t = now - self._t_start
        t_ns = int(t * 1e9)
        while now >= self._next_scalar:  # catch up: ticks are coarser than the scalar period
            ts = self._next_scalar - self._t_start
            self._next_scalar += 1.0 / self.config.scalar_rate_hz
            self.scalars.publish(
                core_pb2.Scalars(stamp_ns=int(ts * 1e9), values={"sin": math.sin(ts), "cos": math.cos(ts), "saw": ts % 1.0})
            )
        if now >= self._next_frame and (not self.config.max_frames or self.frames < self.config.max_frames):
            self._next_frame += 1.0 / self.config.rate_hz
            self.publish_frame(t, t_ns)

    def publish_frame(self, t: float, t_ns: int) -> None:
        depth, rgb, pts, centre = render(t, self.config.wall_m)
        tf = FrameTransforms()
        for parent, child, xyz in ((WORLD_FRAME, CAMERA_FRAME, (0.0, 0.0, 1.0)), (CAMERA_FRAME, SPHERE_FRAME, tuple(centre))):
            ft = tf.transforms.add(parent_frame_id=parent, child_frame_id=child)
            convert.set_stamp(ft, t_ns)
            ft.translation.x, ft.translation.y, ft.translation.z = xyz
            ft.rotation.w = 1.0
        self.depth.publish(convert.image_message(depth, frame_id=CAMERA_FRAME, stamp_ns=t_ns))
        self.rgb.publish(convert.image_message(rgb, frame_id=CAMERA_FRAME, stamp_ns=t_ns))
        self.info.publish(convert.calibration(K, WIDTH, HEIGHT, frame_id=CAMERA_FRAME, stamp_ns=t_ns))
        self.points.publish(convert.point_cloud(pts, frame_id=CAMERA_FRAME, stamp_ns=t_ns))
        self.tf.publish(tf)
        self.frames += 1

    def metrics(self) -> dict[str, float]:
        return {"frames": float(self.frames)}
