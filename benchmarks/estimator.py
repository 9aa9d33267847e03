"""Benchmark the shared GP-LVM estimator against GPy 1.15's MRD on the recorded dressing trials.

    valet estimator record                    # once: the twelve trials (about 12 minutes)
    python benchmarks/estimator.py            # 3 training rounds each, 15 inference rounds
    python benchmarks/estimator.py --quick    # 1 training round each, 3 inference rounds

Goals (issue 11): lower test error than MRD, training at least as fast as MRD, inference under 5 ms a
frame (temporal included). The data is the seed's experiment: ESF -> topology coordinates, trained on
the trials of head 30 / shoulder 75 degrees, tested on the other five postures' trials
(``out/estimator/recordings/manifest.json``). Both models get the same standardised frames and six
latent dimensions (ours split 2 + 2 + 2; MRD learns its split); ours fits 300 L-BFGS iterations, MRD
500 objective evaluations (GPy's MRD demo's budget) with 40 inducing points. The process runs on one
core with one BLAS and one torch thread.

Training: each round fits both, in an order that alternates from round to round; the table gives the
median and range of the rounds. Test error: RMS over frames and coordinates, on every 5th frame of
the test trials (MRD's inference takes a fraction of a second a frame); our temporal estimate runs on
every frame of a trial (it needs the sequence) and is scored on the same frames. Inference: each round
times 20 consecutive test frames per method, methods in rotating order; a round's figure is the
median over its frames.
"""

from __future__ import annotations

import os

os.environ["OMP_NUM_THREADS"] = "1"  # before numpy: OpenBLAS's threads slow both fits on two busy cores
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import report  # noqa: E402
from benchmarks.mrd_peer import fit_mrd  # noqa: E402
from services.estimator import dataset, record  # noqa: E402
from services.estimator.model import SharedGPLVM, SharedGPLVMConfig, Tracker  # noqa: E402

GOAL_MS = 5.0
EVERY = 5
"""test frames scored: every 5th of each trial"""


def fmt(values: list[float], digits: int = 2) -> str:
    return f"{statistics.median(values):.{digits}f} ({min(values):.{digits}f}-{max(values):.{digits}f})"


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(((np.asarray(a) - np.asarray(b)) ** 2).mean()))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1 training round, 3 inference rounds")
    ap.add_argument("--recordings", type=Path, default=record.RecordArgs.out)
    ap.add_argument("--train-rounds", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--cpu", type=int, default=-1, help="core to pin to (default: the last one allowed)")
    args = ap.parse_args()
    train_rounds, rounds = (1, 3) if args.quick else (args.train_rounds, args.rounds)
    cpus = sorted(os.sched_getaffinity(0))
    cpu = cpus[-1] if args.cpu < 0 else args.cpu
    os.sched_setaffinity(0, {cpu})
    torch.set_num_threads(1)
    try:
        trials = record.read_manifest(args.recordings)
    except ValueError as exc:
        print(f"benchmarks/estimator.py: {exc}", file=sys.stderr)
        return 1
    train = [t for t in trials if (t["head_inclination_deg"], t["shoulder_inclination_deg"]) == (30.0, 75.0)]
    test = [t for t in trials if t not in train]
    tr = dataset.load([Path(t["path"]) for t in train], kind="esf")
    te = [dataset.load([Path(t["path"])], kind="esf") for t in test]
    print(f"# estimator: ESF -> topology, {len(tr)} training frames ({len(train)} trials), "
          f"{sum(len(d) for d in te)} test frames ({len(test)} trials, every {EVERY}th scored); pinned to cpu {cpu}; "
          f"{platform.processor() or platform.machine()}, load {os.getloadavg()[0]:.2f}")

    fits: dict[str, list[float]] = {"ours": [], "mrd": []}
    ours = mrd = None
    for r in range(train_rounds):
        for who in (("ours", "mrd") if r % 2 == 0 else ("mrd", "ours")):
            t0 = time.perf_counter()
            if who == "ours":
                ours = SharedGPLVM(tr.features, tr.topology, SharedGPLVMConfig(iterations=300), sequences=tr.sequences).fit()
            else:
                mrd = fit_mrd(tr.features, tr.topology, iterations=500)
            fits[who].append(time.perf_counter() - t0)
        print(f"# training round {r + 1}: ours {fits['ours'][-1]:.1f} s, MRD {fits['mrd'][-1]:.1f} s", flush=True)

    # test error on the same frames
    truth, est = [], {"temporal": [], "map": [], "mrd": []}
    for d in te:
        idx = np.arange(0, len(d), EVERY)
        tracker = Tracker(ours)
        temporal = np.asarray([tracker.step(y).pose for y in d.features])
        est["temporal"].append(temporal[idx])
        est["map"].append(np.asarray([ours.predict_z(ours.map_latent(ours.infer_shared(d.features[i])))[0][0] for i in idx]))
        est["mrd"].append(mrd.predict_poses(d.features[idx]))
        truth.append(d.topology[idx])
    truth = np.concatenate(truth)
    err = {k: rms(np.concatenate(v), truth) for k, v in est.items()}

    # inference time per frame, rotated
    frames = te[0].features
    times: dict[str, list[float]] = {"temporal": [], "map": [], "mrd": []}
    methods = list(times)
    for r in range(rounds):
        order = methods[r % 3:] + methods[:r % 3]
        start = (r * 20) % max(1, len(frames) - 20)
        chunk = frames[start:start + 20]
        for m in order:
            per = []
            if m == "temporal":
                tracker = Tracker(ours)
                for y in frames[max(0, start - 5):start]:  # a belief that has seen the frames before
                    tracker.step(y)
            for y in chunk:
                t0 = time.perf_counter()
                if m == "temporal":
                    tracker.step(y)
                elif m == "map":
                    ours.predict_z(ours.map_latent(ours.infer_shared(y)))
                else:
                    mrd.predict_pose(y)
                per.append(1e3 * (time.perf_counter() - t0))
            times[m].append(statistics.median(per))

    fit_ratio = [a / b for a, b in zip(fits["ours"], fits["mrd"])]
    met = {"training": max(fit_ratio) <= 1.0, "rms": err["temporal"] < err["mrd"],
           "temporal": max(times["temporal"]) < GOAL_MS, "map": max(times["map"]) < GOAL_MS}
    print()
    print("| | ours | GPy 1.15 MRD | goal | |")
    print("|---|---|---|---|---|")
    print(f"| training, s (median of {train_rounds}, range) | {fmt(fits['ours'], 1)} | {fmt(fits['mrd'], 1)} | ours <= MRD "
          f"| {'met' if met['training'] else 'not met'} (ratio {fmt(fit_ratio)}) |")
    print(f"| test RMS, topology coordinates | temporal {err['temporal']:.3f}, MAP {err['map']:.3f} | {err['mrd']:.3f} | ours < MRD "
          f"| {'met' if met['rms'] else 'not met'} (temporal) |")
    print(f"| inference, ms a frame (median of {rounds}, range) | temporal {fmt(times['temporal'])}, MAP {fmt(times['map'])} "
          f"| {fmt(times['mrd'], 1)} | < {GOAL_MS:g} ms | temporal {'met' if met['temporal'] else 'not met'}, "
          f"MAP {'met' if met['map'] else 'not met'} |")
    mrd_ms = statistics.median(times["mrd"])
    report.emit("estimator", [
        report.Row(f"training vs GPy's MRD, s (median of {train_rounds})", fmt(fits["ours"], 1), fmt(fits["mrd"], 1), fmt(fit_ratio),
                   "ours <= MRD", met["training"]),
        report.Row("test RMS vs GPy's MRD, topology coordinates: temporal", f"{err['temporal']:.3f}", f"{err['mrd']:.3f}",
                   report.ratio(err["temporal"], err["mrd"]), "ours < MRD", met["rms"]),
        report.Row("test RMS vs GPy's MRD, topology coordinates: MAP", f"{err['map']:.3f}", f"{err['mrd']:.3f}",
                   report.ratio(err["map"], err["mrd"]), "", None),
        report.Row(f"inference vs GPy's MRD, ms a frame (median of {rounds}): temporal", fmt(times["temporal"]), fmt(times["mrd"], 1),
                   report.ratio(statistics.median(times["temporal"]), mrd_ms), f"< {GOAL_MS:g} ms", met["temporal"]),
        report.Row(f"inference vs GPy's MRD, ms a frame (median of {rounds}): MAP", fmt(times["map"]), fmt(times["mrd"], 1),
                   report.ratio(statistics.median(times["map"]), mrd_ms), f"< {GOAL_MS:g} ms", met["map"]),
    ])
    return 0


if __name__ == "__main__":
    sys.exit(main())
