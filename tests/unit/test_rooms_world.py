"""Rooms world: determinism, the State API's immutability, walls, turning, breaking times, the door mechanism,
rewards, the egocentric view, the image, params and action validation, the expert, the gym env (real MuJoCo for
the image)."""

from __future__ import annotations

import dataclasses
import math
import pickle

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from services.simulator import world as world_mod
from services.simulator.rollout import run_rollout
from services.simulator.rooms import constants as c
from services.simulator.rooms import gym_env
from services.simulator.rooms.core import CoreState, RoomsCore
from services.simulator.rooms.env import METRICS, RoomsWorld
from services.simulator.rooms.params import RewardWeights, RoomsParams
from services.simulator.rooms.tasks import SUBGOALS, Expert, flags_of, label_hi, run_expert, subgoal_done

FIXED = RoomsParams(randomize_layout=False)
"""plate (4, 2), log (5, 7), gold (13, 4)"""


def _at(core: RoomsCore, x: float, y: float, heading: float, **flags) -> None:
    """Put the core's agent at (x, y, heading) with the given flags (a fresh episode otherwise)."""
    core.reset(0)
    core.restore(core.snapshot()._replace(x=x, y=y, heading_deg=heading, **flags))


def _random_actions(n: int, seed: int) -> list[int]:
    return np.random.default_rng(seed).integers(0, c.N_ACTIONS, n).tolist()


# ----------------------------------------------------------------------------- determinism and the State API


def test_same_seed_same_trajectory_different_seeds_differ() -> None:
    def run(seed: int) -> list:
        core = RoomsCore()
        core.reset(seed)
        out = []
        for a in _random_actions(300, 5):
            obs, r, term, trunc, info = core.step(a)
            out.append((core.snapshot(), r, obs["symbolic"].tobytes(), obs["vector"].tobytes(), info["events"]))
        return out

    assert run(3) == run(3)
    starts = {RoomsCore().reset(s)["vector"].tobytes() for s in range(20)}
    poses = set()
    for s in range(20):
        core = RoomsCore()
        core.reset(s)
        poses.add((core.x, core.y, core.heading, core.layout))
    assert len(poses) == 20 and len(starts) > 1
    assert run(3) != run(4)


def test_step_does_not_modify_the_given_state() -> None:
    world = RoomsWorld()
    s0 = world.reset(7)
    before = (s0.data, {k: v.copy() for k, v in s0.obs.items()}, dict(s0.info), s0.step)
    a = world.step(s0, c.FORWARD)
    b = world.step(s0, c.FORWARD, donate=True)  # donating changes nothing either: the data is immutable
    assert (s0.data, s0.step, dict(s0.info)) == (before[0], before[3], before[2])
    for k, v in before[1].items():
        np.testing.assert_array_equal(s0.obs[k], v)
        assert not s0.obs[k].flags.writeable
    assert a.data == b.data and a.step == 1 and a.data != s0.data
    # interleaving states from two branches gives the same as stepping each branch alone
    t = world.step(world.step(s0, c.TURN_LEFT), c.FORWARD)
    u = world.step(a, c.FORWARD)
    assert t.data == world.step(world.step(s0, c.TURN_LEFT), c.FORWARD).data
    assert u.data == world.step(world.step(s0, c.FORWARD), c.FORWARD).data


def test_snapshot_restore_and_pickle() -> None:
    core = RoomsCore()
    core.reset(11)
    for a in _random_actions(50, 1):
        core.step(a)
    snap = pickle.loads(pickle.dumps(core.snapshot()))
    assert isinstance(snap, CoreState)
    acts = _random_actions(100, 2)
    first = [core.step(a)[0]["symbolic"].tobytes() for a in acts]
    core.restore(snap)
    assert [core.step(a)[0]["symbolic"].tobytes() for a in acts] == first


# ----------------------------------------------------------------------------- mechanics


def test_walls_block_movement_and_walking_speed() -> None:
    core = RoomsCore(FIXED)
    p = core.params
    _at(core, 3.5, 4.5, 180.0)  # facing the west outer wall (x < 1)
    core.step(c.FORWARD)
    assert math.isclose(core.x, 3.5 - p.walk_speed_mps * p.control_dt_s, abs_tol=1e-12)
    for _ in range(30):
        core.step(c.FORWARD)
    assert math.isclose(core.x, 1.0 + p.agent_radius_m, abs_tol=p.walk_speed_mps * p.control_dt_s)
    assert core.x >= 1.0 + p.agent_radius_m
    # the divider (the door shut) blocks from both sides, diagonal moves slide along walls
    _at(core, 6.5, 4.5, 0.0)
    for _ in range(10):
        core.step(c.FORWARD)
    assert core.x <= 7.0 - p.agent_radius_m and not core.passed
    _at(core, 2.5, 2.5, 225.0)
    for _ in range(20):
        core.step(c.FORWARD)
    assert math.isclose(core.x, 1.0 + p.agent_radius_m, abs_tol=0.25) and math.isclose(core.y, 1.0 + p.agent_radius_m, abs_tol=0.25)
    assert core.x >= 1.0 + p.agent_radius_m and core.y >= 1.0 + p.agent_radius_m


def test_turning_20_steps_is_180_degrees() -> None:
    core = RoomsCore()
    core.reset(2)
    h0 = core.heading
    for _ in range(20):
        core.step(c.TURN_LEFT)
    assert math.isclose((core.heading - h0) % 360.0, 180.0, abs_tol=1e-9)
    for _ in range(40):
        core.step(c.TURN_RIGHT)
    assert math.isclose((core.heading - h0) % 360.0, 180.0, abs_tol=1e-9)
    assert RoomsParams().turn_step_deg == 9.0


def _steps_to_break_log(params: RoomsParams, axe: bool) -> int:
    core = RoomsCore(dataclasses.replace(params, randomize_layout=False))
    _at(core, 5.5, 6.5, 90.0, axe=axe)  # below the log (5, 7), facing it
    assert core.facing() == ((5, 7), c.LOG_CELL)
    _, _, _, _, info = core.step(c.ATTACK_START)
    n = 1
    while "log" not in info["events"]:
        assert not core.log and core.grid[c.DOOR_CELL] == c.DOOR_CLOSED
        _, _, _, _, info = core.step(c.NOOP)
        n += 1
        assert n < 10_000
    return n


def test_breaking_the_log_takes_the_configured_time_with_and_without_axe() -> None:
    p = RoomsParams()
    assert _steps_to_break_log(p, axe=False) == round(3.0 / 0.05) == 60
    assert _steps_to_break_log(p, axe=True) == 8
    fast = RoomsParams(log_hand_s=1.0, log_axe_s=0.2)
    assert _steps_to_break_log(fast, axe=False) == 20
    assert _steps_to_break_log(fast, axe=True) == 4


def test_stopping_or_looking_away_resets_progress() -> None:
    core = RoomsCore(FIXED)
    _at(core, 5.5, 6.5, 90.0)
    core.step(c.ATTACK_START)
    for _ in range(29):
        core.step(c.NOOP)
    assert math.isclose(core.vector()[4], 0.5)
    core.step(c.ATTACK_STOP)
    assert core.progress == 0 and core.vector()[3] == 0.0
    core.step(c.ATTACK_START)
    core.step(c.TURN_LEFT)  # 99 degrees: the ray still meets the log
    assert core.progress == 2
    for _ in range(8):  # 171 degrees: nothing within reach
        core.step(c.TURN_LEFT)
    assert core.progress == 0 and core.target == (-1, -1) and not core.log


def test_log_opens_the_door_and_the_agent_walks_through() -> None:
    core = RoomsCore(FIXED)
    _at(core, 5.5, 6.5, 90.0, axe=True)
    assert core.overlap(7.5, 4.5) == c.DOOR_CLOSED
    core.step(c.ATTACK_START)
    for _ in range(7):
        core.step(c.NOOP)
    assert core.log and core.door_open and core.grid[c.DOOR_CELL] == c.DOOR_OPEN and core.grid[5, 7] == c.EMPTY
    assert core.vector()[1] == 1.0 and core.vector()[2] == 1.0
    _at(core, 6.5, 4.5, 0.0, log=True, door_open=True)
    events = []
    for _ in range(10):
        events += core.step(c.FORWARD)[4]["events"]
    assert events == ["door"] and core.passed and core.x > c.ROOM2_X_M


def test_iron_door_breaks_after_door_break_s() -> None:
    for seconds, steps in ((1.0, 20), (25.0, 500)):
        core = RoomsCore(RoomsParams(door_break_s=seconds, randomize_layout=False))
        _at(core, 6.5, 4.5, 0.0)
        assert core.facing() == (c.DOOR_CELL, c.DOOR_CLOSED)
        core.step(c.ATTACK_START)
        n = 1
        while not core.door_open:
            core.step(c.NOOP)
            n += 1
        assert n == steps and not core.log


def test_plate_dispenses_the_axe_and_gold_ends_the_episode() -> None:
    core = RoomsCore(FIXED)
    _at(core, 3.5, 2.5, 0.0)
    events = []
    for _ in range(5):
        events += core.step(c.FORWARD)[4]["events"]
    assert events == ["axe"] and core.axe
    _at(core, 12.5, 4.5, 0.0, log=True, door_open=True, passed=True)
    out = core.step(c.FORWARD)  # 12.715 + radius 0.3 reaches the gold block's face at x = 13
    assert out[2] and not out[3] and out[4]["task_success"] and out[4]["events"] == ("gold",) and core.gold
    assert math.isclose(core.x, 12.5) and math.isclose(out[1], 0.99)


# ----------------------------------------------------------------------------- rewards


def test_rewards_per_event_per_step_and_timeout() -> None:
    world = RoomsWorld(FIXED)
    expert = Expert(FIXED)
    s = world.reset(0)
    assert s.reward == 0.0 and set(s.rewards) == {f.name for f in dataclasses.fields(RewardWeights)}
    seen = {}
    while not s.done:
        g = label_hi(s.info["flags"])
        s = world.step(s, expert.action(s.data, SUBGOALS[g]))
        assert s.rewards["action"] == 1.0 and s.rewards["timeout"] == 0.0
        for e in s.info["events"]:
            seen[e] = s
        expected = -0.01 + sum(1.0 for e in s.info["events"] if e in ("axe", "log", "gold"))
        assert math.isclose(s.reward, expected, abs_tol=1e-12)
    assert list(seen) == list(SUBGOALS)
    for name in ("axe", "log", "gold"):
        assert seen[name].rewards[name] == 1.0 and math.isclose(seen[name].reward, 0.99)
    assert s.info["task_success"] and math.isclose(s.info["return"], 3.0 - 0.01 * s.step)
    m = world.metrics(s)
    assert set(m) == set(METRICS) and m["success"] == 1.0 and m["subgoals"] == 4.0
    # the time limit: -1 on the last step, then done (truncated)
    short = RoomsWorld(RoomsParams(episode_s=1.0))
    s = short.reset(0)
    for t in range(20):
        assert not s.done
        s = short.step(s, c.NOOP)
    assert s.done and s.step == 20 and s.rewards["timeout"] == 1.0 and math.isclose(s.reward, -1.01)
    assert not s.info["task_success"]
    core = RoomsCore(RoomsParams(episode_s=1.0, reward_timeout=-2.0))
    core.reset(0)
    out = [core.step(c.NOOP) for _ in range(20)]
    assert out[-1][3] and not out[-1][2] and math.isclose(out[-1][1], -2.01)
    assert not any(o[3] for o in out[:-1])


# ----------------------------------------------------------------------------- observations


def test_symbolic_view_is_egocentric() -> None:
    core = RoomsCore(FIXED)
    _at(core, 2.5, 4.5, 0.0)
    v0 = core.symbolic()
    assert v0.shape == (len(c.CHANNELS), 7, 7) and v0.dtype == np.uint8
    assert (v0.sum(axis=0) <= 1).all()
    wall = c.CHANNELS.index("wall")
    # facing +x at (2.5, 4.5): the west wall (x = 0) is 2 cells behind, the divider's door 5 ahead (outside)
    assert v0[wall, 6, :].all() and not v0[wall, 3, :].any()
    _at(core, 2.5, 4.5, 90.0)
    v90 = core.symbolic()
    np.testing.assert_array_equal(v90, np.rot90(v0, k=-1, axes=(1, 2)))
    _at(core, 2.5, 4.5, 180.0)
    np.testing.assert_array_equal(core.symbolic(), np.rot90(v0, k=2, axes=(1, 2)))
    # the log ahead at distance 2 when facing it from (5.5, 5.5)
    _at(core, 5.5, 5.5, 90.0)
    assert core.symbolic()[c.CHANNELS.index("log"), 1, 3] == 1


def test_image_observation_shape_and_it_changes_when_turning() -> None:
    p = RoomsParams(render=True, image_px=32)
    world = RoomsWorld(p)
    assert world.spec(p).observation("image").shape == (32, 32, 3) and world.spec(p).images == ("image",)
    assert "image" not in {o.name for o in RoomsWorld.spec().observations}
    s = world.reset(0)
    img = s.obs["image"]
    assert img.shape == (32, 32, 3) and img.dtype == np.uint8 and img.std() > 0
    s2 = world.step(s, c.TURN_LEFT)
    assert not np.array_equal(s2.obs["image"], img)
    np.testing.assert_array_equal(world.step(s, c.NOOP).obs["image"], img)
    core = RoomsCore(dataclasses.replace(p, image_px=84))
    assert core.reset(0)["image"].shape == (84, 84, 3)


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize("field,value", [
    ("control_dt_s", 0.0), ("episode_s", -1.0), ("walk_speed_mps", 0.0), ("walk_speed_mps", 100.0),
    ("turn_speed_dps", 0.0), ("agent_radius_m", 0.6), ("reach_m", 0.1), ("log_hand_s", 0.0), ("log_axe_s", -1.0),
    ("door_break_s", 0.0), ("view_size", 6), ("view_size", 7.5), ("image_px", 2), ("fov_deg", 0.0),
    ("render", 2), ("randomize_layout", "yes"), ("reward_axe", float("nan")), ("reward_action", float("inf")),
])
def test_bad_params_raise_naming_the_field(field: str, value) -> None:
    with pytest.raises(ValueError, match=rf"RoomsParams\.{field}"):
        RoomsParams(**{field: value})


def test_params_from_doubles() -> None:
    p = RoomsParams(view_size=9.0, image_px=32.0, render=1.0, randomize_layout=0.0)
    assert (p.view_size, p.image_px, p.render, p.randomize_layout) == (9, 32, True, False)
    assert RoomsCore(p).reset(0)["symbolic"].shape == (len(c.CHANNELS), 9, 9)


@pytest.mark.parametrize("action", [7, -1, float("nan"), 1.5, [1, 2], "x"])
def test_bad_actions_raise(action) -> None:
    world = RoomsWorld()
    s = world.reset(0)
    with pytest.raises(ValueError):
        world.step(s, action)
    core = RoomsCore()
    core.reset(0)
    with pytest.raises(ValueError):
        core.step(action)


# ----------------------------------------------------------------------------- registry, rollout, expert


def test_registry_and_rollout() -> None:
    spec = world_mod.world_spec("rooms")
    assert spec.name == "rooms" and spec.control_dt_ns == 50_000_000 and spec.actions.discrete == 7
    assert spec.actions.labels == c.ACTION_LABELS and spec.render_param == "render"
    world = world_mod.make_world("rooms", randomize_layout=False)
    core = RoomsCore(world.params)
    ok, steps, _ = run_expert(core, 5)
    core.reset(5)
    expert = Expert(world.params)
    traj = []
    while True:
        s = core.snapshot()
        g = label_hi(flags_of(s))
        if g == len(SUBGOALS):
            break
        traj.append([expert.action(s, SUBGOALS[g])])
        core.step(traj[-1][0])
    out = run_rollout(world, world.params, 5, np.array(traj + [[0]] * 10, dtype=float))
    assert ok and out.success and out.steps == steps == len(traj)
    assert out.metrics["success"] == 1.0 and out.series["pose"].shape == (steps, 3)


def test_hierarchy_labels() -> None:
    f = {"axe": False, "log": False, "door": False, "gold": False}
    assert label_hi(f) == 0 and not subgoal_done(f, "axe")
    assert label_hi({**f, "axe": True}) == 1
    assert label_hi({**f, "axe": True, "log": True}) == 2
    assert label_hi({"axe": True, "log": True, "door": True, "gold": True}) == 4
    with pytest.raises(ValueError):
        subgoal_done(f, "key")


def test_expert_reaches_every_subgoal_and_the_goal_on_many_seeds() -> None:
    core = RoomsCore()
    lengths = []
    for seed in range(80):
        ok, steps, events = run_expert(core, seed)
        assert ok, seed
        assert [e for _, e in events] == list(SUBGOALS), (seed, events)
        lengths.append(steps)
    assert 80 <= np.mean(lengths) <= 300 and max(lengths) < core.params.max_steps // 4


def test_expert_recovers_from_reachable_states() -> None:
    """From states a random policy reaches (attacking, turned, anywhere in room 1), each subgoal's expert
    achieves it."""
    core = RoomsCore()
    expert = Expert()
    for seed in range(12):
        core.reset(seed)
        for a in _random_actions(40 + 10 * seed, seed):
            core.step(a)
        for g in SUBGOALS:
            for _ in range(core.params.max_steps):
                if subgoal_done(core.flags, g):
                    break
                core.step(expert.action(core, g))
            assert subgoal_done(core.flags, g), (seed, g)
    # the door still shut: "door" breaks the iron door (slow) rather than giving up
    core = RoomsCore(FIXED)
    core.reset(0)
    for _ in range(core.params.max_steps):
        if core.passed:
            break
        core.step(expert.action(core, "door"))
    assert core.passed and not core.log and core.step_count > 500


# ----------------------------------------------------------------------------- gym


def test_gym_env_passes_the_checker_and_reports_subgoals() -> None:
    env = gymnasium.make(gym_env.ENV_ID)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    n = len(c.CHANNELS) * 49 + len(c.VECTOR_NAMES)
    assert obs.shape == (n,) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert env.action_space == gymnasium.spaces.Discrete(7)
    core = env.unwrapped.core
    assert isinstance(core, RoomsCore) and info["flags"] == {"axe": False, "log": False, "door": False, "gold": False}
    assert env.unwrapped.subgoals == SUBGOALS and info["subgoals"] == (False,) * 4
    expert = Expert(core.params)
    events, term = [], False
    while not term:
        obs, r, term, trunc, info = env.step(expert.action(core, label_hi(info["flags"])))  # an index works too
        events += info["events"]
        assert not trunc
        assert info["subgoals"] == tuple(info["flags"][g] for g in SUBGOALS)
    assert events == list(SUBGOALS) and info["task_success"]
    img_env = gymnasium.make(gym_env.ENV_ID, obs_mode="image", params=RoomsParams(image_px=32))
    check_env(img_env.unwrapped, skip_render_check=True)
    obs, _ = img_env.reset(seed=1)
    assert obs.shape == (32, 32, 3) and obs.dtype == np.uint8
    with pytest.raises(ValueError):
        gym_env.RoomsEnv(obs_mode="pixels")
    img_env.close()


def test_the_seeds_map_has_one_layout_and_one_start_and_the_default_draws_both():
    fixed = RoomsCore(RoomsParams(randomize_layout=False, randomize_start=False))
    poses = set()
    for seed in range(5):
        fixed.reset(seed)
        s = fixed.snapshot()
        poses.add((s.layout, s.x, s.y, s.heading_deg))
    assert poses == {(c.DEFAULT_LAYOUT, *c.FIXED_START)}
    drawn = RoomsCore(RoomsParams())
    starts = set()
    for seed in range(5):
        drawn.reset(seed)
        s = drawn.snapshot()
        starts.add((s.layout, s.x, s.y, s.heading_deg))
    assert len(starts) == 5
