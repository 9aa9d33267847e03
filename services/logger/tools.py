"""Recording tools: ``valet replay FILE.mcap [--rate X] [transport flags]`` and ``valet mcap recover BROKEN FIXED``."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from common.transport import TransportConfig, TransportError, open_session
from services.logger.recover import recover
from services.logger.replay import replay


@dataclass(frozen=True)
class ReplayArgs:
    """Publish a recording back onto Zenoh with its original keys and encodings."""

    file: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="FILE.mcap")]
    """The MCAP file."""
    rate: float = 1.0
    """Speed factor against log time (0: as fast as possible)."""
    wait_s: float = 2.0
    """At most this long to wait for subscribers before the first sample."""
    transport: TransportConfig = TransportConfig()
    """The same transport flags as every service (--connect, --listen, --mode, --namespace, --cfg)."""


def _replay(argv: list[str]) -> int:
    args = tyro.cli(ReplayArgs, args=argv, prog="valet replay", config=(tyro.conf.OmitArgPrefixes,))
    if not Path(args.file).is_file():
        print(f"valet replay: no such file: {args.file}", file=sys.stderr)
        return 1
    try:
        session = open_session(args.transport)
    except TransportError as exc:
        print(f"valet replay: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        print(f"valet replay: cannot open zenoh session: {exc}", file=sys.stderr)
        return 1
    try:
        n = replay(args.file, session, rate=args.rate, wait_s=args.wait_s)
    except (OSError, ValueError) as exc:
        print(f"valet replay: {exc}", file=sys.stderr)
        return 1
    finally:
        session.close()
    print(f"replayed {n} messages from {args.file}")
    return 0


def _mcap(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="valet mcap")
    sub = p.add_subparsers(dest="mcap_cmd", required=True)
    rec = sub.add_parser("recover", help="rebuild a finished MCAP from a truncated one")
    rec.add_argument("broken")
    rec.add_argument("fixed")
    args = p.parse_args(argv)
    try:
        stats = recover(args.broken, args.fixed)
    except OSError as exc:
        print(f"valet mcap recover: {exc}", file=sys.stderr)
        return 1
    cut = f" (input cut: {stats.reason})" if stats.truncated else ""
    print(f"recovered {stats.messages} messages on {stats.channels} channels into {args.fixed}{cut}")
    return 0


def replay_main(argv: list[str]) -> int:
    """``valet replay ...``"""
    return _replay(argv)


def mcap_main(argv: list[str]) -> int:
    """``valet mcap ...``"""
    return _mcap(argv)
