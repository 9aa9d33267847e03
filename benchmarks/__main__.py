"""Run every benchmark of the project and print one table: each figure, ours, the baseline's value in the same run, the
ratio and the goal.

    python -m benchmarks                       # every invocation in INVOCATIONS, each with its script's defaults
    python -m benchmarks --quick               # each with its quick flags: the whole table in a few minutes
    python -m benchmarks --only gait rl --timeout-s 900 --out /tmp/bench

Each invocation runs as its own process, ``python benchmarks/SCRIPT.py ARGS`` from the repository root with
MUJOCO_GL=egl (unless set), one after another; its whole process group is killed after ``--timeout-s`` seconds. Its
stdout and stderr go to ``OUT/NAME.log`` (default OUT: out/benchmarks); the rows it emits (``benchmarks/report.py``)
go to a temporary file named in VALET_BENCH_ROWS. The table (benchmark, figure, ours, baseline, ratio, goal, met) is
printed and written as Markdown to ``OUT/table.md``. An invocation that fails, times out or emits no rows gets a row
saying so, with the last line of its log, and the runner goes on; the exit code is then 1, else 0. A missed goal is not
a failure: its row says NO.
"""

from __future__ import annotations

import argparse
import datetime
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.table import Table
from rich.text import Text

from benchmarks import report

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = ("benchmark", "figure", "ours", "baseline (same run)", "ratio", "goal", "met")
MET = {True: "yes", False: "NO", None: ""}


@dataclass(frozen=True)
class Invocation:
    """``python BENCH_DIR/SCRIPT.py ARGS``, and with ``--quick`` the flags in ``quick`` after them."""

    name: str
    """its label in the table, the name of its log and what ``--only`` picks it by (so does its script's name)"""
    script: str
    args: str = ""
    quick: str = ""

    def flags(self, quick: bool) -> list[str]:
        return shlex.split(self.args) + (shlex.split(self.quick) if quick else [])


INVOCATIONS = (
    #           name                 script         args           --quick adds
    Invocation("actors",             "actors",      "",            "--rounds 2 --episode-s 5"),
    Invocation("estimator",          "estimator",   "",            "--quick"),
    Invocation("gait",               "gait",        "--physics",   "--rounds 5 --physics-rounds 2"),
    Invocation("latent",             "latent",      "",            "--quick"),
    Invocation("perception",         "perception",  "",            "--quick"),
    Invocation("rl",                 "rl",          "",            "--rounds 1 --warmup 500 --steps 1000"),
    Invocation("rl-cartpole",        "rl",          "--cartpole",  "--seeds 0 --total-steps 10000"),
    Invocation("rollouts",           "rollouts",    "",            "--rounds 2 --rollouts 2 --steps 20"),
    Invocation("rollouts-learner",   "rollouts",    "--learner",   "--rounds 1"),
    Invocation("rooms",              "rooms",       "",            "--rounds 2"),
    Invocation("sample-path",        "sample_path", "",            ""),
    Invocation("simulator",          "simulator",   "",            "--steps 20 --rounds 2 --repeats 1"),
    Invocation("topology",           "topology",    "",            "--quick"),
    Invocation("transforms",         "transforms",  "",            "--n 100000 --repeats 1"),
    Invocation("transport",          "transport",   "",            "--quick"),
)
"""Every benchmark script's runs with goal or baseline figures. Left out: ``mrd_peer.py`` (the estimator benchmark's
peer model, not a benchmark), ``gait.py --stages`` and ``rooms.py --explore`` (neither has a goal or a baseline), and
``transport.py --view-only`` (a part of the default run)."""


@dataclass(frozen=True)
class Outcome:
    """What one invocation gave: its rows, its wall time and, when it failed, why."""

    invocation: Invocation
    rows: list[report.Row]
    seconds: float
    problem: str
    """"exit code 1", "timed out after 600 s" or "no rows", then ": " and the last line of its log; "" when it ran"""


def run(invocation: Invocation, *, bench_dir: Path, cwd: Path, out_dir: Path, rows_dir: Path, quick: bool,
        timeout_s: float) -> Outcome:
    """Run ``invocation`` to its end or its timeout, its output in ``out_dir/NAME.log``, its rows via ``rows_dir``."""
    rows_path = rows_dir / f"{invocation.name}.jsonl"
    log_path = out_dir / f"{invocation.name}.log"
    env = {**os.environ, report.ROWS_ENV: str(rows_path), "PYTHONUNBUFFERED": "1"}
    env.setdefault("MUJOCO_GL", "egl")
    t0 = time.monotonic()
    with log_path.open("wb") as log:
        proc = subprocess.Popen([sys.executable, str(bench_dir / f"{invocation.script}.py"), *invocation.flags(quick)], cwd=cwd,
                                env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            code = proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            code = None
        finally:
            _kill_group(proc)
    seconds = time.monotonic() - t0
    rows = [row for _, row in report.read(rows_path)]
    if code is None:
        problem = f"timed out after {timeout_s:g} s"
    elif code != 0:
        problem = f"exit code {code}"
    elif not rows:
        problem = "no rows"
    else:
        return Outcome(invocation, rows, seconds, "")
    return Outcome(invocation, rows, seconds, f"{problem}: {_last_line(log_path)}")


def _kill_group(proc: subprocess.Popen) -> None:
    """Kill whatever is left of the process group ``proc`` leads (a hung benchmark, the workers it started) and reap it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def _last_line(log_path: Path) -> str:
    lines = [line.strip() for line in log_path.read_text(encoding="utf-8", errors="replace").splitlines() if line.strip()]
    return lines[-1][:300] if lines else "(empty log)"


def table_rows(outcomes: list[Outcome]) -> list[tuple[str, ...]]:
    """The table's cells, one tuple of COLUMNS per row: every emitted row, then a row for each invocation's problem."""
    out = []
    for o in outcomes:
        out += [(o.invocation.name, r.figure, r.ours, r.baseline, r.ratio, r.goal, MET[r.met]) for r in o.rows]
        if o.problem:
            out.append((o.invocation.name, o.problem, "", "", "", "", ""))
    return out


def markdown(header: str, rows: list[tuple[str, ...]]) -> str:
    cells = [COLUMNS, tuple("---" for _ in COLUMNS), *rows]
    return header + "\n\n" + "".join("| " + " | ".join(c.replace("|", "\\|") for c in row) + " |\n" for row in cells)


def terminal_table(header: str, rows: list[tuple[str, ...]]) -> Table:
    table = Table(*COLUMNS, title=header, show_lines=True)
    for row in rows:
        table.add_row(*(Text(c, style="bold red" if c == "NO" and i == len(COLUMNS) - 1 else "") for i, c in enumerate(row)))
    return table


def select(invocations: tuple[Invocation, ...], names: list[str] | None) -> list[Invocation]:
    """The invocations ``--only`` names (by name or script), in list order; all of them without it."""
    if not names:
        return list(invocations)
    unknown = set(names) - {i.name for i in invocations} - {i.script for i in invocations}
    if unknown:
        raise ValueError(f"unknown benchmark(s) {', '.join(sorted(unknown))}; choose from {', '.join(i.name for i in invocations)}")
    return [i for i in invocations if i.name in names or i.script in names]


def main(argv: list[str] | None = None, *, invocations: tuple[Invocation, ...] = INVOCATIONS, bench_dir: Path = ROOT / "benchmarks",
         cwd: Path = ROOT) -> int:
    """The command line; ``invocations``, the scripts' directory ``bench_dir`` and their working directory ``cwd`` are
    the project's unless a test gives its own."""
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="each benchmark with its quick flags (INVOCATIONS in benchmarks/__main__.py)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="only these invocations, by name or by script")
    ap.add_argument("--timeout-s", type=float, help="limit of each invocation, seconds (default: 600 with --quick, else 3600)")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "benchmarks", help="folder of the logs and table.md")
    args = ap.parse_args(argv)
    try:
        chosen = select(invocations, args.only)
    except ValueError as exc:
        ap.error(str(exc))
    timeout_s = args.timeout_s or (600.0 if args.quick else 3600.0)
    args.out.mkdir(parents=True, exist_ok=True)
    outcomes = []
    with tempfile.TemporaryDirectory(prefix="valet-bench-rows-") as rows_dir:
        for k, inv in enumerate(chosen, 1):
            print(f"({k}/{len(chosen)}) {shlex.join([f'{inv.script}.py', *inv.flags(args.quick)])}", end=" ... ", flush=True)
            o = run(inv, bench_dir=bench_dir, cwd=cwd, out_dir=args.out, rows_dir=Path(rows_dir), quick=args.quick,
                    timeout_s=timeout_s)
            outcomes.append(o)
            print(f"{o.seconds:.0f} s, {len(o.rows)} rows{'; ' + o.problem if o.problem else ''}", flush=True)
    command = shlex.join(["python", "-m", "benchmarks", *argv])
    when = f"on {datetime.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}, {os.cpu_count()} CPUs"
    rows = table_rows(outcomes)
    (args.out / "table.md").write_text(markdown(f"`{command}` {when}", rows), encoding="utf-8")
    Console().print(terminal_table(f"{command} {when}", rows))
    return 1 if any(o.problem for o in outcomes) else 0


if __name__ == "__main__":
    sys.exit(main())
