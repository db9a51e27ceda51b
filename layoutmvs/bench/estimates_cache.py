"""The ``--estimates-dir`` cache of ``layoutmvs bench room-solve``: one safetensors file per scene and run.

Loading a file runs no code (nothing is unpickled). A file ``<method>_<layouts>_<scene>.safetensors`` holds
the consensus-scaled estimates of one scene (:func:`~layoutmvs.bench.room_solve.scene_states`'s ``saved``):

* the arrays as safetensors tensors, named ``<view>/<field>``: ``T_world_cam``; the estimate's ``planes``,
  ``measured``, ``confidence``; ``layout/corners``, ``layout/occluded`` (and ``layout/ceiling_boundary``,
  ``layout/floor_boundary`` when present); the evidence's ``weight`` and ``curves/<element>/distances`` and
  ``curves/<element>/cost`` when present;
* everything else as JSON text in the safetensors ``__metadata__`` key ``"cache"``: :data:`FORMAT`, the
  ``key`` the file was made for (method, layout source, scene folder name, seed, SHA-256 of its
  ``scene.json``), ``consensus_s`` and per view its index, id, room, input size, seconds, the method's name
  and ``info``, the layout's image size and the evidence's curve elements.

The file is written atomically (:func:`~layoutmvs.io.atomic.atomic_write`). Reading it, any file at the
cache name that is not such a file (damaged, truncated, foreign, or made for another scene, method, layout
source or seed) is refused with one :class:`~layoutmvs.errors.InputError` line naming the file (exit 2):
the cache is never silently overwritten nor recomputed, delete the file to recompute. A ``.pkl`` file of
the old pickle cache is never read (it is not at the new name).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.errors import InputError
from layoutmvs.io.atomic import atomic_write
from layoutmvs.io.filekind import check_file
from layoutmvs.io.jsonfile import parse_json_text, plain_json
from layoutmvs.io.safetensors_prefix import read_prefix

__all__ = ["FORMAT", "MAX_HEADER_BYTES", "SavedEstimates", "cache_path", "read_estimates", "write_estimates"]

FORMAT = "layoutmvs-room-solve-estimates-v1"
#: The largest safetensors header (tensor table + JSON) read, in bytes (a 4-view room: about 10 kB).
MAX_HEADER_BYTES = 64 * 2**20
_WHAT = "--estimates-dir"


@dataclass
class SavedEstimates:
    """One scene's consensus-scaled estimates, by view index (what the cache file holds).

    Attributes:
        meta: ``(id, room, T_world_cam, Layout2D)`` (the room solve's ``meta``).
        estimates: the :class:`~layoutmvs.methods.base.ViewEstimate`.
        sizes: the input ``(H, W)``.
        seconds: the method's time.
        consensus_s: the floor consensus's time for the scene.
    """

    meta: dict[int, tuple[Any, ...]] = field(default_factory=dict)
    estimates: dict[int, Any] = field(default_factory=dict)
    sizes: dict[int, tuple[int, int]] = field(default_factory=dict)
    seconds: dict[int, float] = field(default_factory=dict)
    consensus_s: float = 0.0


def cache_path(estimates_dir: str | Path, method: str, layouts: str, scene_dir: str | Path) -> Path:
    """The cache file of one scene, method and layout source."""
    return Path(estimates_dir) / f"{method}_{layouts}_{Path(scene_dir).name}.safetensors"


def _array(x: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(x))


def write_estimates(path: str | Path, saved: SavedEstimates, key: dict[str, Any]) -> Path:
    """Write ``saved`` made for ``key``."""
    # lazy: safetensors only when a cache is written
    from safetensors.numpy import save

    tensors: dict[str, np.ndarray] = {}
    views = []
    for i in sorted(saved.meta):
        pid, room, T, layout = saved.meta[i]
        est = saved.estimates[i]
        p = f"{int(i)}/"
        tensors[p + "T_world_cam"] = _array(T).astype(np.float64)
        tensors[p + "planes"] = _array(est.planes)
        tensors[p + "measured"] = _array(est.measured)
        tensors[p + "confidence"] = _array(est.confidence)
        tensors[p + "layout/corners"] = _array(layout.corners)
        tensors[p + "layout/occluded"] = _array(layout.occluded)
        for name in ("ceiling_boundary", "floor_boundary"):
            if getattr(layout, name) is not None:
                tensors[p + "layout/" + name] = _array(getattr(layout, name))
        unknown = set(est.evidence) - {"curves", "weight"}
        if unknown:
            raise ValueError(f"{_WHAT}: estimate evidence {sorted(unknown)} has no place in the cache format")
        if est.evidence.get("weight") is not None:
            tensors[p + "weight"] = _array(est.evidence["weight"])
        curves = est.evidence.get("curves")
        elements = None if curves is None else sorted(int(k) for k in curves)
        for k in elements or []:
            d, c = curves[k]
            tensors[p + f"curves/{k}/distances"] = _array(d)
            tensors[p + f"curves/{k}/cost"] = _array(c)
        H, W = saved.sizes[i]
        views.append(
            {
                "index": int(i),
                "id": str(pid),
                "room": None if room is None else str(room),
                "size": [int(H), int(W)],
                "seconds": float(saved.seconds[i]),
                "method": str(est.method),
                "info": plain_json(est.info, digits=None),
                "layout": {"height": int(layout.height), "width": int(layout.width)},
                "curves": elements,
            }
        )
    doc = {"format": FORMAT, "key": key, "consensus_s": float(saved.consensus_s), "views": views}
    data = save(tensors, metadata={"cache": json.dumps(doc, allow_nan=False)})
    return atomic_write(path, data)


def _bad(path: Path, why: str) -> InputError:
    return InputError(
        f"{_WHAT}: {str(path)!r} is not a room-solve estimates cache of this run ({why}); delete it to recompute"
    )


def read_estimates(path: str | Path, key: dict[str, Any]) -> SavedEstimates:
    """The :class:`SavedEstimates` :func:`write_estimates` wrote, checked against ``key``.

    Raises:
        FileNotFoundError: no file. InputError: anything else than a cache of this ``key`` (one line naming
            the file; see the module docstring).
    """
    # lazy: safetensors, the layout and method types only when a cache is read
    from safetensors import SafetensorError, safe_open

    from layoutmvs.layout.layout2d import Layout2D
    from layoutmvs.methods.base import ViewEstimate

    path = Path(path)
    check_file(path, _WHAT)  # a FIFO or device: refused before it is read
    prefix = read_prefix(path)
    length, size = prefix.header_bytes, prefix.file_bytes
    if not prefix.fits:
        pickled = " (it starts like a pickle: never unpickled)" if prefix.pickled else ""
        raise _bad(path, f"not a safetensors file: a header length of {length:,} in {size:,} bytes{pickled}")
    if length > MAX_HEADER_BYTES:
        raise _bad(path, f"a header of {length:,} bytes, more than {MAX_HEADER_BYTES:,}")
    try:
        with safe_open(str(path), framework="numpy") as f:
            header = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, RuntimeError, ValueError, TypeError) as exc:
        raise _bad(path, f"not a valid safetensors file: {' '.join(str(exc).split())[:200]}") from None
    if "cache" not in header:
        raise _bad(path, "no 'cache' entry in its safetensors metadata")
    doc = parse_json_text(header["cache"], f"{_WHAT}: {str(path)!r}: metadata 'cache'", expect=dict)
    if doc.get("format") != FORMAT:
        raise _bad(path, f"format {doc.get('format')!r}, expected {FORMAT!r}")
    if doc.get("key") != key:
        raise _bad(path, f"made for {doc.get('key')!r}, this run is {key!r}")
    try:
        saved = SavedEstimates()
        for v in doc["views"]:
            i = v["index"]
            if not isinstance(i, int) or i in saved.meta:
                raise ValueError(f"view index {i!r} is not a new integer")
            p = f"{i}/"
            boundaries = {n: tensors.get(p + "layout/" + n) for n in ("ceiling_boundary", "floor_boundary")}
            layout = Layout2D(
                tensors[p + "layout/corners"],
                v["layout"]["height"],
                v["layout"]["width"],
                tensors[p + "layout/occluded"],
                **boundaries,
            )
            T = tensors[p + "T_world_cam"]
            if T.shape != (4, 4) or T.dtype != np.float64 or not np.isfinite(T).all():
                raise ValueError(f"view {i}: T_world_cam is not a finite (4, 4) float64 array")
            evidence: dict[str, Any] = {}
            if p + "weight" in tensors:
                evidence["weight"] = tensors[p + "weight"]
            if v["curves"] is not None:
                evidence["curves"] = {
                    int(k): (tensors[p + f"curves/{k}/distances"], tensors[p + f"curves/{k}/cost"]) for k in v["curves"]
                }
            if not isinstance(v["info"], dict) or not isinstance(v["method"], str):
                raise ValueError(f"view {i}: method or info of the wrong type")
            est = ViewEstimate(
                tensors[p + "planes"], tensors[p + "measured"], tensors[p + "confidence"], v["method"], v["info"]
            )
            est.evidence = evidence
            room = v["room"]
            if not isinstance(v["id"], str) or not (room is None or isinstance(room, str)):
                raise ValueError(f"view {i}: id or room of the wrong type")
            H, W = (int(n) for n in v["size"])
            seconds = float(v["seconds"])
            if not math.isfinite(seconds):
                raise ValueError(f"view {i}: seconds not finite")
            saved.meta[i] = (v["id"], room, T, layout)
            saved.estimates[i] = est
            saved.sizes[i] = (H, W)
            saved.seconds[i] = seconds
        saved.consensus_s = float(doc["consensus_s"])
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise _bad(path, f"malformed: {type(exc).__name__} {' '.join(str(exc).split())[:200]}") from None
    return saved
