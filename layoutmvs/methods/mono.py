"""``mono``: the 2D layout lifted at a fixed camera height; nothing measured, confidence 0."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import ViewEstimate, ViewInput

__all__ = ["FIXED_CAMERA_HEIGHT", "MonoOptions", "make_mono"]

#: Camera height (m) of the ``mono`` baseline.
FIXED_CAMERA_HEIGHT = 1.6


@dataclass(frozen=True)
class MonoOptions:
    """Options of ``mono``.

    Attributes:
        camera_height: the assumed camera height (m).
    """

    camera_height: float = FIXED_CAMERA_HEIGHT

    def __post_init__(self) -> None:
        h = float(self.camera_height)
        if not (math.isfinite(h) and 0.05 <= h <= 50.0):
            raise ValueError(f"option camera_height: expected a height in [0.05, 50] m, got {self.camera_height!r}")


def layout_at_height(view: ViewInput, camera_height: float, method: str, info: dict) -> ViewEstimate:
    """The view's 2D layout lifted at ``camera_height`` (m), every element inferred with confidence 0."""
    planes = view.layout_planes(float(camera_height))
    E = planes.shape[0]
    return ViewEstimate(planes, np.zeros(E, bool), np.zeros(E), method, info)


def make_mono(options: MonoOptions, ckpt: object = None) -> object:
    """Factory of ``mono``."""
    h = float(options.camera_height)

    def mono(view: ViewInput) -> ViewEstimate:
        return layout_at_height(view, h, "mono", {"camera_height_source": "fixed"})

    return mono
