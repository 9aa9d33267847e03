"""The [security] table, the role credentials and the access-control rules built from deploy/graph.toml."""

import stat
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from common.config import ConfigError, SecurityConfig, load_system, parse_system
from common.transport import TransportConfig, TransportError, zenoh_config
from deploy import graph
from deploy.security import acl, keystore

SECURITY_DIR = Path(acl.__file__).parent


def allowed(doc: dict, user: str, message: str, flow: str, key: str) -> bool:
    """Zenoh's decision for a default-deny document without deny rules: some rule of a subject naming ``user``
    allows ``message`` on ``flow`` for a key expression that includes ``key``."""
    subjects = {s["id"] for s in doc["subjects"] if user in s["usernames"]}
    rules = {r["id"]: r for r in doc["rules"]}
    for policy in doc["policies"]:
        if subjects & set(policy["subjects"]):
            for r in (rules[i] for i in policy["rules"]):
                if (message in r["messages"] and flow in r["flows"]
                        and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in r["key_exprs"])):
                    return True
    return False


def test_a_system_file_turns_security_on_with_a_table():
    base = {"router": {"listen": ["tcp/127.0.0.1:7497"]}, "services": {"simulator": {}}}
    assert parse_system(base).security is None
    s = parse_system({**base, "security": {}})
    assert s.security == SecurityConfig(keystore=Path("out/security"), access_control=None, tls=False)
    s = parse_system({**base, "router": {"listen": ["tls/127.0.0.1:7497"]},
                      "security": {"keystore": "ks", "access_control": "acl.json5", "tls": True}})
    assert s.security == SecurityConfig(Path("ks"), Path("acl.json5"), True)


@pytest.mark.parametrize("security,fragment", [
    ({"keystor": "ks"}, "security.keystor: unknown field (known: access_control, keystore, tls)"),
    ({"tls": "yes"}, "security.tls: expected true or false, got 'yes'"),
    ({"keystore": 3}, "security.keystore: expected a path, got 3"),
    ("on", "security: expected a table, got 'on'"),
    ({"tls": True}, "router.listen: security.tls needs tls/ endpoints, got 'tcp/127.0.0.1:7497'"),
])
def test_bad_security_tables_are_named(security, fragment):
    with pytest.raises(ConfigError) as e:
        parse_system({"router": {"listen": ["tcp/127.0.0.1:7497"]}, "security": security})
    assert str(e.value) == fragment


def test_credentials_travel_as_a_file_path_never_as_a_password(tmp_path):
    cred = tmp_path / "learner.cred"
    cred.write_text("learner:s3cret\n")
    t = TransportConfig(mode="client", connect=("tcp/127.0.0.1:7447",), credentials=cred)
    args = t.to_args()
    assert args[args.index("--credentials") + 1] == str(cred) and "s3cret" not in " ".join(args)
    conf = zenoh_config(t)
    assert conf.get_json("transport/auth/usrpwd/user") == '"learner"'
    assert conf.get_json("transport/auth/usrpwd/password") == '"s3cret"'
    assert t.with_connect("tcp/127.0.0.1:7448").credentials == cred
    assert "--credentials" not in TransportConfig().to_args()
    for text in ("learner\n", "a:b\nc:d\n", ":pw\n", "learner:\n", ""):
        cred.write_text(text)
        with pytest.raises(TransportError, match="expected one 'user:password' line"):
            zenoh_config(t)
    with pytest.raises(TransportError, match="no.cred: No such file"):
        zenoh_config(TransportConfig(credentials=tmp_path / "no.cred"))


def test_the_keystore_has_a_private_password_for_every_role(tmp_path):
    ks = tmp_path / "ks"
    made = keystore.create(ks)
    assert made == acl.roles() and "operator" in made and "simulator" in made
    users = (ks / keystore.USERS).read_text().splitlines()
    assert users == [keystore.role_file(ks, r).read_text().strip() for r in made]
    assert len({line.partition(":")[2] for line in users}) == len(made)  # one password each
    for path in [ks / keystore.USERS, *(keystore.role_file(ks, r) for r in made)]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
    with pytest.raises(FileExistsError, match="--force"):
        keystore.create(ks)
    assert keystore.create(ks, force=True) == made and (ks / keystore.USERS).read_text().splitlines() != users


def test_missing_keystore_files_are_config_errors(tmp_path):
    sec = SecurityConfig(keystore=tmp_path / "ks")
    with pytest.raises(ConfigError, match=r"security.keystore: no .*users.txt \(make it with: valet security keystore"):
        keystore.router_cfg(sec, ns="valet")
    with pytest.raises(ConfigError, match="has no credentials for role 'learner'"):
        keystore.credentials(sec, "learner")
    keystore.create(sec.keystore)
    keystore.role_file(sec.keystore, "learner").write_text("garbage")
    with pytest.raises(ConfigError, match="security.keystore: credentials file .*learner.cred: expected one"):
        keystore.credentials(sec, "learner")
    with pytest.raises(ConfigError, match="security.access_control: .*nope.json5: No such file"):
        keystore.router_cfg(SecurityConfig(sec.keystore, access_control=tmp_path / "nope.json5"), ns="valet")
    (tmp_path / "bad.json5").write_text('{"enabled": true, "rulez": []}')
    with pytest.raises(ConfigError, match="security.access_control: .*bad.json5: .*unknown field `rulez`"):
        keystore.router_cfg(SecurityConfig(sec.keystore, access_control=tmp_path / "bad.json5"), ns="valet")
    with pytest.raises(ConfigError, match="security.tls: no .*ca.pem .*make_certs.sh"):
        keystore.router_cfg(SecurityConfig(sec.keystore, tls=True), ns="valet")


def test_the_router_config_enables_usrpwd_and_access_control(tmp_path):
    keystore.create(tmp_path)
    conf = zenoh_config(TransportConfig(mode="router", cfg=keystore.router_cfg(SecurityConfig(tmp_path), ns="valet")))
    assert conf.get_json("transport/auth/usrpwd/dictionary_file") == f'"{(tmp_path / keystore.USERS).resolve()}"'
    assert conf.get_json("access_control/enabled") == "true"
    assert conf.get_json("access_control/default_permission") == '"deny"'
    client = keystore.client_transport(SecurityConfig(tmp_path), "perception", TransportConfig(connect=("tcp/127.0.0.1:1",)))
    assert client.mode == "client" and client.credentials == keystore.role_file(tmp_path, "perception")


@pytest.mark.parametrize("role,message,key,ok", [
    # rollout requests: the learner and the gait planner (their graph calls) and an operator; nobody else
    ("learner", "query", "valet/simulator/sim-0/rollout", True),
    ("gait", "query", "valet/simulator/sim-1/rollout", True),
    ("operator", "query", "valet/simulator/sim-0/rollout", True),
    ("simulator", "query", "valet/simulator/sim-0/rollout", False),
    ("perception", "query", "valet/simulator/sim-0/rollout", False),
    ("logger", "query", "valet/simulator/sim-0/reset", False),
    ("operator", "query", "valet/simulator/sim-0/step", False),
    # sensor frames: only simulators on simulator keys
    ("simulator", "put", "valet/simulator/sim-0/camera/kinect/depth", True),
    ("simulator", "put", "valet/simulator/sim-0/zmp", True),  # a stream of a world the graph does not list
    ("perception", "put", "valet/simulator/sim-0/camera/kinect/depth", False),
    ("learner", "put", "valet/simulator/sim-0/joints", False),
    ("operator", "put", "valet/simulator/sim-0/camera/kinect/rgb", False),
    ("perception", "put", "valet/perception/perception-0/cloud", True),
    # queryables and tokens: only the owner
    ("simulator", "declare_queryable", "valet/simulator/sim-0/rollout", True),
    ("learner", "declare_queryable", "valet/simulator/sim-0/rollout", False),
    ("perception", "reply", "valet/logger/logger-0/control", False),
    ("logger", "reply", "valet/logger/logger-0/control", True),
    ("operator", "declare_queryable", "valet/operator/x/ping", False),
    ("simulator", "liveliness_token", "valet/alive/simulator/sim-0", True),
    ("perception", "liveliness_token", "valet/alive/simulator/sim-0", False),
    # every role reads and pings; nothing passes outside the namespace
    ("perception", "declare_subscriber", "valet/simulator/*/camera/kinect/*", True),
    ("logger", "declare_subscriber", "valet/**", True),
    ("perception", "query", "valet/*/*/ping", True),
    ("learner", "put", "other/learner/l-0/progress", False),
    ("stranger", "declare_subscriber", "valet/**", False),
])
def test_the_rules_give_each_role_its_graph_rights(role, message, key, ok):
    assert allowed(acl.access_control(), role, message, "ingress", key) is ok


def test_the_router_delivers_in_the_namespace_only():
    doc = acl.access_control(ns="lab")
    assert allowed(doc, "logger", "put", "egress", "lab/simulator/sim-0/tf")
    assert allowed(doc, "simulator", "query", "egress", "lab/simulator/sim-0/rollout")
    assert not allowed(doc, "logger", "put", "egress", "valet/simulator/sim-0/tf")
    assert allowed(doc, "learner", "query", "ingress", "lab/simulator/sim-0/rollout")


def test_the_shipped_rules_are_the_graph_s():
    assert (SECURITY_DIR / "access_control.json5").read_text() == acl.render(acl.access_control())
    conf = zenoh.Config()
    conf.insert_json5("access_control", (SECURITY_DIR / "access_control.json5").read_text())  # Zenoh's own schema


def test_every_role_is_a_graph_service_or_the_operator():
    assert set(acl.roles()) == set(graph.services()) | {acl.OPERATOR}
    for role in acl.roles():
        assert {r["id"] for r in acl.role_rules(role)} <= {f"{role}-{k}" for k in ("call", "put", "serve", "alive")}


def _launch(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.cli", "launch", *args, "--table", "False"], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("security,fragment", [
    ('keystore = "missing"', "valet launch: config error: security.keystore: no missing/users.txt"),
    ('keystor = "ks"', "valet launch: config error: security.keystor: unknown field"),
    ("tls = 1", "valet launch: config error: security.tls: expected true or false, got 1"),
])
def test_valet_launch_refuses_a_bad_security_table_with_one_line(tmp_path, security, fragment):
    system = tmp_path / "sys.toml"
    system.write_text(f'[router]\nlisten = ["tcp/127.0.0.1:1"]\n[security]\n{security}\n[services.synth]\nreplicas = 1\n')
    r = _launch(str(system), cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [r.stderr.strip()] and "Traceback" not in r.stderr
    assert r.stderr.startswith(fragment), r.stderr


def test_the_example_system_is_secure():
    system = load_system(Path(acl.__file__).parents[1] / "systems" / "secure.toml")
    assert system.security is not None and system.security.keystore == Path("out/security")
    assert {s.name for s in system.services} == {"learner", "simulator"}
