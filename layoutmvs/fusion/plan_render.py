"""Room mode's views rendered from the storey plan (docs/design.md's "Storey plan", "Faithfulness").

:func:`~layoutmvs.fusion.fuse.fuse_records` in room mode renders each view from its room in
``scene_layout.json``: the union of the room's fused per-view floor polygons. That union holds every stretch of
floor any one view saw, through doorways and passages too, so the room reaches into its neighbours and a view
rendered from it sees walls further away than they are (measured on three synthetic storeys: the fused depth RMSE
0.092 / 0.187 / 0.213 m against 0.094 / 0.113 / 0.183 m per view). The storey plan
(:func:`~layoutmvs.fusion.plan.build_plan`) cuts the rooms back to the walls they share and merges open-plan
spaces, so the room the user takes away is the plan's; :func:`render_from_plan` renders each room-mode view from
it instead:

* the view's plan room is the one whose ``views`` list it (every view is in at most one);
* its layout range is that room's polygon with the room's ``floor_z`` / ``ceiling_z`` (the plan's), seen from the
  view's camera (:func:`~layoutmvs.layout.room_layout.room_layout_range`), and the record takes the room's polygon
  (``polygon_source`` ``"fusion"``), heights and camera height, and ``fusion.plan_room`` (the room's id);
* a view in no plan room (its room fell below the plan's sliver), or whose camera is outside its plan room (the
  partition gave that floor to a neighbour), keeps what ``fuse_records`` rendered (``fusion.plan_room`` ``None``).

Elements mode is left as it is: its views keep their own layouts with the fused planes.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from layoutmvs.formats.plan import StoreyPlan

if TYPE_CHECKING:
    from .fuse import FusionResult

__all__ = ["render_from_plan"]


def render_from_plan(result: FusionResult, plan: StoreyPlan) -> FusionResult:
    """``result`` with its room-mode views rendered from their plan rooms (module docstring); a new result, the
    scene unchanged; elements mode is returned as it is."""
    # lazy: fuse imports this module (inside fuse_reconstruction)
    from .fuse import FusionResult
    from .room_render import LayoutRanges, render_in_room

    if result.scene.get("settings", {}).get("mode") != "room":
        return result
    room_of = {v: room for room in plan.rooms for v in room.views}
    records, ranges = [], []
    for i, rec in enumerate(result.records):
        room = room_of.get(rec.pano_id)
        fusion = dict(rec.fusion or {})
        if room is not None:
            done = render_in_room(
                rec,
                np.asarray(room.polygon, dtype=np.float64),
                float(room.floor_z),
                float(room.ceiling_z),
                np.asarray(rec.T_world_cam, dtype=np.float64),
                rec.image_size,
                {**fusion, "room_render": True, "plan_room": room.id},
            )
            if done is not None:
                records.append(done[0])
                ranges.append(done[1])
                continue
            # the camera is outside its plan room: keep fuse_records' rendering
        records.append(replace(rec, fusion={**fusion, "plan_room": None}))
        ranges.append(result.layout_ranges.maker(i))
    return FusionResult(records, LayoutRanges(ranges), result.scene)
