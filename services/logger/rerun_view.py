"""Rerun streamer: decoded Valet/Foxglove messages in, Rerun archetypes out (live viewer, server, .rrd).

Entity paths mirror keys (``common.keys.entity_path``: ``sim-0/camera/kinect/depth``).

- **Time.** Two timelines, one per time base: ``log_time`` (the Zenoh timestamp, every message)
  and ``sim_time`` (the message's own stamp: simulation time). Stamps of the wall-clock schemas
  (``common.messages.WALL_CLOCK_SCHEMAS``: status) go on ``log_time`` only.
- **Frames.** ``tf`` edges become Rerun's named transform frames (``<instance>/<frame_id>``); a
  message with a ``frame_id`` gets that frame (``CoordinateFrame``), so markers, clouds and scene
  shapes sit where the frame tree puts them; a tree's root (``sim-0/world``) is the 3D view's origin.
  A frame its own instance does not publish is the one instance's that does (perception's cloud and
  mask sit in their camera worker's frames).
- **Cameras.** A ``CameraCalibration`` on ``.../kinect/info`` is the ``Pinhole`` of the camera
  entity ``.../kinect``, from the camera's optical frame to its image plane, and the images below it
  (``.../kinect/rgb``, ``.../kinect/depth``) lie on that plane: the frustum and the image show in 3D.
  Colour goes into the .rrd as JPEG, depth as 16-bit millimetre PNG (lossless at a Kinect's
  precision); the MCAP keeps the raw messages.
- **Scene.** ``foxglove.SceneUpdate`` entities are drawn by ``rerun_scene``; an entity whose content
  did not change since it was last drawn is not logged again, and a mesh whose faces did not change
  logs only its new vertices.
- **Estimates.** A ``valet.ClothState`` lies under ``<estimator>/cloth_state/<source>`` (``source``: the camera
  worker its frame came from): a topology estimate as one plot entity per topology, grouped like that worker's
  true ``topology`` so the two can share a plot; a marker estimate as points in that worker's world frame; the
  variance as a plot; the latent point's recent path as a strip in 3-D (its first three dimensions) and 2-D
  (its first two). A malformed state is skipped whole, with one warning line per decade of skips.
- **Layout.** The blueprint is assembled from the configured view sections (``blueprint``) over the
  entities logged so far, and re-sent when what the sections see changes.
"""

from __future__ import annotations

import hashlib
import logging
import os
import subprocess
import sys
import urllib.parse
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
from google.protobuf.message import Message

from common import biped, keys
from common.messages import WALL_CLOCK_SCHEMAS, convert
from services.logger import blueprint, rerun_scene

_STATUS_SCALARS = ("received", "published", "errors", "queries", "received_per_s", "published_per_s")

# RawImage encodings -> how Rerun shows them
_IMAGE_KINDS = {"32FC1": "depth", "16UC1": "depth", "mono16": "depth", "rgb8": "rgb", "bgr8": "bgr"}

FILE_BATCHING = rr.ChunkBatcherConfig(flush_tick=1.0, flush_num_bytes=8 * 1024 * 1024)
"""chunking of a recording that only goes to an .rrd file"""
IMAGE_PLANE_M = 0.4
"""distance of the camera's image plane from its centre in the 3D view, metres"""
LAYOUT_SETTLE_NS = 1_000_000_000
"""the layout goes out once it has not changed for this long (log time, ns) after the first section showed
something: Rerun's web viewer keeps the first layout an .rrd holds, so the first one sent must be whole"""


LATENT_HISTORY = 500
"""latent points kept per (estimator, source) for the path, which is logged whole each frame (33 s at the camera's
15 Hz; scrubbing back shows the path as it was). Measured on a 240 s stream at 15 Hz: the path (3-D and 2-D) adds
0.9 MB to the .rrd at 500 points and 13 MB at 2,000"""
ESTIMATE_SUFFIX = " (estimate)"
"""added to an estimated topology coordinate's series name: in a plot beside the truth, the legend tells them apart"""
_ESTIMATE_RGB = [0, 200, 255]
"""estimated markers and the latent path (true markers are drawn in [255, 200, 0])"""
_POSES = ("topology", "markers")
_TRAIL_RADIUS = rr.Radius.ui_points(1.5)
_POINT_RADIUS = rr.Radius.ui_points(5.0)
"""the latent space has no unit: its path is drawn in screen points, whatever its scale"""

log = logging.getLogger("valet.rerun")


_POINT_RGB = {"zmp": [0, 220, 120], "com": [255, 120, 0]}
"""colour of a PointStamped by its topic's last segment (the measured ZMP, the CoM); others are white"""


class _Trail:
    """One source's last LATENT_HISTORY latent points (first three dimensions), for the strip; restarted when its
    time goes back (a new episode). Kept in a buffer twice that long, moved back when full, so the points are
    always one contiguous array (stacking a deque of 2,000 points costs 3 ms a frame)."""

    def __init__(self, dim: int, stamp_ns: int) -> None:
        self.dim = dim
        self.stamp_ns = stamp_ns
        self.cap = LATENT_HISTORY
        self._buf = np.zeros((2 * self.cap, 3), np.float32)
        self._end = 0

    def append(self, x: np.ndarray) -> None:
        if self._end == len(self._buf):
            self._buf[: self.cap - 1] = self._buf[self._end - self.cap + 1:]
            self._end = self.cap - 1
        self._buf[self._end] = x
        self._end += 1

    @property
    def points(self) -> np.ndarray:
        """(n, 3) the kept points, oldest first (a view: valid until the next append)."""
        return self._buf[max(0, self._end - self.cap): self._end]


_PNG_FAST = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]
"""zlib level 1 and the "up" row filter: on the dressing world's noisy depth about 3 ms and 28 KB a frame,
against 7 ms for OpenCV's default adaptive filters"""


def depth_png(arr: np.ndarray, metres_per_unit: float) -> bytes:
    """16-bit PNG of a depth image in millimetres (0 = invalid; NaN, negative and > 65.535 m become 0)."""
    if arr.dtype == np.uint16 and metres_per_unit == 1e-3:
        mm = arr
    else:
        mm_f = arr.astype(np.float32) * np.float32(metres_per_unit * 1000.0)
        np.rint(mm_f, out=mm_f)
        mm_f[~((mm_f > 0) & (mm_f <= 65535))] = 0  # NaN compares False: cleared too
        mm = mm_f.astype(np.uint16)
    ok, buf = cv2.imencode(".png", mm, _PNG_FAST)
    if not ok:
        raise ValueError("PNG encoding failed")
    return buf.tobytes()


def _stamp(msg: Message) -> int | None:
    """A message's simulation time: its stamp, or the first transform's / scene entity's timestamp."""
    t = convert.stamp_ns(msg)
    if t is not None:
        return t
    for repeated in ("transforms", "entities"):
        if repeated in msg.DESCRIPTOR.fields_by_name and len(getattr(msg, repeated)):
            return convert.stamp_ns(getattr(msg, repeated)[0])
    return None


def _segment(name: str) -> str:
    """A name usable as one entity-path part (Rerun splits at '/')."""
    return name.replace("/", "_") or "_"


def cloth_state_fault(msg) -> str:
    """Why a ``valet.ClothState`` cannot be shown ("" if it can)."""
    if msg.pose not in _POSES:
        return f"pose {msg.pose!r} is neither 'topology' nor 'markers'"
    n = len(msg.values)
    if n == 0:
        return "no values"
    if len(msg.names) != n:
        return f"{len(msg.names)} names for {n} values"
    if msg.pose == "markers" and n % 3:
        return f"{n} marker values are not (x, y, z) triples"
    for name, vals in (("values", msg.values), ("variance", [msg.variance]), ("latent", msg.latent)):
        bad = int((~np.isfinite(np.asarray(vals, np.float64))).sum())
        if bad:
            return f"{bad} of {len(vals)} {name} not finite"
    return ""


def _pad(x: np.ndarray, dim: int) -> np.ndarray:
    """The first ``dim`` entries of ``x``, zeros after its last."""
    out = np.zeros(dim, np.float32)
    out[: min(dim, len(x))] = x[:dim]
    return out


class RerunStreamer:
    """Logs messages to one Rerun recording with any of: a live viewer, a served viewer, an .rrd file."""

    def __init__(self, *, application_id: str = "valet", connect: str = "", serve: bool = False, web_port: int = 0,
                 grpc_port: int = 0, rrd_path: str = "", sections: tuple[str, ...] = (), jpeg_quality: int = 90,
                 compress_images: bool = True):
        # A file alone is read whole later: bigger chunks (1 s of rows) load faster in a viewer (6,900
        # chunks of the default episode at Rerun's 200 ms tick); a live viewer keeps the 200 ms latency.
        live = bool(connect or serve)
        self.rec = rr.RecordingStream(application_id, batcher_config=None if live else FILE_BATCHING)
        sinks: list = []
        if connect:
            sinks.append(rr.GrpcSink(connect))
        if rrd_path:
            sinks.append(rr.FileSink(rrd_path))
        self.serve_url = ""
        self.web_url = ""
        if serve:  # a server sink beside the file: serve_grpc(recording=) would replace the file sink
            server = rr.GrpcServerSink(bind_ip="127.0.0.1", port=grpc_port or 9876)
            self.serve_url = server.uri
            sinks.append(server)
            if web_port:
                rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=self.serve_url)
                self.web_url = f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(self.serve_url, safe='')}"
        if sinks:
            self.rec.set_sinks(*sinks)
        self.rrd_path = rrd_path
        self.jpeg_quality = int(jpeg_quality)
        self.compress_images = compress_images
        self.index = blueprint.EntityIndex()
        self.sections = blueprint.load_sections(sections)
        self.logged = 0
        self.skipped = 0
        self.blueprints_sent = 0
        self._layout: tuple | None = None
        self._pending: blueprint.Layout | None = None
        self._pending_since_ns = 0
        self._now_ns = 0
        self._framed: set[str] = set()
        self._frame_owners: dict[str, set[str]] = {}
        self._tf: dict[str, tuple] = {}
        self._pinholes: dict[str, tuple] = {}
        self._series: dict[str, list[str]] = {}
        self._scene: dict[str, bytes] = {}
        self._mesh_faces: dict[str, bytes] = {}
        self._trails: dict[str, _Trail] = {}
        self._curves: dict[str, list[float]] = {}
        self._styled: set[str] = set()
        self._faults: dict[str, int] = {}

    def shows(self, schema: str) -> bool:
        """Whether messages of ``schema`` (full name) have a Rerun view."""
        return hasattr(self, "_log_" + schema.replace(".", "_"))

    def log(self, key: str, msg: Message, *, log_time_ns: int) -> bool:
        """Log one message at its entity path; False if its type has no Rerun view (it is still in the MCAP)."""
        name = msg.DESCRIPTOR.full_name
        handler = getattr(self, "_log_" + name.replace(".", "_"), None)
        if handler is None:
            self.skipped += 1
            return False
        entity = keys.entity_path(key)
        self.rec.reset_time()
        self.rec.set_time("log_time", timestamp=np.datetime64(log_time_ns, "ns"))
        if name not in WALL_CLOCK_SCHEMAS:
            stamp = _stamp(msg)
            if stamp is not None:
                self.rec.set_time("sim_time", duration=np.timedelta64(stamp, "ns"))
        handler(entity, entity.split("/", 1)[0], msg)
        self.logged += 1
        self._now_ns = max(self._now_ns, log_time_ns)
        self.update_blueprint()
        return True

    # -- helpers
    def _put(self, path: str, archetype, kind: str, *, static: bool = False) -> None:
        self.rec.log(path, archetype, static=static)
        self.index.add(path, kind)

    def _own(self, inst: str, *frame_ids: str) -> None:
        for f in frame_ids:
            if f:
                self._frame_owners.setdefault(f, set()).add(inst)

    def _named(self, inst: str, frame_id: str) -> str:
        """Rerun's name of ``frame_id`` in a message of ``inst``: the instance's own frame, or, when the
        instance publishes no such frame, that of the one instance whose tree holds it (perception's cloud
        lies in its camera worker's optical frame)."""
        owners = self._frame_owners.get(frame_id, ())
        if inst in owners or len(owners) != 1:
            return f"{inst}/{frame_id}"
        return f"{next(iter(owners))}/{frame_id}"

    def _frame(self, path: str, frame: str) -> None:
        """Give entity ``path`` the named frame ``frame`` (once)."""
        if path in self._framed:
            return
        self._framed.add(path)
        self.rec.log(path, rr.CoordinateFrame(frame), static=True)

    def _scalars(self, entity: str, values: dict[str, float]) -> None:
        """Named values as plot series: ``a/b`` goes to entity ``<entity>/a`` as series ``b``; one log call per
        entity (a batch of N scalars costs what one does: 0.17 ms here, so 14 joints cost one call, not 14)."""
        groups: dict[str, tuple[list[str], list[float]]] = {}
        for k, v in values.items():
            head, _, leaf = k.rpartition("/")
            names, vals = groups.setdefault(f"{entity}/{head}" if head else entity, ([], []))
            names.append(leaf)
            vals.append(float(v))
        for path, (names, vals) in groups.items():
            if self._series.get(path) != names:
                self._series[path] = names
                self.rec.log(path, rr.SeriesLines(names=names), static=True)
            self._put(path, rr.Scalars(vals), "scalars")

    # -- Foxglove schemas
    def _log_foxglove_RawImage(self, entity: str, inst: str, msg) -> None:
        if msg.frame_id:
            self._frame(entity, f"{self._named(inst, msg.frame_id)}/image")
        arr = convert.image_array(msg)
        kind = _IMAGE_KINDS.get(msg.encoding)
        if not self.compress_images:
            if kind == "depth":
                self._put(entity, rr.DepthImage(arr, meter=1.0 / convert.DEPTH_SCALE_M[msg.encoding]), "depth")
            else:
                self._put(entity, rr.Image(arr[..., ::-1] if kind == "bgr" else arr), "image")
            return
        if kind == "depth":
            png = depth_png(arr, convert.DEPTH_SCALE_M[msg.encoding])
            self._put(entity, rr.EncodedDepthImage(png, media_type="image/png", meter=1000.0), "depth")
        elif kind in ("rgb", "bgr"):
            bgr = cv2.cvtColor(arr, cv2.COLOR_RGB2BGR) if kind == "rgb" else arr  # a [..., ::-1] view costs 2 ms more
            ok, jpg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if not ok:
                raise ValueError("JPEG encoding failed")
            self._put(entity, rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg"), "image")
        elif msg.encoding == "mono8":  # masks: a binary image is a few KB as PNG, 212 KB raw
            ok, png = cv2.imencode(".png", arr, _PNG_FAST)
            if not ok:
                raise ValueError("PNG encoding failed")
            self._put(entity, rr.EncodedImage(contents=png.tobytes(), media_type="image/png"), "image")
        else:
            self._put(entity, rr.Image(arr), "image")

    def _log_foxglove_CameraCalibration(self, entity: str, inst: str, msg) -> None:
        if len(msg.K) != 9:
            return
        camera = entity.rsplit("/", 1)[0] if entity.endswith("/info") else entity
        value = (tuple(msg.K), msg.width, msg.height, msg.frame_id)
        if self._pinholes.get(camera) == value:
            return
        self._pinholes[camera] = value
        self._own(inst, msg.frame_id)
        frames = {}
        if msg.frame_id:
            frames = {"parent_frame": f"{inst}/{msg.frame_id}", "child_frame": f"{inst}/{msg.frame_id}/image"}
        self._put(camera, rr.Pinhole(image_from_camera=convert.intrinsics(msg), resolution=[msg.width, msg.height],
                                     image_plane_distance=IMAGE_PLANE_M, **frames), "pinhole", static=True)

    def _log_foxglove_PointCloud(self, entity: str, inst: str, msg) -> None:
        if msg.frame_id:
            self._frame(entity, self._named(inst, msg.frame_id))
        self._put(entity, rr.Points3D(convert.cloud_points(msg), radii=0.005), "points")

    def _log_foxglove_FrameTransforms(self, entity: str, inst: str, msg) -> None:
        """One entity per child frame, logged when its pose changed (static edges are re-sent every frame;
        Rerun keeps the latest). Each row carries its relation (parent, child): Rerun 0.41 draws neither a
        batch of relations at one entity nor a static relation with temporal poses (both checked in the
        web viewer), so a moving link costs one full log call (about 0.5 ms here) per frame."""
        for t in msg.transforms:
            q, p = t.rotation, t.translation
            path = f"{entity}/{_segment(t.child_frame_id)}"
            value = (t.parent_frame_id, p.x, p.y, p.z, q.x, q.y, q.z, q.w)
            if self._tf.get(path) == value:
                continue
            self._tf[path] = value
            self._own(inst, t.parent_frame_id, t.child_frame_id)
            self._put(path, rr.Transform3D.from_fields(translation=value[1:4], quaternion=value[4:],
                                                       parent_frame=f"{inst}/{t.parent_frame_id}",
                                                       child_frame=f"{inst}/{t.child_frame_id}"), "transform")

    def _log_foxglove_SceneUpdate(self, entity: str, inst: str, msg) -> None:
        for d in msg.deletions:
            gone = entity if d.type == 1 else f"{entity}/{_segment(d.id)}"  # type 1: ALL
            self.rec.log(gone, rr.Clear(recursive=True))
            # a cleared entity is drawn whole again (its faces too), even if it comes back unchanged
            for cache in (self._scene, self._mesh_faces):
                for k in [k for k in cache if k == gone or k.startswith(gone + "/")]:
                    del cache[k]
        for e in msg.entities:
            path = f"{entity}/{_segment(e.id)}"
            if not any(kv.key == "kind" and kv.value == "dynamic" for kv in e.metadata):  # changes every frame: no digest
                bare = type(e)()
                bare.CopyFrom(e)
                bare.ClearField("timestamp")
                digest = hashlib.blake2b(bare.SerializeToString(deterministic=True), digest_size=16).digest()
                if self._scene.get(path) == digest:
                    continue
                self._scene[path] = digest
            shapes = rerun_scene.entity_shapes(e)
            frame = self._named(inst, e.frame_id) if e.frame_id else ""
            for part, archetype in shapes.parts.items():
                if frame:
                    self._frame(f"{path}/{part}", frame)
                self._put(f"{path}/{part}", archetype, part)
            if shapes.mesh_vertices is not None:
                self._mesh(f"{path}/mesh", frame, shapes)
            self.skipped += shapes.skipped

    def _mesh(self, path: str, frame: str, shapes: rerun_scene.EntityShapes) -> None:
        if frame:
            self._frame(path, frame)
        faces = hashlib.blake2b(shapes.mesh_faces.tobytes() + shapes.mesh_colors.tobytes(), digest_size=16).digest()
        if self._mesh_faces.get(path) == faces:
            self._put(path, rr.Mesh3D.from_fields(vertex_positions=shapes.mesh_vertices), "mesh")
            return
        self._mesh_faces[path] = faces
        self._put(path, rr.Mesh3D(vertex_positions=shapes.mesh_vertices, triangle_indices=shapes.mesh_faces,
                                  vertex_colors=shapes.mesh_colors), "mesh")

    def _log_foxglove_JointState(self, entity: str, inst: str, msg) -> None:
        self._scalars(entity, dict(zip(msg.name, msg.position)))

    def _log_foxglove_JointStates(self, entity: str, inst: str, msg) -> None:
        self._scalars(entity, {j.name: j.position for j in msg.joints})

    # -- Valet schemas
    def _log_valet_Status(self, entity: str, inst: str, msg) -> None:
        values = {f: float(getattr(msg, f)) for f in _STATUS_SCALARS}
        values.update(msg.metrics)
        self._scalars(entity, values)

    def _log_valet_Scalars(self, entity: str, inst: str, msg) -> None:
        self._scalars(entity, dict(msg.values))

    def _log_valet_TopologyState(self, entity: str, inst: str, msg) -> None:
        self._scalars(entity, dict(zip(msg.names, msg.values)))

    def _log_valet_MarkerSet(self, entity: str, inst: str, msg) -> None:
        if msg.frame_id:
            self._frame(entity, self._named(inst, msg.frame_id))
        pts = np.asarray(msg.positions, dtype=np.float64).reshape(-1, 3)
        vis = np.asarray(msg.visible, dtype=bool) if len(msg.visible) == len(pts) else np.ones(len(pts), bool)
        labels = [n for n, v in zip(msg.names, vis) if v] if len(msg.names) == len(pts) else None
        self._put(entity, rr.Points3D(pts[vis], labels=labels, radii=0.012, colors=[255, 200, 0], show_labels=False), "points")

    def _log_valet_ClothFeatures(self, entity: str, inst: str, msg) -> None:
        """The track box on the image plane of the camera it was seen by, the descriptors as bar charts,
        point counts and per-stage timings as plots."""
        if msg.frame_id:
            self._frame(f"{entity}/box", f"{self._named(inst, msg.frame_id)}/image")
        b = msg.box
        self._put(f"{entity}/box", rr.Boxes2D(mins=[[b.x, b.y]], sizes=[[b.width, b.height]],
                                             colors=[[0, 255, 0] if msg.tracking else [255, 80, 0]]), "boxes2d")
        if len(msg.esf):
            self._put(f"{entity}/esf", rr.BarChart(np.asarray(msg.esf, np.float32)), "barchart")
        if len(msg.vfh):
            self._put(f"{entity}/vfh", rr.BarChart(np.asarray(msg.vfh, np.float32)), "barchart")
        self._scalars(f"{entity}/points", {"raw": msg.raw_points, "inliers": msg.inlier_points, "voxels": msg.points})
        self._scalars(f"{entity}/timings_ms", dict(msg.timings_ms))

    def _log_valet_ClothState(self, entity: str, inst: str, msg) -> None:
        """Under ``<entity>/<source>``: the topology estimate as ``<topology>`` plots (series ``writhe (estimate)``,
        ...: the source's ``topology/<topology>`` with ESTIMATE_SUFFIX) or the marker estimate as ``markers`` in
        the source's world frame; ``variance``; ``latent`` (the path and its last point in the first three
        dimensions) and ``latent_2d`` (the first two: x_S with the default 2-D shared space)."""
        why = cloth_state_fault(msg)
        if why:
            self._skip_malformed(entity, msg, why)
            return
        base = f"{entity}/{_segment(msg.source)}"
        if msg.pose == "topology":
            self._scalars(base, {n + ESTIMATE_SUFFIX: v for n, v in zip(msg.names, msg.values)})
        else:
            path = f"{base}/markers"
            self._frame(path, self._named(msg.source or inst, "world"))
            labels = [n.rpartition("/")[0] or n for n in msg.names[::3]]
            self._put(path, rr.Points3D(np.asarray(msg.values, np.float64).reshape(-1, 3), labels=labels, radii=0.012,
                                        colors=_ESTIMATE_RGB, show_labels=False), "points")
        self._scalars(f"{base}/variance", {"variance": msg.variance})
        if len(msg.latent):
            self._latent_trail(base, np.asarray(msg.latent, np.float64), msg.stamp_ns)

    def _log_valet_LearningProgress(self, entity: str, inst: str, msg) -> None:
        """Under ``<entity>/<run>``: ``reward`` (best so far, the iteration's mean, best and elite mean) and
        ``rate`` plots on the ``rollouts`` timeline (the stamp is the wall clock: the run is not in simulation
        time), and ``curve``, the best reward by iteration as a static bar chart, which every timeline shows."""
        base = f"{entity}/{_segment(msg.run or 'run')}"
        self.rec.set_time("rollouts", sequence=int(msg.rollouts))
        self._scalars(base, {"reward/best_so_far": msg.best_so_far, "reward/iteration_mean": msg.reward_mean,
                             "reward/iteration_best": msg.reward_best, "reward/elite_mean": msg.reward_elite,
                             "rate/rollouts_per_s": msg.rollouts_per_s})
        curve = self._curves.setdefault(base, [])
        if msg.iteration < 1 or msg.iteration > len(curve) + 1:
            curve.clear()  # a new run under the same name, or a resumed one seen from its middle
        del curve[max(0, msg.iteration - 1):]
        curve.append(float(msg.best_so_far))
        self._put(f"{base}/curve", rr.BarChart(np.asarray(curve, np.float64)), "barchart", static=True)

    def _log_valet_PointStamped(self, entity: str, inst: str, msg) -> None:
        """The point (the walking world's CoM, its measured ZMP) as ``<entity>/point`` in its frame, and its
        coordinates as plots ``<entity>/x``, ``/y``, ``/z`` (series ``measured``, beside a plan's); an undefined point (``valid`` false: no foot on the ground) is
        not drawn and leaves a gap in the plots."""
        if not msg.valid:
            return
        path = f"{entity}/point"
        if msg.frame_id:
            self._frame(path, self._named(inst, msg.frame_id))
        self._put(path, rr.Points3D([[msg.x, msg.y, msg.z]], radii=0.008, colors=_POINT_RGB.get(entity.rpartition("/")[2],
                                                                                                 [255, 255, 255])), "points")
        self._scalars(entity, {"x/measured": msg.x, "y/measured": msg.y, "z/measured": msg.z})

    def _log_valet_WalkReport(self, entity: str, inst: str, msg) -> None:
        """The walk's figures as plots under ``<entity>`` (on ``log_time``: a report is stamped with the wall clock)
        and its plan once more under ``<gait>/planned``, now in the frame of the worker that walked it."""
        self._scalars(entity, {"speed/measured": msg.speed, "speed/planned": msg.speed_planned,
                               "landing_error": msg.landing_error, "yaw_drift_deg": msg.yaw_drift_deg,
                               "cop_in_support": msg.cop_in_support, "zmp_rms": msg.zmp_rms})
        if msg.plan.samples and msg.worker:
            base = f"{entity.rpartition('/')[0]}/{keys.Topic.PLANNED}"
            self._log_valet_GaitPlan(base, inst, msg.plan, frame=f"{msg.worker}/{msg.plan.frame_id or 'world'}",
                                     series=False)

    def _log_valet_GaitPlan(self, entity: str, inst: str, msg, frame: str | None = None, series: bool = True) -> None:
        """A plan in its frame (``frame_id``: the walking world's, once a worker published it; ``frame`` overrides),
        static (the latest plan replaces the last): ``footsteps`` (the soles' rectangles), ``com`` (the CoM's path) and ``zmp_ref`` (the reference ZMP's path on the ground);
        and on the ``sim_time`` timeline (the plan's own time from 0, as the walk's episode) ``zmp/x`` and
        ``zmp/y`` (the reference and the planned CoM's ZMP) and ``com/x``, ``com/y``, ``com/z`` (planned), to plot
        beside a worker's measured ``zmp/x``, ``com/x``, ... (``services.gait.view``)."""
        n = int(msg.samples)
        if n < 1 or len(msg.com) != 3 * n or len(msg.zmp_ref) != 2 * n or len(msg.zmp) != 2 * n or len(msg.t) != n \
                or len(msg.footsteps) % 3:
            self._skip_malformed(entity, msg, f"arrays do not match its {n} samples")
            return
        if frame is None and msg.frame_id:
            owners = self._frame_owners.get(msg.frame_id, set())
            # the walking world's frame is its worker's; before the worker published it, it is not known yet
            # (a frame of the planner's own would be a second root, and the view would show neither)
            frame = f"{next(iter(owners))}/{msg.frame_id}" if len(owners) == 1 else None
        if frame is not None:
            for leaf in ("footsteps", "com", "zmp_ref"):
                path = f"{entity}/{leaf}"
                self._framed.add(path)
                self.rec.log(path, rr.CoordinateFrame(frame), static=True)
        steps = np.asarray(msg.footsteps, np.float64).reshape(-1, 3)
        half = np.array(biped.FOOT_SIZE) * [1.0, 1.0, 0.2]
        self._put(f"{entity}/footsteps", rr.Boxes3D(
            centers=np.c_[steps[:, :2], np.full(len(steps), half[2])], half_sizes=np.tile(half, (len(steps), 1)),
            rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=float(y)) for y in steps[:, 2]],
            colors=[80, 160, 255], labels=[str(i) for i in range(len(steps))], show_labels=False), "boxes3d", static=True)
        com = np.asarray(msg.com, np.float64).reshape(n, 3)
        ref = np.asarray(msg.zmp_ref, np.float64).reshape(n, 2)
        zmp = np.asarray(msg.zmp, np.float64).reshape(n, 2)
        self._put(f"{entity}/com", rr.LineStrips3D([com], colors=[255, 120, 0], radii=0.002), "strips3d", static=True)
        self._put(f"{entity}/zmp_ref", rr.LineStrips3D([np.c_[ref, np.full(n, 0.001)]], colors=_POINT_RGB["zmp"],
                                                         radii=0.0015), "strips3d", static=True)
        if not series:
            return
        # integer nanoseconds: Rerun truncates float seconds (2.05 s became 2.049999999 s)
        t = rr.TimeColumn("sim_time", duration=np.rint(np.asarray(msg.t, np.float64) * 1e9).astype("timedelta64[ns]"))
        for path, names, values in [(f"{entity}/zmp/{a}", ["reference", "planned CoM's"], np.c_[ref[:, i], zmp[:, i]])
                                    for i, a in enumerate("xy")] + [(f"{entity}/com/{a}", ["planned"], com[:, i:i + 1])
                                                                    for i, a in enumerate("xyz")]:
            self.rec.log(path, rr.SeriesLines(names=names), static=True)
            self.rec.send_columns(path, indexes=[t], columns=rr.Scalars.columns(
                scalars=values.ravel()).partition([len(names)] * n))
            self.index.add(path, "scalars")

    def _latent_trail(self, base: str, x: np.ndarray, stamp_ns: int) -> None:
        """The path and, at its end, the point: one entity and one log call for each of 3-D and 2-D (their colour
        and size once, static: converting a colour costs about what logging the scalars does)."""
        trail = self._trails.get(base)
        if trail is None or stamp_ns < trail.stamp_ns or len(x) != trail.dim:
            trail = self._trails[base] = _Trail(dim=len(x), stamp_ns=stamp_ns)
            for path, strip, point in ((f"{base}/latent", rr.LineStrips3D, rr.Points3D),
                                       (f"{base}/latent_2d", rr.LineStrips2D, rr.Points2D)):
                if path not in self._styled:
                    self._styled.add(path)
                    self.rec.log(path, strip.from_fields(colors=_ESTIMATE_RGB, radii=_TRAIL_RADIUS),
                                 point.from_fields(colors=_ESTIMATE_RGB, radii=_POINT_RADIUS), static=True)
        trail.stamp_ns = stamp_ns
        trail.append(_pad(x, 3))
        pts = trail.points.copy()  # Rerun may hold the array until its batch is flushed; the buffer moves on
        self.rec.log(f"{base}/latent", rr.LineStrips3D.from_fields(strips=[pts]), rr.Points3D.from_fields(positions=pts[-1:]))
        self.index.add(f"{base}/latent", "strips3d")
        if len(x) >= 2:
            self.rec.log(f"{base}/latent_2d", rr.LineStrips2D.from_fields(strips=[pts[:, :2]]),
                         rr.Points2D.from_fields(positions=pts[-1:, :2]))
            self.index.add(f"{base}/latent_2d", "strips2d")

    def _skip_malformed(self, entity: str, msg, why: str) -> None:
        """Count a message that cannot be shown; warn at the 1st, 10th, 100th, ... of an entity (a broken
        stream at 15 Hz would otherwise write 15 lines a second)."""
        self.skipped += 1
        n = self._faults[entity] = self._faults.get(entity, 0) + 1
        if str(n).rstrip("0") == "1":
            log.warning("rerun: skipped %s at %s (stamp %d ns): %s (%d skipped there so far)",
                        msg.DESCRIPTOR.full_name, entity, convert.stamp_ns(msg) or 0, why, n)

    # -- layout
    def update_blueprint(self, *, force: bool = False) -> bool:
        """Send the layout once it is whole: the first section shows something and nothing changed for
        LAYOUT_SETTLE_NS; ``force`` (at close) sends a layout that changed since. True if one was sent."""
        if not self.sections:
            return False
        if self.index.changed:
            self.index.changed = False
            layout = blueprint.build(self.index, self.sections)
            if layout is not None and (self._pending is None or layout.signature != self._pending.signature):
                self._pending, self._pending_since_ns = layout, self._now_ns
        p = self._pending
        if p is None or p.signature == self._layout:
            return False
        settled = p.leading and self._now_ns - self._pending_since_ns >= LAYOUT_SETTLE_NS
        if not (settled or force):
            return False
        self._layout = p.signature
        self.rec.send_blueprint(p.blueprint, make_active=True, make_default=True)
        self.blueprints_sent += 1
        return True

    def close(self) -> str:
        """Send what is left, close the sinks, and compact the .rrd; returns a line on the compaction."""
        self.update_blueprint(force=True)
        self.rec.flush()
        self.rec.disconnect()
        return optimize_rrd(self.rrd_path) if self.rrd_path else ""


def optimize_rrd(path: str, timeout_s: float = 300.0) -> str:
    """Rewrite an .rrd with its chunks compacted (``rerun rrd optimize``), in place; a line saying how it went.

    The logger's chunks follow its 1 s batching; compacted, the default episode goes from 1,351 chunks
    (7.8 MB) to 93 (5.5 MB), and the web viewer takes it in about twice as fast. A failure leaves the
    file as it was (it is a complete recording either way)."""
    src = Path(path)
    tmp = src.with_suffix(".optimizing.rrd")
    try:
        r = subprocess.run([sys.executable, "-m", "rerun", "rrd", "optimize", str(src), "-o", str(tmp)],
                           capture_output=True, text=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired) as exc:
        tmp.unlink(missing_ok=True)
        return f"rrd optimize failed ({type(exc).__name__}): kept {src.name} as written"
    if r.returncode != 0 or not tmp.exists():
        tmp.unlink(missing_ok=True)
        last = (r.stderr.strip().splitlines() or ["no output"])[-1]
        return f"rrd optimize failed (exit {r.returncode}: {last}): kept {src.name} as written"
    before = src.stat().st_size
    os.replace(tmp, src)
    return f"compacted {src.name}: {before / 1e6:.1f} -> {src.stat().st_size / 1e6:.1f} MB"
