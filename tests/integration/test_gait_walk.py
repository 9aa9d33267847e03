"""The gait service and a walking-world worker as real processes on loopback: a plan over Zenoh, bad requests
answered by name while both keep serving, and a walk planned by one process and stepped in physics by the other."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from common import biped, keys, messages
from common.bus import ZenohBus
from common.messages import gait_pb2
from common.queries import call
from common.service import ServiceError
from services.gait.planner import plan_walk
from services.gait.service import decode_plan
from tests.integration.conftest import retrying, wait_until


def test_the_planner_plans_over_zenoh_and_a_worker_walks_its_plan(router, system, tmp_path):
    session, endpoint = router
    bus = ZenohBus(session, owns_session=False)
    system("simulator", "walker-0", "--worlds", "walking")
    system("gait", "gait-0")
    walked = []
    bus.subscribe(keys.stream("gait", "gait-0", keys.Topic.WALKED),
                  lambda s: walked.append(messages.decode(s.payload, s.encoding, gait_pb2.WalkReport)))
    plan_key, walk_key = (keys.queryable("gait", "gait-0", q) for q in (keys.Topic.PLAN, keys.Topic.WALK))

    msg = retrying(lambda: call(bus, plan_key, gait_pb2.WalkRequest(steps=4), gait_pb2.GaitPlan, timeout_s=30))[0]
    local = plan_walk(steps=4, step_length=0.05, step_width=0.074, period=0.5, com_height=0.21, double_support=0.2,
                      swing_height=0.03, dt=0.005, method="preview", preview_s=1.2)
    got = decode_plan(msg)
    assert np.allclose(got["com"], local.com) and np.allclose(got["joints"], local.joints)  # the same plan as in-process
    assert np.allclose(got["posture"], local.posture) and np.allclose(got["torque"], local.torque)
    assert got["joints"].shape[1] == biped.N_JOINTS

    for req, field in [(gait_pb2.WalkRequest(period=-1.0), "period"), (gait_pb2.WalkRequest(step_length=0.4), "step_length"),
                       (gait_pb2.WalkRequest(steps=2, world_params={"friction": float("nan")}), "friction")]:
        with pytest.raises(ServiceError) as e:
            call(bus, walk_key if req.world_params else plan_key, req, gait_pb2.GaitPlan, timeout_s=30)
        assert e.value.code == "validation" and field in str(e.value)

    rep = call(bus, walk_key, gait_pb2.WalkRequest(steps=4, episode_id="it"), gait_pb2.WalkReport, timeout_s=120)[0]
    assert rep.worker == "walker-0" and rep.steps_planned == 4
    assert not rep.fell and rep.steps_walked == rep.steps_planned, rep
    assert rep.speed == pytest.approx(rep.speed_planned, rel=0.2) and rep.landing_error < 0.03
    wait_until(lambda: walked, 30, "the walk's report on `walked`")
    assert walked[0].episode_id == "it"

    # `valet walk` on the same worker: two perturbed runs, a table, the figures in JSON, pass/fail per goal
    out = tmp_path / "walk.json"
    cli = subprocess.run([sys.executable, "-m", "deploy.cli", "walk", "--connect", endpoint, "--runs", "2", "--steps", "4",
                          "--out", str(out)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert cli.returncode in (0, 1), cli.stderr
    runs = json.loads(out.read_text())["runs"]
    assert len(runs) == 2 and {r["worker"] for r in runs} == {"walker-0"}
    assert runs[0]["params"]["friction"] != runs[1]["params"]["friction"]
    passed = json.loads(out.read_text())["passed"]
    assert cli.returncode == (0 if all(passed.values()) else 1)
    for goal in ("walks every step", "speed within 5%", "mean landing error", "CoP inside the stance sole"):
        assert goal in cli.stdout
