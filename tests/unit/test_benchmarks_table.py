"""``python -m benchmarks`` (benchmarks/__main__.py) on tiny fake benchmark scripts, and ``benchmarks.report``."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from benchmarks import report
from benchmarks.__main__ import Invocation, main

ROOT = Path(__file__).resolve().parents[2]

SCRIPTS = {
    "emits": f"""
import sys
sys.path.insert(0, {str(ROOT)!r})
from benchmarks import report
print("measured")
report.emit("emits", [report.Row("64 B pub/sub, msgs/s", " ".join(sys.argv[1:]), "100", "0.9x", ">= 0.8", True),
                      report.Row("query round trip, us", "12", "10", "1.2x", "<= 1.1", False),
                      report.Row("rooms steps, steps/s", "5 [4, 6]", "", "", "", None)])
""",
    "fails": """
print("loading the recordings")
raise SystemExit("no manifest in out/estimator/recordings")
""",
    "silent": """
print("done, nothing to report")
""",
    "hangs": """
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
with open("grandchild.pid", "w") as f:
    f.write(str(child.pid))
print("waiting forever", flush=True)
time.sleep(60)
""",
}


@pytest.fixture
def bench_dir(tmp_path: Path) -> Path:
    d = tmp_path / "benchmarks"
    d.mkdir()
    for name, text in SCRIPTS.items():
        (d / f"{name}.py").write_text(text)
    return d


def run_table(bench_dir: Path, invocations: tuple[Invocation, ...], *flags: str) -> tuple[int, str, list[tuple[str, ...]]]:
    """main's exit code, table.md's header line and its rows as tuples of cells."""
    out = bench_dir.parent / "out"
    code = main([*flags, "--out", str(out)], invocations=invocations, bench_dir=bench_dir, cwd=bench_dir.parent)
    header, _, *lines = (out / "table.md").read_text().splitlines()
    assert lines[:2] == ["| benchmark | figure | ours | baseline (same run) | ratio | goal | met |",
                         "| --- | --- | --- | --- | --- | --- | --- |"]
    return code, header, [tuple(cell.strip() for cell in line.strip("|").split(" | ")) for line in lines[2:]]


def alive(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie waiting to be reaped."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")


def test_rows_of_every_benchmark_and_one_for_each_failure(bench_dir: Path):
    invocations = (Invocation("emits", "emits", "--size 64", "--fast"), Invocation("fails", "fails"), Invocation("silent", "silent"))
    code, header, rows = run_table(bench_dir, invocations, "--quick")
    assert code == 1
    assert header.startswith("`python -m benchmarks --quick --out ") and header.endswith(f", {os.cpu_count()} CPUs")
    assert rows == [
        ("emits", "64 B pub/sub, msgs/s", "--size 64 --fast", "100", "0.9x", ">= 0.8", "yes"),
        ("emits", "query round trip, us", "12", "10", "1.2x", "<= 1.1", "NO"),
        ("emits", "rooms steps, steps/s", "5 [4, 6]", "", "", "", ""),
        ("fails", "exit code 1: no manifest in out/estimator/recordings", "", "", "", "", ""),
        ("silent", "no rows: done, nothing to report", "", "", "", "", ""),
    ]
    out = bench_dir.parent / "out"
    assert (out / "fails.log").read_text().splitlines() == ["loading the recordings", "no manifest in out/estimator/recordings"]
    assert (out / "emits.log").read_text() == "measured\n"


def test_exit_code_0_when_every_chosen_one_ran_without_its_quick_flags(bench_dir: Path):
    invocations = (Invocation("emits", "emits", "--size 64", "--fast"), Invocation("fails", "fails"))
    code, _, rows = run_table(bench_dir, invocations, "--only", "emits")
    assert code == 0
    assert [r[:3] for r in rows] == [("emits", "64 B pub/sub, msgs/s", "--size 64"), ("emits", "query round trip, us", "12"),
                                     ("emits", "rooms steps, steps/s", "5 [4, 6]")]
    assert not (bench_dir.parent / "out" / "fails.log").exists()


def test_a_hung_benchmark_is_killed_with_its_children_at_the_timeout_and_the_runner_goes_on(bench_dir: Path):
    t0 = time.monotonic()
    code, _, rows = run_table(bench_dir, (Invocation("hangs", "hangs"), Invocation("silent", "silent")), "--timeout-s", "1")
    assert time.monotonic() - t0 < 10
    assert code == 1
    assert rows == [("hangs", "timed out after 1 s: waiting forever", "", "", "", "", ""),
                    ("silent", "no rows: done, nothing to report", "", "", "", "", "")]
    grandchild = int((bench_dir.parent / "grandchild.pid").read_text())
    deadline = time.monotonic() + 5
    while alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not alive(grandchild)


def test_an_unknown_name_is_refused(bench_dir: Path):
    with pytest.raises(SystemExit) as exc:
        main(["--only", "emit"], invocations=(Invocation("emits", "emits"),), bench_dir=bench_dir, cwd=bench_dir.parent)
    assert exc.value.code == 2


def test_emit_writes_nothing_without_the_variable_and_appends_json_lines_with_it(tmp_path: Path, monkeypatch):
    rows = [report.Row("query round trip, us", "12", "10", report.ratio(12, 10), "<= 1.5", True),
            report.Row("fit, s", "1.0 (0.9-1.1)", "", "", "", None)]
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(report.ROWS_ENV, raising=False)
    report.emit("transport", rows)
    assert list(tmp_path.iterdir()) == []
    path = tmp_path / "rows.jsonl"
    monkeypatch.setenv(report.ROWS_ENV, str(path))
    report.emit("transport", rows[:1])
    report.emit("latent", rows[1:])
    assert report.read(path) == [("transport", rows[0]), ("latent", rows[1])]
    assert rows[0].ratio == "1.2x"


def test_a_verdict_of_numpy_bool_is_written_as_a_bool(tmp_path: Path, monkeypatch):
    """Scripts compute verdicts from numpy arrays (``np.sum(x >= goal) == n``): the row must still be written."""
    import numpy as np

    path = tmp_path / "rows.jsonl"
    monkeypatch.setenv(report.ROWS_ENV, str(path))
    report.emit("rl", [report.Row("CartPole-v1 greedy return", "500", "", "", ">= 475", np.int64(5) == 5),
                       report.Row("steps/s", "1,660", "1,694", "0.98x", ">= 2000", np.bool_(False))])
    assert [row.met for _, row in report.read(path)] == [True, False]
