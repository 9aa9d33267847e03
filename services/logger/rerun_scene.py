"""Foxglove scene primitives in -> Rerun archetypes out (one SceneEntity at a time).

A ``foxglove.SceneEntity`` holds primitives posed in its ``frame_id``; Rerun draws the same
shapes natively: cubes as ``Boxes3D``, spheres (ellipsoids) as ``Ellipsoids3D``, cylinders as
``Cylinders3D`` (Foxglove's size is (diameter x, diameter y, height); Rerun takes one radius),
line primitives as ``LineStrips3D`` and every triangle list of the entity as one ``Mesh3D``
(vertices moved by each primitive's pose, faces concatenated, one colour per vertex), since one
mesh draws faster than many. Arrows, texts and models have no counterpart here yet; they are
counted as skipped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import rerun as rr
from google.protobuf.message import Message
from scipy.spatial.transform import Rotation


@dataclass
class EntityShapes:
    """The archetypes of one entity, by the child path they are logged at."""

    parts: dict[str, rr.AsComponents] = field(default_factory=dict)
    mesh_vertices: np.ndarray | None = None
    """(N, 3) float32 vertices of the merged mesh (kept apart so a changing mesh can update only them)"""
    mesh_faces: np.ndarray | None = None
    """(M, 3) uint32 faces of the merged mesh"""
    mesh_colors: np.ndarray | None = None
    """(N, 4) uint8 colours of the merged mesh's vertices"""
    skipped: int = 0


def _rgba(c: Message) -> list[int]:
    return [int(round(255 * min(max(v, 0.0), 1.0))) for v in (c.r, c.g, c.b, c.a)]


def _pose(p: Message) -> tuple[np.ndarray, np.ndarray]:
    """(translation (3,), quaternion xyzw (4,)) of a foxglove.Pose (an unset orientation is the identity)."""
    o = p.orientation
    q = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
    if not np.any(q):
        q = np.array([0.0, 0.0, 0.0, 1.0])
    return np.array([p.position.x, p.position.y, p.position.z], dtype=np.float64), q


def _vec(v: Message) -> list[float]:
    return [v.x, v.y, v.z]


def _posed(prims, size_of) -> tuple[list, list, list, list]:
    centers, quats, sizes, colors = [], [], [], []
    for p in prims:
        t, q = _pose(p.pose)
        centers.append(t)
        quats.append(q)
        sizes.append(size_of(p))
        colors.append(_rgba(p.color))
    return centers, quats, sizes, colors


def points_array(points) -> np.ndarray:
    """(N, 3) float64 of a repeated foxglove.Point3 field."""
    return np.array([(p.x, p.y, p.z) for p in points], dtype=np.float64).reshape(-1, 3)


def _triangles(prims) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    verts, faces, colors = [], [], []
    offset = 0
    for p in prims:
        pts = points_array(p.points)
        if len(pts) == 0:
            continue
        t, q = _pose(p.pose)
        if np.any(t) or not np.allclose(q, [0.0, 0.0, 0.0, 1.0]):
            pts = Rotation.from_quat(q).apply(pts) + t
        idx = np.asarray(p.indices, dtype=np.int64) if len(p.indices) else np.arange(len(pts), dtype=np.int64)
        if len(idx) % 3 or (len(idx) and (idx.min() < 0 or idx.max() >= len(pts))):
            raise ValueError(f"triangle list: {len(idx)} indices over {len(pts)} points (need triples of valid indices)")
        if len(p.colors) == len(pts):
            col = np.array([_rgba(c) for c in p.colors], dtype=np.uint8)
        else:
            col = np.tile(np.array(_rgba(p.color), dtype=np.uint8), (len(pts), 1))
        verts.append(pts)
        faces.append(idx.reshape(-1, 3) + offset)
        colors.append(col)
        offset += len(pts)
    if not verts:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32), np.zeros((0, 4), np.uint8)
    return (np.concatenate(verts).astype(np.float32), np.concatenate(faces).astype(np.uint32),
            np.concatenate(colors))


def entity_shapes(entity: Message) -> EntityShapes:
    """The Rerun archetypes of one foxglove.SceneEntity, in the entity's own frame."""
    out = EntityShapes()
    if len(entity.cubes):
        c, q, s, col = _posed(entity.cubes, lambda p: _vec(p.size))
        out.parts["boxes"] = rr.Boxes3D(centers=c, quaternions=q, sizes=s, colors=col, fill_mode="solid")
    if len(entity.spheres):
        c, q, s, col = _posed(entity.spheres, lambda p: [0.5 * v for v in _vec(p.size)])
        out.parts["spheres"] = rr.Ellipsoids3D(centers=c, quaternions=q, half_sizes=s, colors=col, fill_mode="solid")
    if len(entity.cylinders):
        c, q, s, col = _posed(entity.cylinders, lambda p: [0.25 * (p.size.x + p.size.y), p.size.z])
        s_arr = np.asarray(s)
        out.parts["cylinders"] = rr.Cylinders3D(centers=c, quaternions=q, radii=s_arr[:, 0], lengths=s_arr[:, 1],
                                                colors=col, fill_mode="solid")
    if len(entity.lines):
        strips, colors = [], []
        for ln in entity.lines:
            pts = points_array(ln.points)
            t, q = _pose(ln.pose)
            pts = Rotation.from_quat(q).apply(pts) + t if len(pts) else pts
            if ln.type == 1:  # LINE_LOOP
                pts = np.vstack([pts, pts[:1]]) if len(pts) else pts
            if ln.type == 2:  # LINE_LIST: segment pairs
                strips += [pts[i : i + 2] for i in range(0, len(pts) - 1, 2)]
                colors += [_rgba(ln.color)] * (len(pts) // 2)
            else:
                strips.append(pts)
                colors.append(_rgba(ln.color))
        out.parts["lines"] = rr.LineStrips3D(strips, colors=colors)
    if len(entity.triangles):
        out.mesh_vertices, out.mesh_faces, out.mesh_colors = _triangles(entity.triangles)
    out.skipped = len(entity.arrows) + len(entity.texts) + len(entity.models)
    return out
