"""Batches of multi-view samples: the collate function, the epoch-seeded sampler, the split and the data module.

:class:`MultiViewDataModule` (config ``conf/data/synthetic.yaml``) builds one
:class:`~layoutmvs.data.multiview.MultiViewDataset` per split (train / val / test by a hash of each
scene's seed, :func:`split_of`), batches with :func:`~layoutmvs.data.mvs_batch.collate_mvs` (its loaders
yield :class:`~layoutmvs.data.mvs_batch.MVSBatch`) and samples with :class:`EpochSampler`, so that
samples stay the same whatever the number of workers.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytorch_lightning as pl
import torch
from torch.utils.data import DataLoader, Sampler

from layoutmvs.data.augment import Augment
from layoutmvs.data.multiview import SPLITS, MultiViewDataset, check_height, find_scene_folders, read_scene_folder
from layoutmvs.data.mvs_batch import collate_mvs
from layoutmvs.formats.scene import Scene

__all__ = [
    "EpochSampler",
    "LoaderConfig",
    "MultiViewDataModule",
    "SampleConfig",
    "SplitConfig",
    "collate_mvs",
    "split_of",
]

_DEFAULT_AUGMENT = Augment()


# ------------------------------------------------------------------------------------------ sampler


class EpochSampler(Sampler[tuple[int, int]]):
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


_VIEW_SELECTIONS = ("nearest", "random")
_RANGE_RESIZES = ("nearest", "min")


@dataclass(frozen=True)
class SampleConfig:
    """How :class:`MultiViewDataModule`'s datasets read samples (the keywords of
    :class:`~layoutmvs.data.multiview.MultiViewDataset` of the same names), checked at construction.

    Attributes:
        view_selection: ``"nearest"`` or ``"random"`` for training; val/test always use nearest.
        allow_fewer: drop references with fewer than ``K`` candidates instead of raising.
        cache, cache_dir, range_resize: see :class:`~layoutmvs.data.multiview.MultiViewDataset`.
    """

    view_selection: str = "nearest"
    allow_fewer: bool = False
    cache: bool = True
    cache_dir: str | Path | None = None
    range_resize: str = "nearest"

    def __post_init__(self) -> None:
        if self.view_selection not in _VIEW_SELECTIONS:
            raise ValueError(f"view_selection: expected one of {_VIEW_SELECTIONS}, got {self.view_selection!r}")
        if self.range_resize not in _RANGE_RESIZES:
            raise ValueError(f"range_resize: expected one of {_RANGE_RESIZES}, got {self.range_resize!r}")


@dataclass(frozen=True)
class SplitConfig:
    """How :func:`split_of` assigns scenes: the train/val/test ``fractions`` and a ``salt`` mixed into the hash."""

    fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    salt: str = ""

    def __post_init__(self) -> None:
        fr = tuple(float(f) for f in self.fractions)  # Hydra passes a ListConfig
        if len(fr) != 3 or min(fr) < 0 or sum(fr) <= 0 or not all(np.isfinite(fr)):
            raise ValueError(f"splits: expected three non-negative fractions, got {list(self.fractions)}")
        object.__setattr__(self, "fractions", fr)
        object.__setattr__(self, "salt", str(self.salt))


@dataclass(frozen=True)
class LoaderConfig:
    """DataLoader options of :class:`MultiViewDataModule` besides batch size and workers.

    Attributes:
        pin_memory: pin batches (:meth:`~layoutmvs.data.mvs_batch.MVSBatch.pin_memory`).
        persistent_workers: keep the workers between epochs (only applies when ``num_workers > 0``).
        drop_last: drop the last, smaller training batch.
    """

    pin_memory: bool = False
    persistent_workers: bool = True
    drop_last: bool = False


class MultiViewDataModule(pl.LightningDataModule):
    """Train/val/test multi-view loaders from a folder of scene folders (or scenes given directly).

    Scenes are split with :func:`split_of` (by scene seed, else name; stable when scenes are
    added). Only the training loader shuffles (:class:`EpochSampler`, seeded by ``seed``) and
    augments (with ``augment``). Hydra builds the grouped options from nested ``_target_`` nodes
    (``conf/data/synthetic.yaml``).

    Args:
        root: a scene folder or a folder of scene folders (needs ``layoutmvs.formats.folder``).
        scenes: in-memory scenes (or paths) instead of ``root``.
        num_sources: ``K`` source views per sample.
        height: image height ``H`` (even); width ``2H``.
        batch_size: samples per batch.
        num_workers: DataLoader workers.
        seed: seed of the sampler and of the per-sample generators.
        val_root, test_root: optional folders whose scenes form the whole val (test) split, e.g. a
            fixed benchmark split; the scenes of ``root`` that the hash puts in that split then train.
        samples: how samples are read (:class:`SampleConfig`).
        split: the split fractions and salt (:class:`SplitConfig`).
        loader: the other DataLoader options (:class:`LoaderConfig`).
        augment: the training set's :class:`~layoutmvs.data.augment.Augment` (its real-photo
            augmentations, pano stretch, colour and nadir erasing, are off by default); ``None``: none.
    """

    def __init__(
        self,
        root: str | Path | None = None,
        scenes: Sequence[Scene | str | Path] | None = None,
        num_sources: int = 2,
        height: int = 128,
        batch_size: int = 4,
        num_workers: int = 0,
        seed: int = 0,
        val_root: str | Path | None = None,
        test_root: str | Path | None = None,
        samples: SampleConfig | None = None,
        split: SplitConfig | None = None,
        loader: LoaderConfig | None = None,
        augment: Augment | None = _DEFAULT_AUGMENT,
    ) -> None:
        super().__init__()
        if (root is None) == (scenes is None):
            raise ValueError("MultiViewDataModule: give exactly one of root and scenes")
        self.root = None if root is None else Path(root)
        self._given = None if scenes is None else list(scenes)
        self.num_sources = int(num_sources)
        self.height = check_height(height)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.seed = int(seed)
        self.samples = samples if samples is not None else SampleConfig()
        self.split = split if split is not None else SplitConfig()
        self.loader = loader if loader is not None else LoaderConfig()
        self.augment = augment
        self.fixed_roots = {split: Path(r) for split, r in (("val", val_root), ("test", test_root)) if r is not None}
        self.datasets: dict[str, MultiViewDataset] = {}
        self._split_items: dict[str, list[Scene | str | Path]] | None = None

    def split_items(self) -> dict[str, list[Scene | str | Path]]:
        """Scenes (or scene folders) per split, in a stable order (folder order / given order)."""
        if self._split_items is None:
            items: dict[str, list[Scene | str | Path]] = {s: [] for s in SPLITS}
            if self._given is not None:
                for item in self._given:
                    scene = item if isinstance(item, Scene) else read_scene_folder(Path(item), load_images=False)
                    items[split_of(scene, self.split.fractions, self.split.salt)].append(item)
            else:
                assert self.root is not None
                for path in find_scene_folders(self.root):
                    scene = read_scene_folder(path, load_images=False)
                    items[split_of(scene, self.split.fractions, self.split.salt)].append(path)
            for split, fixed in self.fixed_roots.items():
                items["train"].extend(items[split])
                items[split] = list(find_scene_folders(fixed))
            self._split_items = items
        return self._split_items

    def _make(self, split: str) -> MultiViewDataset:
        train = split == "train"
        opts = self.samples
        return MultiViewDataset(
            self.split_items()[split],
            num_sources=self.num_sources,
            height=self.height,
            view_selection=opts.view_selection if train else "nearest",
            augment=self.augment if train else None,
            cache=opts.cache,
            seed=self.seed,
            allow_fewer=opts.allow_fewer,
            cache_dir=opts.cache_dir,
            range_resize=opts.range_resize,
        )

    def setup(self, stage: str | None = None) -> None:
        """Build the datasets a stage needs (``fit``: train + val; ``validate``; ``test``; ``predict``
        and ``None``: all)."""
        wanted = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",)}.get(stage or "", SPLITS)
        for split in wanted:
            if split not in self.datasets:
                self.datasets[split] = self._make(split)

    def _loader(self, split: str) -> DataLoader[Any]:
        if split not in self.datasets:
            self.setup({"train": "fit", "val": "validate", "test": "test"}[split])
        ds = self.datasets[split]
        train = split == "train"
        return DataLoader(
            ds,
            batch_size=self.batch_size,
            sampler=EpochSampler(len(ds), shuffle=train, seed=self.seed),
            collate_fn=collate_mvs,
            num_workers=self.num_workers,
            pin_memory=self.loader.pin_memory,
            persistent_workers=self.loader.persistent_workers and self.num_workers > 0,
            drop_last=self.loader.drop_last and train,
        )

    def train_dataloader(self) -> DataLoader[Any]:
        return self._loader("train")

    def val_dataloader(self) -> DataLoader[Any]:
        return self._loader("val")

    def test_dataloader(self) -> DataLoader[Any]:
        return self._loader("test")
