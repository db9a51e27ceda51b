"""The typed records of a reconstruction folder (docs/design.md, "Reconstruction output").

What ``reconstruct`` and ``fuse`` write, as frozen dataclasses, each with the one reader and the one
writer of its JSON:

* :class:`ViewRecord` (``views/<id>.json`` of a reconstructed panorama) with its :class:`ElementRecord`
  planes; :meth:`ViewRecord.from_json` applies :func:`~layoutmvs.formats.record_rules.check_record` (one
  ``ValueError`` naming the file and the field), :meth:`ViewRecord.to_json` gives back the JSON the
  pipeline writes, key for key (same order, same values: a record read and written again is the same file);
* :class:`FailedView` (``views/<id>.json`` of a panorama that failed: ``{"pano_id", "status": "failed",
  "error"}``);
* :class:`ReconstructionSummary` (``summary.json``; :func:`~layoutmvs.formats.record_rules.check_summary`), which
  keeps the order of the keys it was read with;
* :class:`Reconstruction`, a folder read by :func:`~layoutmvs.formats.reconstruction_io.read_reconstruction`.

Keys the types do not know (added by a method, the room solve, a later version) are kept in ``extra``, in
their order, and written back verbatim after the known ones. Arrays are the record's own float64 copies;
treat a record as read-only and change it with :func:`dataclasses.replace`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, cast

import numpy as np

from layoutmvs.formats.layout_io import read_horizonnet_json
from layoutmvs.formats.record_rules import check_record, check_summary
from layoutmvs.formats.validate import check_pano_id, show
from layoutmvs.layout.layout2d import Layout2D

__all__ = [
    "ELEMENT_KEYS",
    "VIEW_KEYS",
    "SUMMARY_KEYS",
    "ElementRecord",
    "ViewRecord",
    "FailedView",
    "ReconstructionSummary",
    "Reconstruction",
    "view_from_json",
    "as_view_record",
]

#: The keys of an element :class:`ElementRecord` types, in the order they are written.
ELEMENT_KEYS = ("kind", "normal", "distance", "frame", "measured", "confidence")
#: The keys of a record :class:`ViewRecord` types, in the order they are written (optional ones when set).
VIEW_KEYS = (
    "pano_id",
    "method",
    "camera_height",
    "floor_z",
    "ceiling_z",
    "floor_polygon",
    "polygon_source",
    "elements",
    "layout",
    "image_size",
    "T_world_cam",
    "source_ids",
    "method_info",
    "layout_source",
    "layout_sanitized",
    "layout_repaired",
    "fusion",
)
#: The ``summary.json`` keys :class:`ReconstructionSummary` types (a new summary is written in this order).
SUMMARY_KEYS = (
    "config",
    "method",
    "scene",
    "scene_name",
    "scene_identity",
    "options",
    "seed",
    "sources",
    "use_semantic",
    "layout_tta",
    "ckpt",
    "layout_ckpt",
    "layouts_dir",
    "panoramas",
    "failed",
    "warnings",
    "floor_consensus",
    "timings",
    "fusion",
    "source_reconstruction",
)
_OPTIONAL_VIEW_KEYS = ("polygon_source", "layout_source", "layout_sanitized", "layout_repaired", "fusion")


def _array(x: Any, shape: tuple[int | None, ...], what: str) -> np.ndarray:
    a = np.array(x, dtype=np.float64)  # a copy (writable: torch.as_tensor warns on a read-only array)
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape, strict=True)):
        raise TypeError(f"{what}: expected shape {shape}, got {a.shape}")
    return a


def _extra(data: Mapping[str, Any], known: Sequence[str]) -> dict[str, Any]:
    return {str(k): v for k, v in data.items() if k not in known}


def _check_extra(extra: Mapping[str, Any], known: Sequence[str], what: str) -> dict[str, Any]:
    clash = [k for k in extra if k in known]
    if clash:
        raise TypeError(f"{what}.extra: {clash} are typed fields, not extra keys")
    return dict(extra)


@dataclass(frozen=True, eq=False)
class ElementRecord:
    """One element of a view: a world plane ``normal . X = distance`` (m).

    Attributes:
        kind: ``"ceiling"`` (element 0), ``"floor"`` (element 1) or ``"wall"``.
        normal: ``(3,)`` unit normal, world frame.
        distance: the plane's offset ``d`` (world; the distance from the camera is ``d - normal . t``).
        frame: ``"world"``.
        measured: the method measured the plane (``False``: inferred).
        confidence: the method's confidence in [0, 1].
        extra: the element's other keys (fusion or room-solve fields), written back verbatim.
    """

    kind: str
    normal: np.ndarray
    distance: float
    frame: str = "world"
    measured: bool = False
    confidence: float = 0.0
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", _array(self.normal, (3,), "ElementRecord.normal"))
        object.__setattr__(self, "distance", float(self.distance))
        object.__setattr__(self, "measured", bool(self.measured))
        object.__setattr__(self, "confidence", float(self.confidence))
        object.__setattr__(self, "extra", _check_extra(self.extra, ELEMENT_KEYS, "ElementRecord"))

    @classmethod
    def _parse(cls, el: Mapping[str, Any]) -> ElementRecord:
        """An element that :func:`~layoutmvs.formats.record_rules.check_record` accepted."""
        return cls(
            kind=el["kind"],
            normal=el["normal"],
            distance=el["distance"],
            frame=el.get("frame", "world"),
            measured=el.get("measured", False),
            confidence=el.get("confidence", 0.0),
            extra=_extra(el, ELEMENT_KEYS),
        )

    def to_json(self) -> dict[str, Any]:
        """``{"kind", "normal", "distance", "frame", "measured", "confidence", **extra}``."""
        return {
            "kind": self.kind,
            "normal": self.normal.tolist(),
            "distance": self.distance,
            "frame": self.frame,
            "measured": self.measured,
            "confidence": self.confidence,
            **self.extra,
        }

    def camera_distance(self, position: Any) -> float:
        """The plane's distance from a camera at world ``position`` ``(3,)``: ``d - n . t`` (m)."""
        return self.distance - float(self.normal @ np.asarray(position, dtype=np.float64))


@dataclass(frozen=True, eq=False)
class ViewRecord:
    """A reconstructed panorama: ``views/<id>.json`` (docs/design.md, "Reconstruction output").

    Attributes:
        pano_id: the panorama's id.
        method: the method that made it (``"<method>+fusion"`` once fused).
        camera_height: the camera's height above the floor (m).
        floor_z, ceiling_z: world heights of the floor and the ceiling (m).
        floor_polygon: ``(N, 2)`` world xy, counter-clockwise.
        elements: the ceiling, the floor, then one wall per corner of the 2D layout (world planes).
        layout: the 2D layout used, HorizonNet JSON (``{"uv": ..., "occluded"?}``); :meth:`layout_2d` parses it.
        image_size: ``(H, W)`` of the input panorama.
        T_world_cam: ``(4, 4)`` pose.
        polygon_source: ``"walls"`` / ``"layout"`` / ``"fusion"``; ``None``: not written.
        source_ids: the source panoramas used.
        method_info: what the method reports (e.g. ``fallback``, ``cost_curves``, ``floor_consensus``).
        layout_source: ``"file"`` / ``"network"``; ``None``: not written.
        layout_sanitized, layout_repaired: what the layout sanitizer changed / how a layout was repaired.
        fusion: the fusion's per-element clusters (``mode``, ``cluster``, ``views``, ``fused``,
            ``room_render``) of a fused record.
        extra: the record's other keys, written back verbatim after the known ones.
    """

    pano_id: str
    method: str
    camera_height: float
    floor_z: float
    ceiling_z: float
    floor_polygon: np.ndarray
    elements: tuple[ElementRecord, ...]
    layout: Mapping[str, Any]
    image_size: tuple[int, int]
    T_world_cam: np.ndarray
    polygon_source: str | None = None
    source_ids: tuple[str, ...] = ()
    method_info: Mapping[str, Any] = field(default_factory=dict)
    layout_source: str | None = None
    layout_sanitized: Mapping[str, Any] | None = None
    layout_repaired: Mapping[str, Any] | None = None
    fusion: Mapping[str, Any] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for key in ("camera_height", "floor_z", "ceiling_z"):
            set_(self, key, float(getattr(self, key)))
        set_(self, "floor_polygon", _array(self.floor_polygon, (None, 2), "ViewRecord.floor_polygon"))
        set_(self, "T_world_cam", _array(self.T_world_cam, (4, 4), "ViewRecord.T_world_cam"))
        set_(self, "elements", tuple(self.elements))
        if not all(isinstance(e, ElementRecord) for e in self.elements):
            raise TypeError("ViewRecord.elements: expected ElementRecord items")
        set_(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        set_(self, "source_ids", tuple(str(i) for i in self.source_ids))
        set_(self, "layout", dict(self.layout))
        set_(self, "method_info", dict(self.method_info))
        set_(self, "extra", _check_extra(self.extra, VIEW_KEYS, "ViewRecord"))

    @classmethod
    def from_json(cls, data: Any, where: str, check: bool = True) -> ViewRecord:
        """The record of a ``views/<id>.json`` object.

        Args:
            data: the parsed JSON.
            where: the file (or record) named by the errors.
            check: apply :func:`~layoutmvs.formats.record_rules.check_record`; ``False`` only for a dict this
                process has just built (e.g. :func:`~layoutmvs.methods.record_builder.record_from_estimate`'s),
                which is checked when written.

        Raises:
            ValueError: a malformed record, naming ``where`` and the field (a failed view's record too).
        """
        if isinstance(data, Mapping) and data.get("status") == "failed":
            raise ValueError(f"{where}: the record of a failed panorama (status 'failed'), not a reconstructed one")
        if check:
            check_record(data, where)
        opt = {k: data.get(k) for k in _OPTIONAL_VIEW_KEYS}
        return cls(
            pano_id=data["pano_id"],
            method=data["method"],
            camera_height=data["camera_height"],
            floor_z=data["floor_z"],
            ceiling_z=data["ceiling_z"],
            floor_polygon=data["floor_polygon"],
            elements=tuple(ElementRecord._parse(el) for el in data["elements"]),
            layout=data["layout"],
            image_size=data["image_size"],
            T_world_cam=data["T_world_cam"],
            source_ids=data.get("source_ids", ()),
            method_info=data.get("method_info", {}),
            extra=_extra(data, VIEW_KEYS),
            **opt,
        )

    def to_json(self) -> dict[str, Any]:
        """The ``views/<id>.json`` object: the keys of :data:`VIEW_KEYS` in order (an optional one when not
        ``None``), then ``extra``."""
        out: dict[str, Any] = {
            "pano_id": self.pano_id,
            "method": self.method,
            "camera_height": self.camera_height,
            "floor_z": self.floor_z,
            "ceiling_z": self.ceiling_z,
            "floor_polygon": self.floor_polygon.tolist(),
        }
        if self.polygon_source is not None:
            out["polygon_source"] = self.polygon_source
        out["elements"] = [e.to_json() for e in self.elements]
        out["layout"] = self.layout
        out["image_size"] = list(self.image_size)
        out["T_world_cam"] = self.T_world_cam.tolist()
        out["source_ids"] = list(self.source_ids)
        out["method_info"] = self.method_info
        for key in ("layout_source", "layout_sanitized", "layout_repaired", "fusion"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        out.update(self.extra)
        return out

    @property
    def height(self) -> int:
        """``H`` of the input panorama."""
        return self.image_size[0]

    @property
    def width(self) -> int:
        """``W`` (``2 H``) of the input panorama."""
        return self.image_size[1]

    @property
    def position(self) -> np.ndarray:
        """``(3,)`` the camera's world position (``T_world_cam[:3, 3]``)."""
        return self.T_world_cam[:3, 3]

    @property
    def normals(self) -> np.ndarray:
        """``(E, 3)`` the elements' world normals."""
        return np.array([e.normal for e in self.elements], dtype=np.float64).reshape(-1, 3)

    @property
    def distances(self) -> np.ndarray:
        """``(E,)`` the elements' world plane offsets."""
        return np.array([e.distance for e in self.elements], dtype=np.float64)

    @property
    def measured(self) -> np.ndarray:
        """``(E,)`` bool: which elements the method measured."""
        return np.array([e.measured for e in self.elements], dtype=bool)

    @property
    def confidences(self) -> np.ndarray:
        """``(E,)`` the elements' confidences."""
        return np.array([e.confidence for e in self.elements], dtype=np.float64)

    def camera_distances(self) -> np.ndarray:
        """``(E,)`` each element's plane distance from the camera (m): ``d - n . t`` of the world plane."""
        return cast(np.ndarray, self.distances - self.normals @ self.position)

    def layout_2d(self, where: str | None = None) -> Layout2D:
        """The 2D layout (:class:`Layout2D`, pixels at :attr:`image_size`) of :attr:`layout`.

        Raises:
            ValueError: a malformed layout (named ``where``, default ``"<pano_id>: layout"``).
        """

        H, W = self.image_size
        layout, _ = read_horizonnet_json(dict(self.layout), H, W, source=where or f"{self.pano_id}: layout")
        return layout


@dataclass(frozen=True, eq=False)
class FailedView:
    """A panorama the run could not reconstruct: ``views/<id>.json`` ``{"pano_id", "status": "failed", "error"}``.

    Attributes:
        pano_id: the panorama's id.
        error: why (one line).
        extra: the record's other keys, written back verbatim.
    """

    pano_id: str
    error: str
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "extra", _check_extra(self.extra, ("pano_id", "status", "error"), "FailedView"))

    @classmethod
    def from_json(cls, data: Any, where: str) -> FailedView:
        """The failed view of a ``views/<id>.json`` object; ``ValueError`` naming ``where`` and the field."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
        if data.get("status") != "failed":
            raise ValueError(f"{where}: 'status' must be 'failed' (the record of a failed panorama)")
        pid = check_pano_id(data.get("pano_id"), f"{where}: pano_id")
        if not isinstance(data.get("error", ""), str):
            raise ValueError(f"{where}: 'error' must be a string, got {show(data['error'])}")
        return cls(pid, data.get("error", ""), _extra(data, ("pano_id", "status", "error")))

    def to_json(self) -> dict[str, Any]:
        """``{"pano_id", "status": "failed", "error", **extra}``."""
        return {"pano_id": self.pano_id, "status": "failed", "error": self.error, **self.extra}


def view_from_json(data: Any, where: str) -> ViewRecord | FailedView:
    """A ``views/<id>.json`` object read as what it is: a :class:`FailedView` (``"status": "failed"``) or a
    :class:`ViewRecord`."""
    if isinstance(data, Mapping) and data.get("status") == "failed":
        return FailedView.from_json(data, where)
    return ViewRecord.from_json(data, where)


def as_view_record(rec: ViewRecord | Mapping[str, Any], where: str) -> ViewRecord:
    """``rec`` itself, or the :class:`ViewRecord` of a record dict (checked: :meth:`ViewRecord.from_json`)."""
    if isinstance(rec, ViewRecord):
        return rec
    return ViewRecord.from_json(rec, where)


@dataclass(frozen=True, eq=False)
class ReconstructionSummary:
    """``summary.json`` of a reconstruction (docs/design.md, "Reconstruction output").

    Every key of :data:`SUMMARY_KEYS` is a field (``None``: absent, or ``null`` where the file says so);
    other keys are in ``extra``. ``key_order`` is the order of the keys as read: :meth:`to_json` writes them
    in that order (a summary read and written back is the same file), then the fields set since (not
    ``None`` / empty) in :data:`SUMMARY_KEYS` order, then the new ``extra`` keys.

    Attributes:
        panoramas: per reconstructed panorama ``{"id", "camera_height", "floor_z", "ceiling_z", ...}``.
        failed: per failed panorama ``{"id", "error"}``.
        scene_identity: ``{"name", "panoramas": [{"id", "T_world_cam", "image_size"}]}``.
        fusion: a fused folder's settings and stats; ``source_reconstruction`` the folder it fused.
    """

    scene_identity: Mapping[str, Any]
    panoramas: tuple[Mapping[str, Any], ...] = ()
    failed: tuple[Mapping[str, Any], ...] = ()
    warnings: tuple[str, ...] = ()
    config: Mapping[str, Any] | None = None
    method: str | None = None
    scene: str | None = None
    scene_name: str | None = None
    options: Mapping[str, Any] | None = None
    seed: Any = None
    sources: Any = None
    use_semantic: Any = None
    layout_tta: Any = None
    ckpt: Any = None
    layout_ckpt: Any = None
    layouts_dir: Any = None
    floor_consensus: tuple[Mapping[str, Any], ...] | None = None
    timings: Mapping[str, Any] | None = None
    fusion: Mapping[str, Any] | None = None
    source_reconstruction: str | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)
    key_order: tuple[str, ...] = field(default=(), repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for key in ("panoramas", "failed", "warnings"):
            set_(self, key, tuple(getattr(self, key)))
        if self.floor_consensus is not None:
            set_(self, "floor_consensus", tuple(self.floor_consensus))
        set_(self, "extra", _check_extra(self.extra, SUMMARY_KEYS, "ReconstructionSummary"))
        set_(self, "key_order", tuple(self.key_order))

    @classmethod
    def from_json(cls, data: Any, where: str) -> ReconstructionSummary:
        """The summary of a ``summary.json`` object, checked (:func:`~layoutmvs.formats.record_rules.check_summary`:
        one ``ValueError`` naming ``where`` and the field)."""
        check_summary(data, where)
        known = {k: data[k] for k in SUMMARY_KEYS if k in data}
        return cls(**known, extra=_extra(data, SUMMARY_KEYS), key_order=tuple(str(k) for k in data))

    def _value(self, key: str) -> Any:
        v = getattr(self, key)
        return list(v) if isinstance(v, tuple) else v

    def to_json(self) -> dict[str, Any]:
        """The ``summary.json`` object (key order: see the class)."""
        names = {f.name for f in fields(self)} - {"extra", "key_order"}
        out: dict[str, Any] = {}
        for key in self.key_order:
            if key in names:
                out[key] = self._value(key)
            elif key in self.extra:
                out[key] = self.extra[key]
        for key in SUMMARY_KEYS:
            v = getattr(self, key)
            if key not in out and v is not None and v != ():
                out[key] = self._value(key)
        for key, v in self.extra.items():
            out.setdefault(key, v)
        return out

    @property
    def panorama_ids(self) -> list[str]:
        """The reconstructed panoramas' ids, in order."""
        return [str(p["id"]) for p in self.panoramas]

    def panorama(self, pano_id: str) -> Mapping[str, Any]:
        """The ``panoramas`` entry of ``pano_id`` (``KeyError`` when it has none)."""
        for p in self.panoramas:
            if p["id"] == pano_id:
                return p
        raise KeyError(pano_id)


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """A reconstruction folder, read (:func:`~layoutmvs.formats.reconstruction_io.read_reconstruction`).

    Attributes:
        folder: the folder.
        summary: its ``summary.json``.
        views: the reconstructed panoramas' records, in the summary's order.
        failed: the panoramas that failed, in the summary's order.
    """

    folder: Path
    summary: ReconstructionSummary
    views: list[ViewRecord]
    failed: list[FailedView]

    @property
    def method(self) -> str | None:
        """The summary's ``method``."""
        return self.summary.method

    @property
    def ids(self) -> list[str]:
        """The reconstructed panoramas' ids, in order."""
        return [v.pano_id for v in self.views]

    def view(self, pano_id: str) -> ViewRecord:
        """The record of ``pano_id`` (``KeyError`` when the folder has none)."""
        for v in self.views:
            if v.pano_id == pano_id:
                return v
        raise KeyError(pano_id)
