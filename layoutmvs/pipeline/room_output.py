"""What the room solve writes: the layout range of a solved view.

:func:`solved_layout_range` renders a solved view's metric room (:mod:`layoutmvs.pipeline.room_solve`). The
fields it adds to a view's record (:data:`RECORD_ELEMENT_FIELDS`, :func:`add_record_fields`) are assembled
with the rest of the record in :mod:`layoutmvs.methods.record_builder` (re-exported here).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from layoutmvs.methods.record_builder import RECORD_ELEMENT_FIELDS, add_record_fields

__all__ = ["RECORD_ELEMENT_FIELDS", "add_record_fields", "solved_layout_range"]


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
    from layoutmvs.methods.record_builder import RANGE_STRIP_PIXELS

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
