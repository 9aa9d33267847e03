"""The experiments' tables and figures from results (the commands' rollouts are the integration tests' subject)."""

from __future__ import annotations

import io

import numpy as np
from rich.console import Console

from services.learner import experiments


def _text(fn, result) -> str:
    buf = io.StringIO()
    fn(result, Console(file=buf, width=400))
    return buf.getvalue()


def test_reconstruction_ranks_a_curved_manifold_and_writes_its_figure(tmp_path):
    # four "postures": one curve in 14-D (a 1-D manifold, bent), each shifted a little
    t = np.linspace(0.0, 1.0, 66)[:, None]
    rng = np.random.default_rng(0)
    A, B = rng.standard_normal((1, 14)), rng.standard_normal((1, 14))
    demos = {p: np.sin(3 * t + 0.2 * k) @ A + np.cos(3 * t + 0.1 * k) @ B for k, p in enumerate((65.0, 70.0, 75.0, 80.0))}
    result = experiments.reconstruction_table(demos, (1,))
    row = result["held_out"]["75"]
    assert row["gplvm/1"]["rms_rad"] < 0.5 * row["pca/1"]["rms_rad"]  # the bent curve defeats a line
    assert row["bgplvm/1"]["rms_rad"] < 0.5 * row["pca/1"]["rms_rad"]
    text = _text(experiments.print_reconstruction, result)
    assert "| 75 deg |" in text and "| mean |" in text and "BGPLVM 1-D" in text
    png = tmp_path / "r.png"
    experiments.plot_reconstruction(result, png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _history(best):
    return [{"iteration": i + 1, "rollouts": 50 * (i + 1), "best_so_far": b} for i, b in enumerate(best)]


def test_curves_table_counts_the_rollouts_to_the_target(tmp_path):
    result = {"budget": 150, "seeds": [0, 1], "target_reward": -1.0, "target_posture_deg": 75.0,
              "demo_postures_deg": [65.0, 70.0, 80.0], "population": 50, "elites": 5,
              "spaces": {"joint": [{"seed": s, "dims": 14, "parameters": 714, "initial_reward": -8.7,
                                    "history": _history([-5, -3, -2])} for s in (0, 1)],
                         "bgplvm": [{"seed": 0, "dims": 2, "parameters": 102, "initial_reward": -8.5, "history": _history([-3, -0.9, -0.5])},
                                    {"seed": 1, "dims": 2, "parameters": 102, "initial_reward": -8.5, "history": _history([-0.8, -0.6, -0.4])}]},
              "success": {"bgplvm": {"75": {"success": True}}, "joint": {"75": {"success": False, "success/collar": 1.0}}}}
    assert experiments.rollouts_to_reach(result["spaces"]["bgplvm"][0]["history"], -1.0) == 100
    assert experiments.rollouts_to_reach(result["spaces"]["joint"][0]["history"], -1.0) is None
    text = _text(experiments.print_curves, result)
    assert "| bgplvm | 2 | 102 | -8.50 | -0.450 (-0.500 to -0.400) | 75 (50 to 100) |" in text
    assert "not reached by any seed within 150" in text
    assert "| bgplvm | dressed |" in text and "not dressed (collar on)" in text
    png = tmp_path / "c.png"
    experiments.plot_curves(result, png)
    assert png.stat().st_size > 1000
