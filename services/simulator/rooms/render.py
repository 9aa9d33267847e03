"""The first-person camera of the rooms world: a CoreState in -> a (px, px, 3) uint8 image out.

One compiled model, one MjData and one reused ``mujoco.Renderer`` per Camera; a frame sets the
agent's qpos (x, y, yaw, axe slide) and the blocks' mocap poses, runs mj_kinematics + mj_camlight
(no physics) and renders the "eye" camera.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from services.simulator.rooms import constants as c  # noqa: E402
from services.simulator.rooms import model as rooms_model  # noqa: E402
from services.simulator.rooms.params import RoomsParams  # noqa: E402


class Camera:
    """Renders CoreStates of one params' image size and field of view."""

    def __init__(self, params: RoomsParams) -> None:
        self.px = params.image_px
        self.model = m = rooms_model.build(params.image_px, params.fov_deg)
        self.data = mujoco.MjData(m)
        self._renderer = mujoco.Renderer(m, height=self.px, width=self.px)
        self._cam = int(m.camera(c.CAMERA).id)
        self._mocap = {n: int(m.body(n).mocapid[0]) for n in (c.PLATE, c.LOG, c.DOOR, c.GOLD)}
        self._qpos = self.data.qpos
        self._poses: dict[tuple, np.ndarray] = {}

    def _mocap_pos(self, layout: tuple, log: bool, door: bool) -> np.ndarray:
        key = (layout, log, door)
        pos = self._poses.get(key)
        if pos is None:
            plate, log_cell, gold = layout
            pos = np.zeros((self.model.nmocap, 3))
            cells = {c.PLATE: (plate, False), c.LOG: (log_cell, log), c.DOOR: (c.DOOR_CELL, door),
                     c.GOLD: (gold, False)}
            for name, ((i, j), hidden) in cells.items():
                pos[self._mocap[name]] = (i + 0.5, j + 0.5, c.HIDDEN_Z_M if hidden else 0.0)
            self._poses[key] = pos
        return pos

    def render(self, s) -> np.ndarray:
        """The image of CoreState `s` (a new array)."""
        m, d = self.model, self.data
        self._qpos[:] = (s.x, s.y, math.radians(s.heading_deg), 0.0 if s.axe else c.HIDDEN_Z_M)
        d.mocap_pos[:] = self._mocap_pos(s.layout, s.log, s.door_open)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        self._renderer.update_scene(d, camera=self._cam)
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()
