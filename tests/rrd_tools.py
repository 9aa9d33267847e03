"""Reading back a written .rrd for tests: its entities, timelines, component columns and layout."""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from pathlib import Path

from rerun.chunk import RrdReader


@dataclass
class Recording:
    rows: collections.Counter = field(default_factory=collections.Counter)
    """entity path -> rows logged"""
    columns: dict[str, set[str]] = field(default_factory=lambda: collections.defaultdict(set))
    """entity path -> component and timeline columns seen"""
    times: dict[str, dict[str, list]] = field(default_factory=lambda: collections.defaultdict(lambda: collections.defaultdict(list)))
    """entity path -> timeline -> values (numpy datetime64 / timedelta64)"""
    values: dict[str, dict[str, list]] = field(default_factory=lambda: collections.defaultdict(lambda: collections.defaultdict(list)))
    """entity path -> column -> row values (python objects)"""
    origins: list[str] = field(default_factory=list)
    """every view's space origin in the layout"""
    queries: list[tuple[str, str]] = field(default_factory=list)
    """(view origin, content expression) of every view"""
    names: list[str] = field(default_factory=list)
    """display names of the layout's views and containers"""
    timeline: list[str] = field(default_factory=list)
    """the time panel's timeline(s)"""


TIMELINES = ("log_time", "sim_time", "low_level_samples")


def read(path: Path, *, values: tuple[str, ...] = ()) -> Recording:
    """The recording at ``path``; ``values``: columns whose row values to keep (e.g. "EncodedDepthImage:blob")."""
    out = Recording()
    reader = RrdReader(str(path))
    for chunk in reader.stream(store=reader.recordings()[0]):
        rb = chunk.to_record_batch()
        out.rows[chunk.entity_path] += chunk.num_rows
        for f in rb.schema:
            out.columns[chunk.entity_path].add(f.name)
            if f.name in TIMELINES:
                out.times[chunk.entity_path][f.name] += rb.column(f.name).to_numpy(zero_copy_only=False).tolist()
            if f.name in values:
                out.values[chunk.entity_path][f.name] += rb.column(f.name).to_pylist()
    views: dict[str, str] = {}
    contents: dict[str, list[str]] = {}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            rb = chunk.to_record_batch()
            cols = {f.name for f in rb.schema}
            path = chunk.entity_path
            if "ViewBlueprint:space_origin" in cols:
                views[path] = rb.column("ViewBlueprint:space_origin").to_pylist()[-1][0]
            if "ViewContents:query" in cols:
                contents[path.rsplit("/ViewContents", 1)[0]] = rb.column("ViewContents:query").to_pylist()[-1]
            for name_col in ("ViewBlueprint:display_name", "ContainerBlueprint:display_name"):
                if name_col in cols:
                    out.names.append(rb.column(name_col).to_pylist()[-1][0])
            if "TimePanelBlueprint:timeline" in cols:
                out.timeline.append(rb.column("TimePanelBlueprint:timeline").to_pylist()[-1][0])
    out.origins = sorted(set(views.values()))
    out.queries = sorted({(views[v], q) for v, qs in contents.items() if v in views for q in qs})
    return out


def blob(row) -> bytes:
    """The bytes of one row of a blob column (a list holding one blob, as pyarrow gives it)."""
    value = row[0] if isinstance(row, list) and row and isinstance(row[0], (list, bytes)) else row
    return bytes(value)


def unresolved(rec: Recording) -> list[str]:
    """Layout references (view origins, '+' content rules) that match no entity of the recording."""
    entities = set(rec.rows)
    prefixes = {"/".join(e.split("/")[:i]) or "/" for e in entities for i in range(1, e.count("/") + 2)}
    missing = [o for o in rec.origins if o not in prefixes]
    for origin, q in rec.queries:
        q = q.strip()
        if q.startswith("-"):
            continue
        path = q.lstrip("+ ").replace("$origin", origin).removesuffix("/**")
        path = "/" + path.strip("/")
        if path not in prefixes:
            missing.append(q + f" (origin {origin})")
    return missing
