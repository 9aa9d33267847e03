"""Validation of decoded messages: a protobuf message in, ValidationError naming the first NaN/inf field out."""

from __future__ import annotations

import math

import numpy as np
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message

from common.errors import ValidationError

_FLOATS = (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT)
_HAS_FLOATS: dict[str, bool] = {}
_HAS_FLOATS_BY_CLASS: dict[type, bool] = {}
_FLAT: dict[str, tuple[str, ...] | None] = {}


def _flat_floats(desc) -> tuple[str, ...] | None:
    """The field names of a message type made only of singular floats (Point3, Vector3, Quaternion, Color), else None."""
    if desc.full_name not in _FLAT:
        flat = all(f.type in _FLOATS and not f.is_repeated for f in desc.fields) and bool(desc.fields)
        _FLAT[desc.full_name] = tuple(f.name for f in desc.fields) if flat else None
    return _FLAT[desc.full_name]


def _has_floats(desc, seen: frozenset = frozenset()) -> bool:
    """Whether a message type can hold a float anywhere (cached: most sensor messages cannot)."""
    cached = _HAS_FLOATS.get(desc.full_name)
    if cached is not None:
        return cached
    if desc.full_name in seen:
        return False
    result = any(
        f.type in _FLOATS or (f.type == FieldDescriptor.TYPE_MESSAGE and _has_floats(f.message_type, seen | {desc.full_name}))
        for f in desc.fields
    )
    _HAS_FLOATS[desc.full_name] = result
    return result


def can_hold_floats(cls: type[Message]) -> bool:
    """Whether :func:`check_finite` has anything to check in a message of type ``cls`` (cached)."""
    has = _HAS_FLOATS_BY_CLASS.get(cls)
    if has is None:
        has = _HAS_FLOATS_BY_CLASS[cls] = _has_floats(cls.DESCRIPTOR)
    return has


def check_finite(msg: Message, *, path: str = "") -> None:
    """Raise :class:`ValidationError` if any float/double field of ``msg`` (recursively) is NaN or inf."""
    if not can_hold_floats(type(msg)):
        return
    for fd, value in msg.ListFields():
        name = f"{path}{fd.name}"
        if fd.type in _FLOATS:
            if fd.is_repeated:
                if len(value) and not np.isfinite(np.asarray(value, dtype=np.float64)).all():
                    raise ValidationError(f"{name} holds a non-finite value")
            elif not math.isfinite(value):
                raise ValidationError(f"{name} is {value}")
        elif fd.type == FieldDescriptor.TYPE_MESSAGE:
            if fd.message_type.GetOptions().map_entry:
                vd = fd.message_type.fields_by_name["value"]
                if vd.type in _FLOATS:
                    bad = [k for k, v in value.items() if not math.isfinite(v)]
                    if bad:
                        raise ValidationError(f"{name}[{bad[0]!r}] is {value[bad[0]]}")
                elif vd.type == FieldDescriptor.TYPE_MESSAGE:
                    for k, v in value.items():
                        check_finite(v, path=f"{name}[{k!r}].")
            elif fd.is_repeated:
                names = _flat_floats(fd.message_type)
                if names is not None:  # a mesh's points: one array test (a call per point cost 13 ms per scene)
                    vals = np.array([getattr(v, n) for v in value for n in names], dtype=np.float64)
                    if np.isfinite(vals).all():
                        continue
                    i = int(np.flatnonzero(~np.isfinite(vals))[0]) // len(names)
                    check_finite(value[i], path=f"{name}[{i}].")
                for i, v in enumerate(value):
                    check_finite(v, path=f"{name}[{i}].")
            else:
                check_finite(value, path=f"{name}.")
