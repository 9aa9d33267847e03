"""The gait service on a fake bus: plans answered, bad requests refused by name while it keeps serving, and a
walk run on a real walking-world worker (the simulator service on the same bus)."""

import math

import numpy as np
import pytest

from common import biped, keys, messages
from common.messages import gait_pb2
from common.service import ServiceError, call
from common.testing import FakeBus
from services.gait.service import GaitConfig, GaitService, decode_plan
from services.simulator.service import SimulatorConfig, SimulatorService

PLAN = keys.queryable("gait", "gait-0", keys.Topic.PLAN)
WALK = keys.queryable("gait", "gait-0", keys.Topic.WALK)


@pytest.fixture
def gait():
    bus = FakeBus()
    svc = GaitService(bus, GaitConfig(wait_workers_s=0.5), instance="gait-0")
    svc.start()
    yield bus, svc
    svc.stop()


def test_a_plan_holds_every_array_at_the_requested_rate(gait):
    bus, svc = gait
    msg = call(bus, PLAN, gait_pb2.WalkRequest(steps=4, dt=0.01), gait_pb2.GaitPlan, timeout_s=10)[0]
    arr = decode_plan(msg)
    n = msg.samples
    assert n == len(arr["t"]) and np.allclose(np.diff(arr["t"]), 0.01)
    assert arr["joints"].shape == (n, biped.N_JOINTS) and list(msg.joint_names) == list(biped.JOINT_NAMES)
    assert arr["footsteps"].shape[1] == 3 and set(np.unique(arr["support"])) == {0, 1, 2}
    assert np.isfinite(arr["com"]).all() and abs(arr["com"][:, 2] - 0.21).max() < 1e-9
    planned = bus.published(keys.stream("gait", "gait-0", keys.Topic.PLANNED))
    assert len(planned) == 1 and not gait_pb2.GaitPlan.FromString(planned[0].payload).joints  # the stream: no joints
    no_joints = call(bus, PLAN, gait_pb2.WalkRequest(steps=4, joints=False), gait_pb2.GaitPlan, timeout_s=10)[0]
    assert not no_joints.joints and no_joints.samples > n  # the default 5 ms rate


@pytest.mark.parametrize("req, field", [
    (gait_pb2.WalkRequest(period=-0.5), "period"),
    (gait_pb2.WalkRequest(step_length=0.5), "step_length"),
    (gait_pb2.WalkRequest(com_height=math.nan), "com_height"),
    (gait_pb2.WalkRequest(double_support=1.5), "double_support"),
    (gait_pb2.WalkRequest(footsteps=[0.0, 0.1]), "footsteps"),
    (gait_pb2.WalkRequest(replan=True, com=[0.0]), "com"),
])
def test_a_bad_request_is_refused_by_name_and_the_service_keeps_serving(gait, req, field):
    bus, svc = gait
    with pytest.raises(ServiceError) as e:
        call(bus, PLAN, req, gait_pb2.GaitPlan, timeout_s=10)
    assert e.value.code == "validation" and field in str(e.value)
    assert svc.errors.get("validation") == 1
    assert call(bus, PLAN, gait_pb2.WalkRequest(steps=2, joints=False), gait_pb2.GaitPlan, timeout_s=10)[0].samples > 0


def test_a_replan_starts_from_the_measured_state(gait):
    bus, svc = gait
    base = decode_plan(call(bus, PLAN, gait_pb2.WalkRequest(steps=4, joints=False), gait_pb2.GaitPlan, timeout_s=10)[0])
    k = len(base["t"]) // 3
    com = base["com"][k] + [0.004, -0.003, 0.0]
    msg = call(bus, PLAN, gait_pb2.WalkRequest(steps=4, joints=False, replan=True, replan_t=float(base["t"][k]),
                                               com=com.tolist(), com_vel=base["com_vel"][k].tolist()),
               gait_pb2.GaitPlan, timeout_s=10)[0]
    re = decode_plan(msg)
    i = int(np.argmin(np.abs(re["t"] - base["t"][k])))
    assert np.allclose(re["com"][i, :2], com[:2], atol=1e-6)
    assert np.allclose(re["footsteps"], base["footsteps"]) and svc.replans == 1


def test_a_walk_runs_on_a_worker_and_without_one_is_unavailable(gait):
    bus, svc = gait
    with pytest.raises(ServiceError) as e:
        call(bus, WALK, gait_pb2.WalkRequest(steps=2), gait_pb2.WalkReport, timeout_s=10)
    assert e.value.code == "unavailable"
    sim = SimulatorService(bus, SimulatorConfig(worlds=("walking",)), instance="sim-0")
    sim.start()
    try:
        rep = call(bus, WALK, gait_pb2.WalkRequest(steps=2, world_params={"friction": 0.9}, episode_id="w"),
                   gait_pb2.WalkReport, timeout_s=60)[0]
    finally:
        sim.stop()
    assert rep.worker == "sim-0" and rep.episode_id == "w" and rep.steps_planned == 2
    assert rep.world_params["friction"] == 0.9 and rep.plan.samples > 0 and not rep.plan.joints
    assert rep.sim_time_s > 0 and (rep.fell or rep.steps_walked == rep.steps_planned)
    walked = bus.published(keys.stream("gait", "gait-0", keys.Topic.WALKED))
    assert len(walked) == 1 and messages.decode(walked[0].payload, walked[0].encoding, gait_pb2.WalkReport).episode_id == "w"
