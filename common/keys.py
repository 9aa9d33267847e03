"""Every Zenoh key expression of Valet, built by functions; nothing else spells keys.

Layout (ARCHITECTURE.md, "The wire"):

    <ns>/<service>/<instance>/<topic...>   streams and queryables
    <ns>/alive/<service>/<instance>        liveliness tokens

``ns`` is the namespace (default ``valet``) so that two systems can share one network. Topic
names are constants of :class:`Topic`; a topic may have several segments (``camera/kinect/depth``).
Rerun entity paths mirror keys without the namespace and service: ``sim-0/camera/kinect/depth``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

DEFAULT_NAMESPACE = "valet"
ALIVE = "alive"

# A key segment: no wildcards, no separators, no Zenoh-reserved characters ($ * ? # and '/').
_SEGMENT = re.compile(r"^[A-Za-z0-9_\-.]+$")


class KeyError_(ValueError):
    """A key segment is empty or holds a character Zenoh reserves."""


def _check(kind: str, value: str, *, multi: bool = False) -> str:
    parts = value.split("/") if multi else [value]
    for part in parts:
        if not _SEGMENT.match(part):
            raise KeyError_(f"bad {kind} {value!r}: segments must match [A-Za-z0-9_.-]+")
    return value


class Topic:
    """Topic names of every service (the part after ``<service>/<instance>/``)."""

    STATUS = "status"
    # simulator streams
    CAMERA_RGB = "camera/kinect/rgb"
    CAMERA_DEPTH = "camera/kinect/depth"
    CAMERA_INFO = "camera/kinect/info"
    MARKERS = "markers"
    JOINTS = "joints"
    TF = "tf"
    TOPOLOGY = "topology"
    SCENE = "scene"
    REWARD = "reward"
    EPISODE = "episode"
    CAMERA_PREFIX = "camera/kinect"  # the three camera streams above share it
    FOOT_FORCES = "feet/forces"  # walking world: sole corner forces (valet.Scalars), newtons
    ZMP = "zmp"  # walking world: measured ZMP, the centre of pressure of the sole forces
    COM = "com"  # walking world: whole-body centre of mass
    # perception streams
    CLOUD = "cloud"
    FEATURES = "features"
    MASK = "mask"
    # estimator streams
    CLOTH_STATE = "cloth_state"
    # learner streams
    PROGRESS = "progress"
    POLICY = "policy"
    PLAYED = "played"
    # gait streams
    PLANNED = "planned"  # every plan answered or walked (valet.GaitPlan, without joints)
    WALKED = "walked"  # a plan's run in physics and its figures (valet.WalkReport)
    # sample source (the synthetic sensor stream of the foundation)
    SCALARS = "scalars"
    POINTS = "points"
    # queryables
    ROLLOUT = "rollout"
    RESET = "reset"
    STEP = "step"
    INFO = "info"
    CONTROL = "control"
    CALIBRATE = "calibrate"
    INFER = "infer"
    TRAIN = "train"
    PLAN = "plan"
    WALK = "walk"
    PING = "ping"  # every service: answers its Status; the barrier of a stopping publisher


@dataclass(frozen=True)
class KeyParts:
    """A key split into its parts; ``topic`` is empty for liveliness tokens."""

    namespace: str
    service: str
    instance: str
    topic: str
    alive: bool = False


def stream(service: str, instance: str, topic: str, *, ns: str = DEFAULT_NAMESPACE) -> str:
    """Key of a stream (publisher) of one service instance."""
    return f"{_check('namespace', ns)}/{_check('service', service)}/{_check('instance', instance)}/{_check('topic', topic, multi=True)}"


def queryable(service: str, instance: str, name: str, *, ns: str = DEFAULT_NAMESPACE) -> str:
    """Key of a queryable of one service instance (same shape as a stream)."""
    return stream(service, instance, name, ns=ns)


def status(service: str, instance: str, *, ns: str = DEFAULT_NAMESPACE) -> str:
    """Key of the once-a-second Status stream every service publishes."""
    return stream(service, instance, Topic.STATUS, ns=ns)


def any_status(*, ns: str = DEFAULT_NAMESPACE) -> str:
    """Key expression matching the Status stream of every instance of every service."""
    return f"{_check('namespace', ns)}/*/*/{Topic.STATUS}"


def any_ping(*, ns: str = DEFAULT_NAMESPACE) -> str:
    """Key expression of the ``ping`` queryable of every instance of every service."""
    return f"{_check('namespace', ns)}/*/*/{Topic.PING}"


def alive(service: str, instance: str, *, ns: str = DEFAULT_NAMESPACE) -> str:
    """Liveliness token key of one service instance."""
    return f"{_check('namespace', ns)}/{ALIVE}/{_check('service', service)}/{_check('instance', instance)}"


def any_alive(service: str | None = None, *, ns: str = DEFAULT_NAMESPACE) -> str:
    """Liveliness key expression for every instance of ``service`` (or of every service)."""
    svc = "*" if service is None else _check("service", service)
    return f"{_check('namespace', ns)}/{ALIVE}/{svc}/*"


def any_instance(service: str, topic: str, *, ns: str = DEFAULT_NAMESPACE) -> str:
    """Key expression for ``topic`` on every instance of ``service``."""
    return f"{_check('namespace', ns)}/{_check('service', service)}/*/{_check('topic', topic, multi=True)}"


def any_instance_under(service: str, prefix: str, *, ns: str = DEFAULT_NAMESPACE) -> str:
    """Key expression for every topic one segment below ``prefix`` on every instance of ``service``.

    ``any_instance_under("simulator", Topic.CAMERA_PREFIX)``: the rgb, depth and info streams of every camera worker.
    """
    return f"{_check('namespace', ns)}/{_check('service', service)}/*/{_check('topic', prefix, multi=True)}/*"


def any_key_of(service: str, *, ns: str = DEFAULT_NAMESPACE) -> str:
    """Key expression for every stream and queryable of every instance of ``service`` (what only it may write)."""
    return f"{_check('namespace', ns)}/{_check('service', service)}/*/**"


def everything(*, ns: str = DEFAULT_NAMESPACE) -> str:
    """Key expression matching every key of the namespace (what the logger records)."""
    return f"{_check('namespace', ns)}/**"


def parse(key: str) -> KeyParts:
    """Split a concrete key into its parts; raises :class:`KeyError_` for a foreign key."""
    parts = key.split("/")
    if len(parts) == 4 and parts[1] == ALIVE:
        return KeyParts(parts[0], parts[2], parts[3], "", alive=True)
    if len(parts) < 4 or not all(_SEGMENT.match(p) for p in parts):
        raise KeyError_(f"not a Valet key: {key!r} (expected <ns>/<service>/<instance>/<topic>)")
    return KeyParts(parts[0], parts[1], parts[2], "/".join(parts[3:]))


def entity_path(key: str) -> str:
    """Rerun entity path of a key: ``<instance>/<topic>`` (``valet/simulator/sim-0/tf`` -> ``sim-0/tf``)."""
    p = parse(key)
    if p.alive:
        return f"{ALIVE}/{p.service}/{p.instance}"
    return f"{p.instance}/{p.topic}"
