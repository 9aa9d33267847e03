"""Zenoh authentication and access control, on the wire: `valet launch` of a system with a [security] table runs a
router that admits only the keystore's users and a simulator worker (the toy world) joined with its role's
credentials; sessions of this test, each with a role's user (or none), try what their role may and may not do."""

import json
import os
import shutil
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh

from common import keys, messages
from common.bus import ZenohBus
from common.messages import core_pb2, sim_pb2
from common.queries import call
from common.transport import TransportConfig, loopback, open_session
from deploy.security import keystore
from tests.integration.conftest import REPO, free_port, stop_or_kill, wait_alive, wait_until

WORKER = "sim-0"
ROLLOUT = keys.queryable("simulator", WORKER, keys.Topic.ROLLOUT)
DEPTH = keys.stream("simulator", WORKER, keys.Topic.CAMERA_DEPTH)
MAKE_CERTS = REPO / "deploy" / "security" / "make_certs.sh"


@contextmanager
def _launched(tmp: Path, *, tls: bool = False):
    """``valet launch`` of a secure system with one toy-world simulator worker, once it is live; yields the router's endpoint."""
    port = free_port()
    endpoint = f"{'tls' if tls else 'tcp'}/127.0.0.1:{port}"
    system = tmp / "secure.toml"
    system.write_text(
        f'[system]\nname = "secure-test"\nready_timeout_s = 60.0\n\n[router]\nlisten = ["{endpoint}"]\n\n'
        f'[security]\nkeystore = "{tmp / "keys"}"\ntls = {str(tls).lower()}\n\n'
        f'[services.simulator]\ninstances = ["{WORKER}"]\n[services.simulator.config]\nplugins = ["tests.toy_world"]\n'
        f'worlds = ["toy"]\n'
    )
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))  # the toy world lives in the tests package
    proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "launch", str(system), "--table", "False", "--grace-s", "10"],
                            cwd=tmp, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with wait_until(lambda: _open_once(as_role("operator", endpoint, tmp / "keys", tls=tls), proc), 60, "the router") as s:
            wait_alive(s, "simulator", WORKER, timeout=60, proc=proc)
        yield endpoint
    finally:
        stop_or_kill(proc)


@pytest.fixture(scope="module")
def secure(tmp_path_factory):
    """(endpoint, keystore) of a launched secure system (plain TCP) with one toy-world simulator worker."""
    tmp = tmp_path_factory.mktemp("secure")
    keystore.create(tmp / "keys")
    with _launched(tmp) as endpoint:
        yield endpoint, tmp / "keys"


def _open_once(transport: TransportConfig, proc: subprocess.Popen) -> zenoh.Session | None:
    """A client session, or None while the launcher's router does not listen yet (a client needs it to open)."""
    if proc.poll() is not None:
        raise AssertionError(f"valet launch exited with {proc.returncode}:\n{proc.stdout.read()}")
    try:
        return open_session(transport)
    except zenoh.ZError:
        return None


def as_role(role: str | None, endpoint: str, keys_dir: Path, *, mode: str = "client", tls: bool = False) -> TransportConfig:
    """A transport that joins ``endpoint`` with ``role``'s credentials (none: no user), trusting the keystore's CA if ``tls``."""
    cred = None if role is None else keystore.role_file(keys_dir, role)
    ca = (f"transport/link/tls/root_ca_certificate:{json.dumps(str(keys_dir / keystore.TLS / 'ca.pem'))}",) if tls else ()
    return TransportConfig(mode=mode, connect=(endpoint,), credentials=cred, cfg=ca)


def _request() -> sim_pb2.RolloutRequest:
    """A three-step toy-world rollout."""
    return sim_pb2.RolloutRequest(world="toy", seed=1, params={"goal": 3}, trajectory=sim_pb2.Trajectory(dof=1, positions=[2.0] * 5))


def test_without_the_password_a_session_cannot_join(secure, tmp_path):
    endpoint, keys_dir = secure
    wrong = tmp_path / "wrong.cred"
    wrong.write_text("learner:not-the-password\n")
    stranger = tmp_path / "stranger.cred"
    stranger.write_text("stranger:whatever\n")
    # A client must reach the router to open: with no user, a wrong password or an unknown user, open fails.
    for cred in (None, wrong, stranger):
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            open_session(TransportConfig(mode="client", connect=(endpoint,), credentials=cred))
    # A peer opens anyway (Zenoh lets a peer start alone) but is refused by the router: it sees no router and
    # no service, where the right password sees both.
    with open_session(TransportConfig(connect=(endpoint,), credentials=wrong)) as s:
        assert list(s.info.routers_zid()) == []
        assert list(s.liveliness().get(keys.any_alive(), timeout=1.0)) == []
    with open_session(as_role("learner", endpoint, keys_dir, mode="peer")) as s:
        assert len(list(s.info.routers_zid())) == 1
        assert sorted(str(r.ok.key_expr) for r in s.liveliness().get(keys.any_alive(), timeout=5.0) if r.ok is not None) == [
            keys.alive("router", "router-0"), keys.alive("simulator", WORKER)]


def _pings(session) -> list:
    return [r for r in session.get(keys.queryable("simulator", WORKER, keys.Topic.PING), timeout=5.0) if r.ok is not None]


def test_only_a_role_that_calls_rollouts_gets_one(secure):
    endpoint, keys_dir = secure
    payload, encoding = messages.encode(_request())
    # Perception, the logger and a simulator are authenticated but call no rollouts: the router drops their
    # request, so the worker, which answers every query it gets (if only with a decode error), answers none.
    for role in ("perception", "logger", "simulator"):
        with open_session(as_role(role, endpoint, keys_dir)) as s:
            # The session reaches the worker where its role may (every role pings), before and after.
            assert len(_pings(s)) == 1, role
            for body in (payload, b"garbage"):
                replies = list(s.get(ROLLOUT, payload=body, encoding=zenoh.Encoding(encoding), timeout=5.0))
                assert replies == [], role
            assert len(_pings(s)) == 1, role
    # The learner's request runs (the positive control: the same request, the same worker).
    with open_session(as_role("learner", endpoint, keys_dir)) as s:
        (res,) = call(ZenohBus(s, owns_session=False), ROLLOUT, _request(), sim_pb2.RolloutResult, timeout_s=30)
        assert res.steps == 3 and res.success


def _frame(value: float) -> tuple[bytes, zenoh.Encoding]:
    payload, encoding = messages.encode(core_pb2.Scalars(values={"depth": value}))
    return payload, zenoh.Encoding(encoding)


def test_only_a_simulator_puts_a_sensor_frame(secure):
    endpoint, keys_dir = secure
    frames: list[tuple[str, float]] = []
    barriers: list[str] = []

    def on_frame(sample):
        frames.append((str(sample.key_expr), messages.decode(sample.payload.to_bytes(), str(sample.encoding),
                                                              core_pb2.Scalars).values["depth"]))

    forgers = ("perception", "learner")  # authenticated, and each may put its own status: the barrier
    with open_session(as_role("perception", endpoint, keys_dir)) as reader:
        subs = [reader.declare_subscriber(keys.any_instance("simulator", keys.Topic.CAMERA_DEPTH), on_frame)]
        subs += [reader.declare_subscriber(keys.any_instance(role, keys.Topic.STATUS), lambda s: barriers.append(str(s.key_expr)))
                 for role in forgers]
        for role in forgers:
            barrier = keys.status(role, f"{role}-0")
            with open_session(as_role(role, endpoint, keys_dir)) as forger:
                # First its own key until the reader gets it: the route from this session to the reader is up.
                wait_until(lambda: forger.put(barrier, b"") or barrier in barriers, 10, f"{role}'s first barrier")
                barriers.clear()
                forged, encoding = _frame(-1.0)
                forger.put(DEPTH, forged, encoding=encoding)
                # Then its own key again: on the same link, behind the forged frame, which would have come first.
                forger.put(barrier, b"")
                wait_until(lambda: barrier in barriers, 10, f"{role}'s second barrier")
            assert frames == [], role
        # The positive control: a simulator's frame on the same key reaches the same reader.
        frame, encoding = _frame(1.0)
        with open_session(as_role("simulator", endpoint, keys_dir)) as sim:
            wait_until(lambda: sim.put(DEPTH, frame, encoding=encoding) or frames, 10, "the simulator's frame")
        assert set(frames) == {(DEPTH, 1.0)}
        for sub in subs:
            sub.undeclare()


def test_over_tls_a_session_must_trust_the_router_s_certificate(tmp_path):
    if shutil.which("openssl") is None:
        pytest.skip("openssl not found: deploy/security/make_certs.sh needs it")
    keystore.create(tmp_path / "keys")
    subprocess.run(["bash", str(MAKE_CERTS), str(tmp_path / "keys" / keystore.TLS)], check=True, capture_output=True, timeout=120)
    with _launched(tmp_path, tls=True) as endpoint:
        with open_session(as_role("learner", endpoint, tmp_path / "keys", tls=True)) as s:
            (res,) = call(ZenohBus(s, owns_session=False), ROLLOUT, _request(), sim_pb2.RolloutResult, timeout_s=30)
            assert res.success
        # The right password is not enough: without the CA the router's certificate is refused, and plain TCP
        # is not spoken on a TLS port.
        for transport in (as_role("learner", endpoint, tmp_path / "keys"),
                          as_role("learner", endpoint.replace("tls/", "tcp/"), tmp_path / "keys")):
            with pytest.raises(zenoh.ZError, match="Unable to connect"):
                open_session(transport)
