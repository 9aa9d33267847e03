"""What every MuJoCo world shares: warning counters, the divergence check, reward-term dispatch, frozen mappings.

A world's reward is a weights dataclass (one float field per term) and one ``_reward_<term>(ctx)``
method per field (MuJoCo Playground's shape): :func:`check_reward_terms` holds the two against
each other when the world class is defined, and :func:`weighted_rewards` evaluates them.

MuJoCo's own warnings (``mju_warning``: "Nan, Inf or huge value in QVEL ...") go to Python logging
instead of MuJoCo's default handler, which appends them to ``MUJOCO_LOG.TXT`` in the working
directory of whatever process runs the world; the counters in ``MjData.warning`` are unchanged.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

import mujoco
import numpy as np

log = logging.getLogger("valet.mujoco")


def _log_warning(message: str) -> None:
    log.info("mujoco: %s", message.strip())


mujoco.set_mju_user_warning(_log_warning)

WARNINGS = tuple(mujoco.mjtWarning(i).name for i in range(int(mujoco.mjtWarning.mjNWARNING)))
"""MuJoCo's warning names, in the order of ``MjData.warning``"""


def frozen(d: Mapping[str, Any]) -> Mapping[str, Any]:
    """A read-only copy of a mapping (State.obs, rewards, info)."""
    return MappingProxyType(dict(d))


def warning_counts(d: mujoco.MjData) -> np.ndarray:
    """A copy of the warning counters (``d.warning.number`` is one array view; iterating ``d.warning``
    builds a wrapper per warning: 73 us a pass against 0.5 us, benchmarks/sample_path.py)."""
    return d.warning.number.copy()


def warnings_dict(d: mujoco.MjData) -> Mapping[str, int]:
    return frozen(dict(zip(WARNINGS, d.warning.number.tolist())))


def clear_warnings(d: mujoco.MjData) -> None:
    d.warning.number[:] = 0
    d.warning.lastinfo[:] = 0


def divergence(d: mujoco.MjData, before: np.ndarray) -> str:
    """Why the simulation diverged since the counters were ``before`` (a MuJoCo warning that grew, or a
    non-finite qpos/qvel/qacc), or "" when it is fine. Checked once a control step: warnings are
    counters and a blow-up leaves non-finite state, so nothing is missed between checks."""
    grew = np.flatnonzero(d.warning.number > before)
    if len(grew):
        return WARNINGS[grew[0]]
    for field in ("qpos", "qvel", "qacc"):
        if not np.isfinite(getattr(d, field)).all():
            return f"non-finite {field}"
    return ""


class InitialStates:
    """Settled start states of a world, by a key of the params they depend on; the `size` most recently used are
    kept (settling costs a world's reset far more than copying one). The cached MjData is never stepped: a reset
    copies it."""

    def __init__(self, size: int = 16) -> None:
        self.size = size
        self._states: collections.OrderedDict[tuple, mujoco.MjData] = collections.OrderedDict()

    def get(self, key: tuple, build: Callable[[], mujoco.MjData]) -> mujoco.MjData:
        """The state of `key`, built by `build()` (and kept) the first time it is asked for."""
        d = self._states.get(key)
        if d is not None:
            self._states.move_to_end(key)
            return d
        d = self._states[key] = build()
        while len(self._states) > self.size:
            self._states.popitem(last=False)
        return d


def check_reward_terms(world_cls: type, weights_cls: type) -> None:
    """TypeError unless every field of ``weights_cls`` has a ``_reward_<name>`` method on ``world_cls`` and back."""
    fields = {f.name for f in dataclasses.fields(weights_cls)}
    methods = {n.removeprefix("_reward_") for n in dir(world_cls) if n.startswith("_reward_")}
    if fields != methods:
        raise TypeError(f"{world_cls.__name__}: reward weights {sorted(fields)} != _reward_* methods {sorted(methods)}")


def weighted_rewards(world: Any, weights: Any, ctx: Any) -> tuple[float, dict[str, float]]:
    """(sum of weight x term, {term: unweighted value}) over the fields of ``weights``."""
    terms: dict[str, float] = {}
    total = 0.0
    for f in dataclasses.fields(weights):
        value = float(getattr(world, f"_reward_{f.name}")(ctx))
        terms[f.name] = value
        total += getattr(weights, f.name) * value
    return total, terms


def zero_rewards(weights: Any) -> dict[str, float]:
    """Every term at 0 (the state after reset)."""
    return {f.name: 0.0 for f in dataclasses.fields(weights)}
