"""``scripts/ablation.sh``: the sweep, the exports, both benchmarks and the tables from one command."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "ablation.sh"


def _script(tmp_path: Path, **env: str) -> subprocess.CompletedProcess[str]:
    full = {**os.environ, "LAYOUTMVS_BIN": str(Path(sys.executable).parent / "layoutmvs"), "OMP_NUM_THREADS": "1"}
    full.update(env)
    return subprocess.run(["bash", str(SCRIPT)], cwd=tmp_path, env=full, capture_output=True, text=True, timeout=900)


@pytest.mark.parametrize(
    ("env", "needle"),
    [
        ({"STEPS": "0"}, "STEPS: expected a positive integer, got '0'"),
        ({"JOBS": "two"}, "JOBS: expected a positive integer"),
        ({"SEEDS": "0 x"}, "SEEDS: expected integers, got 'x'"),
        ({"TRAIN": "nowhere"}, "no scene folder nowhere"),
    ],
)
def test_bad_settings_exit_2_with_one_line_and_write_nothing(tmp_path: Path, env: dict[str, str], needle: str) -> None:
    (tmp_path / "val").mkdir()
    (tmp_path / "train").mkdir()
    res = _script(tmp_path, OUT=str(tmp_path / "out"), TRAIN=env.pop("TRAIN", "train"), VAL="val", **env)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scripts/ablation.sh: ") and needle in lines[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_tiny_sweep_end_to_end_and_resume(tiny_data_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "ablation"
    env = {
        "OUT": str(out), "TRAIN": str(tiny_data_root / "a"), "VAL": str(tiny_data_root / "b"),
        "ROWS": "mvlayout,mvlayout_scale", "SEEDS": "0", "HEIGHT": "64", "EPOCHS": "1", "STEPS": "2",
        "BATCH": "1", "JOBS": "2", "BENCH_ROOMS": "1",
    }  # fmt: skip
    res = _script(tmp_path, **env)
    assert res.returncode == 0, res.stderr[-2000:]
    for name in ("true_layouts", "predicted_layouts"):
        table = json.loads((out / f"table_{name}.json").read_text())
        rows = {r["row"]: r for r in table["rows"]}
        assert list(rows) == ["mvlayout", "mvlayout_scale"]
        for row in rows.values():
            assert row["seeds"] == [0] and row["steps"] == 2
            assert row["val"]["depth_rmse"]["n"] == 1 and row["bench"]["depth_rmse"]["n"] == 1
        assert rows["mvlayout_scale"]["switches"]["hypotheses"].startswith("scale")
        assert (out / f"table_{name}.md").read_text().startswith("| row |")
    bench_true = json.loads((out / "mvlayout" / "seed_0" / "bench_true" / "metrics.json").read_text())
    assert bench_true["settings"]["layouts"] == "true"
    # a second call finds every run done: nothing is retrained, the tables are written again
    ckpt = out / "mvlayout" / "seed_0" / "checkpoints" / "last.ckpt"
    stamp = ckpt.stat().st_mtime_ns
    res = _script(tmp_path, **env)
    assert res.returncode == 0, res.stderr[-2000:]
    assert ckpt.stat().st_mtime_ns == stamp
