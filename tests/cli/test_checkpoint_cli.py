"""Checkpoints from the command line: bad ones give one line and exit 2, nothing in them runs; export-checkpoint."""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any

import pytest
import torch
from safetensors.torch import save_file

from layoutmvs.cli.main import main
from layoutmvs.systems.checkpoint import FORMAT, PICKLE_FORMAT, load_checkpoint, load_weights, write_checkpoint
from layoutmvs.systems.layout import LayoutSystem

MVS_CONFIG: dict[str, Any] = {
    "_target_": "layoutmvs.systems.mvlayout.MVLayoutSystem",
    "mvs": {
        "_target_": "layoutmvs.models.mvs.LayoutMVS",
        "feature_net": {"_target_": "layoutmvs.models.mvs.FeatureNet", "out_channels": 4, "base": 4},
        "feature_channels": 4,
        "regularizer_base": 4,
        "num_hypotheses": 8,
    },
    "confidence": {"_target_": "layoutmvs.models.confidence.ConfidenceConfig", "attention": False, "semantic": "none"},
}


@pytest.fixture(scope="module")
def scene(scene_seed1: tuple[Path, Path]) -> tuple[Path, Path]:
    """A tiny scene folder and a folder of its true 2D layouts (HorizonNet JSON): tests/conftest.py's, read-only."""
    return scene_seed1


class _Evil:
    """Unpickling it creates ``marker`` (a harmless stand-in for ``os.system``)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, tuple[str, str]]:
        return open, (str(self.marker), "w")


def _reconstruct(scene: tuple[Path, Path], out: Path, ckpt: Path) -> int:
    scene_dir, layouts = scene
    args = ["reconstruct", str(scene_dir), "--out", str(out), "--layouts", str(layouts), "--method", "learned"]
    return main([*args, "--ckpt", str(ckpt), "--no-progress"])


def _assert_one_line(err: str, path: Path) -> None:
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith("layoutmvs reconstruct: error: ") and str(path) in err, err


def test_reconstruct_refuses_a_pickle_checkpoint_without_running_it(
    scene: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.pt"
    torch.save({"format": PICKLE_FORMAT, "model": MVS_CONFIG, "state_dict": _Evil(marker), "meta": {}}, evil)
    assert _reconstruct(scene, tmp_path / "out", evil) == 2
    err = capsys.readouterr().err
    _assert_one_line(err, evil)
    assert "old pickle checkpoint; convert it once with: layoutmvs convert-checkpoint" in err
    assert not marker.exists() and not (tmp_path / "out").exists()


def test_reconstruct_refuses_a_target_outside_the_allowlist(
    scene: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    marker = tmp_path / "pwned"
    cfg = json.loads(json.dumps(MVS_CONFIG))
    cfg["mvs"]["feature_net"] = {"_target_": "os.system", "_args_": [f"touch {marker}"]}
    torch.manual_seed(0)
    path = tmp_path / "evil.safetensors"
    header = {"format": FORMAT, "model": json.dumps(cfg), "meta": "{}"}
    save_file({"w": torch.zeros(1)}, str(path), metadata=header)
    assert _reconstruct(scene, tmp_path / "out", path) == 2
    err = capsys.readouterr().err
    _assert_one_line(err, path)
    assert "model.mvs.feature_net._target_ 'os.system' is not allowed" in err
    assert not marker.exists()


def test_reconstruct_malformed_checkpoints_exit_2_with_one_line(
    scene: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    state = instantiate(OmegaConf.create(MVS_CONFIG), optimizer=None).state_dict()
    good = write_checkpoint(tmp_path / "good.safetensors", MVS_CONFIG, state, {"input_height": 64})
    data = good.read_bytes()
    files = {
        "empty": b"",
        "random": random.Random(1).randbytes(2048),
        "truncated": data[: len(data) // 2],
    }
    paths = []
    for name, content in files.items():
        paths.append(tmp_path / f"{name}.safetensors")
        paths[-1].write_bytes(content)
    for name, header in {
        "bad-json": {"format": FORMAT, "model": "{not json", "meta": "{}"},
        "wrong-format": {"format": "something-else", "model": json.dumps(MVS_CONFIG), "meta": "{}"},
    }.items():
        paths.append(tmp_path / f"{name}.safetensors")
        save_file(state, str(paths[-1]), metadata=header)
    for path in paths:
        assert _reconstruct(scene, tmp_path / "out", path) == 2, path
        _assert_one_line(capsys.readouterr().err, path)
    assert not (tmp_path / "out").exists()


@pytest.mark.usefixtures("restore_global_state")
def test_export_checkpoint_of_a_training_run(
    one_epoch_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A short `layoutmvs train` run's last.ckpt (read with weights_only=True) exports and loads back (the
    session's one-epoch run, tests/conftest.py: read-only, the exports go to tmp_path)."""
    last = one_epoch_run / "checkpoints" / "last.ckpt"
    lightning = torch.load(last, map_location="cpu", weights_only=True)  # only tensors and plain data
    capsys.readouterr()
    out = tmp_path / "model.safetensors"
    assert main(["export-checkpoint", str(last), str(out), "--meta", "input_height=64", "recipe=a short run"]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    model = load_checkpoint(out)
    assert isinstance(model, LayoutSystem) and model.checkpoint_meta == {"input_height": 64, "recipe": "a short run"}
    for name, value in model.state_dict().items():
        assert torch.equal(value, lightning["state_dict"][name])
    # init_from takes the run's .ckpt and the export
    for source in (last, out):
        fresh = load_checkpoint(out)
        torch.nn.init.zeros_(next(fresh.parameters()))
        load_weights(fresh, source)
        assert torch.equal(next(fresh.parameters()), next(model.parameters()))
    # an existing checkpoint is replaced only with --overwrite; any other file never
    stamp = out.read_bytes()
    assert main(["export-checkpoint", str(last), str(out)]) == 2
    assert "pass --overwrite" in capsys.readouterr().err and out.read_bytes() == stamp
    assert main(["export-checkpoint", str(last), str(out), "--overwrite", "--meta", "again=1"]) == 0
    assert load_checkpoint(out).checkpoint_meta == {"again": 1}
    notes = tmp_path / "notes.safetensors"
    notes.write_text("mine")
    capsys.readouterr()
    assert main(["export-checkpoint", str(last), str(notes), "--overwrite"]) == 2
    assert "is not a layoutmvs checkpoint" in capsys.readouterr().err and notes.read_text() == "mine"
    # bad input: one line, exit 2
    assert main(["export-checkpoint", str(last), str(tmp_path / "model.pt")]) == 2
    err = capsys.readouterr().err
    assert "expected a file name ending in .safetensors" in err and "Traceback" not in err
    assert (
        main(
            [
                "export-checkpoint",
                str(out),
                str(tmp_path / "again.safetensors"),
                "--config",
                str(tmp_path / "run" / "x.yaml"),
            ]
        )
        == 2
    )
    assert "x.yaml" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export-checkpoint", str(last), str(out), "--meta", "no_equals_sign"])
    assert "KEY=VALUE" in capsys.readouterr().err


def test_help_lists_the_checkpoint_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "export-checkpoint" in out and "convert-checkpoint" in out
