r"""OpenSfM reconstructions as panoramas with poses: ``layoutmvs import opensfm reconstruction.json --images DIR``.

``reconstruction.json`` is a list of reconstructions (OpenSfM writes the largest first); one is read
(``index``, default 0; the others are noted as left out). Each is an object with

* ``cameras``: ``{camera id: {"projection_type", "width", "height", ...}}``; a panorama's projection type is
  ``spherical`` (``equirectangular`` in older OpenSfM);
* ``shots``: ``{image name: {"camera", "rotation", "translation", ...}}``: ``rotation`` the axis-angle
  vector and ``translation`` the translation of the world-to-camera transform, ``X_cam = R X_world + t``
  (OpenSfM's ``Pose``), the camera's centre ``-R^T t``;
* ``points``: ``{id: {"coordinates": [x, y, z], ...}}`` (kept as the model's sparse points).

OpenSfM's camera looks along ``+z`` with ``+x`` right and ``+y`` down; its spherical projection of a bearing
``(x, y, z)`` is ``(lon / 2 pi, -lat / 2 pi)`` in normalised image coordinates (origin at the centre, the
width 1), ``lon = atan2(x, z)``, ``lat = atan2(-y, hypot(x, z))``: the same pixels as COLMAP's
``EQUIRECTANGULAR`` camera, converted as :mod:`layoutmvs.importers.levelling` says.

Refused, one line naming the file and the shot: a shot whose camera is missing or of another projection
(``perspective``, ``fisheye``, ``brown``...), a rotation or translation that is not three finite numbers,
and a reconstruction with no shot. The file is read with the bounds of :mod:`layoutmvs.io.jsonfile`
(``NaN`` is read, then refused where it sits, naming the shot); a name given twice in one object (two
shots of one name) is refused.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np

from layoutmvs.importers.levelling import pose_from_cv
from layoutmvs.importers.sfm_import import SfmModel, SfmPanorama, check_pose
from layoutmvs.io.jsonfile import parse_json_text, read_text_file

__all__ = ["SPHERICAL_TYPES", "read_opensfm", "axis_angle_matrix"]

#: OpenSfM's projection types of an equirectangular panorama.
SPHERICAL_TYPES = ("spherical", "equirectangular")


def axis_angle_matrix(r: np.ndarray) -> np.ndarray:
    """The rotation matrix of the axis-angle vector ``r`` (OpenSfM's ``rotation``; scipy's rotation vector)."""
    from scipy.spatial.transform import Rotation

    return cast(np.ndarray, Rotation.from_rotvec(np.asarray(r, dtype=np.float64).reshape(3)).as_matrix())


def _vector(value: Any, where: str) -> np.ndarray:
    if (
        not isinstance(value, list)
        or len(value) != 3
        or any(isinstance(v, bool) or not isinstance(v, int | float) for v in value)
    ):
        raise ValueError(f"{where}: expected three numbers, got {json.dumps(value)[:80]}")
    out = np.asarray(value, dtype=np.float64)
    if not np.isfinite(out).all():
        raise ValueError(f"{where}: the pose is not finite (NaN or infinity)")
    return out


def _unique_keys(pairs: list[tuple[str, Any]], path: Path) -> dict[str, Any]:
    keys: set[str] = set()
    for k, _ in pairs:
        if k in keys:
            raise ValueError(f"{path}: duplicate name {k!r} (a shot, camera or field given twice)")
        keys.add(k)
    return dict(pairs)


def _points(rec: Mapping[str, Any]) -> np.ndarray:
    pts = rec.get("points")
    if not isinstance(pts, Mapping):
        return np.zeros((0, 3))
    out = []
    for p in pts.values():
        c = p.get("coordinates") if isinstance(p, Mapping) else None
        if isinstance(c, list) and len(c) == 3 and all(isinstance(v, int | float) for v in c):
            out.append(c)
    arr = np.asarray(out, dtype=np.float64).reshape(-1, 3)
    return arr[np.isfinite(arr).all(axis=1)]


def read_opensfm(path: str | os.PathLike[str], index: int = 0) -> SfmModel:
    """The panoramas of reconstruction ``index`` of the OpenSfM ``reconstruction.json`` at ``path``.

    Raises:
        FileNotFoundError: no such file. ValueError: one line naming the file and the shot.
    """
    path = Path(path)
    text = read_text_file(path, "OpenSfM reconstruction")
    data = parse_json_text(text, str(path), finite=False)
    json.loads(text, object_pairs_hook=lambda pairs: _unique_keys(pairs, path))
    if not isinstance(data, list) or not data or not all(isinstance(r, Mapping) for r in data):
        raise ValueError(f"{path}: expected OpenSfM's reconstruction.json, a list of reconstructions (objects)")
    if isinstance(index, bool) or not 0 <= int(index) < len(data):
        raise ValueError(f"--reconstruction: expected 0 to {len(data) - 1} ({len(data)} in {path}), got {index}")
    where_rec = f"{path}: reconstruction {index}" if len(data) > 1 else str(path)
    rec = data[int(index)]
    cameras, shots = rec.get("cameras"), rec.get("shots")
    if not isinstance(cameras, Mapping) or not isinstance(shots, Mapping):
        raise ValueError(f"{where_rec}: expected 'cameras' and 'shots' objects")
    panos = []
    for name in sorted(shots):
        shot = shots[name]
        where = f"{where_rec}: shot {name!r}"
        if not isinstance(shot, Mapping):
            raise ValueError(f"{where}: expected an object")
        cam_id = shot.get("camera")
        cam = cameras.get(cam_id) if isinstance(cam_id, str) else None
        if not isinstance(cam, Mapping):
            raise ValueError(f"{where}: camera {cam_id!r} is not in 'cameras'")
        proj = cam.get("projection_type")
        if proj not in SPHERICAL_TYPES:
            raise ValueError(
                f"{where}: camera {cam_id!r} has projection_type {proj!r}; expected {' or '.join(SPHERICAL_TYPES)}"
            )
        w, h = cam.get("width"), cam.get("height")
        if isinstance(w, int) and isinstance(h, int) and w != 2 * h:
            raise ValueError(f"{where}: camera {cam_id!r} is {w}x{h}, not 2:1")
        R = axis_angle_matrix(_vector(shot.get("rotation"), f"{where}: rotation"))
        t = _vector(shot.get("translation"), f"{where}: translation")
        check_pose(R, t, where)
        Rw, c = pose_from_cv(R, t)
        panos.append(SfmPanorama(name=str(name), R_world_cam=Rw, centre=c, where=f"{where_rec}: image {name!r}"))
    if not panos:
        raise ValueError(f"{where_rec}: no panorama image found (no shots)")
    notes = []
    if len(data) > 1:
        others = [f"{i} ({len(r.get('shots') or {})} shots)" for i, r in enumerate(data) if i != int(index)]
        notes.append(f"{path}: reconstruction(s) {', '.join(others)} left out (another frame; --reconstruction)")
    pts = _points(rec)
    info = {"reconstruction": int(index), "reconstructions": len(data), "shots": len(panos), "points": len(pts)}
    return SfmModel(source="opensfm", path=path, panoramas=panos, points=pts, notes=notes, info=info)
