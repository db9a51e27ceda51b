"""Multi-view samples for MVS training: a reference panorama and its ``K`` source panoramas.

:class:`MultiViewDataset` turns scenes (in-memory :class:`~layoutmvs.data.scene.Scene` objects or
scene folders, docs/design.md) into samples; :func:`collate_multiview` batches them;
:class:`MultiViewDataModule` splits a dataset folder into train/val/test by scene and builds the
loaders (Hydra: ``conf/data/synthetic.yaml``).

**Samples.** One per ``(scene, reference panorama)`` whose room (``Panorama.room``; panoramas with
``room=None`` form one group per scene) holds at least ``K`` other panoramas. ``V = 1 + K`` views,
reference first:

==================== ================= ======= =====================================================
key                  shape             dtype   meaning
==================== ================= ======= =====================================================
image                (V, 3, H, W)      float32 RGB in [0, 1]
T_world_cam          (V, 4, 4)         float32 camera-to-world poses
T_src_ref            (K, 4, 4)         float32 ``inv(T_world_src) @ T_world_ref``
semantic             (V, H, W)         int64   docs/design.md classes, 0 where absent
depth                (V, H, W)         float32 range (m), 0 = unknown
layout_depth         (V, H, W)         float32 layout range (m), 0 = unknown
has_semantic         (V,)              bool    the view has a semantic map
has_depth            (V,)              bool    the view has a depth map
has_layout_depth     (V,)              bool    the view has a layout depth map
camera_height        (V,)              float32 camera z - floor_z of its room (m), NaN without room
floor_z, ceiling_z   (V,)              float32 world z of its room's floor / ceiling, NaN without
layout_corners       (V, Nmax, 3)      float32 ``(u, v_ceiling, v_floor)`` px at height H, NaN pad
layout_num_corners   (V,)              int64   corners per view (0 = no 2D layout)
layout_occluded      (V, Nmax)         bool    Layout2D.occluded, False pad
scene                str                       scene name
pano_ids             list[str]                 the V panorama ids
==================== ================= ======= =====================================================

The three ``layout_*`` keys are present when at least one view has ``extras["layout"]`` (a
:class:`~layoutmvs.layout.layout2d.Layout2D`); :func:`collate_multiview` pads them across a batch.

**View selection.** ``"nearest"`` (default, deterministic): the ``K`` other panoramas of the same
room with the smallest camera-centre distance to the reference, ties broken by panorama id, in
that order. ``"random"``: ``K`` distinct panoramas of the same room drawn from the sample's
``(seed, epoch, index)`` generator (for training variety). A reference with fewer than ``K``
candidates raises ``ValueError`` at construction, naming the scene, the panorama and the count;
with ``allow_fewer=True`` that reference is dropped instead and a line is appended to
``dataset.skipped``.

**Resizing** to height ``H`` (any even height, width ``2H``): the image with an anti-aliased
filter -- an exact box (area) filter when both factors are whole (seam-true: no block crosses the
``u = 0 / W`` seam), otherwise torch's anti-aliased bilinear (``antialias=True``); semantic maps
with nearest neighbour; range maps (depth, layout depth) with nearest neighbour by default
(``range_resize="nearest"``: the value at the source pixel under the target pixel centre, never an
average across a depth edge, 0 stays unknown) or ``"min"``: the minimum of the *valid* (non-zero)
values in each block for whole downscale factors (the nearest surface; 0 only when the whole block
is unknown), nearest otherwise. 2D layouts via :meth:`Layout2D.resized`.

**Caching.** The index reads folder scenes with ``read_scene(path, load_images=False)`` (poses,
rooms, 2D layouts; no PNG decoded). Loading is lazy: with ``cache=True`` the first sample of a scene
decodes (``layoutmvs.data.folder.load_panorama``) and resizes all its panoramas, and the resized
arrays (image as uint8) stay in memory in the process that built them (each DataLoader worker
builds its own; about ``H * W * 12`` bytes per panorama with depth maps); the full-resolution
arrays are not kept. With ``cache=False`` every sample decodes just its ``V`` panoramas. With
``cache_dir``, folder scenes are also stored as one uncompressed ``.npz`` per scene, keyed by the
resolved scene path, the newest file modification time in the folder, ``H`` and the range filter,
written atomically (temporary file + ``os.replace``), so a second run or another worker skips PNG
decoding entirely.

**Seeding.** Augmentation and random view selection draw from
``numpy.random.default_rng(SeedSequence([seed, epoch, index]))``. ``dataset[i]`` uses
``dataset.epoch`` (:meth:`MultiViewDataset.set_epoch`); ``dataset[(epoch, i)]`` names the epoch
explicitly, which is what :class:`EpochSampler` yields, so samples stay the same whatever the
number of workers (Lightning calls ``sampler.set_epoch`` every epoch).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytorch_lightning as pl
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from layoutmvs.geometry import relative_pose, resize_equirect

from .augment import Augment
from .images import read_rgb_panorama
from .scene import Panorama, Scene

__all__ = [
    "MultiViewDataset",
    "MultiViewDataModule",
    "EpochSampler",
    "collate_multiview",
    "split_of",
    "find_scene_folders",
    "resize_image",
    "resize_nearest",
    "resize_range",
]

SPLITS = ("train", "val", "test")
_CACHE_VERSION = 1


# ----------------------------------------------------------------------------------------- resizing


def _check_height(height: int) -> int:
    height = int(height)
    if height <= 0 or height % 2:
        raise ValueError(f"height: expected a positive even number, got {height}")
    return height


def resize_image(image: np.ndarray, height: int) -> np.ndarray:
    """Resize an equirectangular RGB image with anti-aliasing (see the module docstring).

    Args:
        image: ``(h, w, 3)`` uint8 (or float in [0, 1]) with ``w = 2h``.
        height: target height ``H``; the width is ``2H``.

    Returns:
        ``(H, 2H, 3)`` uint8.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image: expected shape (h, w, 3), got {img.shape}")
    if img.dtype == np.uint8:
        x = torch.tensor(img).permute(2, 0, 1)[None].float()  # a copy: the input may be read-only
    else:
        x = torch.tensor(img, dtype=torch.float32).permute(2, 0, 1)[None] * 255.0
    y = resize_equirect(x, int(height))
    out = y[0].permute(1, 2, 0).round_().clamp_(0, 255).to(torch.uint8).numpy()
    return np.ascontiguousarray(out)


def _nearest_index(n_in: int, n_out: int) -> np.ndarray:
    """Source index under each target pixel centre: ``floor((i + 0.5) * n_in / n_out)``."""
    return np.minimum(((np.arange(n_out) + 0.5) * n_in / n_out).astype(np.int64), n_in - 1)


def resize_nearest(array: np.ndarray, height: int) -> np.ndarray:
    """Nearest-neighbour resize of a ``(h, w)`` map (class ids, element ids) to ``(H, 2H)``, dtype kept."""
    a = np.asarray(array)
    if a.ndim != 2:
        raise ValueError(f"map: expected shape (h, w), got {a.shape}")
    rows = _nearest_index(a.shape[0], height)
    cols = _nearest_index(a.shape[1], 2 * height)
    return np.ascontiguousarray(a[rows[:, None], cols[None, :]])


def resize_range(array: np.ndarray, height: int, mode: str = "nearest") -> np.ndarray:
    """Resize a ``(h, w)`` range map (m, 0 = unknown) to ``(H, 2H)`` float32 without averaging.

    Args:
        array: the range map.
        height: target height ``H``.
        mode: ``"nearest"`` or ``"min"`` (minimum of the valid values per block for whole
            downscale factors, nearest otherwise).
    """
    a = np.asarray(array, dtype=np.float32)
    if a.ndim != 2:
        raise ValueError(f"range map: expected shape (h, w), got {a.shape}")
    if mode not in ("nearest", "min"):
        raise ValueError(f"range_resize: expected 'nearest' or 'min', got {mode!r}")
    h, w = a.shape
    H, W = height, 2 * height
    if mode == "min" and h % H == 0 and w % W == 0 and (h, w) != (H, W):
        fh, fw = h // H, w // W
        blocks = np.where(a > 0, a, np.inf).reshape(H, fh, W, fw)
        out = blocks.min(axis=(1, 3))
        out[~np.isfinite(out)] = 0.0
        return out.astype(np.float32)
    return resize_nearest(a, height).astype(np.float32)


# ------------------------------------------------------------------------------------ scene access


def _read_scene(path: Path, load_images: bool) -> Scene:
    """``layoutmvs.data.folder.read_scene``, imported lazily (the folder reader is optional here)."""
    try:
        from .folder import read_scene
    except ImportError as err:  # pragma: no cover - depends on the tree
        raise ImportError(
            f"reading the scene folder {str(path)!r} needs layoutmvs.data.folder.read_scene: {err}"
        ) from err
    return read_scene(path, load_images=load_images)


def find_scene_folders(root: str | Path) -> list[Path]:
    """Scene folders under ``root``, sorted: ``root`` itself if it holds ``scene.json``, else every
    folder below it that does (searched recursively, not below a scene folder)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"scene root {str(root)!r} is not a folder")
    if (root / "scene.json").is_file():
        return [root]
    found: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(root):
        if "scene.json" in filenames:
            found.append(Path(dirpath))
            dirnames.clear()
        else:
            dirnames.sort()
    return sorted(found)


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


class MultiViewDataset(Dataset):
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
        self.height = _check_height(height)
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
                self._entries.append(_SceneEntry(_read_scene(path, load_images=False), path))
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
        from .folder import load_panorama

        return load_panorama(dataclasses.replace(pano, extras=dict(pano.extras)), entry.path)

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
            layout = p.extras.get("layout")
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
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    @staticmethod
    def _load_npz(path: Path) -> dict[str, _ViewData]:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            views: dict[str, _ViewData] = {}
            for k, pid in enumerate(z["pano_ids"].tolist()):
                get = {n: (z[f"{k}.{n}"] if f"{k}.{n}" in files else None) for n in _ViewData.__dataclass_fields__}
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
            sources = list(s.candidates[: self.num_sources])
        else:
            sources = sorted(rng_select.choice(len(s.candidates), self.num_sources, replace=False).tolist())
            sources = [s.candidates[i] for i in sources]
        panos = [scene.panoramas[j] for j in [s.ref, *sources]]
        views = self._views(s.scene, {p.id for p in panos})
        sample = self._assemble(scene, panos, [views[p.id] for p in panos])
        if self.augment is not None:
            sample = self.augment(sample, rng_augment)
        return sample

    def _assemble(self, scene: Scene, panos: list[Panorama], views: list[_ViewData]) -> dict[str, Any]:
        H, W, V = self.height, self.width, len(panos)
        image = torch.from_numpy(np.stack([v.image for v in views])).permute(0, 3, 1, 2).float().div_(255.0)

        def stack_map(name: str, dtype: np.dtype) -> tuple[torch.Tensor, torch.Tensor]:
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


# ------------------------------------------------------------------------------------------ collate

_LAYOUT_PAD = {"layout_corners": math.nan, "layout_occluded": False}


def collate_multiview(batch: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Batch samples: tensors are stacked (``(B, ...)``), strings and id lists become lists.

    ``layout_corners`` ``(B, V, Nmax, 3)`` / ``layout_occluded`` ``(B, V, Nmax)`` are padded to the
    batch's largest ``Nmax`` (NaN / False); samples without a layout get ``layout_num_corners = 0``.
    """
    if not batch:
        raise ValueError("collate_multiview: empty batch")
    out: dict[str, Any] = {}
    has_layout = any("layout_corners" in b for b in batch)
    keys = list(batch[0].keys())
    if has_layout:
        keys += [k for k in ("layout_corners", "layout_num_corners", "layout_occluded") if k not in keys]
    for key in keys:
        if key in _LAYOUT_PAD:
            V = batch[0]["image"].shape[0]
            n_max = max((b[key].shape[1] for b in batch if key in b), default=0)
            tail = (3,) if key == "layout_corners" else ()
            dtype = torch.float32 if key == "layout_corners" else torch.bool
            padded = torch.full((len(batch), V, n_max, *tail), _LAYOUT_PAD[key], dtype=dtype)
            for i, b in enumerate(batch):
                if key in b:
                    padded[i, :, : b[key].shape[1]] = b[key]
            out[key] = padded
        elif key == "layout_num_corners":
            V = batch[0]["image"].shape[0]
            out[key] = torch.stack([b.get(key, torch.zeros(V, dtype=torch.int64)) for b in batch])
        elif isinstance(batch[0][key], torch.Tensor):
            out[key] = torch.stack([b[key] for b in batch])
        else:
            out[key] = [b[key] for b in batch]
    return out


# ------------------------------------------------------------------------------------------ sampler


class EpochSampler(Sampler):
    """Yields ``(epoch, index)`` keys for :class:`MultiViewDataset`; shuffled per epoch when asked.

    The order of epoch ``e`` is ``torch.randperm`` under a generator seeded from ``(seed, e)``.
    Lightning calls :meth:`set_epoch` at the start of every epoch.
    """

    def __init__(self, length: int, shuffle: bool = False, seed: int = 0) -> None:
        self.length = int(length)
        self.shuffle = bool(shuffle)
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return self.length

    def __iter__(self) -> Iterator[tuple[int, int]]:
        if self.shuffle:
            state = np.random.SeedSequence([self.seed, self.epoch]).generate_state(2, np.uint32)
            g = torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))
            order = torch.randperm(self.length, generator=g).tolist()
        else:
            order = list(range(self.length))
        for i in order:
            yield (self.epoch, i)


# ------------------------------------------------------------------------------------------- splits


def split_of(scene: Scene, fractions: Sequence[float] = (0.8, 0.1, 0.1), salt: str = "") -> str:
    """The split (``"train"``, ``"val"`` or ``"test"``) of a scene, from its own identity only.

    The key is ``"seed:<metadata['seed']>"`` when the scene has a seed, else ``"name:<scene.name>"``;
    ``sha256(salt + key)`` read as a number in ``[0, 1)`` is compared with the cumulative
    ``fractions`` (normalised to sum 1). The assignment of a scene never depends on the other
    scenes, so adding scenes never moves one, and scenes that share a seed share a split.
    """
    fr = np.asarray([float(f) for f in fractions], dtype=np.float64)
    if fr.shape != (3,) or (fr < 0).any() or fr.sum() <= 0:
        raise ValueError(f"splits: expected three non-negative fractions, got {list(fractions)}")
    fr = fr / fr.sum()
    seed = scene.metadata.get("seed")
    key = f"seed:{seed}" if seed is not None else f"name:{scene.name}"
    x = int(hashlib.sha256((salt + key).encode()).hexdigest()[:15], 16) / float(16**15)
    edges = np.cumsum(fr)
    for name, edge in zip(SPLITS, edges, strict=True):
        if x < edge:
            return name
    return SPLITS[int(np.flatnonzero(fr > 0)[-1])]


# --------------------------------------------------------------------------------------- datamodule


class MultiViewDataModule(pl.LightningDataModule):
    """Train/val/test multi-view loaders from a folder of scene folders (or scenes given directly).

    Scenes are split with :func:`split_of` (by scene seed, else name; stable when scenes are
    added). Only the training loader shuffles (:class:`EpochSampler`, seeded by ``seed``) and
    augments (:class:`~layoutmvs.data.augment.Augment`, when ``augment``).

    Args:
        root: a scene folder or a folder of scene folders (needs ``layoutmvs.data.folder``).
        scenes: in-memory scenes (or paths) instead of ``root``.
        num_sources: ``K`` source views per sample.
        height: image height ``H`` (even); width ``2H``.
        batch_size: samples per batch.
        num_workers: DataLoader workers (``persistent_workers`` only applies when > 0).
        view_selection: ``"nearest"`` or ``"random"`` for training; val/test always use nearest.
        allow_fewer: drop references with fewer than ``K`` candidates instead of raising.
        splits: train/val/test fractions.
        val_root, test_root: optional folders whose scenes form the whole val (test) split, e.g. a
            fixed benchmark split; the scenes of ``root`` that the hash puts in that split then train.
        split_salt: a string mixed into the split hash (a different, equally stable partition).
        augment: augment the training set; ``augment_roll`` / ``augment_flip`` /
            ``augment_photometric`` / ``flip_prob`` configure it.
        cache, cache_dir, range_resize: see :class:`MultiViewDataset`.
        seed: seed of the sampler and of the per-sample generators.
        pin_memory, persistent_workers, drop_last: DataLoader options (drop_last for train only).
    """

    def __init__(
        self,
        root: str | Path | None = None,
        scenes: Sequence[Scene | str | Path] | None = None,
        num_sources: int = 2,
        height: int = 128,
        batch_size: int = 4,
        num_workers: int = 0,
        view_selection: str = "nearest",
        allow_fewer: bool = False,
        splits: Sequence[float] = (0.8, 0.1, 0.1),
        split_salt: str = "",
        augment: bool = True,
        augment_roll: bool = True,
        augment_flip: bool = True,
        augment_photometric: bool = True,
        flip_prob: float = 0.5,
        cache: bool = True,
        cache_dir: str | Path | None = None,
        range_resize: str = "nearest",
        seed: int = 0,
        pin_memory: bool = False,
        persistent_workers: bool = True,
        drop_last: bool = False,
        val_root: str | Path | None = None,
        test_root: str | Path | None = None,
    ) -> None:
        super().__init__()
        if (root is None) == (scenes is None):
            raise ValueError("MultiViewDataModule: give exactly one of root and scenes")
        self.root = None if root is None else Path(root)
        self._given = None if scenes is None else list(scenes)
        self.num_sources = int(num_sources)
        self.height = _check_height(height)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.view_selection = view_selection
        self.allow_fewer = bool(allow_fewer)
        self.splits = tuple(float(f) for f in splits)
        self.split_salt = str(split_salt)
        self.augment = bool(augment)
        self.augment_roll = bool(augment_roll)
        self.augment_flip = bool(augment_flip)
        self.augment_photometric = bool(augment_photometric)
        self.flip_prob = float(flip_prob)
        self.cache = bool(cache)
        self.cache_dir = cache_dir
        self.range_resize = range_resize
        self.seed = int(seed)
        self.pin_memory = bool(pin_memory)
        self.persistent_workers = bool(persistent_workers)
        self.drop_last = bool(drop_last)
        self.fixed_roots = {split: Path(r) for split, r in (("val", val_root), ("test", test_root)) if r is not None}
        self.datasets: dict[str, MultiViewDataset] = {}
        self._split_items: dict[str, list[Scene | Path]] | None = None

    def split_items(self) -> dict[str, list[Scene | Path]]:
        """Scenes (or scene folders) per split, in a stable order (folder order / given order)."""
        if self._split_items is None:
            items: dict[str, list[Scene | Path]] = {s: [] for s in SPLITS}
            if self._given is not None:
                for item in self._given:
                    scene = item if isinstance(item, Scene) else _read_scene(Path(item), load_images=False)
                    items[split_of(scene, self.splits, self.split_salt)].append(item)
            else:
                assert self.root is not None
                for path in find_scene_folders(self.root):
                    scene = _read_scene(path, load_images=False)
                    items[split_of(scene, self.splits, self.split_salt)].append(path)
            for split, fixed in self.fixed_roots.items():
                items["train"].extend(items[split])
                items[split] = list(find_scene_folders(fixed))
            self._split_items = items
        return self._split_items

    def _make(self, split: str) -> MultiViewDataset:
        train = split == "train"
        aug = (
            Augment(
                roll=self.augment_roll,
                flip=self.augment_flip,
                flip_prob=self.flip_prob,
                photometric=self.augment_photometric,
            )
            if train and self.augment
            else None
        )
        return MultiViewDataset(
            self.split_items()[split],
            num_sources=self.num_sources,
            height=self.height,
            view_selection=self.view_selection if train else "nearest",
            augment=aug,
            cache=self.cache,
            seed=self.seed,
            allow_fewer=self.allow_fewer,
            cache_dir=self.cache_dir,
            range_resize=self.range_resize,
        )

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets a stage needs (``fit``: train + val; ``validate``; ``test``; ``predict``
        and ``None``: all)."""
        wanted = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",)}.get(stage or "", SPLITS)
        for split in wanted:
            if split not in self.datasets:
                self.datasets[split] = self._make(split)

    def _loader(self, split: str) -> DataLoader:
        if split not in self.datasets:
            self.setup({"train": "fit", "val": "validate", "test": "test"}[split])
        ds = self.datasets[split]
        train = split == "train"
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            sampler=EpochSampler(len(ds), shuffle=train, seed=self.seed),
            collate_fn=collate_multiview,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            persistent_workers=self.persistent_workers and self.num_workers > 0,
            drop_last=self.drop_last and train,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader("train")

    def val_dataloader(self) -> DataLoader:
        return self._loader("val")

    def test_dataloader(self) -> DataLoader:
        return self._loader("test")
