"""Benchmark common.topology: the 12-D pose vector and a 1000 x 1000-segment writhe matrix,
against a plain per-pair numpy loop (Klenin & Langowski's formula, one segment pair at a time).

    python benchmarks/topology.py            # full run, well under a minute
    python benchmarks/topology.py --quick    # a few seconds

Goals (issue 4): pose vector from the 17 markers < 100 us; 1000 x 1000 writhe matrix < 50 ms.
Times are best-of-N wall clock (time.perf_counter) in one process; the load average is printed. The per-pair
baseline is timed on a random subset of the 10^6 pairs and its full-size time extrapolated
(marked as such); on 200 x 200 segments it runs in full against the vectorised code.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import report  # noqa: E402

from common import topology as tp  # noqa: E402


def best_of(fn: Callable[[], object], repeats: int, number: int = 1) -> float:
    """Best time of `repeats` runs of `number` calls, seconds per call."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def loop_writhe_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The plain baseline: one gli_segment_pair call per segment pair."""
    out = np.empty((len(a) - 1, len(b) - 1))
    for i in range(len(a) - 1):
        for j in range(len(b) - 1):
            out[i, j] = tp.gli_segment_pair(a[i], a[i + 1], b[j], b[j + 1])
    return out


def loop_pose_vector(markers: np.ndarray) -> np.ndarray:
    """The plain baseline for the pose vector: same curves and pairs, per-pair loop."""
    lines = tp.body_lines(markers[12:])
    loops = (markers[list(tp.COLLAR)], markers[list(tp.COLLAR)], markers[list(tp.LEFT_SLEEVE)], markers[list(tp.RIGHT_SLEEVE)])
    s = np.linspace(0.0, 1.0, tp.LIMB_SUBDIVISIONS + 1)[:, None]
    out = []
    for loop, (start, end) in zip(loops, lines, strict=True):
        closed = np.vstack([loop, loop[:1]])
        body = start + s * (end - start)
        t = loop_writhe_matrix(closed, body)
        w = np.abs(t)
        total = w.sum() + 1e-12
        u = (np.arange(t.shape[0]) + 0.5) / t.shape[0]
        v = (np.arange(t.shape[1]) + 0.5) / t.shape[1]
        out += [t.sum(), (w.sum(1) @ u + 0.5e-12) / total, (w.sum(0) @ v + 0.5e-12) / total]
    return np.array(out)


def ring(center: np.ndarray, direction: np.ndarray, radius: float, n: int) -> np.ndarray:
    """Regular n-gon, counter-clockwise (right-handed) about `direction`."""
    d = direction / np.linalg.norm(direction)
    e1 = np.cross([0.0, 1.0, 0.0] if abs(d[1]) < 0.9 else [1.0, 0.0, 0.0], d)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    th = 2 * np.pi * np.arange(n) / n
    return center + radius * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)


def dressed_markers(rng: np.random.Generator) -> np.ndarray:
    """A mannequin with raised arms, the collar near the neck, the cuffs half way up the arms."""
    head, ls, rs = np.array([0, 0, 1.75]), np.array([0.18, 0, 1.45]), np.array([-0.18, 0, 1.45])
    lw, rw = np.array([0.26, 0, 2.0]), np.array([-0.26, 0, 2.0])
    collar = ring(np.array([0, 0, 1.5]), np.array([0, 0, -1.0]), 0.1, 6)
    cuffs = [ring(w + 0.5 * (s - w), s - w, 0.06, 3) for w, s in ((lw, ls), (rw, rs))]
    m = np.concatenate([collar, *cuffs, np.stack([head, ls, rs, lw, rw])])
    return m + rng.normal(scale=0.005, size=m.shape)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer repeats and a smaller baseline sample")
    args = parser.parse_args()
    quick = args.quick
    rng = np.random.default_rng(0)
    rows: list[tuple[str, str, str, str, str]] = []

    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}, quick={quick}")

    # --- 12-D pose vector from the 17 markers -------------------------------------------
    m = dressed_markers(rng)
    fast = tp.pose_vector(m)
    slow = loop_pose_vector(m)
    err = float(np.abs(fast - slow).max())
    t_pose = best_of(lambda: tp.pose_vector(m), repeats=5 if quick else 15, number=200 if quick else 1000)
    t_pose_loop = best_of(lambda: loop_pose_vector(m), repeats=3 if quick else 5)
    n_pairs = tp._pose_plan(6, 3, 3, tp.LIMB_SUBDIVISIONS).n_pairs
    rows.append((f"pose_vector, 17 markers ({n_pairs} segment pairs)", f"{t_pose * 1e6:.1f} us",
                 f"{t_pose_loop * 1e6:.0f} us", f"{t_pose_loop / t_pose:.0f}x",
                 f"< 100 us: {'yes' if t_pose < 100e-6 else 'NO'}"))
    batch = m + rng.normal(scale=0.01, size=(1000, 17, 3))
    t_batch = best_of(lambda: tp.pose_vector(batch), repeats=3 if quick else 7)
    rows.append(("pose_vector, batch of 1000 frames", f"{t_batch * 1e6 / 1000:.2f} us/frame", "", "", ""))

    # --- writhe matrix: 200 x 200 in full against the loop --------------------------------
    a2 = np.cumsum(rng.normal(scale=0.05, size=(201, 3)), axis=0)
    b2 = np.cumsum(rng.normal(scale=0.05, size=(201, 3)), axis=0)
    n_small = 60 if quick else 200
    a2, b2 = a2[: n_small + 1], b2[: n_small + 1]
    t_small = best_of(lambda: tp.writhe_matrix(a2, b2), repeats=5 if quick else 10)
    t0 = time.perf_counter()
    ref_small = loop_writhe_matrix(a2, b2)
    t_small_loop = time.perf_counter() - t0
    err = max(err, float(np.abs(tp.writhe_matrix(a2, b2) - ref_small).max()))
    rows.append((f"writhe_matrix {n_small} x {n_small} (loop in full, 1 run)", f"{t_small * 1e3:.2f} ms",
                 f"{t_small_loop * 1e3:.0f} ms", f"{t_small_loop / t_small:.0f}x", ""))

    # --- writhe matrix: 1000 x 1000 ------------------------------------------------------
    a = np.cumsum(rng.normal(scale=0.05, size=(1001, 3)), axis=0)
    b = np.cumsum(rng.normal(scale=0.05, size=(1001, 3)), axis=0)
    t_big = best_of(lambda: tp.writhe_matrix(a, b), repeats=5 if quick else 15)
    big = tp.writhe_matrix(a, b)
    sample = 500 if quick else 5000
    idx = rng.integers(0, 1000, size=(sample, 2))
    t0 = time.perf_counter()
    ref = [tp.gli_segment_pair(a[i], a[i + 1], b[j], b[j + 1]) for i, j in idx]
    per_pair = (time.perf_counter() - t0) / sample
    err = max(err, float(np.abs(big[idx[:, 0], idx[:, 1]] - ref).max()))
    rows.append(("writhe_matrix 1000 x 1000 (10^6 pairs)", f"{t_big * 1e3:.1f} ms",
                 f"{per_pair * 1e6:.1f} us/pair x 10^6 = {per_pair * 1e6:.0f} s (extrapolated from {sample} pairs)",
                 f"{per_pair * 1e6 / t_big:.0f}x", f"< 50 ms: {'yes' if t_big < 50e-3 else 'NO'}"))
    rows.append(("  vectorised, per pair", f"{t_big * 1e9 / 1e6:.1f} ns/pair", "", "", ""))

    # --- table -------------------------------------------------------------------------
    head = ("case", "ours (best of N)", "per-pair numpy loop", "speedup", "goal")
    widths = [max(len(r[k]) for r in [head, *rows]) for k in range(5)]
    for r in [head, tuple("-" * w for w in widths), *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    print(f"max |ours - loop| over all compared entries: {err:.1e}")
    report_rows = []
    for case, ours, loop, speedup, goal in rows:
        if loop:
            bound, _, verdict = goal.partition(": ")  # "< 100 us: yes"
            report_rows.append(report.Row(f"{case} vs a per-pair numpy loop", ours, loop, f"{speedup} faster", bound,
                                          verdict == "yes" if bound else None))
    report.emit("topology", report_rows)


if __name__ == "__main__":
    main()
