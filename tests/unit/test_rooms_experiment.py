"""The rooms experiment's summary: when the trailing success first reaches 90 %, the table's rows, and --report
reading the runs of one budget (flat DAgger's whatever the budget) without running anything."""

import json

import numpy as np
from rich.console import Console

from services.learner import rooms_experiment as rx


def _run(method: str, seed: int, success: list[bool], labels_per_episode: int = 0) -> dict:
    n = len(success)
    return {"method": method, "seed": seed, "steps": [100 * (i + 1) for i in range(n)],
            "returns": [1.0 if s else -1.0 for s in success], "success": success,
            "labels": [labels_per_episode * (i + 1) for i in range(n)],
            "subgoals": [[True, True, s, s] for s in success], "segments": [], "budget": 100 * n}


def test_first_reach_is_the_first_episode_whose_trailing_100_reach_90_percent():
    success = [False] * 50 + [True] * 200
    samples, labels = rx.first_reach(_run("hg-dqn", 0, success, labels_per_episode=3))
    # the window ending at episode i (0-based) holds 90 successes first when i - 49 >= 90 ... i = 139
    assert (samples, labels) == (100 * 140, 3 * 140)
    assert rx.first_reach(_run("dqn", 0, [True] * 99)) == (None, None)  # fewer episodes than the window
    assert rx.first_reach(_run("dqn", 0, [True, False] * 100)) == (None, None)


def test_table_counts_labels_for_the_hierarchical_runs_only():
    runs = [_run("dqn", s, [False] * 50 + [True] * 150) for s in range(2)]
    runs += [_run("hg-dqn", s, [True] * 200, labels_per_episode=2) for s in range(3)]
    dagger = [{"method": "dagger", "seed": 0, "labels": [10, 30], "success_rate": [0.5, 1.0]},
              {"method": "dagger", "seed": 1, "labels": [10, 20], "success_rate": [0.2, 0.6]}]
    cells = [[c.strip() for c in row.strip().strip("|").split("|")]
             for row in rx.table(runs, dagger, ("axe", "log", "door", "gold")).splitlines()[2:]]
    assert all(len(c) == 12 for c in cells)  # method, seeds, success, reward, labels, reached, samples, labels, 4 subgoals
    rows = {c[0]: c for c in cells}
    assert rows["dqn"][1] == "2" and rows["dqn"][4] == "none" and rows["dqn"][7] == "none" and rows["dqn"][5] == "2/2"
    assert rows["hg-dqn"][4] == "400 +- 0" and rows["hg-dqn"][5] == "3/3" and rows["hg-dqn"][7] == "200 +- 0"
    assert rows["hg-dqn"][2] == "1.00 +- 0.00"
    flat = next(v for k, v in rows.items() if k.startswith("flat DAgger"))
    assert flat[1] == "2" and flat[4] == "25 +- 5" and flat[5] == "1/2" and flat[7] == "30 +- 0"


def test_report_reads_the_runs_of_its_budget_and_runs_nothing(tmp_path):
    for budget, method in ((300_000, "hg-dqn"), (150_000, "dqn")):
        (tmp_path / f"{method}-s0-b{budget}.json").write_text(json.dumps(_run(method, 0, [True] * 120, 1)))
    (tmp_path / "dagger-s0.json").write_text(json.dumps({"method": "dagger", "seed": 0, "labels": [5], "success_rate": [1.0]}))
    out = rx.main(rx.RoomsArgs(seeds=2, budget=300_000, report=True, out=tmp_path), Console(file=open("/dev/null", "w")))
    assert [r["method"] for r in out["results"]] == ["hg-dqn"] and len(out["dagger"]) == 1
    assert (tmp_path / "table.md").read_text().startswith("| method |")
    assert not list(tmp_path.glob("*s1*"))  # seed 1 has no run: --report started none
    assert np.isclose(np.mean(out["results"][0]["success"]), 1.0)
