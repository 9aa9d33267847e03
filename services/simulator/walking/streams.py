"""Walking sensor frames: physics data in -> a SensorFrame out; a SensorFrame in -> its messages out, by topic.

Topics (common.keys.Topic): JOINTS (foxglove.JointStates, radians and radians/second), FOOT_FORCES
(valet.Scalars: the 8 sole-corner forces named "left/front_left" ... "right/rear_right", newtons),
ZMP (valet.PointStamped in "world": the measured centre of pressure on the floor, valid = false
when no foot touches), COM (valet.PointStamped in "world": the whole-body centre of mass), TF
(foxglove.FrameTransforms: world -> BODY, then every link's frame below its parent's, frames
named like the bodies) and SCENE (foxglove.SceneUpdate: the link boxes, the soles and the floor,
each body's geoms frame-locked to its tf frame, sent at an episode's first frame and once in every
STATIC_SCENE_EVERY_NS after, as the dressing world does). Every message carries the frame's
simulation time stamp.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import mujoco
import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.message import Message

from common import biped, transforms
from common.keys import Topic
from common.messages import convert, core_pb2, sim_pb2
from services.simulator import scene_export
from services.simulator.walking import constants as c
from services.simulator.world import StreamSpec

FRAME_WORLD = "world"
STATIC_SCENE_EVERY_NS = 2_000_000_000
"""the scene is repeated once in every window of this much simulation time, nanoseconds"""

STREAMS = (
    StreamSpec(Topic.JOINTS, JointStates),
    StreamSpec(Topic.FOOT_FORCES, core_pb2.Scalars),
    StreamSpec(Topic.ZMP, sim_pb2.PointStamped),
    StreamSpec(Topic.COM, sim_pb2.PointStamped),
    StreamSpec(Topic.TF, FrameTransforms),
    StreamSpec(Topic.SCENE, SceneUpdate),
)
"""what a rendered walking rollout publishes"""


@dataclasses.dataclass(frozen=True)
class SensorFrame:
    """Everything the walking world publishes at one instant."""

    stamp_ns: int
    """simulation time, nanoseconds"""
    joint_names: tuple[str, ...]
    joint_positions: np.ndarray
    """(21,) radians"""
    joint_velocities: np.ndarray
    """(21,) radians / second"""
    foot_forces: np.ndarray
    """(8,) newtons, constants.FOOT_FORCE_NAMES order"""
    cop: np.ndarray
    """(2,) measured centre of pressure on the floor, metres (NaN when no foot touches)"""
    com: np.ndarray
    """(3,) whole-body centre of mass, metres"""
    tf: tuple[transforms.FrameEdge, ...]
    """frame tree edges (parent -> child, p_parent = R p_child + t), world -> BODY first"""
    scene: SceneUpdate | None
    """the static scene when due (module docstring), else None"""


class Sensors:
    """Turns the walking world's MjData (after mj_forward) into SensorFrames; one per world (it remembers
    when it last sent the scene)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        m = model
        self.bodies = np.array([m.body(c.body(lk.name)).id for lk in biped.LINKS])
        self.parents = np.array([int(m.body_parentid[b]) for b in self.bodies])
        self.names = [m.body(int(b)).name for b in self.bodies]
        self.parent_names = [FRAME_WORLD if p == 0 else m.body(int(p)).name for p in self.parents]
        frames = {0: FRAME_WORLD, **{int(b): n for b, n in zip(self.bodies, self.names)}}
        # Built once and re-stamped when due (a copy is cheaper than walking the model again).
        self.static_scene = scene_export.static_scene(m, stamp_ns=0, body_frame=frames.get)
        self._last_scene_ns: int | None = None

    def tf_edges(self, data: mujoco.MjData, stamp_ns: int) -> tuple[transforms.FrameEdge, ...]:
        xpos = data.xpos
        xmat = data.xmat.reshape(-1, 3, 3)
        rp, rc = xmat[self.parents], xmat[self.bodies]
        rel = np.einsum("nji,njk->nik", rp, rc)
        trans = np.einsum("nji,nj->ni", rp, xpos[self.bodies] - xpos[self.parents])
        quats = transforms.matrix_to_quat(rel, convention="hamilton")
        return tuple(transforms.FrameEdge(p, n, stamp_ns, t, q, False)
                     for p, n, t, q in zip(self.parent_names, self.names, trans, quats))

    def scene(self, stamp_ns: int) -> SceneUpdate | None:
        last, self._last_scene_ns = self._last_scene_ns, stamp_ns
        if last is None or stamp_ns <= last or stamp_ns // STATIC_SCENE_EVERY_NS != last // STATIC_SCENE_EVERY_NS:
            update = SceneUpdate()
            update.CopyFrom(self.static_scene)
            for entity in update.entities:
                convert.set_stamp(entity, stamp_ns)
            return update
        return None

    def frame(self, data: mujoco.MjData, obs, stamp_ns: int) -> SensorFrame:
        """The frame at `stamp_ns`; `obs` the State's observations of the same instant."""
        return SensorFrame(
            stamp_ns=int(stamp_ns),
            joint_names=biped.JOINT_NAMES,
            joint_positions=np.asarray(obs["joint_pos"]),
            joint_velocities=np.asarray(obs["joint_vel"]),
            foot_forces=np.asarray(obs["foot_forces"]),
            cop=np.asarray(obs["cop"]),
            com=np.asarray(obs["com"]),
            tf=self.tf_edges(data, int(stamp_ns)),
            scene=self.scene(int(stamp_ns)),
        )


def _point(t: int, xyz: np.ndarray) -> sim_pb2.PointStamped:
    """A world point; an undefined one (NaN) is sent as the origin with valid = false."""
    ok = bool(np.isfinite(xyz).all())
    x, y, z = (float(v) for v in xyz) if ok else (0.0, 0.0, 0.0)
    return sim_pb2.PointStamped(stamp_ns=t, frame_id=FRAME_WORLD, x=x, y=y, z=z, valid=ok)


def messages(f: SensorFrame) -> Iterator[tuple[str, Message]]:
    """(topic, message) for one frame; the scene only when it is due."""
    t = f.stamp_ns
    yield Topic.JOINTS, convert.joint_states(f.joint_names, f.joint_positions, f.joint_velocities, stamp_ns=t)
    yield Topic.FOOT_FORCES, core_pb2.Scalars(stamp_ns=t, values=dict(zip(c.FOOT_FORCE_NAMES, f.foot_forces.tolist())))
    yield Topic.ZMP, _point(t, np.append(f.cop, 0.0))  # on the floor
    yield Topic.COM, _point(t, f.com)
    yield Topic.TF, convert.frame_transforms(f.tf, stamp_ns=t)
    if f.scene is not None:
        yield Topic.SCENE, f.scene
