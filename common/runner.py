"""Process entry for every service: flags + system TOML in, a running service out, clean exit on signals.

``python -m services.<name> [--config SYSTEM.toml] [--instance NAME] [transport flags] [--<name>.<field> V]``
Precedence: built-in defaults < the system file's ``[services.<name>.config]`` < command-line flags.
A bad config exits with status 2 and one line naming the field; no traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NoReturn, TypeVar

import tyro

from common.bus import ZenohBus
from common.config import ConfigError, SystemConfig, from_table, load_system, service_config
from common.service import Service, install_stop_signals
from common.transport import TransportConfig, TransportError, open_session

C = TypeVar("C")


@dataclass(frozen=True)
class ProcessArgs:
    """Flags every service process takes."""

    instance: str = ""
    """Instance name (default: <service>-0)."""
    config: Path | None = None
    """System TOML file; its [services.<name>.config] table sets this service's defaults."""
    max_seconds: float = 0.0
    """Smoke mode: stop after this many seconds (0: run until SIGINT/SIGTERM)."""
    log_level: str = "info"
    """Python logging level."""
    restarts: int = 0
    """How many times the supervisor restarted this instance before (``valet launch`` passes it)."""
    transport: TransportConfig = TransportConfig()


_RESERVED = {f.name for f in dataclasses.fields(ProcessArgs)} | {f.name for f in dataclasses.fields(TransportConfig)}


def setup_logging(level: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level.upper(), logging.INFO),
        format="%(asctime)s %(levelname).1s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
        stream=sys.stderr,
    )


CONFIG_ERROR_EXIT = 2
"""exit status of a service whose config (system file or flags) is wrong; it has printed one line naming the field"""


def fail(prog: str, message: str, code: int = CONFIG_ERROR_EXIT) -> NoReturn:
    print(f"{prog}: {message}", file=sys.stderr)
    raise SystemExit(code)


def parse_service_args(name: str, config_cls: type[C], argv: list[str] | None = None) -> tuple[ProcessArgs, C]:
    """Parse a service's command line into (process args, its frozen config)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--config", type=Path, default=None)
    known, _ = pre.parse_known_args(argv)
    system: SystemConfig | None = None
    try:
        if known.config is not None:
            system = load_system(known.config)
        defaults = service_config(config_cls, system, name)
    except ConfigError as exc:
        fail(f"valet {name}", f"config error: {exc}")
    proc_default = ProcessArgs(
        instance=f"{name}-0",
        config=known.config,
        transport=system.transport if system else TransportConfig(),
    )
    args_cls = dataclasses.make_dataclass(
        f"{name.capitalize()}Args",
        [
            ("proc", ProcessArgs, dataclasses.field(default=proc_default)),
            (name, config_cls, dataclasses.field(default=defaults)),
        ],
        frozen=True,
    )
    clash = {f.name for f in dataclasses.fields(config_cls)} & _RESERVED
    if clash:  # flags are flat (--connect, --output-dir), so names must be unique across the groups
        raise TypeError(f"{config_cls.__name__} fields {sorted(clash)} clash with process/transport flags")
    parsed = tyro.cli(
        args_cls,
        args=argv,
        prog=f"valet {name}",
        description=(config_cls.__doc__ or "").strip(),
        config=(tyro.conf.OmitArgPrefixes,),
    )
    cfg = getattr(parsed, name)
    try:  # re-validate what the command line changed
        cfg = from_table(config_cls, {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}, where=name)
    except ConfigError as exc:
        fail(f"valet {name}", f"config error: {exc}")
    return parsed.proc, cfg


def run_service(
    name: str,
    config_cls: type[C],
    build: Callable[[ZenohBus, ProcessArgs, C], Service],
    argv: list[str] | None = None,
) -> int:
    """Parse, open the session, build the service, run until signalled, stop cleanly. Returns the exit code."""
    proc, cfg = parse_service_args(name, config_cls, argv)
    setup_logging(proc.log_level)
    stop = threading.Event()
    install_stop_signals(stop)
    try:
        session = open_session(proc.transport)
    except TransportError as exc:
        fail(f"valet {name}", f"transport error: {exc}")
    except Exception as exc:  # zenoh cannot open (port in use, bad endpoint)
        fail(f"valet {name}", f"cannot open zenoh session: {exc}", code=1)
    bus = ZenohBus(session)
    try:
        try:
            service = build(bus, proc, cfg)
        except (ConfigError, ValueError) as exc:
            fail(f"valet {name}", f"config error: {exc}")
        service.start()
        try:
            service.run(max_seconds=proc.max_seconds, stop=stop)
        finally:
            service.stop()
    finally:
        bus.close()
    return 0


def service_main(service_cls: type[Service]) -> Callable[[list[str] | None], int]:
    """The ``main(argv)`` of a service: built as ``cls(bus, config, *, instance, namespace)`` from its ``config_class``."""
    config_cls = service_cls.config_class
    if config_cls is None:
        raise TypeError(f"{service_cls.__name__} names no config_class")

    def main(argv: list[str] | None = None) -> int:
        return run_service(
            service_cls.name,
            config_cls,
            lambda bus, proc, cfg: service_cls(bus, cfg, instance=proc.instance, namespace=proc.transport.namespace,
                                               restarts=proc.restarts),
            argv,
        )

    return main
