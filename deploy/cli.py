"""``valet <command>``: one entry point for every service and tool (the registry is deploy/graph.toml).

    valet launch [SYSTEM.toml]          run a system (router, services, supervision)
    valet <service> [flags]             run one service process (logger, synth, simulator, ...)
    valet rollout --world W ...         run rollouts over every live simulator worker
    valet train [--space bgplvm ...]    start a policy-search run on a live learner and follow it
    valet learner reconstruction|curves the learner's experiments (a system of workers of their own)
    valet learner rooms|rl              hg-DAgger/Q against DQN/DRQN in the rooms world; one run of them
    valet walk [--steps N ...]          plan a walk, run it on a worker, print its figures against the goals
    valet replay FILE.mcap [--rate X]   publish a recording back onto Zenoh
    valet mcap recover BROKEN FIXED     rebuild a finished MCAP from a truncated one
    valet view FILE.rrd [--port P]      open a Rerun recording in Rerun's web viewer (served until Ctrl-C)
    valet messages generate|check       compile the .proto files / check the committed modules
    valet security keystore DIR|acl     role credentials for Zenoh authentication / the router's access rules
"""

from __future__ import annotations

import os
import sys

# One BLAS/OpenMP thread a process, before numpy loads, as the launcher gives every service: on the 2-core
# machine `valet learner reconstruction` (3-D only) had not finished after 12 minutes with the default threads,
# and took about 4 with one (a one-off observation while it was written).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from deploy import graph  # noqa: E402


def _usage() -> int:
    print(__doc__.strip(), file=sys.stderr)
    print(f"\nservices: {', '.join(sorted(graph.services()))}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        return _usage() if not argv else (print(__doc__.strip()) or 0)
    cmd, rest = argv[0], argv[1:]
    services, commands = graph.services(), graph.commands()
    # A command that shares a service's name takes a first word (`valet estimator train ...`); flags alone
    # run the service.
    if cmd in services and not (cmd in commands and rest and not rest[0].startswith("-")):
        from common.runner import service_main

        return service_main(graph.service_class(cmd))(rest)
    if cmd in commands:
        return graph.load(commands[cmd]["entry"])(rest)
    print(f"valet: unknown command {cmd!r}", file=sys.stderr)
    return _usage()


if __name__ == "__main__":
    sys.exit(main())
