"""The fusion's settings: :class:`FuseConfig`, frozen and checked at construction like
:class:`~layoutmvs.pipeline.config.ReconstructConfig` (one ``ValueError`` naming the setting)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

__all__ = ["FUSION_MODES", "FuseConfig"]

#: How the per-view layouts are fused: per element (the paper's), or every view rendered from its fused room.
FUSION_MODES = ("elements", "room")


@dataclass(frozen=True)
class FuseConfig:
    """The settings of :func:`~layoutmvs.fusion.fuse.fuse_records` (``layoutmvs fuse``'s options).

    Attributes:
        tol: distance threshold (m) for fusing two elements (the paper's 0.1 m).
        angle_tol: largest angle (degrees) between the normals of two walls that fuse.
        min_overlap: smallest overlap of two walls' segments, as a fraction of the shorter one.
        room_overlap: smallest overlap of two views' floor polygons (fraction of the smaller) for the views to
            be in one room.
        inferred_weight: weight factor of elements the method inferred rather than measured.
        mode: ``"elements"`` or ``"room"`` (:data:`FUSION_MODES`).
        room_vote: a floor point is in the fused room when more than this fraction of the room's views' fused
            floor polygons contain it; 0 is their union, 0.5 a majority.
    """

    tol: float = 0.1
    angle_tol: float = 10.0
    min_overlap: float = 0.3
    room_overlap: float = 0.5
    inferred_weight: float = 0.25
    mode: str = "elements"
    room_vote: float = 0.0

    def __post_init__(self) -> None:
        for name in ("tol", "min_overlap", "room_overlap"):
            val = getattr(self, name)
            if isinstance(val, bool) or not (isinstance(val, int | float) and math.isfinite(val) and val >= 0.0):
                raise ValueError(f"{name}: expected a finite number >= 0.0, got {val!r}")
        for name, lo, hi, what in (
            ("angle_tol", 0.0, 90.0, "degrees in [0, 90)"),
            ("room_vote", 0.0, 1.0, "a fraction in [0, 1)"),
        ):
            val = getattr(self, name)
            if isinstance(val, bool) or not (isinstance(val, int | float) and lo <= val < hi):
                raise ValueError(f"{name}: expected {what}, got {val!r}")
        w = self.inferred_weight
        if isinstance(w, bool) or not (isinstance(w, int | float) and 0.0 < w <= 1.0):
            raise ValueError(f"inferred_weight: expected a number in (0, 1], got {w!r}")
        if self.mode not in FUSION_MODES:
            raise ValueError(f"mode: expected one of {FUSION_MODES}, got {self.mode!r}")

    @classmethod
    def names(cls) -> list[str]:
        """The settings' names, in order."""
        return [f.name for f in dataclasses.fields(cls)]

    @classmethod
    def from_options(cls, extra_known: tuple[str, ...] = (), **options: Any) -> FuseConfig:
        """The config of ``options``; an unknown one is refused naming it and listing the known ones (with
        ``extra_known``, the options another part checks, e.g. the plan's)."""
        unknown = sorted(set(options) - set(cls.names()))
        if unknown:
            raise ValueError(
                f"fusion option(s) {unknown}: unknown; known: {', '.join(cls.names() + list(extra_known))}"
            )
        return cls(**options)
