"""Dressing world parameters: one frozen dataclass, validated on construction (ValueError names the field)."""

from __future__ import annotations

import dataclasses
import math

from services.simulator.dressing import scene

LEARNER_SHOULDER_DEG = (65.0, 70.0, 75.0, 80.0)
"""shoulder inclinations of the learner's demonstrations (Koganti et al., NIPS 2016 workshop)"""
ESTIMATOR_POSTURES = tuple((h, s) for h in (30.0, 45.0) for s in (70.0, 75.0, 80.0))
"""(head, shoulder) inclinations of the estimator's six trials (Koganti et al., IROS 2015)"""


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weight of each reward term; the world's `_reward_<name>` method computes term <name>."""

    via_points: float = 1.0
    """-(squared joint distance, rad^2) to the via-point due at this step (Koganti 2016 slides)"""
    topology: float = 0.1
    """-(distance of the topology coordinates' writhes and body centers to the dressed target)"""
    success: float = 1.0
    """1 while the shirt is on (collar and both sleeves), else 0"""
    action_rate: float = 0.01
    """-(squared change of the joint targets since the last step, rad^2)"""


MIN_TIMESTEP_S = 5e-4
"""smallest physics timestep, seconds (a quarter of the default: a 5 s settle is then 10,000 steps)"""
MAX_CONTROL_DT_S = 0.1
"""longest control period, seconds (200 substeps at the smallest timestep)"""


@dataclasses.dataclass(frozen=True)
class DressingParams:
    """Everything a dressing episode depends on; same params and seed give the same episode."""

    head_inclination_deg: float = 30.0
    """neck-to-head line's angle from +z (forward), degrees; the seed uses 30 and 45"""
    shoulder_inclination_deg: float = 75.0
    """arms' angle from +z (forward), degrees; the seeds use 65-80"""
    cloth: bool = True
    """simulate the T-shirt (False: mannequin and robot only, for kinematics and fast tests)"""
    cloth_spacing_m: float = 0.03
    """T-shirt pattern grid spacing, metres (0.03: 512 vertices; 0.04: 305, about 2x faster; 0.05: 189,
    too coarse: the arms slip through the sleeves)"""
    cloth_selfcollide: bool = False
    """let the cloth collide with itself (about 20-45% slower)"""
    cloth_solref_s: float = 0.004
    """time constant of the cloth's edge constraints, seconds (stiffer when smaller; >= 2 timesteps)"""
    timestep_s: float = scene.TIMESTEP_S
    """physics timestep, seconds"""
    control_dt_s: float = 0.02
    """control period (one action / trajectory row), seconds; a multiple of timestep_s"""
    episode_s: float = 8.0
    """time limit of an episode driven by `step`, seconds (a rollout runs its trajectory's length)"""
    settle_s: float = 0.3
    """cloth settling time simulated inside `reset` (robot holding its start pose), seconds"""
    grasp_at_start: bool = True
    """the grippers hold the two back-hem vertices from the start"""
    render: bool = False
    """produce camera images in sensor frames"""
    segmentation: bool = False
    """also render the ground-truth segmentation (labels constants.SEG_*) in sensor frames"""
    depth_noise_m: float = 0.0
    """depth noise standard deviation at 1 m, metres (grows with distance squared)"""
    depth_dropout: float = 0.0
    """fraction of depth pixels made invalid (0) at random, besides those out of range"""
    marker_noise_m: float = 0.0
    """motion-capture marker noise standard deviation, metres (each axis)"""
    marker_dropout: float = 0.0
    """probability that a marker is occluded (NaN) in a sensor frame"""
    reward_weights: RewardWeights = dataclasses.field(default_factory=RewardWeights)
    """weights of the reward terms"""

    def __post_init__(self) -> None:
        def need(ok: bool, name: str, what: str) -> None:
            if not ok:
                raise ValueError(f"DressingParams.{name} = {getattr(self, name)!r}: {what}")

        for name in ("head_inclination_deg", "shoulder_inclination_deg"):
            need(math.isfinite(getattr(self, name)), name, "must be finite")
        need(0.0 <= self.head_inclination_deg <= 60.0, "head_inclination_deg", "must lie in [0, 60] degrees")
        need(55.0 <= self.shoulder_inclination_deg <= 90.0, "shoulder_inclination_deg", "must lie in [55, 90] degrees")
        need(0.015 <= self.cloth_spacing_m <= 0.08, "cloth_spacing_m", "must lie in [0.015, 0.08] metres")
        # Bounded below and control_dt_s above so that a request cannot ask for hours of physics in one reset or
        # control step (settle_s / timestep_s steps in `reset`, substeps a step): a step checks its query, a substep not.
        need(MIN_TIMESTEP_S <= self.timestep_s <= 0.01, "timestep_s", f"must lie in [{MIN_TIMESTEP_S}, 0.01] seconds")
        need(self.cloth_solref_s >= 2 * self.timestep_s, "cloth_solref_s", "must be >= 2 timesteps")
        ratio = self.control_dt_s / self.timestep_s if self.timestep_s > 0 else 0.0
        need(
            self.control_dt_s > 0 and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1,
            "control_dt_s",
            f"must be a positive multiple of timestep_s = {self.timestep_s}",
        )
        need(self.control_dt_s <= MAX_CONTROL_DT_S, "control_dt_s", f"must be at most {MAX_CONTROL_DT_S} seconds")
        need(self.episode_s > 0 and math.isfinite(self.episode_s), "episode_s", "must be > 0 seconds")
        need(0.0 <= self.settle_s <= 5.0, "settle_s", "must lie in [0, 5] seconds")
        need(self.depth_noise_m >= 0.0, "depth_noise_m", "must be >= 0 metres")
        need(0.0 <= self.depth_dropout <= 1.0, "depth_dropout", "must lie in [0, 1]")
        need(self.marker_noise_m >= 0.0, "marker_noise_m", "must be >= 0 metres")
        need(0.0 <= self.marker_dropout <= 1.0, "marker_dropout", "must lie in [0, 1]")
        need(not self.segmentation or self.render, "segmentation", "needs render=True")
        need(isinstance(self.reward_weights, RewardWeights), "reward_weights", "must be a RewardWeights")

    @property
    def substeps(self) -> int:
        """physics steps per control step"""
        return int(round(self.control_dt_s / self.timestep_s))

    @property
    def max_steps(self) -> int:
        """control steps in an episode driven by `step`"""
        return int(math.ceil(self.episode_s / self.control_dt_s - 1e-9))

    @property
    def scene_config(self) -> scene.SceneConfig:
        """the part of the params that changes the compiled model"""
        return scene.SceneConfig(
            head_inclination_deg=float(self.head_inclination_deg),
            shoulder_inclination_deg=float(self.shoulder_inclination_deg),
            cloth=self.cloth,
            cloth_spacing_m=float(self.cloth_spacing_m),
            cloth_solref_s=float(self.cloth_solref_s),
            cloth_selfcollide=self.cloth_selfcollide,
            timestep_s=float(self.timestep_s),
        )
