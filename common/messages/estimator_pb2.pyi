from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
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

class TrainRequest(_message.Message):
    __slots__ = ("recordings", "kind", "pose", "iterations", "out")
    RECORDINGS_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    OUT_FIELD_NUMBER: _ClassVar[int]
    recordings: _containers.RepeatedScalarFieldContainer[str]
    kind: str
    pose: str
    iterations: int
    out: str
    def __init__(self, recordings: _Optional[_Iterable[str]] = ..., kind: _Optional[str] = ..., pose: _Optional[str] = ..., iterations: _Optional[int] = ..., out: _Optional[str] = ...) -> None: ...

class TrainReply(_message.Message):
    __slots__ = ("model", "kind", "pose", "frames", "metrics", "seconds")
    class MetricsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    MODEL_FIELD_NUMBER: _ClassVar[int]
    KIND_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    FRAMES_FIELD_NUMBER: _ClassVar[int]
    METRICS_FIELD_NUMBER: _ClassVar[int]
    SECONDS_FIELD_NUMBER: _ClassVar[int]
    model: str
    kind: str
    pose: str
    frames: int
    metrics: _containers.ScalarMap[str, float]
    seconds: float
    def __init__(self, model: _Optional[str] = ..., kind: _Optional[str] = ..., pose: _Optional[str] = ..., frames: _Optional[int] = ..., metrics: _Optional[_Mapping[str, float]] = ..., seconds: _Optional[float] = ...) -> None: ...
