"""``mono``: the 2D layout lifted at a fixed camera height; nothing measured, confidence 0."""

from __future__ import annotations

from typing import Any

import numpy as np

from layoutmvs.geometry import FIXED_CAMERA_HEIGHT  # re-exported: the mono baseline's height

from .base import MethodBase, ViewEstimate, ViewInput
from .options import MonoOptions  # re-exported: defined with the other options, light

__all__ = [
    "FIXED_CAMERA_HEIGHT",
    "MonoOptions",
    "SingleViewMethod",
    "make_mono",
    "layout_at_height",
    "single_view_height",
]


def layout_at_height(view: ViewInput, camera_height: float, method: str, info: dict[str, Any]) -> ViewEstimate:
    """The view's 2D layout lifted at ``camera_height`` (m), every element inferred with confidence 0."""
    planes = view.layout_planes(float(camera_height))
    E = planes.shape[0]
    return ViewEstimate(planes, np.zeros(E, bool), np.zeros(E), method, info)


#: The images of the single-view methods are not looked at: views are kept this small.
SINGLE_VIEW_HEIGHT = 64


def single_view_height(height: int) -> int:
    """The working height of a method that reads only the 2D layout (the images are not used)."""
    return min(int(height), SINGLE_VIEW_HEIGHT)


class SingleViewMethod(MethodBase):
    """A method that reads only the 2D layout: no sources, the views kept small."""

    needs_sources = False

    def working_height(self, height: int) -> int:
        return single_view_height(height)


class _Mono(SingleViewMethod):
    name = "mono"

    def __init__(self, camera_height: float) -> None:
        self.camera_height = float(camera_height)

    def __call__(self, view: ViewInput) -> ViewEstimate:
        return layout_at_height(view, self.camera_height, "mono", {"camera_height_source": "fixed"})


def make_mono(options: MonoOptions, ckpt: object = None) -> _Mono:
    """Factory of ``mono``."""
    return _Mono(options.camera_height)
