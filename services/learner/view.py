"""The learner's part of the Rerun layout: per learner instance, its learning curves beside the workers' scenes.

In: the entities a recording holds (``services.logger.blueprint.EntityIndex``); a run's progress lies under
``<learner>/progress/<run>`` (``services.logger.rerun_view``). Out: one tab per learner that published progress,
with the 3D scene of every worker that streamed one (the learned policy's rendered rollout) on the left and, per
run, the best reward by iteration (a bar chart, shown on any timeline) and the reward plots on the ``rollouts``
timeline on the right.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from common.keys import Topic
from services.logger.blueprint import EntityIndex, Panel


def panels(index: EntityIndex) -> list[Panel]:
    out = []
    # as the simulator's tab draws a worker (its depth image stays out: as a cloud it hides the scene)
    scenes = [rrb.Spatial3DView(origin="/", contents=[f"+ /{sim}/**", f"- /{sim}/{Topic.CAMERA_PREFIX}/depth"],
                                name=f"{sim}: scene")
              for sim in index.children() if index.has(f"{sim}/{Topic.SCENE}")]
    for inst in index.children():
        base = f"{inst}/{Topic.PROGRESS}"
        if not index.has(base):
            continue
        curves = []
        for run in index.children(base):
            if index.kind(f"{base}/{run}/curve") == "barchart":
                curves.append(rrb.BarChartView(origin=f"/{base}/{run}/curve", name=f"{run}: best reward by iteration"))
            if index.has(f"{base}/{run}/reward"):
                curves.append(rrb.TimeSeriesView(origin=f"/{base}/{run}/reward",
                                                 name=f"{run}: rewards against rollouts (timeline 'rollouts')"))
        if not curves:
            continue
        right = rrb.Vertical(*curves)
        part = rrb.Horizontal(*scenes, right, column_shares=[3] * len(scenes) + [2]) if scenes else right
        out.append(Panel(tab=f"{inst}: learning", part=part))
    return out
