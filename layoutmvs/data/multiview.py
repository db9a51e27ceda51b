"""Multi-view samples for MVS training: a reference panorama and its ``K`` source panoramas.

:class:`MultiViewDataset` turns scenes (in-memory :class:`~layoutmvs.formats.scene.Scene` objects or
scene folders) into samples; :func:`~layoutmvs.data.mvs_batch.collate_mvs` batches them into the typed
:class:`~layoutmvs.data.mvs_batch.MVSBatch`; :class:`~layoutmvs.data.datamodule.MultiViewDataModule` splits
a dataset folder into train/val/test by scene and builds the loaders (Hydra: ``conf/data/synthetic.yaml``).
The samples' keys, shapes and dtypes, the view selection, the resizing, the caching and the seeding are
docs/design.md's, "Multi-view samples".
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import DTypeLike
from torch.utils.data import Dataset

from layoutmvs.data.scene_folders import find_scene_folders
from layoutmvs.formats.scene import Panorama, Scene
from layoutmvs.geometry import relative_pose
from layoutmvs.io.atomic import atomic_write
from layoutmvs.io.images import read_rgb_panorama
from layoutmvs.io.resize import resize_image, resize_nearest, resize_range

__all__ = [
    "MultiViewDataset",
    "find_scene_folders",
    "read_scene_folder",
    "check_height",
    "SPLITS",
]

SPLITS = ("train", "val", "test")
_CACHE_VERSION = 1


# ----------------------------------------------------------------------------------------- resizing


def check_height(height: int) -> int:
    height = int(height)
    if height <= 0 or height % 2:
        raise ValueError(f"height: expected a positive even number, got {height}")
    return height


def read_scene_folder(path: Path, load_images: bool) -> Scene:
    """``layoutmvs.formats.folder.read_scene``, imported lazily (the folder reader is optional here)."""
    try:
        from layoutmvs.formats.folder import read_scene
    except ImportError as err:  # pragma: no cover - depends on the tree
        raise ImportError(
            f"reading the scene folder {str(path)!r} needs layoutmvs.formats.folder.read_scene: {err}"
        ) from err
    return read_scene(path, load_images=load_images)


def _newest_mtime_ns(folder: Path) -> int:
    newest = 0
    for dirpath, _dirnames, filenames in os.walk(folder):
        for name in filenames:
            newest = max(newest, os.stat(os.path.join(dirpath, name)).st_mtime_ns)
    return newest


@dataclass
class _ViewData:
    """One panorama resized to the dataset's height (what the cache holds)."""

    image: np.ndarray  # (H, W, 3) uint8
    semantic: np.ndarray | None  # (H, W) uint8
    depth: np.ndarray | None  # (H, W) float32
    layout_depth: np.ndarray | None  # (H, W) float32
    layout: np.ndarray | None  # (N, 3) float64 corners at height H
    occluded: np.ndarray | None  # (N,) bool


@dataclass
class _SceneEntry:
    scene: Scene  # poses, rooms and metadata (images possibly not loaded)
    path: Path | None  # scene folder, or None for an in-memory scene


@dataclass
class _SampleIndex:
    scene: int
    ref: int  # index into scene.panoramas
    candidates: tuple[int, ...]  # same-room panoramas, nearest first (ties by id)


def _room_key(p: Panorama) -> str | None:
    return p.room


# ------------------------------------------------------------------------------------------ dataset


class MultiViewDataset(Dataset[Any]):
    """Reference + ``K`` source panoramas per sample (see the module docstring for everything).

    Args:
        scenes: a list of :class:`Scene` objects and/or scene-folder paths, or one root folder
            (a scene folder, or a folder of scene folders, see :func:`find_scene_folders`).
        num_sources: ``K >= 0`` (``0``: single-view samples, one per panorama, ``V = 1``).
        height: target image height ``H`` (even); the width is ``2H``.
        view_selection: ``"nearest"`` or ``"random"``.
        augment: called as ``augment(sample, rng)`` (e.g. :class:`~layoutmvs.data.augment.Augment`);
            ``None`` for none.
        cache: keep the resized arrays in memory (per process).
        seed: base seed of the per-sample generators.
        allow_fewer: drop references with fewer than ``K`` candidates (noted in ``skipped``)
            instead of raising.
        cache_dir: optional folder for the on-disk ``.npz`` cache of folder scenes.
        range_resize: ``"nearest"`` or ``"min"`` for depth and layout depth.

    Attributes:
        skipped: one line per dropped reference (``allow_fewer=True``).
        loads: how many times a scene was decoded and resized (for tests and profiling).
        epoch: the epoch used by ``dataset[i]``.
    """

    def __init__(
        self,
        scenes: Sequence[Scene | str | Path] | str | Path,
        num_sources: int = 2,
        height: int = 128,
        view_selection: str = "nearest",
        augment: Callable[[dict[str, Any], np.random.Generator], dict[str, Any]] | None = None,
        cache: bool = True,
        seed: int = 0,
        allow_fewer: bool = False,
        cache_dir: str | Path | None = None,
        range_resize: str = "nearest",
    ) -> None:
        if int(num_sources) < 0:
            raise ValueError(f"num_sources: expected >= 0, got {num_sources}")
        if view_selection not in ("nearest", "random"):
            raise ValueError(f"view_selection: expected 'nearest' or 'random', got {view_selection!r}")
        if range_resize not in ("nearest", "min"):
            raise ValueError(f"range_resize: expected 'nearest' or 'min', got {range_resize!r}")
        self.num_sources = int(num_sources)
        self.height = check_height(height)
        self.width = 2 * self.height
        self.view_selection = view_selection
        self.augment = augment
        self.cache = bool(cache)
        self.seed = int(seed)
        self.allow_fewer = bool(allow_fewer)
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self.range_resize = range_resize
        self.epoch = 0
        self.loads = 0
        self.skipped: list[str] = []
        self._cache: dict[int, dict[str, _ViewData]] = {}

        if isinstance(scenes, str | Path):
            items: list[Scene | str | Path] = list(find_scene_folders(scenes))
        else:
            items = list(scenes)
        self._entries: list[_SceneEntry] = []
        for item in items:
            if isinstance(item, Scene):
                self._entries.append(_SceneEntry(item, None))
            elif isinstance(item, str | Path):
                path = Path(item)
                self._entries.append(_SceneEntry(read_scene_folder(path, load_images=False), path))
            else:
                raise TypeError(f"scenes: expected Scene objects or paths, got {type(item).__name__}")
        self._samples: list[_SampleIndex] = []
        for si, entry in enumerate(self._entries):
            self._index_scene(si, entry.scene)

    # ---------------------------------------------------------------- indexing

    def _index_scene(self, si: int, scene: Scene) -> None:
        ids = [p.id for p in scene.panoramas]
        if len(set(ids)) != len(ids):
            raise ValueError(f"scene {scene.name!r}: panorama ids are not unique")
        centres = np.stack([p.position for p in scene.panoramas]) if scene.panoramas else np.zeros((0, 3))
        K = self.num_sources
        for ri, ref in enumerate(scene.panoramas):
            others = [j for j, p in enumerate(scene.panoramas) if j != ri and _room_key(p) == _room_key(ref)]
            dist = {j: float(np.linalg.norm(centres[j] - centres[ri])) for j in others}
            others.sort(key=lambda j: (dist[j], scene.panoramas[j].id))
            if len(others) < K:
                msg = (
                    f"scene {scene.name!r}: reference panorama {ref.id!r} (room {ref.room!r}) has "
                    f"{len(others)} other panorama(s) in its room, fewer than num_sources={K}"
                )
                if not self.allow_fewer:
                    raise ValueError(msg + " (pass allow_fewer=True to drop such references)")
                self.skipped.append(msg)
                continue
            self._samples.append(_SampleIndex(si, ri, tuple(others)))

    def __len__(self) -> int:
        return len(self._samples)

    @property
    def scenes(self) -> list[Scene]:
        """The scenes (as indexed; folder scenes without their images)."""
        return [e.scene for e in self._entries]

    def set_epoch(self, epoch: int) -> None:
        """Epoch used by ``dataset[i]`` for the per-sample generators."""
        self.epoch = int(epoch)

    def sample_info(self, index: int) -> tuple[str, str, list[str]]:
        """``(scene name, reference id, nearest-first candidate ids)`` of sample ``index``."""
        s = self._samples[index]
        sc = self._entries[s.scene].scene
        return sc.name, sc.panoramas[s.ref].id, [sc.panoramas[j].id for j in s.candidates]

    def __getstate__(self) -> dict[str, Any]:
        # Workers started with "spawn" build their own cache instead of receiving a copy.
        state = self.__dict__.copy()
        state["_cache"] = {}
        return state

    # ---------------------------------------------------------------- loading

    def _load_panorama(self, si: int, pano: Panorama) -> Panorama:
        """``pano`` with its arrays decoded: a decoded copy for a folder scene (the index keeps none)."""
        entry = self._entries[si]
        if entry.path is None or pano.image is not None:
            return pano
        # lazy: keeps this module free of PIL, shapely until it is needed
        from layoutmvs.formats.folder import load_panorama

        return load_panorama(dataclasses.replace(pano, extras=dict(pano.extras), files=dict(pano.files)), entry.path)

    def _disk_cache_file(self, si: int) -> Path | None:
        entry = self._entries[si]
        if self.cache_dir is None or entry.path is None:
            return None
        resolved = entry.path.resolve()
        key = f"v{_CACHE_VERSION}|{resolved}|{_newest_mtime_ns(resolved)}|{self.height}|{self.range_resize}"
        digest = hashlib.sha1(key.encode()).hexdigest()[:20]
        return self.cache_dir / f"{resolved.name}-{digest}.npz"

    def _build_views(self, si: int, ids: set[str] | None = None) -> dict[str, _ViewData]:
        """Decode and resize the panoramas ``ids`` of scene ``si`` (all when ``None``)."""
        scene = self._entries[si].scene
        self.loads += 1
        H = self.height
        views: dict[str, _ViewData] = {}
        for p in scene.panoramas:
            if ids is not None and p.id not in ids:
                continue
            p = self._load_panorama(si, p)
            image = p.image
            if image is None:
                if p.image_path is None:
                    raise ValueError(f"scene {scene.name!r}: panorama {p.id!r} has no image and no image_path")
                image = read_rgb_panorama(p.image_path)
            layout = p.layout
            corners = occ = None
            if layout is not None:
                lay = layout.resized(H)
                corners, occ = lay.corners.copy(), np.asarray(lay.occluded, bool).copy()
            views[p.id] = _ViewData(
                image=resize_image(image, H),
                semantic=None if p.semantic is None else resize_nearest(np.asarray(p.semantic, np.uint8), H),
                depth=None if p.depth is None else resize_range(p.depth, H, self.range_resize),
                layout_depth=(None if p.layout_depth is None else resize_range(p.layout_depth, H, self.range_resize)),
                layout=corners,
                occluded=occ,
            )
        return views

    @staticmethod
    def _save_npz(path: Path, views: dict[str, _ViewData]) -> None:
        arrays: dict[str, np.ndarray] = {"pano_ids": np.array(list(views), dtype=str)}
        for k, v in enumerate(views.values()):
            for name in ("image", "semantic", "depth", "layout_depth", "layout", "occluded"):
                val = getattr(v, name)
                if val is not None:
                    arrays[f"{k}.{name}"] = val
        path.parent.mkdir(parents=True, exist_ok=True)

        def save(tmp: Path) -> None:
            with open(tmp, "xb") as f:  # a file object: np.savez adds no ".npz" to it
                np.savez(f, **arrays)  # type: ignore[arg-type]  # numpy's stub reads a ** key as allow_pickle

        atomic_write(path, save)

    @staticmethod
    def _load_npz(path: Path) -> dict[str, _ViewData]:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            views: dict[str, _ViewData] = {}
            for k, pid in enumerate(z["pano_ids"].tolist()):
                get: dict[str, Any] = {
                    n: (z[f"{k}.{n}"] if f"{k}.{n}" in files else None) for n in _ViewData.__dataclass_fields__
                }
                views[str(pid)] = _ViewData(**get)
        return views

    def _views(self, si: int, ids: set[str]) -> dict[str, _ViewData]:
        """Resized views of scene ``si``: the whole scene when caching, else at least ``ids``."""
        views = self._cache.get(si)
        if views is not None:
            return views
        npz = self._disk_cache_file(si)
        if npz is not None and npz.is_file():
            views = self._load_npz(npz)
        else:
            whole = self.cache or npz is not None
            views = self._build_views(si, None if whole else ids)
            if npz is not None:
                self._save_npz(npz, views)
        if self.cache:
            self._cache[si] = views
        return views

    # ---------------------------------------------------------------- samples

    def _generators(self, epoch: int, index: int) -> tuple[np.random.Generator, np.random.Generator]:
        ss = np.random.SeedSequence([self.seed, epoch, index])
        sel, aug = ss.spawn(2)
        return np.random.default_rng(sel), np.random.default_rng(aug)

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        if isinstance(key, tuple | list):
            epoch, index = int(key[0]), int(key[1])
        else:
            epoch, index = self.epoch, int(key)
        if not 0 <= index < len(self._samples):
            raise IndexError(f"sample index {index} out of range for a dataset of {len(self._samples)}")
        s = self._samples[index]
        scene = self._entries[s.scene].scene
        rng_select, rng_augment = self._generators(epoch, index)
        if self.view_selection == "nearest":
            source_indices = list(s.candidates[: self.num_sources])
        else:
            drawn = sorted(rng_select.choice(len(s.candidates), self.num_sources, replace=False).tolist())
            source_indices = [s.candidates[i] for i in drawn]
        panos = [scene.panoramas[j] for j in [s.ref, *source_indices]]
        views = self._views(s.scene, {p.id for p in panos})
        sample = self._assemble(scene, panos, [views[p.id] for p in panos])
        if self.augment is not None:
            sample = self.augment(sample, rng_augment)
        return sample

    def _assemble(self, scene: Scene, panos: list[Panorama], views: list[_ViewData]) -> dict[str, Any]:
        H, W, V = self.height, self.width, len(panos)
        image = torch.from_numpy(np.stack([v.image for v in views])).permute(0, 3, 1, 2).float().div_(255.0)

        def stack_map(name: str, dtype: DTypeLike) -> tuple[torch.Tensor, torch.Tensor]:
            arrs = [getattr(v, name) for v in views]
            has = torch.tensor([a is not None for a in arrs], dtype=torch.bool)
            out = np.zeros((V, H, W), dtype=dtype)
            for i, a in enumerate(arrs):
                if a is not None:
                    out[i] = a
            return torch.from_numpy(out), has

        semantic, has_sem = stack_map("semantic", np.int64)
        depth, has_depth = stack_map("depth", np.float32)
        layout_depth, has_ld = stack_map("layout_depth", np.float32)
        T64 = torch.from_numpy(np.stack([p.T_world_cam for p in panos])).to(torch.float64)
        T_src_ref = relative_pose(T64[None, 1:], T64[None, 0])[0]
        rooms = {r.id: r for r in scene.rooms}
        floor = [rooms[p.room].floor_z if p.room in rooms else math.nan for p in panos]
        ceil = [rooms[p.room].ceiling_z if p.room in rooms else math.nan for p in panos]
        cam_h = [float(p.T_world_cam[2, 3]) - f for p, f in zip(panos, floor, strict=True)]
        sample: dict[str, Any] = {
            "image": image,
            "T_world_cam": T64.float(),
            "T_src_ref": T_src_ref.float(),
            "semantic": semantic,
            "depth": depth,
            "layout_depth": layout_depth,
            "has_semantic": has_sem,
            "has_depth": has_depth,
            "has_layout_depth": has_ld,
            "camera_height": torch.tensor(cam_h, dtype=torch.float32),
            "floor_z": torch.tensor(floor, dtype=torch.float32),
            "ceiling_z": torch.tensor(ceil, dtype=torch.float32),
            "scene": scene.name,
            "pano_ids": [p.id for p in panos],
        }
        if any(v.layout is not None for v in views):
            n_max = max(len(v.layout) for v in views if v.layout is not None)
            corners = torch.full((V, n_max, 3), math.nan, dtype=torch.float32)
            occluded = torch.zeros((V, n_max), dtype=torch.bool)
            num = torch.zeros(V, dtype=torch.int64)
            for i, v in enumerate(views):
                if v.layout is not None:
                    n = len(v.layout)
                    corners[i, :n] = torch.tensor(v.layout, dtype=torch.float32)
                    occluded[i, :n] = torch.tensor(np.asarray(v.occluded, bool))
                    num[i] = n
            sample["layout_corners"] = corners
            sample["layout_num_corners"] = num
            sample["layout_occluded"] = occluded
        return sample
