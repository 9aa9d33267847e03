"""Rooms model: the map (constants) in -> the compiled MuJoCo model out, for the first-person image only.

Nothing is ever stepped: the agent is kinematic (slide x, slide y, hinge yaw joints set in qpos,
then mj_kinematics + mj_camlight). Walls are one box per wall cell, WALL_HEIGHT_M high; the plate,
log, door and gold blocks are mocap bodies placed per episode (mocap_pos) and a broken log or an
open door is moved below the floor. The diamond axe hangs in front of the camera on a slide joint,
below the floor until it has been dispensed. Shadows, reflections and anti-aliasing are off (with
MuJoCo's default visuals a frame costs many times more).
"""

from __future__ import annotations

import functools

import mujoco

from services.simulator.rooms import constants as c

WALL_RGBA = "0.35 0.35 0.38 1"
FLOOR_RGBA = "0.55 0.5 0.45 1"
DOOR_RGBA = "0.8 0.8 0.85 1"
PLATE_RGBA = "0.45 0.75 0.95 1"
LOG_RGBA = "0.45 0.28 0.1 1"
GOLD_RGBA = "1.0 0.85 0.1 1"
AXE_RGBA = "0.3 0.95 0.95 1"


def is_wall(i: int, j: int) -> bool:
    """Grid cell (i, j) is bedrock (the border and the divider, the door cell excepted)."""
    border = i in (0, c.GRID_W - 1) or j in (0, c.GRID_H - 1)
    return border or (i == c.DIVIDER_X and (i, j) != c.DOOR_CELL)


def wall_boxes() -> list[tuple[int, int, int, int]]:
    """The wall cells as few boxes (i0, j0, i1, j1), cells [i0, i1) x [j0, j1): rows' runs of 3+ cells first, then
    columns' runs of what is left (the frame cost of software rendering grows with the geoms drawn)."""
    cells = {(i, j) for i in range(c.GRID_W) for j in range(c.GRID_H) if is_wall(i, j)}
    boxes = []
    for j in range(c.GRID_H):
        i = 0
        while i < c.GRID_W:
            k = i
            while (k, j) in cells:
                k += 1
            if k - i >= 3:
                boxes.append((i, j, k, j + 1))
                cells -= {(n, j) for n in range(i, k)}
            i = max(k, i + 1)
    for i in range(c.GRID_W):
        j = 0
        while j < c.GRID_H:
            k = j
            while (i, k) in cells:
                k += 1
            if k > j:
                boxes.append((i, j, i + 1, k))
                cells -= {(i, n) for n in range(j, k)}
            j = max(k, j + 1)
    return boxes


def mjcf(image_px: int = 48, fov_deg: float = 70.0) -> str:
    """The MJCF text (offscreen buffer image_px square, camera fovy fov_deg)."""
    h = c.WALL_HEIGHT_M / 2
    walls = "\n".join(
        f'    <geom name="{c.wall_geom(i0, j0)}" type="box" size="{(i1 - i0) / 2} {(j1 - j0) / 2} {h}" '
        f'pos="{(i0 + i1) / 2} {(j0 + j1) / 2} {h}" rgba="{WALL_RGBA}"/>'
        for i0, j0, i1, j1 in wall_boxes())
    return f"""<mujoco model="rooms">
  <option timestep="0.05"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="{image_px}" offheight="{image_px}" fovy="{fov_deg}"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <map znear="0.01"/>
  </visual>
  <worldbody>
    <light name="{c.LIGHT}" directional="true" castshadow="false" pos="7 4 10" dir="0.3 0.2 -1" diffuse="0.6 0.6 0.6"/>
    <geom name="{c.FLOOR}" type="box" size="{c.GRID_W / 2} {c.GRID_H / 2} 0.05" pos="{c.GRID_W / 2} {c.GRID_H / 2} -0.05" rgba="{FLOOR_RGBA}"/>
{walls}
    <body name="{c.PLATE}" mocap="true" pos="0 0 {c.HIDDEN_Z_M}">
      <geom name="{c.PLATE}" type="box" size="0.4 0.4 0.03" pos="0 0 0.03" rgba="{PLATE_RGBA}"/>
    </body>
    <body name="{c.LOG}" mocap="true" pos="0 0 {c.HIDDEN_Z_M}">
      <geom name="{c.LOG}" type="box" size="0.5 0.5 0.5" pos="0 0 0.5" rgba="{LOG_RGBA}"/>
    </body>
    <body name="{c.DOOR}" mocap="true" pos="0 0 {c.HIDDEN_Z_M}">
      <geom name="{c.DOOR}" type="box" size="0.1 0.5 1.0" pos="0 0 1.0" rgba="{DOOR_RGBA}"/>
    </body>
    <body name="{c.GOLD}" mocap="true" pos="0 0 {c.HIDDEN_Z_M}">
      <geom name="{c.GOLD}" type="box" size="0.5 0.5 0.5" pos="0 0 0.5" rgba="{GOLD_RGBA}"/>
    </body>
    <body name="{c.AGENT}">
      <inertial pos="0 0 0" mass="1" diaginertia="0.1 0.1 0.1"/>
      <joint name="{c.AGENT_X}" type="slide" axis="1 0 0"/>
      <joint name="{c.AGENT_Y}" type="slide" axis="0 1 0"/>
      <joint name="{c.AGENT_YAW}" type="hinge" axis="0 0 1"/>
      <camera name="{c.CAMERA}" pos="0 0 {c.EYE_HEIGHT_M}" xyaxes="0 -1 0 0 0 1" fovy="{fov_deg}"/>
      <body name="{c.AXE}">
        <inertial pos="0 0 0" mass="0.1" diaginertia="0.01 0.01 0.01"/>
        <joint name="{c.AXE_Z}" type="slide" axis="0 0 1"/>
        <geom name="{c.AXE}" type="box" size="0.08 0.03 0.12" pos="0.35 -0.2 {c.EYE_HEIGHT_M - 0.28}" euler="0 0.5 0" rgba="{AXE_RGBA}"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@functools.lru_cache(maxsize=8)
def build(image_px: int = 48, fov_deg: float = 70.0) -> mujoco.MjModel:
    """The compiled model (cached per image size and field of view; treat it as read-only)."""
    return mujoco.MjModel.from_xml_string(mjcf(int(image_px), float(fov_deg)))
