"""What the room solve writes: the new fields of a view's record and the layout range of a solved view.

:func:`add_record_fields` gives a record (``views/<id>.json``, a
:class:`~layoutmvs.formats.record_types.ViewRecord`) with :data:`RECORD_ELEMENT_FIELDS` on every element;
:func:`solved_layout_range` renders a solved view's metric room
(:mod:`layoutmvs.pipeline.room_solve`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from layoutmvs.formats.record_types import ViewRecord

__all__ = ["RECORD_ELEMENT_FIELDS", "add_record_fields", "solved_layout_range"]

#: What the room solve adds to each element of a view's record (``views/<id>.json``).
RECORD_ELEMENT_FIELDS = ("prior_distance", "measured_distance", "views_used", "sharpness", "moved", "room_plane")


def add_record_fields(record: ViewRecord, estimate: Any, layout: Any) -> ViewRecord:
    """``record`` with :data:`RECORD_ELEMENT_FIELDS` in each element's ``extra`` (a new record).

    From the room solve's ``info["room_solve"]`` (moved out of ``method_info``, which keeps
    ``{"applied": true}``); for a view the room solve did not change (off, or a group without evidence):
    the prior is the 2D layout at the view's camera height, the measured distance its own, the views used
    itself where the method measured the element, no sharpness, not moved, no room plane.
    """
    from layoutmvs.layout.lift import layout_element_planes

    method_info = dict(record.method_info)
    info = method_info.pop("room_solve", None)
    if info is not None:
        method_info["room_solve"] = {"applied": True}  # written last, as the key moved
        added = [{k: extra[k] for k in RECORD_ELEMENT_FIELDS} for extra in info["elements"]]
    else:
        h = float(estimate.planes[1, 3])
        prior = layout_element_planes(layout, h)[:, 3]
        added = [
            {
                "prior_distance": round(float(prior[e]), 6),
                "measured_distance": round(float(estimate.planes[e, 3]), 6),
                "views_used": [record.pano_id] if bool(estimate.measured[e]) else [],
                "sharpness": None,
                "moved": False,
                "room_plane": None,
            }
            for e in range(len(record.elements))
        ]
    elements = tuple(
        dataclasses.replace(el, extra={**el.extra, **more}) for el, more in zip(record.elements, added, strict=True)
    )
    return dataclasses.replace(record, elements=elements, method_info=method_info)


def solved_layout_range(estimate: Any, T_world_cam: Any, size: tuple[int, int]) -> Any:
    """The layout range ``(H, W)`` float64 (m) of a view the room solve measured, ``None`` otherwise.

    With ``render_room`` the view's range map is its metric room ray cast: the polygon of its solved walls
    (consecutive walls' intersections, as its record's ``floor_polygon``) between the solved floor and
    ceiling, so that the pixels follow the walls where the solve moved them (the 2D layout's element map
    keeps each wall's pixels where the layout put the wall). ``None`` too when the walls make no simple
    polygon around the camera (the caller renders the 2D layout's element map instead).
    """
    import torch

    from layoutmvs.layout.lift import metric_layout_from_distances
    from layoutmvs.layout.room_layout import room_layout_range
    from layoutmvs.methods.records import RANGE_STRIP_PIXELS

    info = estimate.info.get("room_solve")
    if not isinstance(info, dict) or not info.get("render_room"):
        return None
    planes = estimate.planes
    T = np.asarray(T_world_cam, dtype=np.float64)
    try:
        room = metric_layout_from_distances(planes[:, :3], planes[:, 3])
    except ValueError:
        return None
    poly = room.polygon_xy @ T[:2, :2].T + T[:2, 3]
    floor_z, ceiling_z = float(T[2, 3] - planes[1, 3]), float(T[2, 3] + planes[0, 3])
    H, W = int(size[0]), int(size[1])
    out = torch.zeros(H, W, dtype=torch.float64)
    step = max(1, RANGE_STRIP_PIXELS // W)
    try:
        for r0 in range(0, H, step):
            r1 = min(H, r0 + step)
            out[r0:r1], _ = room_layout_range(poly, floor_z, ceiling_z, T, H, W, rows=(r0, r1))
    except ValueError:
        return None
    return out
