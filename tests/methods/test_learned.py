"""The learned reconstruction methods (layoutmvs.fusion.learned) on an exported checkpoint of a tiny system."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from support import tiny_config

from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.pipeline.config import ReconstructConfig
from layoutmvs.pipeline.reconstruct import reconstruct_scene
from layoutmvs.synthetic.generate import generate_scene
from layoutmvs.systems.checkpoint import write_checkpoint

SHIPPED = {"learned": "mvlayout.safetensors", "mvsnet-pf": "mvsnet.safetensors"}
TINY = tiny_config(supersample=1)  # textured, 64 x 128, 3 views (tests/support.py)


def _export(path: Path, sweep: str, **mvs: object) -> Path:
    """A tiny untrained MVLayoutSystem in the shipped-checkpoint format (config + weights)."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = {
        "_target_": "layoutmvs.systems.mvlayout.MVLayoutSystem",
        "mvs": {
            "_target_": "layoutmvs.models.mvs.LayoutMVS",
            "feature_net": {"_target_": "layoutmvs.models.mvs.FeatureNet", "out_channels": 4, "base": 4},
            "feature_channels": 4,
            "regularizer_base": 4,
            "num_hypotheses": 8,
            "sweep": sweep,
            **mvs,
        },
        "confidence": {
            "_target_": "layoutmvs.models.confidence.ConfidenceConfig",
            "attention": False,
            "semantic": "none",
        },
        "losses": {
            "_target_": "layoutmvs.systems.mvlayout.MVSLossConfig",
            "depth_loss": "element" if sweep == "layout" else "pixel",
        },
    }
    torch.manual_seed(0)
    model = instantiate(OmegaConf.create(cfg), optimizer=None)
    return write_checkpoint(path, cfg, model.state_dict(), {"input_height": 64})


@pytest.fixture(scope="module")
def scene_and_layouts(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("learned")
    scene = generate_scene(5, 0, TINY)
    write_scene(scene, root / "scene")
    lay = root / "layouts"
    lay.mkdir()
    for p in scene.panoramas:
        write_horizonnet_json(p.layout, lay / f"{p.id}.json")
    return root / "scene", lay


@pytest.mark.parametrize(
    ("method", "sweep", "mvs"),
    [
        ("learned", "layout", {}),
        ("learned", "layout", {"hypotheses": "scale"}),
        ("learned", "layout", {"hypotheses": "scale", "cascade_hypotheses": 8}),
        ("mvsnet-pf", "sphere", {}),
    ],
    ids=["learned", "learned-scale", "learned-scale-cascade", "mvsnet-pf"],
)
def test_learned_methods_reconstruct_with_a_checkpoint(
    method: str, sweep: str, mvs: dict, scene_and_layouts: tuple[Path, Path], tmp_path: Path
) -> None:
    scene, layouts = scene_and_layouts
    ckpt = _export(tmp_path / f"{method}.safetensors", sweep, **mvs)
    out = tmp_path / "out"
    summary = reconstruct_scene(
        scene, out, ReconstructConfig(method=method, layouts_dir=layouts, ckpt=ckpt), progress=False
    ).summary.to_json()
    assert summary["method"] == method
    recs = [json.loads(p.read_text()) for p in sorted((out / "views").glob("*.json"))]
    assert len(recs) == 3
    for rec in recs:
        assert rec["method"] == method and 0.3 <= rec["camera_height"] <= 10.0
        assert rec["ceiling_z"] > rec["floor_z"]
        d = np.array([e["distance"] for e in rec["elements"]])
        assert np.isfinite(d).all()
        conf = np.array([e["confidence"] for e in rec["elements"]])
        assert ((conf >= 0) & (conf <= 1)).all()
        if method == "learned":  # the switch as the checkpoint's config gives it
            assert rec["method_info"]["hypothesis_mode"] == mvs.get("hypotheses", "range")
            assert rec["method_info"]["cascade_hypotheses"] == mvs.get("cascade_hypotheses", 0)


def test_a_checkpoint_of_the_wrong_kind_is_refused(scene_and_layouts: tuple[Path, Path], tmp_path: Path) -> None:
    scene, layouts = scene_and_layouts
    ckpt = _export(tmp_path / "pixel.safetensors", "sphere")
    with pytest.raises(ValueError, match="mvsnet-pf"):
        reconstruct_scene(
            scene, tmp_path / "o", ReconstructConfig(method="learned", layouts_dir=layouts, ckpt=ckpt), progress=False
        )
    assert not (tmp_path / "o").exists()
    ckpt = _export(tmp_path / "layout.safetensors", "layout")
    with pytest.raises(ValueError, match="not a pixel MVSNet"):
        reconstruct_scene(
            scene, tmp_path / "o", ReconstructConfig(method="mvsnet-pf", layouts_dir=layouts, ckpt=ckpt), progress=False
        )


@pytest.mark.parametrize(
    ("method", "ckpt"), [("learned", None), ("mvsnet-pf", None), ("learned", "mvlayout_sphere.safetensors")]
)
def test_the_shipped_checkpoints_load_and_reconstruct(
    method: str, ckpt: str | None, scene_and_layouts: tuple[Path, Path], tmp_path: Path
) -> None:
    from layoutmvs.methods.mvs_common import load_mvs_system
    from layoutmvs.systems.checkpoint import shipped_checkpoint

    path = None if ckpt is None else shipped_checkpoint(ckpt)
    model, height = load_mvs_system(path, method)
    recipe = model.checkpoint_meta.get("recipe", "")
    assert height == 128 and recipe.startswith("layoutmvs train ") and "experiment=" in recipe
    if ckpt == "mvlayout_sphere.safetensors":
        assert model.mvs.sweep == "sphere" and model.depth_loss == "element"
    from layoutmvs.systems.checkpoint import read_checkpoint

    config = read_checkpoint(shipped_checkpoint(ckpt or SHIPPED[method]))[0]
    if method == "learned" and ckpt is None:  # the default learned checkpoint: scale hypotheses
        assert config["mvs"]["hypotheses"] == "scale" and model.mvs.hypothesis_mode == "scale"
    else:  # made before the hypotheses switch existed: no such key in the file, so range hypotheses
        assert "hypotheses" not in config["mvs"] and model.mvs.hypothesis_mode == "range"
    scene, layouts = scene_and_layouts
    out = tmp_path / "out"
    reconstruct_scene(scene, out, ReconstructConfig(method=method, layouts_dir=layouts, ckpt=path), progress=False)
    from layoutmvs.formats.folder import read_scene

    truth = read_scene(scene, load_images=False)
    floor = truth.rooms[0].floor_z
    for p in truth.panoramas:
        rec = json.loads((out / "views" / f"{p.id}.json").read_text())
        # A trained model on a textured room: the camera height within 0.5 m of the truth (untrained
        # weights give the middle of the 0.3-5 m range, about 2.6 m).
        assert abs(rec["camera_height"] - (p.T_world_cam[2, 3] - floor)) < 0.5
