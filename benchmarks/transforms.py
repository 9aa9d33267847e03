"""Benchmark common.transforms against scipy.spatial.transform, both measured in the same run.

    python benchmarks/transforms.py            # 1,000,000 elements, best of 3
    python benchmarks/transforms.py --n 100000 --repeats 5

Each row times the same operation from the same raw float64 input arrays (angles,
3 x 3 / 4 x 4 matrices, quaternions, points) to the same kind of output, including
whatever validation each side does. Times are best-of-``--repeats``
(time.perf_counter). ratio = scipy time / ours time, so a ratio >= 1.0 means ours is at
least as fast. The last column is the largest difference between the two results
(quaternions compared after canonicalising the sign), so a fast but wrong row shows.
The environment (e.g. OPENBLAS_CORETYPE) is reported, never changed.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy
from scipy.spatial.transform import RigidTransform, Rotation

try:
    import common.transforms as tf
except ImportError:  # run from a checkout without the editable install
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import common.transforms as tf

import report


def best_of(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def canon(q: np.ndarray) -> np.ndarray:
    return tf.quat_canonical(q, convention="hamilton")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1_000_000, help="elements per operation (default 1e6)")
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs (default 3)")
    args = ap.parse_args(argv)
    n, k = args.n, args.repeats
    if n < 1 or k < 1:
        ap.error("--n and --repeats must be positive")

    rng = np.random.default_rng(0)
    angles = rng.uniform(-np.pi, np.pi, (n, 3))
    angles[:, 1] = rng.uniform(-np.pi / 2, np.pi / 2, n)
    rot = Rotation.random(n, rng=rng)
    mats = rot.as_matrix()
    quats = rot.as_quat(scalar_first=True)
    quats2 = Rotation.random(n, rng=rng).as_quat(scalar_first=True)
    rotvecs = rng.normal(size=(n, 3))
    points = rng.normal(size=(n, 3))
    T1 = tf.make_transform(mats[0], [0.1, -0.2, 0.3])
    Tn = tf.make_transform(mats, rng.normal(size=(n, 3)))

    # (name, ours, scipy, compare(ours_out, scipy_out) -> max abs diff)
    def mdiff(a, b):
        return float(np.abs(np.asarray(a) - np.asarray(b)).max())

    def qdiff(a, b):
        return mdiff(canon(a), canon(b))

    def ang_diff(a, b):
        d = np.asarray(a[0]) - np.asarray(b)
        return float(np.abs(np.remainder(d + np.pi, 2 * np.pi) - np.pi).max())

    rows = [
        (
            "euler->matrix (zyx intrinsic)",
            lambda: tf.euler_to_matrix(angles, "zyx", intrinsic=True),
            lambda: Rotation.from_euler("ZYX", angles).as_matrix(),
            mdiff,
        ),
        (
            "matrix->quat (validated, canonical)",
            lambda: tf.matrix_to_quat(mats, convention="hamilton"),
            lambda: Rotation.from_matrix(mats).as_quat(canonical=True, scalar_first=True),
            qdiff,
        ),
        (
            "euler->matrix->quat  [goal row]",
            lambda: tf.matrix_to_quat(tf.euler_to_matrix(angles, "zyx", intrinsic=True), convention="hamilton"),
            lambda: Rotation.from_matrix(Rotation.from_euler("ZYX", angles).as_matrix()).as_quat(
                canonical=True, scalar_first=True
            ),
            qdiff,
        ),
        (
            "1 transform x N points  [goal row]",
            lambda: tf.transform_points(T1, points),
            lambda: RigidTransform.from_matrix(T1).apply(points),
            mdiff,
        ),
        (
            "N transforms x N points (from 4x4)",
            lambda: tf.transform_points(Tn, points),
            lambda: RigidTransform.from_matrix(Tn).apply(points),
            mdiff,
        ),
        (
            "quat->matrix",
            lambda: tf.quat_to_matrix(quats, convention="hamilton"),
            lambda: Rotation.from_quat(quats, scalar_first=True).as_matrix(),
            mdiff,
        ),
        (
            "matrix->euler (zyx intrinsic)",
            lambda: tf.matrix_to_euler(mats, "zyx", intrinsic=True),
            lambda: Rotation.from_matrix(mats).as_euler("ZYX", suppress_warnings=True),
            ang_diff,
        ),
        (
            "quat multiply",
            lambda: tf.quat_multiply(quats, quats2, convention="hamilton"),
            lambda: (
                Rotation.from_quat(quats, scalar_first=True) * Rotation.from_quat(quats2, scalar_first=True)
            ).as_quat(scalar_first=True),
            qdiff,
        ),
        (
            "rotvec->matrix",
            lambda: tf.rotvec_to_matrix(rotvecs),
            lambda: Rotation.from_rotvec(rotvecs).as_matrix(),
            mdiff,
        ),
        (
            "matrix->rotvec",
            lambda: tf.matrix_to_rotvec(mats),
            lambda: Rotation.from_matrix(mats).as_rotvec(),
            mdiff,
        ),
    ]

    print(
        f"common.transforms vs scipy.spatial.transform: n = {n:,}, best of {k}; numpy {np.__version__}, "
        f"scipy {scipy.__version__}, Python {platform.python_version()}, {os.cpu_count()} CPUs, "
        f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}"
    )
    header = f"{'operation':38s} {'ours [ms]':>10s} {'scipy [ms]':>11s} {'ratio':>7s} {'max |diff|':>11s}"
    print(header)
    print("-" * len(header))
    t_start = time.perf_counter()
    worst_goal = np.inf
    report_rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy's gimbal-lock warnings on random data
        for name, ours, ref, cmp in rows:
            t_ours, out_ours = best_of(ours, k)
            t_ref, out_ref = best_of(ref, k)
            ratio = t_ref / t_ours
            goal = "goal" in name
            if goal:
                worst_goal = min(worst_goal, ratio)
            print(
                f"{name:38s} {t_ours * 1e3:10.1f} {t_ref * 1e3:11.1f} {ratio:6.2f}x {cmp(out_ours, out_ref):11.2e}"
            )
            report_rows.append(report.Row(f"{name.removesuffix('  [goal row]')} on {n:,} elements vs scipy, ms", f"{t_ours * 1e3:.1f}",
                                          f"{t_ref * 1e3:.1f}", f"{ratio:.2f}x faster", ">= 1.0x" if goal else "",
                                          ratio >= 1.0 if goal else None))
    verdict = "yes" if worst_goal >= 1.0 else "NO"
    print(f"total {time.perf_counter() - t_start:.1f} s; goal rows >= 1.0x scipy: {verdict}")
    report.emit("transforms", report_rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
