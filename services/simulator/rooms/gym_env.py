"""RoomsEnv: the rooms task as a gymnasium environment (registered as "Valet/Rooms-v0").

    env = gymnasium.make("Valet/Rooms-v0", obs_mode="symbolic")   # or obs_mode="image", params=RoomsParams(...)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(1)         # constants.ACTION_LABELS order
    core = env.unwrapped.core                                      # the RoomsCore (snapshot/restore)

obs_mode "symbolic": a flat float32 Box of the symbolic view's one-hot planes (C * V * V, C-major:
constants.CHANNELS, then view rows, then columns) followed by the vector (constants.VECTOR_NAMES),
values in [-1, 1], for a plain MLP. obs_mode "image": the first-person image alone, a uint8 Box
(px, px, 3) (params.render is switched on). info: {"flags": {axe, log, door, gold}, "events":
subgoals achieved at this step, "subgoals": (axe, log, door, gold) done as bools in ``env.subgoals``
order, "task_success", "time_s"}; terminated on the gold, truncated at params.episode_s.

Without importing this module first, ``gymnasium.make("services.simulator.rooms.gym_env:Valet/Rooms-v0")``
imports and registers it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium
import numpy as np

from services.simulator.rooms import constants as c
from services.simulator.rooms.core import RoomsCore
from services.simulator.rooms.params import RoomsParams
from services.simulator.rooms.tasks import SUBGOALS

OBS_MODES = ("symbolic", "image")
ENV_ID = "Valet/Rooms-v0"


class RoomsEnv(gymnasium.Env):
    """Fujimura & Kaneko 2018's two-room Minecraft task on RoomsCore."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    subgoals = SUBGOALS
    """the task's subgoals in order (info["subgoals"]: which are done, as bools in this order)"""

    def __init__(self, obs_mode: str = "symbolic", params: RoomsParams | None = None,
                 render_mode: str | None = None) -> None:
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        p = params or RoomsParams()
        if obs_mode == "image" and not p.render:
            p = dataclasses.replace(p, render=True)
        if obs_mode == "symbolic" and p.render:
            p = dataclasses.replace(p, render=False)
        self.obs_mode = obs_mode
        self.render_mode = render_mode
        self.core = RoomsCore(p)
        self.action_space = gymnasium.spaces.Discrete(c.N_ACTIONS)
        if obs_mode == "symbolic":
            n = len(c.CHANNELS) * p.view_size * p.view_size + len(c.VECTOR_NAMES)
            self.observation_space = gymnasium.spaces.Box(-1.0, 1.0, (n,), dtype=np.float32)
        else:
            self.observation_space = gymnasium.spaces.Box(0, 255, (p.image_px, p.image_px, 3), dtype=np.uint8)
        self._seed = 0

    def _obs(self, obs: dict) -> np.ndarray:
        if self.obs_mode == "image":
            return obs["image"]
        return np.concatenate([obs["symbolic"].reshape(-1).astype(np.float32), obs["vector"]])

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # the episode seed: the given one, else drawn from the env's generator (seeded once by gymnasium)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        obs = self.core.reset(episode_seed)
        core = self.core
        info = {"flags": core.flags, "events": (), "subgoals": (core.axe, core.log, core.passed, core.gold),
                "task_success": False, "time_s": 0.0}
        return self._obs(obs), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.core.step(action)
        return self._obs(obs), float(reward), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self.core.image()
        return None

    def close(self) -> None:
        r = self.core._render
        if r is not None:
            r.close()
            self.core._render = None


if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="services.simulator.rooms.gym_env:RoomsEnv",
                       kwargs={"obs_mode": "symbolic"})
