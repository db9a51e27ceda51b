"""A COLMAP model's raw files checked before pycolmap reads them (:func:`check_model`).

pycolmap trusts its files: a count of ``2**62`` images or a huge ``num_points2D`` becomes an ``IndexError``
or ``std::bad_alloc`` naming no file, an image on an undefined camera an ``IndexError``, a quaternion of
zero norm is kept as it is (and later read as some rotation), and a negative camera size wraps to
``1.8e19``. This module walks the files itself (text: ``cameras.txt``, ``images.txt``, ``rigs.txt``,
``frames.txt``; binary: the same as ``.bin``, every count checked against the bytes left in the file) and
refuses, one ``ValueError`` naming the file and the record:

* a record count, name or list that does not fit the file (truncated or corrupt);
* a camera of an unknown model, with a width or height that is not positive (printed as written), or with
  the wrong number of parameters (text);
* an image whose camera is not defined in the cameras file, or two records with one id;
* a pose (image, frame, rig sensor) whose quaternion is not unit within ``1e-6`` (zero included) or whose
  numbers are not finite.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["QUATERNION_TOL", "check_model"]

#: How far a quaternion's norm may be from 1.
QUATERNION_TOL = 1e-6


def _check_pose(numbers: list[float], where: str) -> None:
    """``numbers`` = ``qw qx qy qz tx ty tz``."""
    if not all(math.isfinite(x) for x in numbers):
        raise ValueError(f"{where}: the pose is not finite (NaN or infinity)")
    norm = math.sqrt(sum(x * x for x in numbers[:4]))
    if abs(norm - 1.0) > QUATERNION_TOL:
        q = ", ".join(f"{x:g}" for x in numbers[:4])
        raise ValueError(
            f"{where}: the rotation quaternion ({q}) has norm {norm:.9g}, not 1 (within {QUATERNION_TOL:g})"
        )


def _check_size(width: int, height: int, where: str) -> None:
    if width <= 0 or height <= 0:
        raise ValueError(f"{where}: the camera size {width}x{height} is not positive")


class _Bin:
    """A cursor over a binary file's bytes; every read beyond the end is one ``ValueError`` naming it."""

    def __init__(self, path: Path) -> None:
        self.path, self.data, self.pos = path, path.read_bytes(), 0

    def left(self) -> int:
        return len(self.data) - self.pos

    def read(self, fmt: str) -> tuple[Any, ...]:
        size = struct.calcsize(fmt)
        if size > self.left():
            raise ValueError(f"{self.path}: truncated (a record ends {size - self.left()} byte(s) past the file's end)")
        out = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += size
        return out

    def count(self, what: str, least_bytes: int) -> int:
        n: int = self.read("<Q")[0]
        if n * least_bytes > self.left():
            raise ValueError(f"{self.path}: claims {n} {what} but holds only {self.left()} byte(s) after the count")
        return n

    def name(self, where: str) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise ValueError(f"{self.path}: {where}: truncated (its name has no end)")
        raw = self.data[self.pos : end]
        self.pos = end + 1
        return raw.decode("utf-8", errors="replace")

    def done(self) -> None:
        if self.left():
            raise ValueError(f"{self.path}: {self.left()} byte(s) after the last record (not a COLMAP model file)")


def _signed(x: int) -> int:
    return x - (1 << 64) if x >= 1 << 63 else x


def _binary(model_dir: Path, param_counts: dict[int, int]) -> None:
    f = _Bin(model_dir / "cameras.bin")
    cameras: set[int] = set()
    for _ in range(f.count("cameras", 24)):
        cam_id, model, w, h = f.read("<IiQQ")
        where = f"{f.path}: camera {cam_id}"
        if model not in param_counts:
            raise ValueError(f"{where}: unknown camera model id {model}")
        _check_size(_signed(w), _signed(h), where)
        if cam_id in cameras:
            raise ValueError(f"{where}: defined twice")
        cameras.add(cam_id)
        f.read(f"<{param_counts[model]}d")
    f.done()
    f = _Bin(model_dir / "images.bin")
    seen: set[int] = set()
    for _ in range(f.count("images", 73)):
        (image_id,) = f.read("<I")
        pose = list(f.read("<7d"))
        (cam_id,) = f.read("<I")
        name = f.name(f"image {image_id}")
        where = f"{f.path}: image {image_id} {name!r}"
        _check_pose(pose, where)
        if cam_id not in cameras:
            raise ValueError(f"{where}: camera {cam_id} is not defined in cameras.bin")
        if image_id in seen:
            raise ValueError(f"{where}: image id {image_id} given twice")
        seen.add(image_id)
        (n,) = f.read("<Q")
        if n * 24 > f.left():
            raise ValueError(f"{where}: claims {n} 2D points but the file holds only {f.left()} byte(s) more")
        f.pos += 24 * n
    f.done()
    rigs = model_dir / "rigs.bin"
    if rigs.is_file():
        f = _Bin(rigs)
        for _ in range(f.count("rigs", 16)):
            rig_id, n_sensors = f.read("<II")
            f.read("<iI")  # the reference sensor
            if n_sensors and (n_sensors - 1) * 9 > f.left():
                raise ValueError(f"{f.path}: rig {rig_id}: claims {n_sensors} sensors, more than the file holds")
            for _ in range(max(n_sensors, 1) - 1):
                _, sensor_id, has_pose = f.read("<iIB")
                if has_pose:
                    _check_pose(list(f.read("<7d")), f"{f.path}: rig {rig_id}: sensor {sensor_id}")
        f.done()
    frames = model_dir / "frames.bin"
    if frames.is_file():
        f = _Bin(frames)
        for _ in range(f.count("frames", 68)):
            frame_id, _rig = f.read("<II")
            _check_pose(list(f.read("<7d")), f"{f.path}: frame {frame_id}")
            (n,) = f.read("<I")
            if n * 16 > f.left():
                raise ValueError(f"{f.path}: frame {frame_id}: claims {n} data ids, more than the file holds")
            f.pos += 16 * n
        f.done()
    if (model_dir / "points3D.bin").is_file():
        f = _Bin(model_dir / "points3D.bin")
        for _ in range(f.count("points", 51)):
            point_id = f.read("<Q")[0]
            f.read("<3d3Bd")
            (n,) = f.read("<Q")
            if n * 8 > f.left():
                raise ValueError(f"{f.path}: point {point_id}: claims a track of {n}, more than the file holds")
            f.pos += 8 * n
        f.done()


def _lines(path: Path) -> list[tuple[int, list[str]]]:
    """``(line number, tokens)`` of the file's lines, comments dropped, empty lines kept as ``[]``."""
    out = []
    with path.open(encoding="utf-8", errors="replace") as fh:
        for k, line in enumerate(fh, 1):
            if not line.lstrip().startswith("#"):
                out.append((k, line.split()))
    return out


def _numbers(tokens: list[str], where: str) -> list[float]:
    try:
        return [float(t) for t in tokens]
    except ValueError:
        raise ValueError(f"{where}: expected numbers, got {' '.join(tokens)!r}") from None


def _integer(token: str, where: str) -> int:
    try:
        return int(token)
    except ValueError:
        raise ValueError(f"{where}: expected an integer, got {token!r}") from None


def _text(model_dir: Path, param_counts: Callable[[str], int | None]) -> None:
    path = model_dir / "cameras.txt"
    cameras: set[int] = set()
    for k, tok in _lines(path):
        if not tok:
            continue
        where = f"{path}: line {k}"
        if len(tok) < 4:
            raise ValueError(f"{where}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]")
        cam_id = _integer(tok[0], where)
        where = f"{path}: camera {cam_id}"
        _check_size(_integer(tok[2], f"{where}: width"), _integer(tok[3], f"{where}: height"), where)
        expected = param_counts(tok[1])
        if expected is None:
            raise ValueError(f"{where}: unknown camera model {tok[1]!r}")
        if len(tok) - 4 != expected:
            raise ValueError(f"{where}: {tok[1]} has {expected} parameter(s), got {len(tok) - 4}")
        _numbers(tok[4:], f"{where}: parameters")
        if cam_id in cameras:
            raise ValueError(f"{where}: defined twice")
        cameras.add(cam_id)
    path = model_dir / "images.txt"
    lines = iter(_lines(path))
    seen: set[int] = set()
    for k, tok in lines:
        if not tok:
            continue
        if len(tok) < 10:
            raise ValueError(f"{path}: line {k}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME")
        image_id = _integer(tok[0], f"{path}: line {k}: IMAGE_ID")
        where = f"{path}: image {image_id} {' '.join(tok[9:])!r}"
        _check_pose(_numbers(tok[1:8], f"{where}: pose"), where)
        cam_id = _integer(tok[8], f"{where}: CAMERA_ID")
        if cam_id not in cameras:
            raise ValueError(f"{where}: camera {cam_id} is not defined in cameras.txt")
        if image_id in seen:
            raise ValueError(f"{where}: image id {image_id} given twice")
        seen.add(image_id)
        next(lines, None)  # its POINTS2D line
    path = model_dir / "rigs.txt"
    if path.is_file():
        for k, tok in _lines(path):
            if not tok:
                continue
            where = f"{path}: line {k}"
            if len(tok) < 4:
                raise ValueError(f"{where}: expected RIG_ID NUM_SENSORS REF_SENSOR_TYPE REF_SENSOR_ID SENSORS[]")
            i = 4
            while i < len(tok):
                if i + 3 > len(tok):
                    raise ValueError(f"{where}: a sensor is cut short")
                sensor, has_pose = tok[i + 1], tok[i + 2]
                i += 3
                if has_pose == "1":
                    sw = f"{path}: rig {tok[0]}: sensor {sensor}"
                    _check_pose(_numbers(tok[i : i + 7], sw), sw)
                    i += 7
    path = model_dir / "frames.txt"
    if path.is_file():
        for k, tok in _lines(path):
            if not tok:
                continue
            if len(tok) < 10:
                raise ValueError(f"{path}: line {k}: expected FRAME_ID RIG_ID QW QX QY QZ TX TY TZ NUM_DATA_IDS ...")
            where = f"{path}: frame {tok[0]}"
            _check_pose(_numbers(tok[2:9], f"{where}: pose"), where)


def check_model(model_dir: Path, ext: str, pycolmap: object) -> None:
    """Check the raw files of the COLMAP model in ``model_dir`` (``ext``: ``"bin"`` or ``"txt"``); see the
    module docstring. ``pycolmap`` gives the camera models' parameter counts.

    Raises:
        ValueError: one line naming the file and the record.
    """
    models = pycolmap.CameraModelId.__members__  # type: ignore[attr-defined]

    def count(model: int | str) -> int | None:
        member = (
            models.get(model) if isinstance(model, str) else next((m for m in models.values() if int(m) == model), None)
        )
        if member is None or int(member) < 0:
            return None
        return int(pycolmap.Camera.create_from_model_id(1, member, 1.0, 2, 1).params.size)  # type: ignore[attr-defined]

    if ext == "bin":
        counts = {int(m): n for m in models.values() if (n := count(int(m))) is not None}
        _binary(model_dir, counts)
    else:
        _text(model_dir, count)
