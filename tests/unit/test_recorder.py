"""MCAP recorder, recovery and the Rerun view, on real files (no network)."""

import collections
import os

import numpy as np
import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from rerun.chunk import RrdReader

from common import keys, messages
from common.messages import core_pb2
from services.logger.recorder import McapRecorder, SchemaConflict
from services.logger.recover import recover
from common.messages import convert
from common.messages.convert import image_array
from services.logger.rerun_view import RerunStreamer
from services.synth.service import SynthConfig, SynthService
from common.testing import FakeBus

K_SCALARS = keys.stream("src", "src-0", "scalars")
K_DEPTH = keys.stream("src", "src-0", "camera/kinect/depth")


def depth_msg(i):
    d = np.full((424, 512), 1.0 + i * 1e-3, np.float32)
    return RawImage(width=512, height=424, encoding="32FC1", step=2048, data=d.tobytes())


def read_all(path):
    with open(path, "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(c.topic, s.name, m.data, m.log_time, m.publish_time, p) for s, c, m, p in r.iter_decoded_messages()]


def test_round_trip_with_schemas_and_times(tmp_path):
    rec = McapRecorder(tmp_path, prefix="t")
    sent = []
    for i in range(50):
        m = core_pb2.Scalars(stamp_ns=i, values={"v": float(i)})
        payload, enc = messages.encode(m)
        rec.write(K_SCALARS, messages.schema_name(enc), payload, log_time_ns=1000 + i, publish_time_ns=i)
        sent.append(payload)
    payload, _ = messages.encode(depth_msg(0))
    rec.write(K_DEPTH, "foxglove.RawImage", payload, log_time_ns=5000, publish_time_ns=0)
    rec.close()
    got = read_all(rec.files[0])
    assert [g[2] for g in got if g[0] == K_SCALARS] == sent
    assert [g[5].values["v"] for g in got if g[0] == K_SCALARS] == [float(i) for i in range(50)]
    assert [g[1] for g in got if g[0] == K_DEPTH] == ["foxglove.RawImage"]
    assert got[0][3] == 1000 and got[0][4] == 0


def test_schema_is_locked_per_key(tmp_path):
    rec = McapRecorder(tmp_path)
    rec.write(K_SCALARS, "valet.Scalars", b"", log_time_ns=1, publish_time_ns=1)
    with pytest.raises(SchemaConflict, match="locked to valet.Scalars"):
        rec.write(K_SCALARS, "valet.Status", b"", log_time_ns=2, publish_time_ns=2)
    rec.rotate()
    with pytest.raises(SchemaConflict):  # the lock survives rotation
        rec.write(K_SCALARS, "valet.Status", b"", log_time_ns=3, publish_time_ns=3)
    rec.close()
    assert sum(len(read_all(f)) for f in rec.files) == 1


def test_rotation_by_size_keeps_every_message(tmp_path):
    rec = McapRecorder(tmp_path, rotate_bytes=2_000_000)
    payload, _ = messages.encode(depth_msg(0))  # 868 KB each
    for i in range(7):
        rec.write(K_DEPTH, "foxglove.RawImage", payload, log_time_ns=i, publish_time_ns=i)
    rec.close()
    assert len(rec.files) == 3  # 3 + 3 + 1 frames of 868 KB
    assert sum(len(read_all(f)) for f in rec.files) == 7


def test_flushed_prefix_of_a_cut_file_is_recovered(tmp_path):
    rec = McapRecorder(tmp_path, flush_period_s=0.0)
    for i in range(100):
        payload, _ = messages.encode(core_pb2.Blob(seq=i, data=os.urandom(100)))
        rec.write(K_SCALARS, "valet.Blob", payload, log_time_ns=i, publish_time_ns=i)
        if i == 59:
            rec.maybe_flush()
            cut = rec.files[0].stat().st_size
    rec.maybe_flush()
    # simulate kill -9: the file as it stood at the flush after message 59, plus a torn tail
    data = rec.files[0].read_bytes()
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(data[: cut + 37])
    rec.close()
    fixed = tmp_path / "fixed.mcap"
    stats = recover(broken, fixed)
    assert stats.truncated and stats.messages == 60
    seqs = [p.seq for *_, p in read_all(fixed)]
    assert seqs == list(range(60))


def test_rerun_streamer_writes_expected_entities(tmp_path):
    rrd = tmp_path / "v.rrd"
    bus = FakeBus()
    synth = SynthService(bus, SynthConfig())
    synth.publish_frame(0.5, 500_000_000)
    synth.tick()  # scalars
    view = RerunStreamer(rrd_path=str(rrd))
    for s in bus.sent:
        view.log(s.key, messages.decode(s.payload, s.encoding), log_time_ns=s.timestamp_ns)
    view.log(keys.status("synth", "synth-0"), synth.status(), log_time_ns=1)
    view.close()
    rows = collections.Counter()
    for chunk in RrdReader(rrd).stream():
        rows[chunk.entity_path] += chunk.num_rows
    for entity in ("/synth-0/camera/kinect/depth", "/synth-0/camera/kinect/rgb", "/synth-0/points",
                   "/synth-0/tf/camera", "/synth-0/tf/sphere", "/synth-0/camera/kinect",
                   "/synth-0/scalars", "/synth-0/status"):
        assert rows[entity] >= 1, entity


def test_image_array_rejects_short_buffers():
    m = RawImage(width=4, height=4, encoding="32FC1", step=16, data=b"\x00" * 10)
    with pytest.raises(ValueError, match="needs 64 bytes"):
        image_array(m)
    m.data = np.arange(16, dtype=np.float32).tobytes()
    arr = image_array(m)
    assert arr.dtype == np.float32 and arr.shape == (4, 4) and arr[3, 3] == 15.0


def test_rerun_opens_the_recorded_mcap(tmp_path):
    """Rerun reads our chunked MCAP with its Foxglove/protobuf decoders (what `rerun FILE.mcap` does): a colour image
    and a float depth image come back pixel for pixel (Rerun shows 32FC1 depth as a plain float image, not DepthImage)."""
    from rerun.chunk import McapReader

    rgb = (np.arange(12 * 16 * 3) % 251).astype(np.uint8).reshape(12, 16, 3)
    depth = np.linspace(0.5, 2.0, 12 * 16, dtype=np.float32).reshape(12, 16)
    k_rgb = K_DEPTH.replace("depth", "rgb")
    rec = McapRecorder(tmp_path)
    for i in range(3):
        for key, img in ((K_DEPTH, depth + i), (k_rgb, rgb)):
            payload, _ = messages.encode(convert.image_message(img, frame_id="cam", stamp_ns=i))
            rec.write(key, "foxglove.RawImage", payload, log_time_ns=10 + i, publish_time_ns=i)
    rec.close()
    images = collections.defaultdict(list)
    for chunk in McapReader(rec.files[0]).stream():
        batch = chunk.to_record_batch()
        if "Image:buffer" in batch.schema.names:
            for buf, fmt in zip(batch.column("Image:buffer").to_pylist(), batch.column("Image:format").to_pylist()):
                images[chunk.entity_path].append((bytes(buf[0]), fmt[0]))
    assert len(images["/" + K_DEPTH]) == 3 and len(images["/" + k_rgb]) == 3
    buf, fmt = images["/" + k_rgb][0]
    assert (fmt["width"], fmt["height"]) == (16, 12)
    np.testing.assert_array_equal(np.frombuffer(buf, np.uint8).reshape(12, 16, 3), rgb)
    for i, (buf, fmt) in enumerate(sorted(images["/" + K_DEPTH], key=lambda x: np.frombuffer(x[0], np.float32)[0])):
        assert (fmt["width"], fmt["height"]) == (16, 12)
        np.testing.assert_array_equal(np.frombuffer(buf, np.float32).reshape(12, 16), depth + i)


def test_rotation_by_time_at_a_flush(tmp_path):
    rec = McapRecorder(tmp_path, rotate_seconds=30.0, flush_period_s=0.05)
    payload, _ = messages.encode(core_pb2.Blob(seq=1))
    rec.write(K_SCALARS, "valet.Blob", payload, log_time_ns=1, publish_time_ns=1)
    t_open = rec._opened_at
    assert rec.maybe_flush(now=t_open + 1.0) and len(rec.files) == 1  # flushed, too young to rotate
    assert rec.maybe_flush(now=t_open + 31.0) and len(rec.files) == 2  # 30 s old: rotated
    rec.write(K_SCALARS, "valet.Blob", payload, log_time_ns=2, publish_time_ns=2)
    rec.close()
    assert [len(read_all(f)) for f in rec.files] == [1, 1]
