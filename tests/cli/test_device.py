"""``--device cpu|cuda|auto`` (issue 24.6) on reconstruct, adapt, demo and bench.

There is no GPU on the machines the suite runs on: ``auto`` must be the CPU run (byte-identical outputs for
one seed), ``cuda`` must be refused in one line (exit 2, nothing written), and the device must reach the
methods and the networks (checked with ``torch.cuda.is_available`` patched to say yes, on the calls that
receive it, and with PyTorch's ``meta`` device on the methods' own tensors).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from support import tiny_config

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.pipeline.config import ReconstructConfig, resolve_device
from layoutmvs.synthetic.generate import generate_scene

TINY = tiny_config(views_min=2, views_max=2, supersample=1)  # textured, 64 x 128 (tests/support.py)


class Reached(Exception):
    """Raised by a patched call once it has seen what it checks."""


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A 2-view 64 x 128 scene folder and its true 2D layouts (no layout network needed)."""
    root = tmp_path_factory.mktemp("device")
    sc = generate_scene(3, 0, TINY)
    scene_dir = write_scene(sc, root / "scene")
    layouts = root / "layouts"
    layouts.mkdir()
    for p in sc.panoramas:
        write_horizonnet_json(p.layout, layouts / f"{p.id}.json")
    return scene_dir, layouts


@pytest.fixture()
def no_gpu(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)


@pytest.fixture()
def a_gpu(monkeypatch: pytest.MonkeyPatch) -> None:
    """torch says there is a GPU (nothing may actually be put on it in these tests)."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_resolve_device(no_gpu: None, monkeypatch: pytest.MonkeyPatch) -> None:
    assert resolve_device("cpu") == "cpu" and resolve_device("auto") == "cpu" and resolve_device(" AUTO ") == "cpu"
    for bad in ("cuda", "cuda:0"):
        with pytest.raises(ValueError, match="sees no CUDA GPU") as e:
            resolve_device(bad)
        assert "\n" not in str(e.value) and "--device cpu" in str(e.value)
    for bad in ("gpu", "", "cuda:x", None, 0):
        with pytest.raises(ValueError, match="expected one of cpu, cuda, auto"):
            resolve_device(bad)  # type: ignore[arg-type]
    assert ReconstructConfig().device == "cpu" and ReconstructConfig(device="auto").device == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert resolve_device("auto") == "cuda" and resolve_device("cuda:0") == "cuda:0"
    with pytest.raises(ValueError, match="1 CUDA GPU"):
        resolve_device("cuda:1")
    config = ReconstructConfig(device="auto")
    assert config.device == "cuda" and config.to_json()["device"] == "cuda"  # the device used, never "auto"


def test_cpu_and_auto_give_the_same_bytes(scene: tuple[Path, Path], tmp_path: Path, no_gpu: None, capsys) -> None:
    scene_dir, layouts = scene
    outs = {}
    for device in ("cpu", "auto"):
        out = tmp_path / device
        argv = ["reconstruct", str(scene_dir), "--out", str(out), "--layouts", str(layouts), "--seed", "3"]
        assert main([*argv, "--device", device, "-q"]) == 0
        outs[device] = _files(out)
    capsys.readouterr()
    cpu, auto = outs["cpu"], outs["auto"]
    assert set(cpu) == set(auto) and any(k.endswith(".png") for k in cpu)
    summaries = [json.loads(x.pop("summary.json")) for x in (cpu, auto)]
    assert cpu == auto  # every record and range map, byte for byte
    for s in summaries:  # the same but for the clock: timings, seconds per view and per room
        assert s["config"]["device"] == "cpu"
        s.pop("timings")
        for entry in [*s["panoramas"], *s["room_solve"]]:
            entry.pop("seconds")
    assert summaries[0] == summaries[1]


def test_cpu_and_auto_adapt_the_same_weights(scene: tuple[Path, Path], tmp_path: Path, no_gpu: None) -> None:
    """The same weights, bit for bit, and the same meta (the file's header order is safetensors' own). With
    ``mono`` (the layout network's layouts at a fixed height) and 2 steps, two runs take ~4 s on 2 cores."""
    from layoutmvs.pipeline.adapt import adapt_layout
    from layoutmvs.systems.checkpoint import read_checkpoint

    scene_dir, _ = scene
    reports, files = {}, {}
    for device in ("cpu", "auto"):
        files[device] = tmp_path / f"{device}.safetensors"
        reports[device] = adapt_layout([scene_dir], files[device], steps=2, height=64, method="mono", device=device)
    (cfg_a, meta_a, state_a), (cfg_b, meta_b, state_b) = (read_checkpoint(files[d]) for d in ("cpu", "auto"))
    assert cfg_a == cfg_b and meta_a == meta_b and meta_a["adapt"]["device"] == "cpu"
    assert state_a.keys() == state_b.keys()
    for key, value in state_a.items():
        assert value.dtype == state_b[key].dtype and value.numpy().tobytes() == state_b[key].numpy().tobytes(), key
    assert reports["cpu"].settings["device"] == reports["auto"].settings["device"] == "cpu"
    assert reports["cpu"].loss_after == reports["auto"].loss_after


def _one_line_refusal(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert captured.out == ""
    return err


def test_cuda_without_a_gpu_is_refused_in_one_line(
    scene: tuple[Path, Path], tmp_path: Path, no_gpu: None, capsys: pytest.CaptureFixture[str]
) -> None:
    scene_dir, layouts = scene
    out = tmp_path / "rec"
    runs = [
        ["reconstruct", str(scene_dir), "--out", str(out), "--layouts", str(layouts), "--device", "cuda"],
        ["adapt", str(scene_dir), "--out", str(tmp_path / "a.safetensors"), "--steps", "1", "--device", "cuda"],
        ["demo", "--out", str(tmp_path / "demo"), "--rooms", "1", "--height", "32", "--device", "cuda"],
        ["bench", "photometric", "--height", "32", "--repeats", "1", "--device", "cuda"],
        ["bench", "infer", "--height", "32", "--repeats", "1", "--device", "cuda:0"],
        ["bench", "geometry", "--height", "16", "--repeats", "1", "--no-memory", "--device", "cuda"],
    ]
    for argv in runs:
        err = _one_line_refusal(argv, capsys)
        assert "sees no CUDA GPU" in err and "--device cpu" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written, not even a staging folder
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:  # argparse's refusal of a name that is no device
        main(["reconstruct", str(scene_dir), "--out", str(out), "--device", "gpu"])
    assert e.value.code == 2 and "--device: expected cpu, cuda or auto" in capsys.readouterr().err
    assert not out.exists()


def test_the_device_reaches_the_method_and_the_summary(
    scene: tuple[Path, Path], tmp_path: Path, a_gpu: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With a GPU said to be there, ``auto`` is ``cuda``: the pipeline asks the registry for the method on it and
    records it; the layout network is built on it too. (The method is really built on the CPU here.)"""
    import layoutmvs.pipeline.reconstruct as rc
    import layoutmvs.systems.layout_predict as lp
    from layoutmvs.methods.registry import make_method

    scene_dir, layouts = scene
    asked = []

    def on_the_cpu(*args, device="cpu", **kw):  # noqa: ANN002, ANN003, ANN202
        asked.append(device)
        return make_method(*args, device="cpu", **kw)

    monkeypatch.setattr(rc, "make_method", on_the_cpu)
    config = ReconstructConfig(layouts_dir=str(layouts), device="auto")
    summary = rc.reconstruct_scene(scene_dir, tmp_path / "rec", config, progress=False).summary.to_json()
    assert asked == ["cuda"] and summary["config"]["device"] == "cuda"
    assert json.loads((tmp_path / "rec" / "summary.json").read_text())["config"]["device"] == "cuda"

    def predictor(self, ckpt=None, height=None, postprocess=None, device="cpu", tta=False):  # noqa: ANN001, ANN202
        raise Reached(device)

    monkeypatch.setattr(lp.LayoutPredictor, "__init__", predictor)
    with pytest.raises(Reached, match="^cuda$"):  # no --layouts: the layout network is needed, on the GPU
        rc.reconstruct_scene(scene_dir, tmp_path / "rec2", ReconstructConfig(device="auto"), progress=False)


def test_adapt_and_demo_pass_the_device_on(
    scene: tuple[Path, Path], tmp_path: Path, a_gpu: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    import layoutmvs.pipeline.reconstruct as rc
    from layoutmvs.pipeline.adapt import adapt_layout
    from layoutmvs.pipeline.demo import compare_methods

    def stop(scene_dir, out, config, progress=True):  # noqa: ANN001, ANN202
        raise Reached(config.device)

    monkeypatch.setattr(rc, "reconstruct_scene", stop)
    scene_dir, _ = scene
    with pytest.raises(Reached, match="^cuda$"):
        adapt_layout([scene_dir], tmp_path / "a.safetensors", steps=1, height=64, device="auto")
    with pytest.raises(Reached, match="^cuda$"):
        compare_methods(tmp_path / "demo", rooms=1, views=(2, 2), height=32, methods=("mono",), progress=False,
                        report=False, device="auto")  # fmt: skip
    assert not (tmp_path / "a.safetensors").exists() and not (tmp_path / "demo").exists()


def test_methods_compute_on_their_device(monkeypatch: pytest.MonkeyPatch) -> None:
    """On PyTorch's ``meta`` device (shapes, no data): the photometric method hands its cost volume tensors on
    that device; learned's weights move there and each view's batch follows them."""
    import layoutmvs.methods.photometric as mp  # the method calls the cost volume by its own name
    from layoutmvs.bench.photometric import synthetic_view
    from layoutmvs.methods.registry import make_method

    view, _ = synthetic_view(generate_scene(0, 0, TINY), 64, 1)
    photometric = make_method("photometric", device="meta")
    assert photometric.device == "meta"

    def cost_volume(*tensors, pixel_weight=None, config=None):  # noqa: ANN002, ANN202
        raise Reached(sorted({str(t.device) for t in tensors}))

    monkeypatch.setattr(mp, "photometric_element_distances", cost_volume)
    with pytest.raises(Reached, match=r"^\['meta'\]$"):
        photometric(view)
    assert make_method("photometric").device == "cpu"

    learned = make_method("learned", device="meta")
    assert {p.device.type for p in learned.model.parameters()} == {"meta"}

    def predict_step(batch):  # noqa: ANN001, ANN202
        raise Reached(str(batch.images.device))

    monkeypatch.setattr(learned.model, "predict_step", predict_step)
    with pytest.raises(Reached, match="^meta$"):
        learned(view)


def test_a_method_without_to_device_runs_on_the_cpu_only() -> None:
    from layoutmvs.methods.mono import layout_at_height
    from layoutmvs.methods.registry import make_method, register_method, unregister_method

    register_method("plain-fn", lambda options, ckpt: lambda view: layout_at_height(view, 1.5, "plain-fn", {}))
    try:
        assert make_method("plain-fn").name == "plain-fn"
        with pytest.raises(ValueError, match="runs on the CPU only"):
            make_method("plain-fn", device="cuda")
    finally:
        unregister_method("plain-fn")
