"""RoomsCore: the rooms task's fast step (no State, no MjData copies), used by RL, the gym env and RoomsWorld.

The agent is a circle of radius ``agent_radius_m`` moving kinematically on the grid of
constants.py (1 m cells): forward/back move ``walk_speed_mps * control_dt_s`` along the heading
(a move into a solid cell slides along its axis-free component, else stays), left/right turn
``turn_speed_dps * control_dt_s`` degrees. Attacking is a state that ATTACK_START/ATTACK_STOP
toggle; while it is on, the first solid cell along the heading within ``reach_m`` of the centre
is the target, and attacking the log (or the closed iron door) counts control steps: the log
breaks after ``ceil(log_axe_s / dt)`` steps with the axe, ``ceil(log_hand_s / dt)`` by hand, the
door after ``ceil(door_break_s / dt)`` (the step that turns attacking on counts; looking away or
stopping resets the count). Stepping onto the plate's cell dispenses the axe; breaking the log
opens the door (the observer/redstone mechanism); walking into the gold block ends the episode
(success). ``episode_s`` without the gold truncates it.

Observations: "symbolic" uint8 (C, V, V), V = view_size, C = len(constants.CHANNELS): one-hot
planes of the cells around the agent in its own frame (row 0 is farthest ahead, column 0 is
leftmost; the agent sits at the centre, facing up), sampled at the points ``pos + R(heading) @
offset`` of a precomputed lattice of 1 m spacing, outside the map is wall; "vector" float32
(constants.VECTOR_NAMES); "image" uint8 (px, px, 3) first-person MuJoCo render when
``params.render``.

The seed draws the start pose (uniform in the start area, a heading that is a multiple of the
turn step) and, with ``randomize_layout``, the plate, log and gold cells; nothing is random
after reset, so a snapshot (CoreState) restores an episode exactly (it holds the seed where an rng would be).
Stepping past the episode's end is allowed (the dynamics go on); reset to start a new one.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np

from services.simulator import mujoco_world as mw
from services.simulator.rooms import constants as c
from services.simulator.rooms.params import RewardWeights, RoomsParams

_EVENT_ORDER = ("axe", "log", "door", "gold")


class CoreState(NamedTuple):
    """RoomsCore's whole state: plain, immutable and picklable (snapshot/restore)."""

    seed: int
    layout: tuple
    """((plate i, j), (log i, j), (gold i, j))"""
    x: float
    y: float
    heading_deg: float
    """in [0, 360), 0 faces +x, counter-clockwise positive"""
    attacking: bool
    target: tuple
    """the cell being broken ((-1, -1): none)"""
    progress: int
    """control steps the target has been attacked"""
    axe: bool
    log: bool
    door_open: bool
    passed: bool
    """the agent has passed into room 2"""
    gold: bool
    step: int


_NO_TARGET = (-1, -1)


def layout_for(seed: int, randomize: bool) -> tuple:
    """The (plate, log, gold) cells of an episode."""
    if not randomize:
        return c.DEFAULT_LAYOUT
    rng = np.random.default_rng([int(seed), 29])
    return (c.PLATE_CELLS[int(rng.integers(len(c.PLATE_CELLS)))], c.LOG_CELLS[int(rng.integers(len(c.LOG_CELLS)))],
            c.GOLD_CELLS[int(rng.integers(len(c.GOLD_CELLS)))])


def base_grid(layout: tuple, log_broken: bool = False, door_open: bool = False) -> np.ndarray:
    """(GRID_W, GRID_H) uint8 cell codes, indexed [i, j] = [x, y]."""
    from services.simulator.rooms.model import is_wall

    g = np.zeros((c.GRID_W, c.GRID_H), dtype=np.uint8)
    for i in range(c.GRID_W):
        for j in range(c.GRID_H):
            if is_wall(i, j):
                g[i, j] = c.WALL
    g[c.DOOR_CELL] = c.DOOR_OPEN if door_open else c.DOOR_CLOSED
    plate, log, gold = layout
    g[plate] = c.PLATE_CELL
    g[log] = c.EMPTY if log_broken else c.LOG_CELL
    g[gold] = c.GOLD_CELL
    return g


@dataclasses.dataclass(frozen=True)
class _Grid:
    """One grid variant: the cell codes as nested tuples (fast scalar reads) and padded for the view."""

    codes: np.ndarray
    rows: tuple
    """rows[i][j] = code of cell (i, j)"""
    padded: np.ndarray
    """codes with `pad` cells of wall on every side"""
    flat: np.ndarray
    """padded, raveled (C order)"""


class RoomsCore:
    """The rooms task, stepped in place. ``reset(seed) -> obs``; ``step(action) -> (obs, reward, terminated,
    truncated, info)``; ``snapshot() -> CoreState``; ``restore(CoreState)``."""

    def __init__(self, params: RoomsParams | None = None) -> None:
        p = params or RoomsParams()
        if not isinstance(p, RoomsParams):
            raise TypeError(f"params must be RoomsParams, got {type(p).__name__}")
        self.params = p
        self.weights: RewardWeights = p.reward_weights
        self._terms = tuple((f.name, getattr(self.weights, f.name), getattr(self, f"_reward_{f.name}"))
                            for f in dataclasses.fields(self.weights))
        self._dt = p.control_dt_s
        self._step_m = p.walk_speed_mps * p.control_dt_s
        self._turn = p.turn_step_deg
        self._r = p.agent_radius_m
        self._max_steps = p.max_steps
        self._need_hand = p.steps_for(p.log_hand_s)
        self._need_axe = p.steps_for(p.log_axe_s)
        self._need_door = p.steps_for(p.door_break_s)
        half = p.view_size // 2
        self._pad = max(int(math.ceil(half * math.sqrt(2.0))), int(math.ceil(p.reach_m))) + 2
        # view lattice in the agent frame: (forward, left) of each view cell, row-major
        fwd = np.repeat(np.arange(half, -half - 1, -1, dtype=np.float64), p.view_size)
        left = np.tile(np.arange(half, -half - 1, -1, dtype=np.float64), p.view_size)
        self._lattice = np.stack([fwd, left])  # (2, V*V)
        self._codes_col = np.arange(1, c.N_CODES, dtype=np.uint8)[:, None]  # channel k is code k + 1
        self._view_shape = (len(c.CHANNELS), p.view_size, p.view_size)
        self._stride = c.GRID_H + 2 * self._pad
        self._n_view = p.view_size * p.view_size
        self._off = np.zeros(2 * self._n_view)
        self._buf = np.zeros(2 * self._n_view)
        self._reach = p.reach_m
        self._rot: dict[float, np.ndarray] = {}
        self._grids: dict[tuple, _Grid] = {}
        self._render = None
        self._s: CoreState | None = None
        self._set(CoreState(0, c.DEFAULT_LAYOUT, 2.0, 4.5, 0.0, False, _NO_TARGET, 0, False, False, False, False, False, 0))

    # ------------------------------------------------------------------ state
    def _set(self, s: CoreState) -> None:
        self.seed, self.layout = s.seed, s.layout
        self.x, self.y, self.heading = s.x, s.y, s.heading_deg
        self.attacking, self.target, self.progress = s.attacking, s.target, s.progress
        self.axe, self.log, self.door_open, self.passed, self.gold = s.axe, s.log, s.door_open, s.passed, s.gold
        self.step_count = s.step
        self._grid = self._grid_for(s.layout, s.log, s.door_open)

    def snapshot(self) -> CoreState:
        """The whole state (immutable, picklable)."""
        return CoreState(self.seed, self.layout, self.x, self.y, self.heading, self.attacking, self.target,
                         self.progress, self.axe, self.log, self.door_open, self.passed, self.gold, self.step_count)

    def restore(self, state: CoreState) -> None:
        """Continue from `state` (a snapshot of a core with the same params)."""
        self._set(state)

    def _grid_for(self, layout: tuple, log: bool, door: bool) -> _Grid:
        key = (layout, log, door)
        g = self._grids.get(key)
        if g is None:
            codes = base_grid(layout, log, door)
            codes.setflags(write=False)
            padded = np.full((c.GRID_W + 2 * self._pad, c.GRID_H + 2 * self._pad), c.WALL, dtype=np.uint8)
            padded[self._pad:-self._pad, self._pad:-self._pad] = codes
            g = self._grids[key] = _Grid(codes, tuple(tuple(int(v) for v in row) for row in codes), padded,
                                         padded.ravel())
        return g

    @property
    def grid(self) -> np.ndarray:
        """(GRID_W, GRID_H) cell codes now (read-only), [i, j] = cell (x, y)."""
        return self._grid.codes

    @property
    def flags(self) -> dict[str, bool]:
        return {"axe": self.axe, "log": self.log, "door": self.passed, "gold": self.gold}

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int) -> dict[str, np.ndarray]:
        """Start an episode from `seed` (start pose, and the layout with randomize_layout)."""
        seed = int(seed)
        p = self.params
        rng = np.random.default_rng([seed, 17])
        x = float(rng.uniform(*c.START_X_M))
        y = float(rng.uniform(*c.START_Y_M))
        n_head = max(1, int(round(360.0 / self._turn)))
        heading = (int(rng.integers(n_head)) * self._turn) % 360.0
        if not p.randomize_start:
            x, y, heading = c.FIXED_START
        self._set(CoreState(seed, layout_for(seed, p.randomize_layout), x, y, heading, False, _NO_TARGET, 0,
                            False, False, False, False, False, 0))
        return self.observe()

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One control period with discrete `action` (constants.ACTION_LABELS order)."""
        if type(action) is int or isinstance(action, np.integer):
            a = int(action)
            if not 0 <= a < c.N_ACTIONS:
                check_action(a)
        else:
            a = check_action(action)
        events: list[str] = []
        touched = False
        if a == c.FORWARD or a == c.BACK:
            h = math.radians(self.heading)
            d = self._step_m if a == c.FORWARD else -self._step_m
            touched = self._move(d * math.cos(h), d * math.sin(h))
        elif a == c.TURN_LEFT:
            self.heading = (self.heading + self._turn) % 360.0
        elif a == c.TURN_RIGHT:
            self.heading = (self.heading - self._turn) % 360.0
        elif a == c.ATTACK_START:
            self.attacking = True
        elif a == c.ATTACK_STOP:
            self.attacking = False
        rows = self._grid.rows
        if not self.axe and rows[int(self.x)][int(self.y)] == c.PLATE_CELL:
            self.axe = True
            events.append("axe")
        if self.attacking:
            self._attack(events)
        else:
            self.target, self.progress = _NO_TARGET, 0
        if not self.passed and self.x > c.ROOM2_X_M:
            self.passed = True
            events.append("door")
        if touched and not self.gold:
            self.gold = True
            events.append("gold")
        self.step_count += 1
        terminated = self.gold
        truncated = not terminated and self.step_count >= self._max_steps
        ev = tuple(events)
        reward = 0.0
        for _, w, term in self._terms:
            reward += w * term(ev, truncated)
        info = {"flags": {"axe": self.axe, "log": self.log, "door": self.passed, "gold": self.gold}, "events": ev,
                "subgoals": (self.axe, self.log, self.passed, self.gold), "task_success": self.gold,
                "time_s": self.step_count * self._dt}
        return self.observe(), reward, terminated, truncated, info

    def reward_terms(self, events: tuple, truncated: bool) -> dict[str, float]:
        """Unweighted terms of a step with `events` (RewardWeights' field order)."""
        return {name: float(term(events, truncated)) for name, _, term in self._terms}

    # ------------------------------------------------------------------ rewards (RewardWeights' fields)
    def _reward_axe(self, events: tuple, truncated: bool) -> float:
        """1 at the step the axe is dispensed."""
        return 1.0 if "axe" in events else 0.0

    def _reward_log(self, events: tuple, truncated: bool) -> float:
        """1 at the step the log breaks."""
        return 1.0 if "log" in events else 0.0

    def _reward_gold(self, events: tuple, truncated: bool) -> float:
        """1 at the step the gold block is touched."""
        return 1.0 if "gold" in events else 0.0

    def _reward_action(self, events: tuple, truncated: bool) -> float:
        """1 at every step (one action chosen)."""
        return 1.0

    def _reward_timeout(self, events: tuple, truncated: bool) -> float:
        """1 at the step the time limit runs out without the gold."""
        return 1.0 if truncated else 0.0

    # ------------------------------------------------------------------ mechanics
    def overlap(self, x: float, y: float) -> int:
        """The code of a solid cell the agent's circle at (x, y) overlaps (GOLD_CELL first), else EMPTY."""
        r = self._r
        rows = self._grid.rows
        hit = c.EMPTY
        for i in range(int(x - r), int(x + r) + 1):
            col = rows[i]
            dx = 0.0 if i <= x <= i + 1 else (i - x if x < i else x - i - 1)
            for j in range(int(y - r), int(y + r) + 1):
                code = col[j]
                if code in c.SOLID:
                    dy = 0.0 if j <= y <= j + 1 else (j - y if y < j else y - j - 1)
                    if dx * dx + dy * dy < r * r:
                        if code == c.GOLD_CELL:
                            return code
                        hit = code
        return hit

    def _move(self, dx: float, dy: float) -> bool:
        """Move by (dx, dy), sliding along walls; True when the move ran into the gold block."""
        x, y = self.x, self.y
        hit = self.overlap(x + dx, y + dy)
        if not hit:
            self.x, self.y = x + dx, y + dy
            return False
        gold = hit == c.GOLD_CELL
        for nx, ny in ((x + dx, y), (x, y + dy)):
            h = self.overlap(nx, ny)
            gold = gold or h == c.GOLD_CELL
            if not h:
                self.x, self.y = nx, ny
                break
        return gold

    def facing(self) -> tuple[tuple[int, int], int]:
        """((i, j), code) of the first solid cell along the heading within reach (((-1, -1), EMPTY) if none).

        A grid traversal (Amanatides & Woo) of the cells the ray from the agent's centre passes through."""
        h = math.radians(self.heading)
        dx, dy = math.cos(h), math.sin(h)
        x, y = self.x, self.y
        i, j = int(x), int(y)
        rows = self._grid.rows
        if abs(dx) < 1e-12:
            si, tmx, tdx = 0, math.inf, math.inf
        else:
            si = 1 if dx > 0 else -1
            tmx = ((i + 1 - x) if dx > 0 else (x - i)) / abs(dx)
            tdx = 1.0 / abs(dx)
        if abs(dy) < 1e-12:
            sj, tmy, tdy = 0, math.inf, math.inf
        else:
            sj = 1 if dy > 0 else -1
            tmy = ((j + 1 - y) if dy > 0 else (y - j)) / abs(dy)
            tdy = 1.0 / abs(dy)
        reach = self._reach
        solid = c.SOLID
        while True:
            if tmx < tmy:
                t = tmx
                i += si
                tmx += tdx
            else:
                t = tmy
                j += sj
                tmy += tdy
            if t > reach:
                return _NO_TARGET, c.EMPTY
            code = rows[i][j]
            if code in solid:
                return (i, j), code

    def _attack(self, events: list[str]) -> None:
        cell, code = self.facing()
        if code == c.LOG_CELL:
            need = self._need_axe if self.axe else self._need_hand
        elif code == c.DOOR_CLOSED:
            need = self._need_door
        else:
            self.target, self.progress = _NO_TARGET, 0
            return
        if cell != self.target:
            self.target, self.progress = cell, 0
        self.progress += 1
        if self.progress >= need:
            if code == c.LOG_CELL:
                self.log = True
                events.append("log")
            self.door_open = True  # the log's mechanism opens the door; a broken door is open too
            self.target, self.progress = _NO_TARGET, 0
            self._grid = self._grid_for(self.layout, self.log, self.door_open)

    def break_progress(self) -> float:
        """Fraction of the current target's breaking done (0 when none)."""
        if self.progress == 0:
            return 0.0
        code = self._grid.rows[self.target[0]][self.target[1]]
        need = self._need_door if code == c.DOOR_CLOSED else (self._need_axe if self.axe else self._need_hand)
        return self.progress / need

    # ------------------------------------------------------------------ observations
    def symbolic(self) -> np.ndarray:
        """(C, V, V) uint8 egocentric one-hot view (module docstring)."""
        rot = self._rot.get(self.heading)
        if rot is None:
            h = math.radians(self.heading)
            cs, sn = math.cos(h), math.sin(h)
            rot = (np.array([[cs, -sn], [sn, cs]]) @ self._lattice).reshape(-1)  # world offsets: V*V x, then y
            if len(self._rot) < 4096:
                self._rot[self.heading] = rot
        n = self._n_view
        off, buf = self._off, self._buf
        off[:n] = self.x + self._pad
        off[n:] = self.y + self._pad
        np.add(rot, off, out=buf)
        ij = buf.astype(np.intp)  # floor: every padded coordinate is positive
        idx = ij[:n] * self._stride
        idx += ij[n:]
        codes = self._grid.flat.take(idx)
        return (codes == self._codes_col).view(np.uint8).reshape(self._view_shape)

    def vector(self) -> np.ndarray:
        h = math.radians(self.heading)
        return np.array([self.axe, self.log, self.door_open, self.attacking, self.break_progress(), math.sin(h),
                         math.cos(h)], dtype=np.float32)

    def image(self) -> np.ndarray:
        """(px, px, 3) uint8 first-person render of the current state."""
        if self._render is None:
            from services.simulator.rooms.render import Camera

            self._render = Camera(self.params)
        return self._render.render(self.snapshot())

    def observe(self) -> dict[str, np.ndarray]:
        obs = {"symbolic": self.symbolic(), "vector": self.vector()}
        if self.params.render:
            obs["image"] = self.image()
        return obs


def check_action(action: Any) -> int:
    """A discrete action as an int in [0, N_ACTIONS), or ValueError."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action is not numeric: {exc}") from None
    if a.size != 1:
        raise ValueError(f"a rooms action is one index, got shape {a.shape}")
    v = float(a.reshape(()))
    if not math.isfinite(v) or v != round(v) or not 0 <= v < c.N_ACTIONS:
        raise ValueError(f"a rooms action is an index in [0, {c.N_ACTIONS}), got {v}")
    return int(v)


mw.check_reward_terms(RoomsCore, RewardWeights)
