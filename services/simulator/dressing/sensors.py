"""Sensors: physics data in -> a SensorFrame (Kinect-v2-like RGB-D, segmentation, mocap markers, joints, tf, 3D scene, reward) out.

The camera renders with MuJoCo's EGL backend (the simulator package chooses it before mujoco
is imported, unless the process already chose a backend). One `mujoco.Renderer` per model is
created on first use and reused for every frame (a new renderer per frame is ~10x slower).
Depth is in metres along the optical axis; pixels outside the Kinect v2 range, background and
dropped pixels are 0 (invalid). Noise is drawn from the generator passed in, so a frame is a
pure function of (physics data, stamp, generator state), but for one thing: its 3D scene holds
the static entities only at the first frame of an episode (a stamp not after the previous
frame's) and at the first frame in each later STATIC_SCENE_EVERY_NS window, so that a viewer
that joins late gets them; the cloth's mesh is in every frame. Each body's geoms are posed in
the body's own tf frame (the world's in "world"), so every static entity's frame is on ``tf``.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Mapping

import mujoco
import numpy as np
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from common import transforms
from common.messages import convert
from services.simulator import scene_export
from services.simulator.dressing import constants as c
from services.simulator.dressing import task

FRAME_WORLD = "world"
FRAME_CAMERA_OPTICAL = f"{c.CAMERA}_optical"
"""camera optical frame (x right, y down, z forward: the CameraCalibration frame_id)"""
STATIC_BODIES = (c.MANNEQUIN, c.ROBOT)
"""bodies fixed to the world, each a static tf frame below the world frame"""
CLOTH_ENTITY = "cloth"
"""SceneEntity id of the cloth's mesh"""
STATIC_SCENE_EVERY_NS = 2_000_000_000
"""the static scene is repeated once in every window of this much simulation time, nanoseconds"""


@dataclasses.dataclass(frozen=True)
class CameraInfo:
    """Pinhole intrinsics of the depth/RGB camera (OpenCV convention: pixel centres at integers)."""

    width: int
    height: int
    K: np.ndarray
    """(3, 3) [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels"""
    frame_id: str
    distortion_model: str = "plumb_bob"
    D: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)


def camera_info() -> CameraInfo:
    """Intrinsics of the simulated Kinect (square pixels, MuJoCo's vertical field of view)."""
    fy = 0.5 * c.CAMERA_HEIGHT / math.tan(math.radians(c.CAMERA_FOVY_DEG) / 2)
    k = np.array([[fy, 0.0, 0.5 * c.CAMERA_WIDTH - 0.5], [0.0, fy, 0.5 * c.CAMERA_HEIGHT - 0.5], [0.0, 0.0, 1.0]])
    k.setflags(write=False)
    return CameraInfo(width=c.CAMERA_WIDTH, height=c.CAMERA_HEIGHT, K=k, frame_id=FRAME_CAMERA_OPTICAL)


@dataclasses.dataclass(frozen=True)
class SensorFrame:
    """Everything the simulator publishes at one camera instant."""

    stamp_ns: int
    """simulation time, nanoseconds"""
    rgb: np.ndarray | None
    """(H, W, 3) uint8, or None when rendering is off"""
    depth: np.ndarray | None
    """(H, W) float32 metres along the optical axis, 0 = invalid; None when rendering is off"""
    segmentation: np.ndarray | None
    """(H, W) uint8 labels constants.SEG_*, or None"""
    camera: CameraInfo
    markers: np.ndarray
    """(17, 3) float64 world positions, metres; NaN rows for occluded markers"""
    marker_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    joint_positions: np.ndarray
    """(14,) radians"""
    joint_velocities: np.ndarray
    """(14,) radians / second"""
    tf: tuple[transforms.FrameEdge, ...]
    """frame tree edges (parent -> child, p_parent = R p_child + t), world first"""
    scene: SceneUpdate
    """the cloth's mesh, and the static entities when due (module docstring); read-only"""
    reward: float
    """weighted reward of the step that led here (0 after reset)"""
    rewards: Mapping[str, float]
    """unweighted reward terms of that step, keyed like the reward weights"""


_RENDERERS: "collections.OrderedDict[int, tuple[mujoco.MjModel, mujoco.Renderer]]" = collections.OrderedDict()
MAX_RENDERERS = 4
"""renderers kept per process (one per compiled scene, least recently used closed first)"""


def renderer_for(model: mujoco.MjModel) -> mujoco.Renderer:
    """The process's renderer for `model` (created once, reused; an evicted one is closed)."""
    entry = _RENDERERS.get(id(model))
    if entry is None or entry[0] is not model:
        entry = (model, mujoco.Renderer(model, height=c.CAMERA_HEIGHT, width=c.CAMERA_WIDTH))
        _RENDERERS[id(model)] = entry
        while len(_RENDERERS) > MAX_RENDERERS:
            _, (_, old) = _RENDERERS.popitem(last=False)
            old.close()
    _RENDERERS.move_to_end(id(model))
    return entry[1]


def _segment_lut(model: mujoco.MjModel) -> np.ndarray:
    """Geom id -> segmentation label."""
    lut = np.full(model.ngeom, c.SEG_BACKGROUND, dtype=np.uint8)
    mannequin = model.body(c.MANNEQUIN).id
    robot_root = model.body(c.ROBOT).id
    for g in range(model.ngeom):
        b = model.geom_bodyid[g]
        if b == mannequin:
            lut[g] = c.SEG_MANNEQUIN
        elif model.body_rootid[b] == robot_root:
            lut[g] = c.SEG_ROBOT
    lut[model.geom(c.GEOM_FLOOR).id] = c.SEG_BACKGROUND
    return lut


def _relative(xpos: np.ndarray, xmat: np.ndarray, parent: int, child: int) -> tuple[np.ndarray, np.ndarray]:
    rp = xmat[parent].reshape(3, 3)
    rc = xmat[child].reshape(3, 3)
    rot = rp.T @ rc
    trans = rp.T @ (xpos[child] - xpos[parent])
    return trans, rot


class Sensors:
    """Turns a world's MjData into SensorFrames."""

    def __init__(self, model: mujoco.MjModel, loops: task.MeshLoops | None, params, *, render_model: mujoco.MjModel | None = None) -> None:
        self.model = model
        self.render_model = model if render_model is None else render_model
        """model the renderer is made for: the shared compiled scene (same structure as `model`)"""
        self.loops = loops
        self.params = params
        self.info = camera_info()
        m = model
        self.qadr = np.array([m.joint(n).qposadr[0] for n in c.JOINT_NAMES])
        self.dadr = np.array([m.joint(n).dofadr[0] for n in c.JOINT_NAMES])
        self.marker_sites = np.array([m.site(n).id for n in task.MANNEQUIN_MARKER_SITES])
        self.camera_id = m.camera(c.CAMERA).id
        self.seg_lut = _segment_lut(m)
        # Frame tree: every robot body below the base, with its parent body (MuJoCo's tree).
        robot_root = m.body(c.ROBOT).id
        self.tree_bodies = [b for b in range(1, m.nbody) if m.body_rootid[b] == robot_root and b != robot_root]
        self.static_edges = self._static_edges()
        self.body_frames: dict[int, str] = {0: FRAME_WORLD, **{m.body(n).id: n for n in STATIC_BODIES},
                                            **{b: m.body(b).name for b in self.tree_bodies}}
        """body id -> its tf frame (the frames of tf_edges); bodies not here have no geoms"""
        self.flex_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, c.FLEX) if m.nflex else None
        # Built once and re-stamped when due: building takes about 20 ms, a copy well under 1 ms.
        self.static_scene = scene_export.static_scene(m, stamp_ns=0, body_frame=self.body_frames.get)
        self._last_scene_ns: int | None = None

    def _static_edges(self) -> list[transforms.FrameEdge]:
        m = self.model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        edges = []
        for body in STATIC_BODIES:
            b = m.body(body).id
            edges.append(
                transforms.FrameEdge(
                    FRAME_WORLD,
                    body,
                    None,
                    d.xpos[b].copy(),
                    transforms.matrix_to_quat(d.xmat[b].reshape(3, 3), convention="hamilton"),
                    True,
                )
            )
        cam_rot = d.cam_xmat[self.camera_id].reshape(3, 3)
        edges.append(
            transforms.FrameEdge(
                FRAME_WORLD, c.CAMERA, None, d.cam_xpos[self.camera_id].copy(), transforms.matrix_to_quat(cam_rot, convention="hamilton"), True
            )
        )
        # MuJoCo cameras look along -z with y up; the optical frame looks along +z with y down.
        edges.append(
            transforms.FrameEdge(
                c.CAMERA, FRAME_CAMERA_OPTICAL, None, np.zeros(3), transforms.matrix_to_quat(transforms.rot_x(math.pi), convention="hamilton"), True
            )
        )
        return edges

    def joint_state(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        return data.qpos[self.qadr].copy(), data.qvel[self.dadr].copy()

    def mannequin_markers(self, data: mujoco.MjData) -> np.ndarray:
        return data.site_xpos[self.marker_sites].copy()

    def true_markers(self, data: mujoco.MjData) -> np.ndarray:
        """(17, 3) ground-truth marker positions (cloth rows NaN when there is no cloth)."""
        five = self.mannequin_markers(data)
        if self.loops is None:
            return np.concatenate([np.full((12, 3), np.nan), five])
        return task.markers(data.flexvert_xpos, self.loops, five)

    def tf_edges(self, data: mujoco.MjData, stamp_ns: int) -> tuple[transforms.FrameEdge, ...]:
        m = self.model
        out = list(self.static_edges)
        for b in self.tree_bodies:
            parent = int(m.body_parentid[b])
            trans, rot = _relative(data.xpos, data.xmat, parent, b)
            out.append(
                transforms.FrameEdge(
                    m.body(parent).name, m.body(b).name, stamp_ns, trans, transforms.matrix_to_quat(rot, convention="hamilton"), False
                )
            )
        return tuple(out)

    def scene(self, data: mujoco.MjData, stamp_ns: int) -> SceneUpdate:
        """The cloth's mesh at `stamp_ns`, after the static entities when they are due (module docstring)."""
        last, self._last_scene_ns = self._last_scene_ns, stamp_ns
        update = SceneUpdate()
        if last is None or stamp_ns <= last or stamp_ns // STATIC_SCENE_EVERY_NS != last // STATIC_SCENE_EVERY_NS:
            update.CopyFrom(self.static_scene)
            for entity in update.entities:
                convert.set_stamp(entity, stamp_ns)
        if self.flex_id is not None:
            update.entities.append(scene_export.flex_mesh_entity(self.model, data, self.flex_id, stamp_ns=stamp_ns,
                                                                 entity_id=CLOTH_ENTITY, frame_id=FRAME_WORLD))
        return update

    def render(self, data: mujoco.MjData, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(rgb, depth, segmentation) images of the Kinect; depth noise and invalid pixels applied."""
        r = renderer_for(self.render_model)
        r.update_scene(data, camera=self.camera_id)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        try:
            r.update_scene(data, camera=self.camera_id)
            depth = r.render().astype(np.float32, copy=True)
        finally:
            r.disable_depth_rendering()
        seg = None
        if self.params.segmentation:
            r.enable_segmentation_rendering()
            try:
                r.update_scene(data, camera=self.camera_id)
                raw = r.render()
            finally:
                r.disable_segmentation_rendering()
            seg = np.zeros(raw.shape[:2], dtype=np.uint8)
            ids, types = raw[..., 0], raw[..., 1]
            geom = (types == int(mujoco.mjtObj.mjOBJ_GEOM)) & (ids >= 0)
            seg[geom] = self.seg_lut[ids[geom]]
            seg[types == int(mujoco.mjtObj.mjOBJ_FLEX)] = c.SEG_CLOTH
        return rgb, self.depth_model(depth, rng), seg

    def depth_model(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Kinect-like depth: axial noise sigma = depth_noise_m * z^2, random dropout, range limits."""
        lo, hi = c.CAMERA_RANGE_M
        out = depth.astype(np.float32, copy=True)
        if self.params.depth_noise_m > 0.0:
            out += (rng.standard_normal(out.shape) * (self.params.depth_noise_m * out.astype(np.float64) ** 2)).astype(np.float32)
        invalid = (depth < lo) | (depth > hi)
        if self.params.depth_dropout > 0.0:
            invalid |= rng.random(out.shape) < self.params.depth_dropout
        out[invalid] = 0.0
        return out

    def noisy_markers(self, data: mujoco.MjData, rng: np.random.Generator) -> np.ndarray:
        pts = self.true_markers(data)
        if self.params.marker_noise_m > 0.0:
            pts = pts + rng.standard_normal(pts.shape) * self.params.marker_noise_m
        if self.params.marker_dropout > 0.0:
            pts[rng.random(len(pts)) < self.params.marker_dropout] = np.nan
        return pts

    def frame(self, data: mujoco.MjData, stamp_ns: int, rng: np.random.Generator, *, reward: float,
              rewards: Mapping[str, float]) -> SensorFrame:
        """The sensor frame at `stamp_ns` (images only when params.render), with the reward of the step that led here."""
        rgb = depth = seg = None
        if self.params.render:
            rgb, depth, seg = self.render(data, rng)
        q, qd = self.joint_state(data)
        return SensorFrame(
            stamp_ns=int(stamp_ns),
            rgb=rgb,
            depth=depth,
            segmentation=seg,
            camera=self.info,
            markers=self.noisy_markers(data, rng),
            marker_names=tuple(task.MARKER_NAMES),
            joint_names=tuple(c.JOINT_NAMES),
            joint_positions=q,
            joint_velocities=qd,
            tf=self.tf_edges(data, stamp_ns),
            scene=self.scene(data, int(stamp_ns)),
            reward=float(reward),
            rewards=rewards,
        )
