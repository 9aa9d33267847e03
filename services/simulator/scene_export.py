"""MuJoCo model (and data) in -> Foxglove 3D scene out: a ``foxglove.SceneUpdate`` of the bodies' geoms, a flex's mesh.

Generic for any MuJoCo model. ``static_scene`` gives one frame-locked entity per body that has
visible geoms (MuJoCo's default-visible groups 0-2, alpha > 0), each geom a primitive posed in
its body's frame: box -> cube, sphere and ellipsoid -> sphere, cylinder -> cylinder, capsule and
mesh -> indexed triangle list, plane -> a thin cube. ``flex_mesh_entity`` gives a 2-D flex's
triangles at the data's vertex positions, in world coordinates. Lengths in metres, colours rgba
in [0, 1], stamps integer nanoseconds.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable

import mujoco
import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.TriangleListPrimitive_pb2 import TriangleListPrimitive

from common.messages import convert

WORLD_FRAME = "world"
PLANE_THICKNESS_M = 0.001
"""thickness of the cube that draws a plane (its top face lies on the plane), metres"""
INFINITE_PLANE_M = 4.0
"""side of the square that draws an infinite plane (MuJoCo plane size 0), metres"""
CAPSULE_SEGMENTS = 16
"""vertices around a capsule's axis"""
CAPSULE_RINGS = 4
"""rings of vertices per hemisphere of a capsule, the equator included"""
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
"""a geom's rgba when none is given: MuJoCo then draws its material's colour"""
_SHOWN_GROUPS = np.asarray(mujoco.MjvOption().geomgroup, dtype=bool)
"""geom groups MuJoCo's viewers show by default (0-2)"""


# ------------------------------------------------------------------ geometry
def capsule_mesh(radius: float, half_length: float, *, segments: int = CAPSULE_SEGMENTS,
                 rings: int = CAPSULE_RINGS) -> tuple[np.ndarray, np.ndarray]:
    """A closed capsule around the z axis from z = -half_length to +half_length, triangles wound outwards.

    Returns (points (2 + 2 * rings * segments, 3) float64, triangles (T, 3) int64): a pole
    on each end and `rings` rings per hemisphere, the two equators joined by the cylinder.
    """
    theta = 2.0 * math.pi * np.arange(segments) / segments
    phi = 0.5 * math.pi * np.arange(1, rings + 1) / rings  # polar angle from the pole to the equator
    ring_z = np.concatenate([half_length + radius * np.cos(phi), -half_length - radius * np.cos(phi[::-1])])
    ring_rho = radius * np.concatenate([np.sin(phi), np.sin(phi[::-1])])
    ring_pts = np.stack([ring_rho[:, None] * np.cos(theta), ring_rho[:, None] * np.sin(theta),
                         np.broadcast_to(ring_z[:, None], (len(ring_z), segments))], axis=-1).reshape(-1, 3)
    points = np.concatenate([[[0.0, 0.0, half_length + radius]], ring_pts, [[0.0, 0.0, -half_length - radius]]])
    south = len(points) - 1
    j = np.arange(segments)
    nxt = (j + 1) % segments
    a = 1 + np.arange(2 * rings - 1)[:, None] * segments  # first vertex of each ring but the last
    b = a + segments
    # Counter-clockwise seen from outside: theta grows to the viewer's right, z up.
    band = np.concatenate([np.stack([a + j, b + j, b + nxt], axis=-1), np.stack([a + j, b + nxt, a + nxt], axis=-1)], axis=1)
    last = 1 + (2 * rings - 1) * segments
    top = np.stack([np.zeros(segments, dtype=np.int64), 1 + j, 1 + nxt], axis=-1)
    bottom = np.stack([np.full(segments, south), last + nxt, last + j], axis=-1)
    return points, np.concatenate([top, band.reshape(-1, 3), bottom]).astype(np.int64)


def geom_colors(model: mujoco.MjModel) -> np.ndarray:
    """(ngeom, 4) rgba as MuJoCo draws it: the material's when the geom uses one and keeps the default rgba."""
    rgba = np.array(model.geom_rgba, dtype=np.float64)
    mat = model.geom_matid
    from_material = (mat >= 0) & np.all(model.geom_rgba == _DEFAULT_RGBA, axis=1)
    rgba[from_material] = model.mat_rgba[mat[from_material]]
    return rgba


def visible_geoms(model: mujoco.MjModel) -> np.ndarray:
    """(ngeom,) bool: the geom is drawn by default (its group shown, groups clamped to 0-5 as MuJoCo does; alpha > 0)."""
    group = np.clip(model.geom_group, 0, mujoco.mjNGROUP - 1)
    return _SHOWN_GROUPS[group] & (geom_colors(model)[:, 3] > 0.0)


# ------------------------------------------------------------------ messages
def _set_pose(pose: Pose, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in pos)
    w, x, y, z = (float(v) for v in quat_wxyz)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = w, x, y, z


def _set_color(color: Color, rgba: np.ndarray) -> None:
    color.r, color.g, color.b, color.a = (float(v) for v in rgba)


def _fill_points(prim: TriangleListPrimitive, points: np.ndarray) -> None:
    add = prim.points.add
    for x, y, z in points.tolist():
        add(x=x, y=y, z=z)


def _add_triangles(entity: SceneEntity, points: np.ndarray, triangles: np.ndarray, pos: np.ndarray,
                   quat_wxyz: np.ndarray, rgba: np.ndarray) -> None:
    prim = entity.triangles.add()
    _set_pose(prim.pose, pos, quat_wxyz)
    _set_color(prim.color, rgba)
    _fill_points(prim, points)
    prim.indices.extend(np.asarray(triangles).ravel().tolist())


def _add_geom(entity: SceneEntity, model: mujoco.MjModel, g: int, rgba: np.ndarray) -> None:
    """Geom `g` as a primitive of `entity`, posed in its body's frame."""
    kind = mujoco.mjtGeom(int(model.geom_type[g]))  # an enum never equals a numpy integer
    size = model.geom_size[g]
    pos, quat = model.geom_pos[g], model.geom_quat[g]
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        prim = entity.cubes.add()
        prim.size.x, prim.size.y, prim.size.z = (2.0 * float(v) for v in size)
    elif kind in (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
        prim = entity.spheres.add()
        axes = size if kind == mujoco.mjtGeom.mjGEOM_ELLIPSOID else np.full(3, size[0])
        prim.size.x, prim.size.y, prim.size.z = (2.0 * float(v) for v in axes)
    elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        prim = entity.cylinders.add()
        prim.size.x = prim.size.y = 2.0 * float(size[0])
        prim.size.z = 2.0 * float(size[1])
        prim.bottom_scale = prim.top_scale = 1.0
    elif kind == mujoco.mjtGeom.mjGEOM_PLANE:
        prim = entity.cubes.add()
        prim.size.x, prim.size.y = (2.0 * float(v) if v > 0 else INFINITE_PLANE_M for v in size[:2])
        prim.size.z = PLANE_THICKNESS_M
        offset = np.zeros(3)
        mujoco.mju_rotVecQuat(offset, np.array([0.0, 0.0, -0.5 * PLANE_THICKNESS_M]), quat)
        pos = pos + offset
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        points, tris = capsule_mesh(float(size[0]), float(size[1]))
        _add_triangles(entity, points, tris, pos, quat, rgba)
        return
    elif kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        _add_triangles(entity, model.mesh_vert[v0:v0 + nv], model.mesh_face[f0:f0 + nf], pos, quat, rgba)
        return
    else:
        # Heightfields and SDFs have no primitive here (none of Valet's worlds uses them).
        return
    _set_pose(prim.pose, pos, quat)
    _set_color(prim.color, rgba)


def static_scene(model: mujoco.MjModel, *, stamp_ns: int, body_frame: Callable[[int], str | None],
                 skip_geom: Callable[[int], bool] | None = None) -> SceneUpdate:
    """One frame-locked entity per body with visible geoms, id = body name ("world" for body 0), forever.

    `body_frame(body_id)`: the tf frame the body's geoms are posed in (the body's own frame),
    or None to leave the body out; `skip_geom(geom_id)`: True leaves that geom out.
    """
    shown = visible_geoms(model)
    rgba = geom_colors(model)
    update = SceneUpdate()
    entities: dict[int, SceneEntity] = {}
    for g in np.flatnonzero(shown):
        g = int(g)
        body = int(model.geom_bodyid[g])
        if skip_geom is not None and skip_geom(g):
            continue
        entity = entities.get(body)
        if entity is None:
            frame = body_frame(body)
            if frame is None:
                continue
            entity = entities[body] = update.entities.add(
                frame_id=frame, id=WORLD_FRAME if body == 0 else model.body(body).name or f"body_{body}", frame_locked=True
            )
            convert.set_stamp(entity, stamp_ns)
            entity.metadata.add(key="kind", value="static")
        _add_geom(entity, model, g, rgba[g])
    return update


_FLEX_TRIANGLES: "collections.OrderedDict[tuple[int, int], tuple[mujoco.MjModel, tuple[int, ...]]]" = collections.OrderedDict()
_FLEX_CACHE_SIZE = 8
"""flex triangle lists kept (one per model and flex, least recently used dropped first)"""


def flex_triangles(model: mujoco.MjModel, flex_id: int) -> tuple[int, ...]:
    """Flat vertex indices (3 per triangle, from the flex's first vertex) of a 2-D flex (cached per model)."""
    key = (id(model), flex_id)
    entry = _FLEX_TRIANGLES.get(key)
    if entry is None or entry[0] is not model:
        dim = int(model.flex_dim[flex_id])
        if dim != 2:
            raise ValueError(f"flex {flex_id} has dim {dim}; only 2-D flexes (cloth) are meshes of triangles")
        start = model.flex_elemdataadr[flex_id]
        elems = model.flex_elem[start:start + 3 * model.flex_elemnum[flex_id]]
        entry = (model, tuple(np.asarray(elems, dtype=np.int64).tolist()))
        _FLEX_TRIANGLES[key] = entry
        while len(_FLEX_TRIANGLES) > _FLEX_CACHE_SIZE:
            _FLEX_TRIANGLES.popitem(last=False)
    _FLEX_TRIANGLES.move_to_end(key)
    return entry[1]


def flex_mesh_entity(model: mujoco.MjModel, data: mujoco.MjData, flex_id: int, *, stamp_ns: int, entity_id: str,
                     frame_id: str = WORLD_FRAME) -> SceneEntity:
    """A 2-D flex as one triangle list: points = the data's ``flexvert_xpos`` of the flex (world, identity pose)."""
    v0, nv = model.flex_vertadr[flex_id], model.flex_vertnum[flex_id]
    entity = SceneEntity(frame_id=frame_id, id=entity_id)
    convert.set_stamp(entity, stamp_ns)
    entity.metadata.add(key="kind", value="dynamic")
    prim = entity.triangles.add()
    prim.pose.orientation.w = 1.0
    _set_color(prim.color, model.flex_rgba[flex_id])
    _fill_points(prim, data.flexvert_xpos[v0:v0 + nv])
    prim.indices.extend(flex_triangles(model, flex_id))
    return entity
