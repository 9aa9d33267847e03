"""Perception's part of the Rerun layout: per perception instance, what it saw beside what the camera saw.

In: the entities a recording holds (``services.logger.blueprint.EntityIndex``). Out: one tab per
instance that published features: the camera's RGB image with the track box, the mask with the box,
the T-shirt's cloud in the camera worker's 3D scene, the ESF and VFH histograms, and the point counts
and per-stage timings.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from common.keys import Topic
from services.logger.blueprint import EntityIndex, Panel

_CAMERAS = Topic.CAMERA_PREFIX.split("/")[0]  # "camera"


def _camera_workers(index: EntityIndex) -> list[str]:
    return [inst for inst in index.children() if index.has(f"{inst}/{Topic.CAMERA_PREFIX}/rgb")]


def panels(index: EntityIndex) -> list[Panel]:
    out = []
    for inst in index.children():
        if not index.has(f"{inst}/{Topic.FEATURES}"):
            continue
        feats = f"/{inst}/{Topic.FEATURES}"
        images = []
        for sim in _camera_workers(index):
            origin = f"/{sim}/{Topic.CAMERA_PREFIX}"
            images.append(rrb.Spatial2DView(origin=origin, contents=[f"$origin/rgb", f"{feats}/box"],
                                            name=f"{sim} RGB and track box"))
        if index.has(f"{inst}/{Topic.MASK}"):
            images.append(rrb.Spatial2DView(origin=f"/{inst}", contents=[f"$origin/{Topic.MASK}", f"{feats}/box"],
                                            name=f"{inst} mask"))
        scene = [f"+ /{inst}/{Topic.CLOUD}"]
        for sim in _camera_workers(index):
            scene += [f"+ /{sim}/{Topic.SCENE}/**", f"+ /{sim}/{Topic.TF}/**", f"+ /{sim}/{_CAMERAS}/**"]
            # the depth image as a cloud would hide the T-shirt's (entity filters take no inner wildcard)
            scene += [f"- /{sim}/{_CAMERAS}/{cam}/depth" for cam in index.children(f"{sim}/{_CAMERAS}")]
        cloud = rrb.Spatial3DView(origin="/", contents=scene, name=f"{inst}: T-shirt cloud")
        charts = [rrb.BarChartView(origin=f"{feats}/{name}", name=title)
                  for name, title in (("esf", "ESF (640 bins)"), ("vfh", "VFH (308 bins)")) if index.has(f"{inst}/{Topic.FEATURES}/{name}")]
        plots = [rrb.TimeSeriesView(origin=f"{feats}/{name}", name=title)
                 for name, title in (("points", "cloud points"), ("timings_ms", "stage timings, ms"))
                 if index.has(f"{inst}/{Topic.FEATURES}/{name}")]
        left = rrb.Vertical(rrb.Horizontal(*images), cloud, row_shares=[1, 2]) if images else cloud
        right = rrb.Vertical(*charts, *plots) if charts or plots else None
        layout = rrb.Horizontal(left, right, column_shares=[3, 2]) if right else left
        out.append(Panel(tab=f"{inst}: perception", part=layout))
    return out
