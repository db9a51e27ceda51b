"""``layoutmvs ablation-table`` (layoutmvs.bench.ablation): fabricated run folders, then one real tiny sweep."""

from __future__ import annotations

import csv
import json
import pickle
from pathlib import Path

import numpy as np
import pytest
import yaml

from layoutmvs.bench.ablation import (
    ablation_table,
    find_runs,
    format_table,
    is_ablation_table,
    markdown_cell,
    read_run,
    replace_block,
)
from layoutmvs.cli.main import main

COLUMNS = ["epoch", "step", "train/loss_step", "val/depth_rmse", "val/element_l1", "val/scale_error"]


def _config(task: str, seed: int, **model: object) -> dict:
    base = {
        "confidence": {"semantic": "user", "attention": True},
        "layout_net": None,
        "features": {"freeze_layout": True},
        "mvs": {"sweep": "layout", "num_hypotheses": 32},
    }
    for key, value in model.items():
        if key in ("mvs", "confidence", "features"):
            base[key].update(value)  # type: ignore[union-attr]
        else:
            base[key] = value
    checkpoint = {"monitor": "val/depth_rmse", "mode": "min"}
    return {"task_name": task, "seed": seed, "model": base, "trainer": {"max_epochs": 2},
            "callbacks": {"model_checkpoint": checkpoint}}  # fmt: skip


def _run(root: Path, task: str, seed: int, val: list[tuple[float, float, float]] | None, **model: object) -> Path:
    """A run folder: config, a CSV log with train rows and one validation row per epoch (rmse, l1, scale)."""
    folder = root / task / f"seed_{seed}"
    (folder / ".hydra").mkdir(parents=True)
    (folder / ".hydra" / "config.yaml").write_text(yaml.safe_dump(_config(task, seed, **model)))
    if val is None:
        return folder
    log = folder / "csv" / "version_0"
    log.mkdir(parents=True)
    with (log / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for epoch, (rmse, l1, scale) in enumerate(val):
            w.writerow([epoch, 10 * epoch + 4, 1.5, "", "", ""])  # a training row
            w.writerow([epoch, 10 * epoch + 9, "", rmse, l1, scale])
    return folder


def _bench(folder: Path, **mean: float) -> None:
    (folder / "bench").mkdir()
    data = {"results": {"learned": {"mean": mean, "median": {}, "count": 3}, "mono": {"mean": {"depth_rmse": 9.0}}}}
    (folder / "bench" / "metrics.json").write_text(json.dumps(data))


@pytest.fixture()
def runs(tmp_path: Path) -> tuple[Path, dict[str, np.ndarray]]:
    """Two rows x 3 seeds (+ one run with no metrics); the last validation values per row and seed."""
    root = tmp_path / "ablation"
    rng = np.random.default_rng(0)
    last = {}
    for task, model in (
        ("mvlayout", {}),
        ("mvlayout_scale", {"mvs": {"hypotheses": "scale", "cascade_hypotheses": 8}}),
    ):
        values = []
        for seed in range(3):
            epochs = [tuple(rng.uniform(0.1, 1.0, 3)) for _ in range(2)]
            folder = _run(root, task, seed, epochs, **model)
            values.append(epochs[-1])  # the last validation row counts
            if task == "mvlayout":
                _bench(folder, depth_rmse=0.3 + 0.1 * seed, scale_error=0.1, coherency=0.5, iou_2d=0.8 - 0.01 * seed)
        last[task] = np.array(values)
    _run(root, "mvlayout_sphere", 0, None, mvs={"sweep": "sphere"})  # still running: no metrics yet
    (root / "mvlayout" / "seed_0" / "checkpoints").mkdir()
    (root / "mvlayout" / "seed_0" / "checkpoints" / "last.ckpt").write_bytes(pickle.dumps({"never": "read"}))
    return root, last


def test_mean_and_std_per_row_against_numpy(runs: tuple[Path, dict[str, np.ndarray]]) -> None:
    root, last = runs
    assert len(find_runs(root)) == 7
    result = ablation_table(root)
    assert [r["row"] for r in result["rows"]] == ["mvlayout", "mvlayout_scale"]
    assert result["skipped"] == ["mvlayout_sphere/seed_0"]
    for entry in result["rows"]:
        vals = last[entry["row"]]
        assert entry["seeds"] == [0, 1, 2] and entry["steps"] == 20 and entry["epochs"] == 2
        for col, key in enumerate(("depth_rmse", "element_l1", "scale_error")):
            stat = entry["val"][key]
            assert stat["n"] == 3
            assert stat["mean"] == pytest.approx(float(np.mean(vals[:, col])), rel=1e-12)
            assert stat["std"] == pytest.approx(float(np.std(vals[:, col], ddof=1)), rel=1e-12)
    plain, scale = result["rows"]
    assert plain["switches"] == {"c^s": "user", "c^a": "on", "sweep": "layout", "hypotheses": "range D=32",
                                 "layout net": "none"}  # fmt: skip
    assert scale["switches"]["hypotheses"] == "scale D=32+8"
    bench = plain["bench"]["depth_rmse"]  # the "learned" method's means, not mono's
    assert bench["mean"] == pytest.approx(0.4) and bench["std"] == pytest.approx(float(np.std([0.3, 0.4, 0.5], ddof=1)))
    assert plain["bench"]["iou_2d"]["mean"] == pytest.approx(0.79) and scale["bench"] == {}

    table = format_table(result)
    lines = table.strip().splitlines()
    assert len(lines) == 4 and lines[0].startswith("| row |") and "bench depth RMSE (m)" in lines[0]
    m, s = last["mvlayout"][:, 0].mean(), last["mvlayout"][:, 0].std(ddof=1)
    assert f"{m:.3f} ± {s:.3f}" in lines[2] and "3 (0,1,2)" in lines[2]
    assert lines[3].count("| - ") == 4  # no benchmark for that row
    assert [r["row"] for r in ablation_table(root, rows=["mvlayout_scale"])["rows"]] == ["mvlayout_scale"]


def test_one_seed_has_no_std_and_a_partial_metric_is_counted(tmp_path: Path) -> None:
    root = tmp_path / "runs"
    _run(root, "a", 0, [(0.5, 0.25, 0.125)])
    folder = _run(root, "b", 0, [(0.5, 0.25, 0.125)])
    _run(root, "b", 1, [(0.7, 0.35, 0.225)])
    _bench(folder, depth_rmse=0.2)
    result = ablation_table(root)
    a, b = result["rows"]
    assert a["val"]["depth_rmse"] == {"mean": 0.5, "std": None, "n": 1, "values": [0.5]}
    table = format_table(result).splitlines()
    assert "| 0.125 | 0.250 | 0.500 |" in table[2]  # floor error, element L1, depth RMSE
    assert "0.200 (n=1)" in table[3]  # one of the two seeds has a benchmark
    assert read_run(folder).bench == {"depth_rmse": 0.2}
    (folder / "bench").rename(folder / "bench_true")  # another benchmark condition, its own subfolder
    assert ablation_table(root)["rows"][1]["bench"] == {}
    assert ablation_table(root, bench_dir="bench_true")["rows"][1]["bench"]["depth_rmse"]["values"] == [0.2]
    with pytest.raises(ValueError, match="bench_dir"):
        ablation_table(root, bench_dir="../x")


def test_errors_are_one_line(runs: tuple[Path, dict[str, np.ndarray]], tmp_path: Path, capsys) -> None:  # noqa: ANN001
    root, _ = runs
    for args, needle in (
        ([str(tmp_path / "nowhere")], "no folder"),
        ([str(tmp_path / "empty")], "no run folders"),
        ([str(root), "--rows", "mvlayout,nope"], "nope"),
        ([str(root / "mvlayout_sphere")], "none with validation metrics"),
    ):
        (tmp_path / "empty").mkdir(exist_ok=True)
        capsys.readouterr()
        assert main(["ablation-table", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err and err.startswith("layoutmvs ablation-table: error:")
    (root / "mvlayout" / "seed_1" / ".hydra" / "config.yaml").write_text("- a list\n")
    assert main(["ablation-table", str(root)]) == 2
    assert "expected a mapping" in capsys.readouterr().err
    (root / "mvlayout" / "seed_1" / ".hydra" / "config.yaml").write_text("a: [1\n")
    assert main(["ablation-table", str(root)]) == 2
    assert "not valid YAML" in capsys.readouterr().err


def test_the_command_writes_the_table_and_json_and_unpickles_nothing(
    runs: tuple[Path, dict[str, np.ndarray]],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys,  # noqa: ANN001
) -> None:
    import torch

    root, _ = runs

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("ablation-table must not unpickle")

    for mod, name in ((pickle, "load"), (pickle, "loads"), (pickle, "Unpickler"), (torch, "load")):
        monkeypatch.setattr(mod, name, refuse)
    out, js = tmp_path / "t" / "table.md", tmp_path / "t" / "table.json"
    capsys.readouterr()
    assert main(["ablation-table", str(root), "--out", str(out), "--json", str(js)]) == 0
    captured = capsys.readouterr()
    assert out.read_text() == captured.out and captured.out.startswith("| row |")
    assert "skipped 1 run(s) without validation metrics: mvlayout_sphere/seed_0" in captured.err
    data = json.loads(js.read_text())
    assert [r["row"] for r in data["rows"]] == ["mvlayout", "mvlayout_scale"]
    assert data["rows"][0]["runs"] == ["mvlayout/seed_0", "mvlayout/seed_1", "mvlayout/seed_2"]


def test_val_best_takes_the_row_of_the_best_checkpoint(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    root = tmp_path / "ablation"
    rng = np.random.default_rng(1)
    vals = {seed: [tuple(rng.uniform(0.1, 1.0, 3)) for _ in range(4)] for seed in range(3)}
    for seed, rows in vals.items():
        _run(root, "mvlayout", seed, rows)
    best = ablation_table(root, val="best")["rows"][0]
    last = ablation_table(root)["rows"][0]
    # independently: the epoch of the smallest depth RMSE (the monitor, mode min) per seed
    want_epochs = [int(np.argmin([r[0] for r in vals[s]])) for s in range(3)]
    assert best["val_epochs"] == [e + 1 for e in want_epochs] and last["val_epochs"] == [4, 4, 4]
    for key, col in (("depth_rmse", 0), ("element_l1", 1), ("scale_error", 2)):
        np.testing.assert_allclose(best["val"][key]["values"], [vals[s][e][col] for s, e in enumerate(want_epochs)])
        np.testing.assert_allclose(last["val"][key]["values"], [vals[s][-1][col] for s in range(3)])
    assert best["steps"] == last["steps"] == 40  # the budget is the run's, whichever row is shown
    assert main(["ablation-table", str(root), "--val", "best"]) == 0
    table = capsys.readouterr().out
    assert "steps (val: the best epoch of each seed)" in table
    assert "40 (best: " + ", ".join(str(e + 1) for e in want_epochs) + ")" in table
    # a run whose config has no monitor cannot say which row is best
    cfg = root / "mvlayout" / "seed_0" / ".hydra" / "config.yaml"
    cfg.write_text(yaml.safe_dump({"task_name": "mvlayout", "seed": 0}))
    assert main(["ablation-table", str(root), "--val", "best"]) == 2
    assert "no validation row has the monitored None" in capsys.readouterr().err


def test_update_replaces_only_its_block(runs: tuple[Path, dict[str, np.ndarray]], tmp_path: Path, capsys) -> None:  # noqa: ANN001
    root, _ = runs
    doc = tmp_path / "README.md"
    before = "# Title\n\nintro\n<!-- ablation-table:main -->\nold table\n<!-- /ablation-table:main -->\n"
    other = "<!-- ablation-table:other -->\nkept\n<!-- /ablation-table:other -->\ntail\r\nno newline"
    doc.write_bytes((before + other).encode())
    capsys.readouterr()
    assert main(["ablation-table", str(root), "--update", str(doc), "--block", "main"]) == 0
    table = capsys.readouterr().out
    text = doc.read_bytes().decode()
    assert text == before.replace("old table\n", table) + other  # the rest byte for byte
    # regenerating is idempotent
    assert main(["ablation-table", str(root), "--update", str(doc), "--block", "main"]) == 0
    assert doc.read_bytes().decode() == text
    # bad blocks: one line each, exit 2, the file untouched
    for args, needle in (
        (["--update", str(doc), "--block", "missing"], "found 0 and 0"),
        (["--update", str(doc)], "go together"),
        (["--update", str(tmp_path / "none.md"), "--block", "main"], "cannot read"),
        (["--update", str(doc), "--block", "a b"], "--block"),
    ):
        capsys.readouterr()
        assert main(["ablation-table", str(root), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
        assert doc.read_bytes().decode() == text
    with pytest.raises(ValueError, match="found 2 and 1"):
        replace_block("<!-- ablation-table:x -->\n<!-- ablation-table:x -->\n<!-- /ablation-table:x -->\n", "x", "t")
    with pytest.raises(ValueError, match="followed by"):
        replace_block("<!-- /ablation-table:x -->\n<!-- ablation-table:x -->\n", "x", "t")
    assert replace_block("<!-- ablation-table:x -->\n<!-- /ablation-table:x -->", "x", "t") == (
        "<!-- ablation-table:x -->\nt\n<!-- /ablation-table:x -->"
    )


@pytest.mark.usefixtures("restore_global_state")
def test_a_real_tiny_sweep(tiny_data_root: Path, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    """2 rows x 2 seeds through ``layoutmvs train -m sweep=ablation``, then the table of its folder."""
    code = main(
        [
            # model=mvlayout: Hydra checks the overrides once on the config without the swept experiment
            "train", "-m", "sweep=ablation", "experiment=mvlayout,mvlayout_scale", "seed=0,1", "model=mvlayout",
            f"data.root={tiny_data_root}", f"paths.log_dir={tmp_path}", "data.height=64", "data.batch_size=2",
            "model.mvs.num_hypotheses=8", "trainer.max_epochs=1", "trainer.limit_train_batches=2",
            "trainer.limit_val_batches=1", "trainer.log_every_n_steps=1", "callbacks.progress_bar=null",
            "trainer.enable_progress_bar=false",
        ]
    )  # fmt: skip
    assert code == 0
    capsys.readouterr()
    assert main(["ablation-table", str(tmp_path / "ablation"), "--json", str(tmp_path / "t.json")]) == 0
    result = json.loads((tmp_path / "t.json").read_text())
    assert [r["row"] for r in result["rows"]] == ["mvlayout", "mvlayout_scale"] and not result["skipped"]
    for entry in result["rows"]:
        assert entry["seeds"] == [0, 1] and entry["steps"] == 2
        rmse = entry["val"]["depth_rmse"]
        assert rmse["n"] == 2 and rmse["std"] == pytest.approx(float(np.std(rmse["values"], ddof=1)))
    assert result["rows"][1]["switches"]["hypotheses"] == "scale D=8"
    assert result["rows"][0]["switches"]["hypotheses"] == "range D=8"


def test_cells_are_escaped_and_blocks_refuse_markers(tmp_path: Path) -> None:
    """A switch that differs between seeds is joined with '|' (escaped, the table keeps its columns); a
    marker or an HTML comment in a cell never reaches the document."""
    root = tmp_path / "ablation"
    _run(root, "a", 0, [(0.5, 0.5, 0.5)], mvs={"sweep": "layout"})
    _run(root, "a", 1, [(0.4, 0.4, 0.4)], mvs={"sweep": "sphere"})
    table = format_table(ablation_table(root))
    head, _, row = table.splitlines()
    assert "layout\\|sphere" in row and row.replace("\\|", "").count("|") == head.count("|")
    assert markdown_cell("a\n<!-- /ablation-table:x -->") == "a &lt;!-- /ablation-table:x --&gt;"
    assert markdown_cell("plain_name-1", code=True) == "`plain_name-1`"
    assert markdown_cell("with `tick`", code=True) == "with \\`tick\\`"
    with pytest.raises(ValueError, match="marker or an HTML comment"):
        replace_block("<!-- ablation-table:x -->\n<!-- /ablation-table:x -->\n", "x", "<!-- /ablation-table:x -->")
    out = tmp_path / "t.md"
    out.write_text(table)
    assert is_ablation_table(out)
    out.write_text(table + "my notes\n")
    assert not is_ablation_table(out)


def test_switches_read_the_config_nodes_and_the_earlier_flat_shape() -> None:
    from layoutmvs.bench.ablation import _switches

    nested = {"model": {"confidence": {"semantic": "learned", "attention": False}, "mvs": {"sweep": "sphere"},
                        "layout_net": {"_target_": "x"}, "features": {"freeze_layout": False}}}  # fmt: skip
    flat = {"model": {"semantic": "learned", "attention": False, "mvs": {"sweep": "sphere"},
                      "layout_net": {"_target_": "x"}, "freeze_layout": False}}  # fmt: skip
    expected = {"c^s": "MLP", "c^a": "off", "sweep": "sphere", "layout net": "e2e"}
    for cfg in (nested, flat):
        got = _switches(cfg)
        assert {k: got[k] for k in expected} == expected
