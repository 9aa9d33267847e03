"""Benchmark the perception pipeline on rendered 512x424 dressing frames against PCL 1.13 on the same clouds.

    python benchmarks/perception.py            # 15 rounds, about a minute once PCL's program is built
    python benchmarks/perception.py --quick    # 3 rounds

Goals (issue 10): every point-cloud stage at or below PCL's time on the same cloud; frame in to features
out under 15 ms. The whole process (and the PCL program it starts, which inherits the affinity) runs on
one core. Each round times, for every frame, our stages (one call each, time.perf_counter) and PCL's
(``tests/pcl``'s reference program, one run each, timed inside C++ around the PCL call), in an order that
rotates from round to round; a round's figure is the median over the frames, and the table gives the
median over rounds with the range of rounds. The inputs of each stage are the same for both: the raw
masked cloud from our front end, then our outlier removal's output, then the zero-mean voxel cloud with
the camera as the viewpoint. "frame in to features out" is ``Pipeline.process`` (colour conversion,
back-projection, CAMshift, masking, deprojection and every cloud stage) plus decoding the frame's three
messages and encoding the three outputs.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

import report  # noqa: E402

from common import messages  # noqa: E402
from common.messages import convert, perception_pb2  # noqa: E402
from services.perception import descriptors  # noqa: E402
from services.perception.pipeline import Frame, Pipeline, PipelineParams  # noqa: E402
from tests.pcl import PclReference, PclUnavailable  # noqa: E402
from tests.perception_frames import rendered_frames  # noqa: E402

STAGES = ("outlier_removal", "voxel_grid", "normals_vfh", "esf")
PCL_OF = {"outlier_removal": "sor", "voxel_grid": "voxel", "normals_vfh": "vfh", "esf": "esf"}
PCL_HERE_MS = {"outlier_removal": 2.5, "voxel_grid": 0.03, "normals_vfh": 2.7, "esf": 8.1}
"""PCL 1.13 on 1,500 points as the issue quotes it (another machine): printed beside ours for reference"""
FRAME_GOAL_MS = 15.0
STAGE_NAMES = {"outlier_removal": "statistical outlier removal", "voxel_grid": "voxel grid", "normals_vfh": "normals + VFH",
               "esf": "ESF"}


def stage_inputs(frame, params: PipelineParams) -> dict[str, np.ndarray]:
    """The clouds each stage gets, from our front end on ``frame`` (the same for ours and PCL)."""
    pipe = Pipeline(params)
    pipe.process(frame)  # learn the colour model and seed the track
    r = pipe.process(frame)
    mask = r.mask > 0
    raw = pipe.deproject(frame.depth, mask, frame.K)
    inliers = descriptors.statistical_outlier_removal(raw, k=params.sor_k, std_mul=params.sor_std_mul)
    cloud = descriptors.voxel_grid(inliers, leaf=params.leaf_m)
    centroid = cloud.astype(np.float64).mean(axis=0)
    return {"raw": raw, "inliers": inliers, "centred": (cloud - centroid).astype(np.float32), "viewpoint": -centroid}


def ours(stage: str, x: dict, p: PipelineParams) -> float:
    t0 = time.perf_counter()
    if stage == "outlier_removal":
        descriptors.statistical_outlier_removal(x["raw"], k=p.sor_k, std_mul=p.sor_std_mul)
    elif stage == "voxel_grid":  # as PCL's VoxelGrid: the zero mean after it is timed by the pipeline
        descriptors.voxel_grid(x["inliers"], leaf=p.leaf_m)
    elif stage == "normals_vfh":
        descriptors.vfh(x["centred"], radius=p.normal_radius_m, viewpoint=tuple(x["viewpoint"]))
    else:
        descriptors.esf(x["centred"], seed=p.esf_seed)
    return (time.perf_counter() - t0) * 1e3


def pcl(ref: PclReference, stage: str, x: dict, p: PipelineParams) -> float:
    if stage == "outlier_removal":
        return ref.stage("sor", x["raw"], k=p.sor_k, std_mul=p.sor_std_mul).ms
    if stage == "voxel_grid":
        return ref.stage("voxel", x["inliers"], leaf=p.leaf_m).ms
    if stage == "normals_vfh":
        return ref.stage("vfh", x["centred"], radius=p.normal_radius_m, viewpoint=tuple(x["viewpoint"])).ms
    return ref.stage("esf", x["centred"], seed=p.esf_seed + 1).ms


def frame_messages(f) -> list[tuple[bytes, str]]:
    depth = convert.image_message(f.depth, encoding="32FC1", frame_id=f.frame_id, stamp_ns=f.stamp_ns)
    rgb = convert.image_message(f.rgb, encoding="rgb8", frame_id=f.frame_id, stamp_ns=f.stamp_ns)
    info = convert.calibration(f.K, f.depth.shape[1], f.depth.shape[0], frame_id=f.frame_id, stamp_ns=f.stamp_ns)
    return [messages.encode(m) for m in (depth, rgb, info)]


def frame_in_features_out(pipe: Pipeline, encoded: list[tuple[bytes, str]]) -> tuple[float, dict[str, float]]:
    """Decode the three messages, run the pipeline, encode cloud, mask and features; ms and the pipeline's stage times."""
    t0 = time.perf_counter()
    depth_m, rgb_m, info_m = (messages.decode(p, e) for p, e in encoded)
    frame = Frame(convert.image_array(rgb_m), convert.depth_metres(depth_m), convert.intrinsics(info_m), convert.stamp_ns(depth_m))
    r = pipe.process(frame)
    feat = perception_pb2.ClothFeatures(stamp_ns=r.stamp_ns, points=len(r.cloud), timings_ms=r.timings_ms)
    feat.esf.extend(r.esf.tolist())
    feat.vfh.extend(r.vfh.tolist())
    for m in (feat, convert.point_cloud(r.cloud, stamp_ns=r.stamp_ns), convert.image_message(r.mask, encoding="mono8")):
        m.SerializeToString()
    return (time.perf_counter() - t0) * 1e3, r.timings_ms


def fmt(values: list[float]) -> str:
    return f"{statistics.median(values):7.2f} ({min(values):.2f}-{max(values):.2f})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 rounds")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--cpu", type=int, default=-1, help="core to pin to (default: the last one allowed)")
    args = ap.parse_args()
    rounds = 3 if args.quick else args.rounds
    cpus = sorted(os.sched_getaffinity(0))
    cpu = cpus[-1] if args.cpu < 0 else args.cpu
    os.sched_setaffinity(0, {cpu})
    cv2.setNumThreads(1)  # as the service does
    try:
        ref = PclReference.build()
    except PclUnavailable as exc:
        print(f"benchmarks/perception.py: PCL reference unavailable: {exc}", file=sys.stderr)
        return 1
    p = PipelineParams()
    frames = rendered_frames()
    inputs = [stage_inputs(Frame(f.rgb, f.depth, f.K, f.stamp_ns), p) for f in frames]
    encoded = [frame_messages(f) for f in frames]
    pipes = [Pipeline(p) for _ in frames]
    for pipe, enc in zip(pipes, encoded):
        frame_in_features_out(pipe, enc)  # warm: colour model, track, kernels
    descriptors.warm_up()
    print(f"# perception: {len(frames)} rendered frames 512x424, {rounds} rounds, pinned to cpu {cpu}; "
          f"{platform.processor() or platform.machine()}, load {os.getloadavg()[0]:.2f}")
    ious = []
    for f, pipe in zip(frames, pipes):
        m = pipe.process(Frame(f.rgb, f.depth, f.K, f.stamp_ns)).mask > 0
        ious.append((m & f.cloth).sum() / (m | f.cloth).sum())
    print(f"# mask against the segmentation's cloth pixels, intersection over union: "
          f"{', '.join(f'step {f.step}: {iou:.3f}' for f, iou in zip(frames, ious))}")
    print(f"# cloud sizes: raw {[len(x['raw']) for x in inputs]}, after outlier removal {[len(x['inliers']) for x in inputs]}, "
          f"after the voxel grid {[len(x['centred']) for x in inputs]}")
    per_round: dict[str, list[float]] = {f"{who}/{s}": [] for who in ("ours", "pcl") for s in STAGES}
    per_round |= {"frame": [], "pipeline": []} | {f"pipeline/{s}": [] for s in ("backproject", "camshift", "mask_deproject", "zero_mean")}
    order = [("ours", s) for s in STAGES] + [("pcl", s) for s in STAGES] + [("frame", "")]
    for r in range(rounds):
        got: dict[str, list[float]] = {k: [] for k in per_round}
        rot = order[r % len(order):] + order[: r % len(order)]
        for who, stage in rot:
            for i, x in enumerate(inputs):
                if who == "ours":
                    got[f"ours/{stage}"].append(ours(stage, x, p))
                elif who == "pcl":
                    got[f"pcl/{stage}"].append(pcl(ref, stage, x, p))
                else:
                    ms, times = frame_in_features_out(pipes[i], encoded[i])
                    got["frame"].append(ms)
                    got["pipeline"].append(times["total"])
                    for s in ("backproject", "camshift", "mask_deproject", "zero_mean"):
                        got[f"pipeline/{s}"].append(times[s])
        for k, v in got.items():
            per_round[k].append(statistics.median(v))
    print()
    print("| stage | ours, ms | PCL 1.13 here, ms | ours / PCL | goal (<= PCL) | PCL in the issue, ms |")
    print("|---|---|---|---|---|---|")
    report_rows = []
    for s in STAGES:
        o, q = per_round[f"ours/{s}"], per_round[f"pcl/{s}"]
        ratios = [a / b for a, b in zip(o, q)]
        verdict = "met" if max(ratios) <= 1.0 else ("not met" if min(ratios) > 1.0 else "not yet shown (range spans 1)")
        print(f"| {s} | {fmt(o)} | {fmt(q)} | {fmt(ratios)} | {verdict} | {PCL_HERE_MS[s]} |")
        report_rows.append(report.Row(f"{STAGE_NAMES[s]} vs PCL 1.13, ms", fmt(o).strip(), fmt(q).strip(), fmt(ratios).strip(),
                                      "<= PCL", verdict == "met"))
    for s in ("backproject", "camshift", "mask_deproject", "zero_mean"):
        print(f"| {s} (OpenCV, numpy) | {fmt(per_round[f'pipeline/{s}'])} | - | - | - | - |")
    fr = per_round["frame"]
    verdict = "met" if max(fr) < FRAME_GOAL_MS else ("not met" if min(fr) >= FRAME_GOAL_MS else "not yet shown (range spans it)")
    print(f"| Pipeline.process total | {fmt(per_round['pipeline'])} | - | - | - | - |")
    print(f"| frame in to features out | {fmt(fr)} | - | - | < {FRAME_GOAL_MS:.0f} ms: {verdict} | - |")
    report_rows.append(report.Row("frame in to features out, ms", fmt(fr).strip(), "", "", f"< {FRAME_GOAL_MS:.0f} ms",
                                  verdict == "met"))
    pcl_total = [sum(per_round[f"pcl/{s}"][r] for s in STAGES) for r in range(rounds)]
    ours_total = [sum(per_round[f"ours/{s}"][r] for s in STAGES) for r in range(rounds)]
    total_ratio = fmt([a / b for a, b in zip(ours_total, pcl_total)])
    print(f"| cloud stages, sum | {fmt(ours_total)} | {fmt(pcl_total)} | {total_ratio} | - | 13.3 |")
    report_rows.append(report.Row("cloud stages, sum vs PCL 1.13, ms", fmt(ours_total).strip(), fmt(pcl_total).strip(),
                                  total_ratio.strip(), "", None))
    report.emit("perception", report_rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
