"""The rooms task's hierarchy (subgoals, the high-level expert's labels) and a scripted low-level expert.

Subgoals, in the order the task needs them: "axe" (step on the plate: the dispenser gives the
diamond axe), "log" (break the log), "door" (go through the opened iron door into room 2), "gold"
(touch the gold block). ``label_hi(flags)`` is the high-level expert (hg-DAgger's Label_HI): the
first subgoal not yet done. ``Expert(params).action(state, g)`` is the low-level expert: a
distance field (BFS over the grid's cells) to the cells that achieve `g`, a line-of-sight
shortcut along the path, turning toward the waypoint until the heading is within half a turn step
and walking; for the log it stands at the centre of a cell beside it, faces it and attacks (with
the door still closed, "door" and "gold" attack the iron door instead, ~25 s). It reads a
RoomsCore or its CoreState and never modifies either.
"""

from __future__ import annotations

import collections
import functools
import math
from collections.abc import Mapping

from services.simulator.rooms import constants as c
from services.simulator.rooms.core import CoreState, RoomsCore, base_grid
from services.simulator.rooms.params import RoomsParams

SUBGOALS = ("axe", "log", "door", "gold")
"""get the axe, break the log, go through the door, reach the gold"""
_LOOKAHEAD = 6
"""path cells the line-of-sight shortcut looks ahead"""
_LOS_STEP_M = 0.15
_LATERAL_M = 0.12
"""cross-track miss the walk tolerates before turning, metres"""
_ARRIVE_M = 0.3
"""close enough to a cell centre to attack from it"""
_NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1))


def subgoal_done(flags: Mapping[str, bool], g: str) -> bool:
    """Subgoal `g` is achieved in `flags` (info["flags"]: axe, log, door (passed into room 2), gold)."""
    if g not in SUBGOALS:
        raise ValueError(f"unknown subgoal {g!r}; subgoals: {SUBGOALS}")
    return bool(flags[g])


def label_hi(flags: Mapping[str, bool]) -> int:
    """The high-level expert's subgoal: the index in SUBGOALS of the first one not yet done (len(SUBGOALS) once all are)."""
    for k, g in enumerate(SUBGOALS):
        if not flags[g]:
            return k
    return len(SUBGOALS)


def flags_of(s: CoreState) -> dict[str, bool]:
    return {"axe": s.axe, "log": s.log, "door": s.passed, "gold": s.gold}


@functools.lru_cache(maxsize=512)
def _rows(layout: tuple, log: bool, door: bool) -> tuple:
    return tuple(tuple(int(v) for v in row) for row in base_grid(layout, log, door))


@functools.lru_cache(maxsize=2048)
def _distance(rows: tuple, goals: frozenset) -> dict:
    """BFS distance (cells, 4-connected over non-solid cells) of every reachable cell to `goals`."""
    dist = {g: 0 for g in goals}
    queue = collections.deque(goals)
    while queue:
        i, j = queue.popleft()
        for di, dj in _NEIGHBOURS:
            n = (i + di, j + dj)
            if n not in dist and 0 <= n[0] < c.GRID_W and 0 <= n[1] < c.GRID_H and rows[n[0]][n[1]] not in c.SOLID:
                dist[n] = dist[(i, j)] + 1
                queue.append(n)
    return dist


def _free_neighbours(rows: tuple, cell: tuple) -> frozenset:
    return frozenset((cell[0] + di, cell[1] + dj) for di, dj in _NEIGHBOURS
                     if rows[cell[0] + di][cell[1] + dj] not in c.SOLID)


class Expert:
    """The scripted low-level expert for one params (its speeds, radius and reach)."""

    def __init__(self, params: RoomsParams | None = None) -> None:
        self.params = p = params or RoomsParams()
        self._half_turn = p.turn_step_deg / 2 + 1e-6
        self._clear_r = p.agent_radius_m + 0.1
        self._reach = p.reach_m

    def action(self, state: RoomsCore | CoreState, g: str | int) -> int:
        """The expert's action toward subgoal `g` (a name or its index in SUBGOALS) at `state` (NOOP once `g` is
        done)."""
        s = state.snapshot() if isinstance(state, RoomsCore) else state
        if not isinstance(g, str):
            if not 0 <= int(g) < len(SUBGOALS):
                raise ValueError(f"subgoal index {g} outside [0, {len(SUBGOALS)})")
            g = SUBGOALS[int(g)]
        if subgoal_done(flags_of(s), g):
            return c.NOOP
        rows = _rows(s.layout, s.log, s.door_open)
        cell = (int(s.x), int(s.y))
        if g == "log":
            return self._break(s, rows, cell, s.layout[1])
        if g == "axe":
            goals = frozenset({s.layout[0]})
        elif g == "door":
            goals = frozenset({(c.DOOR_CELL[0] + 1, c.DOOR_CELL[1])})
        else:
            goals = _free_neighbours(rows, s.layout[2])
        dist = _distance(rows, goals)
        if cell not in dist:  # the door is still shut: break it (slow, but the only way)
            return self._break(s, rows, cell, c.DOOR_CELL)
        if s.attacking:
            return c.ATTACK_STOP
        if g == "gold" and cell in goals:
            gx, gy = s.layout[2]
            return self._toward(s, gx + 0.5, gy + 0.5)
        if g == "door" and cell in goals:  # just through: a step further in
            return self._toward(s, c.DOOR_CELL[0] + 1.5, c.DOOR_CELL[1] + 0.5)
        return self._navigate(s, rows, cell, dist)

    # ------------------------------------------------------------------ pieces
    def _break(self, s: CoreState, rows: tuple, cell: tuple, block: tuple) -> int:
        """Stand at the centre of a free cell beside `block`, face it, attack."""
        goals = _free_neighbours(rows, block)
        dist = _distance(rows, goals)
        if cell in goals:
            cx, cy = cell[0] + 0.5, cell[1] + 0.5
            if math.hypot(cx - s.x, cy - s.y) > _ARRIVE_M:
                if s.attacking:
                    return c.ATTACK_STOP
                return self._toward(s, cx, cy)
            turn = self._turn_to(s, block[0] + 0.5, block[1] + 0.5)
            if turn is not None:
                return turn
            return c.NOOP if s.attacking else c.ATTACK_START
        if s.attacking:
            return c.ATTACK_STOP
        return self._navigate(s, rows, cell, dist)

    def _navigate(self, s: CoreState, rows: tuple, cell: tuple, dist: dict) -> int:
        path = [cell]
        while dist[path[-1]] > 0 and len(path) <= _LOOKAHEAD:
            i, j = path[-1]
            path.append(min(((i + di, j + dj) for di, dj in _NEIGHBOURS if (i + di, j + dj) in dist),
                            key=lambda n: dist[n]))
        target = path[1] if len(path) > 1 else path[0]
        for n in path[2:]:
            if not self._line_clear(rows, s.x, s.y, n[0] + 0.5, n[1] + 0.5):
                break
            target = n
        return self._toward(s, target[0] + 0.5, target[1] + 0.5)

    def _turn_to(self, s: CoreState, tx: float, ty: float) -> int | None:
        """A turn toward (tx, ty), or None when the heading is within half a turn step of it."""
        err = (math.degrees(math.atan2(ty - s.y, tx - s.x)) - s.heading_deg + 180.0) % 360.0 - 180.0
        if abs(err) <= self._half_turn:
            return None
        return c.TURN_LEFT if err > 0 else c.TURN_RIGHT

    def _toward(self, s: CoreState, tx: float, ty: float) -> int:
        """Walk toward (tx, ty): forward while the heading passes within _LATERAL_M of it (or within half a turn
        step), else turn (the tolerance keeps the walk from alternating turns between two quantised headings)."""
        dx, dy = tx - s.x, ty - s.y
        err = (math.degrees(math.atan2(dy, dx)) - s.heading_deg + 180.0) % 360.0 - 180.0
        if abs(err) <= self._half_turn or (abs(err) < 45.0 and math.hypot(dx, dy) * abs(math.sin(math.radians(err))) < _LATERAL_M):
            return c.FORWARD
        return c.TURN_LEFT if err > 0 else c.TURN_RIGHT

    def _line_clear(self, rows: tuple, x0: float, y0: float, x1: float, y1: float) -> bool:
        """The agent's circle (plus a margin) can slide from (x0, y0) to (x1, y1) without touching a solid cell."""
        n = max(1, int(math.hypot(x1 - x0, y1 - y0) / _LOS_STEP_M) + 1)
        r = self._clear_r
        for k in range(1, n + 1):
            t = k / n
            if _overlaps(rows, x0 + t * (x1 - x0), y0 + t * (y1 - y0), r):
                return False
        return True


def _overlaps(rows: tuple, x: float, y: float, r: float) -> bool:
    for i in range(int(x - r), int(x + r) + 1):
        dx = 0.0 if i <= x <= i + 1 else (i - x if x < i else x - i - 1)
        for j in range(int(y - r), int(y + r) + 1):
            if rows[i][j] in c.SOLID:
                dy = 0.0 if j <= y <= j + 1 else (j - y if y < j else y - j - 1)
                if dx * dx + dy * dy < r * r:
                    return True
    return False


def run_expert(core: RoomsCore, seed: int, max_steps: int | None = None) -> tuple[bool, int, list[tuple[int, str]]]:
    """One episode of the hierarchical expert (label_hi + Expert) from `seed`: (success, steps, [(step, event)])."""
    expert = Expert(core.params)
    core.reset(seed)
    events: list[tuple[int, str]] = []
    limit = max_steps or core.params.max_steps
    for t in range(limit):
        s = core.snapshot()
        k = label_hi(flags_of(s))
        if k == len(SUBGOALS):
            break
        _, _, term, trunc, info = core.step(expert.action(s, SUBGOALS[k]))
        events += [(t + 1, e) for e in info["events"]]
        if term or trunc:
            return bool(info["task_success"]), t + 1, events
    return core.gold, core.step_count, events


def main(argv: list[str] | None = None) -> None:
    """``python -m services.simulator.rooms.tasks --seeds 200``: the hierarchical expert's success rate and episode
    lengths over seeds 0..N-1 (default params)."""
    import argparse
    import statistics

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--seeds", type=int, default=200)
    args = ap.parse_args(argv)
    core = RoomsCore()
    runs = [run_expert(core, s) for s in range(args.seeds)]
    lengths = [n for _, n, _ in runs]
    ok = sum(1 for success, _, _ in runs if success)
    print(f"expert: {ok}/{args.seeds} successes ({100 * ok / args.seeds:.1f} %), episode length mean "
          f"{statistics.mean(lengths):.1f} steps ({statistics.mean(lengths) * core.params.control_dt_s:.2f} s), "
          f"median {statistics.median(lengths):.0f}, [{min(lengths)}, {max(lengths)}]")
    for g in SUBGOALS:
        at = [t for _, _, ev in runs for t, e in ev if e == g]
        print(f"  {g:<5} reached in {len(at)}/{args.seeds}, mean step {statistics.mean(at):.1f}" if at else f"  {g}: never")


if __name__ == "__main__":
    main()
