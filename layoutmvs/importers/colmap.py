r"""COLMAP models (text or binary) as panoramas with poses: ``layoutmvs import colmap MODEL_DIR --images DIR``.

Read with pycolmap (the optional extra ``colmap``: ``pip install 'layoutmvs[colmap]'``; 3.12 or later, the
first with rigs and frames), ``pycolmap.Reconstruction(MODEL_DIR)``: ``cameras``, ``images``, ``points3D``
and, from COLMAP 3.12 on, ``rigs`` and ``frames`` (``.bin`` or ``.txt``). Two kinds of panorama:

* **EQUIRECTANGULAR cameras** (COLMAP's spherical model, a 2:1 image; what ``panorama_sfm.py
  --pano_render_type spherical`` reconstructs and what its ``sparse_equirectangular`` output holds): one
  panorama per registered image, its pose ``cam_from_world``.
* **Rigs of perspective virtual cameras** as COLMAP's panorama example (``python/examples/panorama_sfm.py``)
  writes them: every panorama rendered into ``SIMPLE_PINHOLE`` / ``PINHOLE`` virtual cameras that share its
  centre, turned by a yaw about the panorama's vertical axis and then a pitch about their own ``x`` axis,
  the images named ``<folder of the virtual camera>/<panorama name>`` (``pano_camera<i>/...``), one frame
  per panorama whose ``rig_from_world`` is the pose of the reference virtual camera (yaw 0). The panorama's
  frame is recovered from the rig alone: its vertical is the axis every virtual camera's ``x`` axis is
  perpendicular to (signed so that the cameras' ``-y`` point up), its centre column the reference camera's
  optical axis made horizontal; ``pano_from_world = pano_from_rig rig_from_world``. This reproduces the
  example's own ``convert_to_equirectangular`` (``pano_from_ref = cams_from_pano_rotation[0]^-1``) for each
  of its layouts (pitches -35 / 0 / 35, 0, or -35 / 35 with yaw 0 for the reference). The panorama's name is
  the reference image's name without its first folder.

Camera frames and pixels: :mod:`layoutmvs.importers.levelling` (COLMAP's camera: ``x`` right, ``y`` down, ``z``
forward, the centre column of its equirectangular image). Refused, one line naming the model's file and the
image: an image of another camera model (``SIMPLE_RADIAL``, ``OPENCV``...), a rig whose cameras are not
pinhole or do not share a centre or are not turned about one axis, an equirectangular camera that is not 2:1,
a pose that is not finite, two frames giving one panorama name, and a model with no panorama. Before pycolmap
reads a file, :mod:`layoutmvs.importers.colmap_check` checks its raw records (counts against the file's size, a
unit quaternion within 1e-6, cameras defined, sizes positive); whatever pycolmap still raises is bad input
naming the model folder. Messages name an image by its id and name (``images.bin: image 2 'b.jpg'``). Unregistered
images and frames are left out (``SfmModel.notes``).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.importers.colmap_check import check_model
from layoutmvs.importers.levelling import pose_from_cv
from layoutmvs.importers.sfm_import import SfmModel, SfmPanorama, check_pose

__all__ = ["PINHOLE_MODELS", "read_colmap_model", "pano_from_rig"]

#: The virtual cameras of a panorama rig (no distortion).
PINHOLE_MODELS = ("SIMPLE_PINHOLE", "PINHOLE")
_AXIS_TOL = 1e-3  # the rig's x axes off one plane (rad)


def _pycolmap() -> Any:
    try:
        import pycolmap
    except ImportError:
        raise OSError(
            "import colmap needs pycolmap, the optional extra 'colmap': pip install 'layoutmvs[colmap]'"
        ) from None
    if not hasattr(pycolmap.Reconstruction, "frames"):
        raise OSError(f"import colmap needs pycolmap 3.12 or later (rigs and frames); found {pycolmap.__version__}")
    return pycolmap


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """COLMAP's logging (glog) off stderr while the model is read (the errors come back as exceptions)."""
    saved = os.environ.get("GLOG_minloglevel")
    os.environ["GLOG_minloglevel"] = "3"
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("GLOG_minloglevel", None)
        else:
            os.environ["GLOG_minloglevel"] = saved


def _model_files(model_dir: Path) -> Path:
    """The images file of the model in ``model_dir`` (``images.bin`` or ``images.txt``), named in messages."""
    if not model_dir.is_dir():
        raise FileNotFoundError(f"COLMAP model folder not found: {model_dir}")
    for ext in ("bin", "txt"):
        if (model_dir / f"cameras.{ext}").is_file() and (model_dir / f"images.{ext}").is_file():
            return model_dir / f"images.{ext}"
    raise ValueError(
        f"{model_dir}: not a COLMAP model (expected cameras.bin and images.bin, or cameras.txt and images.txt)"
    )


def _matrix(rigid: Any) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(rigid.matrix(), dtype=np.float64)
    return m[:, :3], m[:, 3]


def pano_from_rig(sensor_from_rig: list[np.ndarray]) -> np.ndarray:
    """The rotation ``pano_from_rig`` (COLMAP's camera axes for the panorama) of a rig of virtual cameras.

    ``sensor_from_rig``: each camera's rotation from the rig frame (the reference camera's: the identity),
    reference first. The panorama's up ``u`` (rig frame) is perpendicular to every camera's ``x`` axis, its
    sign making the cameras' ``-y`` axes point up on average; its forward is the reference camera's ``z``
    made perpendicular to ``u``. Raises ``ValueError`` (a message to prefix with the rig) when the ``x`` axes
    do not lie in one plane or span only a line.
    """
    R = np.asarray(sensor_from_rig, dtype=np.float64).reshape(-1, 3, 3)
    xs, ys = R[:, 0, :], R[:, 1, :]  # the cameras' x / y axes in the rig frame (rows of sensor_from_rig)
    _, s, vt = np.linalg.svd(xs)
    if len(R) < 2 or s[1] < 0.1:
        raise ValueError("its cameras are not turned about one vertical axis (a panorama rig needs several yaws)")
    up = vt[-1]
    off = float(np.abs(xs @ up).max())
    if off > _AXIS_TOL:
        raise ValueError(
            f"its cameras are not turned about one vertical axis (x axes {np.degrees(off):.2f} degrees off a plane)"
        )
    if float((-ys @ up).sum()) < 0:
        up = -up
    fwd = np.array([0.0, 0.0, 1.0]) - up[2] * up
    if np.linalg.norm(fwd) < 0.1:
        raise ValueError("its reference camera looks straight up or down")
    fwd /= np.linalg.norm(fwd)
    down = -up
    right = np.cross(down, fwd)
    return np.stack([right, down, fwd])  # rows: the panorama's axes in the rig frame


def _camera_model(rec: Any, image: Any) -> Any:
    return rec.cameras[image.camera_id]


def _rig_panorama(
    rec: Any, frame: Any, images: list[Any], where_file: Path, cache: dict[int, np.ndarray]
) -> SfmPanorama:
    rig = rec.rigs[frame.rig_id]
    images = sorted(images, key=lambda im: im.name)
    first = images[0]
    where_rig = f"{where_file}: image {first.image_id} {first.name!r} (rig {frame.rig_id})"
    for im in images:
        cam = _camera_model(rec, im)
        if cam.model_name not in PINHOLE_MODELS:
            raise ValueError(
                f"{where_file}: image {im.image_id} {im.name!r}: camera {cam.camera_id} is {cam.model_name} "
                f"in a rig of {rig.num_sensors()} cameras; a panorama rig's virtual cameras are "
                f"{' or '.join(PINHOLE_MODELS)}"
            )
    if frame.rig_id not in cache:
        ref = rig.ref_sensor_id
        rots = [np.eye(3)]
        for sensor, rigid in sorted(rig.non_ref_sensors.items(), key=lambda kv: kv[0].id):
            Rs, ts = _matrix(rigid)
            if np.linalg.norm(ts) > 1e-6:
                raise ValueError(f"{where_rig}: camera {sensor.id} of the rig is not at the reference's centre")
            rots.append(Rs)
        try:
            cache[frame.rig_id] = pano_from_rig(rots)
        except ValueError as err:
            raise ValueError(f"{where_rig}: not a panorama rig (reference camera {ref.id}): {err}") from None
    names = {im.name.split("/", 1)[-1] for im in images}
    if len(names) != 1 or any("/" not in im.name for im in images):
        raise ValueError(
            f"{where_rig}: the images of one frame must be '<virtual camera folder>/<panorama name>' with one "
            f"panorama name, got {sorted(im.name for im in images)[:4]}"
        )
    R_rig, t_rig = _matrix(frame.rig_from_world)
    check_pose(R_rig, t_rig, f"{where_file}: frame {frame.frame_id} (image {first.image_id} {first.name!r})")
    P = cache[frame.rig_id]
    R, c = pose_from_cv(P @ R_rig, P @ t_rig)
    name = names.pop()
    where = f"{where_file}: image {first.image_id} {name!r} (frame {frame.frame_id})"
    return SfmPanorama(name=name, R_world_cam=R, centre=c, where=where)


def read_colmap_model(model_dir: str | os.PathLike[str]) -> SfmModel:
    """The panoramas of the COLMAP model in ``model_dir`` (module docstring).

    Raises:
        FileNotFoundError: no such folder. OSError: pycolmap is missing. ValueError: one line naming the
            model's images file and the image.
    """
    model_dir = Path(model_dir)
    where_file = _model_files(model_dir)
    pycolmap = _pycolmap()
    check_model(model_dir, where_file.suffix[1:], pycolmap)
    try:
        with _quiet():
            rec = pycolmap.Reconstruction(str(model_dir))
    except Exception as err:  # noqa: BLE001 -- whatever pycolmap raises on a file it cannot read is bad input
        text = " ".join(str(err).split()) or type(err).__name__
        raise ValueError(f"{model_dir}: not a readable COLMAP model ({text})") from None
    panos: list[SfmPanorama] = []
    notes: list[str] = []
    cache: dict[int, np.ndarray] = {}
    unregistered = 0
    camera = pycolmap.SensorType.CAMERA
    kinds: set[str] = set()
    for frame_id in sorted(rec.frames):
        frame = rec.frames[frame_id]
        images = [rec.images[d.id] for d in frame.data_ids if d.sensor_id.type == camera and d.id in rec.images]
        if not images:
            continue
        if not frame.has_pose():
            unregistered += len(images)
            continue
        rig = rec.rigs[frame.rig_id]
        if rig.num_sensors() == 1:
            im = images[0]
            cam = _camera_model(rec, im)
            where = f"{where_file}: image {im.image_id} {im.name!r}"
            if cam.model_name != "EQUIRECTANGULAR":
                raise ValueError(
                    f"{where}: camera {cam.camera_id} is {cam.model_name}; expected EQUIRECTANGULAR panoramas "
                    "or a rig of pinhole virtual cameras (COLMAP's panorama_sfm.py)"
                )
            if cam.width != 2 * cam.height:
                raise ValueError(f"{where}: the EQUIRECTANGULAR camera is {cam.width}x{cam.height}, not 2:1")
            R_cw, t_cw = _matrix(im.cam_from_world())
            check_pose(R_cw, t_cw, where)
            R, c = pose_from_cv(R_cw, t_cw)
            panos.append(SfmPanorama(name=im.name, R_world_cam=R, centre=c, where=where))
            kinds.add("equirectangular")
        else:
            panos.append(_rig_panorama(rec, frame, images, where_file, cache))
            kinds.add("rig")
    seen: dict[str, SfmPanorama] = {}
    for p in panos:
        if p.name in seen:
            raise ValueError(f"{p.where}: duplicate panorama name (two frames of the model give it)")
        seen[p.name] = p
    if unregistered:
        notes.append(f"{where_file}: {unregistered} unregistered image(s) left out (no pose)")
    if not panos:
        models = sorted({c.model_name for c in rec.cameras.values()})
        raise ValueError(
            f"{where_file}: no panorama image found ({rec.num_images()} images, {rec.num_reg_images()} registered; "
            f"camera models {', '.join(models) or 'none'})"
        )
    pts = np.asarray([p.xyz for p in rec.points3D.values()], dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    info = {"cameras": sorted(kinds), "images": int(rec.num_images()), "points": len(pts)}
    return SfmModel(source="colmap", path=model_dir, panoramas=panos, points=pts, notes=notes, info=info)
