"""Hostile-input fuzzer: a live Valet system in; per-target tallies of replies, rejections, hangs and crashes out.

``python -m tests.fuzz --connect tcp/127.0.0.1:PORT --messages 10000`` finds the live services through their
liveliness tokens and their subscribed keys and queryables in ``deploy/graph.toml``, then sends each target
cases drawn from a seeded numpy RNG: random bytes, a valid message truncated or bit-flipped, another schema
(with its own encoding and with the target's), a wrong or missing encoding, NaN and inf in float fields, wrong
array shapes (a depth image shorter than width x height, a joint vector of the wrong length), an empty payload,
a 64 MiB payload (a few, they are expensive) and out-of-range parameters. Queries wait for their reply, bounded;
samples are put with congestion control BLOCK, so none is dropped on the way. After every burst each service
must answer ``ping`` with its pid unchanged (no hang, no crash); at the end each one's status must count at
least the rejections it owes: every error reply it gave, every put that no receiver of its kind may accept.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import tyro
import zenoh
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message

from common import keys, messages
from common.bus import with_timeout
from common.errors import ValidationError
from common.messages import convert, core_pb2, estimator_pb2, gait_pb2, learner_pb2, perception_pb2, sim_pb2
from common.service import DEFAULT_MAX_PAYLOAD
from common.transport import TransportConfig, open_session
from common.validation import check_finite
from deploy import graph

FUZZ_INSTANCE = "fuzz-0"
"""instance the fuzzer's samples claim to come from (``<ns>/simulator/fuzz-0/camera/kinect/depth``)"""
FOREIGN_TOPIC = "fuzz/fuzz-0/blob"
"""the key, below the namespace, that stands for every key of a catch-all input (``**``: the logger)"""
HUGE_BYTES = 64 * 1024 * 1024
"""size of the oversized payloads; services refuse anything above ``DEFAULT_MAX_PAYLOAD`` (32 MiB)"""
IMAGE_W, IMAGE_H = 32, 24
"""pixels of the fuzzer's camera frames (small: a frame that passes costs the pipeline little)"""
_FLOATS = (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT)


# ------------------------------------------------------------------ valid seeds
@dataclass(frozen=True)
class WorldShape:
    """What a simulator serves, from its ``info`` reply: the seeds of its queries are built from it."""

    world: str
    actions: int
    low: tuple[float, ...]
    high: tuple[float, ...]


def _mid(shape: WorldShape) -> list[float]:
    if len(shape.low) == shape.actions and len(shape.high) == shape.actions:
        return [(lo + hi) / 2 for lo, hi in zip(shape.low, shape.high)]
    return [0.0] * shape.actions


def _trajectory(shape: WorldShape, steps: int) -> sim_pb2.Trajectory:
    return sim_pb2.Trajectory(dof=shape.actions, positions=_mid(shape) * steps)


CHEAP_PARAMS = {"cloth": 0.0}
"""world parameters of the fuzzer's valid rollouts and resets (the dressing world without its cloth: milliseconds)"""


def request_seeds(shape: WorldShape) -> dict[tuple[str, str], Message]:
    """A valid request of every queryable of the graph (but ``ping``), by (service, queryable)."""
    t = keys.Topic
    return {
        ("simulator", t.ROLLOUT): sim_pb2.RolloutRequest(world=shape.world, seed=1, params=CHEAP_PARAMS,
                                                         trajectory=_trajectory(shape, 3), episode_id="fuzz"),
        ("simulator", t.RESET): sim_pb2.ResetRequest(world=shape.world, seed=1, params=CHEAP_PARAMS),
        ("simulator", t.STEP): sim_pb2.StepRequest(action=_mid(shape)),
        ("simulator", t.INFO): sim_pb2.InfoRequest(),
        ("perception", t.CALIBRATE): perception_pb2.CalibrateRequest(
            source=FUZZ_INSTANCE, box=perception_pb2.PixelBox(x=4, y=4, width=8, height=8)),
        ("estimator", t.INFER): estimator_pb2.InferRequest(kind="esf", features=[1.0 / 640] * 640),
        ("estimator", t.TRAIN): estimator_pb2.TrainRequest(recordings=["/nonexistent/fuzz.mcap"], iterations=1),
        ("learner", t.TRAIN): learner_pb2.PolicyTrainRequest(algorithm="cem", space="joint", reward="via_points", budget=4,
                                                             population=2, elites=1, workers=1, seed=1),
        ("learner", t.STATUS): learner_pb2.LearnerStatusRequest(),
        ("logger", t.CONTROL): core_pb2.LoggerControl(command="status"),
        ("gait", t.PLAN): gait_pb2.WalkRequest(steps=2, joints=False),
        ("gait", t.WALK): gait_pb2.WalkRequest(steps=2),
    }


def out_of_range(shape: WorldShape) -> dict[tuple[str, str], list[Message]]:
    """Well-formed requests that ask for what no service may do: each must get an error reply, in bounded time."""
    t = keys.Topic
    traj = _trajectory(shape, 3)
    w = shape.world
    return {
        ("simulator", t.ROLLOUT): [
            sim_pb2.RolloutRequest(world="atlantis", trajectory=traj),
            sim_pb2.RolloutRequest(world=w, trajectory=sim_pb2.Trajectory(dof=shape.actions + 1, positions=[0.0] * 9)),
            sim_pb2.RolloutRequest(world=w, trajectory=sim_pb2.Trajectory(dof=shape.actions,
                                                                         positions=[0.0] * (shape.actions + 1))),
            sim_pb2.RolloutRequest(world=w, trajectory=sim_pb2.Trajectory(dof=shape.actions, dt_ns=1)),
            sim_pb2.RolloutRequest(world=w, trajectory=_trajectory(shape, 100_001)),
            sim_pb2.RolloutRequest(world=w, trajectory=traj, params={"no_such_parameter": 1.0}),
            sim_pb2.RolloutRequest(world=w, trajectory=traj, params={**CHEAP_PARAMS, "timestep_s": 1e-9}),
            sim_pb2.RolloutRequest(world=w, trajectory=traj, params={**CHEAP_PARAMS, "control_dt_s": 1e6}),
            sim_pb2.RolloutRequest(world=w, trajectory=traj, params={"cloth": 0.5}),
            sim_pb2.RolloutRequest(world=w, trajectory=traj, demonstration=True),
            sim_pb2.RolloutRequest(world=w, policy=sim_pb2.NetworkPolicy(epsilon=[2.0], segment_steps=0)),
        ],
        ("simulator", t.RESET): [
            sim_pb2.ResetRequest(world="atlantis"),
            sim_pb2.ResetRequest(world=w, params={**CHEAP_PARAMS, "settle_s": 5.0, "timestep_s": 1e-9}),
            sim_pb2.ResetRequest(world=w, params={"shoulder_inclination_deg": 1e300}),
            sim_pb2.ResetRequest(world=w, params={"reward_weights.nothing": 1.0}),
        ],
        ("simulator", t.STEP): [
            sim_pb2.StepRequest(action=[0.0] * (shape.actions + 3)),
            sim_pb2.StepRequest(action=[1e300] * shape.actions),
            sim_pb2.StepRequest(),
        ],
        ("perception", t.CALIBRATE): [
            perception_pb2.CalibrateRequest(source="nobody"),
            perception_pb2.CalibrateRequest(source=FUZZ_INSTANCE,
                                            box=perception_pb2.PixelBox(x=-50, y=-50, width=10, height=10)),
            perception_pb2.CalibrateRequest(source=FUZZ_INSTANCE,
                                            box=perception_pb2.PixelBox(x=0, y=0, width=2**31 - 1, height=2**31 - 1)),
        ],
        ("estimator", t.INFER): [
            estimator_pb2.InferRequest(kind="esf", features=[0.1] * 5),
            estimator_pb2.InferRequest(kind="vfh", features=[0.1] * 640),
            estimator_pb2.InferRequest(kind="esf", features=[0.0] * 1_000_000),
            estimator_pb2.InferRequest(kind="", features=[]),
        ],
        ("estimator", t.TRAIN): [
            estimator_pb2.TrainRequest(),
            estimator_pb2.TrainRequest(recordings=["/nonexistent/a.mcap"], kind="sift", pose="everything"),
            estimator_pb2.TrainRequest(recordings=["/dev/null"], iterations=2**32 - 1),
        ],
        ("learner", t.TRAIN): [
            learner_pb2.PolicyTrainRequest(budget=-5),
            learner_pb2.PolicyTrainRequest(algorithm="genetic"),
            learner_pb2.PolicyTrainRequest(space="joint", budget=2**62, population=2**31),
            learner_pb2.PolicyTrainRequest(workers=100_000),
            learner_pb2.PolicyTrainRequest(target_posture_deg=1e9),
            learner_pb2.PolicyTrainRequest(space="pca", demo_postures_deg=[10.0]),
            learner_pb2.PolicyTrainRequest(latent_dim=1000),
            learner_pb2.PolicyTrainRequest(elites=50, population=2),
        ],
        ("logger", t.CONTROL): [core_pb2.LoggerControl(command="format-disk"),
                                core_pb2.LoggerControl(command="x" * 100_000)],
        ("gait", t.PLAN): [
            gait_pb2.WalkRequest(steps=0),
            gait_pb2.WalkRequest(steps=2**31 - 1),
            gait_pb2.WalkRequest(period=-0.5),
            gait_pb2.WalkRequest(footsteps=[0.0] * 7),
            gait_pb2.WalkRequest(method="teleport"),
            gait_pb2.WalkRequest(steps=1000, period=10.0, dt=1e-5, joints=True),
        ],
        ("gait", t.WALK): [gait_pb2.WalkRequest(joints=False), gait_pb2.WalkRequest(replan=True)],
    }


def _depth(stamp_ns: int, rng: np.random.Generator) -> RawImage:
    d = rng.uniform(0.5, 2.0, (IMAGE_H, IMAGE_W)).astype(np.float32)
    return convert.image_message(d, encoding="32FC1", frame_id="fuzz_optical", stamp_ns=stamp_ns)


def _rgb(stamp_ns: int, rng: np.random.Generator) -> RawImage:
    return convert.image_message(rng.integers(0, 256, (IMAGE_H, IMAGE_W, 3), dtype=np.uint8), encoding="rgb8",
                                 frame_id="fuzz_optical", stamp_ns=stamp_ns)


def _info(stamp_ns: int, rng: np.random.Generator) -> CameraCalibration:
    K = np.array([[30.0, 0, IMAGE_W / 2], [0, 30.0, IMAGE_H / 2], [0, 0, 1]])
    return convert.calibration(K, IMAGE_W, IMAGE_H, frame_id="fuzz_optical", stamp_ns=stamp_ns)


def _features(stamp_ns: int, rng: np.random.Generator) -> perception_pb2.ClothFeatures:
    esf = rng.dirichlet(np.ones(640)).astype(np.float32)
    return perception_pb2.ClothFeatures(stamp_ns=stamp_ns, source=FUZZ_INSTANCE, esf=esf.tolist(), points=500)


def _blob(stamp_ns: int, rng: np.random.Generator) -> core_pb2.Blob:
    return core_pb2.Blob(stamp_ns=stamp_ns, seq=int(rng.integers(1 << 30)), data=rng.bytes(64))


STREAM_SEEDS: dict[str, Callable[[int, np.random.Generator], Message]] = {
    keys.Topic.CAMERA_DEPTH: _depth,
    keys.Topic.CAMERA_RGB: _rgb,
    keys.Topic.CAMERA_INFO: _info,
    keys.Topic.FEATURES: _features,
    FOREIGN_TOPIC: _blob,
}
"""a valid sample of each stream a service subscribes to, by topic (``FOREIGN_TOPIC``: any key)"""

FRAME_PARTS = (keys.Topic.CAMERA_DEPTH, keys.Topic.CAMERA_RGB, keys.Topic.CAMERA_INFO)
"""the streams perception joins into one frame by stamp: a wrong-shape frame is sent whole"""

OTHER_SCHEMAS: tuple[Message, ...] = (
    core_pb2.Status(service="fuzz", instance=FUZZ_INSTANCE, errors=3),
    sim_pb2.StepRequest(action=[0.25, 0.5]),
    perception_pb2.PixelBox(x=1, y=2, width=3, height=4),
    core_pb2.ErrorReply(code="decode", message="not me"),
    RawImage(width=2, height=2, encoding="mono8", data=b"\x00" * 4),
)
"""valid messages of assorted schemas: a target gets one that is not its own"""

BAD_ENCODINGS = ("", "text/plain", "application/json", messages.PROTOBUF_ENCODING, "application/protobuf;evil.Unknown",
                 "application/protobuf;valet." + "X" * 200)
"""encodings no service takes (Zenoh itself refuses to send a schema over 255 bytes: its sender panics)"""


# ------------------------------------------------------------------ targets and cases
@dataclass(frozen=True)
class Receiver:
    """One instance a put reaches; ``strict``: its input takes one schema (a recorder's catch-all takes any)."""

    service: str
    instance: str
    strict: bool

    @property
    def name(self) -> str:
        return f"{self.service}/{self.instance}"


@dataclass(frozen=True)
class Target:
    """A queryable of one instance (``query``) or a key some inputs subscribe to (``put``)."""

    kind: str
    key: str
    schema: type[Message] | None
    name: str
    """``simulator/sim-0/rollout`` or ``put simulator/fuzz-0/camera/kinect/depth``"""
    service: str = ""
    """the service a query goes to (its seeds are looked up by service and ``topic``)"""
    owner: str = ""
    """the instance a query goes to (``simulator/sim-0``)"""
    topic: str = ""
    """the queryable's name, or the topic of the stream a put imitates"""
    receivers: tuple[Receiver, ...] = ()


@dataclass
class Case:
    """One message for one target. ``reject``: who must refuse it (``all`` receivers; ``strict`` ones; the
    ``handler`` of the target's own kind of receiver, e.g. perception for a frame of the wrong shape; or nobody)."""

    label: str
    payload: bytes | None
    encoding: str
    reject: str = ""
    before: list[tuple[str, bytes, str]] = field(default_factory=list)
    """puts sent first (the other parts of a frame)"""
    key: str = ""
    """where the payload goes when not to the target's own key (a frame's depth, whichever camera stream drew it)"""


def _with_nonfinite(msg: Message, value: float) -> Message | None:
    """A copy of ``msg`` with its first float field (searched depth first) set to ``value``; None when it has none."""
    out = type(msg)()
    out.CopyFrom(msg)

    def poison(m: Message) -> bool:
        for fd in m.DESCRIPTOR.fields:
            if fd.type in _FLOATS:
                if fd.is_repeated:
                    getattr(m, fd.name).append(value)
                else:
                    setattr(m, fd.name, value)
                return True
            if fd.type == FieldDescriptor.TYPE_MESSAGE:
                if fd.message_type.GetOptions().map_entry:
                    if fd.message_type.fields_by_name["value"].type in _FLOATS:
                        getattr(m, fd.name)["fuzz"] = value
                        return True
                    continue
                if fd.is_repeated:
                    items = getattr(m, fd.name)
                    if len(items) and poison(items[0]):
                        return True
                elif m.HasField(fd.name) and poison(getattr(m, fd.name)):
                    return True
        return False

    return out if poison(out) else None


def _refused(payload: bytes, encoding: str, schema: type[Message] | None) -> str:
    """``all`` when no receiver may accept ``payload`` as ``encoding`` (the wire's rules, read here without the
    service base: size, a known encoding, a payload that parses, finite floats); ``strict`` when it is another
    schema than the target's (a recorder takes it, a typed input not); else ``""``."""
    cls = messages.BY_ENCODING.get(encoding)
    if cls is None or len(payload) > DEFAULT_MAX_PAYLOAD:
        return "all"
    try:
        msg = cls.FromString(payload)
    except Exception:
        return "all"
    try:
        check_finite(msg)
    except ValidationError:
        return "all"
    return "strict" if schema is not None and cls is not schema else ""


class CaseMaker:
    """Draws cases for a target from a seeded RNG; a few 64 MiB payloads overall (``huge``)."""

    def __init__(self, rng: np.random.Generator, seeds: dict[tuple[str, str], Message],
                 ranges: dict[tuple[str, str], list[Message]], *, huge: int):
        self.rng = rng
        self.seeds = seeds
        self.ranges = ranges
        self.huge_left = huge
        self._stamp = 1_000_000_000
        self._huge = bytes(HUGE_BYTES)

    def stamp(self) -> int:
        self._stamp += 1_000_000
        return self._stamp

    def seed(self, t: Target) -> Message | None:
        if t.kind == "put":
            builder = STREAM_SEEDS.get(t.topic)
            return None if builder is None else builder(self.stamp(), self.rng)
        return self.seeds.get((t.service, t.topic))

    def labels(self, t: Target) -> list[str]:
        out = ["valid", "random", "truncated", "bitflip", "schema", "schema-as-own", "encoding", "nan", "empty", "range"]
        if t.kind == "query":
            out.append("no-payload")
        if t.kind == "put" and (t.topic in FRAME_PARTS or t.topic == keys.Topic.FEATURES):
            out.append("shape")
        return out

    def make(self, t: Target, label: str) -> Case | None:
        rng = self.rng
        seed = self.seed(t)
        own = messages.encoding_of(t.schema) if t.schema is not None else messages.PROTOBUF_ENCODING + ";valet.Blob"
        body = b"" if seed is None else seed.SerializeToString()
        if self.huge_left > 0 and rng.random() < 0.02:
            self.huge_left -= 1
            return Case("huge", self._huge, own, "all")
        if label == "valid" and seed is not None:  # between the hostile ones: the services must go on serving
            return Case(label, body, own)
        if label == "random":
            p = rng.bytes(int(rng.integers(1, 2048)))
            return Case(label, p, own, _refused(p, own, t.schema))
        if label == "truncated" and len(body) > 1:
            p = body[: int(rng.integers(1, len(body)))]
            return Case(label, p, own, _refused(p, own, t.schema))
        if label == "bitflip" and body:
            b = bytearray(body)
            for i in rng.integers(0, len(b), int(rng.integers(1, 9))):
                b[i] ^= 1 << int(rng.integers(8))
            return Case(label, bytes(b), own, _refused(bytes(b), own, t.schema))
        if label in ("schema", "schema-as-own"):
            others = [m for m in OTHER_SCHEMAS if t.schema is None or type(m) is not t.schema]
            other = others[int(rng.integers(len(others)))]
            p, enc = messages.encode(other)
            if label == "schema-as-own":
                enc = own
            return Case(label, p, enc, _refused(p, enc, t.schema))
        if label == "encoding":
            return Case(label, body, BAD_ENCODINGS[int(rng.integers(len(BAD_ENCODINGS)))], "all")
        if label == "nan" and seed is not None:
            bad = _with_nonfinite(seed, float(rng.choice([math.nan, math.inf, -math.inf])))
            if bad is not None:
                return Case(label, bad.SerializeToString(), own, "all")
            if t.topic == keys.Topic.CAMERA_DEPTH:  # non-finite pixels: no field to refuse, the pipeline must cope
                return self._frame(label, lambda d: _nonfinite_depth(d, rng), "")
            return None
        if label == "empty":
            return Case(label, b"", own, _refused(b"", own, t.schema))
        if label == "no-payload":
            return Case(label, None, own, "all")
        if label == "range":
            if t.kind == "put":
                return self._range_put(t)
            options = self.ranges.get((t.service, t.topic), [])
            if not options:
                return None
            return Case(label, options[int(rng.integers(len(options)))].SerializeToString(), own, "")
        if label == "shape":
            return self._shape(t)
        return None

    def _frame(self, label: str, spoil: Callable[[dict[str, Message]], None], reject: str) -> Case:
        """A whole frame (depth, rgb, info of one stamp) with ``spoil`` applied to its parts."""
        s = self.stamp()
        parts = {topic: STREAM_SEEDS[topic](s, self.rng) for topic in FRAME_PARTS}
        spoil(parts)
        enc = {topic: messages.encoding_of(m) for topic, m in parts.items()}
        key = lambda topic: keys.stream("simulator", FUZZ_INSTANCE, topic)  # noqa: E731
        before = [(key(topic), parts[topic].SerializeToString(), enc[topic]) for topic in FRAME_PARTS[1:]]
        depth = parts[FRAME_PARTS[0]]
        return Case(label, depth.SerializeToString(), messages.encoding_of(depth), reject, before, key(FRAME_PARTS[0]))

    def _shape(self, t: Target) -> Case:
        rng = self.rng
        if t.topic == keys.Topic.FEATURES:
            f = _features(self.stamp(), rng)
            del f.esf[int(rng.integers(1, 640)):]
            return Case("shape", f.SerializeToString(), messages.encoding_of(f), "handler")
        which = int(rng.integers(4))

        def spoil(parts: dict[str, Message]) -> None:
            depth, rgb, info = (parts[p] for p in FRAME_PARTS)
            if which == 0:
                depth.data = depth.data[: len(depth.data) // 2]  # half the rows' bytes
            elif which == 1:
                depth.width, depth.height = 2**32 - 1, 2**32 - 1
            elif which == 2:
                del info.K[-1]  # 8 values
            else:
                half = np.zeros((IMAGE_H // 2, IMAGE_W, 3), np.uint8)  # rgb of another size than depth
                rgb.CopyFrom(convert.image_message(half, stamp_ns=convert.stamp_ns(rgb)))

        return self._frame("shape", spoil, "handler")

    def _range_put(self, t: Target) -> Case | None:
        """Values out of any sensor's range on a stream: absurd sizes, an unknown image encoding, a zero focal length."""
        if t.topic not in FRAME_PARTS:
            return None
        which = int(self.rng.integers(3))

        def spoil(parts: dict[str, Message]) -> None:
            depth, _rgb, info = (parts[p] for p in FRAME_PARTS)
            if which == 0:
                depth.encoding = "64FC9"
            elif which == 1:
                info.K[0] = 0.0
            else:
                depth.step = 2**32 - 1

        return self._frame("range", spoil, "handler")


def _nonfinite_depth(parts: dict[str, Message], rng: np.random.Generator) -> None:
    depth = parts[FRAME_PARTS[0]]
    d = convert.image_array(depth).copy()
    d[rng.random(d.shape) < 0.3] = rng.choice([np.nan, np.inf, -np.inf])
    depth.data = d.tobytes()


# ------------------------------------------------------------------ discovery
def live_instances(session: zenoh.Session, ns: str) -> list[tuple[str, str]]:
    """(service, instance) of every liveliness token under ``ns`` of a service of the graph (not the router's)."""
    found = set()
    services = graph.services()
    for r in session.liveliness().get(keys.any_alive(ns=ns), timeout=3.0):
        if r.ok is not None:
            p = keys.parse(str(r.ok.key_expr))
            if p.service in services:
                found.add((p.service, p.instance))
    return sorted(found)


def discover(live: list[tuple[str, str]], seeds: dict[tuple[str, str], Message], ns: str) -> list[Target]:
    """Every queryable (but ``ping``) of each live instance and every key some live input subscribes to."""
    g = graph.services()
    targets: list[Target] = []
    for service, inst in live:
        for q in g.get(service, {}).get("queryables", []):
            if q == keys.Topic.PING:
                continue
            seed = seeds.get((service, q))
            targets.append(Target("query", keys.queryable(service, inst, q, ns=ns), None if seed is None else type(seed),
                                  f"{service}/{inst}/{q}", service=service, owner=f"{service}/{inst}", topic=q))
    inputs = [(service, inst, f"{ns}/{pattern}") for service, inst in live
              for pattern in g.get(service, {}).get("inputs", [])]
    topics: dict[str, str] = {}  # key -> topic of the stream it carries
    for _service, _inst, pattern in inputs:
        if pattern.endswith("**"):
            topics[f"{ns}/{FOREIGN_TOPIC}"] = FOREIGN_TOPIC
            continue
        for publisher, spec in g.items():
            for topic in spec.get("outputs", []):
                key = keys.stream(publisher, FUZZ_INSTANCE, topic, ns=ns)
                if topic != keys.Topic.STATUS and zenoh.KeyExpr(pattern).intersects(zenoh.KeyExpr(key)):
                    topics[key] = topic
    for key, topic in sorted(topics.items()):
        receivers = tuple(Receiver(s, i, not p.endswith("**")) for s, i, p in inputs
                          if zenoh.KeyExpr(p).intersects(zenoh.KeyExpr(key)))
        seed = STREAM_SEEDS.get(topic)
        schema = None if seed is None else type(seed(0, np.random.default_rng(0)))
        targets.append(Target("put", key, schema, f"put {key.removeprefix(ns + '/')}", topic=topic, receivers=receivers))
    return targets


# ------------------------------------------------------------------ the run
@dataclass
class Tally:
    """What one target was sent and what came back."""

    sent: Counter = field(default_factory=Counter)
    """cases by label"""
    ok: int = 0
    errors: Counter = field(default_factory=Counter)
    """error replies by code"""
    unanswered: list[str] = field(default_factory=list)
    """labels of queries that got no reply within the bound (hangs)"""
    slowest_s: float = 0.0


@dataclass
class Report:
    targets: dict[str, Tally] = field(default_factory=dict)
    owed: Counter = field(default_factory=Counter)
    """rejections each instance must count (``service/instance``)"""
    owed_handler: Counter = field(default_factory=Counter)
    """rejections each instance's handlers must count or skip as superseded (``latest`` inputs)"""
    counted: dict[str, int] = field(default_factory=dict)
    """rejections counted in each instance's status during the run (errors, plus superseded samples)"""
    counted_errors: dict[str, int] = field(default_factory=dict)
    counted_codes: dict[str, Counter] = field(default_factory=dict)
    """each instance's rejections during the run by cause (its status' ``error_counts``)"""
    owed_labels: dict[str, Counter] = field(default_factory=dict)
    """the cases behind each instance's owed rejections, by label"""
    problems: list[str] = field(default_factory=list)
    """crashes, hangs, missing counts: empty when the system held"""
    messages: int = 0
    seconds: float = 0.0

    def summary(self) -> str:
        lines = [f"{self.messages} messages in {self.seconds:.1f} s to {len(self.targets)} targets"]
        for name, t in sorted(self.targets.items()):
            codes = ", ".join(f"{c} {n}" for c, n in t.errors.most_common())
            lines.append(f"  {name}: {sum(t.sent.values())} sent" + (f"; {t.ok} ok, errors: {codes or 'none'}; slowest "
                                                                    f"{t.slowest_s:.2f} s" if t.ok or t.errors else ""))
        for inst in sorted(set(self.owed) | set(self.owed_handler)):
            lines.append(f"  {inst}: owes {self.owed[inst]} + {self.owed_handler[inst]} (handler) rejections "
                         f"({dict(self.owed_labels.get(inst, {}))}), counted {self.counted_errors.get(inst, 0)} errors "
                         f"({dict(self.counted_codes.get(inst, {}))}), {self.counted.get(inst, 0)} with skipped")
        lines += [f"  PROBLEM: {p}" for p in self.problems]
        return "\n".join(lines)


def ping(session: zenoh.Session, service: str, instance: str, ns: str, timeout_s: float) -> core_pb2.Status | None:
    """The instance's Status from its ``ping`` queryable; None when it does not answer within ``timeout_s``."""
    for r in session.get(keys.queryable(service, instance, keys.Topic.PING, ns=ns), timeout=timeout_s):
        if r.ok is not None:
            return messages.decode(r.ok.payload.to_bytes(), str(r.ok.encoding), core_pb2.Status)
    return None


def _accounted(st: core_pb2.Status) -> tuple[int, int]:
    """(errors, errors plus samples an input skipped for a newer one)"""
    skipped = sum(int(v) for k, v in st.metrics.items() if k.endswith("/skipped") or k.endswith("/dropped"))
    return st.errors, st.errors + skipped


def world_shape(session: zenoh.Session, live: list[tuple[str, str]], ns: str) -> WorldShape:
    """The first world of the first live simulator (its ``info``), or a stand-in when none runs."""
    for service, inst in live:
        if service != "simulator":
            continue
        for r in session.get(with_timeout(keys.queryable(service, inst, keys.Topic.INFO, ns=ns), 10.0),
                             payload=sim_pb2.InfoRequest().SerializeToString(),
                             encoding=zenoh.Encoding(messages.encoding_of(sim_pb2.InfoRequest)), timeout=10.0):
            if r.ok is not None:
                info = messages.decode(r.ok.payload.to_bytes(), str(r.ok.encoding), sim_pb2.WorldInfo)
                a = info.specs[0].actions
                return WorldShape(info.specs[0].name, a.size, tuple(a.low), tuple(a.high))
    return WorldShape("dressing", 14, (), ())


def run(session: zenoh.Session, *, messages_total: int, seed: int = 0, ns: str = keys.DEFAULT_NAMESPACE, burst: int = 100,
        huge: int = 2, query_timeout_s: float = 20.0, ping_timeout_s: float = 5.0, settle_s: float = 20.0,
        parallel: int = 6, log: Callable[[str], None] = lambda _line: None) -> Report:
    """Fuzz the live system that ``session`` reaches with ``messages_total`` cases (plus the parts of whole frames)."""
    rng = np.random.default_rng(seed)
    deadline = time.monotonic() + 10.0
    live = live_instances(session, ns)
    while not live and time.monotonic() < deadline:  # a session just opened may not see the tokens at once
        time.sleep(0.2)
        live = live_instances(session, ns)
    if not live:
        return Report(problems=["no live service (no liveliness token under the namespace)"])
    shape = world_shape(session, live, ns)
    seeds = request_seeds(shape)
    targets = discover(live, seeds, ns)
    maker = CaseMaker(rng, seeds, out_of_range(shape), huge=huge)
    report = Report(targets={t.name: Tally() for t in targets})
    before: dict[tuple[str, str], core_pb2.Status] = {}
    for service, inst in live:
        st = ping(session, service, inst, ns, ping_timeout_s)
        if st is None:
            report.problems.append(f"{service}/{inst} does not answer ping before the run")
        else:
            before[(service, inst)] = st
    t0 = time.monotonic()
    sent = 0
    pool = ThreadPoolExecutor(max_workers=parallel, thread_name_prefix="fuzz-query")
    try:
        while sent < messages_total:
            futures = []
            for _ in range(min(burst, messages_total - sent)):
                t = targets[sent % len(targets)]
                labels = maker.labels(t)
                case = None
                while case is None:
                    case = maker.make(t, labels[int(rng.integers(len(labels)))])
                sent += 1
                report.targets[t.name].sent[case.label] += 1
                if t.kind == "put":
                    _put(session, t, case, report)
                else:
                    futures.append((t, case, pool.submit(_query, session, t, case, query_timeout_s)))
            for t, case, f in futures:
                _tally_query(report, t, case, f.result(), query_timeout_s)
            for (service, inst), st in before.items():
                now = ping(session, service, inst, ns, ping_timeout_s)
                if now is None:
                    report.problems.append(f"{service}/{inst} did not answer ping within {ping_timeout_s} s after "
                                           f"{sent} messages (hung or dead)")
                elif now.pid != st.pid:
                    report.problems.append(f"{service}/{inst} restarted (pid {st.pid} -> {now.pid}) by {sent} messages")
            log(f"fuzz: {sent}/{messages_total} messages, {time.monotonic() - t0:.1f} s")
            if report.problems:
                break
    finally:
        pool.shutdown(wait=True)
    report.messages = sent
    report.seconds = time.monotonic() - t0
    _check_counts(session, report, before, ns, settle_s, ping_timeout_s)
    return report


def _put(session: zenoh.Session, t: Target, case: Case, report: Report) -> None:
    block = zenoh.CongestionControl.BLOCK
    for key, payload, enc in case.before:
        session.put(key, payload, encoding=zenoh.Encoding(enc), congestion_control=block)
    session.put(case.key or t.key, case.payload or b"", encoding=zenoh.Encoding(case.encoding), congestion_control=block)
    for r in t.receivers:
        if case.reject == "all" or (case.reject == "strict" and r.strict):
            report.owed[r.name] += 1
        elif case.reject == "handler" and r.strict:
            report.owed_handler[r.name] += 1
        else:
            continue
        report.owed_labels.setdefault(r.name, Counter())[case.label] += 1


def _query(session: zenoh.Session, t: Target, case: Case, timeout_s: float) -> tuple[int, list[str], float]:
    """Send one query and wait for its replies: (ok replies, codes of the error replies, seconds)."""
    t0 = time.monotonic()
    replies = list(session.get(with_timeout(t.key, timeout_s), payload=case.payload, encoding=zenoh.Encoding(case.encoding),
                               timeout=timeout_s))
    ok, codes = 0, []
    for r in replies:
        if r.ok is not None:
            ok += 1
            continue
        try:
            codes.append(messages.decode(r.err.payload.to_bytes(), str(r.err.encoding), core_pb2.ErrorReply).code)
        except messages.DecodeError:
            pass  # Zenoh's own "Timeout": the service never answered
    return ok, codes, time.monotonic() - t0


def _tally_query(report: Report, t: Target, case: Case, answer: tuple[int, list[str], float], timeout_s: float) -> None:
    ok, codes, seconds = answer
    tally = report.targets[t.name]
    tally.ok += ok
    tally.errors.update(codes)
    report.owed[t.owner] += len(codes)  # every error reply is a rejection its service counts
    report.owed_labels.setdefault(t.owner, Counter())[case.label] += len(codes)
    tally.slowest_s = max(tally.slowest_s, seconds)
    if not ok and not codes:
        tally.unanswered.append(case.label)
        report.problems.append(f"{t.name} ({t.owner}): no reply to a {case.label!r} query within {timeout_s} s")


def _check_counts(session: zenoh.Session, report: Report, before: dict[tuple[str, str], core_pb2.Status], ns: str,
                  settle_s: float, ping_timeout_s: float) -> None:
    """Wait (bounded) until every instance's status counts what it owes; a problem for each that does not."""
    deadline = time.monotonic() + settle_s
    pending = dict(before)
    while pending:
        for (service, inst), st0 in list(pending.items()):
            name = f"{service}/{inst}"
            st = ping(session, service, inst, ns, ping_timeout_s)
            if st is None:
                continue
            e0, a0 = _accounted(st0)
            e1, a1 = _accounted(st)
            report.counted_errors[name], report.counted[name] = e1 - e0, a1 - a0
            report.counted_codes[name] = Counter(st.error_counts) - Counter(st0.error_counts)
            if e1 - e0 >= report.owed[name] and a1 - a0 >= report.owed[name] + report.owed_handler[name]:
                del pending[(service, inst)]
        if not pending or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    for service, inst in pending:
        name = f"{service}/{inst}"
        report.problems.append(f"{name} counted {report.counted_errors.get(name, 0)} errors "
                               f"({report.counted.get(name, 0)} with skipped samples), owes {report.owed[name]} "
                               f"(+{report.owed_handler[name]} in its handlers)")


@dataclass(frozen=True)
class FuzzArgs:
    """Send hostile input to every subscribed key and queryable of a live Valet system; exit 1 on a crash, a hang
    or an uncounted rejection."""

    messages: int = 10_000
    """messages in all, spread over the targets"""
    seed: int = 0
    """seed of the numpy RNG that draws the cases"""
    huge: int = 16
    """64 MiB payloads in all (each costs a copy in every receiver)"""
    burst: int = 200
    """messages between two health checks (every service pinged, its pid compared)"""
    query_timeout_s: float = 20.0
    """longest wait for a query's reply before it counts as a hang, seconds"""
    transport: TransportConfig = TransportConfig()
    """The transport flags of every service (--connect, --listen, --mode, --namespace, --cfg)."""


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(FuzzArgs, args=argv, prog="python -m tests.fuzz", config=(tyro.conf.OmitArgPrefixes,))
    with open_session(args.transport) as session:
        report = run(session, messages_total=args.messages, seed=args.seed, ns=args.transport.namespace, burst=args.burst,
                     huge=args.huge, query_timeout_s=args.query_timeout_s, log=lambda line: print(line, file=sys.stderr))
    print(report.summary())
    return 1 if report.problems else 0


if __name__ == "__main__":
    sys.exit(main())
