"""``layoutmvs reconstruct`` and ``layoutmvs evaluate`` from the command line."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

TINY = GeneratorConfig(preset="textured", height=64, views_min=3, views_max=3, supersample=1)


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A tiny scene folder and a folder of its true 2D layouts (HorizonNet JSON)."""
    root = tmp_path_factory.mktemp("cli")
    s = generate_scene(1, 0, TINY)
    layouts = root / "layouts"
    layouts.mkdir()
    for p in s.panoramas:
        write_horizonnet_json(p.layout, layouts / f"{p.id}.json")
    return write_scene(s, root / "scene"), layouts


def test_reconstruct_then_evaluate(scene: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    scene_dir, layouts = scene
    out = tmp_path / "out"
    args = ["reconstruct", str(scene_dir), "--out", str(out), "--layouts", str(layouts), "--method", "mono"]
    assert main([*args, "-o", "camera_height=1.5", "--sources", "1", "--seed", "3", "--no-progress"]) == 0
    assert "wrote 3 panorama(s)" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["options"] == {"camera_height": 1.5} and summary["seed"] == 3 and summary["sources"] == 1
    assert all(p["source_ids"] == [] and p["camera_height"] == 1.5 for p in summary["panoramas"])  # mono: no source
    metrics = tmp_path / "m" / "metrics.json"
    assert main(["evaluate", str(out), str(scene_dir), "--out", str(metrics), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["method"] == "mono" and printed["count"] == 3
    assert {"depth_rmse", "scale_error", "coherency", "iou_2d", "iou_3d", "delta1"} <= set(printed)
    full = json.loads(metrics.read_text())
    assert full["mean"] == {k: printed[k] for k in full["mean"]}
    assert len(full["panoramas"]) == 3
    # a second run into the same folder needs --overwrite
    assert main([*args, "--no-progress"]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert main([*args, "--no-progress", "--overwrite"]) == 0


def test_bad_inputs_exit_2_and_write_nothing(
    scene: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    scene_dir, layouts = scene
    out = tmp_path / "out"
    bad = tmp_path / "bad"
    shutil.copytree(layouts, bad)
    (bad / "p1.json").write_text('{"uv": "nope"}')
    base = ["reconstruct", str(scene_dir), "--out", str(out), "--method", "mono", "--no-progress"]
    assert main([*base, "--layouts", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("layoutmvs reconstruct: error: ") and "p1.json" in err and "'uv'" in err
    assert main([*base, "--layouts", str(layouts), "-o", "nope=1"]) == 2
    assert "unknown option" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(SystemExit) as e:  # argparse: choices come from the registry
        main(["reconstruct", str(scene_dir), "--out", str(out), "--method", "nope"])
    assert e.value.code == 2
    assert "invalid choice: 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*base, "-o", "no_equals_sign"])
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path), str(scene_dir)]) == 2
    assert "not a finished reconstruction" in capsys.readouterr().err
