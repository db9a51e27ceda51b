"""Exported inference checkpoints, and the checkpoint shipped with the package."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf

from layoutmvs.cli.main import main
from layoutmvs.cli.train import conf_dir
from layoutmvs.data.synthetic.generate import GeneratorConfig, generate_scenes
from layoutmvs.systems.checkpoint import FORMAT, export_checkpoint, load_checkpoint, shipped_checkpoint

SMALL = ["model.net.channels=[8,8,16,16]", "model.net.hidden=16", "data.root=unused"]


def _fake_run(tmp_path: Path) -> tuple[Path, torch.nn.Module]:
    """A run folder as `layoutmvs train` leaves it: .hydra/config.yaml and checkpoints/last.ckpt."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["experiment=layout_sp", *SMALL])
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / "checkpoints").mkdir()
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")
    torch.manual_seed(3)
    model = instantiate(cfg.model)
    ckpt = run / "checkpoints" / "last.ckpt"
    torch.save({"state_dict": model.state_dict()}, ckpt)
    return ckpt, model


def test_export_and_load_round_trip(tmp_path: Path) -> None:
    ckpt, model = _fake_run(tmp_path)
    out = export_checkpoint(ckpt, tmp_path / "model.pt", meta={"recipe": "test"})
    payload = torch.load(out, weights_only=False)
    assert payload["format"] == FORMAT and "optimizer" not in payload["model"]
    loaded = load_checkpoint(out)
    assert loaded.checkpoint_meta == {"recipe": "test"} and not loaded.training
    x = torch.rand(1, 3, 64, 128)
    model.eval()
    with torch.no_grad():
        a, b = model(x), loaded(x)
    for key in ("boundary", "corner", "room_height"):
        torch.testing.assert_close(a[key], b[key])
    assert not list(tmp_path.glob("*.tmp"))


def test_load_rejects_other_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    torch.save({"state_dict": {}}, bad)
    with pytest.raises(ValueError, match="checkpoint: .* is not a layoutmvs-checkpoint-v1 file"):
        load_checkpoint(bad)


def test_shipped_checkpoint_runs_and_is_accurate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The shipped layout checkpoint loads, runs, and recovers layouts of unseen furnished rooms.

    Bound: mean 2D IoU (true camera height) > 0.7 on 3 fresh furnished scenes at 128 x 256; the README's
    figure on the 40-scene validation split is higher (this is a smoke-sized sample).
    """
    path = shipped_checkpoint()
    assert path.stat().st_size < 20 * 2**20
    cfg = GeneratorConfig(preset="furnished", height=128, views_min=3, views_max=3)
    generate_scenes(tmp_path / "scenes", 3, seed=12345, config=cfg, progress=False)
    assert main(["evaluate-layout", str(tmp_path / "scenes"), "--height", "128"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["panoramas"] == 9
    assert result["iou_2d_mean"] > 0.7, result
    assert result["scale_error_mean"] < result["scale_error_fixed_mean"] + 0.2, result
    # The oracle (true targets instead of the network) bounds what post-processing allows: near-perfect
    # on the visible part of the room, and at least as good as the network.
    assert main(["evaluate-layout", str(tmp_path / "scenes"), "--height", "128", "--oracle"]) == 0
    oracle = json.loads(capsys.readouterr().out)
    assert oracle["oracle"] is True and oracle["iou_2d_visible_mean"] > 0.85, oracle
    assert oracle["iou_2d_visible_mean"] >= result["iou_2d_visible_mean"] - 0.02
