"""MuJoCo -> Foxglove SceneUpdate: capsule tessellation, each geom type's primitive, and the dressing world's scene and reward streams."""

from __future__ import annotations

import collections

import mujoco
import numpy as np
import pytest
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from common.keys import Topic
from common.messages import core_pb2
from services.simulator import rollout, scene_export
from services.simulator.dressing import constants as c
from services.simulator.dressing import sensors
from services.simulator.world import make_world

COARSE = 0.04
"""cloth spacing of the fast tests, metres (305 vertices)"""


def _segment_distance(points: np.ndarray, half_length: float) -> np.ndarray:
    closest = np.stack([np.zeros(len(points)), np.zeros(len(points)), np.clip(points[:, 2], -half_length, half_length)], axis=1)
    return np.linalg.norm(points - closest, axis=1)


@pytest.mark.parametrize("radius,half_length", [(0.05, 0.2), (0.1, 0.01)])
def test_capsule_mesh_is_closed_outward_and_on_the_surface(radius: float, half_length: float) -> None:
    points, tris = scene_export.capsule_mesh(radius, half_length)
    assert points.shape == (2 + 2 * scene_export.CAPSULE_RINGS * scene_export.CAPSULE_SEGMENTS, 3)
    assert tris.min() == 0 and tris.max() == len(points) - 1
    directed = collections.Counter((int(a), int(b)) for t in tris for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])))
    # Closed and consistently wound: every edge is used once in each direction (two triangles share it).
    assert set(directed.values()) == {1}
    assert all((b, a) in directed for a, b in directed)
    np.testing.assert_allclose(_segment_distance(points, half_length), radius, rtol=0, atol=1e-12)
    p0, p1, p2 = (points[tris[:, k]] for k in range(3))
    normals = np.cross(p1 - p0, p2 - p0)
    centroid = (p0 + p1 + p2) / 3
    axis = np.stack([np.zeros(len(tris)), np.zeros(len(tris)), np.clip(centroid[:, 2], -half_length, half_length)], axis=1)
    assert (np.einsum("ij,ij->i", normals, centroid - axis) > 0).all()


GENERIC = """
<mujoco>
  <asset>
    <material name="red" rgba="1 0 0 1"/>
    <mesh name="tetra" vertex="0 0 0  0.2 0 0  0 0.1 0  0 0 0.3"/>
  </asset>
  <worldbody>
    <geom name="ground" type="plane" size="0 0 0.1" rgba="0.2 0.3 0.4 1"/>
    <geom name="mat" type="plane" size="1 2 0.1" pos="0 0 0.5" material="red"/>
    <geom name="hidden" type="box" size="1 1 1" group="3"/>
    <geom name="clear" type="box" size="1 1 1" rgba="1 1 1 0"/>
    <body name="b" pos="1 2 3" quat="0.7071068 0 0.7071068 0">
      <freejoint/>
      <geom name="box" type="box" size="0.1 0.2 0.3" pos="0.1 0 0" quat="0 1 0 0" rgba="0 1 0 1"/>
      <geom name="sphere" type="sphere" size="0.05" pos="0 0.1 0"/>
      <geom name="ellipsoid" type="ellipsoid" size="0.1 0.2 0.3"/>
      <geom name="cylinder" type="cylinder" size="0.04 0.15"/>
      <geom name="capsule" type="capsule" size="0.03 0.1"/>
      <geom name="mesh" type="mesh" mesh="tetra" pos="0 0 0.5"/>
    </body>
    <body name="gone" pos="0 0 1">
      <freejoint/>
      <geom type="sphere" size="0.1"/>
    </body>
  </worldbody>
</mujoco>
"""


def _pose(p) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([p.position.x, p.position.y, p.position.z]),
            np.array([p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z]))


def _in_body(m: mujoco.MjModel, name: str) -> tuple[np.ndarray, np.ndarray]:
    g = m.geom(name).id
    return m.geom_pos[g], m.geom_quat[g]


def test_each_geom_type_becomes_its_primitive() -> None:
    m = mujoco.MjModel.from_xml_string(GENERIC)
    frames = {0: "world", m.body("b").id: "b_frame"}
    update = SceneUpdate.FromString(
        scene_export.static_scene(m, stamp_ns=1_500_000_000, body_frame=frames.get, skip_geom=lambda g: g == m.geom("cylinder").id)
        .SerializeToString()
    )
    ents = {e.id: e for e in update.entities}
    assert sorted(ents) == ["b", "world"]  # "gone" has no frame; hidden and clear geoms are left out
    world, body = ents["world"], ents["b"]
    assert (world.frame_id, body.frame_id) == ("world", "b_frame")
    for e in (world, body):
        assert e.frame_locked and e.lifetime.seconds == 0 and e.lifetime.nanos == 0
        assert (e.timestamp.seconds, e.timestamp.nanos) == (1, 500_000_000)
        assert [(kv.key, kv.value) for kv in e.metadata] == [("kind", "static")]
    # Planes: thin cubes whose top face lies on the plane; an infinite one is 4 m square; a material's colour.
    ground, mat = world.cubes
    assert (ground.size.x, ground.size.y, ground.size.z) == (4.0, 4.0, scene_export.PLANE_THICKNESS_M)
    np.testing.assert_allclose(_pose(ground.pose)[0], [0, 0, -scene_export.PLANE_THICKNESS_M / 2])
    assert (mat.size.x, mat.size.y) == (2.0, 4.0)
    assert (mat.color.r, mat.color.g, mat.color.b, mat.color.a) == (1.0, 0.0, 0.0, 1.0)
    assert ground.color.b == pytest.approx(0.4)
    # The body's geoms: poses in the body frame, Foxglove sizes (full extents, diameters).
    (box,) = body.cubes
    assert [box.size.x, box.size.y, box.size.z] == pytest.approx([0.2, 0.4, 0.6])
    pos, quat = _pose(box.pose)
    np.testing.assert_allclose(pos, _in_body(m, "box")[0])
    np.testing.assert_allclose(quat, _in_body(m, "box")[1])
    assert (box.color.g, box.color.a) == (1.0, 1.0)
    sphere, ellipsoid = body.spheres
    assert [sphere.size.x, sphere.size.y, sphere.size.z] == pytest.approx([0.1, 0.1, 0.1])
    np.testing.assert_allclose(_pose(sphere.pose)[0], _in_body(m, "sphere")[0])
    assert [ellipsoid.size.x, ellipsoid.size.y, ellipsoid.size.z] == pytest.approx([0.2, 0.4, 0.6])
    assert len(body.cylinders) == 0  # skipped
    capsule, mesh = body.triangles
    for prim in (capsule, mesh):
        assert len(prim.indices) % 3 == 0 and max(prim.indices) < len(prim.points)
    cap_pts = np.array([[p.x, p.y, p.z] for p in capsule.points])
    np.testing.assert_allclose(_segment_distance(cap_pts, 0.1), 0.03, atol=1e-12)
    # The mesh, moved by its pose, is the asset's tetrahedron placed at the geom's position.
    pos, quat = _pose(mesh.pose)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    pts = np.round(np.array([[p.x, p.y, p.z] for p in mesh.points]) @ rot.reshape(3, 3).T + pos, 6)  # float32 vertices
    tetra = np.array([[0, 0, 0], [0.2, 0, 0], [0, 0.1, 0], [0, 0, 0.3]]) + [0, 0, 0.5]
    np.testing.assert_allclose(pts[np.lexsort(pts.T)], tetra[np.lexsort(tetra.T)], atol=1e-6)
    assert len(mesh.indices) == 12


def test_cylinder_and_a_second_flex() -> None:
    m = mujoco.MjModel.from_xml_string("""
    <mujoco><worldbody>
      <geom type="cylinder" size="0.04 0.15" pos="0 0 1"/>
      <flexcomp name="a" type="grid" count="3 3 1" spacing=".1 .1 .1" dim="2"><edge equality="true"/></flexcomp>
      <flexcomp name="b" type="grid" count="4 2 1" spacing=".1 .1 .1" dim="2" pos="0 0 1" rgba="0 0 1 1">
        <edge equality="true"/></flexcomp>
    </worldbody></mujoco>""")
    (world,) = scene_export.static_scene(m, stamp_ns=0, body_frame={0: "world"}.get).entities
    (cyl,) = world.cylinders
    assert [cyl.size.x, cyl.size.y, cyl.size.z] == pytest.approx([0.08, 0.08, 0.3])
    assert (cyl.bottom_scale, cyl.top_scale) == (1.0, 1.0)
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d)
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, "b")
    e = scene_export.flex_mesh_entity(m, d, b, stamp_ns=7, entity_id="b")
    (tri,) = e.triangles
    v0, nv = m.flex_vertadr[b], m.flex_vertnum[b]
    assert np.array_equal([[p.x, p.y, p.z] for p in tri.points], d.flexvert_xpos[v0:v0 + nv])
    assert len(tri.indices) == 3 * m.flex_elemnum[b] and max(tri.indices) == nv - 1
    assert (tri.color.b, e.frame_id, e.timestamp.nanos) == (1.0, "world", 7)
    cable = mujoco.MjModel.from_xml_string("""
    <mujoco><worldbody><flexcomp name="c" type="grid" count="3 1 1" spacing=".1 .1 .1" dim="1"><edge equality="true"/></flexcomp>
    </worldbody></mujoco>""")
    with pytest.raises(ValueError, match="dim 1"):
        scene_export.flex_mesh_entity(cable, mujoco.MjData(cable), 0, stamp_ns=0, entity_id="c")


# ----------------------------------------------------------------------------- the dressing world


def _decoded(world, frame) -> dict[str, object]:
    schemas = {s.topic: s.schema for s in world.spec(world.params).streams}
    out = {}
    for topic, msg in world.stream_messages(frame):
        out[topic] = schemas[topic].FromString(msg.SerializeToString())
    return out


def _static(update: SceneUpdate) -> list:
    return [e for e in update.entities if any(kv.value == "static" for kv in e.metadata)]


@pytest.fixture(scope="module")
def dressing():
    w = make_world("dressing", render=True, cloth_spacing_m=COARSE)
    s0 = w.reset(0)
    first = (s0, _decoded(w, w.sensor_frame(s0)))
    s = s0
    for row in w.demonstration()[1:4]:
        s = w.step(s, row)
    return w, first, (s, _decoded(w, w.sensor_frame(s)))


def test_dressing_streams_declare_scene_and_reward(dressing) -> None:
    w, _, _ = dressing
    streams = {s.topic: s.schema for s in w.spec(w.params).streams}
    assert streams[Topic.SCENE] is SceneUpdate and streams[Topic.REWARD] is core_pb2.Scalars


def test_dressing_static_scene_covers_every_visible_geom_in_tf_frames(dressing) -> None:
    w, (s, msgs), _ = dressing
    m = w.model
    update = msgs[Topic.SCENE]
    static = _static(update)
    ents = {e.id: e for e in static}
    count = {k: sum(len(getattr(e, k)) for e in static) for k in ("cubes", "spheres", "cylinders", "triangles")}
    assert sum(count.values()) == int(scene_export.visible_geoms(m).sum()) == m.ngeom
    robot_root = m.body(c.ROBOT).id
    robot_prims = sum(len(e.cubes) + len(e.spheres) + len(e.triangles) for e in static if m.body_rootid[m.body(e.id).id] == robot_root)
    assert len(ents[c.MANNEQUIN].triangles) > 0 and robot_prims > 0
    (floor,) = ents["world"].cubes
    assert floor.size.x == pytest.approx(2 * m.geom(c.GEOM_FLOOR).size[0])
    tf = msgs[Topic.TF]
    frames = {t.child_frame_id for t in tf.transforms} | {sensors.FRAME_WORLD}
    assert {e.frame_id for e in static} <= frames
    for e in update.entities:
        assert e.timestamp.seconds * 1_000_000_000 + e.timestamp.nanos == s.sim_time_ns
        for prim in e.triangles:
            assert len(prim.indices) % 3 == 0
            assert 0 <= min(prim.indices) and max(prim.indices) < len(prim.points)


def test_dressing_cloth_mesh_and_reward_follow_the_state(dressing) -> None:
    w, _, (s, msgs) = dressing
    update = msgs[Topic.SCENE]
    assert _static(update) == []  # 60 ms after the first frame: not due again
    (cloth,) = [e for e in update.entities if e.id == sensors.CLOTH_ENTITY]
    assert cloth.frame_id == sensors.FRAME_WORLD
    (tri,) = cloth.triangles
    assert np.array_equal(np.array([[p.x, p.y, p.z] for p in tri.points]), s.data.flexvert_xpos)
    assert len(tri.indices) == 3 * w.model.nflexelem and max(tri.indices) < len(tri.points)
    reward = msgs[Topic.REWARD]
    assert reward.stamp_ns == s.sim_time_ns
    assert reward.values["total"] == s.reward != 0.0
    assert {k: v for k, v in reward.values.items() if k != "total"} == dict(s.rewards)


def test_static_scene_repeats_every_two_seconds_and_at_each_rollout() -> None:
    w = make_world("dressing", render=True, cloth=False)  # no cloth: fast physics for 2 s of simulation
    traj = np.repeat(w.start_pose[None, :], 105, axis=0)
    for _ in range(2):
        frames = []
        rollout.run_rollout(w, w.params, 0, traj, frame_every_ns=500_000_000, on_frame=frames.append)
        seen = {f.stamp_ns: [e.id for e in f.scene.entities] for f in frames}
        assert sorted(seen) == [0, 500_000_000, 1_000_000_000, 1_500_000_000, 2_000_000_000]
        assert {t for t, ids in seen.items() if ids} == {0, 2_000_000_000}  # no cloth entity without a cloth
        assert c.MANNEQUIN in seen[0] and seen[0] == seen[2_000_000_000]
