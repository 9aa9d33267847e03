"""Rendered dressing-world frames with their ground-truth segmentation, for the perception tests (cached per process)."""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from services.simulator.dressing import constants as c  # noqa: E402
from services.simulator.dressing.env import DressingWorld  # noqa: E402
from services.simulator.dressing.params import DressingParams  # noqa: E402

STEPS = (0, 15, 30)
"""demonstration steps whose frames are rendered (the robot lifts the shirt towards the arms)"""


@dataclass(frozen=True)
class RenderedFrame:
    step: int
    stamp_ns: int
    rgb: np.ndarray
    depth: np.ndarray
    cloth: np.ndarray
    """(H, W) bool: the segmentation's cloth pixels"""
    K: np.ndarray
    frame_id: str


@functools.lru_cache(maxsize=1)
def rendered_frames() -> tuple[RenderedFrame, ...]:
    params = DressingParams(render=True, segmentation=True)
    world = DressingWorld(params)
    demo = world.demonstration(params)
    state = world.reset(0, params)
    out = []
    for step in range(max(STEPS) + 1):
        if step in STEPS:
            f = world.sensor_frame(state)
            out.append(RenderedFrame(step, f.stamp_ns, f.rgb, f.depth, f.segmentation == c.SEG_CLOTH, f.camera.K,
                                     f.camera.frame_id))
        if step < max(STEPS):
            state = world.step(state, demo[step])
    return tuple(out)
