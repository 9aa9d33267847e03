"""Walking world parameters: one frozen dataclass of scalars (they travel as map<string, double>), validated on
construction (ValueError names the field)."""

from __future__ import annotations

import dataclasses
import math

from common import biped
from services.simulator.walking.model import ModelConfig


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """Weight of each reward term; the world's `_reward_<name>` method computes term <name>.

    Built from WalkingParams' flat ``reward_<name>`` fields (WalkingParams.reward_weights)."""

    alive: float = 1.0
    """1 while not fallen"""
    upright: float = 0.5
    """cosine of the torso's tilt from vertical"""
    forward_velocity: float = 1.0
    """whole-body CoM velocity along the base's heading, metres per second"""


@dataclasses.dataclass(frozen=True)
class WalkingParams:
    """Everything a walking episode depends on; same params and seed give the same episode."""

    timestep_s: float = 0.001
    """physics timestep, seconds; must divide control_dt_s"""
    control_dt_s: float = 0.005
    """control period (one action: 21 joint targets), seconds"""
    friction: float = 1.0
    """sole-floor sliding friction coefficient"""
    torso_mass_scale: float = 1.0
    """scales the WAIST link's mass and inertia (the chest: a model mismatch the planner does not know)"""
    servo_kp: float = biped.SERVO_KP
    """position servo stiffness, newton metres per radian (OP3-class)"""
    servo_force_nm: float = biped.SERVO_TORQUE
    """servo torque limit, newton metres"""
    joint_damping: float = biped.SERVO_DAMPING
    """joint viscous damping, newton metre seconds per radian"""
    joint_armature: float = biped.SERVO_ARMATURE
    """rotor inertia reflected at each joint, kilogram square metres"""
    ankle_tilt_gain: float = 0.5
    """stabiliser: stance ankle pitch/roll targets += this x torso pitch/roll, radians per radian (0: off)"""
    ankle_gyro_gain: float = 0.05
    """stabiliser: stance ankle pitch/roll targets += this x IMU pitch/roll rate, radians per (radian/second)"""
    stance_force_n: float = 3.0
    """a foot whose sole force exceeds this is in stance (stabiliser, `support`), newtons"""
    com_height: float = 0.21
    """start stance: whole-body CoM height above the floor, metres (biped.standing_pose)"""
    step_width: float = 0.074
    """start stance: distance between the sole centres, metres"""
    settle_s: float = 0.3
    """standing time simulated inside reset (servos holding the start stance), seconds"""
    init_noise_rad: float = 0.0
    """standard deviation of the seed's noise on the start joint angles (servo targets stay), radians"""
    push_force_n: float = 0.0
    """horizontal push on the BODY's centre of mass, newtons (0: none)"""
    push_start_s: float = 1.0
    """when the push begins, seconds after reset"""
    push_duration_s: float = 0.1
    """how long the push lasts, seconds"""
    push_yaw_deg: float = 0.0
    """direction the push points to, degrees from the world's +x towards +y"""
    episode_s: float = 20.0
    """time limit of an episode, seconds (a rollout also stops at its trajectory's end)"""
    fall_height_m: float = 0.1
    """fallen when the BODY origin is below this height, metres"""
    fall_tilt_deg: float = 45.0
    """fallen when the torso tilts more than this from vertical, degrees"""
    render: bool = False
    """stream sensor frames while running (joints, foot forces, ZMP, CoM, tf, scene)"""
    reward_alive: float = 1.0
    """weight of the alive term (RewardWeights.alive)"""
    reward_upright: float = 0.5
    """weight of the upright term"""
    reward_forward_velocity: float = 1.0
    """weight of the forward-velocity term"""

    def __post_init__(self) -> None:
        def need(ok: bool, name: str, what: str) -> None:
            if not ok:
                raise ValueError(f"WalkingParams.{name} = {getattr(self, name)!r}: {what}")

        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "render":
                need(isinstance(v, bool), f.name, "must be a bool")
            else:
                need(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v), f.name, "must be a finite number")
        # bounded below: a request must not ask for hours of physics (settle_s / timestep_s steps in `reset`)
        need(1e-4 <= self.timestep_s <= 0.005, "timestep_s", "must lie in [0.0001, 0.005] seconds")
        ratio = self.control_dt_s / self.timestep_s
        need(self.control_dt_s > 0 and abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1, "control_dt_s",
             f"must be a positive multiple of timestep_s = {self.timestep_s}")
        need(self.control_dt_s <= 0.05, "control_dt_s", "must be at most 0.05 seconds")
        need(0.05 <= self.friction <= 5.0, "friction", "must lie in [0.05, 5]")
        need(0.1 <= self.torso_mass_scale <= 5.0, "torso_mass_scale", "must lie in [0.1, 5]")
        need(0.0 < self.servo_kp <= 1000.0, "servo_kp", "must lie in (0, 1000] N m / rad")
        need(0.0 < self.servo_force_nm <= 100.0, "servo_force_nm", "must lie in (0, 100] N m")
        need(0.0 <= self.joint_damping <= 100.0, "joint_damping", "must lie in [0, 100] N m s / rad")
        need(0.0 <= self.joint_armature <= 1.0, "joint_armature", "must lie in [0, 1] kg m^2")
        need(abs(self.ankle_tilt_gain) <= 10.0, "ankle_tilt_gain", "must lie in [-10, 10] rad / rad")
        need(abs(self.ankle_gyro_gain) <= 1.0, "ankle_gyro_gain", "must lie in [-1, 1] rad / (rad/s)")
        need(0.0 <= self.stance_force_n <= 100.0, "stance_force_n", "must lie in [0, 100] N")
        need(0.1 <= self.com_height <= 0.27, "com_height", "must lie in [0.1, 0.27] metres")
        need(0.0 <= self.step_width <= 4 * biped.HIP_Y, "step_width", f"must lie in [0, {4 * biped.HIP_Y:.3f}] metres")
        need(0.0 <= self.settle_s <= 5.0, "settle_s", "must lie in [0, 5] seconds")
        need(0.0 <= self.init_noise_rad <= 0.2, "init_noise_rad", "must lie in [0, 0.2] radians")
        need(0.0 <= self.push_force_n <= 200.0, "push_force_n", "must lie in [0, 200] newtons")
        need(self.push_start_s >= 0.0, "push_start_s", "must be >= 0 seconds")
        need(self.push_duration_s >= 0.0, "push_duration_s", "must be >= 0 seconds")
        need(0.0 < self.episode_s <= 500.0, "episode_s", "must lie in (0, 500] seconds")
        need(0.0 <= self.fall_height_m < 0.27, "fall_height_m", "must lie in [0, 0.27) metres")
        need(0.0 < self.fall_tilt_deg <= 90.0, "fall_tilt_deg", "must lie in (0, 90] degrees")

    @property
    def substeps(self) -> int:
        """physics steps per control step"""
        return int(round(self.control_dt_s / self.timestep_s))

    @property
    def max_steps(self) -> int:
        """control steps in an episode"""
        return int(math.ceil(self.episode_s / self.control_dt_s - 1e-9))

    @property
    def model_config(self) -> ModelConfig:
        """the part of the params that changes the compiled model"""
        return ModelConfig(timestep_s=float(self.timestep_s), friction=float(self.friction),
                           torso_mass_scale=float(self.torso_mass_scale), servo_kp=float(self.servo_kp),
                           servo_force_nm=float(self.servo_force_nm), joint_damping=float(self.joint_damping),
                           joint_armature=float(self.joint_armature))

    @property
    def reward_weights(self) -> RewardWeights:
        """the reward_<name> fields as the weights dataclass the reward terms are checked against"""
        return RewardWeights(alive=self.reward_alive, upright=self.reward_upright,
                             forward_velocity=self.reward_forward_velocity)


_MISSING = [f.name for f in dataclasses.fields(RewardWeights)
            if f"reward_{f.name}" not in {g.name for g in dataclasses.fields(WalkingParams)}]
if _MISSING:  # the flat weight fields and the weights dataclass must not drift apart
    raise TypeError(f"WalkingParams lacks reward_<name> fields for {_MISSING}")
