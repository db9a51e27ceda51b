"""The in-memory scene: panoramas with poses and optional maps, rooms (the ground-truth layout).

This is what the scene folder (docs/design.md), the synthetic generator and the
dataset readers (ZInD, 2D-3D-S) all produce. Arrays are numpy; torch tensors
are made by the data modules. Lengths are in the scene's :attr:`Scene.units`: one of
:data:`SCENE_UNITS` (``m``; ``camera-heights``, a pose file's numbers in camera heights; ``unknown``,
an SfM model's own scale). Frames follow docs/design.md (world +z up, ``T_world_cam`` maps camera points
to the world).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from layoutmvs.errors import SceneFormatError
from layoutmvs.layout.layout2d import Layout2D

__all__ = [
    "Room",
    "Wall",
    "Opening",
    "OPENING_KINDS",
    "Panorama",
    "Scene",
    "SceneFormatError",
    "SCENE_UNITS",
    "Units",
    "check_units",
    "is_metric",
    "units_from_json",
    "metadata_for_json",
]

#: A scene's units (scene.json's top-level ``units``, version 2; ``scene_layout.json``'s ``units``).
Units = Literal["m", "camera-heights", "unknown"]
#: The documented units, metres first.
SCENE_UNITS: tuple[str, ...] = get_args(Units)


def check_units(value: object, where: str) -> str:
    """``value`` when it is one of :data:`SCENE_UNITS`, else ``ValueError`` naming ``where`` (the file and the
    field, e.g. ``"scene.json: units"``); the value is shown escaped (``ascii``), so markup or control
    characters never reach a terminal or a page."""
    if isinstance(value, str) and value in SCENE_UNITS:
        return value
    shown = ascii(value) if isinstance(value, str) else f"{type(value).__name__} {ascii(value)[:80]}"
    raise ValueError(f"{where}: expected one of {', '.join(SCENE_UNITS)}, got {shown[:120]}")


#: Version 1's ``metadata.units`` that the importers converted to metres (read as ``m``).
V1_METRIC_UNITS = ("m", "cm", "mm", "ft")


def units_from_json(data: dict[str, Any], metadata: dict[str, Any], version: int) -> tuple[dict[str, Any], str]:
    """``(metadata, units)`` of a scene.json (the module docstring: version 1's ``metadata.units`` mapped)."""
    try:
        top = check_units(data.get("units"), "scene.json: units")
    except ValueError as e:
        raise SceneFormatError(str(e)) from None
    if version >= 2:
        if "units" in metadata:
            raise SceneFormatError(
                "scene.json: metadata.units: " + "version 2 keeps the units at the top only (one field, one truth)"
            )
        return metadata, top
    if top != "m":
        raise SceneFormatError(
            "scene.json: units: "
            + f'version 1 says "m" here (the capture\'s units in metadata.units), got {ascii(top)}'
        )
    legacy = metadata.pop("units", "m")
    if isinstance(legacy, str) and legacy in V1_METRIC_UNITS:
        if legacy != "m":
            metadata.setdefault("source_units", legacy)
        return metadata, "m"
    try:
        return metadata, check_units(legacy, "scene.json: metadata.units")
    except ValueError as e:
        raise SceneFormatError(str(e)) from None


def metadata_for_json(scene: Scene) -> dict[str, Any]:
    """``scene.metadata`` without ``units`` (version 2 keeps them at the top); a legacy ``metadata.units``
    that contradicts ``scene.units`` is refused."""
    meta = dict(scene.metadata)
    if "units" not in meta:
        return meta
    legacy = meta.pop("units")
    mapped = "m" if isinstance(legacy, str) and legacy in V1_METRIC_UNITS else legacy
    if mapped != scene.units:
        raise SceneFormatError(
            "scene.json: metadata.units: "
            + f"{ascii(legacy)} contradicts the scene's units {scene.units!r} (set Scene.units)"
        )
    if legacy != mapped:
        meta.setdefault("source_units", legacy)
    return meta


def is_metric(units: str) -> bool:
    """Whether lengths in ``units`` are metres (only ``m``: ``unknown`` and ``camera-heights`` are not)."""
    return units == "m"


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


#: The kinds of a storey's openings (scene.json ``openings[].kind``).
OPENING_KINDS = ("door", "passage")


@dataclass
class Wall:
    """A wall of a storey's ground truth (scene.json ``walls``, docs/design.md "Storey plan").

    Attributes:
        rooms: the id of the room it bounds (an outer wall) or the two rooms on its sides.
        line: ``(2, 2)`` float64 centre line ``[[x0, y0], [x1, y1]]`` (world xy, m).
        thickness: the wall's thickness (m), ``> 0``.
        id: an optional id (``W1``, ...), unique in the scene.
    """

    rooms: list[str]
    line: np.ndarray
    thickness: float
    id: str | None = None

    def __post_init__(self) -> None:
        self.rooms = list(self.rooms)
        self.line = np.asarray(self.line, dtype=np.float64)
        self.thickness = float(self.thickness)


@dataclass
class Opening:
    """A doorway or passage between two rooms of a storey's ground truth (scene.json ``openings``).

    Attributes:
        rooms: the two room ids it joins.
        center: ``(2,)`` float64 world xy of its middle on the wall's centre line (m).
        width: its width along the wall (m), ``> 0``.
        kind: one of :data:`OPENING_KINDS` (a door has a lintel above it; a passage is wide, often full height).
        id: an optional id (``O1``, ...), unique in the scene.
        wall: the optional id of the wall it pierces.
    """

    rooms: list[str]
    center: np.ndarray
    width: float
    kind: str
    id: str | None = None
    wall: str | None = None

    def __post_init__(self) -> None:
        self.rooms = list(self.rooms)
        self.center = np.asarray(self.center, dtype=np.float64)
        self.width = float(self.width)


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
        extras: anything else a source provides, free-form (element maps, a dataset's own fields, ...).
        layout: the 2D layout (:class:`~layoutmvs.layout.layout2d.Layout2D`) at the image's size, or ``None``
            (a scene folder's ``layout/<id>.json``, the renderer's true layout, an importer's).
        layout_info: what :func:`~layoutmvs.formats.layout_io.read_horizonnet_json` said of ``layout``
            (``trust``, ``mirrored_ceiling``; ``z0`` / ``z1`` when the file has them, written back); empty
            without a layout file.
        files: the panorama's map files found in its scene folder (``kind -> Path`` for ``"semantic"``,
            ``"depth"``, ``"layout_depth"``, ``"layout"``), so that maps not yet decoded can be loaded
            later (:func:`~layoutmvs.formats.folder.load_panorama`); empty for an in-memory panorama.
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
    layout: Layout2D | None = None
    layout_info: dict[str, Any] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)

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
        units: the lengths' units, one of :data:`SCENE_UNITS` (scene.json's ``units``); the one truth
            every reader of lengths asks (never ``metadata``).
        walls, openings: a storey's true walls and openings (``layoutmvs generate --storey``), usually empty.
    """

    name: str
    panoramas: list[Panorama] = field(default_factory=list)
    rooms: list[Room] = field(default_factory=list)
    metadata: dict[str, Any] = field(default_factory=dict)
    units: str = "m"
    walls: list[Wall] = field(default_factory=list)
    openings: list[Opening] = field(default_factory=list)

    def __post_init__(self) -> None:
        check_units(self.units, f"scene {self.name!r}: units")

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
