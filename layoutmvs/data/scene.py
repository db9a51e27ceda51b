"""The in-memory scene: panoramas with poses and optional maps, rooms (the ground-truth layout).

This is what the scene folder (docs/design.md), the synthetic generator and the
dataset readers (ZInD, 2D-3D-S) all produce. Arrays are numpy; torch tensors
are made by the data modules. Units are metres; frames follow docs/design.md
(world +z up, ``T_world_cam`` maps camera points to the world).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.errors import SceneFormatError

__all__ = ["Room", "Panorama", "Scene", "SceneFormatError"]


@dataclass
class Room:
    """A room's ground-truth layout.

    Attributes:
        id: room id, unique in the scene.
        floor_z: world z of the floor (m).
        ceiling_z: world z of the ceiling (m), above ``floor_z``.
        floor_polygon: ``(N, 2)`` float64 world xy of the floor corners, in
            the order of the room's walls, counter-clockwise seen from above,
            simple (not self-intersecting), ``N >= 3``.
    """

    id: str
    floor_z: float
    ceiling_z: float
    floor_polygon: np.ndarray

    def __post_init__(self) -> None:
        self.floor_polygon = np.asarray(self.floor_polygon, dtype=np.float64).reshape(-1, 2)
        self.floor_z = float(self.floor_z)
        self.ceiling_z = float(self.ceiling_z)

    @property
    def height(self) -> float:
        """Floor-to-ceiling height (m)."""
        return self.ceiling_z - self.floor_z


@dataclass
class Panorama:
    """One calibrated equirectangular panorama.

    Attributes:
        id: panorama id, unique in the scene (used for file names).
        T_world_cam: ``(4, 4)`` float64 camera-to-world pose.
        room: id of the room the camera stands in, or ``None``.
        image: ``(H, W, 3)`` uint8 RGB with ``W = 2H``, or ``None`` until loaded.
        image_path: where the image lives on disk (``None`` for in-memory scenes).
        semantic: optional ``(H, W)`` uint8 class ids (docs/design.md's classes).
        depth: optional ``(H, W)`` float32 range in metres, 0 where unknown.
        layout_depth: optional ``(H, W)`` float32 layout range in metres, 0 where unknown.
        extras: anything else a source provides (2D layout, element maps, ...).
    """

    id: str
    T_world_cam: np.ndarray
    room: str | None = None
    image: np.ndarray | None = None
    image_path: Path | None = None
    semantic: np.ndarray | None = None
    depth: np.ndarray | None = None
    layout_depth: np.ndarray | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.T_world_cam = np.asarray(self.T_world_cam, dtype=np.float64)

    @property
    def position(self) -> np.ndarray:
        """Camera centre in the world ``(3,)``."""
        return self.T_world_cam[:3, 3].copy()


@dataclass
class Scene:
    """Panoramas and (optionally) the rooms they were taken in.

    Attributes:
        name: a human-readable name (folder name, tour id, seed, ...).
        panoramas: the panoramas, ids unique.
        rooms: ground-truth rooms, possibly empty (a user's own capture).
        metadata: free-form provenance (generator settings, source dataset, ...).
    """

    name: str
    panoramas: list[Panorama] = field(default_factory=list)
    rooms: list[Room] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)

    def panorama(self, pano_id: str) -> Panorama:
        """The panorama with id ``pano_id`` (``KeyError`` naming it otherwise)."""
        for p in self.panoramas:
            if p.id == pano_id:
                return p
        raise KeyError(f"panorama {pano_id!r} is not in scene {self.name!r}")

    def room(self, room_id: str) -> Room:
        """The room with id ``room_id`` (``KeyError`` naming it otherwise)."""
        for r in self.rooms:
            if r.id == room_id:
                return r
        raise KeyError(f"room {room_id!r} is not in scene {self.name!r}")
