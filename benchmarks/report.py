"""A benchmark's figures as rows of the table that ``python -m benchmarks`` prints (``benchmarks/__main__.py``).

At the end of its run each benchmark script builds one ``Row`` per figure that has a goal or a baseline measured in
the same run, from the values it has just printed, and calls ``emit``:

    import report                # benchmarks/ is sys.path[0] when a script runs as ``python benchmarks/NAME.py``

    report.emit("transport", [report.Row("query round trip (median), Service inline handler vs a raw queryable, us",
                                         "448 us", "318 us", "1.41x", "<= 1.5", True)])

Run on its own, a script's ``emit`` does nothing. The table runner names a file in ``VALET_BENCH_ROWS``; ``emit``
appends the rows to it as JSON lines, and ``read`` gives them back.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

ROWS_ENV = "VALET_BENCH_ROWS"
"""the environment variable naming the file that ``emit`` appends to"""


@dataclass(frozen=True)
class Row:
    """One figure, every field already formatted as the script prints it (medians with their [min, max] or (min-max)
    ranges where the script has them)."""

    figure: str
    """what is measured, with its unit: "pub/sub 64 B, msgs/s\""""
    ours: str
    baseline: str
    """the baseline's value in the same run; "" where there is none"""
    ratio: str
    """as the script states it: ours / baseline in the figure's unit, or "N x faster" (baseline time / ours); "" where
    there is none"""
    goal: str
    """"" where there is none"""
    met: bool | None
    """whether the goal is met: by the script's own verdict where it prints one, else by every round's value; None where
    there is no goal"""


def ratio(ours: float, baseline: float) -> str:
    """ours / baseline to three significant digits, for a script that prints both values but no ratio: "0.0631x"."""
    return f"{ours / baseline:.3g}x"


def emit(bench: str, rows: list[Row]) -> None:
    """Append ``rows`` of benchmark ``bench`` as JSON lines to the file ``VALET_BENCH_ROWS`` names; without it, nothing."""
    path = os.environ.get(ROWS_ENV)
    if not path:
        return
    lines = [json.dumps({"bench": bench, **asdict(row), "met": None if row.met is None else bool(row.met)}) + "\n"
             for row in rows]  # a verdict may come as numpy's bool, which json does not take
    with open(path, "a", encoding="utf-8") as f:
        f.writelines(lines)


def read(path: Path) -> list[tuple[str, Row]]:
    """The (bench, row) pairs that ``emit`` appended to ``path``, in order; none when the file does not exist."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        fields = json.loads(line)
        out.append((fields.pop("bench"), Row(**fields)))
    return out
