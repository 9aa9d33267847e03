"""Training: MCAP recordings in -> a fitted shared GP-LVM model file out (the `train` command and queryable share it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from services.estimator import dataset
from services.estimator.model import ModelFile, SharedGPLVM, SharedGPLVMConfig

POSES = ("topology", "markers")


def fit_model(recordings: list[Path], *, kind: str = "esf", pose: str = "topology", config: SharedGPLVMConfig | None = None,
              callback=None) -> ModelFile:
    """A model file fitted on ``recordings`` (ValueError, one line, for a missing file, a recording without
    features, a bad kind or pose); ``callback(iteration, log_likelihood)`` as the fit goes."""
    if pose not in POSES:
        raise ValueError(f"pose: one of {', '.join(POSES)}, got {pose!r}")
    if not recordings:
        raise ValueError("name at least one recording")
    for path in recordings:
        if not Path(path).is_file():
            raise ValueError(f"{path}: no such file")
    ds = dataset.load([Path(p) for p in recordings], kind=kind)
    Z = ds.topology if pose == "topology" else ds.markers
    torch.set_num_threads(1)  # one thread a process: torch's two threads contend with the other services here
    model = SharedGPLVM(ds.features, Z, config, sequences=ds.sequences).fit(callback=callback)
    mean, _ = model.predict_z(model.X.detach().numpy())
    metrics = {"frames": float(len(ds)), "sequences": float(len(ds.sequences)), "log_likelihood": model.history[-1],
               "train_rmse": float(np.sqrt(((mean - Z) ** 2).mean()))}
    metrics.update({f"skipped/{k}": float(v) for k, v in ds.skipped.items()})
    return ModelFile(model, kind, pose, metrics)
