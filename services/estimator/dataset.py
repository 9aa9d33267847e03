"""Estimator datasets: MCAP recordings in -> aligned frames of depth features, topology coordinates and cloth markers out.

A frame pairs perception's ``features`` (ESF or VFH of one camera frame) with the simulator's
``topology`` (the 12 coordinates) and ``markers`` (the 12 cloth markers: 6 collar, 3 per sleeve, 36
values) of the same worker at the same stamp. Frames without descriptors (a lost track, a degenerate
cloud), without a pose (a marker unseen), or with a pose but no features are counted and left out.
A recording's episodes are the dataset's sequences (the dynamics are learned within them): a new one
starts where a worker's stamps go back.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader

from common import keys, messages, topology

KINDS = ("esf", "vfh")
CLOTH_MARKERS = topology.COLLAR + topology.LEFT_SLEEVE + topology.RIGHT_SLEEVE
"""indices of the 12 cloth markers among the 17"""


@dataclass(frozen=True)
class Dataset:
    kind: str
    """which descriptor ``features`` holds: "esf" (640) or "vfh" (308)"""
    features: np.ndarray
    """(N, D) float64"""
    topology: np.ndarray
    """(N, 12) the topology coordinates (common.topology.POSE_NAMES)"""
    markers: np.ndarray
    """(N, 36) the cloth markers' positions, metres, world frame"""
    stamps: np.ndarray
    """(N,) int64 simulation time, ns"""
    sequences: tuple[int, ...]
    """lengths of the episodes, in order (sum N)"""
    skipped: dict[str, int] = field(default_factory=dict)
    """frames left out, by cause: no_descriptors, no_pose, no_features"""

    def __len__(self) -> int:
        return len(self.features)


def load(paths: list[Path] | tuple[Path, ...], *, kind: str = "esf") -> Dataset:
    """Aligned frames of every recording in ``paths``; ValueError (one line) for a bad kind or no usable frame."""
    if kind not in KINDS:
        raise ValueError(f"kind: one of {', '.join(KINDS)}, got {kind!r}")
    rows: list[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = []
    sequences: list[int] = []
    skipped: Counter[str] = Counter()
    for path in paths:
        # Keys are (worker, episode, stamp): stamps restart with each episode, and each stream counts its
        # own episodes (a stamp lower than the stream's last one starts the next).
        feats: dict[tuple[str, int, int], np.ndarray | None] = {}
        poses: dict[tuple[str, int, int], np.ndarray] = {}
        marks: dict[tuple[str, int, int], np.ndarray] = {}
        order: list[tuple[str, int, int]] = []  # camera frames in recording order
        episodes: dict[tuple[str, str], tuple[int, int]] = {}  # (stream, worker) -> (episode, last stamp)

        def key(stream: str, worker: str, stamp: int) -> tuple[str, int, int]:
            episode, last = episodes.get((stream, worker), (0, -1))
            if stamp < last:
                episode += 1
            episodes[(stream, worker)] = (episode, stamp)
            return (worker, episode, stamp)

        try:
            with open(path, "rb") as f:
                for schema, channel, msg in make_reader(f).iter_messages():
                    if schema is None or schema.name not in ("valet.ClothFeatures", "valet.TopologyState", "valet.MarkerSet"):
                        continue
                    m = messages.decode(msg.data, messages.PROTOBUF_ENCODING + ";" + schema.name)
                    part = keys.parse(channel.topic)
                    if schema.name == "valet.ClothFeatures":
                        values = getattr(m, kind)
                        k = key("features", m.source, int(m.stamp_ns))
                        feats[k] = np.asarray(values, np.float64) if len(values) else None
                        order.append(k)
                    elif schema.name == "valet.TopologyState":
                        poses[key("topology", part.instance, int(m.stamp_ns))] = np.asarray(m.values, np.float64)
                    else:
                        k = key("markers", part.instance, int(m.stamp_ns))
                        if len(m.visible) == len(topology.MARKER_NAMES) and all(m.visible[i] for i in CLOTH_MARKERS):
                            pts = np.asarray(m.positions, np.float64).reshape(-1, 3)
                            marks[k] = pts[list(CLOTH_MARKERS)].ravel()
        except (OSError, ValueError, McapError) as exc:
            raise ValueError(f"{path}: not a readable MCAP recording ({type(exc).__name__}: {exc})") from None
        if not feats:
            raise ValueError(f"{path}: holds no perception features (was perception running while it recorded?)")
        skipped["no_features"] += len(set(poses) - set(feats))
        current: tuple[str, int] | None = None
        for k in order:
            y = feats[k]
            if y is None:
                skipped["no_descriptors"] += 1
                continue
            if k not in poses or k not in marks:
                skipped["no_pose"] += 1
                continue
            if k[:2] != current:  # a new episode (or another worker's)
                sequences.append(0)
                current = k[:2]
            sequences[-1] += 1
            rows.append((y, poses[k], marks[k], k[2]))
    if not rows:
        raise ValueError(f"no frame pairs features with a pose in {len(paths)} recording(s) ({dict(skipped)} left out)")
    dims = {len(r[0]) for r in rows}
    if len(dims) != 1:
        raise ValueError(f"{kind} features of different lengths {sorted(dims)} in one dataset")
    return Dataset(kind=kind, features=np.stack([r[0] for r in rows]), topology=np.stack([r[1] for r in rows]),
                   markers=np.stack([r[2] for r in rows]), stamps=np.asarray([r[3] for r in rows], np.int64),
                   sequences=tuple(s for s in sequences if s), skipped=dict(skipped))
