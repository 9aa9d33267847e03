"""Estimator service: perception's ``features`` in -> the cloth state (``valet.ClothState``) out, by a trained shared GP-LVM.

In: ``<ns>/perception/*/features`` (``valet.ClothFeatures``) on a ``latest`` input (a slow frame is
skipped, never queued). Each frame of the model's descriptor kind goes through the temporal tracker of
its camera worker (``services.estimator.model.Tracker``) and out as ``cloth_state`` with the frame's
stamp. Frames without descriptors are counted (``no_descriptors``); descriptors of another kind or
length, or with NaN, are refused with one line, counted, and the next frame is served. Queryable
``infer``: one feature vector in, its MAP state out (no temporal state). Queryable ``train``
(``valet.TrainRequest``): fits a model on recordings the service's host can read, writes its file and
serves it from the next frame on (the trackers start anew); a bad request gets an error reply and
the model served before stays. Without a model the service runs, drops frames (counted) and answers
``infer`` with a ``state`` error.
"""

from __future__ import annotations

import threading
import time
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
from services.estimator import dataset, kernels
from services.estimator.model import ModelFile, SharedGPLVMConfig, Tracker
from services.estimator.training import fit_model

@dataclass(frozen=True)
class EstimatorConfig:
    """Estimator: the cloth state from depth features."""

    model: str = ""
    """model file written by `valet estimator train`, or the name of one in deploy/models (e.g. esf-topology);
    "" runs without one (`infer` answers an error, frames are counted and dropped)"""
    source: str = "perception"
    """service whose `features` are read"""

    def validate(self) -> None:
        if self.model and model_path(self.model) is None:
            raise ValueError(f"model: no such file {self.model!r} (nor {self.model!r} in {MODELS})")


MODELS = Path(__file__).resolve().parents[2] / "deploy" / "models"
"""the models the repository ships (made by `valet estimator train`; see deploy/models/README.md)"""


def model_path(name: str) -> Path | None:
    """A model file: ``name`` itself, else ``deploy/models/<name>[.pt]``; None when neither exists."""
    for p in (Path(name), MODELS / name, MODELS / f"{name}.pt"):
        if p.is_file():
            return p
    return None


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
            self.model = ModelFile.load(model_path(config.model)) if config.model else None
        except ValueError as exc:
            raise ValueError(f"model: {exc}") from None
        self.cloth_state = self.output(keys.Topic.CLOTH_STATE, estimator_pb2.ClothState)
        self._trackers: dict[str, Tracker] = {}
        self._model_lock = threading.Lock()
        """held while the model and the trackers are swapped (``train``) or used (a frame, ``infer``)"""
        self.frames = 0
        self.no_descriptors = 0
        self.no_model = 0
        self.trained = 0
        self.input(keys.any_instance(config.source, keys.Topic.FEATURES, ns=self.namespace), self._on_features,
                   perception_pb2.ClothFeatures, mode="latest", name="features")
        self.queryable(keys.Topic.INFER, self._on_infer, estimator_pb2.InferRequest)
        self.queryable(keys.Topic.TRAIN, self._on_train, estimator_pb2.TrainRequest, max_pending=1)
        kernels.warm_up()  # compiled (or loaded from numba's cache) now, not on the first frame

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

    def _state(self, x: np.ndarray, stamp: int, source: str, method: str, *, pose: np.ndarray | None = None,
               variance: float | None = None) -> estimator_pb2.ClothState:
        """The state message of latent point x; its pose and variance those of the pose mapping at x unless given."""
        m = self.model
        if pose is None:
            mean, var = m.model.predict_z(x[None])
            pose, variance = mean[0], float(var[0])
        return estimator_pb2.ClothState(stamp_ns=stamp, source=source, pose=m.pose, names=_pose_names(m.pose),
                                        values=np.asarray(pose).tolist(), variance=float(variance), latent=x.tolist(),
                                        method=method, kind=m.kind)

    def _on_features(self, msg: perception_pb2.ClothFeatures, sample: RawSample) -> None:
        with self._model_lock:
            if self.model is None:
                self.no_model += 1
                return
            values = getattr(msg, self.model.kind)
            if not len(values):
                self.no_descriptors += 1
                return
            y = self._vector(self.model.kind, values)
            tracker = self._trackers.get(msg.source)
            if tracker is None:
                tracker = self._trackers[msg.source] = Tracker(self.model.model)
            est = tracker.step(y)
            self.frames += 1
            state = self._state(est.latent, msg.stamp_ns, msg.source, "temporal", pose=est.pose, variance=est.variance)
        self.cloth_state.publish(state)

    def _on_infer(self, req: estimator_pb2.InferRequest, ctx: QueryContext) -> estimator_pb2.ClothState:
        with self._model_lock:
            y = self._vector(req.kind, req.features)
            m = self.model.model
            return self._state(m.map_latent(m.infer_shared(y)), 0, "", "map")

    def _on_train(self, req: estimator_pb2.TrainRequest, ctx: QueryContext) -> estimator_pb2.TrainReply:
        kind, pose = req.kind or "esf", req.pose or "topology"
        recordings = [Path(p) for p in req.recordings]
        out = Path(req.out) if req.out else (recordings[0].parent / f"{self.instance}-{kind}-{pose}.pt" if recordings else None)
        config = SharedGPLVMConfig(iterations=int(req.iterations)) if req.iterations else SharedGPLVMConfig()
        t0 = time.monotonic()
        try:
            model = fit_model(recordings, kind=kind, pose=pose, config=config, callback=lambda *_: ctx.check())
            out.parent.mkdir(parents=True, exist_ok=True)
            model.save(out)
        except (ValueError, OSError) as exc:
            raise ServiceError("validation", str(exc)) from None
        seconds = time.monotonic() - t0
        with self._model_lock:
            self.model = model
            self._trackers.clear()
            self.trained += 1
        self.log.info("trained %s -> %s on %d frames in %.1f s: serving %s", kind, pose, int(model.metrics["frames"]), seconds, out)
        return estimator_pb2.TrainReply(model=str(out), kind=kind, pose=pose, frames=int(model.metrics["frames"]),
                                        metrics=model.metrics, seconds=seconds)

    def metrics(self) -> dict[str, float]:
        return {"frames": float(self.frames), "no_descriptors": float(self.no_descriptors), "no_model": float(self.no_model),
                "trained": float(self.trained)}
