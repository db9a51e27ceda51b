"""MVLayoutSystem (layoutmvs.systems.mvlayout) and the experiment configs that build it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import DictConfig

from layoutmvs.data.multiview import MultiViewDataset
from layoutmvs.data.mvs_batch import MVSBatch, collate_mvs
from layoutmvs.models.confidence import ConfidenceConfig
from layoutmvs.models.mvs import FeatureNet, LayoutMVS
from layoutmvs.systems.mvlayout import FeatureSourceConfig, MVLayoutSystem, MVSLossConfig
from layoutmvs.train import conf_dir, train

CONF = conf_dir()
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("mv*.yaml"))
SMALL = [
    "data.height=64",
    "data.num_workers=0",
    "data.batch_size=2",
    "model.mvs.num_hypotheses=8",
    "trainer.log_every_n_steps=1",
]

#: no confidence modules: c = 1 everywhere
PLAIN = ConfidenceConfig(attention=False, semantic="none")


pytestmark = pytest.mark.usefixtures("restore_global_state")


@pytest.fixture()
def data_root(tiny_data_root: Path) -> Path:
    """The session's tiny training data (tests/conftest.py)."""
    return tiny_data_root


def _compose(experiment: str, root: Path, out: Path, *extra: str) -> DictConfig:
    overrides = [f"experiment={experiment}", f"data.root={root}", f"paths.root_dir={out}", f"paths.output_dir={out}"]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("train", overrides=[*overrides, *SMALL, *extra])


def test_the_paper_rows_have_experiments() -> None:
    assert {"mvlayout", "mvlayout_nosem", "mvlayout_learned_sem", "mvlayout_user_sem", "mvlayout_attention",
            "mvlayout_sphere", "mvlayout_e2e", "mvlayout_frozen", "mvsnet"} <= set(EXPERIMENTS)  # fmt: skip


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_instantiates_with_its_switches(experiment: str, tmp_path: Path) -> None:
    cfg = _compose(experiment, tmp_path / "data", tmp_path / "out")
    model = instantiate(cfg.model)
    assert isinstance(model, MVLayoutSystem) and isinstance(model.mvs, LayoutMVS)
    assert cfg.data.num_sources == 2
    assert (model.attention_head is not None) == bool(cfg.model.confidence.attention)
    assert (model.semantic_head is not None) == (cfg.model.confidence.semantic != "none")
    assert (model.semantic_mlp is not None) == (cfg.model.confidence.semantic == "learned")
    assert model.mvs.sweep == cfg.model.mvs.sweep
    if experiment == "mvsnet":
        assert model.depth_loss == "pixel" and model.mvs.sweep == "sphere"
    if experiment in ("mvlayout_e2e", "mvlayout_frozen"):
        assert model.layout_net is not None and model.feature_proj is not None and model.mvs.feature_net is None
        trainable = any(p.requires_grad for p in model.layout_net.parameters())
        assert trainable == (experiment == "mvlayout_e2e")


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_fast_dev_run_every_experiment(experiment: str, data_root: Path, tmp_path: Path) -> None:
    cfg = _compose(experiment, data_root, tmp_path, "trainer.fast_dev_run=true")
    metrics = train(cfg)
    assert torch.isfinite(torch.tensor(metrics["train/loss"]))
    assert "val/depth_rmse" in metrics and metrics["val/depth_rmse"] > 0


def test_sweep_over_semantic_modes_from_the_command_line(data_root: Path, tmp_path: Path) -> None:
    from layoutmvs.cli.main import main

    code = main(
        [
            "train",
            "-m",
            "experiment=mvlayout",
            "model.confidence.semantic=none,user,learned",
            "trainer.fast_dev_run=true",
            f"data.root={data_root}",
            f"paths.log_dir={tmp_path}",
            *SMALL,
        ]
    )
    assert code == 0
    (sweep,) = (tmp_path / "mvlayout" / "multiruns").iterdir()
    jobs = sorted(p.name for p in sweep.iterdir() if p.is_dir() and p.name.isdigit())
    assert jobs == ["0", "1", "2"]


def _batch(root: Path) -> MVSBatch:
    ds = MultiViewDataset(root / "a", num_sources=2, height=64)
    return collate_mvs([ds[0], ds[1]])


@pytest.mark.parametrize("hypotheses", [{"d_max": 8.0}, {"hypotheses": "scale"}], ids=["range", "scale"])
def test_a_few_steps_on_one_batch_reduce_the_element_error(data_root: Path, hypotheses: dict) -> None:
    torch.manual_seed(0)
    mvs = LayoutMVS(FeatureNet(8, base=4), regularizer_base=4, num_hypotheses=16, **hypotheses)
    model = MVLayoutSystem(mvs, confidence=PLAIN)
    batch = _batch(data_root)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(12):
        _out, loss, _ = model.shared_step(batch)
        opt.zero_grad()
        loss["loss"].backward()
        opt.step()
        losses.append(loss["depth_l1"].item())
    assert min(losses[-3:]) < 0.8 * losses[0], losses


def test_same_seed_same_first_loss(data_root: Path, tmp_path: Path) -> None:
    a = train(_compose("mvlayout", data_root, tmp_path / "a", "trainer.fast_dev_run=true", "seed=3"))
    b = train(_compose("mvlayout", data_root, tmp_path / "b", "trainer.fast_dev_run=true", "seed=3"))
    assert a["train/loss"] == b["train/loss"]


def test_bad_arguments() -> None:
    mvs = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=8)
    with pytest.raises(ValueError, match="pixel"):
        MVLayoutSystem(mvs, confidence=PLAIN, losses=MVSLossConfig(depth_loss="pixel"))
    with pytest.raises(ValueError, match="semantic_mlp"):
        MVLayoutSystem(
            mvs, semantic_head=torch.nn.Identity(), confidence=ConfidenceConfig(attention=False, semantic="learned")
        )
    with pytest.raises(ValueError, match="attention_head"):
        MVLayoutSystem(mvs, confidence=ConfidenceConfig(attention=True, semantic="none"))
    with pytest.raises(ValueError, match="semantic"):
        MVLayoutSystem(mvs, confidence=ConfidenceConfig(attention=False, semantic="always"))
    with pytest.raises(ValueError, match="layout_net"):
        MVLayoutSystem(mvs, confidence=PLAIN, features=FeatureSourceConfig(feature_source="layout"))


def test_init_from_shipped_weights_starts_lower(data_root: Path, tmp_path: Path) -> None:
    from layoutmvs.systems.checkpoint import shipped_checkpoint

    # the shipped weights were trained with the scale hypotheses (experiment mvlayout_scale) at D = 32
    run = ("trainer.fast_dev_run=true", "seed=3", "model.mvs.num_hypotheses=32")
    scratch = train(_compose("mvlayout_scale", data_root, tmp_path / "a", *run))
    ship = shipped_checkpoint("mvlayout.safetensors")
    tuned = train(_compose("mvlayout_scale", data_root, tmp_path / "b", *run, f"init_from={ship}"))
    # the trained weights start far below a random initialisation on the same batch
    assert tuned["train/loss"] < 0.7 * scratch["train/loss"]
    with pytest.raises(ValueError, match="does not fit the model"):
        train(
            _compose(
                "mvlayout",
                data_root,
                tmp_path / "c",
                "trainer.fast_dev_run=true",
                f"init_from={shipped_checkpoint('layout_sp.safetensors')}",
            )
        )
    with pytest.raises(FileNotFoundError, match="init_from"):
        train(
            _compose("mvlayout", data_root, tmp_path / "d", "trainer.fast_dev_run=true", "init_from=nope.safetensors")
        )


def test_scale_cascade_losses_cover_both_stages(data_root: Path) -> None:
    torch.manual_seed(0)
    mvs = LayoutMVS(FeatureNet(8, base=4), regularizer_base=4, num_hypotheses=8, hypotheses="scale",
                    cascade_hypotheses=8)  # fmt: skip
    model = MVLayoutSystem(mvs, confidence=PLAIN, losses=MVSLossConfig(aux_pixel_weight=0.5))
    batch = _batch(data_root)
    out, loss, el = model.shared_step(batch)
    assert {"depth_l1", "stage1_depth_l1", "pixel_aux_l1", "stage1_pixel_aux_l1"} <= set(loss)
    expect = loss["depth_l1"] + loss["stage1_depth_l1"] + 0.5 * (loss["pixel_aux_l1"] + loss["stage1_pixel_aux_l1"])
    assert loss["loss"].item() == pytest.approx(expect.item(), rel=1e-6)
    # the stage-1 loss is the L1 of the first stage's distances against the true ones (eq. 5)
    ok = el.valid & (out["stage1"]["element_weight"] > 0)
    l1 = (out["stage1"]["element_distance"][ok] - el.distances[ok]).abs().mean()
    assert loss["stage1_depth_l1"].item() == pytest.approx(l1.item(), rel=1e-6)
    assert set(model.eval_metrics(out, batch, el)) == {"element_l1", "scale_error", "depth_rmse"}


def test_unit_noise_perturbs_the_hypotheses_units_in_training_only(data_root: Path) -> None:
    mvs = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=8, hypotheses="scale")
    model = MVLayoutSystem(mvs, confidence=PLAIN, losses=MVSLossConfig(unit_noise=0.2))
    seen: list[torch.Tensor] = []
    real_forward = mvs.forward

    def spy(*args: object, unit_distances: torch.Tensor, **kwargs: object) -> dict:
        seen.append(unit_distances.detach().clone())
        return real_forward(*args, unit_distances=unit_distances, **kwargs)

    mvs.forward = spy  # type: ignore[method-assign]
    batch = _batch(data_root)
    model.eval()
    with torch.no_grad():
        _, loss_eval, el = model.shared_step(batch)
    assert torch.equal(seen[-1], el.unit_distances)  # validation and inference: the layout's own units
    model.train()
    torch.manual_seed(1)
    ratios = []
    for _ in range(40):
        with torch.no_grad():
            _, loss, el_train = model.shared_step(batch)
        assert torch.equal(el_train.distances, el.distances)  # the targets stay the true distances
        ok = el.valid & (el.unit_distances > 0)
        ratios.append((seen[-1][ok] / el.unit_distances[ok]).log())
    logs = torch.cat(ratios)
    # an independent check of the draw: log-ratios ~ N(0, 0.2^2) over 40 steps x the valid elements
    assert logs.numel() >= 200
    assert abs(logs.mean().item()) < 0.05 and logs.std().item() == pytest.approx(0.2, rel=0.15)
    assert len({round(v, 6) for v in logs.tolist()}) == logs.numel()  # drawn per element and step
    with pytest.raises(ValueError, match="unit_noise"):
        MVLayoutSystem(mvs, confidence=PLAIN, losses=MVSLossConfig(unit_noise=-0.1))


def test_layout_features_leave_the_given_mvs_module_unchanged() -> None:
    """feature_source='layout': the system keeps a twin of ``mvs`` without a feature net (the same weights)."""
    from layoutmvs.models.layout_net import LayoutNet

    mvs = LayoutMVS(FeatureNet(4, base=4), feature_channels=4, regularizer_base=4, num_hypotheses=8)
    given_keys = set(mvs.state_dict())
    net = LayoutNet(channels=(8, 16, 32, 64), hidden=16)
    model = MVLayoutSystem(mvs, layout_net=net, confidence=PLAIN, features=FeatureSourceConfig(feature_source="layout"))
    assert isinstance(mvs.feature_net, FeatureNet) and set(mvs.state_dict()) == given_keys  # not mutated
    assert model.mvs is not mvs and model.mvs.feature_net is None
    assert model.mvs.regularizer is mvs.regularizer and model.mvs.hypothesis_config == mvs.hypothesis_config
    keys = set(model.state_dict())
    assert not any(k.startswith("mvs.feature_net.") for k in keys)
    assert {f"mvs.{k}" for k in given_keys if not k.startswith("feature_net.")} <= keys
    own = MVLayoutSystem(mvs, confidence=PLAIN)
    assert own.mvs is mvs  # feature_source='own': the module as given


def test_switches_are_typed_configs_built_from_the_keywords() -> None:
    mvs = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=8, hypotheses="scale")
    model = MVLayoutSystem(mvs, confidence=PLAIN, losses=MVSLossConfig(depth_weight=2, unit_noise=0.1))
    assert model.loss_config.depth_weight == 2.0 and isinstance(model.loss_config.depth_weight, float)
    assert model.loss_config.unit_noise == 0.1 and model.depth_loss == "element"
    assert model.confidence_config.semantic == "none" and not model.attention
    assert model.feature_config.feature_source == "own" and model.freeze_layout
    assert mvs.hypothesis_config.mode == "scale" and mvs.hypothesis_mode == "scale" and mvs.num_hypotheses == 8
    with pytest.raises(AttributeError, match="read-only"):
        mvs.num_hypotheses = 16
    with pytest.raises(ValueError, match="semantic_source"):
        MVLayoutSystem(mvs, confidence=ConfidenceConfig(attention=False, semantic="none", semantic_source="guessed"))
    with pytest.raises(ValueError, match="feature_source"):
        MVLayoutSystem(mvs, confidence=PLAIN, features=FeatureSourceConfig(feature_source="other"))
    with pytest.raises(ValueError, match="depth_loss"):
        MVLayoutSystem(mvs, confidence=PLAIN, losses=MVSLossConfig(depth_loss="huber"))


def test_predict_step_reads_an_mvs_batch(data_root: Path) -> None:
    from layoutmvs.data.mvs_batch import MVSElements
    from layoutmvs.layout.elements import batch_elements

    torch.manual_seed(0)
    mvs = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=8, hypotheses="scale")
    model = MVLayoutSystem(mvs, confidence=PLAIN).eval()
    batch = _batch(data_root)
    el = MVSElements.from_dict(batch_elements(batch.reference_layouts(), batch.height // 4))
    infer = MVSBatch(images=batch.images, T_src_ref=batch.T_src_ref, elements=el)
    with torch.no_grad():
        out = model.predict_step(infer)
        direct = model(batch.images, batch.T_src_ref, el.normals, el.index, None, el.unit_distances)
    assert torch.equal(out["element_distance"], direct["element_distance"])
    with pytest.raises(ValueError, match=r"MVSBatch\.elements: predict_step needs it"):
        model.predict_step(MVSBatch(images=batch.images, T_src_ref=batch.T_src_ref))
    with pytest.raises(TypeError, match="MVSBatch"):
        model.predict_step({"image": batch.images})
