from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class PixelBox(_message.Message):
    __slots__ = ("x", "y", "width", "height")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    x: int
    y: int
    width: int
    height: int
    def __init__(self, x: _Optional[int] = ..., y: _Optional[int] = ..., width: _Optional[int] = ..., height: _Optional[int] = ...) -> None: ...

class ClothFeatures(_message.Message):
    __slots__ = ("stamp_ns", "source", "frame_id", "esf", "vfh", "points", "raw_points", "inlier_points", "box", "tracking", "centroid", "timings_ms", "empty_reason")
    class TimingsMsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    FRAME_ID_FIELD_NUMBER: _ClassVar[int]
    ESF_FIELD_NUMBER: _ClassVar[int]
    VFH_FIELD_NUMBER: _ClassVar[int]
    POINTS_FIELD_NUMBER: _ClassVar[int]
    RAW_POINTS_FIELD_NUMBER: _ClassVar[int]
    INLIER_POINTS_FIELD_NUMBER: _ClassVar[int]
    BOX_FIELD_NUMBER: _ClassVar[int]
    TRACKING_FIELD_NUMBER: _ClassVar[int]
    CENTROID_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_MS_FIELD_NUMBER: _ClassVar[int]
    EMPTY_REASON_FIELD_NUMBER: _ClassVar[int]
    stamp_ns: int
    source: str
    frame_id: str
    esf: _containers.RepeatedScalarFieldContainer[float]
    vfh: _containers.RepeatedScalarFieldContainer[float]
    points: int
    raw_points: int
    inlier_points: int
    box: PixelBox
    tracking: bool
    centroid: _containers.RepeatedScalarFieldContainer[float]
    timings_ms: _containers.ScalarMap[str, float]
    empty_reason: str
    def __init__(self, stamp_ns: _Optional[int] = ..., source: _Optional[str] = ..., frame_id: _Optional[str] = ..., esf: _Optional[_Iterable[float]] = ..., vfh: _Optional[_Iterable[float]] = ..., points: _Optional[int] = ..., raw_points: _Optional[int] = ..., inlier_points: _Optional[int] = ..., box: _Optional[_Union[PixelBox, _Mapping]] = ..., tracking: _Optional[bool] = ..., centroid: _Optional[_Iterable[float]] = ..., timings_ms: _Optional[_Mapping[str, float]] = ..., empty_reason: _Optional[str] = ...) -> None: ...

class CalibrateRequest(_message.Message):
    __slots__ = ("source", "box")
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    BOX_FIELD_NUMBER: _ClassVar[int]
    source: str
    box: PixelBox
    def __init__(self, source: _Optional[str] = ..., box: _Optional[_Union[PixelBox, _Mapping]] = ...) -> None: ...

class CalibrateReply(_message.Message):
    __slots__ = ("source", "box", "pixels", "histogram", "stamp_ns")
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    BOX_FIELD_NUMBER: _ClassVar[int]
    PIXELS_FIELD_NUMBER: _ClassVar[int]
    HISTOGRAM_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    source: str
    box: PixelBox
    pixels: int
    histogram: _containers.RepeatedScalarFieldContainer[float]
    stamp_ns: int
    def __init__(self, source: _Optional[str] = ..., box: _Optional[_Union[PixelBox, _Mapping]] = ..., pixels: _Optional[int] = ..., histogram: _Optional[_Iterable[float]] = ..., stamp_ns: _Optional[int] = ...) -> None: ...
