"""``valet estimator train REC.mcap... --out MODEL``: recordings in, a trained shared GP-LVM model file out.

    valet estimator train out/recordings/*.mcap --out model.pt [--kind esf|vfh] [--pose topology|markers]
                          [--iterations N] [--shared-dim 2 --private-y-dim 2 --private-z-dim 2]

Reads the recordings' aligned frames (``services.estimator.dataset``), fits the model with a progress
bar, and writes the model file with its config, feature kind, pose view and training metrics (the
pose's RMSE at the training latent points, the frames used and left out). Bad input (no such file,
a recording without features) exits 2 with one line.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from services.estimator.model import ModelFile, SharedGPLVMConfig
from services.estimator.training import fit_model


@dataclass(frozen=True)
class TrainArgs:
    """Train a shared GP-LVM from depth features to the pose on MCAP recordings."""

    recordings: tyro.conf.Positional[tuple[Path, ...]]
    """MCAP files recorded with perception running."""
    out: Path = Path("model.pt")
    """Where to write the model file."""
    kind: Literal["esf", "vfh"] = "esf"
    """Which descriptor the model reads."""
    pose: Literal["topology", "markers"] = "topology"
    """What it predicts: the 12 topology coordinates or the 36 cloth-marker coordinates."""
    iterations: int = 300
    """L-BFGS iterations."""
    shared_dim: int = 2
    private_y_dim: int = 2
    private_z_dim: int = 2
    back_constraint: bool = True
    dynamics: bool = True
    seed: int = 0


def train(args: TrainArgs) -> ModelFile:
    config = SharedGPLVMConfig(shared_dim=args.shared_dim, private_y_dim=args.private_y_dim,
                               private_z_dim=args.private_z_dim, back_constraint=args.back_constraint,
                               dynamics=args.dynamics, iterations=args.iterations, seed=args.seed)
    config.validate()
    with Progress(TextColumn("training"), BarColumn(), TextColumn("{task.completed}/{task.total} it, log lik {task.fields[ll]:.1f}"),
                  TimeElapsedColumn(), transient=False) as bar:
        task = bar.add_task("fit", total=args.iterations, ll=float("nan"))
        out = fit_model(list(args.recordings), kind=args.kind, pose=args.pose, config=config,
                        callback=lambda it, value: bar.update(task, completed=it, ll=value))
    out.save(args.out)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("record", "evaluate"):
        from services.estimator import evaluate, record
        return {"record": record.main, "evaluate": evaluate.main}[argv[0]](argv[1:])
    if not argv or argv[0] != "train":
        print("usage: valet estimator train REC.mcap... --out MODEL [--kind esf|vfh] [--pose topology|markers]\n"
              "       valet estimator record [--out DIR] [--seeds A-B] [--postures all|H:S,...]\n"
              "       valet estimator evaluate [--recordings DIR] [--train H:S] [--plot FILE.png]", file=sys.stderr)
        return 2
    args = tyro.cli(TrainArgs, args=argv[1:], prog="valet estimator train", config=(tyro.conf.OmitArgPrefixes,))
    try:
        model = train(args)
    except ValueError as exc:
        print(f"valet estimator train: {exc}", file=sys.stderr)
        return 2
    m = model.metrics
    print(f"wrote {args.out}: {args.kind} -> {args.pose}, {int(m['frames'])} frames in {int(m['sequences'])} sequences, "
          f"train RMSE {m['train_rmse']:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
