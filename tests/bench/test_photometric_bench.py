"""The photometric benchmark: the promised JSON keys and a finite camera height (tiny sizes)."""

from __future__ import annotations

import json
import math

from layoutmvs.bench.photometric import bench_photometric
from layoutmvs.cli.main import main


def test_bench_photometric_keys_and_height():
    out = bench_photometric(height=64, repeats=1, num_hypotheses=16, refine_hypotheses=4)
    for key in ("s_per_view", "times_s", "camera_height", "true_camera_height", "camera_height_error", "config"):
        assert key in out, key
    assert out["s_per_view"] > 0 and len(out["times_s"]) == 1 and out["cpu_s_per_view"] > 0
    assert math.isfinite(out["camera_height"]) and out["camera_height"] > 0
    assert out["config"]["working_height"] == 64 and out["config"]["sources"] == 3
    assert out["config"]["options"] == {"num_hypotheses": 16, "refine_hypotheses": 4}


def test_bench_photometric_cli(capsys):
    rc = main(["bench", "photometric", "--height", "64", "--repeats", "1", "--sources", "2", "-o", "height=32"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["working_height"] == 32 and out["config"]["width"] == 128
    assert math.isfinite(out["camera_height"]) and out["config"]["threads"] >= 1
