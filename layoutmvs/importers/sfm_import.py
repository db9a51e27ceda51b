r"""Scene folders from structure from motion (``layoutmvs import colmap`` / ``import opensfm``): the panoramas
of a model levelled, scaled and written through :func:`~layoutmvs.formats.folder.write_scene`.

The readers (:func:`~layoutmvs.importers.colmap.read_colmap_model`, :func:`~layoutmvs.importers.opensfm.read_opensfm`)
give an :class:`SfmModel`: one :class:`SfmPanorama` per panorama (its image name relative to ``--images``,
its camera-to-world rotation in this project's camera frame and its centre, in the model's world and
units). :func:`import_sfm` then

1. checks every image exists inside ``--images`` (symbolic links followed) and that no two panoramas get
   one id (ids: the image name without its suffix, ``/`` and other characters outside ``[A-Za-z0-9_.-]``
   as ``_``; unique ignoring case);
2. levels the tour (:mod:`~layoutmvs.importers.levelling`): the world turned so that the cameras' mean up is
   ``+z``, its origin moved to the cameras' mean centre, ``X_scene = scale * rotation (X_model - origin)``;
   a camera more than ``max_tilt_deg`` from the tour's up is refused (not a levelled capture); one more than
   ``level_tol_deg`` is resampled upright (or refused with ``resample=False``);
3. sets the units: ``m`` (the model is metric; scale 1) or ``unknown`` (an SfM model's own scale, kept:
   scale 1 and ``metadata.units_note`` says so); ``camera_height`` (a known tripod height, m) is recorded as
   ``metadata.camera_height`` for the floor consensus, which measures the cameras' height above the floor
   in the model's units, so that the tour's metric scale is ``camera_height`` over that height;
4. decodes each image (:func:`~layoutmvs.io.images.import_rgb_panorama`: downscaled to ``max_width``),
   resamples the tilted ones, and writes the scene folder (poses: a yaw about ``+z`` and the centre).

``units`` (top level) ``m`` or ``unknown``. ``metadata``: ``source``, ``model``, ``images_dir``, ``camera_height``
(when given),
``units_note`` (units ``unknown``), ``levelling`` (``up_in_model``, ``rotation``, ``origin_in_model``,
``scale``, ``tilt`` spread, ``level_tol_deg``, ``max_tilt_deg``, ``tilts_deg`` per id, ``resampled``:
the ids resampled upright with their tilt), ``model_names`` (id to the model's image name),
``image_sources`` (as every importer) and ``notes`` (what the reader left out, e.g. unregistered images).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.scene import Panorama, Scene
from layoutmvs.formats.validate import MAX_COORD, MAX_ID_LENGTH
from layoutmvs.importers.levelling import level_tour, resample_upright
from layoutmvs.io.images import MAX_WIDTH, check_image_name, check_max_width, import_rgb_panorama, resolve_inside
from layoutmvs.io.outdir import check_output

__all__ = ["SFM_UNITS", "SfmPanorama", "SfmModel", "sfm_id", "check_pose", "import_sfm"]

#: ``--units`` of the SfM importers.
SFM_UNITS = ("m", "unknown")


@dataclass(frozen=True)
class SfmPanorama:
    """One panorama of an SfM model.

    Attributes:
        name: its image, relative to ``--images``, as the model names it (``/`` separated).
        R_world_cam: ``(3, 3)`` camera to model world, this project's camera frame (docs/design.md).
        centre: ``(3,)`` the camera's centre in the model's world and units.
        where: how messages name it, e.g. ``"model/images.bin: image 'a.jpg'"``.
    """

    name: str
    R_world_cam: np.ndarray
    centre: np.ndarray
    where: str


@dataclass
class SfmModel:
    """What an SfM reader found: ``source`` (``"colmap"`` / ``"opensfm"``), ``path`` (the model folder or
    file), its panoramas, ``points`` ``(N, 3)`` (the sparse points, model world; possibly empty), ``notes``
    (one line each: what was left out) and ``info`` (kept in ``metadata.model_info``)."""

    source: str
    path: Path
    panoramas: list[SfmPanorama]
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    notes: list[str] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)


def sfm_id(name: str) -> str:
    """A panorama id from a model's image name: the name without its suffix, runs outside
    ``[A-Za-z0-9_.-]`` (``/`` included) as ``_`` (``"room 1/a.jpg"`` -> ``"room_1_a"``)."""
    stem = name.rsplit(".", 1)[0] if "." in name.rsplit("/", 1)[-1] else name
    pid = re.sub(r"[^A-Za-z0-9_.-]+", "_", stem)[-MAX_ID_LENGTH:].strip(".")
    return pid or "pano"


def check_pose(R: np.ndarray, t: np.ndarray, where: str) -> None:
    """``ValueError`` naming ``where`` unless ``R`` is a finite rotation and ``t`` finite."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if not (np.isfinite(R).all() and np.isfinite(t).all()):
        raise ValueError(f"{where}: the pose is not finite (NaN or infinity)")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or abs(np.linalg.det(R) - 1.0) > 1e-6:
        raise ValueError(f"{where}: the pose's rotation is not a rotation (orthonormal, det 1)")


def _check_range(panos: Sequence[SfmPanorama], positions: list[np.ndarray]) -> None:
    """``ValueError`` naming the panorama farthest from the others' median when a levelled camera position is
    not finite or lies beyond ``MAX_COORD`` of the origin (the scene folder's bound): that camera's
    translation is the one out of range, not the first panorama's."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if np.isfinite(pos).all() and np.abs(pos).max(initial=0.0) <= MAX_COORD:
        return
    with np.errstate(all="ignore"):
        off = np.nan_to_num(np.abs(pos - np.median(np.nan_to_num(pos), axis=0)).max(axis=1), nan=np.inf)
    k = int(np.argmax(off))
    raise ValueError(
        f"{panos[k].where}: the camera's position {[float(x) for x in pos[k]]} is beyond {MAX_COORD:g} of the "
        "origin once levelled (its translation is out of range)"
    )


def _check_options(units: str, camera_height: float | None, level_tol_deg: float, max_tilt_deg: float) -> None:
    if units not in SFM_UNITS:
        raise ValueError(f"--units: expected one of {', '.join(SFM_UNITS)}, got {units!r}")
    if camera_height is not None and not (math.isfinite(camera_height) and 0.05 <= camera_height <= 10.0):
        raise ValueError(f"--camera-height: expected metres in [0.05, 10], got {camera_height}")
    if not (math.isfinite(level_tol_deg) and 0.0 <= level_tol_deg <= 45.0):
        raise ValueError(f"--level-tol: expected degrees in [0, 45], got {level_tol_deg}")
    if not (math.isfinite(max_tilt_deg) and 0.0 < max_tilt_deg <= 90.0):
        raise ValueError(f"--max-tilt: expected degrees in (0, 90], got {max_tilt_deg}")


def _ids(panos: Sequence[SfmPanorama]) -> list[str]:
    ids: list[str] = []
    seen: dict[str, SfmPanorama] = {}
    for p in panos:
        pid = sfm_id(p.name)
        other = seen.get(pid.lower())
        if other is not None:
            what = "the same image name" if other.name == p.name else f"the id {pid!r}"
            raise ValueError(f"{p.where}: duplicate panorama: {other.where.rsplit(': ', 1)[-1]} has {what}")
        seen[pid.lower()] = p
        ids.append(pid)
    return ids


def import_sfm(
    model: SfmModel,
    images_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    units: str = "unknown",
    camera_height: float | None = None,
    level_tol_deg: float = 2.0,
    max_tilt_deg: float = 20.0,
    resample: bool = True,
    max_width: int = MAX_WIDTH,
    name: str | None = None,
    overwrite: bool = False,
    log: Callable[[str], None] | None = None,
    scale: float = 1.0,
) -> Path:
    """Write the panoramas of ``model`` as the scene folder ``out`` (module docstring).

    Args:
        model: what a reader found.
        images_dir: the folder the model's image names are relative to.
        out: the scene folder to write.
        units: ``"m"`` or ``"unknown"``.
        camera_height: the cameras' known height above the floor (m), or ``None``.
        level_tol_deg: a panorama tilted more than this from the tour's up is resampled upright.
        max_tilt_deg: a panorama tilted more than this is refused (the tour was not captured levelled).
        resample: ``False``: refuse a panorama tilted more than ``level_tol_deg`` instead (``--no-resample``).
        max_width: wider panoramas are downscaled to ``max_width x max_width / 2``.
        name: the scene's name (default: the name of the model's folder, or of the folder of its file).
        overwrite: replace a scene folder that layoutmvs wrote.
        log: called with one progress line per panorama.
        scale: the model's lengths times this are the scene's (a metric scale found elsewhere, e.g. by
            ``layoutmvs tour`` from ``camera_height``; recorded as ``metadata.levelling.scale``).

    Raises:
        ValueError: naming the model's file and the image (a tilt, a duplicate, an image that is not a
            panorama...), or an option. FileNotFoundError: ``images_dir`` or an image is missing.
    """
    max_width = check_max_width(max_width)
    camera_height = None if camera_height is None else float(camera_height)
    _check_options(units, camera_height, float(level_tol_deg), float(max_tilt_deg))
    images_dir, out = Path(images_dir), Path(out)
    if not images_dir.is_dir():
        raise FileNotFoundError(f"--images: panoramas folder not found: {images_dir}")
    check_output(out, "scene", overwrite, inputs=[images_dir, model.path])
    panos = sorted(model.panoramas, key=lambda p: p.name)
    if not panos:
        raise ValueError(f"{model.path}: no panorama image found")
    ids = _ids(panos)
    files = []
    for p in panos:  # every image before any is decoded
        rel = check_image_name(p.name, f"{p.where}: name", "--images")
        real = resolve_inside(images_dir, rel, f"{p.where}: name", "--images")
        if not real.is_file():
            raise FileNotFoundError(f"{p.where}: image not found in --images: {images_dir / rel}")
        files.append((images_dir / rel, real))
    lev = level_tour(np.stack([p.R_world_cam for p in panos]), [p.where for p in panos], float(max_tilt_deg))
    tilted = lev.tilts_deg > level_tol_deg
    if tilted.any() and not resample:
        i = int(np.argmax(tilted))
        raise ValueError(
            f"{panos[i].where}: tilted {lev.tilts_deg[i]:.2f} degrees from the tour's up (more than --level-tol "
            f"{level_tol_deg:g}); without --no-resample it is resampled upright"
        )
    origin = np.mean([p.centre for p in panos], axis=0)
    scale = float(scale)
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale: expected a positive number, got {scale}")
    scene_panos, sources, resampled = [], {}, {}
    _check_range(panos, [scale * lev.rotation @ (p.centre - origin) for p in panos])
    for k, (p, pid, (shown, real)) in enumerate(zip(panos, ids, files, strict=True)):
        try:
            image, source = import_rgb_panorama(real, "panorama image", max_width, source_name=str(shown))
        except ValueError as err:
            raise ValueError(f"{p.where}: {err}") from None
        if tilted[k]:
            image = resample_upright(image, lev.cam_from_upright[k])
            resampled[pid] = round(float(lev.tilts_deg[k]), 4)
        sources[pid] = source.as_json()
        if log is not None:
            done = ", downscaled" if source.resized_to else ""
            done += f", resampled upright ({lev.tilts_deg[k]:.1f} deg)" if tilted[k] else ""
            log(f"{k + 1}/{len(panos)} {pid}: {p.name} ({image.shape[1]}x{image.shape[0]}{done})")
        psi = float(lev.yaws[k])
        T = np.eye(4)
        T[:2, :2] = [[math.cos(psi), -math.sin(psi)], [math.sin(psi), math.cos(psi)]]
        T[:3, 3] = scale * lev.rotation @ (p.centre - origin)
        scene_panos.append(Panorama(id=pid, T_world_cam=T, image=image, image_path=shown))
    meta: dict[str, Any] = {
        "source": model.source,
        "model": str(model.path),
        "images_dir": str(images_dir),
    }
    if camera_height is not None:
        meta["camera_height"] = camera_height
    if units == "unknown":
        meta["units_note"] = f"lengths are in the {model.source} model's own units (unknown scale), not metres" + (
            f"; the cameras stood {camera_height:g} m above the floor: metric lengths are these times "
            f"{camera_height:g} / the reconstruction's camera height (the floor consensus)"
            if camera_height is not None
            else ""
        )
    meta["levelling"] = {
        "up_in_model": lev.up.tolist(),
        "rotation": lev.rotation.tolist(),
        "origin_in_model": origin.tolist(),
        "scale": scale,
        "tilt": lev.spread(),
        "level_tol_deg": float(level_tol_deg),
        "max_tilt_deg": float(max_tilt_deg),
        "tilts_deg": {pid: round(float(t), 4) for pid, t in zip(ids, lev.tilts_deg, strict=True)},
        "resampled": resampled,
    }
    meta["model_names"] = {pid: p.name for pid, p in zip(ids, panos, strict=True)}
    if model.info:
        meta["model_info"] = model.info
    meta["image_sources"] = sources
    if model.notes:
        meta["notes"] = list(model.notes)
    where = model.path.resolve()
    scene = Scene(
        name=name or (where.name if where.is_dir() else where.parent.name),
        panoramas=scene_panos,
        metadata=meta,
        units=units,
    )
    return write_scene(scene, out, overwrite=overwrite)
