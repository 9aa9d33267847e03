"""The 17-marker layout and the 12-D pose vector's names every caller shares; the error for input that does not fit."""

from __future__ import annotations


COLLAR: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
"""collar opening, closed loop of 6, in order around the opening"""
LEFT_SLEEVE: tuple[int, ...] = (6, 7, 8)
"""left cuff opening, closed triangle"""
RIGHT_SLEEVE: tuple[int, ...] = (9, 10, 11)
"""right cuff opening, closed triangle"""
HEAD_TOP = 12
LEFT_SHOULDER = 13
RIGHT_SHOULDER = 14
LEFT_WRIST = 15
RIGHT_WRIST = 16
MANNEQUIN: tuple[int, ...] = (HEAD_TOP, LEFT_SHOULDER, RIGHT_SHOULDER, LEFT_WRIST, RIGHT_WRIST)
N_MARKERS = 17

MARKER_NAMES: tuple[str, ...] = (
    *(f"collar_{k}" for k in range(len(COLLAR))),
    *(f"left_sleeve_{k}" for k in range(len(LEFT_SLEEVE))),
    *(f"right_sleeve_{k}" for k in range(len(RIGHT_SLEEVE))),
    "head_top",
    "left_shoulder",
    "right_shoulder",
    "left_wrist",
    "right_wrist",
)

TOPOLOGY_NAMES: tuple[str, ...] = ("collar_head", "collar_body", "left_sleeve_arm", "right_sleeve_arm")
BODY_LINE_NAMES: tuple[str, ...] = ("head", "body", "left_arm", "right_arm")
POSE_NAMES: tuple[str, ...] = tuple(
    f"{t}/{q}" for t in TOPOLOGY_NAMES for q in ("writhe", "center_cloth", "center_body")
)
POSE_DIM = 12
POSE_GROUPS: tuple[tuple[int, int, int], ...] = ((0, 1, 2), (3, 4, 5), (6, 7, 8), (9, 10, 11))
"""indices of each topology's (writhe, center_cloth, center_body) in the pose vector"""

LIMB_SUBDIVISIONS = 8
"""equal segments each straight body line is split into (sets the body centers' resolution)"""
TORSO_TO_HEAD = 2.0
"""derived body line length / head line length (WAIST = NECK - 2 (HEAD_TOP - NECK)_perp)"""


class TopologyInputError(ValueError):
    """A curve or marker array has the wrong shape, too few points, or non-finite values."""
