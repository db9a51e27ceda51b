"""``layoutmvs adapt`` (layoutmvs.pipeline.adapt, systems.layout_finetune): a fast run, determinism, the
checkpoint it writes, ``reconstruct --layout-ckpt`` with it, and the command's errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import write_scene
from layoutmvs.pipeline.adapt import WRITTEN_BY, adapt_layout, label_options, report_path
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene
from layoutmvs.systems.checkpoint import load_checkpoint, read_checkpoint, shipped_checkpoint
from layoutmvs.systems.layout_finetune import FinetuneConfig, finetune_layout

H = 64
TWO_VIEWS = GeneratorConfig(preset="textured", height=H, views_min=2, views_max=2, supersample=1)


@pytest.fixture(scope="module")
def tour(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-view 64 x 128 synthetic scene folder."""
    return write_scene(generate_scene(5, 0, TWO_VIEWS), tmp_path_factory.mktemp("tour") / "s0")


@pytest.fixture(scope="module")
def adapted(tour: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("adapted") / "a.safetensors"
    report = adapt_layout([tour], out, steps=2, seed=0, height=H, lr=1e-2)
    return out, report


def _state(path: Path) -> dict[str, torch.Tensor]:
    return read_checkpoint(path)[2]


def test_fast_run_writes_a_loadable_checkpoint_and_report(adapted: tuple[Path, dict], tour: Path) -> None:
    out, report = adapted
    cfg, meta, state = read_checkpoint(out)
    base_cfg, base_meta, base_state = read_checkpoint(shipped_checkpoint())
    assert cfg == base_cfg and set(state) == set(base_state)
    assert meta["written_by"] == WRITTEN_BY and meta["input_height"] == H and meta["base_meta"] == base_meta
    assert meta["adapt"]["steps"] == 2 and meta["adapt"]["scenes"] == [str(tour)]
    changed = [k for k in state if not torch.equal(state[k], base_state[k])]
    assert changed and all(k.startswith("net.") for k in changed)  # the scale head gets no gradient
    on_disk = json.loads(report_path(out).read_text())
    assert on_disk == json.loads(json.dumps(report.to_json()))  # the typed report is the file, field for field
    assert list(on_disk) == list(report.to_json()) and on_disk["written_by"] == WRITTEN_BY
    assert len(report.views) == 2 and on_disk["views"][1]["mean_weight"] == report.views[1].mean_weight
    assert report.scenes[0].labelled == 2 and report.scenes[0].failed == ()
    assert 0 < report.views[0].mean_weight <= 1 and report.checkpoint == str(out)
    assert report.loss_before.loss > 0 and report.finetune.loss_first is not None
    assert on_disk["loss_after"]["corner_bce"] == pytest.approx(report.loss_after.corner_bce, rel=1e-9)
    assert on_disk["rounds"][0]["loss_after"] == report.rounds[0].loss_after == report.loss_after.loss
    assert "views=2" in repr(report)
    assert report.settings["label_height"] == H  # the labelling sweep ran at the labels' height
    from layoutmvs.systems.layout_predict import LayoutPredictor

    pred = LayoutPredictor(out)
    assert pred.height == H
    layout, _room_h = pred(np.zeros((H, 2 * H, 3), np.uint8))
    assert layout.height == H


def test_the_adapted_checkpoint_loads_as_a_layout_system(adapted: tuple[Path, dict]) -> None:
    """adapt fine-tunes the Lightning-free LayoutModel; what it writes is a LayoutSystem file all the same
    (``layoutmvs train init_from=...``, ``layoutmvs eval``), with the same weights and outputs."""
    from layoutmvs.systems.checkpoint import load_layout_model
    from layoutmvs.systems.layout import LayoutSystem
    from layoutmvs.systems.layout_model import LayoutModel

    out, _ = adapted
    state = _state(out)
    system = load_checkpoint(out)
    light = load_layout_model(out)
    assert isinstance(system, LayoutSystem) and type(light) is LayoutModel
    assert list(system.state_dict()) == list(light.state_dict()) and set(state) == set(light.state_dict())
    assert all(torch.equal(v, state[k]) for k, v in system.state_dict().items())
    x = torch.rand(1, 3, H, 2 * H, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        a, b = system(x), light(x)
    for key in ("boundary", "corner", "room_height"):
        torch.testing.assert_close(a[key], b[key], rtol=1e-6, atol=1e-6)


def test_same_seed_same_weights_other_seed_other_weights(adapted: tuple[Path, dict], tour: Path, tmp_path: Path):
    out, _ = adapted
    again = tmp_path / "again.safetensors"
    adapt_layout([tour], again, steps=2, seed=0, height=H, lr=1e-2)
    a, b = _state(out), _state(again)
    assert all(torch.equal(a[k], b[k]) for k in a)
    other = tmp_path / "other.safetensors"
    adapt_layout([tour], other, steps=2, seed=1, height=H, lr=1e-2)
    c = _state(other)
    assert any(not torch.equal(a[k], c[k]) for k in a)


def test_rounds_relabel_with_the_new_network_and_stop_when_the_labels_agree_no_better(
    adapted: tuple[Path, dict], tour: Path, tmp_path: Path
) -> None:
    _, first = adapted
    assert first.rounds[0].round == 1 and first.rounds[0].fine_tuned and first.stopped == "one round"
    want = np.mean([v.mean_weight for v in first.views])
    assert first.rounds[0].agreement == pytest.approx(want, abs=1e-3)
    common = {"steps": 2, "seed": 0, "height": H, "lr": 1e-3}
    one = tmp_path / "one.safetensors"
    adapt_layout([tour], one, **common)
    # a gain no round can reach: round 2 relabels, does not fine-tune, and round 1's network is kept
    kept = tmp_path / "kept.safetensors"
    rep = adapt_layout([tour], kept, rounds=2, min_gain=1.0, **common)
    assert [r.fine_tuned for r in rep.rounds] == [True, False] and "kept round 1" in rep.stopped
    assert set(rep.to_json()["rounds"][1]) == {"round", "labelled", "agreement", "pseudo_labels_s", "s_per_view",
                                               "fine_tuned"}  # fmt: skip
    a, b = _state(one), _state(kept)
    assert all(torch.equal(a[k], b[k]) for k in a)
    # any gain accepted: two rounds of fine-tuning, the second on labels from the first round's network
    two = tmp_path / "two.safetensors"
    rep2 = adapt_layout([tour], two, rounds=2, min_gain=-1.0, **common)
    assert [r.fine_tuned for r in rep2.rounds] == [True, True] and rep2.settings["rounds"] == 2
    r0 = rep2.rounds[0]
    assert r0 == dataclasses.replace(rep.rounds[0], pseudo_labels_s=r0.pseudo_labels_s, s_per_view=r0.s_per_view,
                                     finetune_s=r0.finetune_s)  # fmt: skip
    assert rep2.rounds[1].agreement != rep2.rounds[0].agreement  # another network made these labels
    c = _state(two)
    assert any(not torch.equal(a[k], c[k]) for k in a)
    assert rep2.timings["s_per_view_and_round"] > 0
    with pytest.raises(ValueError, match="rounds"):
        adapt_layout([tour], tmp_path / "x.safetensors", rounds=0)


def _finetune_inputs(seed: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Three random panoramas and flat targets for the fine-tuning loop."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(3, 3, H, 2 * H, generator=g)
    targets = {
        "boundary": torch.stack([torch.full((3, 2 * H), 0.4), torch.full((3, 2 * H), -0.6)], 1),
        "corner": torch.rand(3, 1, 2 * H, generator=g),
        "weight": torch.rand(3, 2 * H, generator=g),
    }
    return x, targets


def test_finetune_is_seeded_and_leaves_the_global_generator_alone() -> None:
    model = load_checkpoint(shipped_checkpoint())
    start = {k: v.clone() for k, v in model.state_dict().items()}
    x, targets = _finetune_inputs(0)
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    hist = finetune_layout(model, x, targets, FinetuneConfig(steps=2, lr=1e-3, batch_size=2, seed=7))
    assert torch.equal(torch.rand(1), before)  # the caller's torch generator is where it was
    first = {k: v.clone() for k, v in model.state_dict().items()}
    model.load_state_dict(start)
    hist2 = finetune_layout(model, x, targets, FinetuneConfig(steps=2, lr=1e-3, batch_size=2, seed=7))
    assert hist.losses == hist2.losses and len(hist.losses) == 2 and hist.config.seed == 7
    assert hist.loss_first == pytest.approx(sum(hist.losses) / 2, abs=1e-5) and hist.loss_last == hist.loss_first
    assert all(torch.equal(first[k], v) for k, v in model.state_dict().items())
    with pytest.raises(ValueError, match="weight"):
        finetune_layout(model, x, {**targets, "weight": targets["weight"][:, :10]}, FinetuneConfig(steps=1))
    with pytest.raises(ValueError, match="steps"):
        FinetuneConfig(steps=-1)


def test_reconstruct_with_the_adapted_checkpoint(adapted: tuple[Path, dict], tour: Path, tmp_path: Path) -> None:
    out, _ = adapted
    base, new = tmp_path / "base", tmp_path / "new"
    common = ["reconstruct", str(tour), "--method", "mono", "--no-progress"]
    assert main([*common, "--out", str(base)]) == 0
    assert main([*common, "--out", str(new), "--layout-ckpt", str(out)]) == 0
    assert json.loads((new / "summary.json").read_text())["layout_ckpt"] == str(out)
    for pid in ("p0", "p1"):
        a = json.loads((base / "views" / f"{pid}.json").read_text())
        b = json.loads((new / "views" / f"{pid}.json").read_text())
        assert a["layout_source"] == b["layout_source"] == "network"
        assert a["layout"] != b["layout"]  # the adapted network predicts other layouts


def test_cli_fast_dev_run_and_errors(tour: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "cli.safetensors"
    args = ["adapt", str(tour), "--out", str(out), "--steps", "2", "--height", str(H), "--quiet", "--json"]
    assert main(args) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["views"] == 2 and printed["checkpoint"] == str(out) and Path(printed["report"]).is_file()
    # the same output again: refused without --overwrite, replaced with it (adapt wrote it)
    assert main(args) == 2
    assert "exists (pass --overwrite" in capsys.readouterr().err
    assert main([*args, "--overwrite"]) == 0
    capsys.readouterr()
    # --overwrite never replaces a file adapt did not write
    other = tmp_path / "mine.safetensors"
    other.write_bytes(b"precious")
    assert main(["adapt", str(tour), "--out", str(other), "--steps", "1", "--height", str(H), "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert "is not a layoutmvs adapted checkpoint" in err and len(err.strip().splitlines()) == 1
    assert other.read_bytes() == b"precious"
    # nor the base checkpoint it reads
    base = tmp_path / "base.safetensors"
    base.write_bytes(shipped_checkpoint().read_bytes())
    assert main(["adapt", str(tour), "--out", str(base), "--ckpt", str(base), "--overwrite"]) == 2
    assert "is the input" in capsys.readouterr().err
    # bad scene folders, bad heights, bad names: one line, exit 2, nothing written
    empty = tmp_path / "empty"
    empty.mkdir()
    for bad, what in (
        (["adapt", str(tmp_path / "nope"), "--out", str(tmp_path / "x.safetensors")], "no such folder"),
        (["adapt", str(empty), "--out", str(tmp_path / "x.safetensors")], "no scene.json"),
        (["adapt", str(tour), "--out", str(tmp_path / "x.safetensors"), "--height", "48"], "multiple of 32"),
        (["adapt", str(tour), "--out", str(tmp_path / "x.pt")], ".safetensors"),
        (["adapt", str(tour), "--out", str(tour / "x.safetensors")], "lies inside the input"),
    ):
        assert main(bad) == 2, bad
        err = capsys.readouterr().err
        assert what in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x.safetensors").exists() and not (tour / "x.safetensors").exists()


def test_cli_rounds_are_checked_before_anything_runs(tour: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "r.safetensors"
    assert main(["adapt", str(tour), "--out", str(out), "--rounds", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rounds" in err[0] and not out.exists()


def test_frozen_blocks_stay_fixed_and_trainable_again_afterwards() -> None:
    from layoutmvs.systems.layout_finetune import frozen_parameters

    model = load_checkpoint(shipped_checkpoint())
    x, targets = _finetune_inputs(1)
    names = {id(p): n for n, p in model.named_parameters()}
    frozen = {names[id(p)] for p in frozen_parameters(model, 2)}
    # the stem and the first stage, nothing else (an independent listing: the parameters' names)
    assert frozen == {n for n in names.values() if n.startswith(("net.encoder.stem.", "net.encoder.stages.0."))}
    assert frozen and frozen_parameters(model, 0) == []
    start = {n: p.detach().clone() for n, p in model.named_parameters()}
    finetune_layout(model, x, targets, FinetuneConfig(steps=2, lr=1e-2, batch_size=2, frozen_blocks=2))
    moved = {n for n, p in model.named_parameters() if not torch.equal(p.detach(), start[n])}
    assert moved and not (moved & frozen)  # the frozen blocks bit for bit, the rest trained
    assert "net.encoder.stages.1.0.0.conv.weight" in moved
    assert all(p.requires_grad for p in model.parameters())  # trainable again, as before
    with pytest.raises(ValueError, match="frozen_blocks: expected 0 to 5"):
        finetune_layout(model, x, targets, FinetuneConfig(steps=1, frozen_blocks=6))
    with pytest.raises(ValueError, match="frozen_blocks"):
        FinetuneConfig(frozen_blocks=-1)
    with pytest.raises(ValueError, match="no layout encoder"):
        frozen_parameters(torch.nn.Linear(2, 2), 1)


def test_adapt_config_checks_every_setting_when_built() -> None:
    from layoutmvs.pipeline.adapt import AdaptConfig

    c = AdaptConfig(steps=3, options={"height": 32})
    assert c.steps == 3 and dict(c.options) == {"height": 32} and c.device == "cpu"
    with pytest.raises(TypeError):
        c.options["x"] = 1  # type: ignore[index]
    for bad, match in (
        ({"rounds": 0}, "--rounds"),
        ({"min_gain": float("nan")}, "--min-gain"),
        ({"height": 48}, "--height"),
        ({"lr": 0}, "--lr"),
        ({"batch_size": 0}, "--batch-size"),
        ({"tau": -1.0}, "--tau"),
        ({"label": "mean"}, "label"),
        ({"votes": "all"}, "votes"),
        ({"room_vote": 1.0}, "room_vote"),
        ({"steps": True}, "--steps"),
        ({"device": "tpu"}, "device"),
        ({"frozen_blocks": 6}, "--frozen-blocks"),
        ({"frozen_blocks": 1.0}, "--frozen-blocks"),
    ):
        with pytest.raises(ValueError, match=match):
            AdaptConfig(**bad)
    with pytest.raises(ValueError, match=r"unknown setting\(s\) \['stepz'\]"):
        AdaptConfig.from_settings(stepz=2)
    assert AdaptConfig.from_settings(c, lr=1e-2) == dataclasses.replace(c, lr=1e-2)
    with pytest.raises(ValueError, match=r"unknown setting\(s\) \['stepz'\]"):
        adapt_layout([], "x.safetensors", stepz=2)


def test_the_labelling_sweep_works_at_the_labels_height_unless_an_option_says_otherwise() -> None:
    assert label_options("photometric", {}, 128) == {"height": 128}  # the shipped network's labels: 128 rows
    assert label_options("photometric", {}, 512) == {"height": 256}  # never above the method's default
    given = {"height": 512, "num_hypotheses": 32}
    assert label_options("photometric", given, 128) == given  # -o height=N is the user's
    assert label_options("learned", {"x": 1}, 128) == {"x": 1}  # other methods: their own options
    assert given == {"height": 512, "num_hypotheses": 32}  # the caller's mapping is not changed
