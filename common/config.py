"""System TOML files in, frozen per-service config dataclasses out.

A system file says which services run, how many replicas, with which parameters::

    [system]
    name = "default"
    duration_s = 20.0                 # 0: run until Ctrl-C
    stop_on = "simulator/*/episode"   # optional: stop once a sample arrives on this key

    [transport]                       # common.transport.TransportConfig fields, for every process
    namespace = "valet"

    [router]
    listen = ["tcp/127.0.0.1:7447"]

    [services.logger]                 # one table per service
    replicas = 1                      # instances logger-0 ... (or: instances = ["logger-a"])
    [services.logger.config]          # that service's frozen config dataclass, field by field
    output_dir = "out/recordings"

    [security]                        # optional: SecurityConfig, Zenoh authentication and access control
    keystore = "out/security"

Every field is checked against its dataclass: an unknown field or a wrong type is a
:class:`ConfigError` naming the field (``services.logger.config.rotate_mb: expected float, got 'x'``).
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from common.transport import TransportConfig

T = TypeVar("T")


class ConfigError(ValueError):
    """A system file or config value that cannot be used; the message names the field."""


def load_toml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such system file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None


def _coerce(value: Any, tp: Any, where: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{where}: expected one of {list(get_args(tp))}, got {value!r}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return from_table(tp, value, where=where)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, (str, Path)):
            raise ConfigError(f"{where}: expected a path, got {value!r}")
        return Path(value)
    raise ConfigError(f"{where}: unsupported config type {tp!r}")


def from_table(cls: type[T], table: dict[str, Any], *, where: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a TOML table; every field checked, unknown ones refused."""
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    prefix = f"{where}." if where else ""
    unknown = sorted(set(table) - names)
    if unknown:
        raise ConfigError(f"{prefix}{unknown[0]}: unknown field (known: {', '.join(sorted(names))})")
    kwargs = {k: _coerce(v, hints[k], f"{prefix}{k}") for k, v in table.items()}
    try:
        obj = cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from None
    check = getattr(obj, "validate", None)
    if callable(check):
        try:
            check()
        except ValueError as exc:
            raise ConfigError(f"{prefix}{exc}") from None
    return obj


@dataclass(frozen=True)
class SecurityConfig:
    """The ``[security]`` table: Zenoh user/password authentication and access control (deploy/security/README.md).

    With it, the router admits only the users of the keystore's dictionary and applies the access-control
    rules; every service joins as a client of the router (so that all its traffic passes those rules) with
    its role's credentials. Paths are relative to the working directory, as the services' output paths.
    """

    keystore: Path = Path("out/security")
    """Directory made by 'valet security keystore DIR': users.txt (the router's dictionary), roles/<role>.cred
    (one per role), tls/ (deploy/security/make_certs.sh DIR/tls)."""
    access_control: Path | None = None
    """JSON5 file of Zenoh's access_control section for the router; none: the rules of the roles of deploy/graph.toml
    for the system's namespace ('valet security acl' prints them)."""
    tls: bool = False
    """The router listens on tls/ endpoints with tls/router.pem of the keystore; services check it against tls/ca.pem."""


@dataclass(frozen=True)
class ServiceEntry:
    """One service of a system file."""

    name: str
    instances: tuple[str, ...]
    config: dict[str, Any] = field(default_factory=dict)
    restart: bool = True
    args: tuple[str, ...] = ()


@dataclass(frozen=True)
class SystemConfig:
    """A parsed system file."""

    name: str
    path: Path | None
    duration_s: float
    transport: TransportConfig
    router_listen: tuple[str, ...]
    services: tuple[ServiceEntry, ...]
    ready_timeout_s: float = 60.0
    stop_on: str = ""
    """key expression (relative to the namespace): stop the system once a sample arrives on it"""
    security: SecurityConfig | None = None
    """the ``[security]`` table; none: no authentication, no access control"""

    def service(self, name: str) -> ServiceEntry:
        for s in self.services:
            if s.name == name:
                return s
        raise ConfigError(f"services.{name}: not in system file {self.path}")


_SYSTEM_KEYS = {"system", "transport", "router", "services", "security"}
_ENTRY_KEYS = {"replicas", "instances", "config", "restart", "args", "instance_prefix"}


def parse_system(data: dict[str, Any], *, path: Path | None = None) -> SystemConfig:
    unknown = sorted(set(data) - _SYSTEM_KEYS)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown table (known: {', '.join(sorted(_SYSTEM_KEYS))})")
    system = data.get("system", {})
    name = _coerce(system.get("name", path.stem if path else "system"), str, "system.name")
    duration = _coerce(system.get("duration_s", 0.0), float, "system.duration_s")
    ready = _coerce(system.get("ready_timeout_s", 60.0), float, "system.ready_timeout_s")
    stop_on = _coerce(system.get("stop_on", ""), str, "system.stop_on")
    extra = sorted(set(system) - {"name", "duration_s", "ready_timeout_s", "stop_on"})
    if extra:
        raise ConfigError(f"system.{extra[0]}: unknown field")
    transport = from_table(TransportConfig, data.get("transport", {}), where="transport")
    router = data.get("router", {})
    if set(router) - {"listen"}:
        raise ConfigError(f"router.{sorted(set(router) - {'listen'})[0]}: unknown field")
    listen = _coerce(router.get("listen", []), tuple[str, ...], "router.listen")
    security = _coerce(data["security"], SecurityConfig, "security") if "security" in data else None
    if security is not None and security.tls:
        plain = [ep for ep in listen if not ep.startswith("tls/")]
        if plain:
            raise ConfigError(f"router.listen: security.tls needs tls/ endpoints, got {plain[0]!r}")
    entries = []
    for svc, table in data.get("services", {}).items():
        where = f"services.{svc}"
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: expected a table")
        bad = sorted(set(table) - _ENTRY_KEYS)
        if bad:
            raise ConfigError(f"{where}.{bad[0]}: unknown field (known: {', '.join(sorted(_ENTRY_KEYS))})")
        prefix = _coerce(table.get("instance_prefix", svc), str, f"{where}.instance_prefix")
        if "instances" in table:
            instances = _coerce(table["instances"], tuple[str, ...], f"{where}.instances")
        else:
            n = _coerce(table.get("replicas", 1), int, f"{where}.replicas")
            if n < 0:
                raise ConfigError(f"{where}.replicas: must be >= 0, got {n}")
            instances = tuple(f"{prefix}-{i}" for i in range(n))
        cfg = table.get("config", {})
        if not isinstance(cfg, dict):
            raise ConfigError(f"{where}.config: expected a table")
        entries.append(
            ServiceEntry(
                name=svc,
                instances=instances,
                config=cfg,
                restart=_coerce(table.get("restart", True), bool, f"{where}.restart"),
                args=_coerce(table.get("args", []), tuple[str, ...], f"{where}.args"),
            )
        )
    return SystemConfig(name, path, duration, transport, listen, tuple(entries), ready, stop_on, security)


def load_system(path: str | Path) -> SystemConfig:
    p = Path(path)
    return parse_system(load_toml(p), path=p)


def service_config(cls: type[T], system: SystemConfig | None, service: str) -> T:
    """The config dataclass of ``service`` from a system file (defaults where the file is silent)."""
    if system is None:
        return cls()
    for s in system.services:
        if s.name == service:
            return from_table(cls, s.config, where=f"services.{service}.config")
    return cls()
