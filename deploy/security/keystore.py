"""A keystore directory in (made by :func:`create`); the router's and each role's Zenoh settings out.

Layout (the shape of an SROS2 keystore: one directory, one entry per role)::

    <keystore>/users.txt          the router's user/password dictionary: one 'role:password' line per role
    <keystore>/roles/<role>.cred  one role's 'role:password' line (what a process of that role reads)
    <keystore>/tls/ca.pem         made by deploy/security/make_certs.sh <keystore>/tls (only for tls = true)
    <keystore>/tls/router.pem, router-key.pem

Every file is readable by its owner only. The user name of a role is the role's name.
"""

from __future__ import annotations

import json
import secrets
from dataclasses import replace
from pathlib import Path

import zenoh

from common.config import ConfigError, SecurityConfig
from common.transport import TransportConfig, TransportError, read_credentials
from deploy.security.acl import access_control, roles

USERS = "users.txt"
ROLES = "roles"
TLS = "tls"
TLS_FILES = ("ca.pem", "router.pem", "router-key.pem")


def role_file(keystore: Path, role: str) -> Path:
    """The credentials file of ``role`` in ``keystore``."""
    return Path(keystore) / ROLES / f"{role}.cred"


def _write_private(path: Path, text: str) -> None:
    path.touch(mode=0o600)
    path.chmod(0o600)
    path.write_text(text)


def create(keystore: Path, *, force: bool = False) -> list[str]:
    """Write a fresh password for every role (:func:`deploy.security.acl.roles`) into ``keystore``; returns the roles.

    Refuses to replace an existing dictionary unless ``force`` (new passwords: every host needs the new role files).
    """
    keystore = Path(keystore)
    if (keystore / USERS).exists() and not force:
        raise FileExistsError(f"{keystore / USERS} exists (--force makes new passwords for every role)")
    keystore.mkdir(parents=True, exist_ok=True, mode=0o700)
    (keystore / ROLES).mkdir(exist_ok=True, mode=0o700)
    lines = {role: f"{role}:{secrets.token_urlsafe(24)}\n" for role in roles()}
    for role, line in lines.items():
        _write_private(role_file(keystore, role), line)
    _write_private(keystore / USERS, "".join(lines.values()))
    return list(lines)


def credentials(security: SecurityConfig, role: str) -> Path:
    """The credentials file of ``role``, checked; :class:`ConfigError` names what is missing or malformed."""
    path = role_file(security.keystore, role)
    if not path.exists():
        raise ConfigError(f"security.keystore: {security.keystore} has no credentials for role {role!r} "
                          f"(make them with: valet security keystore {security.keystore})")
    try:
        read_credentials(path)
    except TransportError as exc:
        raise ConfigError(f"security.keystore: {exc}") from None
    return path


def _tls_file(security: SecurityConfig, name: str) -> str:
    path = Path(security.keystore) / TLS / name
    if not path.exists():
        raise ConfigError(f"security.tls: no {path} (make the certificates with: "
                          f"deploy/security/make_certs.sh {Path(security.keystore) / TLS})")
    return str(path.resolve())


def router_cfg(security: SecurityConfig, *, ns: str) -> tuple[str, ...]:
    """``--cfg`` entries of the router: the users' dictionary, the access-control rules and TLS if asked for."""
    users = Path(security.keystore) / USERS
    if not users.exists():
        raise ConfigError(f"security.keystore: no {users} (make it with: valet security keystore {security.keystore})")
    if security.access_control is None:
        acl = json.dumps(access_control(ns=ns))
    else:
        try:
            acl = Path(security.access_control).read_text()
            zenoh.Config().insert_json5("access_control", acl)  # Zenoh's own schema: fields and types
        except OSError as exc:
            raise ConfigError(f"security.access_control: {security.access_control}: {exc.strerror}") from None
        except zenoh.ZError as exc:
            raise ConfigError(f"security.access_control: {security.access_control}: {str(exc).splitlines()[0]}") from None
    entries = [f"transport/auth/usrpwd/dictionary_file:{json.dumps(str(users.resolve()))}", f"access_control:{acl}"]
    if security.tls:
        ca, cert, key = (_tls_file(security, name) for name in TLS_FILES)
        entries += [f"transport/link/tls/root_ca_certificate:{json.dumps(ca)}",
                    f"transport/link/tls/listen_certificate:{json.dumps(cert)}",
                    f"transport/link/tls/listen_private_key:{json.dumps(key)}"]
    return tuple(entries)


def client_transport(security: SecurityConfig, role: str, base: TransportConfig) -> TransportConfig:
    """``base`` as a client of the router with ``role``'s credentials (and the CA that signed the router's certificate).

    A client sends everything through the router, so the router's rules see all its traffic; a peer would
    also talk to other peers directly, past them.
    """
    cfg = base.cfg
    if security.tls:
        cfg += (f"transport/link/tls/root_ca_certificate:{json.dumps(_tls_file(security, TLS_FILES[0]))}",)
    return replace(base, mode="client", cfg=cfg, credentials=credentials(security, role))
