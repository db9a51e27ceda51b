"""The typed multi-view batch: what the data layer gives the MVS systems and what the methods build.

:class:`MVSBatch` (with its :class:`MVSElements`) is the one batch type of the multi-view seam:
:func:`collate_mvs` makes it from :class:`~layoutmvs.data.multiview.MultiViewDataset` samples, the systems
read it by attribute, and :func:`~layoutmvs.methods.mvs_common.run_mvs` builds one for inference. Its fields
(only ``images`` and ``T_src_ref`` required), their shapes and dtypes, checked once at construction (one
``ValueError`` naming the field, ``TypeError`` for a wrong kind), and its names (the samples' ``image`` is
``images`` here, the inference labels at ``h x w`` are ``reference_labels``, ``element_*`` are
``elements.*``) are docs/design.md's, section "The multi-view batch". There is no dict form.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from layoutmvs.layout.layout2d import Layout2D

__all__ = ["MVSBatch", "MVSElements", "collate_mvs", "SAMPLE_KEYS"]

#: The keys of a :class:`~layoutmvs.data.multiview.MultiViewDataset` sample (``layout_*`` optional).
SAMPLE_KEYS = (
    "image", "T_world_cam", "T_src_ref", "semantic", "depth", "layout_depth", "has_semantic", "has_depth",
    "has_layout_depth", "camera_height", "floor_z", "ceiling_z", "scene", "pano_ids", "layout_corners",
    "layout_num_corners", "layout_occluded",
)  # fmt: skip
_LAYOUT_KEYS = ("layout_corners", "layout_num_corners", "layout_occluded")
#: sample key -> field, where they differ.
_RENAMED = {"image": "images", "scene": "scene_names"}
_FLOAT, _INT, _BOOL = "floating-point", "integer", "bool"


def _kind(t: torch.Tensor) -> str:
    if t.dtype == torch.bool:
        return _BOOL
    return _FLOAT if torch.is_floating_point(t) else _INT


def _check(owner: str, name: str, value: object, expected: Sequence[tuple[str, int | None]], kind: str) -> None:
    """Raise unless ``value`` is a tensor of ``kind`` whose shape matches ``expected`` (``(label, size)``;
    ``None``: any size)."""
    if not isinstance(value, torch.Tensor):
        raise TypeError(f"{owner}.{name}: expected a torch.Tensor, got {type(value).__name__}")
    shape = tuple(value.shape)
    ok = len(shape) == len(expected) and all(s is None or s == n for n, (_, s) in zip(shape, expected, strict=False))
    if not ok:
        want = ", ".join(label if size is None else (f"{label}={size}" if label != str(size) else label)
                         for label, size in expected)  # fmt: skip
        raise ValueError(f"{owner}.{name}: expected shape ({want}), got {shape}")
    if _kind(value) != kind:
        raise TypeError(f"{owner}.{name}: expected a {kind} tensor, got {value.dtype}")


def _fixed(n: int) -> tuple[str, int]:
    return (str(n), n)


def _move(value: Any, device: torch.device | str, non_blocking: bool) -> Any:
    return value.to(device, non_blocking=non_blocking) if isinstance(value, torch.Tensor) else value


@dataclass(frozen=True)
class MVSElements:
    """The layout elements of the reference views (:func:`~layoutmvs.layout.elements.batch_elements`).

    Attributes:
        normals: ``(B, E, 3)`` float unit normals in the reference frame (0 ceiling, 1 floor, ``2 + i`` walls).
        index: ``(B, h, w)`` int, the element each pixel sees (-1: none), at the cost volume's size.
        unit_distances: ``(B, E)`` float plane distances at camera height 1 (NaN padding).
        valid: ``(B, E)`` bool, the element exists.
        distances: optional ``(B, E)`` float true distances (m), NaN where unknown: the training targets.
    """

    normals: torch.Tensor
    index: torch.Tensor
    unit_distances: torch.Tensor
    valid: torch.Tensor
    distances: torch.Tensor | None = None

    def __post_init__(self) -> None:
        own = "MVSElements"
        _check(own, "normals", self.normals, [("B", None), ("E", None), _fixed(3)], _FLOAT)
        B, E = self.normals.shape[:2]
        _check(own, "index", self.index, [("B", B), ("h", None), ("w", None)], _INT)
        _check(own, "unit_distances", self.unit_distances, [("B", B), ("E", E)], _FLOAT)
        _check(own, "valid", self.valid, [("B", B), ("E", E)], _BOOL)
        if self.distances is not None:
            _check(own, "distances", self.distances, [("B", B), ("E", E)], _FLOAT)

    @classmethod
    def from_dict(cls, elements: Mapping[str, torch.Tensor]) -> MVSElements:
        """From the dict of :func:`~layoutmvs.layout.elements.batch_elements` (``distances`` optional)."""
        return cls(
            normals=elements["normals"],
            index=elements["index"],
            unit_distances=elements["unit_distances"],
            valid=elements["valid"],
            distances=elements.get("distances"),
        )

    @property
    def num_elements(self) -> int:
        """``E``."""
        return int(self.normals.shape[1])

    @property
    def height(self) -> int:
        """``h``, the rows of the index map."""
        return int(self.index.shape[-2])

    def to(self, device: torch.device | str, non_blocking: bool = False) -> MVSElements:
        """The same elements on ``device`` (a new object)."""
        moved = {f.name: _move(getattr(self, f.name), device, non_blocking) for f in dataclasses.fields(self)}
        return MVSElements(**moved)


@dataclass(frozen=True)
class MVSBatch:
    """A batch of reference views with their sources (see the module docstring for every field)."""

    images: torch.Tensor
    T_src_ref: torch.Tensor
    T_world_cam: torch.Tensor | None = None
    semantic: torch.Tensor | None = None
    depth: torch.Tensor | None = None
    layout_depth: torch.Tensor | None = None
    has_semantic: torch.Tensor | None = None
    has_depth: torch.Tensor | None = None
    has_layout_depth: torch.Tensor | None = None
    camera_height: torch.Tensor | None = None
    floor_z: torch.Tensor | None = None
    ceiling_z: torch.Tensor | None = None
    layout_corners: torch.Tensor | None = None
    layout_num_corners: torch.Tensor | None = None
    layout_occluded: torch.Tensor | None = None
    scene_names: list[str] | None = None
    pano_ids: list[list[str]] | None = None
    elements: MVSElements | None = None
    reference_labels: torch.Tensor | None = None

    def __post_init__(self) -> None:
        own = "MVSBatch"
        _check(own, "images", self.images, [("B", None), ("V", None), _fixed(3), ("H", None), ("W", None)], _FLOAT)
        B, V, _, H, W = self.images.shape
        if V < 1:
            raise ValueError(f"{own}.images: expected at least one view (V >= 1), got {tuple(self.images.shape)}")
        b, v, k = ("B", B), ("V", V), ("K", V - 1)
        _check(own, "T_src_ref", self.T_src_ref, [b, k, _fixed(4), _fixed(4)], _FLOAT)
        optional: list[tuple[str, list[tuple[str, int | None]], str]] = [
            ("T_world_cam", [b, v, _fixed(4), _fixed(4)], _FLOAT),
            ("semantic", [b, v, ("H", H), ("W", W)], _INT),
            ("depth", [b, v, ("H", H), ("W", W)], _FLOAT),
            ("layout_depth", [b, v, ("H", H), ("W", W)], _FLOAT),
            ("has_semantic", [b, v], _BOOL),
            ("has_depth", [b, v], _BOOL),
            ("has_layout_depth", [b, v], _BOOL),
            ("camera_height", [b, v], _FLOAT),
            ("floor_z", [b, v], _FLOAT),
            ("ceiling_z", [b, v], _FLOAT),
            ("layout_num_corners", [b, v], _INT),
            ("reference_labels", [b, ("H/4", H // 4), ("W/4", W // 4)], _INT),
        ]
        if self.layout_corners is not None:
            _check(own, "layout_corners", self.layout_corners, [b, v, ("N", None), _fixed(3)], _FLOAT)
            n = ("N", int(self.layout_corners.shape[2]))
            optional.append(("layout_occluded", [b, v, n], _BOOL))
            if self.layout_num_corners is None:
                raise ValueError(f"{own}.layout_num_corners: needed with layout_corners")
        elif self.layout_num_corners is not None or self.layout_occluded is not None:
            raise ValueError(f"{own}.layout_corners: needed with layout_num_corners / layout_occluded")
        for name, expected, kind in optional:
            value = getattr(self, name)
            if value is not None:
                _check(own, name, value, expected, kind)
        if self.scene_names is not None and len(self.scene_names) != B:
            raise ValueError(f"{own}.scene_names: expected {B} names (B), got {len(self.scene_names)}")
        if self.pano_ids is not None and (len(self.pano_ids) != B or any(len(ids) != V for ids in self.pano_ids)):
            got = [len(ids) for ids in self.pano_ids]
            raise ValueError(f"{own}.pano_ids: expected {B} lists (B) of {V} ids (V), got lengths {got}")
        if self.elements is not None:
            if not isinstance(self.elements, MVSElements):
                raise TypeError(f"{own}.elements: expected MVSElements, got {type(self.elements).__name__}")
            el = self.elements
            want = [b, ("H/4", H // 4), ("W/4", W // 4)]
            _check(own, "elements.index", el.index, want, _INT)

    # ---------------------------------------------------------------- sizes and views

    @property
    def batch_size(self) -> int:
        """``B``."""
        return int(self.images.shape[0])

    @property
    def num_views(self) -> int:
        """``V = 1 + K``."""
        return int(self.images.shape[1])

    @property
    def num_sources(self) -> int:
        """``K``, the source views per reference."""
        return self.num_views - 1

    @property
    def height(self) -> int:
        """``H``."""
        return int(self.images.shape[-2])

    @property
    def width(self) -> int:
        """``W``."""
        return int(self.images.shape[-1])

    @property
    def reference_images(self) -> torch.Tensor:
        """``(B, 3, H, W)``."""
        return self.images[:, 0]

    @property
    def source_images(self) -> torch.Tensor:
        """``(B, K, 3, H, W)``."""
        return self.images[:, 1:]

    def require(self, name: str, why: str) -> Any:
        """The field ``name``, or a ``ValueError`` saying that ``why`` needs it and the batch has none."""
        value = getattr(self, name)
        if value is None:
            raise ValueError(f"MVSBatch.{name}: {why} needs it, and the batch has none")
        return value

    def reference_layouts(self) -> list[Layout2D | None]:
        """The reference view's 2D layout of every sample (``None`` where it has fewer than 3 finite corners)."""
        B = self.batch_size
        if self.layout_corners is None or self.layout_num_corners is None:
            return [None] * B
        corners = self.layout_corners[:, 0].detach().cpu().double().numpy()  # (B, N, 3)
        num = self.layout_num_corners[:, 0].detach().cpu().numpy()
        occ = None if self.layout_occluded is None else self.layout_occluded[:, 0].detach().cpu().numpy()
        out: list[Layout2D | None] = []
        for i in range(B):
            n = int(num[i])
            if n < 3 or not np.isfinite(corners[i, :n]).all():
                out.append(None)
                continue
            try:
                out.append(Layout2D(corners[i, :n], self.height, self.width, None if occ is None else occ[i, :n]))
            except ValueError:
                out.append(None)
        return out

    # ---------------------------------------------------------------- devices

    def to(self, device: torch.device | str, non_blocking: bool = False) -> MVSBatch:
        """The same batch with every tensor on ``device`` (a new object; Lightning calls this)."""
        moved: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, MVSElements):
                moved[f.name] = value.to(device, non_blocking)
            else:
                moved[f.name] = _move(value, device, non_blocking)
        return MVSBatch(**moved)

    def pin_memory(self) -> MVSBatch:
        """The same batch in pinned memory (``DataLoader(pin_memory=True)`` calls this)."""
        pinned: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, MVSElements):
                value = MVSElements(**{g.name: _pin(getattr(value, g.name)) for g in dataclasses.fields(value)})
            pinned[f.name] = _pin(value)
        return MVSBatch(**pinned)


def _pin(value: Any) -> Any:
    return value.pin_memory() if isinstance(value, torch.Tensor) else value


# ------------------------------------------------------------------------------------------ collate


def _stack(samples: Sequence[Mapping[str, Any]], key: str) -> torch.Tensor:
    values = [s[key] for s in samples]
    shapes = {tuple(v.shape) for v in values}
    if len(shapes) > 1:
        raise ValueError(f"collate_mvs: sample key {key!r} has different shapes across the batch: {sorted(shapes)}")
    return torch.stack(values)


def collate_mvs(samples: Sequence[Mapping[str, Any]]) -> MVSBatch:
    """Batch :class:`~layoutmvs.data.multiview.MultiViewDataset` samples into an :class:`MVSBatch`.

    Tensors are stacked (``(B, ...)``); ``layout_corners`` ``(B, V, N, 3)`` / ``layout_occluded``
    ``(B, V, N)`` are padded to the batch's largest ``N`` (NaN / False), and samples without a layout
    get ``layout_num_corners = 0``. A key other than :data:`SAMPLE_KEYS`, or a key that some samples
    have and others lack (besides the layouts), raises ``ValueError``.
    """
    if not samples:
        raise ValueError("collate_mvs: empty batch")
    for i, s in enumerate(samples):
        unknown = sorted(set(s) - set(SAMPLE_KEYS))
        if unknown:
            raise ValueError(f"collate_mvs: sample {i} has unknown key(s) {unknown} (known: {', '.join(SAMPLE_KEYS)})")
    present = {k for s in samples for k in s}
    fields: dict[str, Any] = {}
    for key in SAMPLE_KEYS:
        if key not in present or key in _LAYOUT_KEYS:
            continue
        missing = [i for i, s in enumerate(samples) if key not in s]
        if missing:
            raise ValueError(f"collate_mvs: samples {missing} lack the key {key!r} that others have")
        name = _RENAMED.get(key, key)
        if isinstance(samples[0][key], torch.Tensor):
            fields[name] = _stack(samples, key)
        else:
            fields[name] = [s[key] if isinstance(s[key], str) else list(s[key]) for s in samples]
    if "layout_corners" in present:
        V = int(samples[0]["image"].shape[0])
        n_max = max(int(s["layout_corners"].shape[1]) for s in samples if "layout_corners" in s)
        corners = torch.full((len(samples), V, n_max, 3), math.nan, dtype=torch.float32)
        occluded = torch.zeros((len(samples), V, n_max), dtype=torch.bool)
        num = torch.zeros((len(samples), V), dtype=torch.int64)
        for i, s in enumerate(samples):
            if "layout_corners" in s:
                n = int(s["layout_corners"].shape[1])
                corners[i, :, :n] = s["layout_corners"]
                num[i] = s["layout_num_corners"]
                if "layout_occluded" in s:
                    occluded[i, :, :n] = s["layout_occluded"]
        fields.update(layout_corners=corners, layout_num_corners=num, layout_occluded=occluded)
    return MVSBatch(**fields)
