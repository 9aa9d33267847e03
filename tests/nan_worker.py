"""A hostile rollout worker for tests: it registers as a ``simulator`` and answers every rollout with a NaN reward.

``python -m tests.nan_worker --connect E --instance bad-0``: demonstrations are answered with the scripted
demonstrator's trajectory (so a learner gets through its preparation), every other rollout with
``total_reward = NaN``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from common import keys
from common.messages import sim_pb2
from common.runner import service_main
from common.service import Service
from services.simulator.dressing import demonstrator
from services.simulator.dressing.params import DressingParams


@dataclass(frozen=True)
class NanConfig:
    pass


class NanWorker(Service):
    name = "simulator"
    config_class = NanConfig

    def __init__(self, bus, config: NanConfig, **kw):
        super().__init__(bus, config, **kw)
        self.queryable(keys.Topic.ROLLOUT, self._on_rollout, sim_pb2.RolloutRequest)

    def _on_rollout(self, req: sim_pb2.RolloutRequest, ctx) -> sim_pb2.RolloutResult:
        res = sim_pb2.RolloutResult(episode_id=req.episode_id, world=req.world, worker=self.instance, seed=req.seed)
        if req.demonstration:
            p = DressingParams(cloth=False, shoulder_inclination_deg=req.params.get("shoulder_inclination_deg", 75.0))
            demo = np.asarray(demonstrator.demo_trajectory(p))
            res.trajectory.CopyFrom(sim_pb2.Trajectory(dof=14, positions=demo.ravel().tolist(), dt_ns=20_000_000))
        else:
            res.total_reward = math.nan
        return res


main = service_main(NanWorker)

if __name__ == "__main__":
    sys.exit(main())
