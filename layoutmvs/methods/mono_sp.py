"""``mono-sp``: the camera height from the layout network's room-height (SP) head and the 2D layout's shape.

The pipeline runs the layout network on every panorama for this method (``needs_room_height``),
also where the 2D layout comes from a file; :func:`~layoutmvs.layout.lift.camera_height_from_room_height`
turns the predicted room height into a camera height.
"""

from __future__ import annotations

from .base import ViewEstimate, ViewInput
from .mono import SingleViewMethod, layout_at_height
from .options import MonoSPOptions  # re-exported: defined with the other options, light

__all__ = ["MonoSPOptions", "make_mono_sp"]


class _MonoSP(SingleViewMethod):
    name = "mono-sp"
    needs_room_height = True

    def __call__(self, view: ViewInput) -> ViewEstimate:
        # lazy: keeps this module free of shapely until it is needed
        from layoutmvs.layout.lift import camera_height_from_room_height

        if view.room_height is None:
            raise ValueError(
                f"panorama {view.pano_id!r}: method 'mono-sp' needs room_height (the layout network's SP "
                "prediction), which is None; use a layout checkpoint with a scale head"
            )
        h = camera_height_from_room_height(view.layout, view.room_height)
        info = {"camera_height_source": "room_height", "room_height": float(view.room_height)}
        return layout_at_height(view, h, "mono-sp", info)


def make_mono_sp(options: MonoSPOptions, ckpt: object = None) -> _MonoSP:
    """Factory of ``mono-sp``."""
    return _MonoSP()
