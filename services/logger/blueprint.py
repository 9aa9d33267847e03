"""The Rerun layout: the entities logged so far in, a blueprint assembled from view sections out.

A *section* is a service's contribution to the layout: a function ``panels(index) -> list[Panel]``
in ``services/<service>/view.py`` (the logger's config ``blueprint`` lists which, the system file
chooses them). It looks at what the recording holds through :class:`EntityIndex` and returns
views placed in named tabs. Every answer the index gives is noted, so the assembled layout has a
*signature*: it changes only when something a section looked at changed, and only then is the
blueprint re-sent. Sections name only entities the index holds, so a layout never points at
nothing.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

import rerun.blueprint as rrb

SIM_TIMELINE = "sim_time"
"""the timeline a recording opens on (simulation time)"""


@dataclass(frozen=True)
class Panel:
    """One part of a tab: a view or a container of views."""

    tab: str
    """tab title; panels of one tab are stacked in the order the sections give them"""
    part: rrb.View | rrb.Container


Section = Callable[["EntityIndex"], list[Panel]]


class EntityIndex:
    """Entity paths logged so far (no leading '/'), with the kind of what was logged at each."""

    def __init__(self) -> None:
        self.kinds: dict[str, str] = {}
        self._children: dict[str, set[str]] = {"": set()}
        self.changed = False
        self._asked: list[tuple] = []

    def add(self, path: str, kind: str) -> None:
        if path in self.kinds:
            return
        self.kinds[path] = kind
        self.changed = True
        parent = ""
        for part in path.split("/"):
            here = f"{parent}/{part}" if parent else part
            self._children.setdefault(parent, set()).add(part)
            self._children.setdefault(here, set())
            parent = here

    # -- the questions a section asks (each answer is part of the layout's signature)
    def children(self, path: str = "") -> list[str]:
        """Sorted names of what lies directly below ``path`` ("" for the root)."""
        out = sorted(self._children.get(path.strip("/"), ()))
        self._asked.append(("children", path, tuple(out)))
        return out

    def kind(self, path: str) -> str | None:
        """What was logged at ``path`` (``image``, ``depth``, ``scalar``, ``mesh``, ...), None if nothing."""
        out = self.kinds.get(path.strip("/"))
        self._asked.append(("kind", path, out))
        return out

    def has(self, path: str) -> bool:
        """Whether anything was logged at or below ``path``."""
        out = path.strip("/") in self._children
        self._asked.append(("has", path, out))
        return out

    def take_questions(self) -> tuple:
        out, self._asked = tuple(self._asked), []
        return out


@dataclass(frozen=True)
class Layout:
    blueprint: rrb.Blueprint
    signature: tuple
    leading: bool
    """whether the first section (the system's main view) has panels in it"""


def load_sections(names: tuple[str, ...]) -> list[Section]:
    """The ``panels`` functions of ``services.<name>.view`` for each name ("module:function" also works)."""
    out = []
    for name in names:
        module, _, attr = name.partition(":") if ":" in name else (f"services.{name}.view", "", "panels")
        try:
            out.append(getattr(importlib.import_module(module), attr))
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"blueprint section {name!r}: {module}:{attr} cannot be loaded ({exc})") from None
    return out


def build(index: EntityIndex, sections: list[Section]) -> Layout | None:
    """The layout of ``index`` from ``sections``; None while no section has anything to show."""
    tabs: dict[str, list] = {}
    index.take_questions()
    leading = False
    for i, section in enumerate(sections):
        panels = section(index)
        leading = leading or (i == 0 and bool(panels))
        for panel in panels:
            tabs.setdefault(panel.tab, []).append(panel.part)
    signature = index.take_questions()
    if not tabs:
        return None
    containers = [parts[0] if len(parts) == 1 else rrb.Vertical(*parts) for parts in tabs.values()]
    named = [_named(c, tab) for c, tab in zip(containers, tabs)]
    bp = rrb.Blueprint(
        rrb.Tabs(*named, active_tab=0),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=SIM_TIMELINE, state="collapsed"),
        auto_views=False,
    )
    return Layout(bp, signature, leading)


def _named(part, tab: str):
    """A tab's container carries the tab's title."""
    if isinstance(part, rrb.View):
        return rrb.Vertical(part, name=tab)
    part.name = tab
    return part
