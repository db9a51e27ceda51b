"""``layoutmvs bench adapt``: the generate -> evaluate -> adapt -> evaluate sequence, tiny and fast."""

from __future__ import annotations

import json

import pytest

from layoutmvs.cli.main import main


def test_bench_adapt_prints_before_after_and_the_label_errors(capsys: pytest.CaptureFixture, tmp_path) -> None:
    args = ["bench", "adapt", "--scenes", "1", "--heldout", "1", "--height", "64", "--views", "2", "2"]
    assert main([*args, "--steps", "1", "--preset", "textured", "--work-dir", str(tmp_path), "-a", "lr=1e-3"]) == 0
    out = json.loads(capsys.readouterr().out)
    for part in ("tour", "heldout"):
        assert out[part]["scenes"] == 1 and out[part]["before"]["panoramas"] == 2
        assert set(out[part]["delta"]) == {"iou_2d_mean", "iou_2d_visible_mean", "iou_3d_mean", "corner_error_mean"}
        for k, d in out[part]["delta"].items():
            assert d == pytest.approx(out[part]["after"][k] - out[part]["before"][k], abs=1e-4)
    diag = out["pseudo_label_error_rad"]
    assert diag["views"] == 2 and diag["label"] > 0 and diag["prediction"] > 0
    assert out["adapt"]["views"] == 2 and out["adapt"]["settings"]["lr"] == 1e-3
    assert (tmp_path / "adapted.safetensors").is_file() and (tmp_path / "adapted.adapt.json").is_file()
