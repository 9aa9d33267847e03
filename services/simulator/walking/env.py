"""Walking world: (seed, WalkingParams) in -> State; (State, 21 joint position targets in radians) in -> next State.

The 21-DOF small biped of ``common.biped`` (its MJCF is generated from the link table, model.py)
stands on a flat floor in ``biped.standing_pose(com_height, step_width)``. The action is the 21
joint position targets (``biped.JOINT_NAMES`` order) held for one control period. Inside `step`
a low-level stabiliser runs once a control period, as a servo controller's firmware would (not
the planner's business): at each stance ankle (a foot whose sole force exceeds
``params.stance_force_n``) the pitch and roll targets get

    ankle_pitch += ankle_tilt_gain * torso_pitch + ankle_gyro_gain * gyro_y
    ankle_roll  += ankle_tilt_gain * torso_roll  + ankle_gyro_gain * gyro_x

with torso pitch/roll the IMU's tilt from vertical about the BODY's y/x axes (pitch > 0 leans
forward, roll > 0 leans right) and the gyro's body rates; the targets are then clipped to the
joint ranges. Positive gains press the sole's edge on the side the torso leans to into the floor
(the toes when it leans forward), which rights the shin; tests/unit/test_walking_world.py holds
the sign (a push is recovered better with it than without feedback, and the opposite sign falls).
The stabiliser also runs while reset settles the start stance.

Observations (State.obs), measured after the period (the data holds a full mj_forward):
"joint_pos", "joint_vel", "ctrl" (21 each; ctrl = the servo targets commanded, stabiliser
included, clipped to the joint ranges), "base_pos" (3), "base_quat" (4, wxyz), "base_yaw" (1),
"tilt" (2: torso roll, pitch, radians), "com" (3, whole-body), "com_vel" (3), "cop" (2: measured
ZMP, the centre of pressure of the 8 sole-corner touch forces; NaN when no foot touches),
"contact_cop" (2: the same from MuJoCo's contact normal forces and points, ground truth; box-plane
contacts sit at the sole's corners, so the two agreed to 1e-15 m standing, leaning and walking
open loop when this was written), "cop_valid" (1),
"foot_forces" (8, newtons: left FL, FR, RL, RR, then right), "left_sole", "right_sole" (4: x, y,
z, yaw of the sole centre), "support" (1: 0 left, 1 right, 2 both, 3 none), "gyro" (3, rad/s).
Metres, radians, seconds throughout. State.info: "seed", "params", "fell", "task_success" (not
fallen), "warnings", "start" (the base's start (x, y)).

The episode ends (State.done) when the robot has fallen (BODY origin below fall_height_m or tilt
beyond fall_tilt_deg) or at episode_s. The seed drives only the start-pose noise
(init_noise_rad); the optional push is deterministic.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from collections.abc import Iterable, Mapping
from types import MappingProxyType

import mujoco
import numpy as np
from google.protobuf.message import Message

from common import biped
from services.simulator import mujoco_world as mw
from services.simulator.walking import constants as c
from services.simulator.walking import model as walking_model
from services.simulator.walking import streams
from services.simulator.walking.params import RewardWeights, WalkingParams
from services.simulator.world import ActionSpec, ObservationSpec, PhysicsDiverged, State, WorldSpec, control_dt_ns

_frozen = mw.frozen
_INITIAL = mw.InitialStates(16)
"""settled start states kept (one per model and stance)"""
SUPPORT_LEFT, SUPPORT_RIGHT, SUPPORT_BOTH, SUPPORT_NONE = 0, 1, 2, 3
"""values of the "support" observation"""
_COP_MIN_FORCE_N = 1e-6
"""below this total sole force the centre of pressure is undefined (NaN), newtons"""
_TAIL = np.zeros(17)
"""placeholder of the observation buffer's tail (_Layout: the values computed from the data)"""


@dataclasses.dataclass
class _Setup:
    """Everything derived from the params that does not change during an episode."""

    params: WalkingParams
    model: mujoco.MjModel
    qadr: slice | np.ndarray
    dadr: slice | np.ndarray
    root_qadr: int
    base: int
    corner_sites: np.ndarray
    """(8,) site ids, foot_forces order"""
    sole_sites: np.ndarray
    """(2,) left, right"""
    touch: slice | np.ndarray
    """sensordata of the 8 corner forces"""
    gyro: slice | np.ndarray
    quat: slice | np.ndarray
    com: slice | np.ndarray
    com_vel: slice | np.ndarray
    ankle_pitch: np.ndarray
    """(2,) actuator (= joint) index of each side's ankle pitch, left first"""
    ankle_roll: np.ndarray
    ctrl_low: np.ndarray
    """(21,) servo target limits (the joint ranges), radians"""
    ctrl_high: np.ndarray
    start_pose: np.ndarray
    start_pelvis: np.ndarray
    push: np.ndarray
    """(3,) world force while the push lasts, newtons"""
    push_steps: tuple[int, int]
    """control steps [first, end) whose period the push acts in"""
    weights: RewardWeights
    cos_fall_tilt: float
    initial: mujoco.MjData
    substeps: int = 1
    max_steps: int = 0
    dt_ns: int = 0
    ankle_pitch_list: tuple = ()
    ankle_roll_list: tuple = ()
    terms: tuple = ()
    """(name, weight, "_reward_<name>") of each reward term, in the weights' field order"""
    layout: "_Layout | None" = None


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Where everything sits in a State's one observation buffer (precomputed: the step's hot path).

    The buffer is [qpos | qvel | qacc | ctrl | sensordata | tail] copied from the data in one
    np.concatenate, then the tail (values computed from the data) filled in; the buffer is made
    read-only and each observation is a view of it (so every State owns its own read-only values).
    qpos, qvel and qacc sit first so one isfinite covers the divergence check's fields."""

    size: int
    n_finite: int
    """qpos + qvel + qacc: the leading values the divergence check needs finite"""
    touch: slice | np.ndarray
    quat: slice | np.ndarray
    scalars: slice
    """tail: base_yaw, tilt (roll, pitch), cop_valid, support"""
    cop: slice
    contact_cop: slice
    sole: slice
    """tail: left then right sole, (x, y, z, yaw) each"""
    base_z: int
    obs: tuple
    """(name, index into the buffer), State.obs order; a slice gives a view"""
    all_views: bool


def _index(ids: list[int]) -> slice | np.ndarray:
    """A slice when the indices are contiguous and increasing (a slice view is cheaper than a gather)."""
    if ids == list(range(ids[0], ids[0] + len(ids))):
        return slice(ids[0], ids[0] + len(ids))
    return np.array(ids)


class WalkingWorld:
    """The walking world (registered as "walking")."""

    name = "walking"

    def __init__(self, params: WalkingParams | None = None) -> None:
        self._views: _Views | None = None
        self._setup = self._build(params or WalkingParams())
        self._sensors: streams.Sensors | None = None

    # ------------------------------------------------------------------ setup
    @property
    def params(self) -> WalkingParams:
        return self._setup.params

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled model (shared between worlds of the same model params: read-only)."""
        return self._setup.model

    @property
    def start_pose(self) -> np.ndarray:
        """(21,) joint targets at reset (biped.standing_pose), radians."""
        return self._setup.start_pose.copy()

    def _build(self, params: WalkingParams) -> _Setup:
        if not isinstance(params, WalkingParams):
            raise TypeError(f"params must be WalkingParams, got {type(params).__name__}")
        m = walking_model.build(params.model_config)
        joints, pelvis = biped.standing_pose(params.com_height, params.step_width)
        sensor_adr = lambda name: int(m.sensor(name).adr[0])  # noqa: E731
        ankle = {s: [biped.JOINT_NAMES.index(f"{s[0].upper()}FOOT_{a}") for a in "YX"] for s in c.SIDES}
        yaw = math.radians(params.push_yaw_deg)
        first = int(round(params.push_start_s / params.control_dt_s))
        n_push = int(round(params.push_duration_s / params.control_dt_s)) if params.push_force_n > 0 else 0
        setup = _Setup(
            params=params,
            model=m,
            qadr=_index([int(m.joint(c.joint(n)).qposadr[0]) for n in biped.JOINT_NAMES]),
            dadr=_index([int(m.joint(c.joint(n)).dofadr[0]) for n in biped.JOINT_NAMES]),
            root_qadr=int(m.joint(c.ROOT_JOINT).qposadr[0]),
            base=int(m.body(c.BASE).id),
            corner_sites=np.array([m.site(c.corner_site(s, k)).id for s in c.SIDES for k in c.CORNERS]),
            sole_sites=np.array([m.site(c.sole_site(s)).id for s in c.SIDES]),
            touch=_index([sensor_adr(c.touch_sensor(s, k)) for s in c.SIDES for k in c.CORNERS]),
            gyro=_index(list(range(sensor_adr(c.GYRO), sensor_adr(c.GYRO) + 3))),
            quat=_index(list(range(sensor_adr(c.IMU_QUAT), sensor_adr(c.IMU_QUAT) + 4))),
            com=_index(list(range(sensor_adr(c.COM_SENSOR), sensor_adr(c.COM_SENSOR) + 3))),
            com_vel=_index(list(range(sensor_adr(c.COM_VEL_SENSOR), sensor_adr(c.COM_VEL_SENSOR) + 3))),
            ankle_pitch=np.array([ankle[s][0] for s in c.SIDES]),
            ankle_roll=np.array([ankle[s][1] for s in c.SIDES]),
            ctrl_low=m.actuator_ctrlrange[:, 0].copy(),
            ctrl_high=m.actuator_ctrlrange[:, 1].copy(),
            start_pose=joints,
            start_pelvis=pelvis,
            push=params.push_force_n * np.array([math.cos(yaw), math.sin(yaw), 0.0]),
            push_steps=(first, first + n_push),
            weights=params.reward_weights,
            cos_fall_tilt=math.cos(math.radians(params.fall_tilt_deg)),
            initial=None,  # type: ignore[arg-type]
            substeps=params.substeps,
            max_steps=params.max_steps,
            dt_ns=int(round(params.control_dt_s * 1e9)),
            ankle_pitch_list=tuple(ankle[s][0] for s in c.SIDES),
            ankle_roll_list=tuple(ankle[s][1] for s in c.SIDES),
            terms=tuple((f.name, getattr(params.reward_weights, f.name), f"_reward_{f.name}")
                        for f in dataclasses.fields(params.reward_weights)),
        )
        setup.layout = _layout(setup)
        if not (m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and (m.geom_condim == 3).all()):
            raise AssertionError("contact_cop assumes pyramidal cones of condim 3 (4 rows a contact)")
        setup.initial = self._initial_data(setup)
        return setup

    def _initial_data(self, setup: _Setup) -> mujoco.MjData:
        """Data at the start of an episode: the robot standing, servos holding the stance, settled (cached)."""
        p = setup.params
        key = (p.model_config, p.com_height, p.step_width, p.settle_s, p.control_dt_s, p.ankle_tilt_gain,
               p.ankle_gyro_gain, p.stance_force_n)
        return _INITIAL.get(key, lambda: self._settle(setup))

    def _settle(self, setup: _Setup) -> mujoco.MjData:
        """The start state built anew: the stance set, then settled with the servos and the stabiliser on."""
        p = setup.params
        m = setup.model
        d = mujoco.MjData(m)
        r = setup.root_qadr
        d.qpos[r:r + 3] = setup.start_pelvis  # soles flat on z = 0 (standing_pose)
        d.qpos[r + 3:r + 7] = (1.0, 0.0, 0.0, 0.0)
        d.qpos[setup.qadr] = setup.start_pose
        d.ctrl[:] = setup.start_pose
        mujoco.mj_forward(m, d)
        # The stabiliser runs while settling too (it is the robot's firmware, always on).
        for _ in range(int(round(p.settle_s / p.control_dt_s))):
            obs = self._make_state(d, step=0, info={}, first=True, setup=setup).obs
            d.ctrl[:] = _stabilised(setup, setup.start_pose, obs["foot_forces"], obs["tilt"], obs["gyro"])
            mujoco.mj_step(m, d, nstep=p.substeps)
            mujoco.mj_forward(m, d)
        cause = mw.divergence(d, np.zeros(len(mw.WARNINGS), dtype=np.int64))
        if cause:
            raise PhysicsDiverged(cause, step=0, sim_time_ns=0, detail="while settling the stance at reset")
        d.time = 0.0
        mujoco.mj_forward(m, d)
        mw.clear_warnings(d)
        return d

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int, params: WalkingParams | None = None) -> State:
        """Start an episode. `seed` drives only the start-pose noise; `params` replaces the current ones."""
        if params is not None and params != self._setup.params:
            self._setup = self._build(params)
            self._sensors = None
        setup = self._setup
        d = copy.copy(setup.initial)
        if setup.params.init_noise_rad > 0.0:
            rng = np.random.default_rng([int(seed), 11])
            d.qpos[setup.qadr] += rng.normal(0.0, setup.params.init_noise_rad, biped.N_JOINTS)
            mujoco.mj_forward(setup.model, d)
        r = setup.root_qadr
        info = {"seed": int(seed), "params": setup.params, "start": (float(d.qpos[r]), float(d.qpos[r + 1]))}
        return self._make_state(d, step=0, info=info, first=True)

    def step(self, state: State, action: np.ndarray, *, donate: bool = False) -> State:
        """One control period with joint targets `action` (21,), radians; `state` is not modified.

        `donate`: the caller gives `state` up (a rollout keeps no intermediate states), so its
        physics data is advanced in place instead of copied; `state` must not be used afterwards.
        Copying an MjData costs more than the physics of a control step, so a rollout donates.
        """
        setup = self._setup
        p = setup.params
        m = setup.model
        act = np.asarray(action, dtype=np.float64)
        if act.shape != (biped.N_JOINTS,):
            raise ValueError(f"action must have shape ({biped.N_JOINTS},), got {act.shape}")
        if not np.logical_and.reduce(np.isfinite(act)):
            raise ValueError(f"action holds non-finite values at {np.flatnonzero(~np.isfinite(act)).tolist()}")
        d = state.data if donate else copy.copy(state.data)
        v = self._views_of(d)
        obs = state.obs
        # The stabiliser reads the sensors at the start of the period (the state's data); the stance
        # feet are those the state's "support" holds (the same per-foot sums _stabilised takes).
        _stabilise_into(setup, act, obs["support"][0], obs["tilt"], obs["gyro"], v.ctrl)
        step = state.step + 1
        lo, hi = setup.push_steps
        if lo < hi:
            d.xfrc_applied[setup.base, :3] = setup.push if lo <= state.step < hi else 0.0
        before = v.warnings.tolist()
        # The data holds a full mj_forward of this instant and only ctrl/xfrc changed since, so the
        # first physics step needs only its acceleration stage and integration (mj_step2).
        mujoco.mj_step2(m, d)
        if setup.substeps > 1:
            mujoco.mj_step(m, d, nstep=setup.substeps - 1)
        # Observations of the instant the period ends at. The full mj_forward is needed: after
        # mj_step the kinematics, sensors and contact forces are those of the last substep's start,
        # and the touch sensors and contact_cop need the constraint forces of this instant (its
        # constraint solve also leaves the warm start the next period's mj_step2 begins from).
        mujoco.mj_forward(m, d)
        buf = np.concatenate(v.parts)
        lay = setup.layout
        # mw.divergence's checks in two calls (warnings unchanged, qpos/qvel/qacc finite: the buffer's
        # head); when either fails mw.divergence itself names the cause.
        if v.warnings.tolist() != before or not np.logical_and.reduce(np.isfinite(buf[:lay.n_finite])):
            cause = mw.divergence(d, np.array(before, dtype=v.warnings.dtype))
            if cause:
                raise PhysicsDiverged(cause, step=step, sim_time_ns=_ns(step, p))
        return self._finish_state(d, v, buf, setup, step=step, info=dict(state.info), first=False)

    @classmethod
    def spec(cls, params: WalkingParams | None = None) -> WorldSpec:
        """This world as data (the control period follows `params`, default the defaults)."""
        return _spec(control_dt_ns((params or WalkingParams()).control_dt_s))

    def metrics(self, state: State) -> Mapping[str, float]:
        """Final metrics of an episode ending in `state` (METRICS)."""
        o = state.obs
        x0, y0 = state.info["start"]
        return {
            "fell": float(state.info["fell"]),
            "distance_m": float(o["base_pos"][0] - x0),
            "lateral_m": float(o["base_pos"][1] - y0),
            "yaw_deg": math.degrees(float(o["base_yaw"][0])),
            "time_s": state.sim_time_ns / 1e9,
            "com_height_m": float(o["com"][2]),
        }

    def sensor_frame(self, state: State) -> streams.SensorFrame:
        """Joints, foot forces, ZMP, CoM, tf and (when due) the scene at `state`."""
        if self._sensors is None:
            self._sensors = streams.Sensors(self._setup.model)
        return self._sensors.frame(state.data, state.obs, state.sim_time_ns)

    def stream_messages(self, frame: streams.SensorFrame) -> Iterable[tuple[str, Message]]:
        """The messages of one sensor frame (joints, foot forces, ZMP, CoM, tf, scene), by topic."""
        return streams.messages(frame)

    # ------------------------------------------------------------------ state and rewards
    def _views_of(self, d: mujoco.MjData) -> "_Views":
        """The field views of `d` (each MjData field read builds a view: built once per MjData)."""
        cached = self._views
        if cached is not None and cached.data is d:
            return cached
        self._views = v = _Views(d)
        return v

    def _make_state(self, d: mujoco.MjData, *, step: int, info: dict, first: bool = False,
                    setup: _Setup | None = None) -> State:
        """The State of data `d` (after mj_forward); `setup` defaults to the world's (reset builds a new one)."""
        setup = setup or self._setup
        v = self._views_of(d)
        return self._finish_state(d, v, np.concatenate(v.parts), setup, step=step, info=info, first=first)

    def _finish_state(self, d: mujoco.MjData, v: "_Views", buf: np.ndarray, setup: _Setup, *, step: int,
                      info: dict, first: bool) -> State:
        """The State of data `d` whose buffer `buf` holds the copied head (np.concatenate(v.parts))."""
        p = setup.params
        lay = setup.layout
        # The IMU's framequat (its site is the BODY frame, so this is also the base's orientation).
        w, x, y, z = buf[lay.quat].tolist()
        # Rotation's third row: the world's vertical in the BODY frame (tilt is yaw-free).
        r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
        forces = buf[lay.touch]
        total = float(forces.sum())
        valid = total > _COP_MIN_FORCE_N
        site_xpos = v.site_xpos
        buf[lay.cop] = forces @ site_xpos[setup.corner_sites, :2] / total if valid else np.nan
        buf[lay.contact_cop] = _contact_cop(d)
        sole = buf[lay.sole].reshape(2, 4)
        sole[:, :3] = site_xpos[setup.sole_sites]
        mat = v.site_xmat[setup.sole_sites]
        sole[:, 3] = np.arctan2(mat[:, 3], mat[:, 0])
        # forces.reshape(2, 4).sum(axis=1) reduces each foot's 4 contiguous values like forces[:4].sum()
        left_f, right_f = (forces.reshape(2, 4).sum(axis=1) > p.stance_force_n).tolist()
        support = (SUPPORT_BOTH if right_f else SUPPORT_LEFT) if left_f else (SUPPORT_RIGHT if right_f else SUPPORT_NONE)
        buf[lay.scalars] = (math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)), math.atan2(r21, r22),
                            math.atan2(-r20, r22), 1.0 if valid else 0.0, float(support))
        buf.setflags(write=False)  # its views (the observations) are read-only with it
        obs = {name: buf[i] for name, i in lay.obs}
        if not lay.all_views:
            for a in obs.values():
                a.setflags(write=False)
        fell = bool(buf[lay.base_z] < p.fall_height_m or r22 < setup.cos_fall_tilt)
        info["fell"] = fell
        info["task_success"] = not fell
        if first:
            info["warnings"] = mw.warnings_dict(d)
            reward, terms = 0.0, mw.zero_rewards(setup.weights)
        else:  # the warnings stay as reset left them: any that grows raises PhysicsDiverged in step
            # mw.weighted_rewards with the fields read once (same terms, same order, same sum)
            ctx = _RewardContext(obs=obs, fell=fell, upright=r22)
            terms = {}
            reward = 0.0
            for name, weight, method in setup.terms:
                value = float(getattr(self, method)(ctx))
                terms[name] = value
                reward += weight * value
        # the dicts are this call's own: wrapping them is the read-only copy mw.frozen makes
        return State(
            data=d,
            sim_time_ns=int(step) * setup.dt_ns,
            step=step,
            obs=MappingProxyType(obs),
            reward=float(reward),
            rewards=MappingProxyType(terms),
            done=fell or step >= setup.max_steps,
            info=MappingProxyType(info),
        )

    def _reward_alive(self, ctx: "_RewardContext") -> float:
        """1 while not fallen, else 0."""
        return 0.0 if ctx.fell else 1.0

    def _reward_upright(self, ctx: "_RewardContext") -> float:
        """cos(torso tilt from vertical)."""
        return float(ctx.upright)

    def _reward_forward_velocity(self, ctx: "_RewardContext") -> float:
        """Whole-body CoM velocity along the base's heading, metres per second."""
        yaw = float(ctx.obs["base_yaw"][0])
        v = ctx.obs["com_vel"]
        return float(v[0] * math.cos(yaw) + v[1] * math.sin(yaw))


@dataclasses.dataclass(frozen=True)
class _RewardContext:
    obs: Mapping[str, np.ndarray]
    fell: bool
    upright: float


class _Views:
    """The MjData field views a step reads (valid as long as the MjData: its arrays never move)."""

    __slots__ = ("data", "ctrl", "site_xpos", "site_xmat", "warnings", "parts")

    def __init__(self, d: mujoco.MjData) -> None:
        self.data = d
        self.ctrl = d.ctrl
        self.site_xpos = d.site_xpos
        self.site_xmat = d.site_xmat
        self.warnings = d.warning.number
        self.parts = (d.qpos, d.qvel, d.qacc, self.ctrl, d.sensordata, _TAIL)


def _shift(i: slice | np.ndarray, off: int) -> slice | np.ndarray:
    return slice(i.start + off, i.stop + off) if isinstance(i, slice) else np.asarray(i) + off


def _layout(setup: _Setup) -> _Layout:
    m = setup.model
    oq, ov = 0, m.nq
    oa = ov + m.nv
    oc = oa + m.nv
    os_ = oc + m.nu
    ot = os_ + m.nsensordata
    r = setup.root_qadr
    scalars, cop, ccop, sole = slice(ot, ot + 5), slice(ot + 5, ot + 7), slice(ot + 7, ot + 9), slice(ot + 9, ot + 17)
    obs = (
        ("joint_pos", _shift(setup.qadr, oq)), ("joint_vel", _shift(setup.dadr, ov)), ("ctrl", slice(oc, oc + m.nu)),
        ("base_pos", slice(oq + r, oq + r + 3)), ("base_quat", _shift(setup.quat, os_)), ("base_yaw", slice(ot, ot + 1)),
        ("tilt", slice(ot + 1, ot + 3)), ("com", _shift(setup.com, os_)), ("com_vel", _shift(setup.com_vel, os_)),
        ("cop", cop), ("contact_cop", ccop), ("cop_valid", slice(ot + 3, ot + 4)),
        ("foot_forces", _shift(setup.touch, os_)), ("left_sole", slice(sole.start, sole.start + 4)),
        ("right_sole", slice(sole.start + 4, sole.stop)), ("support", slice(ot + 4, ot + 5)),
        ("gyro", _shift(setup.gyro, os_)),
    )
    return _Layout(size=ot + 17, n_finite=oc, touch=_shift(setup.touch, os_),
                   quat=_shift(setup.quat, os_), scalars=scalars, cop=cop, contact_cop=ccop, sole=sole,
                   base_z=oq + r + 2, obs=obs, all_views=all(isinstance(i, slice) for _, i in obs))


def _stabilise_into(setup: _Setup, act: np.ndarray, support: float, tilt: np.ndarray, gyro: np.ndarray,
                    out: np.ndarray) -> None:
    """_stabilised written into `out` (d.ctrl), the stance feet read from a State's "support"."""
    p = setup.params
    left = support == SUPPORT_LEFT or support == SUPPORT_BOTH
    right = support == SUPPORT_RIGHT or support == SUPPORT_BOTH
    if not (left or right):
        act.clip(setup.ctrl_low, setup.ctrl_high, out=out)
        return
    target = act.copy()
    dp = p.ankle_tilt_gain * tilt[1] + p.ankle_gyro_gain * gyro[1]
    dr = p.ankle_tilt_gain * tilt[0] + p.ankle_gyro_gain * gyro[0]
    pitch, roll = setup.ankle_pitch_list, setup.ankle_roll_list
    if left:
        target[pitch[0]] += dp
        target[roll[0]] += dr
    if right:
        target[pitch[1]] += dp
        target[roll[1]] += dr
    target.clip(setup.ctrl_low, setup.ctrl_high, out=out)


def _stabilised(setup: _Setup, act: np.ndarray, forces: np.ndarray, tilt: np.ndarray, gyro: np.ndarray) -> np.ndarray:
    """The servo targets: `act` plus the IMU feedback at the stance ankles (the module docstring's law).

    forces (8,) corner forces, newtons; tilt (2,) torso roll, pitch, radians; gyro (3,) body rates, rad/s."""
    p = setup.params
    stance = forces.reshape(2, 4).sum(axis=1) > p.stance_force_n
    if not stance.any():
        return np.clip(act, setup.ctrl_low, setup.ctrl_high)
    target = act.copy()
    target[setup.ankle_pitch[stance]] += p.ankle_tilt_gain * tilt[1] + p.ankle_gyro_gain * gyro[1]
    target[setup.ankle_roll[stance]] += p.ankle_tilt_gain * tilt[0] + p.ankle_gyro_gain * gyro[0]
    return np.clip(target, setup.ctrl_low, setup.ctrl_high)


def _contact_cop(d: mujoco.MjData) -> np.ndarray:
    """(2,) centre of pressure of MuJoCo's contact normal forces on the floor (NaN without contact), metres."""
    ncon = d.ncon
    if not ncon:
        return np.full(2, np.nan)
    con = d.contact
    adr = con.efc_address.tolist()
    efc = d.efc_force.tolist()
    # Pyramidal cone of condim 3: the normal force is the sum of the contact's 4 rows (mju_decodePyramid).
    fn = np.array([sum(efc[a:a + 4]) if a >= 0 else 0.0 for a in adr])
    total = float(fn.sum())
    return fn @ con.pos[:, :2] / total if total > _COP_MIN_FORCE_N else np.full(2, np.nan)


def _ns(step: int, p: WalkingParams) -> int:
    """Simulation time of control step `step`, integer nanoseconds (exact, no float drift)."""
    return int(step) * int(round(p.control_dt_s * 1e9))


mw.check_reward_terms(WalkingWorld, RewardWeights)

_XYZ = ("x", "y", "z")
_OBS = {
    "joint_pos": ((21,), biped.JOINT_NAMES), "joint_vel": ((21,), biped.JOINT_NAMES), "ctrl": ((21,), biped.JOINT_NAMES),
    "base_pos": ((3,), _XYZ), "base_quat": ((4,), ("w", "x", "y", "z")), "base_yaw": ((1,), ("yaw",)),
    "tilt": ((2,), ("roll", "pitch")), "com": ((3,), _XYZ), "com_vel": ((3,), _XYZ), "cop": ((2,), ("x", "y")),
    "contact_cop": ((2,), ("x", "y")), "cop_valid": ((1,), ("valid",)), "foot_forces": ((8,), c.FOOT_FORCE_NAMES),
    "left_sole": ((4,), ("x", "y", "z", "yaw")), "right_sole": ((4,), ("x", "y", "z", "yaw")),
    "support": ((1,), ("support",)), "gyro": ((3,), _XYZ),
}
SERIES = ("com", "cop", "contact_cop", "left_sole", "right_sole", "base_pos", "base_yaw", "foot_forces", "support")
"""observations a rollout records at every step"""
METRICS = ("fell", "distance_m", "lateral_m", "yaw_deg", "time_s", "com_height_m")
"""a rollout's final metrics: fell (1/0), base x and y travelled (metres), final base yaw (degrees),
simulated time (seconds), final CoM height (metres)"""


@functools.lru_cache(maxsize=8)
def _spec(dt_ns: int) -> WorldSpec:
    """The spec for a control period (cached: the service reads it on every interactive step)."""
    ranges = [biped.link(n).range for n in biped.JOINT_NAMES]
    return WorldSpec(
        name="walking",
        control_dt_ns=dt_ns,
        actions=ActionSpec(size=biped.N_JOINTS, names=tuple(biped.JOINT_NAMES),
                           low=tuple(float(lo) for lo, _ in ranges), high=tuple(float(hi) for _, hi in ranges)),
        observations=tuple(ObservationSpec(k, shape, names=tuple(names)) for k, (shape, names) in _OBS.items()),
        streams=streams.STREAMS,
        series=SERIES,
        metrics=METRICS,
        demonstration=False,
        render_param="render",
    )
