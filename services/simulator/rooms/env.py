"""Rooms world: (seed, RoomsParams) in -> State; (State, a discrete action index) in -> next State.

Fujimura & Kaneko 2018's Minecraft task (section 4) on a 15 x 9 grid of 1 m blocks: room 1
(x 1..6, y 1..7) with a stone pressure plate that dispenses a diamond axe and a log block whose
breaking opens the iron door (cell (7, 4)) in the bedrock wall between the rooms, and room 2
(x 8..13) with the gold block; touching it ends the episode (success); 100 s without it is a
timeout. The mechanics (kinematic agent, attacking, breaking times) are RoomsCore's (core.py);
this module wraps it in the World protocol (services/simulator/world.py): a State's `data` is
the core's immutable CoreState, so `step` never modifies the State it is given (``donate`` is
accepted and changes nothing).

Actions (one index, constants.ACTION_LABELS): no-op, forward, back, turn left, turn right (180
deg/s), start attacking, stop attacking. Observations: "symbolic" (C, V, V) uint8 egocentric
one-hot cell planes (constants.CHANNELS), "vector" (7: constants.VECTOR_NAMES), "pose" (3: x, y
metres, heading radians), "flags" (4: constants.FLAG_NAMES as 0/1) and, when ``params.render``,
"image" (px, px, 3) rgb8 first person. Rewards (RewardWeights, unweighted terms in
State.rewards): axe, log, gold (1 at the step each happens), action (1 every step, weight -0.01),
timeout (1 at the step the time limit is reached without the gold, weight -1).
State.info: "seed", "params", "task_success" (gold touched), "flags" ({axe, log, door, gold}:
door = the agent has passed into room 2), "door_open", "events" (subgoals achieved at this
step), "time_s", "return" (sum of rewards since reset), "layout" ((plate, log, gold) cells).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
from google.protobuf.message import Message

from services.simulator.rooms import constants as c
from services.simulator.rooms.core import CoreState, RoomsCore, check_action
from services.simulator.rooms.params import RewardWeights, RoomsParams
from services.simulator.world import ActionSpec, ObservationSpec, State, WorldSpec, control_dt_ns

__all__ = ["METRICS", "SERIES", "CoreState", "RewardWeights", "RoomsCore", "RoomsParams", "RoomsWorld"]

SERIES = ("pose", "flags", "vector")
"""observations a rollout records at every step"""
METRICS = ("success", "time_s", "return", "subgoals", "axe", "log", "door", "gold")
"""a rollout's final metrics: success (1/0), simulated time (s), return (sum of rewards), subgoals reached (0-4),
then each subgoal's flag (1/0)"""


class RoomsWorld:
    """The rooms world (registered as "rooms")."""

    name = "rooms"

    def __init__(self, params: RoomsParams | None = None) -> None:
        self._core = RoomsCore(params or RoomsParams())
        self._dt_ns = control_dt_ns(self._core.params.control_dt_s)

    @property
    def params(self) -> RoomsParams:
        return self._core.params

    @property
    def core(self) -> RoomsCore:
        """The core the world steps (its state is that of the last State stepped or reset)."""
        return self._core

    @classmethod
    def spec(cls, params: RoomsParams | None = None) -> WorldSpec:
        """This world as data (the control period, view size and image follow `params`, default the defaults)."""
        p = params or RoomsParams()
        return _spec(control_dt_ns(p.control_dt_s), p.view_size, p.image_px if p.render else 0)

    def reset(self, seed: int, params: RoomsParams | None = None) -> State:
        """Start an episode; `params` replaces the current ones."""
        if params is not None and params != self._core.params:
            if not isinstance(params, RoomsParams):
                raise TypeError(f"params must be RoomsParams, got {type(params).__name__}")
            self._core = RoomsCore(params)
            self._dt_ns = control_dt_ns(params.control_dt_s)
        core = self._core
        obs = core.reset(int(seed))
        info = {"seed": int(seed), "params": core.params, "task_success": False, "flags": core.flags,
                "door_open": False, "events": (), "time_s": 0.0, "return": 0.0, "layout": core.layout}
        zero = {f: 0.0 for f in _TERMS}
        return self._state(obs, 0.0, zero, False, info)

    def step(self, state: State, action: Any, *, donate: bool = False) -> State:
        """One control period with discrete `action` (an index; ValueError otherwise); `state` is not modified."""
        a = int(action) if type(action) is int and 0 <= action < c.N_ACTIONS else check_action(action)
        core = self._core
        if not isinstance(state.data, CoreState):
            raise TypeError("state was not made by a rooms world")
        core.restore(state.data)
        obs, reward, terminated, truncated, cinfo = core.step(a)
        terms = core.reward_terms(cinfo["events"], truncated)
        info = dict(state.info)
        info.update(task_success=cinfo["task_success"], flags=cinfo["flags"], door_open=core.door_open,
                    events=cinfo["events"], time_s=cinfo["time_s"], **{"return": info["return"] + reward})
        return self._state(obs, reward, terms, terminated or truncated, info)

    def _state(self, obs: dict, reward: float, terms: dict, done: bool, info: dict) -> State:
        core = self._core
        f = info["flags"]
        obs["pose"] = np.array([core.x, core.y, math.radians(core.heading)])
        obs["flags"] = np.array([f["axe"], f["log"], f["door"], f["gold"]], dtype=np.float64)
        for v in obs.values():
            v.setflags(write=False)
        return State(data=core.snapshot(), sim_time_ns=core.step_count * self._dt_ns,
                     step=core.step_count, obs=MappingProxyType(obs), reward=float(reward),
                     rewards=MappingProxyType(terms), done=bool(done), info=MappingProxyType(info))

    def metrics(self, state: State) -> Mapping[str, float]:
        """Final metrics of an episode ending in `state` (METRICS)."""
        f = state.info["flags"]
        return {"success": float(state.info["task_success"]), "time_s": state.sim_time_ns / 1e9,
                "return": float(state.info["return"]), "subgoals": float(sum(bool(v) for v in f.values())),
                **{k: float(f[k]) for k in c.FLAG_NAMES}}

    def sensor_frame(self, state: State) -> np.ndarray:
        """The first-person image at `state` (rendered whatever params.render says)."""
        if "image" in state.obs:
            return state.obs["image"]
        core = self._core
        if core._render is None:
            core.image()
        return core._render.render(state.data)

    def stream_messages(self, frame: Any) -> Iterable[tuple[str, Message]]:
        """No streams (spec.streams is empty): the image is an observation."""
        return ()


_TERMS = tuple(f for f in RewardWeights.__dataclass_fields__)


@functools.lru_cache(maxsize=16)
def _spec(dt_ns: int, view: int, image_px: int) -> WorldSpec:
    """The spec for a control period, view size and image side (0: no image)."""
    obs = [
        ObservationSpec("symbolic", (len(c.CHANNELS), view, view), names=()),
        ObservationSpec("vector", (len(c.VECTOR_NAMES),), names=c.VECTOR_NAMES),
        ObservationSpec("pose", (3,), names=("x", "y", "heading")),
        ObservationSpec("flags", (len(c.FLAG_NAMES),), names=c.FLAG_NAMES),
    ]
    if image_px:
        obs.append(ObservationSpec("image", (image_px, image_px, 3), image="rgb8"))
    return WorldSpec(
        name="rooms",
        control_dt_ns=dt_ns,
        actions=ActionSpec(size=1, discrete=c.N_ACTIONS, labels=c.ACTION_LABELS),
        observations=tuple(obs),
        streams=(),
        series=SERIES,
        metrics=METRICS,
        demonstration=False,
        render_param="render",
    )
