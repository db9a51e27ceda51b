"""Exported inference checkpoints (safetensors, no code runs on load), and the checkpoints shipped with the package."""

from __future__ import annotations

import json
import os
import random
from pathlib import Path
from typing import Any

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from omegaconf import OmegaConf
from safetensors import safe_open
from safetensors.torch import save_file

from layoutmvs.cli.main import main
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scenes
from layoutmvs.systems.checkpoint import (
    FORMAT,
    PICKLE_FORMAT,
    SHIPPED_DIR,
    check_config,
    convert_checkpoint,
    export_checkpoint,
    load_checkpoint,
    load_weights,
    read_checkpoint,
    shipped_checkpoint,
    write_checkpoint,
)
from layoutmvs.train import conf_dir

SMALL = ["model.net.channels=[8,8,16,16]", "model.net.hidden=16", "data.root=unused"]
SHIPPED = ["layout_sp.safetensors", "mvlayout.safetensors", "mvlayout_sphere.safetensors", "mvsnet.safetensors"]


def _fake_run(tmp_path: Path) -> tuple[Path, torch.nn.Module]:
    """A run folder as `layoutmvs train` leaves it: .hydra/config.yaml and checkpoints/last.ckpt."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["experiment=layout_sp", *SMALL])
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / "checkpoints").mkdir()
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")
    torch.manual_seed(3)
    model = instantiate(cfg.model)
    ckpt = run / "checkpoints" / "last.ckpt"
    torch.save({"state_dict": model.state_dict()}, ckpt)
    return ckpt, model


def _tiny_config() -> dict[str, Any]:
    """The config of a tiny untrained MVLayoutSystem (fast to build)."""
    return {
        "_target_": "layoutmvs.systems.mvlayout.MVLayoutSystem",
        "mvs": {
            "_target_": "layoutmvs.models.mvs.LayoutMVS",
            "feature_net": {"_target_": "layoutmvs.models.mvs.FeatureNet", "out_channels": 4, "base": 4},
            "feature_channels": 4,
            "regularizer_base": 4,
            "num_hypotheses": 8,
        },
        "confidence": {
            "_target_": "layoutmvs.models.confidence.ConfidenceConfig",
            "attention": False,
            "semantic": "none",
        },
    }


def _tiny_state() -> dict[str, torch.Tensor]:
    torch.manual_seed(0)
    return instantiate(OmegaConf.create(_tiny_config()), optimizer=None).state_dict()


def _raw(
    path: Path,
    model: Any = None,
    state: dict[str, torch.Tensor] | None = None,
    header: dict[str, str | None] | None = None,
) -> Path:
    """A safetensors file with a hand-made header (``write_checkpoint`` would refuse the bad ones).

    ``header`` entries replace the default ones (``None`` drops one).
    """
    meta: dict[str, str | None] = {"format": FORMAT, "model": json.dumps(_tiny_config() if model is None else model)}
    meta["meta"] = "{}"
    meta.update(header or {})
    kept = {k: v for k, v in meta.items() if v is not None}
    save_file(_tiny_state() if state is None else state, str(path), metadata=kept)
    return path


class _Evil:
    """Unpickling it creates ``marker`` (a harmless stand-in for ``os.system``)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, tuple[str, str]]:
        return open, (str(self.marker), "w")


def _evil_pickle(path: Path, marker: Path, zipfile: bool = True) -> Path:
    payload = {"format": PICKLE_FORMAT, "model": _tiny_config(), "state_dict": _Evil(marker), "meta": {}}
    torch.save(payload, path, _use_new_zipfile_serialization=zipfile)
    return path


def _pickle_calls(path: Path) -> tuple[set[str], int]:
    """The string arguments and the number of REDUCE (call) opcodes of the pickles in a torch.save file,
    read with pickletools (nothing is executed)."""
    import io
    import pickletools
    import zipfile as zf

    raw = path.read_bytes()
    if raw[:4] == b"PK\x03\x04":
        with zf.ZipFile(path) as z:
            streams = [z.read(n) for n in z.namelist() if n.endswith("data.pkl")]
    else:
        streams = [raw]
    strings, reduces = set(), 0
    for data in streams:
        f = io.BytesIO(data)
        while f.tell() < len(data):
            try:
                for op, arg, _pos in pickletools.genops(f):
                    if isinstance(arg, str):
                        strings.update(arg.split(" "))  # GLOBAL's "module name"
                        strings.add(arg)
                    reduces += op.name == "REDUCE"
            except Exception:  # the legacy format's raw tensor bytes follow its pickles
                break
    return strings, reduces


def _one_line_error(exc: pytest.ExceptionInfo[ValueError], path: Path) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


def test_export_and_load_round_trip(tmp_path: Path) -> None:
    ckpt, model = _fake_run(tmp_path)
    out = export_checkpoint(ckpt, tmp_path / "model.safetensors", meta={"recipe": "test"})
    with safe_open(str(out), framework="pt") as f:
        header = f.metadata()
    assert header["format"] == FORMAT and set(header) == {"format", "model", "meta"}
    model_cfg = json.loads(header["model"])
    assert model_cfg["_target_"] == "layoutmvs.systems.layout.LayoutSystem" and "optimizer" not in model_cfg
    assert json.loads(header["meta"]) == {"recipe": "test"}
    assert out.read_bytes()[:2] != b"PK"
    loaded = load_checkpoint(out)
    assert loaded.checkpoint_meta == {"recipe": "test"} and not loaded.training
    x = torch.rand(1, 3, 64, 128)
    model.eval()
    with torch.no_grad():
        a, b = model(x), loaded(x)
    for key in ("boundary", "corner", "room_height"):
        torch.testing.assert_close(a[key], b[key])
    assert not list(tmp_path.glob("*.tmp"))
    with pytest.raises(ValueError, match=r"\.safetensors"):
        export_checkpoint(ckpt, tmp_path / "model.pt")
    # load_weights takes both the exported file and the run's .ckpt (weights_only=True)
    torch.manual_seed(9)
    fresh = instantiate(OmegaConf.load(ckpt.parent.parent / ".hydra" / "config.yaml").model)
    for source in (out, ckpt):
        load_weights(fresh, source)
        for name, value in fresh.state_dict().items():
            assert torch.equal(value, model.state_dict()[name])


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="checkpoint.*missing.safetensors"):
        load_checkpoint(tmp_path / "missing.safetensors")
    with pytest.raises(FileNotFoundError, match="init_from.*missing.ckpt"):
        load_weights(torch.nn.Linear(1, 1), tmp_path / "missing.ckpt")


@pytest.mark.parametrize("zipfile", [True, False], ids=["zip", "legacy-pickle"])
def test_an_old_pickle_checkpoint_is_refused_unread(tmp_path: Path, zipfile: bool) -> None:
    """A .pt whose unpickling would run code: every loader refuses it by its magic bytes, nothing runs."""
    marker = tmp_path / "pwned"
    probe = _evil_pickle(tmp_path / "probe.pt", marker, zipfile)
    # the payload is real (read statically, never unpickled): it calls open(marker, "w") when loaded
    strings, reduces = _pickle_calls(probe)
    assert "open" in strings and str(marker) in strings and reduces >= 1
    assert not marker.exists()

    from layoutmvs.systems.mvlayout import _load_layout_weights

    evil = _evil_pickle(tmp_path / "evil.pt", marker, zipfile)
    assert evil.read_bytes()[:4] == b"PK\x03\x04" if zipfile else evil.read_bytes()[:1] == b"\x80"
    for load in (
        load_checkpoint,
        lambda p: read_checkpoint(p),
        lambda p: load_weights(torch.nn.Linear(1, 1), p),
        lambda p: _load_layout_weights(torch.nn.Linear(1, 1), str(p)),
    ):
        with pytest.raises(
            ValueError, match="is an old pickle checkpoint; convert it once with: layoutmvs convert-chec"
        ):
            load(evil)
    assert not marker.exists()
    # a run .ckpt is read with weights_only=True: the global is refused, nothing runs
    ckpt = _evil_pickle(tmp_path / "evil.ckpt", marker, zipfile)
    with pytest.raises(ValueError, match="weights_only=True") as exc:
        load_weights(torch.nn.Linear(1, 1), ckpt)
    _one_line_error(exc, ckpt)
    with pytest.raises(ValueError, match="old pickle checkpoint.*export-checkpoint"):
        load_checkpoint(ckpt)
    with pytest.raises(ValueError, match="weights_only=True") as exc:
        convert_checkpoint(evil, tmp_path / "new.safetensors")
    _one_line_error(exc, evil)
    assert not marker.exists() and not (tmp_path / "new.safetensors").exists()


def _nested(cfg: dict[str, Any], target: dict[str, Any]) -> dict[str, Any]:
    cfg = json.loads(json.dumps(cfg))
    cfg["mvs"]["feature_net"] = target
    return cfg


_EVIL_SYSTEM = {"_target_": "os.system", "_args_": ["echo pwned"]}


@pytest.mark.parametrize(
    ("model", "where", "target"),
    [
        (_EVIL_SYSTEM, "model._target_", "os.system"),
        (_nested(_tiny_config(), _EVIL_SYSTEM), "model.mvs.feature_net._target_", "os.system"),
        (
            {**_tiny_config(), "extra": [1, {"deep": {"_target_": "subprocess.run", "_partial_": True}}]},
            "model.extra[1].deep._target_",
            "subprocess.run",
        ),
        # names that once passed a package allowlist and resolve to os.system / torch.load
        (
            _nested(_tiny_config(), {"_target_": "layoutmvs.systems.checkpoint.os.system", "_args_": ["x"]}),
            "model.mvs.feature_net._target_",
            "layoutmvs.systems.checkpoint.os.system",
        ),
        (_nested(_tiny_config(), {"_target_": "torch.nn.modules.module.torch.load"}), "feature_net._target_", "torch"),
        (_nested(_tiny_config(), {"_target_": "builtins.exec"}), "model.mvs.feature_net._target_", "builtins.exec"),
    ],
    ids=["top-level", "nested", "partial-in-list", "layoutmvs-alias", "torch-nn-alias", "builtins"],
)
def test_a_target_outside_the_registry_is_refused_before_anything_is_built(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, model: dict[str, Any], where: str, target: str
) -> None:
    calls: list[Any] = []
    monkeypatch.setattr(os, "system", lambda *a: calls.append(("os.system", a)))
    monkeypatch.setattr("hydra.utils.instantiate", lambda *a, **k: calls.append(("instantiate", a)))
    path = _raw(tmp_path / "evil.safetensors", model)
    for load in (load_checkpoint, lambda p: load_weights(torch.nn.Linear(1, 1), p)):
        with pytest.raises(ValueError, match="is not allowed") as exc:
            load(path)
        msg = _one_line_error(exc, path)
        assert where in msg and target in msg
    with pytest.raises(ValueError, match="is not allowed"):
        write_checkpoint(tmp_path / "w.safetensors", model, _tiny_state(), {})
    assert calls == [] and not (tmp_path / "w.safetensors").exists()


def test_interpolations_and_odd_targets_are_refused() -> None:
    sneaky = {**_tiny_config(), "x": "${oc.create:'{_target_: os.system, _args_: [echo]}'}"}
    with pytest.raises(ValueError, match=r"model\.x: interpolations are not allowed"):
        check_config(sneaky, "f")
    for target in (7, "layoutmvs.${x}", "layoutmvs.no_such_module.Thing", "layoutmvs.systems", "torch.nn"):
        with pytest.raises(ValueError, match=r"f: model\._target_"):
            check_config({"_target_": target}, "f")


def test_the_training_configs_pass_the_registry() -> None:
    for experiment in ("layout_sp", "mvlayout", "mvsnet", "mvlayout_e2e"):
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            cfg = compose("train", overrides=[f"experiment={experiment}", "data.root=unused"])
        model_cfg = OmegaConf.to_container(cfg.model, resolve=True)
        assert model_cfg["optimizer"]["_partial_"] and model_cfg["optimizer"]["_target_"].startswith("torch.optim.")
        check_config(model_cfg, experiment)


def _malformed(tmp_path: Path) -> dict[str, Path]:
    """One file per way of being broken (all named ``<case>.safetensors``)."""
    good = write_checkpoint(tmp_path / "good.safetensors", _tiny_config(), _tiny_state(), {"input_height": 64})
    data = good.read_bytes()
    files: dict[str, Path] = {}

    def put(name: str, content: bytes) -> None:
        files[name] = tmp_path / f"{name}.safetensors"
        files[name].write_bytes(content)

    put("empty", b"")
    put("random", random.Random(0).randbytes(4096))
    put("short", b"\x01\x02\x03")
    put("truncated", data[: len(data) - 100])
    put("truncated-header", data[:40])
    put("zeros", bytes(1024))
    files["bad-json"] = _raw(tmp_path / "bad-json.safetensors", header={"model": '{"_target_": "layoutmvs.'})
    files["not-an-object"] = _raw(tmp_path / "not-an-object.safetensors", header={"meta": "[1, 2]"})
    files["wrong-format"] = _raw(tmp_path / "wrong-format.safetensors", header={"format": "layoutmvs-checkpoint-v1"})
    files["no-meta-key"] = _raw(tmp_path / "no-meta-key.safetensors", header={"meta": None})
    no_header = tmp_path / "no-header.safetensors"
    save_file(_tiny_state(), str(no_header))
    files["no-header"] = no_header
    files["no-target"] = _raw(tmp_path / "no-target.safetensors", model={"mvs": {}})
    state = _tiny_state()
    key = next(iter(state))
    files["dtype"] = _raw(tmp_path / "dtype.safetensors", state={**state, key: state[key].double()})
    files["shape"] = _raw(tmp_path / "shape.safetensors", state={**state, key: state[key].flatten()[:1].clone()})
    files["missing-tensor"] = _raw(
        tmp_path / "missing-tensor.safetensors", state={k: state[k] for k in list(state)[1:]}
    )
    files["extra-tensor"] = _raw(tmp_path / "extra-tensor.safetensors", state={**state, "nope": torch.zeros(1)})
    files["unknown-keyword"] = _raw(
        tmp_path / "unknown-keyword.safetensors", model={**_tiny_config(), "no_such_argument": 1}
    )
    bad = {**_tiny_config()["confidence"], "semantic": "always"}
    files["not-built"] = _raw(tmp_path / "not-built.safetensors", model={**_tiny_config(), "confidence": bad})
    return files


EXPECT = {
    "empty": "not a valid safetensors file",
    "random": "",
    "short": "not a valid safetensors file",
    "truncated": "not a valid safetensors file",
    "truncated-header": "not a valid safetensors file",
    "zeros": "not a valid safetensors file",
    "bad-json": "header 'model': not valid JSON",
    "not-an-object": "header 'meta': expected a JSON object",
    "wrong-format": "header format is 'layoutmvs-checkpoint-v1', expected 'layoutmvs-checkpoint-v2'",
    "no-meta-key": "header lacks meta",
    "no-header": "has no layoutmvs header",
    "no-target": "header 'model' has no _target_",
    "dtype": "(torch.float64, expected torch.float32)",
    "shape": "other shapes ['",
    "missing-tensor": "does not fit the model: missing ['",
    "extra-tensor": "unexpected ['nope']",
    "unknown-keyword": "model.no_such_argument is not allowed ('layoutmvs.systems.mvlayout.MVLayoutSystem' takes "
    "no keyword 'no_such_argument'",
    "not-built": "the model config does not build (semantic: expected one of",
}


def test_malformed_files_give_one_line_naming_the_file(tmp_path: Path) -> None:
    files = _malformed(tmp_path)
    assert set(files) == set(EXPECT)
    for case, path in files.items():
        with pytest.raises(ValueError) as exc:
            load_checkpoint(path)
        msg = _one_line_error(exc, path)
        assert EXPECT[case] in msg, (case, msg)
        assert msg.startswith("checkpoint: "), msg


def test_a_header_length_that_starts_like_pickle_is_still_safetensors(tmp_path: Path) -> None:
    """The 8-byte header length of a safetensors file may start with 0x80, the pickle magic."""
    state = _tiny_state()
    for pad in range(0, 600):
        path = write_checkpoint(tmp_path / "p.safetensors", _tiny_config(), state, {"pad": "x" * pad})
        if path.read_bytes()[0] == 0x80:
            break
    else:
        pytest.fail("no padding gives a header length starting with 0x80")
    assert load_checkpoint(path).checkpoint_meta == {"pad": "x" * pad}


def test_convert_checkpoint_round_trip(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An old-format .pt (torch.save of the v1 payload) converts once and loads to the same weights and outputs."""
    ckpt, model = _fake_run(tmp_path)
    model_cfg = OmegaConf.to_container(
        OmegaConf.load(ckpt.parent.parent / ".hydra" / "config.yaml").model, resolve=True
    )
    for key in ("optimizer", "scheduler"):
        model_cfg.pop(key, None)
    old = tmp_path / "old.pt"
    meta = {"recipe": "old", "input_height": 64}
    torch.save({"format": PICKLE_FORMAT, "model": model_cfg, "state_dict": model.state_dict(), "meta": meta}, old)
    new = tmp_path / "new.safetensors"
    assert main(["convert-checkpoint", str(old), str(new)]) == 0
    out, err = capsys.readouterr()
    assert f"wrote {new}" in out
    assert "warning" in err and "pickle" in err and "trust" in err and len(err.strip().splitlines()) == 1
    with pytest.raises(ValueError, match="old pickle checkpoint"):
        load_checkpoint(old)
    loaded = load_checkpoint(new)
    assert loaded.checkpoint_meta == meta
    for name, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[name], value) and loaded.state_dict()[name].dtype == value.dtype
    x = torch.rand(1, 3, 64, 128)
    model.eval()
    with torch.no_grad():
        a, b = model(x), loaded(x)
    for key in ("boundary", "corner", "room_height"):
        assert torch.equal(a[key], b[key])


def test_convert_checkpoint_refuses_a_target_outside_the_registry(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[Any] = []
    monkeypatch.setattr(os, "system", lambda *a: calls.append(a))
    old = tmp_path / "old.pt"
    cfg = _nested(_tiny_config(), _EVIL_SYSTEM)
    torch.save({"format": PICKLE_FORMAT, "model": cfg, "state_dict": _tiny_state(), "meta": {}}, old)
    new = tmp_path / "new.safetensors"
    assert main(["convert-checkpoint", str(old), str(new)]) == 2
    err = capsys.readouterr().err
    assert "model.mvs.feature_net._target_ 'os.system' is not allowed" in err and "Traceback" not in err
    assert not new.exists() and calls == []
    torch.save({"state_dict": _tiny_state()}, old)
    assert main(["convert-checkpoint", str(old), str(new)]) == 2
    assert f"is not a {PICKLE_FORMAT} file" in capsys.readouterr().err


@pytest.mark.parametrize("name", SHIPPED)
def test_the_shipped_checkpoints_are_safetensors_and_load(name: str) -> None:
    path = shipped_checkpoint(name)
    assert path.read_bytes()[8:9] == b"{"
    model_cfg, meta, state = read_checkpoint(path)
    assert meta["input_height"] == 128 and all(v.dtype == torch.float32 for v in state.values())
    model = load_checkpoint(path)
    assert not model.training and model.checkpoint_meta == meta
    for key, value in model.state_dict().items():
        assert torch.equal(value, state[key])


@pytest.mark.parametrize("name", ["mvlayout.safetensors", "mvsnet.safetensors"])
def test_a_shipped_flat_mvlayout_config_is_read_as_the_config_nodes(name: str) -> None:
    """The shipped MVS files hold MVLayoutSystem's earlier flat keywords; they are read into its three configs."""
    from layoutmvs.systems.registry import upgrade_config

    with safe_open(str(shipped_checkpoint(name)), framework="pt") as f:
        flat = json.loads(f.metadata()["model"])
    assert "semantic" in flat and "confidence" not in flat  # the file's own shape (its bytes are unchanged)
    model_cfg, _meta, _state = read_checkpoint(shipped_checkpoint(name))
    assert not {"attention", "semantic", "depth_loss", "freeze_layout", "aux_pixel_weight"} & set(model_cfg)
    assert model_cfg["confidence"]["semantic"] == flat["semantic"]
    assert model_cfg["confidence"]["_target_"] == "layoutmvs.models.confidence.ConfidenceConfig"
    assert model_cfg["losses"]["depth_loss"] == flat["depth_loss"]
    assert model_cfg["features"]["feature_source"] == flat.get("feature_source", "own")
    model = load_checkpoint(shipped_checkpoint(name))
    assert model.confidence_config.semantic == flat["semantic"] and model.depth_loss == flat["depth_loss"]
    assert model.loss_config.aux_pixel_weight == pytest.approx(float(flat.get("aux_pixel_weight", 0.0)))
    # plain hyperparameters (a run .ckpt read with weights_only=True holds them), the flat keywords
    assert model.hparams["semantic"] == flat["semantic"] and model.hparams["depth_loss"] == flat["depth_loss"]
    assert upgrade_config(model_cfg) == model_cfg  # already nested: unchanged
    assert upgrade_config(flat) is not flat and "semantic" in flat  # a new dict; the given one is kept


def test_no_pickle_checkpoint_is_shipped() -> None:
    assert sorted(p.name for p in SHIPPED_DIR.iterdir() if p.is_file()) == sorted(SHIPPED)


def test_shipped_checkpoint_runs_and_is_accurate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The shipped layout checkpoint loads, runs, and recovers layouts of unseen furnished rooms.

    Bound: mean 2D IoU (true camera height) > 0.7 on 3 fresh furnished scenes at 128 x 256; the README's
    figure on the 40-scene validation split is higher (this is a smoke-sized sample).
    """
    path = shipped_checkpoint()
    assert path.stat().st_size < 20 * 2**20
    cfg = GeneratorConfig(preset="furnished", height=128, views_min=3, views_max=3)
    generate_scenes(tmp_path / "scenes", 3, seed=12345, config=cfg, progress=False)
    assert main(["evaluate-layout", str(tmp_path / "scenes"), "--height", "128"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["panoramas"] == 9
    assert result["iou_2d_mean"] > 0.7, result
    assert result["scale_error_mean"] < result["scale_error_fixed_mean"] + 0.2, result
    # The oracle (true targets instead of the network) bounds what post-processing allows: near-perfect
    # on the visible part of the room, and at least as good as the network.
    assert main(["evaluate-layout", str(tmp_path / "scenes"), "--height", "128", "--oracle"]) == 0
    oracle = json.loads(capsys.readouterr().out)
    assert oracle["oracle"] is True and oracle["iou_2d_visible_mean"] > 0.85, oracle
    assert oracle["iou_2d_visible_mean"] >= result["iou_2d_visible_mean"] - 0.02
