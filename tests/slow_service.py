"""A test service with one heavy input (50 ms of work a sample, by default) and one light one.

``python -m tests.slow_service --input-mode latest|queue|inline [--work-ms 50]``: the heavy handler on
``<ns>/src/src-0/frames`` runs in the given input mode and measures the age of each frame it takes;
the light input ``<ns>/src/src-0/ticks`` (inline) measures how late each tick arrives (stamps are
the sender's wall clock, same host). Its status metrics report both, so a test can see whether the
heavy work delays the rest and how fresh the frames it works on are.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from common import keys
from common.messages import core_pb2
from common.runner import service_main
from common.service import Service


@dataclass(frozen=True)
class SlowConfig:
    input_mode: str = "latest"
    """input mode of the heavy input"""
    work_ms: float = 50.0
    """work per heavy sample, milliseconds"""


class SlowService(Service):
    name = "slow"
    config_class = SlowConfig

    def __init__(self, bus, config: SlowConfig, *, instance: str = "slow-0", namespace: str = keys.DEFAULT_NAMESPACE, **kw):
        super().__init__(bus, config, instance=instance, namespace=namespace, status_period_s=0.25, **kw)
        self.heavy = 0
        self.delays_ms: list[float] = []
        self.ages_ms: list[float] = []
        self._m = np.random.default_rng(0).standard_normal((64, 64))
        self.input(keys.stream("src", "src-0", "frames", ns=namespace), self._on_frame, core_pb2.Scalars, mode=config.input_mode,
                   name="frames")
        self.input(keys.stream("src", "src-0", "ticks", ns=namespace), self._on_tick, core_pb2.Scalars, name="ticks")

    def _on_frame(self, msg, sample) -> None:
        self.ages_ms.append((time.time_ns() - msg.stamp_ns) / 1e6)
        end = time.perf_counter() + self.config.work_ms / 1000.0
        while time.perf_counter() < end:  # CPU work, part in numpy (GIL released), part in Python
            self._m = np.tanh(self._m @ self._m.T * 1e-3)
        self.heavy += 1

    def _on_tick(self, msg, sample) -> None:
        self.delays_ms.append((time.time_ns() - msg.stamp_ns) / 1e6)

    def metrics(self) -> dict[str, float]:
        d = np.asarray(self.delays_ms[-2000:]) if self.delays_ms else np.zeros(1)
        a = np.asarray(self.ages_ms[-2000:]) if self.ages_ms else np.zeros(1)
        return {"frames_handled": float(self.heavy), "ticks": float(len(self.delays_ms)),
                "tick_delay_p95_ms": float(np.percentile(d, 95)), "tick_delay_max_ms": float(d.max()),
                "frame_age_p95_ms": float(np.percentile(a, 95)), "frame_age_max_ms": float(a.max())}


main = service_main(SlowService)

if __name__ == "__main__":
    sys.exit(main())
