"""``valet learner reconstruction|curves|rooms|rl`` (the seeds' experiments) and ``valet train`` (a run on a live learner)."""

from __future__ import annotations

import sys

from services.learner import experiments


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    return experiments.main(argv)


def train_main(argv: list[str] | None = None) -> int:
    from services.learner.train_cli import main as train

    return train(list(sys.argv[1:] if argv is None else argv))
