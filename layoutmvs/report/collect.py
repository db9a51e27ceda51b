"""What a report shows, read and checked: the reconstructions, their scene, the truth, the fused rooms.

:func:`load_reconstruction` reads one reconstruction folder (:mod:`layoutmvs.formats.reconstruction_io`) with its
layouts and layout ranges, and its fused scene (``scene_layout.json`` of a fused folder, else the
per-view layouts fused here with :func:`~layoutmvs.fusion.fuse.fuse_records`' defaults, which the
page says). :func:`find_scene` gives the scene the reconstruction was made from (``--scene``, else the
folder its summary names, when it still exists and matches). :func:`view_truth` gives a panorama's
true layout and layout range when the scene has its room. :func:`room_solve_data` gives the room solve's
groups (``summary.json``'s ``room_solve``) with the records that hold its element fields (a fused folder's
records keep only the fused planes: then its source reconstruction's, when it still exists and matches).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.eval.layout3d_eval import true_layout_range
from layoutmvs.formats.folder import read_scene
from layoutmvs.formats.reconstruction_io import (
    check_same_scene,
    check_scene_identity,
    read_reconstruction,
    read_scene_layout,
    read_view_range,
)
from layoutmvs.formats.record_types import Reconstruction, ReconstructionSummary, ViewRecord
from layoutmvs.formats.scene import Scene
from layoutmvs.fusion.fuse import fuse_records
from layoutmvs.io.images import read_rgb_panorama
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.room_layout import room_to_layout2d

__all__ = [
    "ReportedReconstruction",
    "Truth",
    "load_reconstruction",
    "find_scene",
    "check_compare",
    "view_truth",
    "element_camera_distances",
    "cost_curves",
    "load_image",
    "RoomSolveData",
    "room_solve_data",
    "has_room_solve_fields",
]


@dataclass
class ReportedReconstruction:
    """One reconstruction folder, read, with what the report adds.

    Attributes:
        label: the name shown on the page (the method, made unique).
        recon: the folder, read (:func:`~layoutmvs.formats.reconstruction_io.read_reconstruction`).
        records: the records by panorama id, in the summary's order.
        layouts: per panorama id the 2D layout used (:class:`Layout2D` at the record's image size).
        scene_layout: the fused scene (``rooms``...), ``None`` when fusion failed.
        fused_here: ``scene_layout`` was computed by the report (the folder is not a fused one).
        fusion_note: why there is no fused scene, or how it was made.
    """

    label: str
    recon: Reconstruction
    records: dict[str, ViewRecord]
    layouts: dict[str, Layout2D]
    scene_layout: dict[str, Any] | None
    fused_here: bool
    fusion_note: str
    _ranges: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def folder(self) -> Path:
        return self.recon.folder

    @property
    def summary(self) -> ReconstructionSummary:
        return self.recon.summary

    @property
    def method(self) -> str:
        return str(self.summary.method or "?")

    def layout_range(self, pano_id: str) -> np.ndarray:
        """The predicted layout range ``(H, W)`` float64 metres (0 unknown) of one panorama."""
        if pano_id not in self._ranges:
            self._ranges[pano_id] = read_view_range(self.folder, pano_id, self.records[pano_id].image_size)
        return self._ranges[pano_id]


@dataclass
class Truth:
    """A panorama's ground truth: its room's 2D layout and layout range (``None`` where unknown)."""

    layout: Layout2D | None
    layout_label: str
    layout_range: np.ndarray | None
    camera_height: float | None
    ceiling_above: float | None


def load_reconstruction(folder: str | Path, label: str | None = None) -> ReportedReconstruction:
    """Read a reconstruction folder (see the module docstring).

    Raises:
        FileNotFoundError, ValueError: the folder is not a finished layoutmvs reconstruction (one line).
    """

    folder = Path(folder)
    if folder.is_dir() and not (folder / "summary.json").is_file():
        raise FileNotFoundError(
            f"{str(folder)!r}: not a reconstruction (no summary.json; expected a folder written by "
            "`layoutmvs reconstruct` or `layoutmvs fuse`)"
        )
    recon = read_reconstruction(folder)
    records = recon.views
    if not records:
        raise ValueError(f"{str(folder)!r}: the reconstruction holds no panorama (all failed)")
    layouts = {rec.pano_id: rec.layout_2d(f"{folder}: {rec.pano_id}") for rec in records}
    scene_layout = read_scene_layout(folder, set(recon.ids))
    if scene_layout is not None:
        fused_here, note = False, "the folder's fused scene (scene_layout.json, written by `layoutmvs fuse`)"
    else:
        fused_here = True
        try:
            scene_layout = fuse_records(records).scene
            note = "fused by the report with `layoutmvs fuse`'s default settings (the folder holds per-view layouts)"
        except ValueError as e:
            scene_layout, note = None, f"the per-view layouts could not be fused: {e}"
    return ReportedReconstruction(
        label or str(recon.method or folder.name),
        recon,
        {r.pano_id: r for r in records},
        layouts,
        scene_layout,
        fused_here,
        note,
    )


def find_scene(recon: ReportedReconstruction, scene_dir: str | Path | None) -> tuple[Scene | None, Path | None, str]:
    """The scene of ``recon``: ``(scene, folder, note)``.

    With ``scene_dir`` it must match the reconstruction (else ``ValueError``, one line). Without it the
    folder named by the summary's ``scene`` is used when it still exists and matches; else ``None``.
    """
    if scene_dir is not None:
        root = Path(scene_dir)
        if not (root / "scene.json").is_file():
            raise FileNotFoundError(f"--scene {str(root)!r}: not a scene folder (no scene.json)")
        scene = read_scene(root, load_images=False)
        check_scene_identity(recon.summary, scene, f"reconstruction {str(recon.folder)!r}")
        return scene, root, f"scene {str(root)!r} (--scene)"
    named = recon.summary.scene
    if isinstance(named, str) and (Path(named) / "scene.json").is_file():
        try:
            scene = read_scene(named, load_images=False)
            check_scene_identity(recon.summary, scene, "reconstruction")
        except ValueError as e:
            return None, None, f"the scene the summary names ({named}) no longer matches ({e}); pass --scene"
        return scene, Path(named), f"scene {named!r} (named by the reconstruction's summary)"
    return None, None, "no scene folder (pass --scene SCENE_DIR to see the panoramas and the truth)"


def check_compare(main: ReportedReconstruction, other: ReportedReconstruction, scene: Scene | None) -> None:
    """Raise ``ValueError`` unless ``other`` was made from the same scene as ``main``."""
    where = f"--compare {str(other.folder)!r}"
    if scene is not None:
        check_scene_identity(other.summary, scene, where)
    check_same_scene(other.summary, main.summary, where, f"the reconstruction {str(main.folder)!r}")


def view_truth(scene: Scene | None, pano_id: str, size: tuple[int, int]) -> Truth:
    """The truth of one panorama at ``size`` ``(H, W)``: from its room (layout and range), else the scene's
    own ``layout/<id>.json`` (a layout only, labelled as such), else nothing."""

    none = Truth(None, "", None, None, None)
    if scene is None:
        return none
    pano = next(p for p in scene.panoramas if p.id == pano_id)
    H, W = size
    if pano.room is not None and scene.rooms:
        room = scene.room(pano.room)
        try:
            layout = room_to_layout2d(room.floor_polygon, room.floor_z, room.ceiling_z, pano.T_world_cam, H, W)
        except ValueError:
            layout = None
        rng = true_layout_range(pano, room, H, W).numpy()
        cam_z = float(pano.T_world_cam[2, 3])
        return Truth(layout, "true layout (the scene's room)", rng, cam_z - room.floor_z, room.ceiling_z - cam_z)
    if pano.layout is not None:
        lay = pano.layout
        return Truth(lay if lay.height == H else lay.resized(H), "the scene's layout/<id>.json", None, None, None)
    return none


def element_camera_distances(record: ViewRecord) -> np.ndarray:
    """``(E,)`` each element's plane distance from the camera (m): ``d - n . t`` of the world plane."""
    return np.array([e.camera_distance(record.position) for e in record.elements])


def cost_curves(record: ViewRecord) -> list[tuple[np.ndarray, np.ndarray] | None] | None:
    """Per element ``(distances (D,), cost (D,))`` from ``method_info.cost_curves`` (camera frame), ``None``
    per element without a usable curve; ``None`` when the method wrote no curves."""
    info = record.method_info.get("cost_curves")
    if not isinstance(info, Mapping) or info.get("frame") != "camera":
        return None
    dist, cost = info.get("distance"), info.get("cost")
    if not isinstance(dist, list) or not isinstance(cost, list) or len(dist) != len(cost):
        return None
    out: list[tuple[np.ndarray, np.ndarray] | None] = []
    for d, c in zip(dist, cost, strict=True):
        try:
            d_arr = np.array([math.nan if x is None else x for x in d], dtype=np.float64)
            c_arr = np.array([math.nan if x is None else x for x in c], dtype=np.float64)
        except (TypeError, ValueError):
            out.append(None)
            continue
        ok = np.isfinite(d_arr) & np.isfinite(c_arr)
        out.append((d_arr[ok], c_arr[ok]) if d_arr.shape == c_arr.shape and ok.sum() >= 2 else None)
    return out


def load_image(scene: Scene | None, pano_id: str, max_width: int) -> np.ndarray | None:
    """The panorama's RGB ``(h, 2h, 3)`` uint8, shrunk (area) to at most ``max_width`` columns; ``None``
    without a scene."""
    from PIL import Image

    if scene is None:
        return None
    pano = next(p for p in scene.panoramas if p.id == pano_id)
    if pano.image is not None:
        im = Image.fromarray(pano.image)
    else:  # the scene folder's reader (its decode kept for this process: io.decode_cache)
        assert pano.image_path is not None  # read_scene sets every panorama's path
        im = Image.fromarray(read_rgb_panorama(pano.image_path, "image", formats=("PNG",)))
    if im.width > max_width:
        im = im.resize((max_width, max_width // 2), Image.Resampling.BOX)
    return np.asarray(im.convert("RGB"))


@dataclass
class RoomSolveData:
    """What the report draws of the room solve.

    Attributes:
        groups: ``summary.json``'s ``room_solve`` entries (one per room: ``views``, ``solved``, ``planes``...).
        records: per panorama id the record whose elements hold the room solve's fields (``prior_distance``,
            ``room_plane``...), in the summary's order.
        folder: the reconstruction folder they were read from.
        note: where they come from when not from the reported folder itself (else ``""``).
    """

    groups: list[dict[str, Any]]
    records: dict[str, ViewRecord]
    folder: Path
    note: str = ""


def has_room_solve_fields(record: ViewRecord) -> bool:
    """Whether every element of ``record`` holds a finite ``prior_distance`` (the room solve's record fields)."""
    for el in record.elements:
        d = el.extra.get("prior_distance")
        if isinstance(d, bool) or not isinstance(d, int | float) or not math.isfinite(d):
            return False
    return True


def _groups(summary: ReconstructionSummary) -> list[dict[str, Any]]:
    groups = summary.extra.get("room_solve")
    if not isinstance(groups, list):
        return []
    return [g for g in groups if isinstance(g, Mapping) and isinstance(g.get("views"), list)]  # type: ignore[misc]


def room_solve_data(recon: ReportedReconstruction) -> tuple[RoomSolveData | None, str]:
    """The room solve of ``recon``: ``(data, "")``, or ``(None, why there is nothing to draw)``.

    A reconstruction made with ``--no-room-solve`` (or before the room solve existed) has no ``room_solve``
    groups or no element fields. A fused folder's records hold only the fused planes: its summary's
    ``source_reconstruction`` is read instead when that folder still exists and is of the same scene.
    """
    groups = _groups(recon.summary)
    if not groups:
        return None, (
            "no room solve in this reconstruction (made with --no-room-solve, without the floor consensus, or "
            "before the room solve existed): nothing to draw"
        )
    if any(has_room_solve_fields(r) for r in recon.records.values()):
        return RoomSolveData(groups, dict(recon.records), recon.folder), ""
    source = recon.summary.source_reconstruction
    if not isinstance(source, str) or not source or not (Path(source) / "summary.json").is_file():
        return None, (
            "the records hold no room-solve fields (a fused folder keeps only the fused planes) and the source "
            "reconstruction is gone: report the reconstruction itself to see the room solve"
        )
    try:
        src = read_reconstruction(source)
        check_same_scene(src.summary, recon.summary, f"source reconstruction {source!r}", "the fused folder")
    except (OSError, ValueError) as e:
        return None, f"the source reconstruction could not be read ({e}); report it itself to see the room solve"
    records = {r.pano_id: r for r in src.views if r.pano_id in recon.records}
    if not any(has_room_solve_fields(r) for r in records.values()) or not _groups(src.summary):
        return None, "neither the fused folder nor its source reconstruction holds room-solve fields: nothing to draw"
    note = "drawn from the source reconstruction of this fused folder (its records keep the room solve's fields)"
    return RoomSolveData(_groups(src.summary), records, Path(source), note), ""
