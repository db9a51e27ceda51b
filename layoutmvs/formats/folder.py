"""Read and write the scene folder (:func:`read_scene`, :func:`write_scene`, :func:`load_panorama`).

The folder's files, ``scene.json`` (versions 1 and 2, the units), the rules on ids, polygons and
coordinates (:mod:`layoutmvs.formats.validate`'s), the orientation of room polygons, ``load_images=False``,
the 2D layout fields of a :class:`~layoutmvs.formats.scene.Panorama` and the deterministic writing are
docs/design.md's, section "Scene folder" (its "Reading and writing" paragraph for this module's own
conventions).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from shapely.geometry import LinearRing, Point, Polygon

from layoutmvs.formats.layout_io import read_horizonnet_json, write_horizonnet_json
from layoutmvs.formats.scene import (
    SCENE_UNITS,
    Panorama,
    Room,
    Scene,
    SceneFormatError,
    check_units,
    metadata_for_json,
    units_from_json,
)
from layoutmvs.formats.storey_truth import check_storey_truth, openings_from_json, storey_truth_json, walls_from_json
from layoutmvs.formats.validate import (
    MAX_COORD,
    MAX_ID_LENGTH,
    check_number,
    is_number,
    pano_id_problem,
    polygon_problem,
    show,
)
from layoutmvs.geometry.checks import check_se3
from layoutmvs.io.filekind import describe, link_below
from layoutmvs.io.images import check_panorama_size, read_rgb_panorama
from layoutmvs.io.jsonfile import read_json_file
from layoutmvs.io.outdir import check_output, staged_output
from layoutmvs.io.png16 import metres_to_mm, mm_to_metres, png_size, read_png, write_png
from layoutmvs.layout.layout2d import Layout2D

__all__ = [
    "SceneFormatError",
    "read_scene",
    "write_scene",
    "write_scene_files",
    "load_panorama",
    "validate_scene",
    "SCENE_VERSION",
    "SCENE_UNITS",
    "MAP_KINDS",
]

SCENE_VERSION = 2
#: The versions this reader knows (1: the units in ``metadata.units``; 2: at the top).
READ_VERSIONS = (1, 2)
#: The optional per-panorama maps and their folders (besides ``rgb/``).
MAP_KINDS = ("semantic", "depth", "layout_depth")
_SE3_ATOL = 1e-4


# ----------------------------------------------------------------------------------------------------------
# Small parsing helpers (JSON -> values, with messages naming the field)
# ----------------------------------------------------------------------------------------------------------


def _err(field: str, msg: str) -> SceneFormatError:
    return SceneFormatError(f"scene.json: {field}: {msg}")


def _number(x: object, field: str) -> float:
    try:
        return check_number(x, field)
    except ValueError as e:
        raise _err(field, str(e).removeprefix(f"{field}: ")) from None


def _matrix(x: object, rows: int | None, cols: int, field: str) -> np.ndarray:
    ok = isinstance(x, list) and all(isinstance(r, list) and len(r) == cols and all(is_number(c) for c in r) for r in x)
    if ok and rows is not None and len(x) != rows:  # type: ignore[arg-type]
        ok = False
    if not ok:
        shape = f"{rows}x{cols}" if rows is not None else f"Nx{cols}"
        raise _err(field, f"expected a {shape} list of number lists")
    try:
        return np.asarray(x, dtype=np.float64).reshape(-1, cols)
    except OverflowError:  # an integer beyond the float range
        raise _err(field, "contains a number beyond the float range") from None


def _check_pano_id(pid: object, field: str) -> str:
    problem = pano_id_problem(pid)
    if problem is not None:
        raise _err(field, problem)
    return pid  # type: ignore[return-value]


# ----------------------------------------------------------------------------------------------------------
# Structural validation (shared by read and write)
# ----------------------------------------------------------------------------------------------------------


def _check_pose(T: np.ndarray, field: str) -> None:
    T = np.asarray(T)
    if T.shape != (4, 4):
        raise _err(field, f"expected a 4x4 matrix, got shape {T.shape}")
    try:
        check_se3(torch.as_tensor(np.asarray(T, dtype=np.float64)), field, atol=_SE3_ATOL)
    except (ValueError, TypeError) as e:
        msg = str(e)
        msg = msg[len(field) + 2 :] if msg.startswith(field + ": ") else msg
        raise _err(field, msg) from None
    if np.abs(T[:3, 3]).max() > MAX_COORD:
        raise _err(field, f"the camera position is beyond {MAX_COORD:g} m (not a room)")


def _ccw_polygon(poly: np.ndarray, field: str) -> np.ndarray:
    """Validate a floor polygon ``(N, 2)`` and return it counter-clockwise (a copy)."""
    p = np.asarray(poly, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise _err(field, f"expected an Nx2 list of [x, y], got shape {p.shape}")
    checked, problem = polygon_problem(p, distinct=True)
    if checked is None:
        raise _err(field, str(problem).replace("a floor polygon needs", "a room polygon needs"))
    p = checked
    ring = LinearRing(p)
    if not ring.is_ccw:
        p = np.concatenate([p[:1], p[:0:-1]], axis=0)
    return np.ascontiguousarray(p.copy())


def validate_scene(scene: Scene) -> None:
    """Check the structure of an in-memory scene (what ``scene.json`` holds).

    Checks panorama ids (file-name safe, unique), room ids (unique), poses
    (4x4 SE(3) within 1e-4), room references, room polygons (>= 3 corners,
    simple, non-zero area; either orientation), ``ceiling_z > floor_z``, and
    that every camera with a room stands inside it (xy strictly inside the
    floor polygon, ``floor_z < z < ceiling_z``). Images are not checked here.

    Raises:
        SceneFormatError: naming the field, e.g. ``scene.json: panoramas[2].T_world_cam: ...``.
    """
    try:
        check_units(scene.units, "scene.json: units")
    except ValueError as e:
        raise SceneFormatError(str(e)) from None
    rooms: dict[str, tuple[Room, np.ndarray]] = {}
    for i, r in enumerate(scene.rooms):
        f = f"rooms[{i}]"
        if not isinstance(r.id, str) or not r.id or len(r.id) > MAX_ID_LENGTH:
            raise _err(f"{f}.id", f"expected a string of 1 to {MAX_ID_LENGTH} characters, got {show(r.id)}")
        if r.id in rooms:
            raise _err(f"{f}.id", f"duplicate room id {r.id!r}")
        fz = _number(r.floor_z, f"{f}.floor_z")
        cz = _number(r.ceiling_z, f"{f}.ceiling_z")
        if cz <= fz:
            raise _err(f"{f}.ceiling_z", f"ceiling_z = {cz} must be above floor_z = {fz}")
        rooms[r.id] = (r, _ccw_polygon(r.floor_polygon, f"{f}.floor_polygon"))
    seen: dict[str, str] = {}
    for i, p in enumerate(scene.panoramas):
        f = f"panoramas[{i}]"
        pid = _check_pano_id(p.id, f"{f}.id")
        if pid.lower() in seen:
            other = seen[pid.lower()]
            what = "duplicate panorama id" if other == pid else "panorama ids that differ only by case"
            raise _err(f"{f}.id", f"{what} {pid!r} / {other!r} (ids are file names)")
        seen[pid.lower()] = pid
        _check_pose(p.T_world_cam, f"{f}.T_world_cam")
        if p.room is None:
            continue
        if p.room not in rooms:
            raise _err(f"{f}.room", f"unknown room {show(p.room)} (rooms: {show(sorted(rooms))})")
        room, poly = rooms[p.room]
        x, y, z = (float(c) for c in np.asarray(p.T_world_cam)[:3, 3])
        where = f"camera at ({x:.3f}, {y:.3f}, {z:.3f}) is outside its room {room.id!r}"
        if not Polygon(poly).contains(Point(x, y)):
            raise _err(f, f"{where}: xy is not inside the floor polygon")
        if not room.floor_z < z < room.ceiling_z:
            raise _err(
                f,
                f"{where}: z is not strictly between floor_z = {room.floor_z} and ceiling_z = {room.ceiling_z}",
            )
    check_storey_truth(scene)  # walls / openings (a storey's truth), when there are any


# ----------------------------------------------------------------------------------------------------------
# PNG I/O
# ----------------------------------------------------------------------------------------------------------


def _size_msg(name: str, h: int, w: int) -> str:
    return f"{name}: image is {w}x{h}, an equirectangular panorama must be 2:1 (width = 2 * height)"


# ----------------------------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------------------------


def _rel_path(root: Path, rel: object, field: str) -> Path:
    if not isinstance(rel, str) or not rel:
        raise _err(field, f"expected a relative path string, got {rel!r}")
    p = Path(rel)
    if p.is_absolute() or ".." in p.parts or "\\" in rel:
        raise _err(field, f"{rel!r} must be a relative path inside the scene folder")
    return root / p


def _parse_scene_json(root: Path) -> tuple[Scene, list[Path]]:
    sj = root / "scene.json"
    if not root.is_dir():
        raise SceneFormatError(f"{root}: not a directory (expected a scene folder)")
    if not sj.is_file():
        raise SceneFormatError(f"scene.json: missing in {root}")
    try:
        data = read_json_file(sj, "scene.json", expect=dict)
    except ValueError as e:  # name the file as the rest of this module does: relative to the scene folder
        raise SceneFormatError(str(e).replace(str(sj), "scene.json", 1)) from None
    version = data.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version not in READ_VERSIONS:
        known = " and ".join(str(v) for v in READ_VERSIONS)
        raise _err("version", f"unsupported version {show(version)} (this reader knows versions {known})")
    name = data.get("name", root.name)
    if not isinstance(name, str):
        raise _err("name", f"expected a string, got {show(name)}")
    metadata = data.get("metadata", {})
    if not isinstance(metadata, dict):
        raise _err("metadata", "expected a JSON object")
    metadata, units = units_from_json(data, dict(metadata), version)
    rooms_j = data.get("rooms", [])
    if not isinstance(rooms_j, list):
        raise _err("rooms", "expected a list")
    rooms: list[Room] = []
    for i, r in enumerate(rooms_j):
        f = f"rooms[{i}]"
        if not isinstance(r, dict):
            raise _err(f, "expected an object")
        for key in ("id", "floor_z", "ceiling_z", "floor_polygon"):
            if key not in r:
                raise _err(f, f"missing key {key!r}")
        if not isinstance(r["id"], str) or not r["id"] or len(r["id"]) > MAX_ID_LENGTH:
            raise _err(f"{f}.id", f"expected a string of 1 to {MAX_ID_LENGTH} characters, got {show(r['id'])}")
        poly = _matrix(r["floor_polygon"], None, 2, f"{f}.floor_polygon")
        rooms.append(
            Room(
                id=r["id"],
                floor_z=_number(r["floor_z"], f"{f}.floor_z"),
                ceiling_z=_number(r["ceiling_z"], f"{f}.ceiling_z"),
                floor_polygon=_ccw_polygon(poly, f"{f}.floor_polygon"),
            )
        )
    panos_j = data.get("panoramas")
    if not isinstance(panos_j, list):
        raise _err("panoramas", "missing or not a list")
    panos: list[Panorama] = []
    images: list[Path] = []
    for i, p in enumerate(panos_j):
        f = f"panoramas[{i}]"
        if not isinstance(p, dict):
            raise _err(f, "expected an object")
        for key in ("id", "T_world_cam"):
            if key not in p:
                raise _err(f, f"missing key {key!r}")
        pid = _check_pano_id(p["id"], f"{f}.id")
        T = _matrix(p["T_world_cam"], 4, 4, f"{f}.T_world_cam")
        room = p.get("room")
        if room is not None and not isinstance(room, str):
            raise _err(f"{f}.room", f"expected a room id string or null, got {room!r}")
        images.append(_rel_path(root, p.get("image", f"rgb/{pid}.png"), f"{f}.image"))
        panos.append(Panorama(id=pid, T_world_cam=T, room=room))
    walls = walls_from_json(data, {r.id for r in rooms})
    openings = openings_from_json(data, {r.id for r in rooms}, walls)
    scene = Scene(
        name=name, panoramas=panos, rooms=rooms, metadata=metadata, units=units, walls=walls, openings=openings
    )
    return scene, images


def _rel_name(root: Path, path: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


def _check_scene_file(root: Path, path: Path, name: str, what: str, missing: str = "") -> None:
    """Refuse (one line naming the file) a scene file that is missing, a link, a FIFO or a device."""
    link = link_below(root, path)
    if link is not None:
        raise SceneFormatError(
            f"{_rel_name(root, link)}: is a symbolic link; a scene's files must be plain files inside the scene "
            "folder (copy the file in)"
        )
    kind = describe(path)
    if kind is None:
        raise SceneFormatError(missing or f"{name}: {what} not found")
    if kind != "a regular file":
        raise SceneFormatError(f"{name}: {what} is {kind}, not a regular file")


def _map_files(root: Path, pid: str) -> dict[str, Path]:
    files = {kind: root / kind / f"{pid}.png" for kind in MAP_KINDS}
    files["layout"] = root / "layout" / f"{pid}.json"
    for name, path in files.items():
        if os.path.lexists(path):
            _check_scene_file(root, path, _rel_name(root, path), f"{name} file")
    return {k: v for k, v in files.items() if v.is_file()}


def load_panorama(pano: Panorama, root: str | Path | None = None) -> Panorama:
    """Decode the images of a panorama read with ``load_images=False`` (in place).

    Loads ``pano.image`` from ``pano.image_path`` and each map in
    ``pano.files`` (``"semantic"`` -> ``(H, W)`` uint8,
    ``"depth"``/``"layout_depth"`` -> ``(H, W)`` float32 metres, 0 unknown),
    validating sizes against the image. Arrays already loaded are kept.

    Args:
        pano: the panorama.
        root: the scene folder, only used to name files in errors.

    Returns:
        ``pano`` itself.

    Raises:
        SceneFormatError: a file is missing, unreadable, or of the wrong size/type.
    """
    base = Path(root) if root is not None else None

    def nm(p: Path) -> str:
        return _rel_name(base, p) if base is not None else str(p)

    if pano.image is None:
        if pano.image_path is None:
            raise SceneFormatError(f"panorama {pano.id!r}: no image and no image_path")
        name = nm(Path(pano.image_path))
        try:  # the one panorama reader: header checked first (2:1, 64 x 32 to 8192 x 4096), any PNG mode to RGB
            pano.image = read_rgb_panorama(pano.image_path, "image", formats=("PNG",), name=name)
        except FileNotFoundError:
            raise SceneFormatError(f"{name}: file not found") from None
        except ValueError as e:
            raise SceneFormatError(str(e)) from None
    h, w = pano.image.shape[:2]
    files: dict[str, Path] = pano.files
    for kind in MAP_KINDS:
        if getattr(pano, kind) is not None or kind not in files:
            continue
        name = nm(files[kind])
        arr = read_png(files[kind], name, kind)
        if arr.shape != (h, w):
            raise SceneFormatError(
                f"{name}: map is {arr.shape[1]}x{arr.shape[0]} but the image is {w}x{h}; sizes must match"
            )
        setattr(pano, kind, arr if kind == "semantic" else mm_to_metres(arr))
    return pano


def read_scene(path: str | os.PathLike[str], load_images: bool = True) -> Scene:
    """Read a scene folder (see the module docstring and docs/design.md).

    Args:
        path: the scene folder (holding ``scene.json``).
        load_images: decode the PNGs (``image`` ``(H, W, 3)`` uint8 RGB, alpha
            dropped, grey expanded to 3 channels; ``semantic`` ``(H, W)`` uint8;
            ``depth``/``layout_depth`` ``(H, W)`` float32 metres, 0 = unknown).
            When false only paths are set (``image_path``,
            ``files``); sizes are still validated from the PNG
            headers. Use :func:`load_panorama` to decode later.

    Returns:
        The :class:`Scene` (rooms with counter-clockwise polygons). Each
        panorama has ``image_path`` and ``files`` set; ``layout`` /
        ``layout_info`` when ``layout/<id>.json`` exists.

    Raises:
        SceneFormatError: naming the file and the field that break the format.
    """
    root = Path(path)
    scene, images = _parse_scene_json(root)
    validate_scene(scene)
    for pano, img_path in zip(scene.panoramas, images, strict=True):
        pano.image_path = img_path
        name = _rel_name(root, img_path)
        missing = f"{name}: image file not found (panorama {pano.id!r})"
        _check_scene_file(root, img_path, name, f"image file (panorama {pano.id!r})", missing)
        files = _map_files(root, pano.id)
        pano.files = files
        if load_images:
            load_panorama(pano, root)
            h, w = pano.image.shape[:2]  # type: ignore[union-attr]
        else:
            h, w = png_size(img_path, name)
            try:
                check_panorama_size(w, h, name)
            except ValueError as e:
                raise SceneFormatError(str(e)) from None
            for kind in MAP_KINDS:
                if kind in files:
                    mname = _rel_name(root, files[kind])
                    mh, mw = png_size(files[kind], mname)
                    if (mh, mw) != (h, w):
                        raise SceneFormatError(f"{mname}: map is {mw}x{mh} but the image is {w}x{h}; sizes must match")
        if "layout" in files:
            lname = _rel_name(root, files["layout"])
            try:
                layout, info = read_horizonnet_json(files["layout"], h, w, source=lname)
            except ValueError as e:
                raise SceneFormatError(str(e)) from None
            pano.layout = layout
            pano.layout_info = info
    return scene


# ----------------------------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------------------------


def _fmt_json(obj: Any) -> str:
    return json.dumps(obj, indent=2, ensure_ascii=True, allow_nan=False) + "\n"


def _scene_json(scene: Scene) -> str:
    rooms = []
    for i, r in enumerate(scene.rooms):
        poly = _ccw_polygon(r.floor_polygon, f"rooms[{i}].floor_polygon")
        rooms.append(
            {
                "id": r.id,
                "floor_z": float(r.floor_z),
                "ceiling_z": float(r.ceiling_z),
                "floor_polygon": [[float(x), float(y)] for x, y in poly],
            }
        )
    panos = []
    for p in scene.panoramas:
        entry: dict[str, Any] = {
            "id": p.id,
            "image": f"rgb/{p.id}.png",
            "T_world_cam": [[float(c) for c in row] for row in np.asarray(p.T_world_cam, dtype=np.float64)],
        }
        if p.room is not None:
            entry["room"] = p.room
        panos.append(entry)
    out: dict[str, Any] = {"version": SCENE_VERSION, "units": scene.units, "name": scene.name}
    metadata = metadata_for_json(scene)
    if metadata:
        out["metadata"] = metadata
    out["panoramas"] = panos
    out["rooms"] = rooms
    out.update(storey_truth_json(scene))
    try:
        return _fmt_json(out)
    except (TypeError, ValueError) as e:
        raise _err("metadata", f"not JSON-serialisable ({e})") from None


def _image_for_write(p: Panorama, name: str) -> np.ndarray:
    img = p.image
    if img is None:
        if p.image_path is None:
            raise SceneFormatError(f"{name}: panorama {p.id!r} has no image (None) and no image_path")
        img = read_png(Path(p.image_path), str(p.image_path), "rgb")
    img = np.asarray(img)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise SceneFormatError(f"{name}: image must be (H, W, 3) uint8 RGB, got {img.dtype} {img.shape}")
    h, w = img.shape[:2]
    if h <= 0 or w != 2 * h:
        raise SceneFormatError(_size_msg(name, h, w))
    return img


def _map_for_write(p: Panorama, kind: str, h: int, w: int, name: str) -> np.ndarray | None:
    arr = getattr(p, kind)
    if arr is None:
        src = p.files.get(kind)
        if src is None:
            return None
        raw = read_png(Path(src), str(src), kind)
        arr = raw if kind == "semantic" else mm_to_metres(raw)
    arr = np.asarray(arr)
    if arr.shape != (h, w):
        raise SceneFormatError(f"{name}: map is {arr.shape} but the image is ({h}, {w}); sizes must match")
    if kind == "semantic":
        if not np.issubdtype(arr.dtype, np.integer):
            raise SceneFormatError(f"{name}: class ids must be integers, got {arr.dtype}")
        if arr.size and (arr.min() < 0 or arr.max() > 255):
            raise SceneFormatError(f"{name}: class ids must be in [0, 255]")
        return arr.astype(np.uint8)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise SceneFormatError(f"{name}: expected a real-valued range map in metres, got {arr.dtype}")
    return metres_to_mm(arr)


def write_scene_files(scene: Scene, tmp: Path) -> None:
    """The files of a validated ``scene`` into the empty staging folder ``tmp`` (what :func:`write_scene` stages)."""
    scene_json = _scene_json(scene)  # fails early on unserialisable metadata
    (tmp / "rgb").mkdir()
    for p in scene.panoramas:
        rgb_name = f"rgb/{p.id}.png"
        img = _image_for_write(p, rgb_name)
        h, w = img.shape[:2]
        write_png(tmp / rgb_name, img)
        for kind in MAP_KINDS:
            name = f"{kind}/{p.id}.png"
            arr = _map_for_write(p, kind, h, w, name)
            if arr is not None:
                (tmp / kind).mkdir(exist_ok=True)
                write_png(tmp / name, arr)
        layout = p.layout
        if isinstance(layout, Layout2D):
            name = f"layout/{p.id}.json"
            if (layout.height, layout.width) != (h, w):
                raise SceneFormatError(
                    f"{name}: the layout is for a {layout.width}x{layout.height} image but the image is {w}x{h}"
                )
            info = p.layout_info
            (tmp / "layout").mkdir(exist_ok=True)
            write_horizonnet_json(layout, tmp / name, z0=info.get("z0"), z1=info.get("z1"))
    (tmp / "scene.json").write_text(scene_json, encoding="utf-8", newline="\n")


def write_scene(scene: Scene, path: str | os.PathLike[str], overwrite: bool = False) -> Path:
    """Write ``scene`` as a scene folder, atomically and deterministically.

    The scene is validated first (:func:`validate_scene`, then every image and
    map while writing); everything is written into a temporary sibling folder
    that is renamed to ``path`` at the end, so a failure leaves neither
    ``path`` nor the temporary folder behind. Panoramas read with
    ``load_images=False`` are decoded from their source files.

    Args:
        scene: the scene; ``image`` ``(H, W, 3)`` uint8 with ``W = 2H``,
            ``semantic`` ``(H, W)`` integer ids in ``[0, 255]``, ``depth`` /
            ``layout_depth`` ``(H, W)`` metres (stored as uint16 mm, see the
            module docstring), ``layout`` an optional :class:`Layout2D`.
        path: the folder to create.
        overwrite: replace an existing scene folder (only after the new one is
            complete). Only a scene folder that layoutmvs wrote and that holds
            nothing else is replaced (:func:`~layoutmvs.io.outdir.check_output`).

    Returns:
        ``path`` as a :class:`Path`.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false, or it is
            not a scene folder that layoutmvs wrote holding nothing else.
        SceneFormatError: the scene breaks the format (message names file and field).
    """
    path = Path(path)
    check_output(path, "scene", overwrite, what="scene folder")
    validate_scene(scene)
    with staged_output(path, "scene", overwrite, what="scene folder") as tmp:
        write_scene_files(scene, tmp)
    return path
