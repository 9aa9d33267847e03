"""run_rollout: trajectory validation, outcome contents, sensor-frame schedule, determinism, divergence handling."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from services.simulator.dressing import constants as c
from services.simulator.dressing import demonstrator, sensors
from services.simulator.dressing.env import DressingWorld
from services.simulator.dressing.params import DressingParams
from services.simulator.rollout import RolloutOutcome, run_rollout, validate_trajectory
from services.simulator.world import PhysicsDiverged, State, make_world

COARSE = DressingParams(cloth_spacing_m=0.04)


def _short_demo(p: DressingParams, steps: int) -> np.ndarray:
    return np.asarray(demonstrator.demo_trajectory(p)[1 : steps + 1])


@pytest.mark.parametrize(
    "traj,match",
    [
        (np.zeros((5, 13)), "shape"),
        (np.zeros(14), "shape"),
        (np.zeros((0, 14)), "rows"),
        (np.full((3, 14), np.nan), "non-finite"),
        ([["a"] * 14], "numeric"),
    ],
)
def test_bad_trajectories_are_refused_before_running(traj, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        validate_trajectory(traj, DressingWorld(DressingParams(cloth=False)))


def test_outcome_shapes_without_cloth_and_no_frames_when_not_rendering() -> None:
    p = DressingParams(cloth=False)
    w = DressingWorld(p)
    frames: list = []
    traj = np.tile(w.start_pose, (10, 1))
    out = run_rollout(w, p, 0, traj, on_frame=frames.append)
    assert isinstance(out, RolloutOutcome)
    assert frames == [] and out.frames == 0
    assert out.steps == 10 and out.sim_time_ns == 200_000_000
    assert out.rewards.shape == (10,) and out.series["topology"].shape == (10, 12)
    assert out.series["joint_pos"].shape == (10, 14) and set(out.series) == {"topology", "joint_pos"}
    assert np.isnan(out.series["topology"]).all()  # no cloth, no topology
    assert set(out.reward_terms) == {"via_points", "topology", "success", "action_rate"}
    assert out.total_reward == pytest.approx(float(out.rewards.sum()))
    assert not out.success and out.wall_time_s > 0
    with pytest.raises(ValueError):
        out.rewards[0] = 1.0


def test_frames_at_the_camera_rate() -> None:
    p = dataclasses.replace(COARSE, render=True)
    w = DressingWorld(p)
    frames: list[sensors.SensorFrame] = []
    out = run_rollout(w, p, 0, _short_demo(p, 20), on_frame=frames.append, frame_every_ns=100_000_000)
    assert [f.stamp_ns for f in frames] == [0, 100_000_000, 200_000_000, 300_000_000, 400_000_000]
    assert out.frames == 5
    f = frames[-1]
    assert f.rgb.shape == (424, 512, 3) and f.depth.dtype == np.float32 and f.segmentation is None
    assert f.markers.shape == (17, 3) and f.joint_positions.shape == (14,)
    np.testing.assert_array_equal(f.joint_positions, out.series["joint_pos"][-1])
    assert f.camera.K.shape == (3, 3) and f.camera.frame_id == sensors.FRAME_CAMERA_OPTICAL
    assert {(e.parent, e.child) for e in f.tf} >= {(sensors.FRAME_WORLD, c.CAMERA), (sensors.FRAME_WORLD, c.ROBOT)}
    # The default rate is 30 Hz: a frame at the first control step (20 ms) at or after each tick.
    frames.clear()
    run_rollout(w, p, 0, _short_demo(p, 5), on_frame=frames.append)
    assert [f.stamp_ns for f in frames] == [0, 40_000_000, 80_000_000, 100_000_000]
    with pytest.raises(ValueError, match="frame_every_ns"):
        run_rollout(w, p, 0, _short_demo(p, 5), on_frame=frames.append, frame_every_ns=0)


def _arrays(out: RolloutOutcome) -> dict[str, np.ndarray]:
    arrays = {"rewards": out.rewards, **{f"series/{k}": v for k, v in out.series.items()}}
    arrays.update({f"term/{k}": v for k, v in out.reward_terms.items()})
    return arrays


def test_same_seed_and_request_give_bit_identical_results() -> None:
    p = dataclasses.replace(COARSE, render=True, depth_noise_m=0.002, depth_dropout=0.01, marker_noise_m=0.001, marker_dropout=0.1)
    traj = _short_demo(p, 30)
    runs = []
    for world in (DressingWorld(p), make_world("dressing", shoulder_inclination_deg=65.0), DressingWorld(p)):
        if world.params != p:
            run_rollout(world, world.params, 9, np.tile(world.start_pose, (3, 1)))  # a different request first
        frames: list = []
        runs.append((run_rollout(world, p, 7, traj, on_frame=frames.append, frame_every_ns=200_000_000), frames))
    (a, fa), *others = runs
    for b, fb in others:
        for key, arr in _arrays(a).items():
            np.testing.assert_array_equal(arr, _arrays(b)[key], err_msg=key)
        assert a.success == b.success and a.sim_time_ns == b.sim_time_ns
        assert len(fa) == len(fb) == 4
        for x, y in zip(fa, fb):
            np.testing.assert_array_equal(x.depth, y.depth)
            np.testing.assert_array_equal(x.rgb, y.rgb)
            np.testing.assert_array_equal(x.markers, y.markers)
    # Another seed: the same physics, other sensor noise.
    frames: list = []
    c_out = run_rollout(DressingWorld(p), p, 8, traj, on_frame=frames.append, frame_every_ns=200_000_000)
    np.testing.assert_array_equal(c_out.series["topology"], a.series["topology"])
    assert not np.array_equal(frames[1].depth, fa[1].depth)


class _FailingWorld:
    """Wraps a world; corrupts the physics state before step `fail_at` (as a blow-up would)."""

    def __init__(self, inner: DressingWorld, fail_at: int) -> None:
        self.inner = inner
        self.fail_at = fail_at
        self.name = inner.name

    @property
    def params(self):
        return self.inner.params

    def spec(self, params=None):
        return self.inner.spec(params)

    def metrics(self, state):
        return self.inner.metrics(state)

    def reset(self, seed, params=None) -> State:
        return self.inner.reset(seed, params)

    def sensor_frame(self, state):
        return self.inner.sensor_frame(state)

    def step(self, state: State, action) -> State:
        if state.step + 1 == self.fail_at:
            bad = state.data.__copy__()
            bad.qacc_warmstart[:] = np.nan
            bad.qvel[:] = 1e12
            state = dataclasses.replace(state, data=bad)
        return self.inner.step(state, action)


def test_divergence_raises_naming_the_cause_and_the_world_stays_usable(tmp_path, monkeypatch, caplog) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo's default handler would write MUJOCO_LOG.TXT here
    caplog.set_level("INFO", logger="valet.mujoco")
    p = COARSE
    inner = DressingWorld(p)
    traj = _short_demo(p, 12)
    with pytest.raises(PhysicsDiverged) as exc:
        run_rollout(_FailingWorld(inner, fail_at=6), p, 0, traj)
    assert exc.value.step == 6
    assert exc.value.cause.startswith(("mjWARN_", "non-finite"))
    assert exc.value.cause in str(exc.value)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert any("mujoco: " in r.getMessage() for r in caplog.records)  # the warning went to logging instead
    ok = run_rollout(inner, p, 0, traj)
    ref = run_rollout(DressingWorld(p), p, 0, traj)
    np.testing.assert_array_equal(ok.series["topology"], ref.series["topology"])


def test_a_rollout_ends_with_the_episode() -> None:
    p = dataclasses.replace(DressingParams(cloth=False), episode_s=0.1)  # 5 control steps
    w = DressingWorld(p)
    out = run_rollout(w, p, 0, np.tile(w.start_pose, (12, 1)))
    assert out.steps == 5 and out.rewards.shape == (5,) and out.series["joint_pos"].shape == (5, 14)
    assert out.sim_time_ns == 100_000_000 and set(out.metrics) >= {"success/dressed", "cloth_stretch"}
