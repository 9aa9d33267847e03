"""Dressing sensor frame in -> its messages out, by topic: Kinect RGB-D + calibration, markers, joints, tf, topology,
3D scene, reward.

Images and calibration are Foxglove schemas (RawImage ``rgb8`` and ``32FC1`` metres, 0 = invalid;
CameraCalibration), joints ``foxglove.JointStates``, the frame tree ``foxglove.FrameTransforms``,
the scene ``foxglove.SceneUpdate`` (the cloth every frame, the static bodies at an episode's
first frame and every 2 s of simulation time after: sensors.py); markers, the 12 topology
coordinates and the reward (``valet.Scalars``: "total" and each unweighted term) are Valet
messages. Every message carries the frame's simulation time.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.message import Message

from common import topology
from common.keys import Topic
from common.messages import convert, core_pb2, sim_pb2
from services.simulator.dressing.sensors import SensorFrame
from services.simulator.world import StreamSpec

STREAMS = (
    StreamSpec(Topic.CAMERA_RGB, RawImage),
    StreamSpec(Topic.CAMERA_DEPTH, RawImage),
    StreamSpec(Topic.CAMERA_INFO, CameraCalibration),
    StreamSpec(Topic.MARKERS, sim_pb2.MarkerSet),
    StreamSpec(Topic.JOINTS, JointStates),
    StreamSpec(Topic.TF, FrameTransforms),
    StreamSpec(Topic.TOPOLOGY, sim_pb2.TopologyState),
    StreamSpec(Topic.SCENE, SceneUpdate),
    StreamSpec(Topic.REWARD, core_pb2.Scalars),
)
"""what a rendered dressing rollout publishes"""


def messages(f: SensorFrame) -> Iterator[tuple[str, Message]]:
    """(topic, message) for one frame; the camera only when it was rendered, topology only when every marker is seen."""
    t = f.stamp_ns
    cam = f.camera
    if f.depth is not None:
        yield Topic.CAMERA_DEPTH, convert.image_message(f.depth.astype(np.float32, copy=False), encoding="32FC1",
                                                        frame_id=cam.frame_id, stamp_ns=t)
    if f.rgb is not None:
        yield Topic.CAMERA_RGB, convert.image_message(f.rgb, encoding="rgb8", frame_id=cam.frame_id, stamp_ns=t)
    if f.depth is not None or f.rgb is not None:
        yield Topic.CAMERA_INFO, convert.calibration(cam.K, cam.width, cam.height, frame_id=cam.frame_id, stamp_ns=t,
                                                     D=tuple(cam.D), distortion_model=cam.distortion_model)
    mk = np.asarray(f.markers, dtype=np.float64)
    visible = np.isfinite(mk).all(axis=1)
    yield Topic.MARKERS, sim_pb2.MarkerSet(stamp_ns=t, frame_id="world", names=list(f.marker_names),
                                           positions=np.where(visible[:, None], mk, 0.0).ravel().tolist(),
                                           visible=visible.tolist())
    yield Topic.JOINTS, convert.joint_states(f.joint_names, f.joint_positions, f.joint_velocities, stamp_ns=t)
    yield Topic.TF, convert.frame_transforms(f.tf, stamp_ns=t)
    yield Topic.SCENE, f.scene
    yield Topic.REWARD, core_pb2.Scalars(stamp_ns=t, values={"total": f.reward, **f.rewards})
    if visible.all():
        pose = topology.pose_vector(mk)
        yield Topic.TOPOLOGY, sim_pb2.TopologyState(stamp_ns=t, names=list(topology.POSE_NAMES), values=pose.tolist())
