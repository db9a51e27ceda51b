"""The reconstruction folder: the one reader and the one writer of what ``reconstruct`` and ``fuse`` write.

``summary.json``, ``views/<id>.json`` and ``views/<id>.layout_depth.png`` (and a fused folder's
``scene_layout.json``): :func:`write_view` / :func:`write_summary` write the typed records of
:mod:`layoutmvs.formats.record_types` (so every file round-trips byte for byte), :func:`read_reconstruction`
reads a folder back as a :class:`~layoutmvs.formats.record_types.Reconstruction`, checking every file once
(:mod:`layoutmvs.formats.record_rules`, :func:`check_scene_layout`) and every record against the summary's
:func:`scene_identity` (:func:`check_scene_identity`, :func:`check_same_scene`). The folder's layout, the
fields and the checks are docs/design.md's, section "Reconstruction output". Each failure is one
``ValueError`` naming the file, the field and the rule.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from layoutmvs.formats.record_rules import check_record, check_summary, identity_map
from layoutmvs.formats.record_types import (
    FailedView,
    Reconstruction,
    ReconstructionSummary,
    ViewRecord,
    view_from_json,
)
from layoutmvs.formats.scene import check_units
from layoutmvs.formats.validate import (
    MAX_ID_LENGTH,
    check_number,
    check_pano_id,
    check_polygon,
    check_vector,
    id_list_problem,
)
from layoutmvs.io.jsonfile import read_json_file
from layoutmvs.io.png16 import metres_to_mm, read_range_png, write_png

__all__ = [
    "SUMMARY",
    "VIEWS",
    "write_json",
    "write_view",
    "write_summary",
    "record_path",
    "range_path",
    "check_scene_layout",
    "read_view",
    "read_reconstruction",
    "read_scene_layout",
    "read_view_range",
    "scene_identity",
    "check_scene_identity",
    "check_same_scene",
]

SUMMARY = "summary.json"
VIEWS = "views"
SCENE_LAYOUT = "scene_layout.json"
_POSE_ATOL = 1e-6


def write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Deterministic JSON (indent 2, ASCII, no NaN) with a final newline."""
    Path(path).write_text(json.dumps(obj, indent=2, ensure_ascii=True, allow_nan=False) + "\n", encoding="utf-8")


def record_path(folder: str | os.PathLike[str], pano_id: str) -> Path:
    """``folder/views/<id>.json``."""
    return Path(folder) / VIEWS / f"{pano_id}.json"


def range_path(folder: str | os.PathLike[str], pano_id: str) -> Path:
    """``folder/views/<id>.layout_depth.png``."""
    return Path(folder) / VIEWS / f"{pano_id}.layout_depth.png"


def write_view(
    folder: str | os.PathLike[str],
    record: ViewRecord | FailedView | Mapping[str, Any],
    layout_range: Any = None,
) -> ViewRecord | FailedView:
    """Write one panorama's ``views/<id>.json`` and, for a reconstructed one, its layout range.

    Args:
        folder: the reconstruction folder (``views/`` is created).
        record: a :class:`ViewRecord`, a :class:`FailedView`, or a record dict (e.g.
            :func:`~layoutmvs.methods.record_builder.record_from_estimate`'s; ``{"pano_id", "status": "failed",
            "error"}`` for a failure), read through the types first.
        layout_range: ``(H, W)`` metres (stored as uint16 mm) of a :class:`ViewRecord`; none for a failure.

    Returns:
        The typed record written.

    Raises:
        ValueError: a malformed record (:func:`~layoutmvs.formats.record_rules.check_record`), naming the file and
            the field: what is written is always what :func:`read_reconstruction` accepts.
    """
    if isinstance(record, Mapping):
        pid = record.get("pano_id")
        where = f"{VIEWS}/{pid}.json" if isinstance(pid, str) and len(pid) <= MAX_ID_LENGTH else "a record"
        record = view_from_json(record, where)
        data = record.to_json()
    else:
        data = record.to_json()
        if isinstance(record, ViewRecord):
            check_record(data, f"{VIEWS}/{check_pano_id(record.pano_id, 'a record: pano_id')}.json")
    if isinstance(record, ViewRecord) and layout_range is None:
        raise TypeError(f"write_view({record.pano_id!r}): a reconstructed view needs its layout range")
    if isinstance(record, FailedView) and layout_range is not None:
        raise TypeError(f"write_view({record.pano_id!r}): a failed view has no layout range")
    (Path(folder) / VIEWS).mkdir(exist_ok=True)
    write_json(record_path(folder, record.pano_id), data)
    if isinstance(record, ViewRecord):
        write_png(range_path(folder, record.pano_id), metres_to_mm(layout_range))
    return record


def write_summary(folder: str | os.PathLike[str], summary: ReconstructionSummary | Mapping[str, Any]) -> None:
    """Write ``folder/summary.json`` of a :class:`ReconstructionSummary` (or of a summary dict, read through
    :meth:`ReconstructionSummary.from_json` first: checked, its keys in their order)."""
    if isinstance(summary, Mapping):
        summary = ReconstructionSummary.from_json(summary, SUMMARY)
    else:
        check_summary(summary.to_json(), SUMMARY)
    write_json(Path(folder) / SUMMARY, summary.to_json())


def check_scene_layout(scene_layout: Any, where: str, ids: Any = None) -> None:
    """Raise ``ValueError`` naming ``where`` and the field unless ``scene_layout`` is a well-formed fused scene
    (``scene_layout.json``): ``units`` (when present) one of :data:`~layoutmvs.formats.scene.SCENE_UNITS`,
    ``rooms``, each with a string ``id``, ``views`` (panorama ids, of ``ids`` when
    given), ``floor_z`` < ``ceiling_z``, a simple ``floor_polygon`` of 3 to ``MAX_CORNERS`` corners and
    ``walls`` (a finite 2 x 2 ``segment``, a unit ``normal``, a finite ``distance``, ``views``)."""
    if not isinstance(scene_layout, Mapping) or not isinstance(scene_layout.get("rooms"), list):
        raise ValueError(f"{where}: expected a 'rooms' list")
    if "units" in scene_layout:
        check_units(scene_layout["units"], f"{where}: units")
    for r, room in enumerate(scene_layout["rooms"]):
        f = f"{where}: rooms[{r}]"
        if not isinstance(room, Mapping):
            raise ValueError(f"{f}: expected a JSON object")
        rid = room.get("id")
        if not isinstance(rid, str) or not rid or len(rid) > MAX_ID_LENGTH:
            raise ValueError(f"{f}.id: expected a room id (a string of 1 to {MAX_ID_LENGTH} characters)")
        problem = id_list_problem(room.get("views", []), ids)
        if problem is not None:
            raise ValueError(f"{f}.views: {problem}")
        fz = check_number(room.get("floor_z"), f"{f}.floor_z")
        cz = check_number(room.get("ceiling_z"), f"{f}.ceiling_z")
        if not cz > fz:
            raise ValueError(f"{f}.ceiling_z: ceiling_z = {cz:g} must be above floor_z = {fz:g}")
        check_polygon(room.get("floor_polygon"), f"{f}.floor_polygon")
        walls = room.get("walls", [])
        if not isinstance(walls, list):
            raise ValueError(f"{f}.walls: expected a list")
        for k, wall in enumerate(walls):
            fw = f"{f}.walls[{k}]"
            if not isinstance(wall, Mapping):
                raise ValueError(f"{fw}: expected a JSON object")
            seg = wall.get("segment")
            if not (isinstance(seg, list) and len(seg) == 2):
                raise ValueError(f"{fw}.segment: expected two [x, y] points")
            for j, pt in enumerate(seg):
                check_vector(pt, 2, f"{fw}.segment[{j}]")
            n = check_vector(wall.get("normal"), 3, f"{fw}.normal")
            if abs(np.linalg.norm(n) - 1) > 1e-3:
                raise ValueError(f"{fw}.normal: must be a unit 3-vector")
            check_number(wall.get("distance"), f"{fw}.distance")
            problem = id_list_problem(wall.get("views", []), ids)
            if problem is not None:
                raise ValueError(f"{fw}.views: {problem}")


def read_scene_layout(folder: str | os.PathLike[str], ids: Any = None) -> dict[str, Any] | None:
    """``folder/scene_layout.json`` (a fused reconstruction's scene), checked (:func:`check_scene_layout`);
    ``None`` when the folder has none."""
    path = Path(folder) / SCENE_LAYOUT
    if not path.is_file():
        return None
    data = read_json_file(path, "fused scene layout", dict)
    check_scene_layout(data, str(path), ids)
    return cast(dict[str, Any], data)  # read as a dict


def scene_identity(name: str, panoramas: Sequence[tuple[str, Any, tuple[int, int]]]) -> dict[str, Any]:
    """``{"name", "panoramas": [{"id", "T_world_cam", "image_size"}]}`` of ``(id, pose, (H, W))`` triples."""
    return {
        "name": str(name),
        "panoramas": [
            {
                "id": str(pid),
                "T_world_cam": [[float(c) for c in row] for row in np.asarray(T, dtype=np.float64)],
                "image_size": [int(size[0]), int(size[1])],
            }
            for pid, T, size in panoramas
        ],
    }


def _compare(ident: dict[str, Any], pid: str, T: Any, size: Any, where: str, other: str) -> None:
    if pid not in ident:
        raise ValueError(f"{where}: panorama {pid!r} is not in {other}")
    T0, size0 = ident[pid]
    if tuple(int(s) for s in size) != tuple(size0):
        raise ValueError(f"{where}: panorama {pid!r} is {size0[1]}x{size0[0]} in {other} but {size[1]}x{size[0]} here")
    if not np.allclose(np.asarray(T, dtype=np.float64), T0, atol=_POSE_ATOL, rtol=0):
        raise ValueError(f"{where}: the pose of panorama {pid!r} differs from {other}'s")


def _identity(summary: ReconstructionSummary | Mapping[str, Any]) -> Any:
    return summary.scene_identity if isinstance(summary, ReconstructionSummary) else summary.get("scene_identity")


def check_scene_identity(summary: ReconstructionSummary | Mapping[str, Any], scene: Any, where: str) -> None:
    """Raise ``ValueError`` unless the reconstruction ``summary`` was made from ``scene`` (a :class:`Scene`).

    Same panorama ids, the same poses (to 1e-6) and the same image sizes (read from the PNG headers).
    """
    from PIL import Image

    ident = identity_map(_identity(summary), where)
    ids = {p.id for p in scene.panoramas}
    missing = sorted(set(ident) - ids)
    if missing:
        raise ValueError(
            f"{where}: was made from another scene: panorama(s) {missing[:3]} are not in scene {scene.name!r}"
        )
    extra = sorted(ids - set(ident))
    if extra:
        raise ValueError(f"{where}: holds no prediction for panorama(s) {extra[:3]} of scene {scene.name!r}")
    for p in scene.panoramas:
        if p.image is not None:
            size = p.image.shape[:2]
        else:
            with Image.open(p.image_path) as im:
                size = (im.size[1], im.size[0])
        _compare(ident, p.id, p.T_world_cam, size, where, f"scene {scene.name!r}")


def check_same_scene(
    summary: ReconstructionSummary | Mapping[str, Any],
    other: ReconstructionSummary | Mapping[str, Any],
    where: str,
    other_name: str,
) -> None:
    """Raise ``ValueError`` unless two reconstruction summaries were made from the same scene.

    Same panorama ids, the same poses (to 1e-6) and the same image sizes in their ``scene_identity``.
    """
    mine = identity_map(_identity(summary), where)
    theirs = identity_map(_identity(other), other_name)
    if set(mine) != set(theirs):
        diff = sorted(set(mine) ^ set(theirs))
        raise ValueError(f"{where}: was made from another scene than {other_name} (panorama(s) {diff[:3]} differ)")
    for pid, (T, size) in mine.items():
        try:
            _compare(theirs, pid, T, (size[0], size[1]), "", "the other")
        except ValueError as e:
            detail = str(e).removeprefix(": ")
            raise ValueError(f"{where}: was made from another scene than {other_name} ({detail})") from None


def read_view(
    folder: str | os.PathLike[str], pano_id: str, what: str = "reconstruction record"
) -> ViewRecord | FailedView:
    """``folder/views/<pano_id>.json``, read and checked: a :class:`ViewRecord`, or a :class:`FailedView` when
    its ``status`` is ``"failed"``.

    Raises:
        FileNotFoundError: no such record.
        ValueError: not valid JSON, a malformed record, or a record whose ``pano_id`` is not its file's.
    """
    check_pano_id(pano_id, f"{folder}: pano_id")
    rp = record_path(folder, pano_id)
    rec = view_from_json(read_json_file(rp, what, dict), str(rp))
    if rec.pano_id != pano_id:
        raise ValueError(f"{rp}: pano_id: holds panorama {rec.pano_id!r}, not {pano_id!r} (its file name)")
    return rec


def read_reconstruction(folder: str | os.PathLike[str]) -> Reconstruction:
    """A finished reconstruction folder: its summary, its records (in the summary's order) and its failures.

    The summary and every record are checked (:meth:`ReconstructionSummary.from_json`,
    :meth:`ViewRecord.from_json`), and every record must match the summary's scene identity. A panorama
    the run could not reconstruct (``summary.failed``) is a :class:`FailedView`: its ``views/<id>.json``
    when the folder has one (a ``reconstruct`` folder), else the summary's entry (a fused folder).

    Raises:
        FileNotFoundError: no folder, no ``summary.json`` (an unfinished run), a missing record.
        ValueError: a file that is not valid JSON, a malformed summary or record, a record whose ``pano_id``
            is not its file's (or a failed view's record where the summary lists a reconstructed one), a
            record of another scene.
    """
    pred = Path(folder)
    if not pred.is_dir():
        raise FileNotFoundError(f"reconstruction folder {str(pred)!r}: no such folder")
    path = pred / SUMMARY
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found; {str(pred)!r} is not a finished reconstruction")
    summary = ReconstructionSummary.from_json(read_json_file(path, "reconstruction summary", dict), str(path))
    ident = identity_map(summary.scene_identity, str(path))  # every id is of the scene identity: none leaves views/
    views = []
    for pid in summary.panorama_ids:
        rp = record_path(pred, pid)
        rec = read_view(pred, pid, "reconstruction record (the summary lists it)")
        if not isinstance(rec, ViewRecord):
            raise ValueError(
                f"{rp}: status: the record of a failed panorama, but the summary lists it as reconstructed"
            )
        unknown = [i for i in rec.source_ids if i not in ident]
        if unknown:
            raise ValueError(f"{rp}: source_ids: panorama {unknown[0]!r} is not in the summary's scene_identity")
        _compare(ident, rec.pano_id, rec.T_world_cam, rec.image_size, str(rp), "the summary's scene")
        views.append(rec)
    failed = []
    for entry in summary.failed:
        pid = str(entry["id"])
        if record_path(pred, pid).is_file():
            fv = read_view(pred, pid, "failed panorama's record (the summary lists it)")
            if not isinstance(fv, FailedView):
                raise ValueError(f"{record_path(pred, pid)}: status: the summary lists panorama {pid!r} as failed")
        else:
            fv = FailedView(pid, str(entry.get("error", "")))
        failed.append(fv)
    return Reconstruction(pred, summary, views, failed)


def read_view_range(folder: str | os.PathLike[str], pano_id: str, shape: tuple[int, int]) -> np.ndarray:
    """The layout range ``(H, W)`` float64 metres of one panorama of a reconstruction (0 unknown)."""
    path = range_path(folder, pano_id)
    return read_range_png(path, str(path), shape)
