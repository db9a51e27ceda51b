"""Room mode's rendering of a view in a room, and the per-view layout ranges rendered when read.

Used by :func:`~layoutmvs.fusion.fuse.fuse_records` (stage 6, the fused rooms) and
:func:`~layoutmvs.fusion.plan_render.render_from_plan` (the plan rooms).
See docs/design.md, "Storey plan (`fused/plan.json`)".
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any, overload

import numpy as np

from layoutmvs.formats.record_types import ViewRecord

__all__ = ["LayoutRanges", "render_in_room", "elements_range"]


class LayoutRanges(Sequence[np.ndarray]):
    """Per view, its ``(H, W)`` float64 layout range (m), rendered when it is read.

    Each item is rendered anew on each access and not kept: a storey's ranges at full size are hundreds of MB,
    and the writer needs each once. So a range that is never read (room mode's fused-room rendering of a view
    the plan renders again, :func:`~layoutmvs.fusion.plan_render.render_from_plan`) is never rendered.
    """

    def __init__(self, makers: Sequence[Callable[[], np.ndarray]]) -> None:
        self._makers = list(makers)

    def __len__(self) -> int:
        return len(self._makers)

    @overload
    def __getitem__(self, i: int) -> np.ndarray: ...

    @overload
    def __getitem__(self, i: slice) -> list[np.ndarray]: ...

    def __getitem__(self, i: int | slice) -> np.ndarray | list[np.ndarray]:
        if isinstance(i, slice):
            return [m() for m in self._makers[i]]
        return self._makers[i]()

    def maker(self, i: int) -> Callable[[], np.ndarray]:
        """What renders view ``i``'s range (for a new :class:`LayoutRanges` that keeps some views' ranges)."""
        return self._makers[i]


def render_in_room(
    rec: ViewRecord,
    polygon: np.ndarray,
    floor_z: float,
    ceiling_z: float,
    T_world_cam: np.ndarray,
    size: tuple[int, int],
    fusion: Mapping[str, Any],
) -> tuple[ViewRecord, Callable[[], np.ndarray]] | None:
    """``rec`` seen in the room ``polygon`` ``(N, 2)`` between ``floor_z`` and ``ceiling_z``: the record with the
    room's floor polygon, heights and camera height and ``fusion``, and what renders its layout range ``(H, W)`` at
    ``size``; ``None`` when the camera ``T_world_cam`` ``(4, 4)`` is outside the room (tested on one row of rays,
    the same test as the whole range's). Room mode's rendering, from the fused room here (stage 6) and from the
    plan room in :func:`~layoutmvs.fusion.plan_render.render_from_plan`."""
    # lazy: keeps this module free of torch until it is needed
    from layoutmvs.layout.room_layout import room_layout_range

    try:
        room_layout_range(polygon, floor_z, ceiling_z, T_world_cam, size[0], size[1], rows=(0, 1))
    except ValueError:
        return None
    record = replace(
        rec,
        fusion=dict(fusion),
        floor_polygon=polygon,
        polygon_source="fusion",
        floor_z=floor_z,
        ceiling_z=ceiling_z,
        camera_height=float(T_world_cam[2, 3]) - floor_z,
    )

    def render() -> np.ndarray:
        return room_layout_range(polygon, floor_z, ceiling_z, T_world_cam, size[0], size[1])[0].numpy()

    return record, render


def elements_range(render: Callable[..., Any], estimate: Any, layout: Any) -> Callable[[], np.ndarray]:
    """What renders a view's range from its fused elements: ``render(estimate, layout)`` as numpy."""
    return lambda: render(estimate, layout).numpy()
