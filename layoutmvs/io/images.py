"""The one reader of RGB panoramas (PNG, JPEG, TIFF, WebP, BMP, GIF) on Pillow, with errors that name the file.

:func:`read_rgb_panorama` (and :func:`import_rgb_panorama`, which also downscales) check the header's size before
any pixel is decoded and return ``(H, W, 3)`` uint8, C-contiguous, ``W = 2 H``. The rules, in order (formats,
sizes, truncation, colour modes, EXIF orientation, downscaling): see docs/design.md, "Scene folder".
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from layoutmvs.io.decode_cache import DecodeCache
from layoutmvs.io.filekind import NotRegularFileError, open_regular

__all__ = [
    "MIN_WIDTH",
    "MIN_HEIGHT",
    "MAX_WIDTH",
    "MAX_HEIGHT",
    "MAX_SOURCE_WIDTH",
    "MAX_SOURCE_HEIGHT",
    "MAX_SOURCE_PIXELS",
    "FORMATS",
    "ImageHeader",
    "ImageSource",
    "DECODED",
    "check_image_name",
    "check_max_width",
    "check_panorama_size",
    "image_header",
    "import_rgb_panorama",
    "read_map_pixels",
    "read_rgb_panorama",
    "resolve_inside",
]

#: The smallest panorama accepted (width x height).
MIN_WIDTH, MIN_HEIGHT = 64, 32
#: The largest panorama a scene folder holds and reconstruction reads (docs/design.md, "Scene folder").
MAX_WIDTH, MAX_HEIGHT = 8192, 4096
#: The largest panorama an importer reads (it is downscaled to ``--max-width``); larger headers are refused.
MAX_SOURCE_WIDTH, MAX_SOURCE_HEIGHT = 16384, 8192
MAX_SOURCE_PIXELS = MAX_SOURCE_WIDTH * MAX_SOURCE_HEIGHT
#: Pillow formats read (``JPEG`` includes ``MPO``, the multi-picture JPEG some 360 cameras write).
FORMATS = ("JPEG", "PNG", "TIFF", "WEBP", "BMP", "GIF")
_WINDOWS_ABSOLUTE = re.compile(r"[A-Za-z]:[\\/]")
#: Rows converted at a time from 16-bit / float grey (bounded temporaries).
_ROW_BLOCK = 512
#: Output pixels resized at a time (a strip of rows).
_STRIP_PIXELS = 1 << 22
#: The panoramas :func:`read_rgb_panorama` decoded last, for its next read of the same unchanged file.
DECODED = DecodeCache()


class _Refused(ValueError):
    """A rule of this module broken (its message is final)."""


@dataclass(frozen=True)
class ImageHeader:
    """What the header says: stored size, format, mode and (when known without decoding) the orientation."""

    width: int
    height: int
    format: str
    mode: str
    orientation: int | None


@dataclass(frozen=True)
class ImageSource:
    """Where an imported panorama came from: ``as_json()`` is ``metadata.image_sources[<id>]``."""

    path: str
    width: int
    height: int
    resized_to: tuple[int, int] | None

    def as_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "width": self.width,
            "height": self.height,
            "resized_to": None if self.resized_to is None else list(self.resized_to),
        }


# ------------------------------------------------------------------------------------------------ checks


def check_max_width(max_width: int, name: str = "--max-width") -> int:
    """``max_width`` as an int: even, in ``[MIN_WIDTH, MAX_WIDTH]`` (else ``ValueError`` naming ``name``)."""
    if isinstance(max_width, bool) or not isinstance(max_width, int | np.integer):
        raise ValueError(f"{name}: expected an integer, got {max_width!r}")
    w = int(max_width)
    if w % 2 or not MIN_WIDTH <= w <= MAX_WIDTH:
        raise ValueError(f"{name}: expected an even width from {MIN_WIDTH} to {MAX_WIDTH}, got {w}")
    return w


def check_panorama_size(width: int, height: int, name: str, max_width: int = MAX_WIDTH) -> None:
    """Raise ``ValueError("<name>: ...")`` unless ``width x height`` is a 2:1 panorama within the limits."""
    if width != 2 * height:
        raise _Refused(f"{name}: an equirectangular panorama must be 2:1, got {width}x{height}")
    if width < MIN_WIDTH or height < MIN_HEIGHT:
        raise _Refused(f"{name}: image is {width}x{height}, smaller than the {MIN_WIDTH}x{MIN_HEIGHT} this tool reads")
    if width > max_width:
        raise _Refused(
            f"{name}: image is {width}x{height}, larger than the {max_width}x{max_width // 2} this tool reads; "
            "downscale it first (layoutmvs import ... --max-width)"
        )


def _check_unoriented(w: int, h: int, name: str, limit: int) -> None:
    """The checks that hold whatever the EXIF orientation (width and height may still swap)."""
    small, big = min(w, h), max(w, h)
    if small < MIN_HEIGHT or big < MIN_WIDTH:
        raise _Refused(f"{name}: image is {w}x{h}, smaller than the {MIN_WIDTH}x{MIN_HEIGHT} this tool reads")
    if big > limit or w * h > limit * (limit // 2):
        hint = "downscale it first" + ("" if limit >= MAX_SOURCE_WIDTH else " (layoutmvs import ... --max-width)")
        raise _Refused(
            f"{name}: image is {w}x{h}, larger than the {limit}x{limit // 2} this tool reads; {hint} "
            "(refused before decoding)"
        )


def check_image_name(name: str, where: str, folder: str) -> str:
    """``name`` unless it is absolute, holds ``..`` or a backslash (one ``ValueError`` naming ``where``)."""
    if PurePosixPath(name).is_absolute() or _WINDOWS_ABSOLUTE.match(name):
        raise ValueError(f"{where}: {name!r} is an absolute path; images must be relative paths inside {folder}")
    if "\\" in name:
        raise ValueError(f"{where}: {name!r} holds a backslash; write relative paths inside {folder} with '/'")
    if ".." in PurePosixPath(name).parts:
        raise ValueError(f"{where}: {name!r} holds '..'; images must be relative paths inside {folder}")
    return name


def resolve_inside(root: str | os.PathLike[str], name: str, where: str, folder: str) -> Path:
    """The file ``root / name`` resolved (symbolic links followed), refused unless it lies inside ``root``.

    Args:
        root: the folder the name is relative to.
        name: the name as the input file wrote it (checked by :func:`check_image_name` first).
        where: the entry, e.g. ``"poses.json: panoramas[3].image"``, the start of the message.
        folder: the folder's name for the message, e.g. ``"PANOS_DIR"``.

    Raises:
        ValueError: ``name`` is absolute, holds ``..`` or a backslash, or resolves outside ``root``.
    """
    check_image_name(name, where, folder)
    base = Path(root).resolve()
    real = (base / name).resolve()
    if base not in real.parents:
        raise ValueError(
            f"{where}: {name!r} resolves to {str(real)!r}, outside {folder} {str(base)!r} "
            "(a symbolic link out of the folder is refused)"
        )
    return real


# ------------------------------------------------------------------------------------------------ decoding


def _quiet_pillow() -> None:
    """Give Pillow's logger a NullHandler: a plugin's ``logger.error`` about a malformed file (the TIFF
    plugin has some) would otherwise reach Python's last-resort handler, an extra stderr line beside the
    one error this module raises. Handlers an application configures still receive the records."""
    log = logging.getLogger("PIL")
    if not any(isinstance(h, logging.NullHandler) for h in log.handlers):
        log.addHandler(logging.NullHandler())


@contextlib.contextmanager
def _opened(path: Path, name: str, formats: Sequence[str]) -> Iterator[Any]:
    """``Image.open`` of ``path`` (the header only), every failure a ``ValueError`` naming ``name``."""
    from PIL import Image, UnidentifiedImageError

    _quiet_pillow()

    try:
        f = open_regular(path, name)  # a FIFO or device is refused, never read; closed below
    except NotRegularFileError as e:
        raise _Refused(str(e)) from None
    except OSError as e:
        raise _Refused(f"{name}: cannot open the file ({e.strerror or e})") from None
    try:
        try:
            with warnings.catch_warnings():  # the size is checked by the caller, against this module's limits
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                im = Image.open(f, formats=list(formats))
        except Image.DecompressionBombError as e:
            raise _Refused(f"{name}: image header claims too many pixels; refused before decoding ({e})") from None
        except UnidentifiedImageError:
            raise _Refused(f"{name}: not an image this tool reads ({', '.join(formats)})") from None
        except _Refused:
            raise
        except Exception as e:  # noqa: BLE001 - a malformed header, whatever Pillow raises for it
            raise _Refused(f"{name}: not a readable image ({type(e).__name__}: {e})") from None
        with im:
            yield im
    finally:
        f.close()


def _orientation(im: Any) -> int | None:
    """EXIF orientation (1-8) when it is known without decoding (a PNG's late eXIf chunk is not), else None."""
    if im.format == "PNG" and "exif" not in im.info:
        return None
    try:
        value = im.getexif().get(0x0112, 1)
    except Exception:  # noqa: BLE001 - unreadable EXIF: no orientation
        return 1
    return int(value) if isinstance(value, int) and 1 <= value <= 8 else 1


def image_header(
    path: str | os.PathLike[str], what: str = "panorama image", formats: Sequence[str] = FORMATS
) -> ImageHeader:
    """The :class:`ImageHeader` of an image file (nothing decoded).

    Raises:
        FileNotFoundError: no such file. ValueError: not an image of ``formats`` (naming the file).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    with _opened(path, str(path), formats) as im:
        return ImageHeader(int(im.size[0]), int(im.size[1]), str(im.format), str(im.mode), _orientation(im))


def _grey16_to_l(im: Any, mode: str) -> Any:
    """16-bit / 32-bit integer / float grey -> 8-bit ``L`` (scaled, see the module docstring)."""
    from PIL import Image

    src = np.asarray(im)
    out = np.empty(src.shape[:2], dtype=np.uint8)
    for r in range(0, src.shape[0], _ROW_BLOCK):
        block = src[r : r + _ROW_BLOCK]
        if mode == "F":
            v = np.nan_to_num(block.astype(np.float32), nan=0.0, posinf=1.0, neginf=0.0)
            out[r : r + _ROW_BLOCK] = np.rint(np.clip(v, 0.0, 1.0) * 255.0).astype(np.uint8)
        else:
            v = np.clip(block.astype(np.int64), 0, 65535)
            out[r : r + _ROW_BLOCK] = ((v * 255 + 32767) // 65535).astype(np.uint8)
    return Image.fromarray(out)


def _to_l_or_rgb(im: Any, name: str) -> Any:
    """Any Pillow mode -> ``L`` or ``RGB`` (8 bits a channel, alpha dropped; the module docstring)."""
    mode = im.mode
    if mode in ("L", "RGB"):
        return im
    if mode == "1":
        return im.convert("L")
    if mode in ("LA", "La"):
        return (im.convert("LA") if mode == "La" else im).convert("L")
    if mode.startswith("I") or mode == "F":
        return _grey16_to_l(im, mode)
    try:
        return im.convert("RGB")
    except ValueError:
        raise _Refused(f"{name}: unsupported colour mode {mode}") from None


def _pixels(img: Any, target: tuple[int, int] | None) -> np.ndarray:
    """``img`` (``L`` or ``RGB``) as uint8 ``(h, w[, 3])``, resized to ``target`` ``(w, h)`` if given.

    The filters of :func:`~layoutmvs.geometry.sampling.resize_equirect` on 8 bits: a box average when the
    factor is whole, else anti-aliased bilinear (pixel centres at ``+ 0.5``, as docs/design.md). Pillow
    resizes strips of :data:`_STRIP_PIXELS` output pixels from the whole source (its filter reads the
    rows around each strip), written into one array: no full-size intermediate image.
    """
    from PIL import Image

    if target is None or tuple(img.size) == tuple(target):
        return np.asarray(img)
    w, h = img.size
    tw, th = target
    whole = w % tw == 0 and h % th == 0 and w // tw == h // th
    flt = Image.Resampling.BOX if whole else Image.Resampling.BILINEAR
    out = np.empty((th, tw, 3) if img.mode == "RGB" else (th, tw), np.uint8)
    step = max(1, _STRIP_PIXELS // tw)
    for r0 in range(0, th, step):
        r1 = min(th, r0 + step)
        box = (0.0, r0 * h / th, float(w), r1 * h / th)
        out[r0:r1] = np.asarray(img.resize((tw, r1 - r0), flt, box=box, reducing_gap=None))
    return out


def _orient(arr: np.ndarray, orientation: int) -> np.ndarray:
    """Apply EXIF ``orientation`` to a stored ``(h, w[, C])`` array (``ImageOps.exif_transpose``'s table)."""
    t = (1, 0, 2) if arr.ndim == 3 else (1, 0)
    if orientation == 2:
        return arr[:, ::-1]
    if orientation == 3:
        return arr[::-1, ::-1]
    if orientation == 4:
        return arr[::-1]
    if orientation == 5:  # Pillow's TRANSPOSE
        return arr.transpose(t)
    if orientation == 6:  # ROTATE_270: clockwise
        return np.rot90(arr, -1)
    if orientation == 7:  # TRANSVERSE
        return arr[::-1, ::-1].transpose(t)
    if orientation == 8:  # ROTATE_90: counter-clockwise
        return np.rot90(arr, 1)
    return arr


def _decode(
    path: str | os.PathLike[str],
    what: str,
    max_width: int,
    downscale: bool,
    formats: Sequence[str],
    name: str | None,
) -> tuple[np.ndarray, tuple[int, int]]:
    """``(image, (width, height) before resizing, EXIF orientation applied)``."""
    from PIL import ImageFile

    path = Path(path)
    name = str(path) if name is None else name
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {name}")
    limit = MAX_SOURCE_WIDTH if downscale else max_width
    with _opened(path, name, formats) as im:
        w, h = int(im.size[0]), int(im.size[1])
        _check_unoriented(w, h, name, limit)
        orient = _orientation(im)
        if orient is not None:  # the whole size check before decoding
            swap = orient in (5, 6, 7, 8)
            check_panorama_size(h if swap else w, w if swap else h, name, limit)
        if downscale and max(w, h) > max_width and im.format in ("JPEG", "MPO"):
            # libjpeg's DCT scaling (1/2, 1/4, 1/8), never below the target, whichever way the image is stored
            im.draft(None, (max_width // 2, max_width // 2))
        try:
            ImageFile.LOAD_TRUNCATED_IMAGES = False  # a truncated file is an error, never padded
            with warnings.catch_warnings():  # decoder warnings (corrupt EXIF...) change no pixel
                warnings.simplefilter("ignore")
                im.load()
                if orient is None:  # a PNG whose eXIf chunk follows the pixels: known now
                    orient = _orientation(im) or 1
                swap = orient in (5, 6, 7, 8)
                size0 = (h, w) if swap else (w, h)  # the header's size, oriented (draft may have reduced im)
                check_panorama_size(*size0, name, limit)
                img = _to_l_or_rgb(im, name)
                target = None
                if downscale and size0[0] > max_width:  # in the stored frame
                    target = (max_width // 2, max_width) if swap else (max_width, max_width // 2)
                arr = _orient(_pixels(img, target), orient)
                del img
        except _Refused:
            raise
        except MemoryError:
            raise
        except Exception as e:  # noqa: BLE001 - whatever a decoder raises on malformed bytes
            text = " ".join(str(e).split()) or type(e).__name__
            raise _Refused(f"{name}: the {what} is truncated or corrupt ({type(e).__name__}: {text})") from None
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=-1)
    if arr.dtype != np.uint8 or arr.ndim != 3 or arr.shape[2] != 3:  # pragma: no cover - _to_l_or_rgb's contract
        raise _Refused(f"{name}: decoded to {arr.dtype} {arr.shape}, expected 8-bit RGB")
    check_panorama_size(arr.shape[1], arr.shape[0], name, max_width)
    return np.ascontiguousarray(arr), size0


def read_map_pixels(
    path: str | os.PathLike[str],
    what: str,
    modes: Sequence[str],
    convert: dict[str, str] | None = None,
    max_width: int = MAX_SOURCE_WIDTH,
    formats: Sequence[str] = ("PNG",),
) -> np.ndarray:
    """Decode a per-pixel map (a class-id or range image) with a panorama's safeguards, pixels untouched.

    The header is read first and the size bounded (at most ``max_width x max_width / 2`` pixels, no
    minimum and no aspect rule: a map is checked against its panorama by the caller); the file is decoded
    completely (truncated or corrupt: ``ValueError`` naming the file); its mode must be one of ``modes``.

    Args:
        path: the file.
        what: a few words for the messages, e.g. ``"2D-3D-S depth image"``.
        modes: the Pillow modes accepted, e.g. ``("I;16", "I;16B", "I;16L", "I")``.
        convert: modes converted by Pillow before the array is taken, e.g. ``{"P": "RGB"}`` (exact for
            palettes; alpha dropped for ``{"RGBA": "RGB"}``).
        max_width: see above.
        formats: the Pillow formats accepted.

    Returns:
        ``np.asarray`` of the (converted) image: ``(H, W)`` or ``(H, W, C)``.

    Raises:
        FileNotFoundError: no such file. ValueError: ``"<file>: ..."``.
    """
    from PIL import ImageFile

    path = Path(path)
    name = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    with _opened(path, name, formats) as im:
        w, h = int(im.size[0]), int(im.size[1])
        if max(w, h) > max_width or w * h > max_width * (max_width // 2):
            raise _Refused(
                f"{name}: image is {w}x{h}, larger than the {max_width}x{max_width // 2} this tool reads "
                "(refused before decoding)"
            )
        if im.mode not in modes:
            raise _Refused(f"{name}: expected a {what} of mode {' or '.join(modes)}, got mode {im.mode}")
        try:
            ImageFile.LOAD_TRUNCATED_IMAGES = False
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                im.load()
                target = (convert or {}).get(im.mode)
                arr = np.asarray(im.convert(target) if target else im)
        except MemoryError:
            raise
        except Exception as e:  # noqa: BLE001 - whatever a decoder raises on malformed bytes
            text = " ".join(str(e).split()) or type(e).__name__
            raise _Refused(f"{name}: the {what} is truncated or corrupt ({type(e).__name__}: {text})") from None
    return np.ascontiguousarray(arr)


def read_rgb_panorama(
    path: str | os.PathLike[str],
    what: str = "panorama image",
    max_width: int = MAX_WIDTH,
    formats: Sequence[str] = FORMATS,
    name: str | None = None,
) -> np.ndarray:
    """Decode an equirectangular RGB panorama (the rules: the module docstring).

    Args:
        path: the file.
        what: a few words for the error messages, e.g. ``"ZInD panorama image"``.
        max_width: the widest accepted (its height is half); wider images are refused before decoding.
        formats: the Pillow formats accepted (``("PNG",)`` for a scene folder's ``rgb/<id>.png``).
        name: the file's name in the messages (default ``str(path)``), e.g. relative to a scene folder.

    Returns:
        ``(H, W, 3)`` uint8 with ``W = 2H``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: ``"<file>: ..."``: not an image of ``formats``, too small, too large, not 2:1,
            truncated or corrupt, or of an unsupported colour mode.

    An unchanged file read again in this process is not decoded again (:data:`DECODED`,
    :mod:`~layoutmvs.io.decode_cache`); the array returned is the caller's own either way.
    """
    width = int(max_width)
    return DECODED.read(path, (width, tuple(formats)), lambda: _decode(path, what, width, False, formats, name)[0])


def import_rgb_panorama(
    path: str | os.PathLike[str],
    what: str = "panorama image",
    max_width: int = MAX_WIDTH,
    source_name: str | None = None,
) -> tuple[np.ndarray, ImageSource]:
    """Decode a panorama for import: as :func:`read_rgb_panorama`, but one wider than ``max_width`` (up to
    :data:`MAX_SOURCE_WIDTH`) is downscaled to ``max_width x max_width / 2`` instead of refused.

    Args:
        path: the file.
        what: for the error messages.
        max_width: the width of the result at most (even, :func:`check_max_width`).
        source_name: the path recorded in the :class:`ImageSource` and named in the messages (default
            ``str(path)``).

    Returns:
        ``(image, source)``: ``(H, W, 3)`` uint8 and where it came from (its size after the EXIF orientation,
        before resizing; ``resized_to`` ``(W, H)`` or ``None``).
    """
    max_width = check_max_width(max_width, "max_width")
    img, (w0, h0) = _decode(path, what, max_width, True, FORMATS, source_name)
    h, w = img.shape[:2]
    resized = None if (w, h) == (w0, h0) else (int(w), int(h))
    return img, ImageSource(source_name if source_name is not None else str(path), int(w0), int(h0), resized)
