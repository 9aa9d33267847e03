"""The simulator's part of the Rerun layout: one tab per rollout worker that streamed a scene.

In: the entities a recording holds (``services.logger.blueprint.EntityIndex``). Out: per worker
instance, the 3D scene (shapes, frames, markers, the camera's frustum with its image), the camera's
RGB and depth side by side, one plot per topology (its three coordinates by name), the reward
terms and the joint positions.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from common.keys import Topic
from services.logger.blueprint import EntityIndex, Panel

_CAMERAS = Topic.CAMERA_RGB.split("/")[0]  # "camera"


def _camera_views(index: EntityIndex, inst: str) -> list[rrb.View]:
    views = []
    for cam in index.children(f"{inst}/{_CAMERAS}"):
        origin = f"/{inst}/{_CAMERAS}/{cam}"
        for leaf, what in (("rgb", "RGB"), ("depth", "depth")):
            if index.kind(f"{origin}/{leaf}") in ("image", "depth"):
                views.append(rrb.Spatial2DView(origin=origin, contents=f"$origin/{leaf}", name=f"{cam} {what}"))
    return views


def _plots(index: EntityIndex, inst: str) -> list[rrb.View]:
    plots = [rrb.TimeSeriesView(origin=f"/{inst}/{Topic.TOPOLOGY}/{t}", name=f"topology: {t}")
             for t in index.children(f"{inst}/{Topic.TOPOLOGY}")]
    if index.has(f"{inst}/{Topic.REWARD}"):
        plots.append(rrb.TimeSeriesView(origin=f"/{inst}/{Topic.REWARD}", name="reward (total and terms)"))
    if index.has(f"{inst}/{Topic.JOINTS}"):
        plots.append(rrb.TimeSeriesView(origin=f"/{inst}/{Topic.JOINTS}", name="joint positions, rad"))
    return plots


def panels(index: EntityIndex) -> list[Panel]:
    out = []
    for inst in index.children():
        if not index.has(f"{inst}/{Topic.SCENE}") and not index.has(f"{inst}/{_CAMERAS}"):
            continue
        # the depth image stays out of the 3D view: as a cloud it hides the scene it was taken of
        # origin "/": the view's frame is the root of the instance's frame tree (its "world")
        hidden = [f"- /{inst}/{_CAMERAS}/{cam}/depth" for cam in index.children(f"{inst}/{_CAMERAS}")]
        scene = rrb.Spatial3DView(origin="/", contents=[f"+ /{inst}/**", *hidden], name=f"{inst}: scene")
        cameras = _camera_views(index, inst)
        plots = _plots(index, inst)
        right = []
        if cameras:
            right.append(rrb.Horizontal(*cameras))
        if plots:
            right.append(rrb.Grid(*plots, grid_columns=2))
        layout = rrb.Horizontal(scene, rrb.Vertical(*right, row_shares=[2, 3] if len(right) == 2 else None),
                                column_shares=[3, 2]) if right else scene
        world = "walking" if index.has(f"{inst}/{Topic.ZMP}") else "dressing"
        out.append(Panel(tab=f"{inst}: {world} scene", part=layout))
    return out
