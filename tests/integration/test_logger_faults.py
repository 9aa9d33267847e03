"""The logger under hostile input on logged keys and its queryable (kill -9 and recovery: tests/integration/test_faults.py)."""


import numpy as np
import zenoh
from mcap.reader import make_reader

from common import keys, messages
from common.messages import core_pb2
from tests.integration.conftest import logger_state, publisher, spawn_service, stop_process, wait_alive, wait_until


def _read_blobs(path, key):
    out = []
    with open(path, "rb") as f:
        for _, channel, msg in make_reader(f).iter_messages():
            if channel.topic == key:
                out.append(messages.decode(msg.data, "application/protobuf;valet.Blob"))
    return out


def _random_not_protobuf(rng, n, cls):
    while True:  # random bytes that do not happen to parse
        b = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        try:
            messages.decode(b, messages.encoding_of(cls))
        except messages.DecodeError:
            return b


def test_hostile_input_is_counted_and_loses_nothing(router, tmp_path):
    session, endpoint = router
    rec = tmp_path / "rec"
    proc = spawn_service("logger", "--connect", endpoint, "--output-dir", str(rec), "--no-rrd", cwd=tmp_path)
    try:
        wait_alive(session, "logger", "logger-0", proc=proc)
        rng = np.random.default_rng(7)
        key = keys.stream("client", "client-0", "blob")
        ctl = keys.queryable("logger", "logger-0", keys.Topic.CONTROL)
        good = publisher(session, key, core_pb2.Blob)
        blob_enc = messages.encoding_of(core_pb2.Blob)
        truncated = core_pb2.Blob(seq=5, data=b"y" * 200).SerializeToString()[:60]
        huge = b"\x00" * (64 * 1024 * 1024)
        hostile = [
            (_random_not_protobuf(rng, 300, core_pb2.Blob), blob_enc),
            (truncated, blob_enc),
            (b"hello", "text/plain"),
            (b"\x08\x01", "application/protobuf;evil.Unknown"),
            (huge, blob_enc),
        ]
        seq = 0
        for payload, enc in hostile:
            for _ in range(3):
                good.put(core_pb2.Blob(seq=seq).SerializeToString())
                seq += 1
            session.put(key, payload, encoding=zenoh.Encoding(enc), congestion_control=zenoh.CongestionControl.BLOCK)
        for _ in range(3):
            good.put(core_pb2.Blob(seq=seq).SerializeToString())
            seq += 1
        # the same on the queryable: each answered with an error reply naming the cause
        ctl_enc = messages.encoding_of(core_pb2.LoggerControl)
        bad_queries = [
            (_random_not_protobuf(rng, 300, core_pb2.LoggerControl), ctl_enc, "decode"),
            (core_pb2.LoggerControl(command="status" * 20).SerializeToString()[:30], ctl_enc, "decode"),
            (b"hello", "text/plain", "encoding"),
            (b"\x08\x01", "application/protobuf;evil.Unknown", "schema"),
            (huge, ctl_enc, "size"),
            (core_pb2.LoggerControl(command="format-disk").SerializeToString(), ctl_enc, "validation"),
        ]
        for payload, enc, code in bad_queries:
            replies = list(session.get(ctl, payload=payload, encoding=zenoh.Encoding(enc), timeout=20))
            assert len(replies) == 1 and replies[0].err is not None, code
            err = messages.decode(replies[0].err.payload.to_bytes(), str(replies[0].err.encoding), core_pb2.ErrorReply)
            assert err.code == code, (err.code, err.message)
        # still up and serving
        wait_until(lambda: logger_state(session).messages >= seq, 30, "good messages recorded")

        def status_errors():
            got = {}
            sub = session.declare_subscriber(keys.status("logger", "logger-0"), lambda s: got.setdefault("s", s.payload.to_bytes()))
            wait_until(lambda: "s" in got, 5, "a status message")
            sub.undeclare()
            st = messages.decode(got["s"], messages.encoding_of(core_pb2.Status), core_pb2.Status)
            return st if sum(st.error_counts.values()) >= 11 else None

        st = wait_until(status_errors, 10, "errors in status")
        assert st.error_counts["decode"] >= 4 and st.error_counts["encoding"] >= 2
        assert st.error_counts["schema"] >= 2 and st.error_counts["size"] >= 2 and st.error_counts["validation"] >= 1
        assert proc.poll() is None
    finally:
        assert stop_process(proc) == 0
    blobs = [b.seq for f in sorted(rec.glob("*.mcap")) for b in _read_blobs(f, key)]
    assert blobs == list(range(seq))
