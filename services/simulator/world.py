"""Simulated worlds: a world name and params in -> a Playground-shaped world (reset/step over State) out.

Every world (dressing; walking and rooms later; a plugin's) has the same surface:

    world = make_world("dressing", shoulder_inclination_deg=70.0)
    spec = world.spec(world.params)              # what it is, as data (WorldSpec; a classmethod)
    state = world.reset(seed=0)                  # or world.reset(0, other_params)
    state = world.step(state, action)            # action: spec.actions (continuous values or an index)

`step` does not modify the state it is given: it returns a new State that owns a new copy
of the physics data, so a State can be kept, compared or stepped again. The simulator service
and `run_rollout` read only the spec: the control period, the action space, the observations
(which are images), the streams a rendered rollout publishes, the observations recorded every
step into a rollout's result, the result's final metrics, and whether there is a scripted
demonstration. Worlds are registered by name in `WORLDS` (module path and class, imported on
first use so that this module stays light); `register_world` adds one, and a plugin module
named in the simulator's config (`plugins`) may call it.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from collections.abc import Iterable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
from google.protobuf.message import Message

MAX_STEPS = 100_000
"""longest trajectory any world accepts, control steps"""


class PhysicsDiverged(RuntimeError):
    """The simulation blew up (NaN/inf state, a MuJoCo warning, a runaway cloth).

    `cause` names what was detected (e.g. "mjWARN_BADQACC", "non-finite qvel"); the world
    that raised it can be reset and used again.
    """

    def __init__(self, cause: str, *, step: int, sim_time_ns: int, detail: str = "") -> None:
        self.cause = cause
        self.step = step
        self.sim_time_ns = sim_time_ns
        self.detail = detail
        msg = f"physics diverged at step {step} (t = {sim_time_ns / 1e9:.3f} s): {cause}"
        super().__init__(f"{msg}; {detail}" if detail else msg)


@dataclasses.dataclass(frozen=True)
class State:
    """One instant of a world. Treat every field as read-only.

    `data` is the world's physics snapshot (for MuJoCo worlds an `mujoco.MjData` owned by
    this State alone); only the world that made the State interprets it.
    """

    data: Any
    """physics snapshot handle (world-specific; never shared between States)"""
    sim_time_ns: int
    """simulation time, nanoseconds since reset"""
    step: int
    """control steps since reset"""
    obs: Mapping[str, np.ndarray]
    """observations, by name (the world's spec lists them)"""
    reward: float
    """weighted sum of `rewards` for the step that led here (0 after reset)"""
    rewards: Mapping[str, float]
    """unweighted reward terms, keyed like the world's reward weights"""
    done: bool
    """the episode is over (a terminal state or the time limit): a rollout stops here"""
    info: Mapping[str, Any]
    """everything else; every world sets "seed", "params" and "task_success" (bool)"""


# ------------------------------------------------------------------ spec
@dataclasses.dataclass(frozen=True)
class ActionSpec:
    """A world's action space: ``size`` continuous values (optionally bounded), or one of ``discrete`` indices."""

    size: int
    names: tuple[str, ...] = ()
    low: tuple[float, ...] = ()
    """per value; empty: unbounded (values outside are clipped by the world's actuators, not refused)"""
    high: tuple[float, ...] = ()
    discrete: int = 0
    """number of discrete actions (0: continuous); a discrete action is one value, the index"""
    labels: tuple[str, ...] = ()
    """names of the discrete actions"""

    def __post_init__(self) -> None:
        if self.size < 1:
            raise ValueError(f"an action has at least one value, got size {self.size}")
        if self.discrete and self.size != 1:
            raise ValueError("a discrete action is one value (size 1)")
        for name in ("names", "low", "high"):
            got = getattr(self, name)
            if got and len(got) != self.size:
                raise ValueError(f"ActionSpec.{name} has {len(got)} entries for {self.size} values")
        if self.labels and len(self.labels) != self.discrete:
            raise ValueError(f"ActionSpec.labels has {len(self.labels)} entries for {self.discrete} actions")

    def check(self, action: Any) -> np.ndarray:
        """One action as a (size,) float64 array, or ValueError naming the problem."""
        try:
            act = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"action is not numeric: {exc}") from None
        if act.ndim == 0:  # a discrete index given as a number
            act = act.reshape(1)
        if act.shape != (self.size,):
            raise ValueError(f"action must have shape ({self.size},), got {act.shape}")
        self._check_values(act[None, :])
        return act

    def check_trajectory(self, trajectory: Any) -> np.ndarray:
        """A trajectory as a read-only float64 (T, size) array, or ValueError naming the problem."""
        try:
            traj = np.array(trajectory, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"trajectory is not a numeric array: {exc}") from None
        if traj.ndim != 2 or traj.shape[1] != self.size:
            raise ValueError(f"trajectory must have shape (T, {self.size}), got {traj.shape}")
        if not 1 <= traj.shape[0] <= MAX_STEPS:
            raise ValueError(f"trajectory must have 1 to {MAX_STEPS} rows, got {traj.shape[0]}")
        self._check_values(traj)
        traj.setflags(write=False)
        return traj

    def _check_values(self, rows: np.ndarray) -> None:
        bad = np.argwhere(~np.isfinite(rows))
        if bad.size:
            row, col = bad[0]
            raise ValueError(f"holds {len(bad)} non-finite value(s), first at row {row}, column {col}")
        if self.discrete:
            v = rows[:, 0]
            wrong = np.flatnonzero((v != np.round(v)) | (v < 0) | (v >= self.discrete))
            if wrong.size:
                raise ValueError(f"a discrete action is an index in [0, {self.discrete}); row {wrong[0]} holds {v[wrong[0]]}")


@dataclasses.dataclass(frozen=True)
class ObservationSpec:
    """One observation of every state: its name, shape, and RawImage encoding when it is an image."""

    name: str
    shape: tuple[int, ...]
    image: str = ""
    """"rgb8", "32FC1", "16UC1", ... for image observations (sent as foxglove.RawImage), else "" """
    names: tuple[str, ...] = ()
    """names of the last axis' entries (e.g. the topology coordinates), when they have names"""


@dataclasses.dataclass(frozen=True)
class StreamSpec:
    """A stream a rendered rollout publishes: its topic (a ``common.keys.Topic``) and message class."""

    topic: str
    schema: type[Message]


@dataclasses.dataclass(frozen=True)
class WorldSpec:
    """What a world is, as data (the simulator service and `run_rollout` read nothing else)."""

    name: str
    control_dt_ns: int
    """control period, nanoseconds (one action per period)"""
    actions: ActionSpec
    observations: tuple[ObservationSpec, ...]
    streams: tuple[StreamSpec, ...] = ()
    """published while a rendered rollout runs (``World.stream_messages`` makes them)"""
    series: tuple[str, ...] = ()
    """observations recorded at every step into a rollout's result"""
    metrics: tuple[str, ...] = ()
    """final metrics of a rollout's result (``World.metrics``)"""
    demonstration: bool = False
    """``World.demonstration(params)`` gives a scripted trajectory"""
    render_param: str = ""
    """the params field that switches sensor rendering on ("" : the world never renders)"""

    def __post_init__(self) -> None:
        if self.control_dt_ns <= 0:
            raise ValueError(f"control_dt_ns must be > 0, got {self.control_dt_ns}")
        names = [o.name for o in self.observations]
        if len(set(names)) != len(names):
            raise ValueError(f"observation names repeat: {names}")
        missing = [s for s in self.series if s not in names]
        if missing:
            raise ValueError(f"series {missing} are not observations ({names})")

    def observation(self, name: str) -> ObservationSpec:
        for o in self.observations:
            if o.name == name:
                return o
        raise KeyError(name)

    @property
    def images(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.observations if o.image)


@runtime_checkable
class World(Protocol):
    """What the rollout function and the simulator service need from a world."""

    name: str
    params: Any
    """the world's current parameters (a frozen dataclass of the world's params class)"""

    @classmethod
    def spec(cls, params: Any = None) -> WorldSpec:
        """The spec under `params` (None: the params class's defaults); the control period may depend
        on them. A classmethod, so that a service can declare a world's streams before building it."""
        ...

    def reset(self, seed: int, params: Any = None) -> State:
        """Start an episode; `params` (same class as `self.params`) replaces the current ones."""
        ...

    def step(self, state: State, action: np.ndarray) -> State:
        """Advance one control step from `state` (not modified) with `action`.

        A world may also take ``donate=True``: the caller gives `state` up and the world may
        advance its data in place (``run_rollout`` uses it when the signature has it).
        """
        ...

    def metrics(self, state: State) -> Mapping[str, float]:
        """The final metrics of an episode ending in `state` (the spec's ``metrics`` names)."""
        ...


class RendersSensors(Protocol):
    """A world whose spec has streams: sensor frames, and the messages they become."""

    def sensor_frame(self, state: State) -> Any:
        """The world's sensor readings at `state` (images only when its params ask for them)."""
        ...

    def stream_messages(self, frame: Any) -> Iterable[tuple[str, Message]]:
        """(topic, message) pairs of one sensor frame, topics among the spec's streams."""
        ...


def control_dt_ns(seconds: float) -> int:
    """A control period in seconds as integer nanoseconds (exact for the usual millisecond periods)."""
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"control period must be > 0 seconds, got {seconds}")
    return int(round(seconds * 1e9))


# -------------------------------------------------------------- registry
@dataclasses.dataclass(frozen=True)
class WorldEntry:
    """Where a world's class and its params class live (imported lazily)."""

    module: str
    world_class: str
    params_class: str
    env: str = ""
    """"module:Class" of the world's Gymnasium environment, ``Class(params=, obs_mode=)`` (a discrete world with
    subgoals: ``env.subgoals`` names them, ``info["subgoals"]`` says which are done), for policy rollouts; "": none"""

    def load(self) -> tuple[type, type]:
        mod = importlib.import_module(self.module)
        return getattr(mod, self.world_class), getattr(mod, self.params_class)

    def load_env(self) -> type | None:
        if not self.env:
            return None
        module, _, name = self.env.partition(":")
        return getattr(importlib.import_module(module), name)


WORLDS: dict[str, WorldEntry] = {
    "dressing": WorldEntry("services.simulator.dressing.env", "DressingWorld", "DressingParams"),
    "walking": WorldEntry("services.simulator.walking.env", "WalkingWorld", "WalkingParams"),
    "rooms": WorldEntry("services.simulator.rooms.env", "RoomsWorld", "RoomsParams",
                        env="services.simulator.rooms.gym_env:RoomsEnv"),
}
"""every world, by name"""


def register_world(name: str, entry: WorldEntry) -> None:
    """Add a world to the registry (refuses to replace an existing name)."""
    if name in WORLDS:
        raise ValueError(f"world {name!r} is already registered ({WORLDS[name]})")
    WORLDS[name] = entry


def load_plugins(modules: Iterable[str]) -> None:
    """Import modules that register worlds (``register_world``); ValueError naming one that fails."""
    for name in modules:
        try:
            importlib.import_module(name)
        except Exception as exc:
            raise ValueError(f"cannot import world plugin {name!r}: {type(exc).__name__}: {exc}") from None


def _entry(name: str) -> WorldEntry:
    try:
        return WORLDS[name]
    except KeyError:
        raise ValueError(f"unknown world {name!r}; known worlds: {', '.join(sorted(WORLDS))}") from None


def make_params(name: str, **params: Any) -> Any:
    """The params dataclass of world `name`, built (and validated) from keyword fields."""
    _, params_cls = _entry(name).load()
    fields = {f.name for f in dataclasses.fields(params_cls)}
    unknown = sorted(set(params) - fields)
    if unknown:
        raise ValueError(f"unknown parameter(s) for world {name!r}: {', '.join(unknown)}")
    return params_cls(**params)


def world_spec(name: str, params: Any = None) -> WorldSpec:
    """The spec of world `name` (under `params`, default its defaults) without building the world."""
    world_cls, _ = _entry(name).load()
    return world_cls.spec(params)


def env_class(name: str) -> type | None:
    """The Gymnasium environment class of world `name` (None: it has none)."""
    return _entry(name).load_env()


def make_world(name: str, **params: Any) -> World:
    """Build world `name` with params given as keyword fields of its params class."""
    world_cls, _ = _entry(name).load()
    return world_cls(make_params(name, **params))
