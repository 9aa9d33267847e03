"""The simulator service on a fake bus, with a tiny fake world: request validation, divergence, reset/step."""

import dataclasses

import numpy as np
import pytest

from common import keys, messages
from common.messages import core_pb2, sim_pb2
from common.service import ServiceError, call
from common.testing import FakeBus
from services.simulator import world as worlds
from services.simulator.service import SimulatorConfig, SimulatorService, params_from_map
from services.simulator.world import ActionSpec, ObservationSpec, PhysicsDiverged, State, WorldSpec


@dataclasses.dataclass(frozen=True)
class FakeParams:
    gain: float = 1.0
    """per step"""
    render: bool = False
    control_dt_s: float = 0.02
    steps_limit: int = 10


class FakeWorld:
    """x' = x + gain * a; |a| > 100 "diverges" (the expensive MuJoCo world is not needed here)."""

    name = "fake"

    def __init__(self, params=None):
        self.params = params or FakeParams()

    @classmethod
    def spec(cls, params=None):
        p = params or FakeParams()
        return WorldSpec(name="fake", control_dt_ns=int(round(p.control_dt_s * 1e9)), actions=ActionSpec(size=2, names=("a", "b")),
                         observations=(ObservationSpec("ctrl", (2,)), ObservationSpec("x", (2,))), series=("x",),
                         metrics=("x0",), demonstration=True, render_param="render")

    def metrics(self, state):
        return {"x0": float(state.data[0])}

    def reset(self, seed, params=None):
        if params is not None:
            self.params = params
        return State(np.zeros(2), 0, 0, {"ctrl": np.zeros(2), "x": np.zeros(2)}, 0.0, {}, False, {"seed": seed, "task_success": False})

    def step(self, state, action):
        a = np.asarray(action, dtype=float)
        if np.abs(a).max() > 100:
            raise PhysicsDiverged("mjWARN_BADQACC", step=state.step + 1, sim_time_ns=(state.step + 1) * 20_000_000)
        x = state.data + self.params.gain * a
        r = -float(np.sum(x**2))
        return State(x, (state.step + 1) * 20_000_000, state.step + 1, {"ctrl": a, "x": x}, r, {"cost": r},
                     state.step + 1 >= self.params.steps_limit,
                     {**state.info, "task_success": bool(np.all(x > 1))})

    def sensor_frame(self, state):
        raise AssertionError("render is off")

    def demonstration(self, params):
        return np.ones((3, 2))


if "fake" not in worlds.WORLDS:
    worlds.register_world("fake", worlds.WorldEntry(__name__, "FakeWorld", "FakeParams"))


@pytest.fixture
def sim():
    bus = FakeBus()
    s = SimulatorService(bus, SimulatorConfig(worlds=("fake",), max_steps=50), status_period_s=3600)
    s.start()
    yield s
    s.stop()


def rollout(sim, **kw):
    req = sim_pb2.RolloutRequest(world="fake", **kw)
    return call(sim.bus, keys.queryable("simulator", "sim-0", keys.Topic.ROLLOUT), req, sim_pb2.RolloutResult, timeout_s=10)[0]


def traj(rows):
    rows = np.asarray(rows, dtype=float)
    return sim_pb2.Trajectory(dof=rows.shape[1], positions=rows.ravel().tolist())


def test_rollout_returns_rewards_trajectory_and_summary(sim):
    res = rollout(sim, seed=3, trajectory=traj([[1, 1], [1, 1]]), params={"gain": 2.0}, episode_id="e1")
    assert res.steps == 2 and res.episode_id == "e1" and res.worker == "sim-0"
    assert list(res.rewards) == [-8.0, -32.0] and res.success
    assert list(res.trajectory.positions) == [1, 1, 1, 1] and res.trajectory.dt_ns == 20_000_000
    assert res.metrics["reward/cost"] == -40.0 and res.metrics["x0"] == 4.0
    assert list(res.series["x"].shape) == [2] and list(res.series["x"].values) == [2.0, 2.0, 4.0, 4.0]
    ep = sim.bus.published(keys.stream("simulator", "sim-0", keys.Topic.EPISODE))
    assert messages.decode(ep[0].payload, messages.encoding_of(sim_pb2.EpisodeSummary)).episode_id == "e1"


def test_demonstration_rollout_uses_the_worlds_demonstrator(sim):
    res = rollout(sim, demonstration=True)
    assert res.steps == 3 and list(res.trajectory.positions) == [1.0] * 6
    with pytest.raises(ServiceError, match="takes no trajectory"):
        rollout(sim, demonstration=True, trajectory=traj([[1, 1]]))


@pytest.mark.parametrize(
    "kw,fragment",
    [
        ({"trajectory": traj([[1, 1, 1]])}, "dof 3 != fake action size 2"),
        ({"trajectory": sim_pb2.Trajectory(dof=2, positions=[1.0, 2.0, 3.0])}, "not a multiple of dof 2"),
        ({"trajectory": traj(np.zeros((51, 2)))}, "exceeds max_steps 50"),
        ({"trajectory": traj([[1, 1]]), "params": {"nope": 1.0}}, "unknown parameter 'nope'"),
        ({"trajectory": traj([[1, 1]]), "params": {"steps_limit": 2.5}}, "expected an integer"),
        ({"trajectory": traj([[1, 1]]), "params": {"render": 0.5}}, "expected 0 or 1"),
        ({"trajectory": sim_pb2.Trajectory(dof=2, dt_ns=5, positions=[1.0, 1.0])}, "control period"),
    ],
)
def test_malformed_requests_get_validation_errors(sim, kw, fragment):
    with pytest.raises(ServiceError) as e:
        rollout(sim, **kw)
    assert e.value.code == "validation" and fragment in str(e.value)


def test_unknown_world_and_nan_trajectory_are_refused(sim):
    with pytest.raises(ServiceError, match="not served here"):
        call(sim.bus, keys.queryable("simulator", "sim-0", keys.Topic.ROLLOUT), sim_pb2.RolloutRequest(world="moon"),
             sim_pb2.RolloutResult, timeout_s=5)
    with pytest.raises(ServiceError) as e:
        rollout(sim, trajectory=sim_pb2.Trajectory(dof=2, positions=[1.0, float("nan")]))
    assert e.value.code == "validation" and "trajectory.positions" in str(e.value)


def test_divergence_is_an_error_naming_the_cause_and_the_worker_keeps_serving(sim):
    with pytest.raises(ServiceError) as e:
        rollout(sim, trajectory=traj([[1, 1], [1e6, 0]]))
    assert e.value.code == "diverged" and "mjWARN_BADQACC" in str(e.value) and "step 2" in str(e.value)
    assert rollout(sim, trajectory=traj([[1, 1]])).steps == 1
    st = sim.status()
    assert st.metrics["diverged"] == 1 and st.metrics["rollouts"] == 1 and st.error_counts["diverged"] == 1


def test_interactive_reset_and_step(sim):
    q = lambda topic, req, cls: call(sim.bus, keys.queryable("simulator", "sim-0", topic), req, cls, timeout_s=5)[0]  # noqa: E731
    with pytest.raises(ServiceError, match="send reset first"):
        q(keys.Topic.STEP, sim_pb2.StepRequest(action=[1, 1]), sim_pb2.StepResult)
    r = q(keys.Topic.RESET, sim_pb2.ResetRequest(world="fake", seed=1, params={"gain": 0.5}), sim_pb2.StepResult)
    assert r.step == 0
    r = q(keys.Topic.STEP, sim_pb2.StepRequest(action=[2, 2]), sim_pb2.StepResult)
    assert r.step == 1 and r.reward == -2.0 and list(r.observations["x"].values) == [1.0, 1.0]
    assert list(r.observations["ctrl"].shape) == [2] and list(r.observations["ctrl"].values) == [2.0, 2.0] and not r.images
    with pytest.raises(ServiceError) as e:
        q(keys.Topic.STEP, sim_pb2.StepRequest(action=[1, 1, 1]), sim_pb2.StepResult)
    assert e.value.code == "validation" and "shape" in str(e.value)
    with pytest.raises(ServiceError) as e:
        q(keys.Topic.STEP, sim_pb2.StepRequest(action=[1e9, 0]), sim_pb2.StepResult)
    assert e.value.code == "diverged" and "send reset" in str(e.value)
    with pytest.raises(ServiceError, match="send reset first"):
        q(keys.Topic.STEP, sim_pb2.StepRequest(action=[1, 1]), sim_pb2.StepResult)
    info = q(keys.Topic.INFO, sim_pb2.InfoRequest(), sim_pb2.WorldInfo)
    assert list(info.worlds) == ["fake"] and info.instance == "sim-0"
    (spec,) = info.specs
    assert spec.name == "fake" and spec.actions.size == 2 and list(spec.actions.names) == ["a", "b"]
    assert [o.name for o in spec.observations] == ["ctrl", "x"] and spec.control_dt_ns == 20_000_000 and spec.demonstration


def test_a_rollout_between_two_steps_leaves_the_interactive_episode_its_world(sim):
    """Found by tests/fuzz.py: a reset without cloth, a rollout with it, then a step indexed the cloth's model."""
    q = lambda topic, req, cls: call(sim.bus, keys.queryable("simulator", "sim-0", topic), req, cls, timeout_s=5)[0]  # noqa: E731
    q(keys.Topic.RESET, sim_pb2.ResetRequest(world="fake", params={"gain": 0.5}), sim_pb2.StepResult)
    assert rollout(sim, trajectory=traj([[1, 1]]), params={"gain": 3.0}).rewards[0] == -18.0
    r = q(keys.Topic.STEP, sim_pb2.StepRequest(action=[2, 2]), sim_pb2.StepResult)
    assert list(r.observations["x"].values) == [1.0, 1.0]  # the episode's gain 0.5, not the rollout's 3


def test_params_from_map_nested_fields():
    from services.simulator.dressing.params import DressingParams

    p = params_from_map(DressingParams, {"shoulder_inclination_deg": 70, "cloth": 0, "reward_weights.success": 2.0})
    assert p.shoulder_inclination_deg == 70.0 and p.cloth is False and p.reward_weights.success == 2.0
    with pytest.raises(ServiceError, match="shoulder_inclination_deg"):
        params_from_map(DressingParams, {"shoulder_inclination_deg": 10})
    with pytest.raises(ServiceError, match="'reward_weights.nope'"):
        params_from_map(DressingParams, {"reward_weights.nope": 1})
