import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf import descriptor_pb2

from common import messages
from common.messages import convert, core_pb2, generate, sim_pb2


def test_registry_holds_valet_and_foxglove_schemas():
    for name in ("valet.Status", "valet.RolloutRequest", "foxglove.RawImage", "foxglove.PointCloud", "foxglove.FrameTransforms", "foxglove.CameraCalibration"):
        assert name in messages.REGISTRY
    assert messages.REGISTRY["foxglove.RawImage"] is RawImage


def test_encode_decode_round_trip_carries_the_schema_in_the_encoding():
    depth = np.random.default_rng(0).random((424, 512), dtype=np.float32)
    img = RawImage(width=512, height=424, encoding="32FC1", step=2048, data=depth.tobytes(), frame_id="kinect")
    payload, enc = messages.encode(img)
    assert enc == "application/protobuf;foxglove.RawImage"
    back = messages.decode(payload, enc)
    assert back == img
    assert np.array_equal(np.frombuffer(back.data, np.float32).reshape(424, 512), depth)


@pytest.mark.parametrize(
    "payload,encoding,code",
    [
        (b"\x00\x01", "text/plain", "encoding"),
        (b"\x00\x01", "application/protobuf;no.Such", "schema"),
        (b"\xff\xff\xff\xff", "application/protobuf;valet.Status", "decode"),
        (core_pb2.Status(service="x" * 50).SerializeToString()[:20], "application/protobuf;valet.Status", "decode"),
    ],
)
def test_bad_payloads_raise_decode_error_with_a_cause(payload, encoding, code):
    with pytest.raises(messages.DecodeError) as e:
        messages.decode(payload, encoding)
    assert e.value.code == code


def test_expected_type_is_enforced():
    payload, enc = messages.encode(core_pb2.Scalars(stamp_ns=1))
    with pytest.raises(messages.DecodeError) as e:
        messages.decode(payload, enc, core_pb2.Status)
    assert e.value.code == "type"


def test_file_descriptor_set_is_self_contained():
    fds = descriptor_pb2.FileDescriptorSet.FromString(messages.file_descriptor_set("foxglove.RawImage"))
    names = [f.name for f in fds.file]
    assert names[-1].endswith("RawImage.proto")
    assert any("timestamp" in n for n in names)  # dependency first


def test_generated_modules_are_not_stale():
    assert generate.stale() == []


def test_array_round_trips_raw_bytes_and_refuses_what_does_not_fit():
    for a in (np.arange(12, dtype=np.float32).reshape(3, 4), np.array([True, False]), np.zeros((2, 0), np.uint8),
              np.array(7, dtype=np.int64)):
        back = convert.array_value(convert.array(a))
        assert back.dtype == a.dtype and back.shape == a.shape and np.array_equal(back, a)
    m = convert.array(np.ones(4, np.float32))
    assert len(m.data) == 16  # 4 bytes a value, not a double each
    with pytest.raises(ValueError, match="needs 16 bytes"):
        convert.array_value(sim_pb2.Array(shape=[4], dtype="float32", data=b"\0" * 15))
    with pytest.raises(ValueError, match="dtype 'object'"):
        convert.array_value(sim_pb2.Array(shape=[1], dtype="object", data=b"\0" * 8))
    with pytest.raises(ValueError, match="complex128"):
        convert.array(np.zeros(2, np.complex128))
