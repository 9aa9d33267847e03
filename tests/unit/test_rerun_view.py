"""The Rerun view on real .rrd files: timelines, compressed images, frames, scene shapes, layout."""

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from common import keys
from common.messages import convert, core_pb2, sim_pb2
from services.logger import blueprint
from services.logger.rerun_view import RerunStreamer, depth_png
from tests import rrd_tools

SIM = lambda topic: keys.stream("simulator", "sim-0", topic)  # noqa: E731
WALL_NS = 1_765_000_000 * 10**9  # a wall-clock time (2025)
K = np.array([[300.0, 0, 255.5], [0, 300.0, 211.5], [0, 0, 1]])


def _frame_messages(t_ns: int, rng: np.random.Generator):
    depth = rng.uniform(0.5, 4.5, (424, 512)).astype(np.float32)
    depth[:10] = 0.0
    rgb = np.zeros((424, 512, 3), np.uint8)
    rgb[:, :256] = (200, 30, 30)
    yield SIM(keys.Topic.CAMERA_DEPTH), convert.image_message(depth, encoding="32FC1", frame_id="kinect_optical", stamp_ns=t_ns)
    yield SIM(keys.Topic.CAMERA_RGB), convert.image_message(rgb, encoding="rgb8", frame_id="kinect_optical", stamp_ns=t_ns)
    yield SIM(keys.Topic.CAMERA_INFO), convert.calibration(K, 512, 424, frame_id="kinect_optical", stamp_ns=t_ns)
    tf = FrameTransforms()
    for parent, child, x in (("world", "kinect", 2.0), ("kinect", "kinect_optical", 0.0), ("world", "link", t_ns * 1e-9)):
        ft = tf.transforms.add(parent_frame_id=parent, child_frame_id=child)
        convert.set_stamp(ft, t_ns)
        ft.translation.x, ft.rotation.w = x, 1.0
    yield SIM(keys.Topic.TF), tf
    yield SIM(keys.Topic.TOPOLOGY), sim_pb2.TopologyState(stamp_ns=t_ns, names=["collar_head/writhe", "collar_head/center_body"],
                                                          values=[0.1, 0.2])
    yield SIM(keys.Topic.REWARD), core_pb2.Scalars(stamp_ns=t_ns, values={"total": 1.0})
    scene = SceneUpdate()
    box = scene.entities.add(id="link", frame_id="link")
    convert.set_stamp(box, t_ns)
    cube = box.cubes.add()
    cube.size.x, cube.size.y, cube.size.z, cube.color.a = 0.1, 0.2, 0.3, 1.0
    cloth = scene.entities.add(id="cloth", frame_id="world")
    convert.set_stamp(cloth, t_ns)
    tri = cloth.triangles.add()
    for i in range(4):
        p = tri.points.add()
        p.x, p.y, p.z = float(i % 2), float(i // 2), t_ns * 1e-9
    tri.indices.extend([0, 1, 2, 1, 3, 2])
    tri.color.b, tri.color.a = 1.0, 1.0
    yield SIM(keys.Topic.SCENE), scene


def _record(path, frames=3, sections=("simulator", "logger")):
    view = RerunStreamer(rrd_path=str(path), sections=sections)
    rng = np.random.default_rng(0)
    sent = []
    for i in range(frames):
        t = i * 100_000_000
        for key, msg in _frame_messages(t, rng):
            view.log(key, msg, log_time_ns=WALL_NS + t)
            sent.append((key, msg))
        view.log(keys.status("simulator", "sim-0"), core_pb2.Status(stamp_ns=WALL_NS + t, received=i), log_time_ns=WALL_NS + t)
    view.close()
    return view, sent


def test_timelines_keep_simulation_and_wall_clock_apart(tmp_path):
    _record(tmp_path / "v.rrd")
    rec = rrd_tools.read(tmp_path / "v.rrd")
    status = [e for e in rec.rows if e.startswith("/sim-0/status")]
    assert status and all("sim_time" not in rec.columns[e] and "log_time" in rec.columns[e] for e in status)
    sim_times = [t for e in rec.times for t in rec.times[e].get("sim_time", [])]
    assert sim_times and max(sim_times) == np.timedelta64(200_000_000, "ns")  # the last frame's stamp, no wall clock
    assert "sim_time" in rec.times["/sim-0/camera/kinect/depth"] and "log_time" in rec.times["/sim-0/camera/kinect/depth"]
    assert set(rec.timeline) == {"sim_time"}  # every layout sent opens on simulation time


def test_images_are_jpeg_and_lossless_millimetre_png(tmp_path):
    _, sent = _record(tmp_path / "v.rrd", frames=1)
    rec = rrd_tools.read(tmp_path / "v.rrd", values=("EncodedDepthImage:blob", "EncodedDepthImage:meter", "EncodedImage:blob",
                                                      "EncodedImage:media_type"))
    depth_in = convert.image_array(dict(sent)[SIM(keys.Topic.CAMERA_DEPTH)])
    d = rec.values["/sim-0/camera/kinect/depth"]
    png = cv2.imdecode(np.frombuffer(rrd_tools.blob(d["EncodedDepthImage:blob"][0]), np.uint8), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16 and d["EncodedDepthImage:meter"] == [[1000.0]]
    assert np.array_equal(png, np.rint(depth_in * 1000).astype(np.uint16))  # exact at 1 mm; 0 stays invalid
    c = rec.values["/sim-0/camera/kinect/rgb"]
    assert c["EncodedImage:media_type"] == [["image/jpeg"]]
    jpg = cv2.imdecode(np.frombuffer(rrd_tools.blob(c["EncodedImage:blob"][0]), np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    rgb_in = convert.image_array(dict(sent)[SIM(keys.Topic.CAMERA_RGB)])
    assert np.abs(jpg.astype(int) - rgb_in).mean() < 2.0
    assert len(rrd_tools.blob(c["EncodedImage:blob"][0])) < rgb_in.nbytes / 20


def test_depth_png_clears_what_a_millimetre_png_cannot_hold():
    d = np.array([[np.nan, -1.0, 0.0, 0.0004, 1.2344, 65.5, 70.0]], np.float32)
    out = cv2.imdecode(np.frombuffer(depth_png(d, 1.0), np.uint8), cv2.IMREAD_UNCHANGED)
    assert out.tolist() == [[0, 0, 0, 0, 1234, 65500, 0]]


def test_frames_put_images_under_their_pinhole_and_shapes_in_their_frames(tmp_path):
    _record(tmp_path / "v.rrd", frames=3)
    rec = rrd_tools.read(tmp_path / "v.rrd", values=("Pinhole:parent_frame", "Pinhole:child_frame", "CoordinateFrame:frame",
                                                      "Transform3D:parent_frame", "Transform3D:child_frame", "Mesh3D:triangle_indices",
                                                      "Mesh3D:vertex_positions"))
    cam = rec.values["/sim-0/camera/kinect"]
    assert cam["Pinhole:parent_frame"] == [["sim-0/kinect_optical"]] and cam["Pinhole:child_frame"] == [["sim-0/kinect_optical/image"]]
    assert rec.rows["/sim-0/camera/kinect"] == 1  # an unchanged calibration is logged once
    for img in ("rgb", "depth"):
        assert rec.values[f"/sim-0/camera/kinect/{img}"]["CoordinateFrame:frame"] == [["sim-0/kinect_optical/image"]]
    assert rec.values["/sim-0/tf/link"]["Transform3D:child_frame"] == [["sim-0/link"]] * 3  # moving: every frame
    assert rec.rows["/sim-0/tf/kinect"] == 1  # static: once
    assert rec.values["/sim-0/scene/link/boxes"]["CoordinateFrame:frame"] == [["sim-0/link"]]
    assert rec.rows["/sim-0/scene/link/boxes"] == 2  # one CoordinateFrame, one Boxes3D: unchanged content is not re-sent
    mesh = rec.values["/sim-0/scene/cloth/mesh"]
    assert len(mesh["Mesh3D:vertex_positions"]) == 3
    assert [x for x in mesh["Mesh3D:triangle_indices"] if x is not None] == [[[0, 1, 2], [1, 3, 2]]]  # faces sent once


def test_layout_names_only_logged_entities_and_every_topology(tmp_path):
    view, _ = _record(tmp_path / "v.rrd", frames=2)
    rec = rrd_tools.read(tmp_path / "v.rrd")
    assert rrd_tools.unresolved(rec) == []
    assert "/sim-0/topology/collar_head" in rec.origins and "/sim-0/reward" in rec.origins
    assert rec.rows["/sim-0/topology/collar_head"] == 2 + 1  # one batch of named series per frame (+ their names)
    assert {"sim-0: dressing scene", "service status", "sim-0: scene", "kinect RGB", "kinect depth", "topology: collar_head"} <= set(rec.names)
    assert not any(n.startswith("/") or n.startswith("...") for n in rec.names)
    assert view.blueprints_sent == 1  # frames 100 ms apart never settle: the whole layout goes out at close


def test_no_section_no_layout_and_bad_sections_are_config_errors(tmp_path):
    view, _ = _record(tmp_path / "v.rrd", frames=1, sections=())
    assert view.blueprints_sent == 0 and rrd_tools.read(tmp_path / "v.rrd").origins == []
    with pytest.raises(ValueError, match="blueprint section 'nosuch'"):
        blueprint.load_sections(("nosuch",))


def test_index_questions_make_the_signature():
    idx = blueprint.EntityIndex()
    idx.add("sim-0/camera/kinect/rgb", "image")
    idx.add("sim-0/topology/a/writhe", "scalar")
    idx.add("sim-0/status/received", "scalar")
    sig = blueprint.build(idx, blueprint.load_sections(("simulator", "logger"))).signature
    idx.add("sim-0/status/errors", "scalar")  # nothing a section asks about changes
    assert blueprint.build(idx, blueprint.load_sections(("simulator", "logger"))).signature == sig
    idx.add("sim-0/topology/b/writhe", "scalar")
    assert blueprint.build(idx, blueprint.load_sections(("simulator", "logger"))).signature != sig


def test_scene_primitives_become_rerun_shapes_in_their_poses():
    from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity

    from services.logger import rerun_scene

    e = SceneEntity(id="body", frame_id="body")
    c = e.cylinders.add()
    c.size.x, c.size.y, c.size.z = 0.2, 0.2, 0.5
    c.pose.position.z = 1.0
    s = e.spheres.add()
    s.size.x, s.size.y, s.size.z = 0.2, 0.4, 0.6
    ln = e.lines.add(type=2)  # LINE_LIST: two segments
    for x in range(4):
        ln.points.add(x=float(x))
    tri = e.triangles.add()
    for xyz in ((0, 0, 0), (1, 0, 0), (0, 1, 0)):
        p = tri.points.add()
        p.x, p.y, p.z = xyz
    tri.pose.position.x = 2.0
    tri.pose.orientation.z, tri.pose.orientation.w = np.sin(np.pi / 4), np.cos(np.pi / 4)  # 90 degrees about z
    tri.color.r, tri.color.a = 1.0, 1.0
    e.texts.add()
    out = rerun_scene.entity_shapes(e)
    assert set(out.parts) == {"cylinders", "spheres", "lines"} and out.skipped == 1
    np.testing.assert_allclose(out.mesh_vertices, [[2, 0, 0], [2, 1, 0], [1, 0, 0]], atol=1e-6)  # posed
    assert out.mesh_faces.tolist() == [[0, 1, 2]] and out.mesh_colors.tolist() == [[255, 0, 0, 255]] * 3
    bad = SceneEntity(id="bad")
    t = bad.triangles.add(indices=[0, 1, 5])
    for _ in range(3):
        t.points.add()
    with pytest.raises(ValueError, match="valid indices"):
        rerun_scene.entity_shapes(bad)


def test_a_deleted_scene_entity_is_drawn_whole_when_it_returns(tmp_path):
    from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion

    view = RerunStreamer(rrd_path=str(tmp_path / "v.rrd"))
    scene = dict(_frame_messages(0, np.random.default_rng(0)))[SIM(keys.Topic.SCENE)]
    view.log(SIM(keys.Topic.SCENE), scene, log_time_ns=WALL_NS)
    gone = SceneUpdate()
    gone.deletions.add(type=SceneEntityDeletion.MATCHING_ID, id="cloth")
    view.log(SIM(keys.Topic.SCENE), gone, log_time_ns=WALL_NS + 1)
    view.log(SIM(keys.Topic.SCENE), scene, log_time_ns=WALL_NS + 2)
    view.close()
    rec = rrd_tools.read(tmp_path / "v.rrd", values=("Mesh3D:triangle_indices",))
    faces = [x for x in rec.values["/sim-0/scene/cloth/mesh"]["Mesh3D:triangle_indices"] if x is not None]
    assert len(faces) == 2  # before the deletion and after it: the faces again, not only the vertices


def test_perception_sits_in_its_camera_workers_frames_with_its_box_and_histograms(tmp_path):
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud  # noqa: F401

    from common.messages import perception_pb2

    view = RerunStreamer(rrd_path=str(tmp_path / "v.rrd"), sections=("simulator", "perception", "logger"))
    perc = lambda topic: keys.stream("perception", "perception-0", topic)  # noqa: E731
    rng = np.random.default_rng(0)
    for i in range(2):
        t = i * 100_000_000
        for key, msg in _frame_messages(t, rng):
            view.log(key, msg, log_time_ns=WALL_NS + t)
        mask = np.zeros((424, 512), np.uint8)
        mask[100:200, 150:300] = 255
        feat = perception_pb2.ClothFeatures(stamp_ns=t, source="sim-0", frame_id="kinect_optical", points=900, raw_points=3000,
                                            inlier_points=2800, box=perception_pb2.PixelBox(x=150, y=100, width=150, height=100),
                                            tracking=i == 0, timings_ms={"esf": 5.0, "total": 12.0})
        feat.esf.extend(np.full(640, 1 / 640).tolist())
        feat.vfh.extend(np.zeros(308).tolist())
        for key, msg in ((perc(keys.Topic.CLOUD), convert.point_cloud(rng.random((900, 3)), frame_id="kinect_optical", stamp_ns=t)),
                         (perc(keys.Topic.MASK), convert.image_message(mask, encoding="mono8", frame_id="kinect_optical", stamp_ns=t)),
                         (perc(keys.Topic.FEATURES), feat)):
            view.log(key, msg, log_time_ns=WALL_NS + t + 1)
    view.close()
    rec = rrd_tools.read(tmp_path / "v.rrd", values=("CoordinateFrame:frame", "Boxes2D:half_sizes", "EncodedImage:media_type",
                                                      "EncodedImage:blob", "BarChart:values"))
    v = rec.values
    # perception publishes no tf: its frame ids are those of the one worker whose tree holds them
    assert v["/perception-0/cloud"]["CoordinateFrame:frame"] == [["sim-0/kinect_optical"]]
    assert v["/perception-0/mask"]["CoordinateFrame:frame"] == [["sim-0/kinect_optical/image"]]
    assert v["/perception-0/features/box"]["CoordinateFrame:frame"] == [["sim-0/kinect_optical/image"]]
    assert v["/perception-0/features/box"]["Boxes2D:half_sizes"][0] == [[75.0, 50.0]]
    png = cv2.imdecode(np.frombuffer(rrd_tools.blob(v["/perception-0/mask"]["EncodedImage:blob"][0]), np.uint8), cv2.IMREAD_UNCHANGED)
    assert v["/perception-0/mask"]["EncodedImage:media_type"][0] == ["image/png"] and np.array_equal(png, mask)
    assert v["/perception-0/features/esf"]["BarChart:values"][0][0]["shape"] == [640]
    assert rec.rows["/perception-0/features/timings_ms"] == 2 + 1 and rec.rows["/perception-0/features/points"] == 2 + 1
    assert rrd_tools.unresolved(rec) == []
    assert {"perception-0 mask", "sim-0 RGB and track box", "perception-0: T-shirt cloud", "ESF (640 bins)", "VFH (308 bins)",
            "stage timings, ms"} <= set(rec.names)


def test_a_frame_of_no_instance_or_of_several_stays_the_publishers_own(tmp_path):
    view = RerunStreamer(rrd_path=str(tmp_path / "v.rrd"))
    view._own("sim-0", "kinect_optical")
    view._own("sim-1", "kinect_optical")
    view._own("sim-0", "world")
    assert view._named("perception-0", "kinect_optical") == "perception-0/kinect_optical"  # ambiguous: two workers
    assert view._named("perception-0", "world") == "sim-0/world"
    assert view._named("perception-0", "nowhere") == "perception-0/nowhere"
    assert view._named("sim-1", "kinect_optical") == "sim-1/kinect_optical"
    view.close()


def test_a_walk_shows_its_plan_beside_the_measured_zmp_and_com(tmp_path):
    from common.messages import gait_pb2
    from services.gait.planner import plan_walk
    from services.gait.service import plan_message

    plan = plan_walk(steps=3, step_length=0.05, step_width=0.074, period=0.5, com_height=0.21, double_support=0.2,
                     swing_height=0.03, dt=0.01, method="preview", with_joints=False)
    view = RerunStreamer(rrd_path=str(tmp_path / "w.rrd"), sections=("gait", "simulator"))
    view.log(keys.stream("gait", "gait-0", keys.Topic.PLANNED), plan_message(plan, joints=False), log_time_ns=WALL_NS)
    bad = gait_pb2.GaitPlan(samples=5, t=[0.0])  # arrays that do not match their sample count: skipped, counted
    view.log(keys.stream("gait", "gait-0", keys.Topic.PLANNED), bad, log_time_ns=WALL_NS)
    walker = lambda topic: keys.stream("simulator", "walker-0", topic)  # noqa: E731
    for i, t in enumerate(plan.t[:20]):
        stamp = int(round(t * 1e9))
        x, y = plan.zmp[i]
        view.log(walker(keys.Topic.ZMP), sim_pb2.PointStamped(stamp_ns=stamp, frame_id="world", x=x, y=y, valid=i != 5),
                 log_time_ns=WALL_NS + stamp)
        cx, cy, cz = plan.com[i]
        view.log(walker(keys.Topic.COM), sim_pb2.PointStamped(stamp_ns=stamp, frame_id="world", x=cx, y=cy, z=cz, valid=True),
                 log_time_ns=WALL_NS + stamp)
    # the report names the worker that walked: its plan is drawn again, in that worker's world frame
    report = gait_pb2.WalkReport(stamp_ns=WALL_NS, worker="walker-0", speed=0.1, speed_planned=0.1,
                                 plan=plan_message(plan, joints=False))
    view.log(keys.stream("gait", "gait-0", keys.Topic.WALKED), report, log_time_ns=WALL_NS + 10**9)
    view.close()
    assert view.skipped == 1
    rec = rrd_tools.read(tmp_path / "w.rrd", values=("Boxes3D:half_sizes", "CoordinateFrame:frame"))
    assert rec.values["/gait-0/planned/footsteps"]["CoordinateFrame:frame"] == [["walker-0/world"]]
    assert "/gait-0/walked/speed" in rec.rows
    assert len(rec.values["/gait-0/planned/footsteps"]["Boxes3D:half_sizes"][0]) == len(plan.footsteps)
    # the plot once (the report's plan adds no second series)
    assert sorted(rec.times["/gait-0/planned/zmp/x"]["sim_time"]) == [np.timedelta64(int(round(t * 1e9)), "ns") for t in plan.t]
    assert rec.rows["/walker-0/zmp/point"] == 19 + 1  # the undefined point is not drawn (+ its frame)
    assert "/walker-0/zmp/x" in rec.rows and "/walker-0/com/z" in rec.rows
    assert {"gait-0: walk", "ZMP x, m (plan and measured)", "CoM z, m (plan and measured)"} <= set(rec.names)
    assert ("/", "/walker-0/zmp/x") in rec.queries and ("/", "/gait-0/planned/zmp/x") in rec.queries
    assert rrd_tools.unresolved(rec) == []
