"""Reader for Stanford 2D-3D-Semantics (2D-3D-S) equirectangular panoramas.

An area's files, its pose convention (OpenCV world -> camera, turned into this project's frames through
:data:`R_CV_CAM`) and its semantic classes. See docs/design.md, "ZInD and Stanford 2D-3D-S (``layoutmvs import
zind`` / ``import s2d3d``)".
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from layoutmvs.formats.scene import Panorama, Room, Scene
from layoutmvs.io.images import MAX_WIDTH, check_max_width, import_rgb_panorama, read_map_pixels, resolve_inside
from layoutmvs.io.jsonfile import read_json_file

__all__ = [
    "read_s2d3d_area",
    "read_s2d3d_semantic",
    "read_s2d3d_depth",
    "read_s2d3d_pose",
    "read_s2d3d_labels",
    "s2d3d_label_classes",
    "S2D3D_CLASS_MAP",
    "R_CV_CAM",
    "DEPTH_SCALE",
    "DEPTH_MISSING",
]

#: docs/design.md camera frame -> OpenCV frame of ``camera_rt_matrix``: ``X_cv = R_CV_CAM @ X_cam``.
R_CV_CAM = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])

#: Depth PNG units per metre.
DEPTH_SCALE = 512.0
#: Depth PNG value of a missing pixel.
DEPTH_MISSING = 65535

#: 2D-3D-S class name -> docs/design.md class id (0 unknown, 1 ceiling, 2 floor, 3 wall, 4 door, 5 window,
#: 6 object).
S2D3D_CLASS_MAP: dict[str, int] = {
    "<UNK>": 0,
    "ceiling": 1,
    "floor": 2,
    "wall": 3,
    "beam": 3,
    "column": 3,
    "door": 4,
    "window": 5,
    "table": 6,
    "chair": 6,
    "sofa": 6,
    "bookcase": 6,
    "board": 6,
    "clutter": 6,
}

_SUFFIX = "_frame_equirectangular_domain"
_LABEL_FILE = "semantic_labels.json"


# --------------------------------------------------------------------------------------------
# labels and semantics
# --------------------------------------------------------------------------------------------


def read_s2d3d_labels(path: str | os.PathLike[str]) -> list[str]:
    """The label list of ``semantic_labels.json`` (strings ``class_instance_roomType_roomNum_area``)."""
    path = Path(path)
    labels = read_json_file(path, "2D-3D-S label file")
    if not isinstance(labels, list) or not all(isinstance(s, str) for s in labels):
        raise ValueError(f"{path}: expected a JSON list of label strings")
    return labels


def s2d3d_label_classes(labels: Sequence[str]) -> np.ndarray:
    """Lookup table ``(len(labels),)`` uint8: label index -> docs/design.md class id (see the module docstring)."""
    return np.array([S2D3D_CLASS_MAP.get(s.split("_", 1)[0], 0) for s in labels], dtype=np.uint8)


_DEPTH_MODES = ("I;16", "I;16B", "I;16L", "I")


def read_s2d3d_semantic(path: str | os.PathLike[str], labels: Sequence[str] | str | os.PathLike[str]) -> np.ndarray:
    """Read a 2D-3D-S semantic PNG as docs/design.md class ids.

    Args:
        path: the ``*_semantic.png`` (``(H, W, 3)`` or ``(H, W, 4)`` uint8; each
            pixel's ``R * 65536 + G * 256 + B`` indexes the label list).
        labels: the label list, or the path of ``semantic_labels.json``.

    Returns:
        ``(H, W)`` uint8 class ids; indices past the list (``#0D0D0D``, missing) are 0.
    """
    path = Path(path)
    if isinstance(labels, str | os.PathLike):
        labels = read_s2d3d_labels(labels)
    img = read_map_pixels(path, "2D-3D-S semantic image", ("RGB", "RGBA", "P"), convert={"RGBA": "RGB", "P": "RGB"})
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:  # pragma: no cover - read_map_pixels' modes
        raise ValueError(f"{path}: expected an 8-bit RGB semantic image, got shape {img.shape}, {img.dtype}")
    rgb = img.astype(np.int64)
    index = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    lut = np.concatenate([s2d3d_label_classes(labels), np.zeros(1, dtype=np.uint8)])
    return cast(np.ndarray, lut[np.minimum(index, len(labels))])


def read_s2d3d_depth(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a 2D-3D-S depth PNG (uint16, 1/512 m) as ``(H, W)`` float32 metres, 0 where missing (65535)."""
    path = Path(path)
    raw = read_map_pixels(path, "2D-3D-S depth image (uint16)", _DEPTH_MODES)
    if raw.ndim != 2 or raw.min(initial=0) < 0 or raw.max(initial=0) > 65535:
        raise ValueError(f"{path}: expected a single-channel uint16 depth image, got shape {raw.shape}, {raw.dtype}")
    raw = raw.astype(np.uint16, copy=False)
    depth = raw.astype(np.float32) / np.float32(DEPTH_SCALE)
    depth[raw == DEPTH_MISSING] = 0.0
    return depth


def _inside(area_root: Path, path: Path, where: Path) -> Path:
    """``path`` (under ``area_root``) unless it resolves, through symbolic links, outside the area folder."""
    resolve_inside(area_root, path.relative_to(area_root).as_posix(), str(where), "AREA_DIR")
    return path


# --------------------------------------------------------------------------------------------
# poses
# --------------------------------------------------------------------------------------------


def _matrix(value: Any, path: Path, field: str, shapes: Iterable[tuple[int, ...]]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {field}: expected a matrix of numbers, got {value!r}") from None
    if arr.shape not in tuple(shapes):
        raise ValueError(f"{path}: {field}: expected shape {' or '.join(map(str, shapes))}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{path}: {field}: contains NaN or Inf")
    return arr


def _load_pose_json(path: Path) -> dict[str, Any]:
    return cast(dict[str, Any], read_json_file(path, "2D-3D-S pose file", expect=dict))


def _pose_from_json(data: dict[str, Any], path: Path) -> np.ndarray:
    if "camera_rt_matrix" not in data:
        raise ValueError(f"{path}: missing field 'camera_rt_matrix'")
    rt = _matrix(data["camera_rt_matrix"], path, "camera_rt_matrix", [(3, 4), (4, 4)])
    if rt.shape == (4, 4) and not np.allclose(rt[3], [0, 0, 0, 1], atol=1e-6):
        raise ValueError(f"{path}: camera_rt_matrix: last row must be [0, 0, 0, 1], got {rt[3].tolist()}")
    R, t = rt[:3, :3], rt[:3, 3]
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > 1e-3 or np.linalg.det(R) <= 0:
        raise ValueError(
            f"{path}: camera_rt_matrix: rotation block is not a rotation (orthonormality error {err:.2e}, "
            f"det {np.linalg.det(R):.3f})"
        )
    U, _, Vt = np.linalg.svd(R)  # project onto SO(3): stored values are rounded
    R = U @ Vt
    centre = -R.T @ t
    if "camera_location" in data:
        loc = _matrix(data["camera_location"], path, "camera_location", [(3,)])
        tol = 1e-3 * max(1.0, float(np.linalg.norm(loc))) + 1e-3
        if np.linalg.norm(centre - loc) > tol:
            hint = (
                " (it looks camera-to-world: its translation equals camera_location)"
                if np.linalg.norm(t - loc) <= tol
                else ""
            )
            raise ValueError(
                f"{path}: camera_rt_matrix is not the world->camera transform of camera_location "
                f"{loc.tolist()}: -R^T t = {centre.tolist()}{hint}"
            )
    T = np.eye(4)
    T[:3, :3] = R.T @ R_CV_CAM
    T[:3, 3] = centre
    return T


def read_s2d3d_pose(path: str | os.PathLike[str]) -> np.ndarray:
    """Read a 2D-3D-S panorama pose JSON as docs/design.md's ``T_world_cam``.

    Args:
        path: the ``*_pose.json`` with ``camera_rt_matrix`` (3x4 world -> OpenCV
            camera) and optionally ``camera_location`` (checked against it).

    Returns:
        ``(4, 4)`` float64 ``T_world_cam`` (world: the area frame, metres, +z up;
        camera: docs/design.md's ``+x`` centre column, ``+y`` left, ``+z`` up).

    Raises:
        FileNotFoundError: the file is missing.
        ValueError: a missing or malformed field (named in the message).
    """
    path = Path(path)
    return _pose_from_json(_load_pose_json(path), path)


# --------------------------------------------------------------------------------------------
# an area
# --------------------------------------------------------------------------------------------


def _find_labels(area_root: Path) -> Path | None:
    for cand in (
        area_root / _LABEL_FILE,
        area_root / "assets" / _LABEL_FILE,
        area_root.parent / "assets" / _LABEL_FILE,
        area_root.parent / _LABEL_FILE,
    ):
        if cand.is_file():
            return cand
    return None


def read_s2d3d_area(
    area_root: str | os.PathLike[str],
    pano_ids: Iterable[str] | None = None,
    load_images: bool = True,
    labels: Sequence[str] | str | os.PathLike[str] | None = None,
    rooms: Sequence[Room] | None = None,
    max_width: int = MAX_WIDTH,
) -> Scene:
    """Read the equirectangular panoramas of one 2D-3D-S area as a scene.

    Args:
        area_root: the area folder (``.../area_1``) holding ``pano/pose`` (and
            ``pano/rgb``, ``pano/semantic``, ``pano/depth``).
        pano_ids: keep only these panoramas (ids ``camera_<uuid>_<room>`` or bare
            camera uuids); a requested id that is not there is an error. Default: all.
        load_images: load RGB (required), and semantic and depth when their files exist.
        labels: the label list or ``semantic_labels.json``; default: searched in the
            area folder, ``<area>/assets``, ``<area>/../assets`` and ``<area>/..``.
        rooms: ground-truth rooms to attach (2D-3D-S has no layout annotation;
            default: none).
        max_width: an RGB panorama wider than this is downscaled to ``max_width x max_width / 2``
            (:func:`~layoutmvs.io.images.import_rgb_panorama`), its semantic and depth maps with it
            (nearest neighbour: class ids and ranges are never averaged).

    Returns:
        one scene named after the area; panoramas sorted by id with
        ``T_world_cam`` (see :func:`read_s2d3d_pose`), ``image`` ``(H, W, 3)``
        uint8, ``semantic`` ``(H, W)`` uint8 docs/design.md classes, ``depth``
        ``(H, W)`` float32 range in metres (0 unknown), and extras
        ``"s2d3d_room"`` (the pose's ``room``) and ``"camera_uuid"``; with ``load_images``,
        ``metadata["image_sources"][<id>]`` = ``{"path", "width", "height", "resized_to"}``. Every file
        (pose, RGB, semantic, depth) must resolve, symbolic links followed, inside ``area_root``.

    Raises:
        FileNotFoundError: no ``pano/pose`` folder, a missing RGB image, or a
            semantic image without a label file.
        ValueError: malformed pose, image or label files (named in the message).
    """
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.io.resize import resize_nearest, resize_range

    max_width = check_max_width(max_width, "max_width")
    area_root = Path(area_root)
    pose_dir = area_root / "pano" / "pose"
    if not pose_dir.is_dir():
        raise FileNotFoundError(f"2D-3D-S pose folder not found: {pose_dir}")
    pose_files = sorted(pose_dir.glob(f"*{_SUFFIX}_pose.json"))
    wanted = None if pano_ids is None else set(pano_ids)
    label_list: list[str] | None = None
    if labels is not None:
        label_list = read_s2d3d_labels(labels) if isinstance(labels, str | os.PathLike) else list(labels)

    panos: list[Panorama] = []
    sources: dict[str, Any] = {}
    found: set[str] = set()
    for pose_path in pose_files:
        stem = pose_path.name[: -len(f"{_SUFFIX}_pose.json")]
        data = _load_pose_json(_inside(area_root, pose_path, pose_path))
        uuid = str(data.get("camera_uuid", data.get("point_uuid", stem.split("_")[1] if "_" in stem else stem)))
        if wanted is not None:
            hits = wanted & {stem, uuid}
            if not hits:
                continue
            found |= hits
        T = _pose_from_json(data, pose_path)
        rgb_path = _inside(area_root, area_root / "pano" / "rgb" / f"{stem}{_SUFFIX}_rgb.png", pose_path)
        sem_path = _inside(area_root, area_root / "pano" / "semantic" / f"{stem}{_SUFFIX}_semantic.png", pose_path)
        depth_path = _inside(area_root, area_root / "pano" / "depth" / f"{stem}{_SUFFIX}_depth.png", pose_path)
        pano = Panorama(
            id=stem,
            T_world_cam=T,
            image_path=rgb_path,
            extras={"s2d3d_room": data.get("room"), "camera_uuid": uuid, "pose_path": pose_path},
        )
        if load_images:
            if not rgb_path.is_file():
                raise FileNotFoundError(f"2D-3D-S RGB image not found: {rgb_path}")
            pano.image, source = import_rgb_panorama(rgb_path, "2D-3D-S RGB image", max_width)
            sources[stem] = source.as_json()
            shape = (source.height, source.width)  # the maps' size: the RGB file's
            height = pano.image.shape[0]
            if sem_path.is_file():
                if label_list is None:
                    found_labels = _find_labels(area_root)
                    if found_labels is None:
                        raise FileNotFoundError(
                            f"{sem_path}: needs {_LABEL_FILE}; not found in {area_root}, "
                            f"{area_root / 'assets'}, {area_root.parent / 'assets'} or {area_root.parent} "
                            "(pass labels=...)"
                        )
                    label_list = read_s2d3d_labels(found_labels)
                semantic = read_s2d3d_semantic(sem_path, label_list)
                _check_shape(semantic, shape, sem_path)
                pano.semantic = semantic if semantic.shape[0] == height else resize_nearest(semantic, height)
            if depth_path.is_file():
                depth = read_s2d3d_depth(depth_path)
                _check_shape(depth, shape, depth_path)
                pano.depth = depth if depth.shape[0] == height else resize_range(depth, height, "nearest")
        panos.append(pano)
    if wanted is not None and wanted - found:
        raise ValueError(f"{pose_dir}: no pose file for panorama(s) {sorted(wanted - found)}")
    panos.sort(key=lambda p: p.id)
    metadata: dict[str, Any] = {"source": "s2d3d", "path": str(area_root), "depth_scale": DEPTH_SCALE}
    if sources:
        metadata["image_sources"] = {p.id: sources[p.id] for p in panos}
    return Scene(
        name=area_root.name,
        panoramas=panos,
        rooms=list(rooms) if rooms is not None else [],
        metadata=metadata,
    )


def _check_shape(arr: np.ndarray, shape: tuple[int, ...], path: Path) -> None:
    if arr.shape[:2] != tuple(shape):
        raise ValueError(f"{path}: size {arr.shape[:2]} differs from the RGB panorama's {tuple(shape)}")
