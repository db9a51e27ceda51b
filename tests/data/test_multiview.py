"""Tests of layoutmvs.data.multiview: samples, view selection, caching, splits, the DataModule."""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from layoutmvs.data import multiview as mv
from layoutmvs.data.augment import Augment
from layoutmvs.data.datamodule import (
    EpochSampler,
    LoaderConfig,
    MultiViewDataModule,
    SampleConfig,
    SplitConfig,
    split_of,
)
from layoutmvs.data.multiview import MultiViewDataset
from layoutmvs.data.mvs_batch import MVSBatch, collate_mvs
from layoutmvs.formats.scene import Panorama, Room, Scene
from layoutmvs.io.resize import resize_image, resize_range
from layoutmvs.layout.layout2d import Layout2D

CONF = Path(__file__).resolve().parents[2] / "conf"
HAVE_FOLDER = importlib.util.find_spec("layoutmvs.formats.folder") is not None

BOX = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])  # CCW seen from above
FLOOR_Z, CEIL_Z = 0.0, 2.8


def yaw_T(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, t[0]], [s, c, 0, t[1]], [0, 0, 1, t[2]], [0, 0, 0, 1]], dtype=np.float64)


def project_np(T_world_cam: np.ndarray, X: np.ndarray, H: int) -> np.ndarray:
    """Independent numpy projection of world points ``(N, 3)`` -> ``(N, 2)`` pixels (u, v)."""
    W = 2 * H
    Xc = (X - T_world_cam[:3, 3]) @ T_world_cam[:3, :3]
    theta = np.arctan2(Xc[:, 1], Xc[:, 0])
    phi = np.arctan2(Xc[:, 2], np.hypot(Xc[:, 0], Xc[:, 1]))
    return np.stack([np.mod(W / 2 * (1 - theta / np.pi), W), H * (0.5 - phi / np.pi)], -1)


def box_layout(T: np.ndarray, H: int) -> Layout2D:
    ceil = project_np(T, np.c_[BOX, np.full(4, CEIL_Z)], H)
    floor = project_np(T, np.c_[BOX, np.full(4, FLOOR_Z)], H)
    corners = np.c_[ceil[:, 0], ceil[:, 1], floor[:, 1]]
    corners = corners[np.argsort(corners[:, 0])]
    return Layout2D(corners, H, 2 * H)


POSITIONS = [(1.0, 1.0), (2.0, 1.2), (3.2, 1.5), (1.2, 2.4)]
YAWS = [0.0, 0.7, -1.9, 2.5]


def make_scene(
    name: str = "s0", seed: int | None = 0, H: int = 32, n: int = 4, rooms: list[str | None] | None = None
) -> Scene:
    """A 4 x 3 x 2.8 m box room with ``n`` panoramas of random images (H x 2H)."""
    rng = np.random.default_rng(0 if seed is None else seed)
    rooms = rooms if rooms is not None else ["r0"] * n
    panos = []
    for k in range(n):
        x, y = POSITIONS[k % 4]
        x, y = x + 0.01 * (k // 4), y + 0.01 * (k // 4)
        T = yaw_T(YAWS[k % 4], (x, y, 1.4))
        depth = rng.uniform(0.5, 5.0, (H, 2 * H)).astype(np.float32) if k % 2 == 0 else None
        panos.append(
            Panorama(
                id=f"p{k}",
                T_world_cam=T,
                room=rooms[k],
                image=rng.integers(0, 256, (H, 2 * H, 3), dtype=np.uint8),
                semantic=rng.integers(0, 7, (H, 2 * H), dtype=np.uint8) if k != 1 else None,
                depth=depth,
                layout_depth=depth,
                layout=box_layout(T, H) if k != 3 else None,
            )
        )
    meta = {} if seed is None else {"seed": seed}
    return Scene(name, panos, [Room("r0", FLOOR_Z, CEIL_Z, BOX)], meta)


# ----------------------------------------------------------------------------- samples


def test_sample_shapes_and_dtypes() -> None:
    ds = MultiViewDataset([make_scene()], num_sources=2, height=16)
    assert len(ds) == 4
    s = ds[0]
    V, H, W = 3, 16, 32
    assert s["image"].shape == (V, 3, H, W) and s["image"].dtype == torch.float32
    assert 0.0 <= float(s["image"].min()) and float(s["image"].max()) <= 1.0
    assert s["T_world_cam"].shape == (V, 4, 4) and s["T_world_cam"].dtype == torch.float32
    assert s["T_src_ref"].shape == (2, 4, 4) and s["T_src_ref"].dtype == torch.float32
    assert s["semantic"].shape == (V, H, W) and s["semantic"].dtype == torch.int64
    for key in ("depth", "layout_depth"):
        assert s[key].shape == (V, H, W) and s[key].dtype == torch.float32
    for key in ("has_semantic", "has_depth", "has_layout_depth"):
        assert s[key].shape == (V,) and s[key].dtype == torch.bool
    for key in ("camera_height", "floor_z", "ceiling_z"):
        assert s[key].shape == (V,) and s[key].dtype == torch.float32
    assert s["layout_corners"].dtype == torch.float32 and s["layout_corners"].shape[::2] == (V, 3)
    assert s["layout_num_corners"].dtype == torch.int64
    assert s["scene"] == "s0" and s["pano_ids"][0] == "p0" and len(s["pano_ids"]) == V
    torch.testing.assert_close(s["camera_height"], torch.full((V,), 1.4))
    torch.testing.assert_close(s["ceiling_z"], torch.full((V,), 2.8))
    # flags follow the scene: p1 has no semantic map, odd panoramas no depth, p3 no layout
    for v, pid in enumerate(s["pano_ids"]):
        k = int(pid[1:])
        assert bool(s["has_semantic"][v]) == (k != 1)
        assert bool(s["has_depth"][v]) == (k % 2 == 0)
        assert int(s["layout_num_corners"][v]) == (0 if k == 3 else 4)
        if k % 2:
            assert float(s["depth"][v].abs().max()) == 0.0
        if k == 3:
            assert torch.isnan(s["layout_corners"][v]).all()
        else:
            expect = box_layout(make_scene().panorama(pid).T_world_cam, 16).corners
            np.testing.assert_allclose(s["layout_corners"][v, :4].numpy(), expect, atol=1e-4)


def test_image_is_unresized_when_height_matches() -> None:
    scene = make_scene()
    s = MultiViewDataset([scene], num_sources=1, height=32)[0]
    expect = torch.from_numpy(scene.panoramas[0].image).permute(2, 0, 1).float() / 255
    torch.testing.assert_close(s["image"][0], expect)
    torch.testing.assert_close(s["depth"][0], torch.from_numpy(scene.panoramas[0].depth))


def test_nearest_source_selection_deterministic() -> None:
    scene = make_scene()
    ds = MultiViewDataset([scene], num_sources=2, height=16)
    pos = {p.id: p.position for p in scene.panoramas}
    for i in range(len(ds)):
        _, ref, cands = ds.sample_info(i)
        others = sorted((np.linalg.norm(pos[q] - pos[ref]), q) for q in pos if q != ref)
        assert cands == [q for _, q in others]
        assert ds[i]["pano_ids"] == [ref, *cands[:2]]
        assert ds[i]["pano_ids"] == MultiViewDataset([scene], num_sources=2, height=16)[i]["pano_ids"]


def test_nearest_ties_broken_by_id() -> None:
    T = [yaw_T(0, (2, 1.5, 1.4)), yaw_T(0, (3, 1.5, 1.4)), yaw_T(0, (1, 1.5, 1.4)), yaw_T(0, (2, 2.5, 1.4))]
    img = np.zeros((8, 16, 3), np.uint8)
    panos = [Panorama(pid, t, "r0", img) for pid, t in zip(["c", "z", "a", "m"], T, strict=True)]
    ds = MultiViewDataset([Scene("ties", panos, [Room("r0", 0, 2.8, BOX)])], num_sources=3, height=8)
    assert ds.sample_info(0) == ("ties", "c", ["a", "m", "z"])


def test_random_view_selection_is_seeded() -> None:
    scene = make_scene(n=4)
    a = MultiViewDataset([scene], num_sources=2, height=16, view_selection="random", seed=3)
    b = MultiViewDataset([scene], num_sources=2, height=16, view_selection="random", seed=3)
    ids = [a[(e, i)]["pano_ids"] for e in range(4) for i in range(len(a))]
    assert ids == [b[(e, i)]["pano_ids"] for e in range(4) for i in range(len(b))]
    for row in ids:
        assert len(set(row)) == 3
    assert len({tuple(r) for r in ids}) > len(a)  # varies across epochs


def test_fewer_than_k_raises_and_allow_fewer_skips() -> None:
    scene = make_scene(name="few", n=4, rooms=["r0", "r0", "r0", "r1"])
    with pytest.raises(ValueError, match=r"scene 'few'.*'p3'.*0 other panorama"):
        MultiViewDataset([scene], num_sources=1, height=16)
    ds = MultiViewDataset([scene], num_sources=1, height=16, allow_fewer=True)
    assert len(ds) == 3 and len(ds.skipped) == 1 and "'p3'" in ds.skipped[0]
    assert all(p in {"p0", "p1", "p2"} for i in range(len(ds)) for p in ds[i]["pano_ids"])
    with pytest.raises(ValueError, match=r"2 other panorama\(s\).*num_sources=3"):
        MultiViewDataset([scene], num_sources=3, height=16)
    assert len(MultiViewDataset([scene], num_sources=3, height=16, allow_fewer=True)) == 0


def test_room_none_grouped_per_scene_and_nan_heights() -> None:
    a = make_scene(name="a", rooms=[None] * 4)
    b = make_scene(name="b", rooms=[None] * 4)
    ds = MultiViewDataset([a, b], num_sources=3, height=16)
    assert len(ds) == 8
    for i in range(8):
        s = ds[i]
        assert s["scene"] in ("a", "b")
        assert torch.isnan(s["camera_height"]).all() and torch.isnan(s["floor_z"]).all()


def test_T_src_ref_matches_numpy() -> None:
    scene = make_scene()
    ds = MultiViewDataset([scene], num_sources=3, height=16)
    for i in range(len(ds)):
        s = ds[i]
        Ts = [scene.panorama(p).T_world_cam for p in s["pano_ids"]]
        expect = np.stack([np.linalg.inv(T) @ Ts[0] for T in Ts[1:]])
        np.testing.assert_allclose(s["T_src_ref"].numpy(), expect, atol=1e-5)
        np.testing.assert_allclose(s["T_world_cam"].numpy(), np.stack(Ts), atol=1e-6)


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="height"):
        MultiViewDataset([make_scene()], height=15)
    with pytest.raises(ValueError, match="num_sources"):
        MultiViewDataset([make_scene()], num_sources=-1)
    with pytest.raises(ValueError, match="view_selection"):
        MultiViewDataset([make_scene()], view_selection="far")
    with pytest.raises(IndexError):
        MultiViewDataset([make_scene()], num_sources=1, height=16)[99]


# ----------------------------------------------------------------------------- resizing


def test_resize_image_antialiased_and_seam_true() -> None:
    checker = (np.indices((16, 32)).sum(0) % 2 * 255).astype(np.uint8)
    out = resize_image(np.repeat(checker[..., None], 3, 2), 8)
    assert out.shape == (8, 16, 3) and out.dtype == np.uint8
    assert np.abs(out.astype(int) - 128).max() <= 1  # averaged, not aliased
    # a one-column stripe at the seam stays at the seam (box filter does not smear across it)
    img = np.zeros((16, 32, 3), np.uint8)
    img[:, 0] = 255
    out = resize_image(img, 8)
    assert (out[:, 0] > 100).all() and (out[:, 1:-1] == 0).all() and (out[:, -1] == 0).all()
    assert resize_image(img, 12).shape == (12, 24, 3)  # non-integer factor


def test_resize_range_never_averages_across_edges() -> None:
    d = np.zeros((16, 32), np.float32)
    d[:, :16] = 1.0
    d[:, 16:] = 5.0
    d[::2, ::2] = 0.0  # unknown samples
    near = resize_range(d, 8, "nearest")
    assert set(np.unique(near).tolist()) <= {0.0, 1.0, 5.0}
    mn = resize_range(d, 8, "min")
    assert set(np.unique(mn).tolist()) == {1.0, 5.0}  # zeros masked out, no blend
    assert (mn[:, :8] == 1.0).all() and (mn[:, 8:] == 5.0).all()
    assert resize_range(np.zeros((16, 32), np.float32), 8, "min").max() == 0.0


# ----------------------------------------------------------------------------- seeding, caching


def test_same_seed_same_samples() -> None:
    scene = make_scene()
    kw = dict(num_sources=2, height=16, augment=Augment(), seed=7)
    a, b = MultiViewDataset([scene], **kw), MultiViewDataset([scene], **kw)
    for i in range(len(a)):
        sa, sb = a[(1, i)], b[(1, i)]
        for k, v in sa.items():
            if isinstance(v, torch.Tensor):
                torch.testing.assert_close(v, sb[k], equal_nan=True, rtol=0, atol=0)
    b.set_epoch(1)
    torch.testing.assert_close(b[0]["image"], a[(1, 0)]["image"], rtol=0, atol=0)
    assert not torch.equal(a[(0, 0)]["image"], a[(1, 0)]["image"])
    c = MultiViewDataset([scene], num_sources=2, height=16, augment=Augment(), seed=8)
    assert not torch.equal(c[(1, 0)]["image"], a[(1, 0)]["image"])


def test_cache_builds_once(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []
    original = MultiViewDataset._load_panorama

    def counting(self: MultiViewDataset, si: int, pano: Panorama) -> Panorama:
        calls.append(f"{si}/{pano.id}")
        return original(self, si, pano)

    monkeypatch.setattr(MultiViewDataset, "_load_panorama", counting)
    resized: list[int] = []
    orig_resize = mv.resize_image
    monkeypatch.setattr(mv, "resize_image", lambda img, h: resized.append(1) or orig_resize(img, h))
    ds = MultiViewDataset([make_scene("a"), make_scene("b", seed=1)], num_sources=2, height=16)
    assert calls == []  # lazy
    first = [ds[i]["image"] for i in range(len(ds))]
    assert len(calls) == len(set(calls)) == 8 and ds.loads == 2 and len(resized) == 8
    second = [ds[i]["image"] for i in range(len(ds))]
    assert len(calls) == 8 and len(resized) == 8  # nothing decoded or resized again
    for x, y in zip(first, second, strict=True):
        assert torch.equal(x, y)
    calls.clear()
    nocache = MultiViewDataset([make_scene("a")], num_sources=2, height=16, cache=False)
    nocache[0], nocache[0]
    assert nocache.loads == 2 and len(calls) == 6  # only the sample's V = 3 views, each time


@pytest.mark.skipif(not HAVE_FOLDER, reason="layoutmvs.formats.folder (read_scene/write_scene) is not in the tree yet")
def test_folder_scenes_and_disk_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from layoutmvs.formats.folder import write_scene

    scenes = [make_scene("a", seed=1), make_scene("b", seed=2)]
    for sc in scenes:
        write_scene(sc, tmp_path / "root" / sc.name)
    mem = MultiViewDataset(scenes, num_sources=2, height=16)
    disk = MultiViewDataset(tmp_path / "root", num_sources=2, height=16, cache_dir=tmp_path / "cache")
    assert len(disk) == len(mem) == 8
    for i in range(len(mem)):
        sm, sd = mem[i], disk[i]
        assert sm["pano_ids"] == sd["pano_ids"] and sm["scene"] == sd["scene"]
        torch.testing.assert_close(sm["image"], sd["image"])
        torch.testing.assert_close(sm["T_src_ref"], sd["T_src_ref"], atol=1e-5, rtol=0)
        torch.testing.assert_close(sm["semantic"], sd["semantic"])
        torch.testing.assert_close(sm["depth"], sd["depth"], atol=1e-3, rtol=0)  # mm quantisation
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2
    assert not list((tmp_path / "cache").glob("*.tmp"))

    # the full-resolution images are not kept by the index
    assert all(p.image is None for sc in disk.scenes for p in sc.panoramas)
    decoded: list[str] = []
    monkeypatch.setattr(MultiViewDataset, "_load_panorama", lambda self, si, p: decoded.append(p.id))
    again = MultiViewDataset(tmp_path / "root", num_sources=2, height=16, cache_dir=tmp_path / "cache")
    for i in range(len(again)):
        torch.testing.assert_close(again[i]["image"], disk[i]["image"])
    assert decoded == [] and again.loads == 0  # served from the .npz: no PNG decoded
    monkeypatch.undo()
    newer = (tmp_path / "root" / "a" / "scene.json").stat().st_mtime_ns + 10**10
    os.utime(tmp_path / "root" / "a" / "scene.json", ns=(newer, newer))  # a newer file -> a new cache key
    stale = MultiViewDataset(tmp_path / "root", num_sources=2, height=16, cache_dir=tmp_path / "cache")
    stale[0]
    assert stale.loads == 1 and len(list((tmp_path / "cache").glob("*.npz"))) == 3


# ----------------------------------------------------------------------------- collate, splits, module


def test_collate_pads_layouts() -> None:
    s1 = MultiViewDataset([make_scene()], num_sources=1, height=16)[0]
    s2 = {k: v for k, v in s1.items() if not k.startswith("layout_c") and k != "layout_num_corners"}
    s2.pop("layout_occluded")
    b = collate_mvs([s1, s2])
    assert b.images.shape == (2, 2, 3, 16, 32)
    assert b.layout_corners.shape == (2, 2, 4, 3) and b.layout_occluded.shape == (2, 2, 4)
    assert b.layout_num_corners.tolist() == [s1["layout_num_corners"].tolist(), [0, 0]]
    assert torch.isnan(b.layout_corners[1]).all()
    assert b.scene_names == ["s0", "s0"] and b.pano_ids[0] == s1["pano_ids"]


def test_splits_stable_and_disjoint() -> None:
    scenes = [Scene(f"n{i}", metadata={"seed": i}) for i in range(400)]
    split = {s.name: split_of(s) for s in scenes}
    counts = {k: sum(v == k for v in split.values()) for k in ("train", "val", "test")}
    assert 280 < counts["train"] < 360 and 20 < counts["val"] < 65 and 20 < counts["test"] < 65
    # depends on the seed only: a renamed scene with the same seed keeps its split; added scenes move nothing
    assert all(split_of(Scene("other", metadata={"seed": i})) == split[f"n{i}"] for i in range(400))
    assert split_of(Scene("x")) == split_of(Scene("x"))  # no seed: by name
    assert split_of(Scene("n0", metadata={"seed": 0}), (1, 0, 0)) == "train"
    assert split_of(Scene("n0", metadata={"seed": 0}), (0, 0, 1)) == "test"
    with pytest.raises(ValueError, match="splits"):
        split_of(Scene("x"), (0.5, 0.5))


def _module_scenes() -> list[Scene]:
    """Scenes whose seeds cover all three splits (two each)."""
    want = {"train": 2, "val": 2, "test": 2}
    out = []
    for seed in range(1000):
        sp = split_of(Scene("probe", metadata={"seed": seed}))
        if want[sp] > 0:
            want[sp] -= 1
            out.append(make_scene(f"seed{seed}", seed=seed, H=32))  # scene folders hold panoramas of at least 64 x 32
        if not any(want.values()):
            return out
    raise AssertionError("could not cover the splits")


def test_datamodule_loaders_and_batch() -> None:
    scenes = _module_scenes()
    dm = MultiViewDataModule(scenes=scenes, num_sources=2, height=16, batch_size=3, seed=1)
    dm.setup("fit")
    assert set(dm.datasets) == {"train", "val"}
    names = {k: {s.name for s in dm.datasets[k].scenes} for k in dm.datasets}
    assert not names["train"] & names["val"]
    dm.setup("test")
    assert not (names["train"] | names["val"]) & {s.name for s in dm.datasets["test"].scenes}
    assert len(dm.datasets["train"]) == 8 and dm.datasets["train"].augment is not None
    assert dm.datasets["val"].augment is None and dm.datasets["test"].augment is None
    batch = next(iter(dm.train_dataloader()))
    assert isinstance(batch, MVSBatch)
    assert batch.images.shape == (3, 3, 3, 16, 32) and batch.T_src_ref.shape == (3, 2, 4, 4)
    assert len(batch.scene_names) == 3 and len(batch.pano_ids) == 3
    # train order: seeded and epoch-dependent; val order fixed
    tl = dm.train_dataloader()
    order0 = [k for k in tl.sampler]
    assert order0 == list(dm.train_dataloader().sampler)
    tl.sampler.set_epoch(1)
    order1 = list(tl.sampler)
    assert {i for _, i in order0} == {i for _, i in order1} and order0 != order1
    assert [i for _, i in dm.val_dataloader().sampler] == list(range(len(dm.datasets["val"])))
    vb = next(iter(dm.val_dataloader()))
    assert vb.images.shape[1:] == (3, 3, 16, 32)
    assert len(list(dm.test_dataloader())) == 3  # 8 samples, batches of 3


def test_epoch_sampler_keys() -> None:
    s = EpochSampler(5, shuffle=False)
    s.set_epoch(3)
    assert list(s) == [(3, i) for i in range(5)] and len(s) == 5


def test_hydra_config_instantiates(tmp_path: Path) -> None:
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(CONF / "data" / "synthetic.yaml")
    assert cfg._target_ == "layoutmvs.data.datamodule.MultiViewDataModule"
    assert cfg.root == "data/synthetic"
    scenes = _module_scenes()
    if HAVE_FOLDER:
        from layoutmvs.formats.folder import write_scene

        for sc in scenes:
            write_scene(sc, tmp_path / sc.name)
        dm = instantiate(cfg, root=str(tmp_path), num_workers=0, height=16, batch_size=2)
    else:
        dm = instantiate(cfg, _partial_=True)(root=None, scenes=scenes, num_workers=0, height=16, batch_size=2)
    assert isinstance(dm, MultiViewDataModule)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch.images.shape == (2, 3, 3, 16, 32)
    # the nested _target_ nodes become the frozen configs, lists as tuples
    assert isinstance(dm.samples, SampleConfig) and dm.samples.allow_fewer is True
    assert isinstance(dm.split, SplitConfig) and dm.split.fractions == pytest.approx((0.8, 0.1, 0.1))
    assert isinstance(dm.loader, LoaderConfig) and dm.loader.persistent_workers is True
    assert isinstance(dm.augment, Augment) and dm.augment.gamma == pytest.approx((0.8, 1.25))
    assert dm.datasets["train"].augment is dm.augment


def test_datamodule_configs_are_checked() -> None:
    with pytest.raises(ValueError, match="view_selection"):
        SampleConfig(view_selection="far")
    with pytest.raises(ValueError, match="range_resize"):
        SampleConfig(range_resize="max")
    with pytest.raises(ValueError, match="splits"):
        SplitConfig((0.5, -0.1, 0.6))
    with pytest.raises(ValueError, match="splits"):
        SplitConfig((1.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="stretch_prob"):
        Augment(stretch_prob=1.5)
    with pytest.raises(ValueError, match="gamma"):
        Augment(gamma=(1.2, 0.8))
    dm = MultiViewDataModule(scenes=_module_scenes(), num_sources=2, height=16, augment=None)
    dm.setup("fit")
    assert dm.datasets["train"].augment is None  # augment=None: no augmentation


def test_fixed_val_root_replaces_the_hashed_val_split(tmp_path) -> None:
    folder = pytest.importorskip("layoutmvs.formats.folder")
    train_root, val_root = tmp_path / "train", tmp_path / "val"
    for i in range(6):
        scene = make_scene()
        scene.name = f"s{i}"
        scene.metadata["seed"] = i
        folder.write_scene(scene, train_root / f"s{i}")
    held_out = make_scene()
    held_out.metadata["seed"] = 99
    folder.write_scene(held_out, val_root / "v0")
    plain = MultiViewDataModule(root=train_root, num_sources=1, height=16).split_items()
    fixed = MultiViewDataModule(root=train_root, num_sources=1, height=16, val_root=val_root).split_items()
    assert [p.name for p in fixed["val"]] == ["v0"]
    assert sorted(p.name for p in fixed["train"]) == sorted(p.name for p in plain["train"] + plain["val"])
    assert fixed["test"] == plain["test"]
