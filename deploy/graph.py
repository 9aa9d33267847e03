"""The system graph (``deploy/graph.toml``) as data: the one registry of services, read by the CLI and the graph test.

Each ``[services.<name>]`` table names the service's class (``module:Class``; the class names its
config dataclass) and lists its inputs, outputs, queryables, the queries it sends (``calls``:
``<service>/<queryable>``, through worker pools) and its parameters (its config fields, all of
them). ``[commands.<name>]`` tables name the user commands that are not services (``entry``:
``module:function`` taking argv) and what they call.
"""

from __future__ import annotations

import importlib
import tomllib
from functools import lru_cache
from importlib import resources
from typing import Any


@lru_cache(maxsize=1)
def graph() -> dict[str, Any]:
    """The parsed graph file."""
    return tomllib.loads((resources.files("deploy") / "graph.toml").read_text())


def load(ref: str) -> Any:
    """``module:name`` -> the object."""
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


def services() -> dict[str, dict[str, Any]]:
    return dict(graph().get("services", {}))


def commands() -> dict[str, dict[str, Any]]:
    return dict(graph().get("commands", {}))


def service_class(name: str) -> type:
    """The Service subclass registered as ``name``; KeyError for an unknown one."""
    return load(services()[name]["class"])
