"""The gait's part of the Rerun layout: a walk's plan beside the walking robot and what it measured.

In: the entities a recording holds (``services.logger.blueprint.EntityIndex``); a plan lies under
``<gait>/planned`` (footsteps, the CoM's path, the reference ZMP's path, and the ``zmp/x``, ``zmp/y``,
``com/x``, ... plots), a walking worker's measured ZMP and CoM under ``<worker>/zmp`` and ``<worker>/com``
(``services.logger.rerun_view``). Out: one tab per gait instance that planned: the 3D scene of every worker that
streamed a walk (its robot, soles' forces, CoM and ZMP points) with the plan drawn in it, and plots of the
reference, planned and measured ZMP and of the planned and measured CoM.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from common.keys import Topic
from services.logger.blueprint import EntityIndex, Panel


_EYE = rrb.EyeControls3D(position=[0.45, -1.5, 0.6], look_target=[0.5, 0.0, 0.05], eye_up=[0.0, 0.0, 1.0])
"""beside the default walk (1 m along +x from the origin), a little above it"""


def panels(index: EntityIndex) -> list[Panel]:
    walkers = [sim for sim in index.children() if index.has(f"{sim}/{Topic.ZMP}") or index.has(f"{sim}/{Topic.COM}")]
    out = []
    for inst in index.children():
        base = f"{inst}/{Topic.PLANNED}"
        if not index.has(base):
            continue
        scene = rrb.Spatial3DView(origin="/", contents=[f"+ /{base}/footsteps", f"+ /{base}/com", f"+ /{base}/zmp_ref",
                                                        *(f"+ /{w}/**" for w in walkers)], name=f"{inst}: walk",
                                  eye_controls=_EYE)
        plots = []
        for what, axes, unit in ((Topic.ZMP, "xy", "ZMP"), (Topic.COM, "xyz", "CoM")):
            for a in axes:
                contents = [f"/{base}/{what}/{a}"] + [f"/{w}/{what}/{a}" for w in walkers if index.has(f"{w}/{what}/{a}")]
                if index.has(f"{base}/{what}/{a}"):
                    plots.append(rrb.TimeSeriesView(origin="/", contents=contents, name=f"{unit} {a}, m (plan and measured)"))
        part = rrb.Horizontal(scene, rrb.Grid(*plots, grid_columns=1 if len(plots) < 4 else 2), column_shares=[3, 2]) \
            if plots else scene
        out.append(Panel(tab=f"{inst}: walk", part=part))
    return out
