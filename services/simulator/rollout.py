"""Rollout: (world, params, seed, trajectory (T, A)) in -> RolloutOutcome out; sensor frames to a callback.

World-agnostic: it reads the world's spec (action space, the observations recorded every step,
whether and how it renders). A pure function of its inputs apart from `wall_time_s`: the same
world name, params, seed and trajectory give bit-identical outcome arrays (MuJoCo is
deterministic single-threaded, and the seed only drives the sensor-noise generator). The
trajectory's row t is the action of control step t + 1 (row 0 is applied first; a
demonstration's row 0 is the start pose). The rollout ends after the last row, or earlier when
the episode does (State.done: a terminal state or the world's time limit).

A trajectory that makes the physics diverge raises `PhysicsDiverged` (from the world's step,
naming the cause); nothing is left behind, so the same world can be reset and used for the next
request. A malformed trajectory raises `ValueError` before anything runs. `on_step` sees every
state and may raise to stop the rollout at once (the simulator service checks its query's
deadline and shutdown there, once a control step).
"""

from __future__ import annotations

import dataclasses
import inspect
import time
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from services.simulator.world import MAX_STEPS, State, World  # noqa: F401  (MAX_STEPS: re-exported)

DEFAULT_FRAME_EVERY_NS = 33_333_333
"""camera period, nanoseconds (30 Hz, the Kinect v2 frame rate)"""


@dataclasses.dataclass(frozen=True)
class RolloutOutcome:
    """What a rollout produced; arrays are read-only."""

    rewards: np.ndarray
    """(T,) weighted reward of each control step"""
    reward_terms: Mapping[str, np.ndarray]
    """term name -> (T,) unweighted values (the world's reward-weight names)"""
    total_reward: float
    """sum of `rewards`"""
    series: Mapping[str, np.ndarray]
    """observation name -> (T, *shape) its value after each step (the spec's `series`)"""
    success: bool
    """the task was achieved at the end of the rollout"""
    metrics: Mapping[str, float]
    """the world's final metrics (the spec's `metrics`; dressing: success/<part>, cloth_stretch)"""
    steps: int
    """control steps run (= T; fewer than the trajectory's rows when the episode ended first)"""
    sim_time_ns: int
    """simulated time at the end, nanoseconds"""
    wall_time_s: float
    """wall-clock duration of the rollout, seconds (the only non-deterministic field)"""
    frames: int
    """sensor frames handed to on_frame"""


def validate_trajectory(trajectory: Any, world: World, params: Any = None) -> np.ndarray:
    """The trajectory as a read-only float64 (T, A) array for `world`'s action space, or ValueError naming the problem."""
    return world.spec(world.params if params is None else params).actions.check_trajectory(trajectory)


def _accepts_donate(world: World) -> bool:
    try:
        return "donate" in inspect.signature(world.step).parameters
    except (TypeError, ValueError):
        return False


def run_rollout(
    world: World,
    params: Any,
    seed: int,
    trajectory: np.ndarray,
    *,
    on_frame: Callable[[Any], None] | None = None,
    frame_every_ns: int = DEFAULT_FRAME_EVERY_NS,
    on_step: Callable[[State], None] | None = None,
) -> RolloutOutcome:
    """Reset `world` with (seed, params) and apply each trajectory row for one control period.

    on_frame(frame) receives the world's sensor frame at t = 0 and then every `frame_every_ns`
    of simulated time, only when the spec's `render_param` is on in the params. on_step(state)
    sees every state after reset; a state is valid only during that call (the next step
    advances its physics data in place), and an exception it raises ends the rollout.
    """
    if int(frame_every_ns) <= 0:
        raise ValueError(f"frame_every_ns must be > 0 nanoseconds, got {frame_every_ns}")
    spec = world.spec(world.params if params is None else params)
    traj = spec.actions.check_trajectory(trajectory)
    t0 = time.perf_counter()
    state = world.reset(int(seed), params)
    render = bool(spec.render_param and getattr(world.params, spec.render_param, False)) and on_frame is not None
    frames = 0
    next_frame_ns = 0
    if render:
        on_frame(world.sensor_frame(state))  # type: ignore[attr-defined]
        frames += 1
        next_frame_ns = int(frame_every_ns)
    n = traj.shape[0]
    rewards = np.zeros(n)
    terms: dict[str, np.ndarray] = {}
    series = {name: np.full((n, *spec.observation(name).shape), np.nan) for name in spec.series}
    donate = _accepts_donate(world)
    steps = 0
    for t in range(n):
        # The rollout keeps no intermediate state, so it donates each one to the next step.
        state = world.step(state, traj[t], donate=True) if donate else world.step(state, traj[t])
        steps = t + 1
        rewards[t] = state.reward
        for name, value in state.rewards.items():
            terms.setdefault(name, np.zeros(n))[t] = value
        obs = state.obs
        for name, arr in series.items():
            arr[t] = obs[name]
        if on_step is not None:
            on_step(state)
        if render and state.sim_time_ns >= next_frame_ns:
            on_frame(world.sensor_frame(state))  # type: ignore[attr-defined]
            frames += 1
            while next_frame_ns <= state.sim_time_ns:
                next_frame_ns += int(frame_every_ns)
        if state.done:
            break
    rewards = rewards[:steps]
    terms = {k: v[:steps] for k, v in terms.items()}
    series = {k: v[:steps] for k, v in series.items()}
    for arr in (rewards, *terms.values(), *series.values()):
        arr.setflags(write=False)
    return RolloutOutcome(
        rewards=rewards,
        reward_terms=MappingProxyType(terms),
        total_reward=float(rewards.sum()),
        series=MappingProxyType(series),
        success=bool(state.info.get("task_success", False)),
        metrics=MappingProxyType({k: float(v) for k, v in world.metrics(state).items()}),
        steps=steps,
        sim_time_ns=int(state.sim_time_ns),
        wall_time_s=time.perf_counter() - t0,
        frames=frames,
    )
