"""LayoutSystem (layoutmvs.systems.layout) and the Hydra configs that build it (conf/)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import DictConfig

from layoutmvs.data.datamodule import split_of
from layoutmvs.data.multiview import MultiViewDataset
from layoutmvs.data.mvs_batch import MVSBatch, collate_mvs
from layoutmvs.formats.scene import Scene
from layoutmvs.layout.targets import horizonnet_targets
from layoutmvs.models.layout_net import LayoutNet
from layoutmvs.models.scale_head import ScaleHead
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene
from layoutmvs.systems.layout import LayoutSystem, reference_layouts
from layoutmvs.train import conf_dir, train

CONF = conf_dir()
# The layout module's experiments (the MVS ones are tested in test_mvlayout_system.py).
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("layout*.yaml"))
# A small, fast model and loader for every run here.
SMALL = [
    "data.height=64",
    "data.num_workers=0",
    "data.batch_size=2",
    "model.net.channels=[8,8,16,16]",
    "model.net.hidden=16",
    "trainer.log_every_n_steps=1",
]


pytestmark = pytest.mark.usefixtures("restore_global_state")


@pytest.fixture()
def data_root(tiny_data_root: Path) -> Path:
    """The session's tiny data (tests/conftest.py): scene seeds 0 and 9 fall in the train and val splits."""
    splits = {split_of(Scene("x", [], metadata={"seed": s})) for s in (0, 9)}
    assert splits == {"train", "val"}
    return tiny_data_root


def _compose(experiment: str, root: Path, out: Path, *extra: str) -> DictConfig:
    overrides = [f"data.root={root}", f"paths.root_dir={out}", f"paths.output_dir={out}"]
    if experiment != "none":  # "none": the defaults of conf/train.yaml alone
        overrides.insert(0, f"experiment={experiment}")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("train", overrides=[*overrides, *SMALL, *extra])


# ------------------------------------------------------------------------------------------ configs


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_composes_and_instantiates(experiment: str, tmp_path: Path) -> None:
    cfg = _compose(experiment, tmp_path / "data", tmp_path / "out")
    assert cfg.data.num_sources == 0 and cfg.data.height == 64
    model = instantiate(cfg.model)
    assert isinstance(model, LayoutSystem) and isinstance(model.net, LayoutNet)
    assert tuple(model.net.channels) == (8, 8, 16, 16)
    if cfg.model.scale_head is not None:
        assert isinstance(model.scale_head, ScaleHead)
        assert model.scale_head.in_features == model.net.channels[-1]  # interpolated from the net's channels
    optim = model.configure_optimizers()
    optimizer = optim["optimizer"] if isinstance(optim, dict) else optim
    assert isinstance(optimizer, torch.optim.AdamW)
    assert cfg.trainer._target_ == "pytorch_lightning.Trainer"


def test_layout_sp_has_a_scale_head_and_layout_has_none(tmp_path: Path) -> None:
    assert {"layout", "layout_sp"} <= set(EXPERIMENTS)
    assert _compose("layout", tmp_path, tmp_path).model.scale_head is None
    sp = _compose("layout_sp", tmp_path, tmp_path, "model.net.channels=[8,8,16,24]")
    assert sp.model.scale_head.in_features == 24


def test_trainer_configs(tmp_path: Path) -> None:
    for name, accelerator, devices, strategy in (
        ("cpu", "cpu", 1, None),
        ("gpu", "gpu", 1, None),
        ("ddp", "gpu", 2, "ddp"),
    ):
        cfg = _compose("layout", tmp_path, tmp_path, f"trainer={name}")
        assert cfg.trainer.accelerator == accelerator and cfg.trainer.devices == devices
        assert cfg.trainer.get("strategy") == strategy
        # every other Trainer argument is valid (built on the CPU here: the tests have no GPU)
        trainer = instantiate(cfg.trainer, accelerator="cpu", logger=False, enable_checkpointing=False)
        assert trainer.num_devices == devices and trainer.max_epochs == cfg.trainer.max_epochs
        if strategy == "ddp":
            assert type(trainer.strategy).__name__ == "DDPStrategy"
    # command-line overrides come last: they win over the experiment
    cfg = _compose("layout", tmp_path, tmp_path, "data.num_sources=2", "model.net.sequence=conv")
    assert cfg.data.num_sources == 2 and cfg.model.net.sequence == "conv"


# ------------------------------------------------------------------------------ fast_dev_run per experiment


@pytest.mark.parametrize("experiment", [*EXPERIMENTS, "none"])
def test_fast_dev_run_every_experiment(experiment: str, data_root: Path, tmp_path: Path) -> None:
    cfg = _compose(experiment, data_root, tmp_path, "trainer.fast_dev_run=true")
    assert cfg.data.num_sources == (2 if experiment == "none" else 0)  # none: multi-view samples, reference used
    metrics = train(cfg)
    for key in ("train/loss_step", "val/loss", "val/iou_2d", "val/corner_error", "val/scale_error_fixed"):
        assert key in metrics and math.isfinite(metrics[key]), key
    assert 0.0 <= metrics["val/iou_2d"] <= 1.0
    assert ("val/scale_error" in metrics) == (cfg.model.scale_head is not None)
    assert ("train/scale_l1_step" in metrics) == (cfg.model.scale_head is not None)


def test_same_seed_same_first_loss(data_root: Path, tmp_path: Path) -> None:
    runs = [
        train(_compose("layout", data_root, tmp_path / str(i), "trainer.fast_dev_run=true", f"seed={seed}"))
        for i, seed in enumerate((3, 3, 4))
    ]
    losses = [r["train/loss_step"] for r in runs]
    assert losses[0] == losses[1]
    assert losses[0] != losses[2]


# --------------------------------------------------------------------------------- the system itself


def _batch(shape: str = "rectangle", n: int = 2) -> MVSBatch:
    cfg = GeneratorConfig(height=64, supersample=1, views_min=n, views_max=n, shapes=(shape,))
    scene = generate_scene(seed=1, index=0, config=cfg)
    ds = MultiViewDataset([scene], num_sources=0, height=64)
    return collate_mvs([ds[i] for i in range(len(ds))])


def _small_system(**kwargs) -> LayoutSystem:
    torch.manual_seed(0)
    net = LayoutNet(channels=(8, 8, 16, 16), hidden=16, sequence="conv")
    return LayoutSystem(net, optimizer=lambda params: torch.optim.AdamW(params, lr=1e-3), **kwargs)


def test_single_view_samples_num_sources_zero() -> None:
    """The smallest change in MultiViewDataset: num_sources=0 gives one V = 1 sample per panorama."""
    scene = generate_scene(seed=2, index=0, config=GeneratorConfig(height=64, supersample=1, views_min=3, views_max=3))
    ds = MultiViewDataset([scene], num_sources=0, height=64)
    assert len(ds) == len(scene.panoramas) == 3 and not ds.skipped
    s = ds[1]
    assert s["image"].shape == (1, 3, 64, 128) and s["T_src_ref"].shape == (0, 4, 4)
    assert s["pano_ids"] == [scene.panoramas[1].id]
    assert s["layout_corners"].shape[0] == 1 and int(s["layout_num_corners"][0]) >= 4
    batch = collate_mvs([ds[0], ds[2]])
    assert batch.images.shape == (2, 1, 3, 64, 128) and batch.T_src_ref.shape == (2, 0, 4, 4)
    with pytest.raises(ValueError, match="num_sources"):
        MultiViewDataset([scene], num_sources=-1)


def test_targets_follow_the_reference_layout_and_mask_missing_ones() -> None:
    batch = _batch()
    system = _small_system()
    layouts = reference_layouts(batch)
    assert all(lay is not None for lay in layouts)
    layouts[1] = None
    t = system.build_targets(layouts, 32)
    assert t["boundary"].shape == (2, 2, 32) and t["corner"].shape == (2, 1, 32) and t["mask"].shape == (2, 32)
    assert t["mask"][0].all() and not t["mask"][1].any()
    b, c = horizonnet_targets(layouts[0], width=32)
    np.testing.assert_array_equal(t["boundary"][0].numpy(), b)
    np.testing.assert_array_equal(t["corner"][0, 0].numpy(), c)
    assert (t["boundary"][0, 0] > 0).all() and (t["boundary"][0, 1] < 0).all()


def test_training_step_loss_and_gradients() -> None:
    batch = _batch()
    system = _small_system(scale_head=ScaleHead(16, hidden=8), scale_weight=0.5)
    _out, losses, _ = system.shared_step(batch)
    assert set(losses) == {"loss", "boundary_l1", "corner_bce", "scale_l1"}
    expect = losses["boundary_l1"] + losses["corner_bce"] + 0.5 * losses["scale_l1"]
    torch.testing.assert_close(losses["loss"], expect)
    losses["loss"].backward()
    assert system.scale_head.mlp[1].weight.grad is not None
    assert all(p.grad is not None for p in system.net.head.parameters())
    # no layout in the batch: the layout terms vanish but stay differentiable
    batch = dataclasses.replace(batch, layout_corners=None, layout_num_corners=None, layout_occluded=None)
    _out, losses, _ = system.shared_step(batch)
    assert float(losses["boundary_l1"].detach()) == 0.0 and losses["loss"].requires_grad


def _perfect_output(batch: MVSBatch, width: int, room_height: torch.Tensor | None = None) -> dict:
    """Network outputs that equal the targets (corner logits peaked at the true corners)."""
    layouts = reference_layouts(batch)
    bs, cs = zip(*(horizonnet_targets(lay, width=width) for lay in layouts), strict=True)
    corner = torch.from_numpy(np.stack(cs)).clamp(1e-4, 1 - 1e-4)
    out = {"boundary": torch.from_numpy(np.stack(bs)), "corner": torch.logit(corner)[:, None]}
    if room_height is not None:
        out["room_height"] = room_height
    return out


@pytest.mark.parametrize("mode", ["manhattan", "general"])
def test_metrics_of_a_perfect_prediction(mode: str) -> None:
    batch = _batch()
    true_room_h = batch.ceiling_z[:, 0] - batch.floor_z[:, 0]
    system = _small_system(scale_head=ScaleHead(16), postprocess=mode)
    m = system.layout_metrics(_perfect_output(batch, 128, true_room_h), batch)
    assert len(m["iou_2d"]) == 2
    assert min(m["iou_2d"]) > 0.9 and min(m["iou_3d"]) > 0.85  # general: corners at sub-column peaks, 128 columns
    assert max(m["corner_error"]) < 0.01 and max(m["lift_failure"]) == 0.0
    assert max(m["postprocess_fallback"]) == 0.0
    # the true room height and a perfect layout give the true camera height
    assert max(m["scale_error"]) < 0.02
    cam_h = batch.camera_height[:, 0].double().numpy()
    np.testing.assert_allclose(m["scale_error_fixed"], np.abs(1.6 - cam_h), atol=1e-6)


def test_metrics_of_a_bad_prediction_are_low_and_without_a_head_no_scale_error() -> None:
    batch = _batch()
    system = _small_system()
    out = _perfect_output(batch, 128)
    out["boundary"][:, 1] = -0.05  # a floor boundary near the horizon: a huge room
    m = system.layout_metrics(out, batch)
    assert "scale_error" not in m
    assert max(m["iou_2d"]) < 0.5


def test_bad_arguments() -> None:
    net = LayoutNet(channels=(8, 8, 16, 16), hidden=16)
    with pytest.raises(ValueError, match="postprocess"):
        LayoutSystem(net, optimizer=torch.optim.AdamW, postprocess="round")
    with pytest.raises(ValueError, match="scheduler_interval"):
        LayoutSystem(net, optimizer=torch.optim.AdamW, scheduler_interval="week")


def test_augmented_forward_undoes_the_mirror_and_the_shifts() -> None:
    from layoutmvs.systems.layout import augmented_forward

    W = 16
    images = torch.rand(2, 3, 8, W)

    def equivariant(x: torch.Tensor) -> dict[str, torch.Tensor]:
        # per-column statistics of the image: a mirror / shift of the input moves the outputs with it
        col = x[:, 0].mean(dim=1, keepdim=True)
        return {
            "boundary": torch.cat([col, -col], dim=1),
            "corner": x[:, 1:2].mean(dim=2) - 0.5,
            "room_height": x.mean(dim=(1, 2, 3)),
        }

    plain = equivariant(images)
    out = augmented_forward(equivariant, images, flip=True, shifts=3)
    assert torch.allclose(out["boundary"], plain["boundary"], atol=1e-6)
    assert torch.allclose(out["corner"], plain["corner"], atol=1e-5)
    assert torch.allclose(out["room_height"], plain["room_height"], atol=1e-6)

    def column_index(x: torch.Tensor) -> dict[str, torch.Tensor]:
        j = torch.arange(W, dtype=x.dtype).expand(x.shape[0], 1, W)
        return {"boundary": torch.cat([j, j], dim=1), "corner": torch.zeros(x.shape[0], 1, W)}

    # mirror only: column j averages j and W - 1 - j, i.e. (W - 1) / 2 everywhere
    out = augmented_forward(column_index, images, flip=True, shifts=0)
    assert torch.allclose(out["boundary"], torch.full((2, 2, W), (W - 1) / 2))
    # shifts by 0 and W/2, no mirror: column j averages j and (j - W/2) mod W, by hand
    out = augmented_forward(column_index, images, flip=False, shifts=1)
    j = torch.arange(W, dtype=torch.float32)
    assert torch.allclose(out["boundary"][0, 0], (j + (j - W // 2) % W) / 2)
    with pytest.raises(ValueError, match="shifts"):
        augmented_forward(column_index, images, shifts=-1)
