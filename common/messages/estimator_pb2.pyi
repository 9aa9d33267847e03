from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable
from typing import ClassVar as _ClassVar, Optional as _Optional

DESCRIPTOR: _descriptor.FileDescriptor

class ClothState(_message.Message):
    __slots__ = ("stamp_ns", "source", "pose", "names", "values", "variance", "latent", "method", "kind")
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    NAMES_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    VARIANCE_FIELD_NUMBER: _ClassVar[int]
    LATENT_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    source: str
    pose: str
    names: _containers.RepeatedScalarFieldContainer[str]
    values: _containers.RepeatedScalarFieldContainer[float]
    variance: float
    latent: _containers.RepeatedScalarFieldContainer[float]
    method: str
    kind: str
    def __init__(self, stamp_ns: _Optional[int] = ..., source: _Optional[str] = ..., pose: _Optional[str] = ..., names: _Optional[_Iterable[str]] = ..., values: _Optional[_Iterable[float]] = ..., variance: _Optional[float] = ..., latent: _Optional[_Iterable[float]] = ..., method: _Optional[str] = ..., kind: _Optional[str] = ...) -> None: ...

class InferRequest(_message.Message):
    __slots__ = ("kind", "features")
    KIND_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    kind: str
    features: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, kind: _Optional[str] = ..., features: _Optional[_Iterable[float]] = ...) -> None: ...
