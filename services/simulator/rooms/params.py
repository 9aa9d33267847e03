"""Rooms world parameters: one frozen dataclass of scalars (they travel as map<string, double>), validated on
construction (ValueError names the field)."""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weight of each reward term; RoomsCore's `_reward_<name>` method computes term <name> (the seed's design:
    +1 axe, +1 log, +1 gold, -0.01 per action, -1 when 100 s pass). Built from RoomsParams' ``reward_<name>``."""

    axe: float = 1.0
    """1 at the step the diamond axe is dispensed"""
    log: float = 1.0
    """1 at the step the log breaks"""
    gold: float = 1.0
    """1 at the step the gold block is touched (the episode ends, success)"""
    action: float = -0.01
    """1 at every step (an action was chosen)"""
    timeout: float = -1.0
    """1 at the step the time limit is reached without the gold"""


_BOOLS = ("render", "randomize_layout", "randomize_start")
_INTS = ("image_px", "view_size")


@dataclasses.dataclass(frozen=True)
class RoomsParams:
    """Everything a rooms episode depends on; same params and seed give the same episode."""

    control_dt_s: float = 0.05
    """control period (one action, one observation), seconds"""
    episode_s: float = 100.0
    """time limit, seconds (then truncated with the timeout penalty)"""
    walk_speed_mps: float = 4.317
    """forward/back speed, metres per second (Minecraft walking)"""
    turn_speed_dps: float = 180.0
    """turning speed, degrees per second (9 degrees a step)"""
    agent_radius_m: float = 0.3
    """the agent's collision circle (Minecraft's player is 0.6 blocks wide), metres"""
    reach_m: float = 2.0
    """attack reach from the agent's centre along its heading, metres"""
    log_hand_s: float = 3.0
    """attacking time that breaks the log by hand, seconds"""
    log_axe_s: float = 0.4
    """attacking time that breaks the log with the diamond axe, seconds"""
    door_break_s: float = 25.0
    """attacking time that breaks the iron door (hand or axe), seconds: far too slow to be worth it"""
    randomize_layout: bool = True
    """the seed also draws the plate, log and gold cells (else constants.DEFAULT_LAYOUT)"""
    randomize_start: bool = True
    """the seed draws the start pose in the start area (constants.START_X_M/START_Y_M, any of the 40 headings);
    else the seed's map's fixed start, constants.FIXED_START (the layout may still vary)"""
    view_size: int = 7
    """side of the egocentric symbolic view, cells (odd)"""
    render: bool = False
    """render the first-person "image" observation (MuJoCo, offscreen)"""
    image_px: int = 48
    """image side, pixels"""
    fov_deg: float = 70.0
    """camera vertical field of view, degrees"""
    reward_axe: float = 1.0
    """weight of the axe term (RewardWeights.axe)"""
    reward_log: float = 1.0
    """weight of the log term"""
    reward_gold: float = 1.0
    """weight of the gold term"""
    reward_action: float = -0.01
    """weight of the per-action term"""
    reward_timeout: float = -1.0
    """weight of the timeout term"""

    def __post_init__(self) -> None:
        def need(ok: bool, name: str, what: str) -> None:
            if not ok:
                raise ValueError(f"RoomsParams.{name} = {getattr(self, name)!r}: {what}")

        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in _BOOLS:
                if isinstance(v, (int, float)) and not isinstance(v, bool) and v in (0, 1):
                    object.__setattr__(self, f.name, bool(v))  # a bool sent as a double
                    v = bool(v)
                need(isinstance(v, bool), f.name, "must be a bool")
            else:
                need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v), f.name,
                     "must be a finite number")
                if f.name in _INTS:
                    need(float(v) == int(v), f.name, "must be an integer")
                    object.__setattr__(self, f.name, int(v))
        need(0.001 <= self.control_dt_s <= 1.0, "control_dt_s", "must lie in [0.001, 1] seconds")
        need(self.control_dt_s < self.episode_s <= 3600.0, "episode_s", "must lie in (control_dt_s, 3600] seconds")
        need(0.0 < self.turn_speed_dps * self.control_dt_s <= 90.0, "turn_speed_dps",
             "must be > 0 and turn at most 90 degrees a step")
        need(0.05 <= self.agent_radius_m <= 0.45, "agent_radius_m", "must lie in [0.05, 0.45] metres")
        need(0.0 < self.walk_speed_mps * self.control_dt_s < 1.0, "walk_speed_mps",
             "must be > 0 and move less than one block (1 m) a control step (no passing through walls)")
        need(self.agent_radius_m < self.reach_m <= 6.0, "reach_m", "must lie in (agent_radius_m, 6] metres")
        need(0.0 < self.log_hand_s <= 1000.0, "log_hand_s", "must lie in (0, 1000] seconds")
        need(0.0 < self.log_axe_s <= 1000.0, "log_axe_s", "must lie in (0, 1000] seconds")
        need(0.0 < self.door_break_s <= 10000.0, "door_break_s", "must lie in (0, 10000] seconds")
        need(3 <= self.view_size <= 15 and self.view_size % 2 == 1, "view_size", "must be odd, in [3, 15]")
        need(8 <= self.image_px <= 512, "image_px", "must lie in [8, 512] pixels")
        need(10.0 <= self.fov_deg <= 150.0, "fov_deg", "must lie in [10, 150] degrees")

    @property
    def max_steps(self) -> int:
        """control steps in an episode"""
        return int(math.ceil(self.episode_s / self.control_dt_s - 1e-9))

    @property
    def turn_step_deg(self) -> float:
        """heading change of one turn action, degrees"""
        return self.turn_speed_dps * self.control_dt_s

    def steps_for(self, seconds: float) -> int:
        """control steps of attacking that take `seconds` (at least 1)"""
        return max(1, int(math.ceil(seconds / self.control_dt_s - 1e-9)))

    @property
    def reward_weights(self) -> RewardWeights:
        """the reward_<name> fields as the weights dataclass the reward terms are checked against"""
        return RewardWeights(**{f.name: getattr(self, f"reward_{f.name}") for f in dataclasses.fields(RewardWeights)})


_MISSING = [f.name for f in dataclasses.fields(RewardWeights)
            if f"reward_{f.name}" not in {g.name for g in dataclasses.fields(RoomsParams)}]
if _MISSING:  # the flat weight fields and the weights dataclass must not drift apart
    raise TypeError(f"RoomsParams lacks reward_<name> fields for {_MISSING}")
