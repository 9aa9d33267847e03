"""The estimator's part of the Rerun layout: per estimator instance, the cloth state it inferred beside the truth.

In: the entities a recording holds (``services.logger.blueprint.EntityIndex``); the estimator's states lie under
``<estimator>/cloth_state/<source>`` (``services.logger.rerun_view``). Out: one tab per estimator instance that
published a cloth state and, per camera worker it read (``source``), one plot per topology with the estimate and
that worker's true coordinates together (every worker's that has the topology when the source streamed none), the
pose mapping's variance, the latent point's path in 3-D and 2-D, and for a marker estimate the estimated and true
markers in the worker's scene.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from common.keys import Topic
from services.logger.blueprint import EntityIndex, Panel

_OWN = ("variance", "latent", "latent_2d", "markers")
"""what lies beside the topology plots under ``<estimator>/cloth_state/<source>``"""


def _truth(index: EntityIndex, source: str, topology: str) -> list[str]:
    """Instances whose ``topology/<topology>`` the estimate of ``source`` is drawn against."""
    if index.has(f"{source}/{Topic.TOPOLOGY}/{topology}"):
        return [source]
    return [i for i in index.children() if index.has(f"{i}/{Topic.TOPOLOGY}/{topology}")]


def _source_views(index: EntityIndex, inst: str, source: str) -> rrb.Container | rrb.View | None:
    base = f"{inst}/{Topic.CLOTH_STATE}/{source}"
    plots = []
    for t in index.children(base):
        if t in _OWN or index.kind(f"{base}/{t}") != "scalars":
            continue
        truth = [f"+ /{sim}/{Topic.TOPOLOGY}/{t}" for sim in _truth(index, source, t)]
        plots.append(rrb.TimeSeriesView(origin=f"/{base}/{t}", contents=["+ $origin", *truth],
                                        name=f"{source} {t}: estimate" + (" and truth" if truth else "")))
    if index.has(f"{base}/variance"):
        plots.append(rrb.TimeSeriesView(origin=f"/{base}/variance", name=f"{source}: pose variance (normalised)"))
    spatial = []
    if index.kind(f"{base}/markers") == "points":
        scene = [f"+ /{base}/markers"]  # the source's markers, frames and shapes: those it streamed
        scene += [f"+ /{source}/{what}" for what in (Topic.MARKERS, f"{Topic.TF}/**", f"{Topic.SCENE}/**")
                  if index.has(f"{source}/{what.removesuffix('/**')}")]
        spatial.append(rrb.Spatial3DView(origin="/", contents=scene, name=f"{source}: estimated and true markers"))
    if index.has(f"{base}/latent"):
        spatial.append(rrb.Spatial3DView(origin=f"/{base}/latent", contents="$origin/**",
                                         name=f"{source}: latent path, dims 1-3"))
    if index.has(f"{base}/latent_2d"):
        spatial.append(rrb.Spatial2DView(origin=f"/{base}/latent_2d", contents="$origin/**",
                                         name=f"{source}: latent path, dims 1-2"))
    left = rrb.Grid(*plots, grid_columns=2) if plots else None
    right = rrb.Vertical(*spatial) if spatial else None
    if left and right:
        return rrb.Horizontal(left, right, column_shares=[3, 2])
    return left or right


def panels(index: EntityIndex) -> list[Panel]:
    out = []
    for inst in index.children():
        if not index.has(f"{inst}/{Topic.CLOTH_STATE}"):
            continue
        parts = [p for p in (_source_views(index, inst, s) for s in index.children(f"{inst}/{Topic.CLOTH_STATE}")) if p]
        if parts:
            out.append(Panel(tab=f"{inst}: cloth state", part=parts[0] if len(parts) == 1 else rrb.Vertical(*parts)))
    return out
