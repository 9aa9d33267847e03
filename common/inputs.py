"""How a decoded input sample reaches its handler: on the thread that delivered it, or on a thread of the service.

``inline``: the handler runs on the subscription's delivery thread (microsecond handlers: a
counter, a forward). zenoh-python hands each subscription's samples to a Python thread of its
own through an unbounded channel, so the network thread never waits for a handler (a receive
thread that waits past the 1 s lease loses its link); a slow inline handler therefore stalls
nothing else but falls behind without bound: at 50 ms of work per 10 ms of stream every frame
waits for all those before it (tests/integration/test_service_threads.py: over a second late
within 3 s). ``queue``: samples wait in a queue bounded in bytes and one thread of the service
runs the handler on each, in order; when it is full the delivery thread waits (``block``: nothing
lost, the logger; the backlog then waits in zenoh-python's channel, so memory is bounded only by
``drop``) or the sample is dropped and counted (``drop``). ``latest``: only the newest sample
waits; one replaced before the handler took it is skipped (counted), so a 30 Hz perception that
falls behind works on the freshest frame (at most one handler period old in that test).
Decoding and validation stay on the delivery thread, so a bad sample is counted at once.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import TYPE_CHECKING, Any, Callable, Literal

from google.protobuf.message import Message

from common.bus import RawSample

if TYPE_CHECKING:
    from common.service import Service

InputMode = Literal["inline", "queue", "latest"]
MODES = ("inline", "queue", "latest")
DEFAULT_QUEUE_BYTES = 64 * 1024 * 1024
"""bound of a ``queue`` input, bytes of payload"""

_STOP = object()


class BoundedQueue:
    """A FIFO bounded in bytes: ``put`` blocks while full (back-pressure), ``offer`` refuses instead."""

    def __init__(self, max_bytes: int):
        self._q: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._cv = threading.Condition()
        self._bytes = 0
        self.max_bytes = max_bytes

    def _fits(self, size: int) -> bool:
        return self._bytes == 0 or self._bytes + size <= self.max_bytes

    def put(self, item: Any, size: int) -> None:
        with self._cv:
            self._cv.wait_for(lambda: self._fits(size))
            self._bytes += size
        self._q.put((item, size))

    def offer(self, item: Any, size: int) -> bool:
        """Enqueue unless full; False when the item was refused."""
        with self._cv:
            if not self._fits(size):
                return False
            self._bytes += size
        self._q.put((item, size))
        return True

    def get(self, timeout: float | None = None) -> Any:
        item, size = self._q.get(timeout=timeout)
        with self._cv:
            self._bytes -= size
            self._cv.notify_all()
        return item

    @property
    def bytes(self) -> int:
        return self._bytes

    def empty(self) -> bool:
        return self._q.empty()


class Input:
    """One declared subscription of a service and the way its samples reach the handler."""

    def __init__(
        self,
        service: "Service",
        key_expr: str,
        handler: Callable[[Message | None, RawSample], None],
        *,
        name: str,
        mode: InputMode,
        max_bytes: int,
        when_full: Literal["block", "drop"],
    ):
        if mode not in MODES:
            raise ValueError(f"input mode must be one of {MODES}, got {mode!r}")
        if when_full not in ("block", "drop"):
            raise ValueError(f"when_full must be 'block' or 'drop', got {when_full!r}")
        self.service = service
        self.key_expr = key_expr
        self.name = name
        self.mode = mode
        self.handler = handler
        self.when_full = when_full
        self.handle: object = None
        """the bus subscription"""
        self.dropped = 0
        """queue mode: samples refused because the queue was full (when_full="drop")"""
        self.skipped = 0
        """latest mode: samples replaced by a newer one before the handler took them"""
        self.handled = 0
        self._queue = BoundedQueue(max_bytes) if mode == "queue" else None
        self._slot: tuple[Message | None, RawSample] | None = None
        self._slot_cv = threading.Condition()
        self._closing = False
        self._thread: threading.Thread | None = None
        if mode == "inline":
            self.deliver = handler
        elif mode == "queue":
            self.deliver = self._enqueue if when_full == "block" else self._offer
        else:
            self.deliver = self._replace
        """called on the delivery thread with each decoded, validated sample"""

    # ------------------------------------------------------- delivery thread
    def _enqueue(self, msg, sample: RawSample) -> None:
        self._queue.put((msg, sample), len(sample.payload))  # type: ignore[union-attr]

    def _offer(self, msg, sample: RawSample) -> None:
        if not self._queue.offer((msg, sample), len(sample.payload)):  # type: ignore[union-attr]
            self.dropped += 1

    def _replace(self, msg, sample: RawSample) -> None:
        with self._slot_cv:
            if self._slot is not None:
                self.skipped += 1
            self._slot = (msg, sample)
            self._slot_cv.notify()

    # --------------------------------------------------------- own thread
    def start(self) -> None:
        if self.mode != "inline" and self._thread is None:
            self._thread = threading.Thread(target=self._loop, name=f"input-{self.name}", daemon=True)
            self._thread.start()

    def _take(self) -> tuple[Message | None, RawSample] | object:
        if self._queue is not None:
            return self._queue.get()
        with self._slot_cv:
            self._slot_cv.wait_for(lambda: self._slot is not None or self._closing)
            item, self._slot = self._slot, None
            return _STOP if item is None else item

    def _loop(self) -> None:
        while True:
            item = self._take()
            if item is _STOP:
                break
            self._run(*item)  # type: ignore[misc]
        if self._queue is not None:  # a put that was blocked while intake stopped: still handled
            while not self._queue.empty():
                item = self._queue.get()
                if item is not _STOP:
                    self._run(*item)  # type: ignore[misc]

    def _run(self, msg, sample: RawSample) -> None:
        self.service._handle_input(self.handler, msg, sample)
        self.handled += 1

    def close(self, timeout_s: float) -> bool:
        """After intake stopped: handle what waits (queue: all of it; latest: the newest), end the thread.

        Returns False if the thread did not finish within ``timeout_s``."""
        if self._thread is None:
            return True
        if self._queue is not None:
            self._queue.put(_STOP, 0)
        else:
            with self._slot_cv:
                self._closing = True
                self._slot_cv.notify()
        deadline = time.monotonic() + timeout_s
        self._thread.join(max(0.0, deadline - time.monotonic()))
        return not self._thread.is_alive()

    def metrics(self) -> dict[str, float]:
        if self.mode == "inline":
            return {}
        prefix = f"input/{self.name}/"
        m = {prefix + "handled": float(self.handled)}
        if self.mode == "queue":
            m[prefix + "dropped"] = float(self.dropped)
            m[prefix + "queued_bytes"] = float(self._queue.bytes)  # type: ignore[union-attr]
        else:
            m[prefix + "skipped"] = float(self.skipped)
        return m


def input_name(key_expr: str, namespace: str) -> str:
    """A short, path-safe name of an input for metrics: ``valet/simulator/*/camera/kinect/depth`` ->
    ``simulator.any.camera.kinect.depth``; ``valet/**`` -> ``all``."""
    rel = key_expr.removeprefix(namespace + "/")
    parts = ["all" if p == "**" else "any" if p == "*" else p.replace("*", "any") for p in rel.split("/")]
    return ".".join(parts) or "all"
