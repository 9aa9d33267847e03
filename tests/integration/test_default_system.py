"""The quick start's main job: the embedded default system learns a dressing policy over two workers (demonstrations,
the BGPLVM space, a short CEM run), rolls it out rendered with cloth, perception and the estimator, and records it all."""

import collections
import subprocess
import sys
import tomllib

import numpy as np
from mcap.reader import make_reader

from common import keys, messages, topology
from deploy.launch import default_system_path
from services.simulator.dressing.params import DressingParams
from tests import rrd_tools
from tests.integration.conftest import free_port


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def test_default_system_learns_a_policy_and_records_its_dressing_episode(tmp_path):
    data = tomllib.loads(default_system_path().read_text())
    data["router"]["listen"] = [f"tcp/127.0.0.1:{free_port()}"]  # the only change: a free port
    lines = []
    for table in ("system", "router"):
        lines.append(f"[{table}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in data[table].items()]
    for svc, entry in data["services"].items():
        lines.append(f"[services.{svc}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in entry.items() if k != "config"]
        lines.append(f"[services.{svc}.config]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in entry.get("config", {}).items()]
    system = tmp_path / "default.toml"
    system.write_text("\n".join(lines) + "\n")
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "launch", str(system), "--table", "False"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "learned policy with cloth on sim-" in r.stderr, r.stderr[-3000:]
    mcaps = sorted((tmp_path / "out" / "recordings").glob("*.mcap"))
    rrds = sorted((tmp_path / "out" / "recordings").glob("*.rrd"))
    assert len(mcaps) == 1 and len(rrds) == 1 and f"recorded: out/recordings/{mcaps[0].name}" in r.stdout

    player = next(w for w in ("sim-0", "sim-1") if f"learned policy with cloth on {w}" in r.stderr)
    sim = lambda topic: keys.stream("simulator", player, topic)  # noqa: E731
    perc = lambda topic: keys.stream("perception", "perception-0", topic)  # noqa: E731
    learner = lambda topic: keys.stream("learner", "learner-0", topic)  # noqa: E731
    counts = collections.Counter()
    progress = []
    poses = []
    features = []
    truth_at = {}
    states = []
    with open(mcaps[0], "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            counts[channel.topic] += 1
            if channel.topic == sim(keys.Topic.TOPOLOGY):
                pose = messages.decode(msg.data, "application/protobuf;" + schema.name)
                poses.append(pose.values)
                truth_at[pose.stamp_ns] = np.asarray(pose.values)
            if channel.topic == keys.stream("estimator", "estimator-0", keys.Topic.CLOTH_STATE):
                states.append(messages.decode(msg.data, "application/protobuf;" + schema.name))
            if channel.topic == learner(keys.Topic.PROGRESS):
                progress.append(messages.decode(msg.data, "application/protobuf;" + schema.name))
            if channel.topic == perc(keys.Topic.FEATURES):
                features.append(messages.decode(msg.data, "application/protobuf;" + schema.name))
            if channel.topic == sim(keys.Topic.CAMERA_DEPTH) and counts[channel.topic] == 1:
                img = messages.decode(msg.data, "application/protobuf;" + schema.name)
                depth = np.frombuffer(img.data, np.float32).reshape(img.height, img.width)
    # the learner: six CEM iterations of 50 rollouts over both workers, the policy, then its one rendered rollout
    assert [p.iteration for p in progress] == [1, 2, 3, 4, 5, 6] and progress[-1].rollouts == 300
    assert progress[-1].best_so_far > progress[0].reward_mean and all(p.space == "bgplvm" for p in progress)
    assert counts[learner(keys.Topic.POLICY)] == 1 and counts[learner(keys.Topic.PLAYED)] == 1
    other = "sim-1" if player == "sim-0" else "sim-0"
    assert counts[keys.stream("simulator", other, keys.Topic.EPISODE)] >= 50  # both workers ran rollouts
    assert counts[keys.stream("simulator", other, keys.Topic.CAMERA_DEPTH)] == 0  # only the learned policy rendered
    # a dataset for the estimator: depth, markers and topology, frame by frame
    n = counts[sim(keys.Topic.CAMERA_DEPTH)]
    assert n >= 100  # 7 s at 15 Hz
    for topic in (keys.Topic.CAMERA_RGB, keys.Topic.CAMERA_INFO, keys.Topic.MARKERS, keys.Topic.JOINTS, keys.Topic.TF, keys.Topic.TOPOLOGY):
        assert counts[sim(topic)] == n, topic
    # perception: the T-shirt's cloud and its descriptors for every camera frame, with the frame's stamp
    for topic in (keys.Topic.CLOUD, keys.Topic.FEATURES, keys.Topic.MASK):
        assert counts[perc(topic)] == n, topic
    assert len({f.stamp_ns for f in features}) == n
    seen = [f for f in features if len(f.esf) == 640 and len(f.vfh) == 308]
    assert len(seen) >= 0.95 * n, [f.empty_reason for f in features if not len(f.esf)][:5]
    assert all(300 <= f.points <= 3000 for f in seen), sorted(f.points for f in seen)[:: max(1, len(seen) // 10)]
    # the estimator: a cloth state for the frames with descriptors (its input keeps the latest frame, so a slow
    # frame may skip one), nearer the true topology of its stamp than the episode's mean pose is (its model was
    # trained on scripted demonstrations; the learned policy moves the cloth otherwise)
    assert len(states) >= 0.9 * len(seen) and all(s.method == "temporal" and s.kind == "esf" for s in states)
    assert {s.stamp_ns for s in states} <= {f.stamp_ns for f in seen}
    est = np.asarray([s.values for s in states])
    true = np.asarray([truth_at[s.stamp_ns] for s in states])
    spread = np.sqrt(((true - true.mean(axis=0)) ** 2).mean())
    assert np.sqrt(((est - true) ** 2).mean()) < spread, (np.sqrt(((est - true) ** 2).mean()), spread)
    assert (depth.shape == (424, 512)) and 0.3 < float(np.median(depth[depth > 0])) < 5.0
    poses = np.asarray(poses)
    collar_head = topology.POSE_NAMES.index("collar_head/writhe")
    assert abs(poses[0, collar_head]) < 0.2 and poses[-1, collar_head] > 0.5  # the collar went over the head

    # the view: the scene in 3D, images compressed under their pinhole, one time base per timeline, a layout that
    # names only what was recorded
    rec = rrd_tools.read(rrds[0])
    for entity in ("camera/kinect/depth", "camera/kinect/rgb", "camera/kinect", "markers", "topology/collar_head",
                   "tf/mannequin", "reward", "joints", "scene/cloth/mesh", "scene/world/boxes"):
        assert rec.rows[f"/{player}/{entity}"] > 0, entity
    for entity in ("/perception-0/mask", "/perception-0/cloud", "/perception-0/features/box", "/perception-0/features/esf",
                   "/perception-0/features/vfh"):
        assert rec.rows[entity] >= 0.95 * n, entity
    for entity in (f"/estimator-0/cloth_state/{player}/collar_head", f"/estimator-0/cloth_state/{player}/latent"):
        assert rec.rows[entity] >= 0.9 * len(seen), entity
    assert "EncodedDepthImage:blob" in rec.columns[f"/{player}/camera/kinect/depth"]
    assert "EncodedImage:blob" in rec.columns[f"/{player}/camera/kinect/rgb"]
    assert rec.rows[f"/{player}/scene/cloth/mesh"] >= n  # the cloth in every camera frame
    run = "/learner-0/progress/cem-bgplvm-via_points-p75-s0"
    # the learning curve: one point an iteration on the rollouts timeline, and the bar chart (static, any timeline)
    assert len(rec.times[f"{run}/reward"]["log_time"]) == 6 and rec.rows[f"{run}/curve"] >= 1
    assert "rollouts" in rec.columns[f"{run}/reward"]
    end = np.timedelta64(int(351 * DressingParams().control_dt_s * 1e9), "ns")
    sim_times = [t for e in rec.times for t in rec.times[e].get("sim_time", [])]
    assert sim_times and min(sim_times) >= np.timedelta64(0, "ns") and max(sim_times) <= end  # no wall clock on sim_time
    assert not any("sim_time" in rec.times[e] for e in rec.times if e.endswith("/status"))
    assert not any("sim_time" in rec.times[e] for e in rec.times if e.startswith("/learner-0/progress"))  # wall clock
    assert rrd_tools.unresolved(rec) == [] and set(rec.timeline) == {"sim_time"}
    assert {f"{player}: scene", "kinect RGB", "kinect depth", "topology: collar_head", "service status",
            "perception-0 mask", f"{player} RGB and track box", "perception-0: T-shirt cloud", "ESF (640 bins)",
            "estimator-0: cloth state", "learner-0: learning", "cem-bgplvm-via_points-p75-s0: best reward by iteration"
            } <= set(rec.names)
    assert not any(e.startswith("/synth") for e in rec.rows)  # test traffic stays out of the main job
