"""The logger's part of the Rerun layout: every service's status counters, in a tab of their own.

In: the entities a recording holds. Out: one plot per service instance that published a Status.
Status is stamped with the wall clock, so these plots fill on the ``log_time`` timeline.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from common.keys import Topic
from services.logger.blueprint import EntityIndex, Panel


def panels(index: EntityIndex) -> list[Panel]:
    plots = [rrb.TimeSeriesView(origin=f"/{inst}/{Topic.STATUS}", name=f"{inst} status (log_time)")
             for inst in index.children() if index.has(f"{inst}/{Topic.STATUS}")]
    return [Panel(tab="service status", part=rrb.Grid(*plots))] if plots else []
