"""``layoutmvs demo`` (layoutmvs.pipeline.demo) and ``layoutmvs bench infer`` on tiny settings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from layoutmvs.bench.infer import bench_infer
from layoutmvs.cli.main import main
from layoutmvs.pipeline.demo import compare_methods


def test_demo_writes_table_metrics_and_picture(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "demo"
    code = main(
        ["demo", "--out", str(out), "--rooms", "1", "--height", "64", "--methods", "mono", "mono-sp", "--no-progress"]
    )
    assert code == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert "| mono |" in printed and "| mono-sp |" in printed
    assert "{" not in printed and captured.err == ""  # the human table on stdout (JSON only with --json), no progress
    metrics = json.loads((out / "metrics.json").read_text())
    # mono-sp is among the fused methods by default (mono is not)
    assert metrics["panoramas"] == 3 and set(metrics["results"]) == {"mono", "mono-sp", "mono-sp+fusion"}
    assert "| mono-sp+fusion |" in printed and "Fused rooms" in printed
    assert 0.0 <= metrics["results"]["mono-sp+fusion"]["room_mean"]["iou_2d"] <= 1.0
    # mono's scale error is |1.6 m - the true camera height| whatever its layout: check against the scenes.
    from layoutmvs.formats.folder import read_scene

    (scene_dir,) = sorted((out / "scenes").iterdir())
    scene = read_scene(scene_dir, load_images=False)
    floor = scene.rooms[0].floor_z
    errors = [abs(1.6 - (p.T_world_cam[2, 3] - floor)) for p in scene.panoramas]
    assert metrics["results"]["mono"]["mean"]["scale_error"] == pytest.approx(sum(errors) / 3, abs=1e-6)
    assert (out / "reconstruction.png").stat().st_size > 1000 and (out / "table.md").is_file()

    # re-fusing the benchmark with tol = 0 fuses nothing (no two views measured the same plane exactly):
    # the fused rows equal the base rows
    from layoutmvs.pipeline.demo import fuse_benchmark

    again = fuse_benchmark(out, methods=["mono"], tag="tol0", tol=0.0)
    base, fused = again["results"]["mono"]["mean"], again["results"]["mono+fusion"]["mean"]
    for key in ("depth_rmse", "scale_error", "iou_2d"):
        assert fused[key] == pytest.approx(base[key], abs=1e-9)
    assert (out / "tol0.md").is_file() and len(list((out / "tol0" / "mono").iterdir())) == 1
    with pytest.raises(ValueError, match="no reconstructions"):
        fuse_benchmark(out, methods=["learned"])
    for bad in ("pred", "metrics", "table", "report", "../x", ".hidden", ""):
        before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
        with pytest.raises(ValueError, match="tag"):
            fuse_benchmark(out, tag=bad)
        assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before  # metrics.json kept


def test_demo_bad_input_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    with pytest.raises(ValueError, match="unknown"):
        compare_methods(out, rooms=1, height=64, methods=["mono", "magic"], progress=False)
    with pytest.raises(ValueError, match="layouts"):
        compare_methods(out, rooms=1, height=64, layouts="guessed", progress=False)
    with pytest.raises(ValueError, match="method_options.*learned"):
        compare_methods(out, rooms=1, height=64, methods=["mono"], method_options={"learned": {}}, progress=False)
    assert main(["demo", "--out", str(out), "--methods", "mono", "--ckpt", "learned"]) == 2
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_bench_infer_reports_seconds_per_view() -> None:
    result = bench_infer(height=64, sources=2, hypotheses=8, repeats=1)
    assert result["s_per_view"] > 0 and result["cost_volume"] == [8, 16, 32]
    assert result["width"] == 128 and result["sources"] == 2
    with pytest.raises(ValueError, match="multiple of 32"):
        bench_infer(height=48)
