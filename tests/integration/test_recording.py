"""A launched system records everything: 10,000 small messages and 300 depth frames, MCAP and .rrd."""

import hashlib
import time

import numpy as np
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader

from common import keys, messages
from common.messages import core_pb2
from common.transport import TransportConfig, open_session
from tests import rrd_tools
from tests.integration.conftest import free_port, launched, logger_state, logger_table, publisher, wait_alive, wait_until, write_system

N_SMALL = 10_000
N_DEPTH = 300
H, W = 424, 512


def depth_frame(i: int) -> RawImage:
    rng = np.random.default_rng(i)
    d = rng.uniform(0.5, 4.5, size=(H, W)).astype(np.float32)
    d[rng.random((H, W)) < 0.02] = 0.0  # invalid pixels
    m = RawImage(frame_id="kinect", width=W, height=H, encoding="32FC1", step=W * 4, data=d.tobytes())
    m.timestamp.seconds, m.timestamp.nanos = divmod(i * 33_333_333, 1_000_000_000)
    return m


def small(i: int) -> core_pb2.Blob:
    return core_pb2.Blob(stamp_ns=i, seq=i, data=i.to_bytes(4, "little") * 4)


def test_launched_logger_records_every_message_and_rerun_entities(tmp_path):
    port = free_port()
    system = write_system(tmp_path / "sys.toml", port, logger_table(tmp_path / "rec", rrd=True, rerun_queue=512))
    with launched(system, tmp_path) as proc:
        with open_session(TransportConfig(connect=(f"tcp/127.0.0.1:{port}",))) as s:
            wait_alive(s, "logger", "logger-0", timeout=90, proc=proc)
            k_small = keys.stream("client", "client-0", "blob")
            k_depth = keys.stream("client", "client-0", keys.Topic.CAMERA_DEPTH)
            p_small = publisher(s, k_small, core_pb2.Blob)
            p_depth = publisher(s, k_depth, RawImage)
            digests = {}
            for i in range(N_DEPTH):
                payload = depth_frame(i).SerializeToString()
                digests[i] = hashlib.sha256(payload).digest()
                p_depth.put(payload)
                for j in range(i * N_SMALL // N_DEPTH, (i + 1) * N_SMALL // N_DEPTH):
                    p_small.put(small(j).SerializeToString())
            wait_until(lambda: logger_state(s).messages >= N_SMALL + N_DEPTH, 120, "logger to record everything")
            state = logger_state(s)
        stop_at = time.monotonic()
    assert proc.returncode == 0, proc.stdout.read()
    assert time.monotonic() - stop_at < 60

    seen_small, seen_depth = [], 0
    for f in state.files:
        with open(f, "rb") as fh:
            for schema, channel, msg in make_reader(fh).iter_messages():
                if channel.topic == k_small:
                    assert schema.name == "valet.Blob"
                    b = messages.decode(msg.data, "application/protobuf;valet.Blob")
                    assert b == small(b.seq)
                    seen_small.append(b.seq)
                elif channel.topic == k_depth:
                    assert schema.name == "foxglove.RawImage"
                    img = messages.decode(msg.data, "application/protobuf;foxglove.RawImage")
                    i = img.timestamp.seconds * 1_000_000_000 + img.timestamp.nanos
                    idx = round(i / 33_333_333)
                    assert hashlib.sha256(msg.data).digest() == digests[idx]
                    assert np.array_equal(np.frombuffer(img.data, np.float32), np.frombuffer(depth_frame(idx).data, np.float32))
                    assert msg.publish_time == i and msg.log_time > 1_600_000_000 * 10**9  # stamp / Zenoh time
                    seen_depth += 1
    assert sorted(seen_small) == list(range(N_SMALL))
    assert seen_small == sorted(seen_small)  # order kept on one key
    assert seen_depth == N_DEPTH

    view = rrd_tools.read(state.rrd_path)
    assert view.rows["/client-0/camera/kinect/depth"] > 0  # the view may drop frames under load; the MCAP may not
    assert view.rows["/logger-0/status"] > 0
    assert "EncodedDepthImage:meter" in view.columns["/client-0/camera/kinect/depth"]  # millimetre PNG, with its scale
