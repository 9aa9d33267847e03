"""Wire schemas: protobuf classes in, (payload bytes, Zenoh encoding string) out, and back.

Every sample carries its schema name in its Zenoh encoding, ``application/protobuf;<full name>``
(ARCHITECTURE.md, "Encoding"), so any subscriber can decode it without knowing the key. Sensor data
uses Foxglove's published schemas (``foxglove.RawImage``, ``foxglove.PointCloud``, ...); Valet's own
messages are the ``.proto`` files beside this module, compiled into the committed ``*_pb2.py``
(``valet messages generate``; a test fails if they are stale).
"""

from __future__ import annotations

import importlib
import pkgutil
from functools import lru_cache

import foxglove_schemas_protobuf
from google.protobuf import descriptor_pb2
from google.protobuf.message import DecodeError as _PbDecodeError
from google.protobuf.message import Message

from common.messages import core_pb2, estimator_pb2, gait_pb2, learner_pb2, perception_pb2, sim_pb2

PROTOBUF_ENCODING = "application/protobuf"
_PREFIX = PROTOBUF_ENCODING + ";"

# The modules whose messages make up the registry: Valet's own and every Foxglove schema.
_VALET_MODULES = (core_pb2, sim_pb2, perception_pb2, estimator_pb2, learner_pb2, gait_pb2)


class DecodeError(ValueError):
    """A payload could not be decoded; ``code`` names the cause for counters and error replies."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


def _collect() -> dict[str, type[Message]]:
    registry: dict[str, type[Message]] = {}
    modules = list(_VALET_MODULES)
    for info in pkgutil.iter_modules(foxglove_schemas_protobuf.__path__):
        if info.name.endswith("_pb2"):
            modules.append(importlib.import_module(f"foxglove_schemas_protobuf.{info.name}"))
    for module in modules:
        for desc in module.DESCRIPTOR.message_types_by_name.values():
            registry[desc.full_name] = getattr(module, desc.name)
    return registry


REGISTRY: dict[str, type[Message]] = _collect()
"""Full message name (``foxglove.RawImage``, ``valet.Status``) -> generated class."""


WALL_CLOCK_SCHEMAS = frozenset({"valet.Status", "valet.LoggerState", "valet.LearningProgress", "valet.LearnedPolicy",
                                "valet.GaitPlan", "valet.WalkReport"})
"""Schemas whose stamp is the wall clock; every other stamp is simulation time (ARCHITECTURE.md, "Time").
A viewer puts these on ``log_time`` only, never on ``sim_time``."""


BY_ENCODING: dict[str, type[Message]] = {_PREFIX + name: cls for name, cls in REGISTRY.items()}
"""Zenoh encoding string -> generated class (the hot path's one lookup)."""


def schema_name(encoding: str) -> str:
    """The full message name an encoding string carries; :class:`DecodeError` if it carries none."""
    cls = BY_ENCODING.get(encoding)
    if cls is not None:
        return cls.DESCRIPTOR.full_name
    if not encoding.startswith(_PREFIX):
        raise DecodeError("encoding", f"encoding {encoding!r} is not {_PREFIX}<message name>")
    name = encoding[len(_PREFIX):]
    if name not in REGISTRY:
        raise DecodeError("schema", f"unknown schema {name!r}")
    return name


def encoding_of(msg: Message | type[Message]) -> str:
    """The Zenoh encoding string of a message or message class."""
    return _PREFIX + msg.DESCRIPTOR.full_name


def encode(msg: Message) -> tuple[bytes, str]:
    """Serialize a message: (payload, encoding string)."""
    return msg.SerializeToString(), encoding_of(msg)


def decode(payload: bytes, encoding: str, expected: type[Message] | None = None) -> Message:
    """Parse a payload by the schema its encoding names.

    ``expected``: if given, the schema must be that class (cause ``type``). Every failure raises
    :class:`DecodeError` with a cause code: ``encoding``, ``schema``, ``type`` or ``decode``.
    """
    cls = BY_ENCODING.get(encoding)
    if cls is None:
        schema_name(encoding)  # raises with the cause
    name = cls.DESCRIPTOR.full_name
    if expected is not None and cls is not expected:
        raise DecodeError("type", f"expected {expected.DESCRIPTOR.full_name}, got {name}")
    msg = cls()
    try:
        msg.ParseFromString(payload)
    except (_PbDecodeError, RuntimeError, ValueError) as exc:
        raise DecodeError("decode", f"{name} does not parse: {exc or 'truncated or corrupt'}") from None
    return msg


def descriptor_set(names: "list[str] | tuple[str, ...]") -> bytes:
    """Serialized ``FileDescriptorSet`` of the files defining the messages ``names`` (full names) and of their
    dependencies, dependencies first, as MCAP readers and protoc's ``--descriptor_set_in`` expect."""
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(fd) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        fd.CopyToProto(fds.file.add())

    for name in names:
        add(REGISTRY[name].DESCRIPTOR.file)
    return fds.SerializeToString()


@lru_cache(maxsize=None)
def file_descriptor_set(name: str) -> bytes:
    """Serialized ``FileDescriptorSet`` of a message and its dependencies (the MCAP schema data)."""
    return descriptor_set((name,))


__all__ = [
    "REGISTRY",
    "DecodeError",
    "decode",
    "descriptor_set",
    "encode",
    "encoding_of",
    "file_descriptor_set",
    "schema_name",
    "core_pb2",
    "estimator_pb2",
    "learner_pb2",
    "perception_pb2",
    "sim_pb2",
]
