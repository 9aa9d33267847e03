"""Rooms world constants: MJCF names, grid cell codes, the map, the actions.

Nothing else in the world spells an MJCF name. World frame: z up, the floor is z = 0, grid cell
(column i, row j) covers x in [i, i + 1), y in [j, j + 1) metres (blocks are 1 m). A heading of 0
faces +x; positive headings turn left (counter-clockwise seen from above).
"""

from __future__ import annotations

# ----------------------------------------------------------------- MJCF names
FLOOR = "floor"
AGENT = "agent"
"""the agent body (slide x, slide y, hinge yaw: kinematic, never stepped)"""
AGENT_X, AGENT_Y, AGENT_YAW = "agent_x", "agent_y", "agent_yaw"
"""the agent's joints (qpos 0, 1, 2)"""
AXE = "axe"
"""the diamond axe held in front of the camera (its body slides down out of view until the agent has it)"""
AXE_Z = "axe_z"
CAMERA = "eye"
"""first-person camera on the agent, eye height EYE_HEIGHT_M, looking along the heading"""
PLATE, LOG, DOOR, GOLD = "plate", "log", "door", "gold"
"""mocap bodies (and their geoms) placed per episode; a broken log and an open door are moved below the floor"""
LIGHT = "sun"


def wall_geom(i: int, j: int) -> str:
    """The wall box whose lowest cell is (i, j) (model.wall_boxes)."""
    return f"wall_{i}_{j}"


EYE_HEIGHT_M = 1.62
"""Minecraft's eye height, metres"""
WALL_HEIGHT_M = 3.0
HIDDEN_Z_M = -5.0
"""height a removed block (broken log, open door) or the not-yet-dispensed axe is moved to"""

# ----------------------------------------------------------------- grid
EMPTY, WALL, DOOR_CLOSED, DOOR_OPEN, PLATE_CELL, LOG_CELL, GOLD_CELL = range(7)
"""cell codes of the grid"""
CELL_NAMES = ("empty", "wall", "door", "open_door", "plate", "log", "gold")
N_CODES = len(CELL_NAMES)
SOLID = frozenset({WALL, DOOR_CLOSED, LOG_CELL, GOLD_CELL})
"""codes the agent cannot walk into"""
CHANNELS = CELL_NAMES[1:]
"""the symbolic view's planes: one per non-empty code, in code order (empty is all planes 0)"""

GRID_W, GRID_H = 15, 9
"""map size, cells: x 0..14, y 0..8; outer walls on the border"""
DIVIDER_X = 7
"""the wall column between the rooms (room 1: x 1..6, room 2: x 8..13; both y 1..7, 6 x 7 blocks)"""
DOOR_CELL = (7, 4)
ROOM2_X_M = 8.0
"""the agent is in room 2 once its centre's x exceeds this, metres"""
START_X_M = (1.35, 2.65)
START_Y_M = (1.35, 7.65)
"""the start area (uniform), metres: grid columns 1-2, any row of room 1"""
FIXED_START = (2.0, 4.5, 0.0)
"""(x metres, y metres, heading degrees) without RoomsParams.randomize_start: mid start area, facing the door"""
PLATE_CELLS = tuple((i, j) for i in (4, 5) for j in range(2, 7))
LOG_CELLS = tuple((i, j) for i in (3, 4, 5, 6) for j in (1, 7))
GOLD_CELLS = tuple((13, j) for j in range(1, 8))
"""candidate cells (one of each is drawn from the seed when RoomsParams.randomize_layout)"""
DEFAULT_LAYOUT = ((4, 2), (5, 7), (13, 4))
"""(plate, log, gold) cells without randomize_layout"""

# ----------------------------------------------------------------- actions
NOOP, FORWARD, BACK, TURN_LEFT, TURN_RIGHT, ATTACK_START, ATTACK_STOP = range(7)
ACTION_LABELS = ("noop", "forward", "back", "turn_left", "turn_right", "attack_start", "attack_stop")
N_ACTIONS = len(ACTION_LABELS)

VECTOR_NAMES = ("has_axe", "log_broken", "door_open", "attacking", "break_progress", "heading_sin", "heading_cos")
"""the "vector" observation's entries"""
FLAG_NAMES = ("axe", "log", "door", "gold")
"""the "flags" observation / info["flags"]: axe held, log broken, agent has passed into room 2, gold touched"""
