"""Dressing world: (seed, DressingParams) in -> State; (State, 14 joint targets in radians) in -> next State.

A dual-arm robot holds a T-shirt (its back hem) whose sleeves start on a seated mannequin's
raised forearms, and has to get the collar over the head around the neck and the sleeves up
past the elbows (Tamei et al. 2011; Koganti et al. 2015, 2016). The action is the 14 joint
position targets (constants.JOINT_NAMES order) held for one control period.

Observations (State.obs): "joint_pos", "joint_vel", "ctrl" (14 each), "gripper_pos" (2, 3),
"markers" (17, 3, ground truth), "topology" (12, common.topology.POSE_NAMES), "cloth_stretch"
(max edge length / rest length). State.info holds "seed", "params", "success" (per part and
"dressed"), "task_success", "grasp" (side -> held vertex or None), "slipped" ((side, step) of
each grasp the cloth slipped out of: a held vertex pulled more than GRASP_SLIP_M from its
gripper, or with its edges stretched beyond GRASP_SLIP_STRETCH at the end of a control period,
is released, as a real gripper would lose it) and "warnings" (MuJoCo warning counters).

Each reward term is one `_reward_<name>` method, weighted by `params.reward_weights.<name>`.
The episode ends (State.done) at `params.episode_s`, in a rollout as in step-wise use.
The spec (`spec()`) is what the simulator service knows of this world: 14 continuous joint
targets, the observations above, the camera/markers/joints/tf/topology/scene/reward streams (streams.py),
the topology and joint-angle series and the success metrics of a rollout's result, a scripted
demonstration.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from collections.abc import Iterable, Mapping
from typing import Any

import mujoco
import numpy as np
from google.protobuf.message import Message

from common import topology
from services.simulator import mujoco_world as mw
from services.simulator.dressing import constants as c
from services.simulator.dressing import demonstrator, robot, scene, sensors, streams, task
from services.simulator.dressing.params import DressingParams, RewardWeights
from services.simulator.world import ActionSpec, ObservationSpec, PhysicsDiverged, State, WorldSpec, control_dt_ns

MAX_STRETCH = 4.0
"""cloth edge length / rest length beyond which the cloth is declared diverged"""
GRASP_SLIP_M = 0.06
"""a held vertex farther than this from its gripper slips out (the grasp is released), metres"""
GRASP_SLIP_STRETCH = 3.0
"""a held vertex whose cloth edges are stretched beyond this (edge length / rest length) slips out"""
TOPOLOGY_TARGET = np.array([0.6, 0.5, 0.6, 0.3, 0.5, 0.2, 1.0, 0.5, 0.6, 1.0, 0.5, 0.6])
"""dressed-state topology coordinates (only writhes and body centers are used, see TOPOLOGY_TERMS)"""
TOPOLOGY_TERMS = np.array([0, 2, 3, 5, 6, 8, 9, 11])
"""indices of the pose vector the topology reward compares: each topology's writhe and body center"""
SUCCESS_PARTS = ("collar", "left_sleeve", "right_sleeve", "dressed")
"""per-part success (State.info["success"]); a rollout's metrics hold them as success/<part>"""
_frozen = mw.frozen


@dataclasses.dataclass
class _Setup:
    """Everything derived from the params that does not change during an episode."""

    params: DressingParams
    scene: scene.Scene
    model: mujoco.MjModel
    loops: task.MeshLoops | None
    sensors: sensors.Sensors
    thresholds: task.Thresholds
    qadr: np.ndarray
    dadr: np.ndarray
    grippers: np.ndarray
    grasp_eq: dict[str, int]
    start_pose: np.ndarray
    via_steps: np.ndarray
    via_joints: np.ndarray
    vertex_edges: np.ndarray
    """flex edge indices grouped by vertex (CSR with vertex_edges_adr)"""
    vertex_edges_adr: np.ndarray
    slip_length: np.ndarray
    """per flex edge: the length beyond which a held vertex slips (GRASP_SLIP_STRETCH x rest)"""
    initial: mujoco.MjData


_INITIAL = mw.InitialStates(16)
"""settled start states kept (one per posture and cloth option)"""


class DressingWorld:
    """The dressing world (registered as "dressing")."""

    name = "dressing"

    def __init__(self, params: DressingParams | None = None) -> None:
        self._setup = self._build(params or DressingParams())

    # ------------------------------------------------------------------ setup
    @property
    def params(self) -> DressingParams:
        return self._setup.params

    @property
    def action_size(self) -> int:
        return len(c.JOINT_NAMES)

    @property
    def model(self) -> mujoco.MjModel:
        """This world's private copy of the compiled model (grasp targets are written into it)."""
        return self._setup.model

    @property
    def start_pose(self) -> np.ndarray:
        """(14,) joint angles at reset (grippers on the back-hem grasp vertices), radians."""
        return self._setup.start_pose.copy()

    @property
    def loops(self) -> task.MeshLoops | None:
        return self._setup.loops

    @property
    def thresholds(self) -> task.Thresholds:
        return self._setup.thresholds

    @property
    def scene(self) -> scene.Scene:
        return self._setup.scene

    def _build(self, params: DressingParams) -> _Setup:
        if not isinstance(params, DressingParams):
            raise TypeError(f"params must be DressingParams, got {type(params).__name__}")
        sc = scene.build(params.scene_config)
        model = copy.copy(sc.model)
        loops = task.mesh_loops(sc.mesh) if sc.mesh is not None else None
        qadr = np.array([model.joint(n).qposadr[0] for n in c.JOINT_NAMES])
        dadr = np.array([model.joint(n).dofadr[0] for n in c.JOINT_NAMES])
        grippers = np.array([model.body(c.gripper(s)).id for s in c.SIDES])
        grasp_eq = {s: model.equality(c.grasp_equality(s)).id for s in c.SIDES} if sc.mesh is not None else {}
        start = demonstrator.start_pose(params)
        times, joints = demonstrator.via_points(params)
        # Trajectory row k is the target of control step k + 1 (row 0 is the start pose).
        via_steps = np.round(np.asarray(times) / params.control_dt_s).astype(np.int64) + 1
        edges = model.flex_edge.reshape(-1, 2) if model.nflex else np.zeros((0, 2), dtype=np.int64)
        owner = np.concatenate([edges[:, 0], edges[:, 1]])
        order = np.argsort(owner, kind="stable")
        vertex_edges = np.concatenate([np.arange(len(edges))] * 2)[order]
        vertex_edges_adr = np.searchsorted(owner[order], np.arange(model.nflexvert + 1))
        setup = _Setup(
            params=params,
            scene=sc,
            model=model,
            loops=loops,
            sensors=sensors.Sensors(model, loops, params, render_model=sc.model),
            thresholds=task.thresholds(sc.landmarks),
            qadr=qadr,
            dadr=dadr,
            grippers=grippers,
            grasp_eq=grasp_eq,
            start_pose=start,
            via_steps=via_steps,
            via_joints=np.asarray(joints, dtype=np.float64),
            vertex_edges=vertex_edges,
            vertex_edges_adr=vertex_edges_adr,
            slip_length=GRASP_SLIP_STRETCH * np.asarray(model.flexedge_length0, dtype=np.float64),
            initial=None,  # type: ignore[arg-type]
        )
        setup.initial = self._initial_data(setup)
        return setup

    def _initial_grasp(self, setup: _Setup) -> dict[str, int | None]:
        if setup.loops is None or not setup.params.grasp_at_start:
            return {s: None for s in c.SIDES}
        return dict(setup.scene.grasp_vertices)

    def _initial_data(self, setup: _Setup) -> mujoco.MjData:
        """Data at the start of an episode: robot at its start pose, cloth settled (cached)."""
        p = setup.params
        key = (p.scene_config, p.settle_s, p.grasp_at_start, p.control_dt_s)
        return _INITIAL.get(key, lambda: self._settle(setup))

    def _settle(self, setup: _Setup) -> mujoco.MjData:
        """The start state built anew: the robot at its start pose holding the grasp, the cloth settled."""
        p = setup.params
        m = setup.model
        d = mujoco.MjData(m)
        d.qpos[setup.qadr] = setup.start_pose
        d.ctrl[:] = setup.start_pose
        grasp = self._initial_grasp(setup)
        self._apply_grasp(setup, d, grasp)
        mujoco.mj_forward(m, d)
        for _ in range(int(round(p.settle_s / p.timestep_s))):
            mujoco.mj_step(m, d)
        cause = mw.divergence(d, np.zeros(len(mw.WARNINGS), dtype=np.int64))
        if cause:
            raise PhysicsDiverged(cause, step=0, sim_time_ns=0, detail="while settling the cloth at reset")
        d.time = 0.0
        mujoco.mj_forward(m, d)
        mw.clear_warnings(d)
        return d

    def _apply_grasp(self, setup: _Setup, d: mujoco.MjData, grasp: Mapping[str, int | None]) -> None:
        """Write the grasp (side -> vertex or None) into the world's model and `d`."""
        m = setup.model
        for side, eq in setup.grasp_eq.items():
            vertex = grasp.get(side)
            if vertex is None:
                d.eq_active[eq] = 0
                continue
            m.eq_obj2id[eq] = m.body(c.cloth_vertex_body(int(vertex))).id
            m.eq_data[eq, :6] = 0.0  # gripper origin <-> vertex body origin
            d.eq_active[eq] = 1

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int, params: DressingParams | None = None) -> State:
        """Start an episode. `seed` drives only the sensor noise; `params` replaces the current ones."""
        if params is not None and params != self._setup.params:
            self._setup = self._build(params)
        setup = self._setup
        data = copy.copy(setup.initial)
        grasp = self._initial_grasp(setup)
        self._apply_grasp(setup, data, grasp)
        info = {"seed": int(seed), "params": setup.params, "grasp": grasp, "slipped": ()}
        return self._make_state(data, step=0, action=setup.start_pose, prev_action=setup.start_pose, info=info, first=True)

    def step(self, state: State, action: np.ndarray, *, donate: bool = False) -> State:
        """One control period with joint targets `action` (14,), radians; `state` is not modified.

        `donate`: the caller gives `state` up (a rollout keeps no intermediate states), so its
        physics data is advanced in place instead of copied (saves about 4% of a control step,
        benchmarks/simulator.py); `state` must not be used afterwards.
        """
        setup = self._setup
        p = setup.params
        act = np.asarray(action, dtype=np.float64)
        if act.shape != (self.action_size,):
            raise ValueError(f"action must have shape ({self.action_size},), got {act.shape}")
        if not np.isfinite(act).all():
            raise ValueError(f"action holds non-finite values at {np.flatnonzero(~np.isfinite(act)).tolist()}")
        m = setup.model
        d = state.data if donate else copy.copy(state.data)
        self._apply_grasp(setup, d, state.info["grasp"])
        d.ctrl[:] = act
        before = mw.warning_counts(d)
        step = state.step + 1
        grasp = dict(state.info["grasp"])
        slipped = list(state.info.get("slipped", ()))
        for _ in range(p.substeps):
            mujoco.mj_step(m, d)
        # Slip is checked at the control rate (50 Hz), as a gripper's slip detector would run;
        # checked every substep, it raised the world's share outside mj_step by about a third
        # (benchmarks/simulator.py measures that share; the substep variant was a one-off trial).
        views = (d.flexvert_xpos, d.xpos, d.flexedge_length)  # each MjData read builds a wrapper
        for k, side in enumerate(c.SIDES):
            vertex = grasp.get(side)
            if vertex is not None and self._slips(views, k, vertex):
                # The cloth is pulled harder than a gripper can hold: it slips out.
                grasp[side] = None
                slipped.append((side, step))
                self._apply_grasp(setup, d, grasp)
        # Checked once a control step: warnings are counters and a blow-up leaves non-finite
        # state (or MuJoCo's own reset with a warning), so nothing is missed; per substep it
        # cost about 2% of a step.
        cause = mw.divergence(d, before)
        if cause:
            raise PhysicsDiverged(cause, step=step, sim_time_ns=_ns(step, p))
        stretch = _stretch(m, d)
        if stretch > MAX_STRETCH:
            raise PhysicsDiverged(
                "cloth over-stretched", step=step, sim_time_ns=_ns(step, p), detail=f"max edge length {stretch:.2f} x rest"
            )
        info = dict(state.info)
        info["grasp"] = grasp
        info["slipped"] = tuple(slipped)
        return self._make_state(d, step=step, action=act, prev_action=np.asarray(state.obs["ctrl"]), info=info)

    @classmethod
    def spec(cls, params: DressingParams | None = None) -> WorldSpec:
        """This world as data (the control period follows `params`, default the defaults)."""
        return _spec(control_dt_ns((params or DressingParams()).control_dt_s))

    def metrics(self, state: State) -> Mapping[str, float]:
        """Final metrics of an episode ending in `state`: success/<part> (0 or 1) and the cloth's stretch."""
        m = {f"success/{k}": float(v) for k, v in state.info["success"].items()}
        m["cloth_stretch"] = float(state.obs["cloth_stretch"])
        return m

    def stream_messages(self, frame: sensors.SensorFrame) -> Iterable[tuple[str, Message]]:
        """The messages of one sensor frame (camera, markers, joints, tf, topology, scene, reward), by topic."""
        return streams.messages(frame)

    def demonstration(self, params: DressingParams | None = None) -> np.ndarray:
        """The scripted demonstration (T, 14) for `params` (default: the current ones); row 0 is the start pose."""
        return demonstrator.demo_trajectory(params or self._setup.params)

    def _slips(self, views: tuple[np.ndarray, np.ndarray, np.ndarray], gripper: int, vertex: int) -> bool:
        """Whether held `vertex` is pulled out of gripper index `gripper` (too far, or its cloth too taut).

        `views`: the data's (flexvert_xpos, xpos, flexedge_length) arrays."""
        setup = self._setup
        vert_xpos, body_xpos, edge_length = views
        gap = vert_xpos[vertex] - body_xpos[setup.grippers[gripper]]
        if gap @ gap > GRASP_SLIP_M**2:
            return True
        edges = setup.vertex_edges[setup.vertex_edges_adr[vertex] : setup.vertex_edges_adr[vertex + 1]]
        return bool((edge_length[edges] > setup.slip_length[edges]).any())

    def sensor_frame(self, state: State) -> sensors.SensorFrame:
        """Camera (when params.render), markers (with the params' noise), joints, tf, 3D scene and reward at `state`."""
        rng = np.random.default_rng([int(state.info["seed"]), int(state.step), 7])
        return self._setup.sensors.frame(state.data, state.sim_time_ns, rng, reward=state.reward, rewards=state.rewards)

    def grasp(self, state: State, side: str, vertex: int | None) -> State:
        """`state` with gripper `side` holding cloth vertex `vertex` (None releases), effective from the next step.

        The constraint is switched at run time (eq_active; eq_obj2id/eq_data re-target it), so
        no recompilation happens. A gripper can only take a vertex within GRASP_SLIP_M of it
        (ValueError otherwise); the vertex is then pulled onto the gripper.
        """
        setup = self._setup
        if side not in c.SIDES:
            raise ValueError(f"side must be one of {c.SIDES}, got {side!r}")
        if setup.loops is None:
            raise ValueError("this world has no cloth (params.cloth is False)")
        if vertex is not None:
            if not 0 <= int(vertex) < setup.model.nflexvert:
                raise ValueError(f"vertex must lie in [0, {setup.model.nflexvert}), got {vertex}")
            gap = float(np.linalg.norm(state.data.flexvert_xpos[int(vertex)] - state.obs["gripper_pos"][c.SIDES.index(side)]))
            if gap > GRASP_SLIP_M:
                raise ValueError(f"vertex {vertex} is {gap:.3f} m from the {side} gripper (a grasp reaches {GRASP_SLIP_M} m)")
        grasp = dict(state.info["grasp"])
        grasp[side] = None if vertex is None else int(vertex)
        d = copy.copy(state.data)
        self._apply_grasp(setup, d, grasp)
        info = dict(state.info)
        info["grasp"] = grasp
        return dataclasses.replace(state, data=d, info=_frozen(info))

    def nearest_vertex(self, state: State, side: str) -> int:
        """The cloth vertex closest to gripper `side` in `state`."""
        if self._setup.loops is None:
            raise ValueError("this world has no cloth (params.cloth is False)")
        gap = np.linalg.norm(state.data.flexvert_xpos - state.obs["gripper_pos"][c.SIDES.index(side)], axis=1)
        return int(np.argmin(gap))

    # ------------------------------------------------------------------ state and rewards
    def _make_state(self, d: mujoco.MjData, *, step: int, action: np.ndarray, prev_action: np.ndarray, info: dict, first: bool = False) -> State:
        setup = self._setup
        p = setup.params
        five = setup.sensors.mannequin_markers(d)
        if setup.loops is not None:
            pose = task.topology_coordinates(d.flexvert_xpos, setup.loops, five)
            done_parts = task.success(pose, setup.thresholds)
            stretch = _stretch(setup.model, d)
        else:
            pose = np.full(12, np.nan)
            done_parts = {"collar": False, "left_sleeve": False, "right_sleeve": False, "dressed": False}
            stretch = 1.0
        obs = {
            "joint_pos": d.qpos[setup.qadr].copy(),
            "joint_vel": d.qvel[setup.dadr].copy(),
            "ctrl": np.asarray(action, dtype=np.float64).copy(),
            "gripper_pos": d.xpos[setup.grippers].copy(),
            "markers": setup.sensors.true_markers(d),
            "topology": pose,
            "cloth_stretch": np.array(stretch),
        }
        for v in obs.values():
            v.setflags(write=False)
        info = dict(info)
        info["success"] = _frozen(done_parts)
        info["task_success"] = bool(done_parts["dressed"])
        info["warnings"] = mw.warnings_dict(d)
        if first:
            reward, terms = 0.0, mw.zero_rewards(p.reward_weights)
        else:
            ctx = _RewardContext(step=step, obs=obs, prev_action=np.asarray(prev_action), success=done_parts)
            reward, terms = mw.weighted_rewards(self, p.reward_weights, ctx)
        return State(
            data=d,
            sim_time_ns=_ns(step, p),
            step=step,
            obs=_frozen(obs),
            reward=float(reward),
            rewards=_frozen(terms),
            done=step >= p.max_steps,
            info=_frozen(info),
        )

    def _reward_via_points(self, ctx: "_RewardContext") -> float:
        """-sum over via-points due at this step of ||V_j - q||^2 (Koganti 2016 slides: R = sum ||V_ij - pi_i(t_ij)||^2)."""
        due = np.flatnonzero(self._setup.via_steps == ctx.step)
        if due.size == 0:
            return 0.0
        q = ctx.obs["joint_pos"]
        return -float(sum(np.sum((self._setup.via_joints[j] - q) ** 2) for j in due))

    def _reward_topology(self, ctx: "_RewardContext") -> float:
        """-(Euclidean distance of writhes and body centers to TOPOLOGY_TARGET)."""
        pose = ctx.obs["topology"]
        if not np.isfinite(pose).all():
            return 0.0
        return -float(np.linalg.norm(pose[TOPOLOGY_TERMS] - TOPOLOGY_TARGET[TOPOLOGY_TERMS]))

    def _reward_success(self, ctx: "_RewardContext") -> float:
        """1 while the shirt is on (collar and both sleeves), else 0."""
        return 1.0 if ctx.success["dressed"] else 0.0

    def _reward_action_rate(self, ctx: "_RewardContext") -> float:
        """-||a_t - a_{t-1}||^2, radians^2."""
        return -float(np.sum((ctx.obs["ctrl"] - ctx.prev_action) ** 2))


@dataclasses.dataclass(frozen=True)
class _RewardContext:
    step: int
    obs: Mapping[str, np.ndarray]
    prev_action: np.ndarray
    success: Mapping[str, bool]


def _ns(step: int, p: DressingParams) -> int:
    """Simulation time of control step `step`, integer nanoseconds (exact, no float drift)."""
    return int(step) * int(round(p.control_dt_s * 1e9))


def _stretch(m: mujoco.MjModel, d: mujoco.MjData) -> float:
    if m.nflex == 0:
        return 1.0
    return float(np.max(d.flexedge_length / np.maximum(m.flexedge_length0, 1e-9)))


mw.check_reward_terms(DressingWorld, RewardWeights)

_OBS_SHAPES = {
    "joint_pos": (14,), "joint_vel": (14,), "ctrl": (14,), "gripper_pos": (2, 3), "markers": (17, 3),
    "topology": (12,), "cloth_stretch": (),
}


@functools.lru_cache(maxsize=8)
def _spec(dt_ns: int) -> WorldSpec:
    """The spec for a control period (cached: the service reads it on every interactive step)."""
    names = {"joint_pos": c.JOINT_NAMES, "joint_vel": c.JOINT_NAMES, "ctrl": c.JOINT_NAMES, "topology": topology.POSE_NAMES}
    return WorldSpec(
        name="dressing",
        control_dt_ns=dt_ns,
        actions=ActionSpec(
            size=len(c.JOINT_NAMES),
            names=tuple(c.JOINT_NAMES),
            low=tuple(float(robot.JOINT_RANGE[n.split("_", 1)[1]][0]) for n in c.JOINT_NAMES),
            high=tuple(float(robot.JOINT_RANGE[n.split("_", 1)[1]][1]) for n in c.JOINT_NAMES),
        ),
        observations=tuple(ObservationSpec(k, v, names=tuple(names.get(k, ()))) for k, v in _OBS_SHAPES.items()),
        streams=streams.STREAMS,
        series=("topology", "joint_pos"),
        metrics=tuple(f"success/{k}" for k in SUCCESS_PARTS) + ("cloth_stretch",),
        demonstration=True,
        render_param="render",
    )
