"""Reader for the Zillow Indoor Dataset (ZInD) annotations (``zind_data.json``, one file per tour).

The tour's hierarchy (floors, complete and partial rooms, panoramas) and ZInD's frames turned into this
project's world and camera frames. See docs/design.md, "ZInD and Stanford 2D-3D-S (``layoutmvs import zind`` /
``import s2d3d``)".
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
from shapely.geometry import LinearRing, Polygon

from layoutmvs.formats.scene import Panorama, Room, Scene
from layoutmvs.io.images import read_rgb_panorama, resolve_inside
from layoutmvs.io.jsonfile import read_json_file
from layoutmvs.layout.layout2d import Layout2D

__all__ = [
    "read_zind",
    "zind_local_to_world",
    "zind_pose",
    "polygon_layout2d",
    "DEFAULT_LAYOUT_HEIGHT",
]

#: Image height used for ``Panorama.layout`` when the images are not loaded and no size is given.
DEFAULT_LAYOUT_HEIGHT = 512

_LAYOUT_KEYS = {"visible": "layout_visible", "complete": "layout_complete", "raw": "layout_raw"}


# --------------------------------------------------------------------------------------------
# small validated accessors
# --------------------------------------------------------------------------------------------


def _where(path: Path, *keys: str) -> str:
    return f"{path}: {'/'.join(keys)}"


def _get(obj: Mapping[str, Any], key: str, path: Path, *where: str) -> Any:
    if not isinstance(obj, Mapping):
        raise ValueError(f"{_where(path, *where)}: expected an object, got {type(obj).__name__}")
    if key not in obj:
        raise ValueError(f"{_where(path, *where, key)}: missing field {key!r}")
    return obj[key]


def _object(value: Any, path: Path, *where: str) -> Mapping[str, Any]:
    """``value`` if it is a JSON object, else a ValueError naming where it sits."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{_where(path, *where)}: expected an object")
    return value


def _number(value: Any, path: Path, *where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{_where(path, *where)}: expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{_where(path, *where)}: expected a finite number, got {value!r}")
    return x


def _points(value: Any, path: Path, *where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{_where(path, *where)}: expected a list of [x, y] points ({err})") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{_where(path, *where)}: expected a list of [x, y] points, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{_where(path, *where)}: contains NaN or Inf")
    return arr


def _clean_polygon(poly: np.ndarray, path: Path, *where: str) -> np.ndarray:
    """Drop repeated (and closing) vertices; require ``N >= 3`` and a non-zero area."""
    keep = [0]
    for i in range(1, len(poly)):
        if np.linalg.norm(poly[i] - poly[keep[-1]]) > 1e-12:
            keep.append(i)
    poly = poly[keep]
    if len(poly) > 1 and np.linalg.norm(poly[0] - poly[-1]) <= 1e-12:
        poly = poly[:-1]
    if len(poly) < 3:
        raise ValueError(f"{_where(path, *where)}: a room polygon needs at least 3 distinct vertices")
    if Polygon(poly).area < 1e-12:
        raise ValueError(f"{_where(path, *where)}: degenerate polygon (zero area)")
    return poly


def _ccw(poly: np.ndarray) -> np.ndarray:
    """The polygon ``(N, 2)`` in counter-clockwise order (right-handed xy seen from above)."""
    return poly if LinearRing(poly).is_ccw else poly[::-1].copy()


# --------------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------------


def zind_local_to_world(
    points: np.ndarray, rotation_deg: float, scale: float, translation: np.ndarray, meters_per_unit: float
) -> np.ndarray:
    """Map ZInD pano-local xy (camera-height units) to docs/design.md world xy (metres).

    Args:
        points: ``(N, 2)`` local xy.
        rotation_deg: ``floor_plan_transformation.rotation`` (degrees).
        scale: ``floor_plan_transformation.scale`` (floor units per local unit).
        translation: ``(2,)`` ``floor_plan_transformation.translation`` (floor units).
        meters_per_unit: ``scale_meters_per_coordinate`` of the floor.

    Returns:
        ``(N, 2)`` float64 world xy in metres: the ZInD floor frame ``p @ R * scale + t``
        mirrored to a right-handed frame (``y_w = -y_floor``) and scaled to metres.
    """
    a = math.radians(rotation_deg)
    R = np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
    floor = np.asarray(points, dtype=np.float64) @ R * scale + np.asarray(translation, dtype=np.float64)
    return cast(np.ndarray, np.stack([floor[:, 0], -floor[:, 1]], axis=-1) * meters_per_unit + 0.0)  # + 0.0: no -0.0


def zind_pose(
    rotation_deg: float,
    scale: float,
    translation: np.ndarray,
    meters_per_unit: float,
    camera_height: float = 1.0,
) -> np.ndarray:
    """``T_world_cam`` ``(4, 4)`` float64 of a ZInD panorama (frames: see the module docstring).

    The rotation is the yaw ``-(rotation + 90 deg)`` about +z; the camera sits at
    ``(m t_x, -m t_y, m * scale * camera_height)`` (``m = meters_per_unit``), i.e.
    above a floor at ``z = 0``.
    """
    b = -math.radians(rotation_deg) - 0.5 * math.pi
    c, s = math.cos(b), math.sin(b)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    t = np.asarray(translation, dtype=np.float64)
    T[:3, 3] = [
        meters_per_unit * t[0],
        -meters_per_unit * t[1] + 0.0,
        meters_per_unit * scale * camera_height,
    ]
    return T


def polygon_layout2d(
    polygon_world: np.ndarray,
    T_world_cam: np.ndarray,
    floor_z: float,
    ceiling_z: float,
    height: int,
) -> Layout2D:
    """The 2D layout of a room polygon seen from a panorama (docs/design.md camera model).

    Args:
        polygon_world: ``(N, 2)`` world xy of the floor corners (m), any orientation.
        T_world_cam: ``(4, 4)`` camera-to-world pose; the camera must be between floor and ceiling.
        floor_z, ceiling_z: world z of the floor and the ceiling (m).
        height: image height ``H`` of the layout (the width is ``2H``).

    Returns:
        a :class:`Layout2D` whose corners are in wall order going the way ``u``
        increases (clockwise seen from above), starting at the smallest ``u``;
        a corner is ``occluded`` when the segment from the camera to it leaves the polygon.
    """
    import shapely
    import torch

    from layoutmvs.geometry.camera import project_points

    poly = _ccw(np.asarray(polygon_world, dtype=np.float64))[::-1].copy()  # clockwise = increasing u
    T = np.asarray(T_world_cam, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    n = len(poly)
    pts = np.concatenate(
        [
            np.column_stack([poly, np.full(n, ceiling_z)]),
            np.column_stack([poly, np.full(n, floor_z)]),
        ]
    )
    cam = (pts - t) @ R  # R^T (X - t), row vectors
    uv_t, _ = project_points(torch.from_numpy(cam), height, 2 * height)
    uv = uv_t.numpy()
    corners = np.column_stack([uv[:n, 0], uv[:n, 1], uv[n:, 1]])
    start = int(np.argmin(corners[:, 0]))
    order = np.roll(np.arange(n), -start)
    corners, poly = corners[order], poly[order]

    shape = shapely.Polygon(poly)
    scale = float(np.ptp(poly, axis=0).max())
    region = shape.buffer(1e-9 * max(scale, 1.0)) if shape.is_valid else shape.buffer(0)
    centre = t[:2]
    occluded = np.zeros(n, dtype=bool)
    for i, p in enumerate(poly):
        end = p + (centre - p) * 1e-7  # stop just short of the corner itself
        occluded[i] = not region.covers(shapely.LineString([centre, end]))
    return Layout2D(corners, height, 2 * height, occluded)


# --------------------------------------------------------------------------------------------
# the reader
# --------------------------------------------------------------------------------------------


def _load_image(path: Path) -> np.ndarray:
    return read_rgb_panorama(path, "ZInD panorama image")


def read_zind(
    path: str | os.PathLike[str],
    images_root: str | os.PathLike[str] | None = None,
    layout: Literal["visible", "complete", "raw"] = "visible",
    group: Literal["room", "floor"] = "room",
    load_images: bool = False,
    image_height: int | None = None,
) -> list[Scene]:
    """Read one ZInD tour (``zind_data.json``) into docs/design.md scenes.

    Args:
        path: the tour's ``zind_data.json``.
        images_root: folder that ``pano["image_path"]`` is relative to; default:
            the folder of ``path`` (ZInD's layout: ``<tour>/panos/...``).
        layout: which annotation gives each panorama's ground-truth layout:
            ``"visible"`` (``layout_visible``, what that panorama sees; default),
            ``"complete"`` (``layout_complete``, the merged complete room) or
            ``"raw"`` (``layout_raw``, the annotated partial room).
        group: ``"room"``: one scene per complete room (rooms without a usable
            panorama are left out); ``"floor"``: one scene per floor.
        load_images: decode the panoramas (:func:`~layoutmvs.io.images.read_rgb_panorama`:
            2:1, 64 x 32 to 8192 x 4096; ``FileNotFoundError`` naming the file when one is missing).
            Every ``image_path`` must be a relative path that resolves, symbolic links followed,
            inside ``images_root`` (checked whether or not the images are loaded).
        image_height: image height of ``Panorama.layout``; default: the loaded
            image's height, else :data:`DEFAULT_LAYOUT_HEIGHT`.

    Returns:
        the scenes. Each panorama has ``T_world_cam`` in metres (world +z up, the
        room's floor at ``z = 0``, the camera at its height above it) and extras
        ``"layout_polygon_world"`` (``(N, 2)`` world xy, m, counter-clockwise, the
        chosen layout of that panorama), ``"layout"`` (:class:`Layout2D`),
        ``"camera_height"`` and ``"ceiling_height"`` (m above the floor) and
        ``"zind"`` (ids, label, flags). Rooms: for ``layout`` ``"visible"`` and
        ``"complete"`` one :class:`Room` per complete room (its ``layout_complete``
        polygon, ceiling = the mean over its panoramas); for ``"raw"`` one per
        partial room (``layout_raw``). Panoramas with ``is_inside`` false are
        skipped with a warning naming them.

    Raises:
        FileNotFoundError: ``path`` (or, with ``load_images``, an image) is missing.
        ValueError: malformed input; the message names the file and the field.
    """
    path = Path(path)
    if layout not in _LAYOUT_KEYS:
        raise ValueError(f"layout: expected one of {sorted(_LAYOUT_KEYS)}, got {layout!r}")
    if group not in ("room", "floor"):
        raise ValueError(f"group: expected 'room' or 'floor', got {group!r}")
    if image_height is not None and int(image_height) <= 0:
        raise ValueError(f"image_height: must be positive, got {image_height}")
    data = read_json_file(path, "ZInD annotation file")
    root = Path(images_root) if images_root is not None else path.parent
    tour = path.parent.name or path.stem

    scales = _get(data, "scale_meters_per_coordinate", path)
    merger = _object(_get(data, "merger", path), path, "merger")
    layout_key = _LAYOUT_KEYS[layout]

    skipped: list[str] = []
    scenes: list[Scene] = []
    for floor_id in sorted(merger):
        floor = _object(merger[floor_id], path, "merger", floor_id)
        m_raw = _get(scales, floor_id, path, "scale_meters_per_coordinate")
        if m_raw is None:
            raise ValueError(
                f"{_where(path, 'scale_meters_per_coordinate', floor_id)}: is null (uncalibrated floor); "
                "metric poses cannot be produced"
            )
        m = _number(m_raw, path, "scale_meters_per_coordinate", floor_id)
        if m <= 0:
            raise ValueError(f"{_where(path, 'scale_meters_per_coordinate', floor_id)}: must be > 0, got {m}")

        floor_panos: list[Panorama] = []
        floor_rooms: list[Room] = []
        for complete_id in sorted(floor):
            complete = _object(floor[complete_id], path, "merger", floor_id, complete_id)
            panos: list[Panorama] = []
            rooms: list[Room] = []
            complete_polys: list[np.ndarray] = []
            complete_ceilings: list[float] = []
            for partial_id in sorted(complete):
                partial = _object(complete[partial_id], path, "merger", floor_id, complete_id, partial_id)
                raw_room: Room | None = None
                for pano_id in sorted(partial):
                    where = ("merger", floor_id, complete_id, partial_id, pano_id)
                    pano = partial[pano_id]
                    inside = _get(pano, "is_inside", path, *where)
                    if not isinstance(inside, bool):
                        raise ValueError(f"{_where(path, *where, 'is_inside')}: expected a boolean, got {inside!r}")
                    if not inside:
                        skipped.append(f"{floor_id}/{complete_id}/{partial_id}/{pano_id}")
                        continue
                    p, extra_polys = _read_pano(
                        pano, pano_id, where, path, root, m, layout_key, load_images, image_height
                    )
                    p.extras["zind"].update(
                        floor=floor_id, complete_room=complete_id, partial_room=partial_id, tour=tour
                    )
                    panos.append(p)
                    ceil = p.extras["ceiling_height"]
                    if layout == "raw":
                        p.room = partial_id
                        if raw_room is None:
                            raw_room = Room(partial_id, 0.0, ceil, extra_polys["layout_raw"])
                    else:
                        p.room = complete_id
                        complete_polys.append(extra_polys["layout_complete"])
                        complete_ceilings.append(ceil)
                if raw_room is not None:
                    rooms.append(raw_room)
            if layout != "raw" and complete_polys:
                rooms.append(Room(complete_id, 0.0, float(np.mean(complete_ceilings)), complete_polys[0]))
            if group == "room":
                if panos:
                    scenes.append(
                        Scene(
                            name=f"{tour}/{floor_id}/{complete_id}",
                            panoramas=panos,
                            rooms=rooms,
                            metadata=_metadata(path, floor_id, m, layout, complete_id),
                        )
                    )
            else:
                floor_panos.extend(panos)
                floor_rooms.extend(rooms)
        if group == "floor" and floor_panos:
            scenes.append(
                Scene(
                    name=f"{tour}/{floor_id}",
                    panoramas=floor_panos,
                    rooms=floor_rooms,
                    metadata=_metadata(path, floor_id, m, layout, None),
                )
            )
    for scene in scenes:
        ids = [p.id for p in scene.panoramas]
        if len(set(ids)) != len(ids):
            raise ValueError(f"{path}: panorama ids are not unique in scene {scene.name!r}")
    if skipped:
        warnings.warn(
            f"{path}: skipped {len(skipped)} panorama(s) with is_inside false: {', '.join(skipped)}",
            stacklevel=2,
        )
    return scenes


def _metadata(path: Path, floor_id: str, m: float, layout: str, complete_id: str | None) -> dict[str, Any]:
    meta: dict[str, Any] = {
        "source": "zind",
        "path": str(path),
        "floor": floor_id,
        "scale_meters_per_coordinate": m,
        "layout": layout,
    }
    if complete_id is not None:
        meta["complete_room"] = complete_id
    return meta


def _read_pano(
    pano: Mapping[str, Any],
    pano_id: str,
    where: tuple[str, ...],
    path: Path,
    root: Path,
    m: float,
    layout_key: str,
    load_images: bool,
    image_height: int | None,
) -> tuple[Panorama, dict[str, np.ndarray]]:
    """One inside panorama -> (Panorama, world polygons of layout_raw/layout_complete)."""
    fpt = _get(pano, "floor_plan_transformation", path, *where)
    w_t = (*where, "floor_plan_transformation")
    rot = _number(_get(fpt, "rotation", path, *w_t), path, *w_t, "rotation")
    scale = _number(_get(fpt, "scale", path, *w_t), path, *w_t, "scale")
    if scale <= 0:
        raise ValueError(f"{_where(path, *w_t, 'scale')}: must be > 0, got {scale}")
    trans = _points([_get(fpt, "translation", path, *w_t)], path, *w_t, "translation")[0]
    cam_h = _number(_get(pano, "camera_height", path, *where), path, *where, "camera_height")
    ceil_h = _number(_get(pano, "ceiling_height", path, *where), path, *where, "ceiling_height")
    if cam_h <= 0:
        raise ValueError(f"{_where(path, *where, 'camera_height')}: must be > 0, got {cam_h}")
    if ceil_h <= cam_h:
        raise ValueError(f"{_where(path, *where, 'ceiling_height')}: must exceed camera_height ({cam_h}), got {ceil_h}")
    image_rel = _get(pano, "image_path", path, *where)
    if not isinstance(image_rel, str) or not image_rel:
        raise ValueError(f"{_where(path, *where, 'image_path')}: expected a non-empty string, got {image_rel!r}")

    def world(key: str) -> np.ndarray:
        lay = _get(pano, key, path, *where)
        verts = _points(_get(lay, "vertices", path, *where, key), path, *where, key, "vertices")
        verts = _clean_polygon(verts, path, *where, key, "vertices")
        return _ccw(zind_local_to_world(verts, rot, scale, trans, m))

    polys = {key: world(key) for key in dict.fromkeys(["layout_raw", "layout_complete", layout_key])}
    T = zind_pose(rot, scale, trans, m, cam_h)
    metres = m * scale
    camera_height_m = cam_h * metres
    ceiling_m = ceil_h * metres

    resolve_inside(root, image_rel, _where(path, *where, "image_path"), "the tour folder")
    image_path = root / image_rel
    image = _load_image(image_path) if load_images else None
    height = (
        int(image_height)
        if image_height is not None
        else (image.shape[0] if image is not None else DEFAULT_LAYOUT_HEIGHT)
    )
    poly = polys[layout_key]
    extras: dict[str, Any] = {
        "layout_polygon_world": poly,
        "layout_kind": layout_key,
        "camera_height": camera_height_m,
        "ceiling_height": ceiling_m,
        "zind": {
            "pano": pano_id,
            "label": pano.get("label"),
            "is_primary": pano.get("is_primary"),
            "is_ceiling_flat": pano.get("is_ceiling_flat"),
            "floor_number": pano.get("floor_number"),
            "checksum": pano.get("checksum"),
            "floor_plan_transformation": {"rotation": rot, "scale": scale, "translation": trans.tolist()},
        },
    }
    layout = polygon_layout2d(poly, T, 0.0, ceiling_m, height)
    return Panorama(id=pano_id, T_world_cam=T, image=image, image_path=image_path, extras=extras, layout=layout), polys
