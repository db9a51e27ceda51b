"""The geometry benchmark command: prints one JSON object with the promised keys (tiny sizes)."""

from __future__ import annotations

import json

import pytest
import torch

from layoutmvs.bench.geometry import box_room_elements
from layoutmvs.cli.main import main


def test_bench_geometry_prints_json(capsys):
    rc = main(
        ["bench", "geometry", "--height", "16", "--depths", "4", "--channels", "2", "--repeats", "2", "--no-memory"]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("layout_s", "sphere_s", "ratio"):
        assert out[key] > 0
    assert out["ratio"] == pytest.approx(out["layout_s"] / out["sphere_s"], rel=0.01)
    assert out["config"]["width"] == 32 and len(out["layout_s_all"]) == 2


def test_bench_geometry_memory_subprocess(capsys):
    rc = main(["bench", "geometry", "--height", "8", "--depths", "2", "--channels", "1", "--repeats", "1"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["layout_peak_rss_mb"] > 0 and out["sphere_peak_rss_mb"] > 0
    assert out["volume_mb"] == pytest.approx(3 * 1 * 2 * 8 * 16 * 4 / 2**20, abs=0.05)


def test_bench_rejects_bad_repeats(capsys):
    assert main(["bench", "geometry", "--repeats", "0", "--no-memory", "--height", "8"]) == 2
    assert "repeats" in capsys.readouterr().err


def test_box_room_elements_partition():
    normals, dist, index = box_room_elements(16, 32, (4.0, 3.0), 2.5, (1.0, 1.0, 1.5))
    assert index.shape == (16, 32) and set(index.unique().tolist()) == set(range(6))
    # Top row sees the ceiling, bottom row the floor; the centre column at the horizon looks along +x.
    assert (index[0] == 0).all() and (index[-1] == 1).all()
    assert index[8, 16] == 2
    torch.testing.assert_close(dist, torch.tensor([1.0, 1.5, 3.0, 2.0, 1.0, 1.0]))
    assert torch.allclose(normals.norm(dim=-1), torch.ones(6))
