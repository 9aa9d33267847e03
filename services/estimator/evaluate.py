"""``valet estimator evaluate``: the seed's Table I in simulation (Koganti et al., IROS 2015, section IV).

    valet estimator evaluate [--recordings DIR] [--train 30:75] [--kinds esf vfh] [--poses markers topology]
                             [--iterations 300] [--out DIR] [--plot FILE.png]

Reads the trials ``valet estimator record`` wrote (``DIR/manifest.json``), trains one shared GP-LVM
per feature kind and pose view on the trials of the training posture (head 30, shoulder 75 degrees),
and infers the pose of every frame of the training trials and of the other five postures' trials by
three methods: **MAP** (x_S, x_Y from the features, then the training X_Z where the pose mapping is
most certain), **exhaustive** (the training X_Z whose pose is nearest the ground truth: the seed's
lower bound, evaluation only) and **temporal** (:class:`~services.estimator.model.Tracker`: the
dynamics carry the latent point from frame to frame, no ground truth; one tracker per trial). The
error is the RMS over frames and values of estimate minus truth (marker positions in mm). Prints the
table (Markdown), writes ``OUT/evaluation.json`` (every number, per test trial too), the models
``OUT/models/<kind>-<pose>.pt`` and, with ``--plot``, the estimated and true topology coordinates of
one test trial over time.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import tyro

from common import topology
from services.estimator import dataset, record
from services.estimator.model import ModelFile, SharedGPLVM, SharedGPLVMConfig, Tracker

METHODS = ("map", "exhaustive", "temporal")
SEED_TABLE = {  # Koganti et al. 2015, Table I, test trials on the real robot: (MAP, exhaustive)
    ("vfh", "markers"): (111.3, 47.5), ("esf", "markers"): (95.0, 39.4),
    ("vfh", "topology"): (1.201, 0.225), ("esf", "topology"): (0.778, 0.235),
}
ROW_NAMES = {("vfh", "markers"): "VFH -> Marker (mm)", ("esf", "markers"): "ESF -> Marker (mm)",
             ("vfh", "topology"): "VFH -> TopCoord", ("esf", "topology"): "ESF -> TopCoord"}


@dataclass(frozen=True)
class EvaluateArgs:
    """Train on one posture's trials, test on the others': the seed's Table I."""

    recordings: Path = record.RecordArgs.out
    """Directory `valet estimator record` wrote (its manifest.json names the trials)."""
    train: str = "30:75"
    """Training posture, HEAD:SHOULDER degrees; every other posture's trials are the test set."""
    kinds: tuple[Literal["esf", "vfh"], ...] = ("vfh", "esf")
    """Descriptors to evaluate."""
    poses: tuple[Literal["markers", "topology"], ...] = ("markers", "topology")
    """Pose views to evaluate."""
    iterations: int = 300
    """L-BFGS iterations of each fit."""
    seed: int = 0
    out: Path = Path("out/estimator")
    """Where evaluation.json and the models go."""
    plot: Path | None = None
    """Draw the estimated and true topology coordinates of one test trial (the first ESF -> TopCoord one) here."""
    plot_trial: str = "h45-s80-seed0"
    """The test trial drawn (a manifest file name without .mcap)."""


@dataclass
class Estimates:
    """Every frame's estimate of one trial (or of the training set) by each method, beside the truth."""

    truth: np.ndarray
    poses: dict[str, np.ndarray] = field(default_factory=dict)
    latents: dict[str, np.ndarray] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    """inference time per frame by method (x_S, x_Y included in MAP and exhaustive), median"""

    def rms(self, method: str, scale: float = 1.0) -> float:
        return float(np.sqrt(((self.poses[method] - self.truth) ** 2).mean())) * scale


def pose_of(ds: dataset.Dataset, pose: str) -> np.ndarray:
    return ds.topology if pose == "topology" else ds.markers


def estimate(model: SharedGPLVM, features: np.ndarray, truth: np.ndarray, sequences: tuple[int, ...]) -> Estimates:
    """MAP, exhaustive and temporal estimates of every frame (one tracker per sequence)."""
    out = Estimates(truth=truth)
    rows = {m: [] for m in METHODS}
    lat = {m: [] for m in METHODS}
    times = {m: [] for m in METHODS}
    for i, y in enumerate(features):
        t0 = time.perf_counter()
        x_sy = model.infer_shared(y)
        t1 = time.perf_counter()
        x_map = model.map_latent(x_sy)
        times["map"].append(time.perf_counter() - t0)
        z_exh, _ = model.exhaustive_pose(x_sy, truth[i])
        times["exhaustive"].append(time.perf_counter() - t1 + (t1 - t0))
        rows["map"].append(model.predict_z(x_map)[0][0])
        lat["map"].append(x_map)
        rows["exhaustive"].append(z_exh)
    start = 0
    for length in sequences:
        tracker = Tracker(model)
        for y in features[start:start + length]:
            t0 = time.perf_counter()
            e = tracker.step(y)
            times["temporal"].append(time.perf_counter() - t0)
            rows["temporal"].append(e.pose)
            lat["temporal"].append(e.latent)
        start += length
    out.poses = {m: np.asarray(v) for m, v in rows.items()}
    out.latents = {m: np.asarray(v) for m, v in lat.items() if v}
    out.seconds = {m: float(np.median(v)) for m, v in times.items()}
    return out


def _load_trials(trials: list[dict], kind: str) -> list[tuple[dict, dataset.Dataset]]:
    return [(t, dataset.load([Path(t["path"])], kind=kind)) for t in trials]


def _stack(parts: list[dataset.Dataset], pose: str) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    return (np.concatenate([d.features for d in parts]), np.concatenate([pose_of(d, pose) for d in parts]),
            tuple(s for d in parts for s in d.sequences))


def run(args: EvaluateArgs, log=print) -> dict:
    trials = record.read_manifest(args.recordings)
    head, shoulder = record.parse_postures(args.train)[0]
    train = [t for t in trials if (t["head_inclination_deg"], t["shoulder_inclination_deg"]) == (head, shoulder)]
    test = [t for t in trials if t not in train]
    if not train or not test:
        raise ValueError(f"{args.recordings}: need trials of the training posture {head:g}:{shoulder:g} and of others "
                         f"({len(train)} and {len(test)} found)")
    torch.set_num_threads(1)  # one thread a process: torch's two threads contend with the other services here
    results: dict = {"train_trials": [t["file"] for t in train], "test_trials": [t["file"] for t in test], "rows": {}}
    (args.out / "models").mkdir(parents=True, exist_ok=True)
    plot_data = None
    for kind in args.kinds:
        train_sets, test_sets = _load_trials(train, kind), _load_trials(test, kind)
        for pose in args.poses:
            scale = 1000.0 if pose == "markers" else 1.0
            Y, Z, seqs = _stack([d for _, d in train_sets], pose)
            t0 = time.perf_counter()
            model = SharedGPLVM(Y, Z, SharedGPLVMConfig(iterations=args.iterations, seed=args.seed), sequences=seqs).fit()
            fit_s = time.perf_counter() - t0
            on_train = estimate(model, Y, Z, seqs)
            per_trial = {}
            tests = []
            for t, d in test_sets:
                est = estimate(model, d.features, pose_of(d, pose), d.sequences)
                tests.append(est)
                per_trial[t["file"]] = {m: est.rms(m, scale) for m in METHODS}
                if kind == "esf" and pose == "topology" and t["file"] == f"{args.plot_trial}.mcap":
                    plot_data = (t, d, est)
            test_truth = np.concatenate([e.truth for e in tests])
            row = {"frames_train": len(Y), "frames_test": len(test_truth), "fit_s": fit_s,
                   "train": {m: on_train.rms(m, scale) for m in METHODS},
                   "test": {m: float(np.sqrt(((np.concatenate([e.poses[m] for e in tests]) - test_truth) ** 2).mean())) * scale
                            for m in METHODS},
                   "per_trial": per_trial,
                   "ms_per_frame": {m: 1e3 * float(np.median([e.seconds[m] for e in tests])) for m in METHODS},
                   "seed_test": dict(zip(("map", "exhaustive"), SEED_TABLE[(kind, pose)]))}
            results["rows"][f"{kind}-{pose}"] = row
            ModelFile(model, kind, pose, {"frames": float(len(Y)), "sequences": float(len(seqs)),
                                          "log_likelihood": model.history[-1],
                                          **{f"test_rms/{m}": v for m, v in row["test"].items()}}).save(
                args.out / "models" / f"{kind}-{pose}.pt")
            log(f"{ROW_NAMES[(kind, pose)]}: fit {fit_s:.1f} s on {len(Y)} frames; test RMS "
                + ", ".join(f"{m} {v:.4g}" for m, v in row["test"].items()))
    (args.out / "evaluation.json").write_text(json.dumps(results, indent=1) + "\n")
    if args.plot is not None and plot_data is not None:
        draw(plot_data, args.plot)
    return results


def table(results: dict) -> str:
    """The seed's Table I layout in Markdown: rows by feature and pose, columns Train / Test x method."""
    head = "| model | " + " | ".join(f"{split} {m}" for split in ("Train", "Test") for m in ("MAP", "Exhaustive", "Temporal")) \
        + " | seed's test MAP / Exhaustive |"
    lines = [head, "|" + "---|" * 8]
    for key in ("vfh-markers", "esf-markers", "vfh-topology", "esf-topology"):
        row = results["rows"].get(key)
        if row is None:
            continue
        kind, pose = key.split("-")
        fmt = "{:.1f}" if pose == "markers" else "{:.3f}"
        cells = [fmt.format(row[split][m]) for split in ("train", "test") for m in METHODS]
        seed = row["seed_test"]
        lines.append(f"| {ROW_NAMES[(kind, pose)]} | " + " | ".join(cells)
                     + f" | {fmt.format(seed['map'])} / {fmt.format(seed['exhaustive'])} |")
    return "\n".join(lines)


def draw(plot_data, path: Path) -> None:
    """Estimated (temporal, MAP) and true topology coordinates of one test trial, one panel per coordinate."""
    try:
        import matplotlib
    except ImportError:
        raise ValueError("--plot needs matplotlib (pip install -e .[test])") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trial, d, est = plot_data
    t = (d.stamps - d.stamps[0]) / 1e9
    names = topology.POSE_NAMES
    fig, axes = plt.subplots(3, 4, figsize=(16, 8.5), sharex=True)
    for j, ax in enumerate(axes.T.ravel()):
        ax.plot(t, est.truth[:, j], color="black", lw=2.0, label="true")
        ax.plot(t, est.poses["temporal"][:, j], color="tab:blue", lw=1.5, label="temporal")
        ax.plot(t, est.poses["map"][:, j], color="tab:orange", lw=0.8, alpha=0.8, label="MAP")
        ax.plot(t, est.poses["exhaustive"][:, j], color="tab:green", lw=0.8, ls="--", label="exhaustive")
        ax.set_title(names[j], fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time, s")
    fig.suptitle(f"ESF -> topology coordinates, test trial {trial['file']} (head {trial['head_inclination_deg']:g}, "
                 f"shoulder {trial['shoulder_inclination_deg']:g} deg); RMS temporal {est.rms('temporal'):.3f}, "
                 f"MAP {est.rms('map'):.3f}, exhaustive {est.rms('exhaustive'):.3f}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv: list[str]) -> int:
    args = tyro.cli(EvaluateArgs, args=argv, prog="valet estimator evaluate", config=(tyro.conf.OmitArgPrefixes,))
    try:
        results = run(args, log=lambda line: print(line, file=sys.stderr, flush=True))
    except ValueError as exc:
        print(f"valet estimator evaluate: {exc}", file=sys.stderr)
        return 2
    print(table(results))
    return 0
