r"""Pose files of ``layoutmvs import poses`` (docs/design.md, "Pose files for ``layoutmvs import poses``").

JSON::

    {"units": "m",
     "panoramas": [
       {"image": "a.jpg", "id": "a", "x": 0.0, "y": 0.0, "z": 1.5, "yaw_deg": 0.0, "room": "r0"},
       {"image": "b.jpg", "T_world_cam": [[1, 0, 0, 3.5], [0, 1, 0, 0], [0, 0, 1, 1.5], [0, 0, 0, 1]]}
     ]}

or CSV with a header row ``image,x,y,z,yaw_deg[,room][,id]`` (any column order, one panorama a row).

**JSON or CSV.** A ``.json`` suffix means JSON and a ``.csv`` suffix CSV; any other suffix is decided by
the first non-space character of the text (``{`` or ``[``: JSON, else CSV). JSON is parsed by
:func:`~layoutmvs.io.jsonfile.parse_json_text` (nested at most 64 deep, finite numbers only) and its top
level must be an object with ``panoramas`` (a top-level list is refused as JSON, never read as CSV). The
file may be at most :data:`~layoutmvs.io.jsonfile.MAX_JSON_BYTES` long, UTF-8 (a byte-order mark is
allowed).

**Images.** ``image`` is a relative path inside the panoramas folder written with ``/``: absolute paths,
``..`` components and backslashes are refused here, and :func:`~layoutmvs.io.images.resolve_inside`
(at import) refuses a name that resolves, through symbolic links, outside the folder.

A pose is either a full ``T_world_cam`` (4x4, camera to world, docs/design.md frames: camera +x = the
image's centre column, +y left, +z up; world +z up) or a levelled tripod ``x, y, z, yaw_deg``:
the rotation is ``yaw_deg`` degrees about +z (counter-clockwise seen from above), then the translation
``(x, y, z)``. ``id`` defaults to the image's file stem with every run of characters outside
``[A-Za-z0-9_.-]`` replaced by ``_``. Errors name the file, the entry (``panoramas[i]``) or row
(``row n``, the header being row 1) and the field.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.formats.validate import MAX_ID_LENGTH, pano_id_problem
from layoutmvs.io.images import check_image_name
from layoutmvs.io.jsonfile import parse_json_text, read_text_file

__all__ = ["UNITS", "PoseEntry", "sanitise_id", "finite_number", "read_pose_file"]

#: Length units of pose files -> metres per unit (``camera-heights`` is kept as is).
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "ft": 0.3048, "camera-heights": 1.0}


def sanitise_id(stem: str) -> str:
    """A panorama id from a file stem: runs outside ``[A-Za-z0-9_.-]`` become ``_`` (never ``.``/``..``/empty)."""
    pid = re.sub(r"[^A-Za-z0-9_.-]+", "_", stem)[:MAX_ID_LENGTH]
    return pid if pid not in ("", ".", "..") else "pano"


@dataclass
class PoseEntry:
    """One panorama of a pose file: its image (relative to the panoramas folder), id, pose (in the file's
    units), optional room label and where it was written (``panoramas[i]`` or ``row n``)."""

    image: str
    id: str
    T_world_cam: np.ndarray
    room: str | None
    where: str


def finite_number(value: Any, where: str) -> float:
    """``value`` (a number, or a string holding one) as a finite float; else ``ValueError("<where>: ...")``."""
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise ValueError(f"{where}: expected a number, got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(float(value)):
        raise ValueError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _yaw_pose(x: float, y: float, z: float, yaw_deg: float) -> np.ndarray:
    a = math.radians(yaw_deg)
    T = np.eye(4)
    T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    T[:3, 3] = [x, y, z]
    return T


def _matrix_pose(value: Any, where: str) -> np.ndarray:
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{where}: expected a 4x4 matrix of numbers") from None
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"{where}: expected a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if (
        np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-6
        or np.abs(R.T @ R - np.eye(3)).max() > 1e-4
        or abs(np.linalg.det(R) - 1) > 1e-4
    ):
        raise ValueError(f"{where}: not an SE(3) pose (rotation must be orthonormal with det 1, last row 0 0 0 1)")
    return T


def _entry(raw: Mapping[str, Any], where: str, csv_row: bool) -> PoseEntry:
    def field(key: str) -> str:
        return f"{where}: {key}" if csv_row else f"{where}.{key}"

    image = raw.get("image")
    if not isinstance(image, str) or not image.strip():
        raise ValueError(f"{field('image')}: expected a non-empty file name, got {image!r}")
    image = check_image_name(image.strip(), field("image"), "PANOS_DIR")
    pid = raw.get("id")
    if pid is None or pid == "":
        pid = sanitise_id(Path(image).stem)
    elif pano_id_problem(pid) is not None:
        raise ValueError(f"{field('id')}: {pano_id_problem(pid)}")
    room = raw.get("room")
    if room == "":
        room = None
    if room is not None and not isinstance(room, str):
        raise ValueError(f"{field('room')}: expected a string, got {room!r}")
    if not csv_row and "T_world_cam" in raw:
        T = _matrix_pose(raw["T_world_cam"], field("T_world_cam"))
    else:
        vals = []
        for key in ("x", "y", "z", "yaw_deg"):
            if key not in raw or raw[key] is None:
                raise ValueError(f"{field(key)}: missing (give x, y, z, yaw_deg or T_world_cam)")
            vals.append(finite_number(raw[key], field(key)))
        T = _yaw_pose(*vals)
    return PoseEntry(image=image, id=pid, T_world_cam=T, room=room, where=where)


def _is_json(path: Path, text: str) -> bool:
    suffix = path.suffix.lower()
    if suffix in (".json", ".csv"):
        return suffix == ".json"
    return text.lstrip()[:1] in ("{", "[")


def _read_csv(path: Path, text: str) -> list[PoseEntry]:
    entries: list[PoseEntry] = []
    reader = csv.DictReader(text.splitlines())
    try:
        header = [h.strip() for h in (reader.fieldnames or [])]
        missing = [k for k in ("image", "x", "y", "z", "yaw_deg") if k not in header]
        if missing:
            raise ValueError(f"{path}: row 1 (header): missing column(s) {', '.join(missing)}")
        reader.fieldnames = header
        for row in reader:
            where = f"{path}: row {reader.line_num}"
            if None in row:
                raise ValueError(f"{where}: more fields than the header has")
            if not any((v or "").strip() for v in row.values()):
                continue
            entries.append(_entry({k: (v or "").strip() for k, v in row.items()}, where, csv_row=True))
    except csv.Error as e:  # a field over csv.field_size_limit(), a NUL byte...
        raise ValueError(f"{path}: row {reader.line_num}: not readable as CSV ({e})") from None
    return entries


def _read_json(path: Path, text: str) -> tuple[list[PoseEntry], str | None]:
    data = parse_json_text(text, str(path))
    if not isinstance(data, dict):
        kind = {list: "a list"}.get(type(data), type(data).__name__)
        raise ValueError(f"{path}: expected an object with 'panoramas' (a list of panorama entries), got {kind}")
    if not isinstance(data.get("panoramas"), list):
        raise ValueError(f"{path}: panoramas: expected a list of panorama entries")
    units = None
    if "units" in data:
        units = data["units"]
        if not isinstance(units, str) or units not in UNITS:
            raise ValueError(f"{path}: units: expected one of {', '.join(UNITS)}, got {units!r}")
    entries = []
    for i, raw in enumerate(data["panoramas"]):
        where = f"{path}: panoramas[{i}]"
        if not isinstance(raw, dict):
            raise ValueError(f"{where}: expected an object")
        entries.append(_entry(raw, where, csv_row=False))
    return entries, units


def read_pose_file(path: str | os.PathLike[str]) -> tuple[list[PoseEntry], str | None]:
    """Read a pose file (JSON or CSV, see the module docstring).

    Returns:
        ``(entries, units)``: poses in the file's units and the file's ``units`` (``None`` when absent;
        CSV files have none).

    Raises:
        FileNotFoundError: no such file. ValueError: naming the file, the entry or row and the field.
    """
    path = Path(path)
    text = read_text_file(path, "pose file", encoding="utf-8-sig")
    units: str | None = None
    if _is_json(path, text):
        entries, units = _read_json(path, text)
    else:
        entries = _read_csv(path, text)
    if not entries:
        raise ValueError(f"{path}: no panoramas")
    seen: dict[str, PoseEntry] = {}
    for e in entries:
        other = seen.get(e.id.lower())
        if other is not None:
            raise ValueError(f"{e.where}: id {e.id!r} is already used by {other.where.split(': ', 1)[-1]}")
        seen[e.id.lower()] = e
    return entries, units
