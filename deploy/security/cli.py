"""``valet security keystore DIR`` (credentials for every role) and ``valet security acl`` (the router's rules as JSON)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.keys import DEFAULT_NAMESPACE
from deploy.security.acl import access_control, render
from deploy.security.keystore import USERS, create, role_file


def main(argv: list[str]) -> int:
    """``valet security ...``"""
    p = argparse.ArgumentParser(prog="valet security")
    sub = p.add_subparsers(dest="security_cmd", required=True)
    ks = sub.add_parser("keystore", help="write a user/password for every role into DIR (the router's users.txt "
                                         "and one roles/<role>.cred per role)")
    ks.add_argument("dir", type=Path)
    ks.add_argument("--force", action="store_true", help="replace an existing keystore's passwords")
    acl = sub.add_parser("acl", help="print the router's access_control section (JSON5) built from deploy/graph.toml")
    acl.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    args = p.parse_args(argv)
    if args.security_cmd == "acl":
        sys.stdout.write(render(access_control(ns=args.namespace), ns=args.namespace))
        return 0
    try:
        made = create(args.dir, force=args.force)
    except OSError as exc:  # an existing keystore, a directory it cannot write
        print(f"valet security keystore: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {args.dir / USERS} (the router's dictionary) and {len(made)} role files: "
          f"{role_file(args.dir, made[0]).parent}/{{{','.join(made)}}}.cred")
    return 0
