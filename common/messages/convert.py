"""Messages <-> arrays: numpy images, point clouds, intrinsics, tensors and stamps in; Foxglove/Valet messages out, and back.

Every service converts through here (the simulator and the synthetic source publish with it, the
logger's Rerun view and perception decode with it). Images: ``rgb8`` (H, W, 3) uint8, ``32FC1``
(H, W) float32 (depth in metres, 0 = invalid), ``16UC1`` (H, W) uint16 (depth in millimetres),
plus ``bgr8``, ``rgba8``, ``mono8``, ``mono16`` for decoding. A layout that does not fit its
bytes raises ``ValueError`` naming it; decoders copy, so the array outlives the message.
"""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import Message

from common.messages import sim_pb2

IMAGE_ENCODINGS: dict[str, tuple[type, int]] = {
    "rgb8": (np.uint8, 3),
    "bgr8": (np.uint8, 3),
    "rgba8": (np.uint8, 4),
    "mono8": (np.uint8, 1),
    "32FC1": (np.float32, 1),
    "16UC1": (np.uint16, 1),
    "mono16": (np.uint16, 1),
}
"""RawImage encoding -> (numpy dtype, channels)"""

DEPTH_SCALE_M = {"32FC1": 1.0, "16UC1": 1e-3, "mono16": 1e-3}
"""depth encodings -> metres per stored unit"""

_ENCODING_OF = {(np.dtype(np.uint8), 3): "rgb8", (np.dtype(np.uint8), 4): "rgba8", (np.dtype(np.uint8), 1): "mono8",
                (np.dtype(np.float32), 1): "32FC1", (np.dtype(np.uint16), 1): "16UC1"}

# Foxglove PackedElementField numeric types -> numpy dtypes
_FIELD_TYPES = {1: np.uint8, 2: np.int8, 3: np.uint16, 4: np.int16, 5: np.uint32, 6: np.int32, 7: np.float32, 8: np.float64}


# ------------------------------------------------------------------ stamps
def set_stamp(msg: Message, t_ns: int) -> None:
    """Set a Foxglove message's ``timestamp`` (a google.protobuf.Timestamp) from integer nanoseconds."""
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(int(t_ns), 1_000_000_000)


def stamp_ns(msg: Message) -> int | None:
    """A message's own time, nanoseconds: its ``stamp_ns`` field, or its ``timestamp``; None if it has neither."""
    fields = msg.DESCRIPTOR.fields_by_name
    if "stamp_ns" in fields:
        return int(msg.stamp_ns)  # type: ignore[attr-defined]
    if "timestamp" in fields and msg.HasField("timestamp"):
        return msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos  # type: ignore[attr-defined]
    return None


# ------------------------------------------------------------------ images
def image_message(image: np.ndarray, *, encoding: str | None = None, frame_id: str = "", stamp_ns: int = 0) -> RawImage:
    """A ``foxglove.RawImage`` of ``image`` ((H, W) or (H, W, C)); the encoding follows the dtype unless given."""
    arr = np.asarray(image)
    if arr.ndim not in (2, 3):
        raise ValueError(f"an image is (H, W) or (H, W, C), got shape {arr.shape}")
    ch = 1 if arr.ndim == 2 else arr.shape[2]
    if encoding is None:
        encoding = _ENCODING_OF.get((arr.dtype, ch))
        if encoding is None:
            raise ValueError(f"no RawImage encoding for {arr.dtype} with {ch} channel(s)")
    spec = IMAGE_ENCODINGS.get(encoding)
    if spec is None:
        raise ValueError(f"image encoding {encoding!r} not supported (known: {', '.join(IMAGE_ENCODINGS)})")
    dtype, want = spec
    if ch != want:
        raise ValueError(f"{encoding} has {want} channel(s), the image {ch}")
    data = np.ascontiguousarray(arr, dtype=dtype)
    h, w = data.shape[:2]
    msg = RawImage(frame_id=frame_id, width=w, height=h, encoding=encoding, step=w * want * data.itemsize, data=data.tobytes())
    set_stamp(msg, stamp_ns)
    return msg


def image_array(msg: RawImage) -> np.ndarray:
    """The pixels of a ``foxglove.RawImage``: (H, W) for one channel, else (H, W, C), in the encoding's dtype."""
    spec = IMAGE_ENCODINGS.get(msg.encoding)
    if spec is None:
        raise ValueError(f"image encoding {msg.encoding!r} not supported")
    dtype, ch = spec
    row = msg.width * ch * np.dtype(dtype).itemsize
    step = msg.step or row
    if step < row or len(msg.data) < step * msg.height:
        raise ValueError(f"image {msg.width}x{msg.height} {msg.encoding} needs {step * msg.height} bytes, has {len(msg.data)}")
    buf = np.frombuffer(msg.data, dtype=np.uint8, count=step * msg.height).reshape(msg.height, step)[:, :row]
    arr = buf.copy().view(dtype)
    return arr.reshape(msg.height, msg.width, ch) if ch > 1 else arr.reshape(msg.height, msg.width)


def depth_metres(msg: RawImage) -> np.ndarray:
    """A depth RawImage (``32FC1`` metres or ``16UC1`` millimetres) as (H, W) float32 metres, 0 = invalid."""
    scale = DEPTH_SCALE_M.get(msg.encoding)
    if scale is None:
        raise ValueError(f"{msg.encoding!r} is not a depth encoding (expected one of {', '.join(DEPTH_SCALE_M)})")
    arr = image_array(msg)
    return arr if scale == 1.0 else (arr.astype(np.float32) * np.float32(scale))


# ------------------------------------------------------------ point clouds
def point_cloud(points: np.ndarray, *, frame_id: str = "", stamp_ns: int = 0) -> PointCloud:
    """A ``foxglove.PointCloud`` of (N, 3) positions (packed as float32 x, y, z)."""
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    msg = PointCloud(frame_id=frame_id, point_stride=12, data=np.ascontiguousarray(pts).tobytes(),
                     fields=[PackedElementField(name=n, offset=4 * i, type=PackedElementField.FLOAT32) for i, n in enumerate("xyz")])
    set_stamp(msg, stamp_ns)
    return msg


def cloud_points(msg: PointCloud) -> np.ndarray:
    """(N, 3) float64 positions of a ``foxglove.PointCloud`` from its x, y, z packed fields."""
    fields = {f.name: f for f in msg.fields}
    if not {"x", "y", "z"} <= set(fields) or msg.point_stride == 0:
        raise ValueError("point cloud has no x, y, z fields")
    n = len(msg.data) // msg.point_stride
    buf = np.frombuffer(msg.data, dtype=np.uint8, count=n * msg.point_stride).reshape(n, msg.point_stride)
    cols = []
    for name in "xyz":
        f = fields[name]
        dt = np.dtype(_FIELD_TYPES.get(f.type, np.float32))
        if f.type not in _FIELD_TYPES or f.offset + dt.itemsize > msg.point_stride:
            raise ValueError(f"point cloud field {name} (type {f.type}, offset {f.offset}) does not fit its stride {msg.point_stride}")
        cols.append(buf[:, f.offset : f.offset + dt.itemsize].copy().view(dt).reshape(n).astype(np.float64))
    return np.stack(cols, axis=1)


# ---------------------------------------------------------------- cameras
def calibration(K: np.ndarray, width: int, height: int, *, frame_id: str = "", stamp_ns: int = 0,
                D: tuple[float, ...] = (0.0,) * 5, distortion_model: str = "plumb_bob") -> CameraCalibration:
    """A ``foxglove.CameraCalibration`` of a pinhole camera with intrinsics ``K`` (3, 3), pixels (R = I, P = [K | 0])."""
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3):
        raise ValueError(f"K must be (3, 3), got {k.shape}")
    msg = CameraCalibration(frame_id=frame_id, width=int(width), height=int(height), distortion_model=distortion_model,
                            D=list(D), K=k.ravel().tolist(), R=[1, 0, 0, 0, 1, 0, 0, 0, 1],
                            P=np.hstack([k, np.zeros((3, 1))]).ravel().tolist())
    set_stamp(msg, stamp_ns)
    return msg


def intrinsics(msg: CameraCalibration) -> np.ndarray:
    """The (3, 3) intrinsic matrix K of a ``foxglove.CameraCalibration``."""
    if len(msg.K) != 9:
        raise ValueError(f"calibration K has {len(msg.K)} values, not 9")
    return np.asarray(msg.K, dtype=np.float64).reshape(3, 3)


# ----------------------------------------------------------------- tensors
def tensor(array: np.ndarray) -> sim_pb2.Tensor:
    """A ``valet.Tensor`` (shape + row-major float64 values) of an array."""
    arr = np.asarray(array, dtype=np.float64)
    return sim_pb2.Tensor(shape=list(arr.shape), values=arr.ravel().tolist())


def tensor_array(msg: sim_pb2.Tensor) -> np.ndarray:
    """The float64 array of a ``valet.Tensor``; ``ValueError`` when its values do not fill its shape."""
    shape = tuple(int(s) for s in msg.shape)
    n = int(np.prod(shape)) if shape else 1
    if len(msg.values) != n:
        raise ValueError(f"tensor of shape {shape} needs {n} values, has {len(msg.values)}")
    return np.asarray(msg.values, dtype=np.float64).reshape(shape)


ARRAY_DTYPES = ("float32", "float64", "uint8", "int32", "int64", "bool")
"""dtypes a ``valet.Array`` may carry (anything else is refused: the bytes come from the network)"""


def array(values: np.ndarray) -> sim_pb2.Array:
    """A ``valet.Array`` (shape, dtype, raw little-endian bytes) of an array."""
    arr = np.asarray(values)
    if arr.dtype.name not in ARRAY_DTYPES:
        raise ValueError(f"array dtype {arr.dtype.name} is not one of {', '.join(ARRAY_DTYPES)}")
    le = arr.astype(arr.dtype.newbyteorder("<"), copy=False)
    return sim_pb2.Array(shape=list(arr.shape), dtype=arr.dtype.name, data=np.ascontiguousarray(le).tobytes())


def array_value(msg: sim_pb2.Array) -> np.ndarray:
    """The numpy array of a ``valet.Array`` (a read-only view of its bytes); ``ValueError`` naming what is wrong."""
    if msg.dtype not in ARRAY_DTYPES:
        raise ValueError(f"array dtype {msg.dtype!r} is not one of {', '.join(ARRAY_DTYPES)}")
    dt = np.dtype(msg.dtype).newbyteorder("<")
    shape = tuple(int(s) for s in msg.shape)
    n = int(np.prod(shape)) if shape else 1
    if len(msg.data) != n * dt.itemsize:
        raise ValueError(f"array of shape {shape} and dtype {msg.dtype} needs {n * dt.itemsize} bytes, has {len(msg.data)}")
    return np.frombuffer(msg.data, dtype=dt).reshape(shape)


def series_array(result: sim_pb2.RolloutResult, name: str) -> np.ndarray:
    """One recorded observation of a rollout's result as a (steps, *shape) float64 array (KeyError: not recorded)."""
    s = result.series[name] if name in result.series else None
    if s is None:
        raise KeyError(f"the rollout recorded no series {name!r}; it has {', '.join(sorted(result.series))}")
    return np.asarray(s.values, dtype=np.float64).reshape(-1, *(int(d) for d in s.shape))


# ----------------------------------------------------------------- robot state
def joint_states(names, positions, velocities, *, stamp_ns: int) -> JointStates:
    """A ``foxglove.JointStates`` of named joint positions (radians or metres) and velocities."""
    js = JointStates()
    set_stamp(js, stamp_ns)
    for name, q, v in zip(names, np.asarray(positions, np.float64).tolist(), np.asarray(velocities, np.float64).tolist()):
        js.joints.add(name=name, position=q, velocity=v)
    return js


def frame_transforms(edges, *, stamp_ns: int) -> FrameTransforms:
    """A ``foxglove.FrameTransforms`` of frame-tree edges: each with ``parent``, ``child``, ``translation`` (3),
    ``quaternion_wxyz`` (4) and ``stamp_ns`` (None: the message's ``stamp_ns``)."""
    tf = FrameTransforms()
    for e in edges:
        ft = tf.transforms.add(parent_frame_id=e.parent, child_frame_id=e.child)
        set_stamp(ft, stamp_ns if e.stamp_ns is None else e.stamp_ns)
        ft.translation.x, ft.translation.y, ft.translation.z = (float(x) for x in e.translation)
        w, x, y, z = (float(v) for v in e.quaternion_wxyz)
        ft.rotation.w, ft.rotation.x, ft.rotation.y, ft.rotation.z = w, x, y, z
    return tf
