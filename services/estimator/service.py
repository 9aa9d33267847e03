"""Estimator service: perception's ``features`` in -> the cloth state (``valet.ClothState``) out, by a trained shared GP-LVM.

In: ``<ns>/perception/*/features`` (``valet.ClothFeatures``) on a ``latest`` input (a slow frame is
skipped, never queued). Each frame of the model's descriptor kind goes through the temporal tracker of
its camera worker (``services.estimator.model.Tracker``) and out as ``cloth_state`` with the frame's
stamp. Frames without descriptors are counted (``no_descriptors``); descriptors of another kind or
length, or with NaN, are refused with one line, counted, and the next frame is served. Queryable
``infer``: one feature vector in, its MAP state out (no temporal state). Without a model file the
service runs and answers ``infer`` with a ``state`` error.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from common import keys, topology
from common.bus import Bus, RawSample
from common.errors import ServiceError
from common.messages import estimator_pb2, perception_pb2
from common.queries import QueryContext
from common.service import Service
from services.estimator import dataset
from services.estimator.model import ModelFile, Tracker

@dataclass(frozen=True)
class EstimatorConfig:
    """Estimator: the cloth state from depth features."""

    model: str = ""
    """model file written by `valet estimator train` ("" runs without one: `infer` answers an error)"""
    source: str = "perception"
    """service whose `features` are read"""
    steps: int = 20
    """L-BFGS iterations of the temporal tracker per frame"""

    def validate(self) -> None:
        if self.model and not Path(self.model).is_file():
            raise ValueError(f"model: no such file {self.model!r}")
        if self.steps < 1:
            raise ValueError(f"steps: must be >= 1, got {self.steps}")


def _pose_names(pose: str) -> list[str]:
    if pose == "topology":
        return list(topology.POSE_NAMES)
    return [f"{topology.MARKER_NAMES[i]}/{axis}" for i in dataset.CLOTH_MARKERS for axis in "xyz"]


class EstimatorService(Service):
    name = "estimator"
    config_class = EstimatorConfig

    def __init__(self, bus: Bus, config: EstimatorConfig | None = None, **kw):
        config = config or EstimatorConfig()
        config.validate()
        super().__init__(bus, config, **kw)
        torch.set_num_threads(1)  # one thread a process: torch's two threads contend with the other services here
        try:
            self.model = ModelFile.load(Path(config.model)) if config.model else None
        except ValueError as exc:
            raise ValueError(f"model: {exc}") from None
        self.cloth_state = self.output(keys.Topic.CLOTH_STATE, estimator_pb2.ClothState)
        self._trackers: dict[str, Tracker] = {}
        self.frames = 0
        self.no_descriptors = 0
        self.input(keys.any_instance(config.source, keys.Topic.FEATURES, ns=self.namespace), self._on_features,
                   perception_pb2.ClothFeatures, mode="latest", name="features")
        self.queryable(keys.Topic.INFER, self._on_infer, estimator_pb2.InferRequest)

    def _vector(self, kind: str, values) -> np.ndarray:
        if self.model is None:
            raise ServiceError("state", "no model loaded (start the estimator with --model FILE)")
        y = np.asarray(values, np.float64)
        try:
            self.model.check_features(kind, len(y))
        except ValueError as exc:
            raise ServiceError("features", str(exc)) from None
        if not np.isfinite(y).all():
            raise ServiceError("features", f"{int((~np.isfinite(y)).sum())} of {len(y)} feature values are not finite")
        return y

    def _state(self, x: np.ndarray, stamp: int, source: str, method: str) -> estimator_pb2.ClothState:
        m = self.model
        mean, var = m.model.predict_z(x[None])
        return estimator_pb2.ClothState(stamp_ns=stamp, source=source, pose=m.pose, names=_pose_names(m.pose),
                                        values=mean[0].tolist(), variance=float(var[0]), latent=x.tolist(),
                                        method=method, kind=m.kind)

    def _on_features(self, msg: perception_pb2.ClothFeatures, sample: RawSample) -> None:
        if self.model is None:
            return
        values = getattr(msg, self.model.kind)
        if not len(values):
            self.no_descriptors += 1
            return
        y = self._vector(self.model.kind, values)
        tracker = self._trackers.get(msg.source)
        if tracker is None:
            tracker = self._trackers[msg.source] = Tracker(self.model.model, steps=self.config.steps)
        x = tracker.step(y)
        self.frames += 1
        self.cloth_state.publish(self._state(x, msg.stamp_ns, msg.source, "temporal"))

    def _on_infer(self, req: estimator_pb2.InferRequest, ctx: QueryContext) -> estimator_pb2.ClothState:
        y = self._vector(req.kind, req.features)
        m = self.model.model
        x_sy = m.infer_shared(y)
        candidates = m.candidates_x_z()
        _, var = m.predict_z(m._full(x_sy, candidates))
        x = np.concatenate([x_sy, candidates[int(np.argmin(var))]])
        return self._state(x, 0, "", "map")

    def metrics(self) -> dict[str, float]:
        return {"frames": float(self.frames), "no_descriptors": float(self.no_descriptors)}
