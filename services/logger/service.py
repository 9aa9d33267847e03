"""Logger service: every sample under ``<ns>/**`` in; MCAP files (and a Rerun stream/.rrd) out.

Samples are decoded (to reject what is not a valid message of the schema its encoding names) on
the Zenoh thread, then wait in the base's ``queue`` input (bounded in bytes) for the writer
thread: a full queue blocks the subscriber, which back-pressures publishers (congestion control
BLOCK) instead of losing samples. The writer hands what Rerun shows to a second, dropping queue
(the MCAP is the record; Rerun is the view). The main thread's tick flushes an idle file.
Queryable ``control``: ``valet.LoggerControl`` -> ``valet.LoggerState`` (status, rotate, stop, start).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from google.protobuf.message import Message

from common import keys
from common.bus import Bus, RawSample
from common.messages import core_pb2
from common.inputs import BoundedQueue
from common.service import QueryContext, Service, ServiceError
from services.logger.recorder import McapRecorder, SchemaConflict
from services.logger import blueprint
from services.logger.rerun_view import RerunStreamer

_STOP = object()


@dataclass(frozen=True)
class LoggerConfig:
    """Logger: records every key of the namespace to MCAP and streams it to Rerun."""

    output_dir: Path = Path("out/recordings")
    """Directory of the MCAP and .rrd files."""
    prefix: str = "valet"
    """File name prefix: <prefix>-<start time>-<index>.mcap."""
    subscribe: str = "**"
    """Key expression to record, relative to the namespace."""
    rotate_mb: float = 1024.0
    """Start a new MCAP file after this many MiB of payload (0: never)."""
    rotate_s: float = 0.0
    """Start a new MCAP file after this many seconds (0: never)."""
    chunk_mb: float = 4.0
    """MCAP chunk size, MiB (a chunk is also closed at every flush)."""
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    """Chunk compression."""
    flush_ms: float = 50.0
    """Flush period, milliseconds: a kill -9 loses at most about this much (issue 2 asks <= 100)."""
    queue_mb: float = 256.0
    """Bound of the write queue, MiB; when full, intake blocks (back-pressure, no loss)."""
    rrd: bool = True
    """Save a .rrd beside the MCAP."""
    rerun_connect: str = ""
    """Stream live to a Rerun viewer at this gRPC URL (e.g. rerun+http://127.0.0.1:9876/proxy)."""
    rerun_serve: bool = False
    """Serve the recording live: a Rerun gRPC endpoint, and Rerun's web viewer on rerun_web_port (its address is logged)."""
    rerun_grpc_port: int = 9876
    """Port of the served gRPC endpoint (0: any free port)."""
    rerun_web_port: int = 9090
    """Port of the served web viewer (0: serve no web viewer, only gRPC)."""
    rerun_queue: int = 256
    """Messages waiting for Rerun before new ones are dropped from the view (never from the MCAP)."""
    blueprint: tuple[str, ...] = ("simulator", "logger")
    """Sections of the Rerun layout: services whose services/<name>/view.py adds panels (or module:function)."""
    jpeg_quality: int = 90
    """Quality of the colour images in the .rrd (JPEG, 1-100; the MCAP keeps them raw)."""
    rrd_images: Literal["compressed", "raw"] = "compressed"
    """Images in the Rerun view: JPEG colour and 16-bit millimetre PNG depth, or the raw pixels (about 15x larger)."""

    def validate(self) -> None:
        for name in ("rotate_mb", "rotate_s", "chunk_mb", "queue_mb"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not 0 < self.flush_ms <= 10_000:
            raise ValueError(f"flush_ms: must be in (0, 10000], got {self.flush_ms}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: must be in [1, 100], got {self.jpeg_quality}")
        for name in ("rerun_grpc_port", "rerun_web_port"):
            if not 0 <= getattr(self, name) <= 65535:
                raise ValueError(f"{name}: must be a port in [0, 65535], got {getattr(self, name)}")
        blueprint.load_sections(self.blueprint)
        if self.chunk_mb <= 0:
            raise ValueError(f"chunk_mb: must be > 0, got {self.chunk_mb}")


def _publish_time(msg: Message, log_time_ns: int) -> int:
    stamp = getattr(msg, "stamp_ns", None)
    if stamp:
        return int(stamp)
    fields = msg.DESCRIPTOR.fields_by_name
    if "timestamp" in fields and msg.HasField("timestamp"):
        return msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos
    return log_time_ns


class LoggerService(Service):
    name = "logger"
    config_class = LoggerConfig

    def __init__(self, bus: Bus, config: LoggerConfig, *, instance: str = "logger-0", namespace: str = keys.DEFAULT_NAMESPACE, **kw):
        super().__init__(bus, config, instance=instance, namespace=namespace, **kw)
        # Rerun's queue is bounded in messages (what the view lags by), not bytes; it drops when full.
        self._rerun_queue = BoundedQueue(max(1, config.rerun_queue))
        self._rerun_dropped = 0
        self._recorder: McapRecorder | None = None
        self._rerun: RerunStreamer | None = None
        self._files: list[Path] = []
        self._rrd_path = ""
        self._rec_lock = threading.Lock()
        self._rerun_thread: threading.Thread | None = None
        self.input(f"{namespace}/{config.subscribe}", self._on_sample, mode="queue",
                   max_bytes=int(config.queue_mb * 1024 * 1024), when_full="block", name="record")
        self.queryable(keys.Topic.CONTROL, self._on_control, core_pb2.LoggerControl, workers=0)
        self._start_recording()

    # -------------------------------------------------------------- writer
    def _on_sample(self, msg: Message, sample: RawSample) -> None:
        """On the input's thread: one sample into the MCAP, and to Rerun when it has a view."""
        log_time = sample.timestamp_ns or time.time_ns()
        key, schema = sample.key, msg.DESCRIPTOR.full_name
        with self._rec_lock:
            rec = self._recorder
            if rec is not None:
                try:
                    rec.write(key, schema, sample.payload, log_time_ns=log_time, publish_time_ns=_publish_time(msg, log_time))
                except SchemaConflict as exc:
                    self.record_error("schema_conflict", key, str(exc))
                rec.maybe_flush()
        if self._rerun is not None and self._rerun.shows(schema):
            if not self._rerun_queue.offer((key, msg, log_time), 1):
                self._rerun_dropped += 1

    def tick(self) -> None:
        """Main thread, every 10 ms: flush a file that no sample came to (a kill -9 loses <= flush_ms)."""
        with self._rec_lock:
            if self._recorder is not None:
                self._recorder.maybe_flush()

    def _rerun_loop(self) -> None:
        while True:
            item = self._rerun_queue.get()
            if item is _STOP:
                break
            key, msg, log_time = item
            try:
                self._rerun.log(key, msg, log_time_ns=log_time)  # type: ignore[union-attr]
            except Exception as exc:  # a message Rerun cannot show is still recorded
                self.record_error("rerun", key, f"{type(exc).__name__}: {exc}")

    # ------------------------------------------------------------- control
    def _start_recording(self) -> None:
        c = self.config
        with self._rec_lock:
            if self._recorder is not None:
                return
            self._recorder = McapRecorder(
                c.output_dir,
                prefix=c.prefix,
                rotate_bytes=int(c.rotate_mb * 1024 * 1024),
                rotate_seconds=c.rotate_s,
                chunk_size=int(c.chunk_mb * 1024 * 1024),
                compression=c.compression,
                flush_period_s=c.flush_ms / 1000.0,
            )
        if self._rerun is None and (c.rrd or c.rerun_connect or c.rerun_serve):
            first = self._recorder.files[0]
            self._rrd_path = str(first.with_suffix(".rrd")) if c.rrd else ""
            self._rerun = RerunStreamer(connect=c.rerun_connect, serve=c.rerun_serve, grpc_port=c.rerun_grpc_port,
                                        web_port=c.rerun_web_port, rrd_path=self._rrd_path, sections=c.blueprint,
                                        jpeg_quality=c.jpeg_quality, compress_images=c.rrd_images == "compressed")
            if self._rerun.web_url:
                self.log.info("rerun: open %s in a browser (add &renderer=webgl without a GPU)", self._rerun.web_url)
            elif self._rerun.serve_url:
                self.log.info("rerun: serving at %s (rerun --connect %s)", self._rerun.serve_url, self._rerun.serve_url)

    def _stop_recording(self) -> None:
        with self._rec_lock:
            if self._recorder is not None:
                self._recorder.close()
                self._files.extend(p for p in self._recorder.files if p not in self._files)
                self._recorder = None

    def files(self) -> list[Path]:
        with self._rec_lock:
            live = self._recorder.files if self._recorder is not None else []
            return self._files + [p for p in live if p not in self._files]

    def logger_state(self) -> core_pb2.LoggerState:
        with self._rec_lock:
            rec = self._recorder
            msg = core_pb2.LoggerState(
                stamp_ns=time.time_ns(),
                recording=rec is not None,
                mcap_path=str(rec.path) if rec is not None and rec.path else "",
                rrd_path=self._rrd_path,
                messages=rec.messages if rec else 0,
                bytes=rec.bytes if rec else 0,
            )
        msg.files.extend(str(p) for p in self.files())
        return msg

    def _on_control(self, req: core_pb2.LoggerControl, ctx: QueryContext) -> core_pb2.LoggerState:
        cmd = req.command or "status"
        if cmd == "rotate":
            with self._rec_lock:
                if self._recorder is None:
                    raise ServiceError("state", "not recording")
                self._recorder.rotate()
        elif cmd == "stop":
            self._stop_recording()
        elif cmd == "start":
            self._start_recording()
        elif cmd != "status":
            raise ServiceError("validation", f"unknown command {cmd!r} (status, rotate, stop, start)")
        return self.logger_state()

    def metrics(self) -> dict[str, float]:
        with self._rec_lock:
            rec = self._recorder
            m = {
                "messages": float(rec.messages if rec else 0),
                "bytes": float(rec.bytes if rec else 0),
                "files": float(len(rec.files) if rec else 0),
            }
        m["rerun_dropped"] = float(self._rerun_dropped)
        m["rerun_logged"] = float(self._rerun.logged if self._rerun else 0)
        return m

    # ----------------------------------------------------------- lifecycle
    def on_start(self) -> None:
        if self._rerun is not None:
            self._rerun_thread = threading.Thread(target=self._rerun_loop, name="rerun", daemon=True)
            self._rerun_thread.start()
        for p in self.files():
            self.log.info("recording to %s", p)

    def on_stop(self) -> None:
        # The base stopped intake and drained the queue before this: SIGTERM loses nothing that reached the logger.
        self._stop_recording()
        if self._rerun is not None:
            self._rerun_queue.put(_STOP, 0)
            if self._rerun_thread is not None:
                self._rerun_thread.join(timeout=60)
            done = self._rerun.close()
            if done:
                self.log.info("rerun: %s", done)
        for p in self.files():
            self.log.info("wrote %s", p)
        if self._rrd_path:
            self.log.info("wrote %s", self._rrd_path)
