"""Issue 20: a checkpoint file (or a run's config) can only build the registry's classes, bounded in size.

Every hostile config here once ran (or allocated) before a weight was checked; now each is one line
naming the file, the key path and the target, and nothing runs, is written or is allocated.
"""

from __future__ import annotations

import inspect
import json
import re
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from safetensors import safe_open
from safetensors.torch import save_file
from support import tiny_config
from test_checkpoint import _tiny_config

import layoutmvs.systems.checkpoint as checkpoint
from layoutmvs.cli.main import main
from layoutmvs.formats.folder import write_scene
from layoutmvs.formats.layout_io import write_horizonnet_json
from layoutmvs.synthetic.generate import generate_scene
from layoutmvs.systems import registry
from layoutmvs.systems.checkpoint import (
    FORMAT,
    MAX_ELEMENTS,
    PICKLE_FORMAT,
    check_config,
    convert_checkpoint,
    export_checkpoint,
    load_checkpoint,
    load_from_run,
    load_weights,
    plan_system,
    read_checkpoint,
    shipped_checkpoint,
    write_checkpoint,
)
from layoutmvs.train import conf_dir

SHIPPED = ["layout_sp.safetensors", "mvlayout.safetensors", "mvlayout_sphere.safetensors", "mvsnet.safetensors"]
TINY = tiny_config(supersample=1)  # textured, 64 x 128, 3 views (tests/support.py)
WRITE_JSON = "layoutmvs.formats.reconstruction_io.write_json"
PRECIOUS = "precious user data\n"

REGISTERED = {
    "layoutmvs.systems.layout.LayoutSystem": "system",
    "layoutmvs.systems.mvlayout.MVLayoutSystem": "system",
    "layoutmvs.models.layout_net.LayoutNet": "module",
    "layoutmvs.models.scale_head.ScaleHead": "module",
    "layoutmvs.models.mvs.LayoutMVS": "module",
    "layoutmvs.models.mvs.FeatureNet": "module",
    "layoutmvs.models.confidence.AttentionHead": "module",
    "layoutmvs.models.confidence.SemanticHead": "module",
    "layoutmvs.models.confidence.SemanticMLP": "module",
    "layoutmvs.models.confidence.ConfidenceConfig": "config",
    "layoutmvs.systems.mvlayout.FeatureSourceConfig": "config",
    "layoutmvs.systems.mvlayout.MVSLossConfig": "config",
    "torch.optim.AdamW": "optimizer",
    "torch.optim.Adam": "optimizer",
    "torch.optim.SGD": "optimizer",
    "torch.optim.lr_scheduler.CosineAnnealingLR": "scheduler",
    "torch.optim.lr_scheduler.ReduceLROnPlateau": "scheduler",
    "torch.optim.lr_scheduler.StepLR": "scheduler",
    "torch.optim.lr_scheduler.MultiStepLR": "scheduler",
}


# ------------------------------------------------------------------------------------------------ helpers


def _copy(cfg: Any) -> Any:
    return json.loads(json.dumps(cfg))


@pytest.fixture(scope="module")
def shipped_layout() -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """The shipped layout checkpoint's model config and weights (read once)."""
    model_cfg, _meta, state = read_checkpoint(shipped_checkpoint("layout_sp.safetensors"))
    return model_cfg, state


def _file(path: Path, model: Any, state: dict[str, torch.Tensor], meta: dict[str, Any] | None = None) -> Path:
    """A safetensors checkpoint with a hand-made model config (write_checkpoint would refuse the bad ones)."""
    header = {"format": FORMAT, "model": json.dumps(model), "meta": json.dumps(meta or {"input_height": 128})}
    save_file(state, str(path), metadata=header)
    return path


class Victim:
    """What the hostile configs aim at: a user's file and folder, and paths a command would create."""

    def __init__(self, root: Path) -> None:
        root.mkdir(parents=True, exist_ok=True)
        self.file = root / "notes.json"
        self.file.write_text(PRECIOUS)
        self.folder = root / "photos"
        self.folder.mkdir(exist_ok=True)
        (self.folder / "a.txt").write_text(PRECIOUS)
        self.staging = root / "staging"
        self.staging.mkdir(exist_ok=True)
        self.created = root / "created-by-a-command"

    def untouched(self) -> bool:
        return (
            self.file.read_text() == PRECIOUS
            and (self.folder / "a.txt").read_text() == PRECIOUS
            and self.staging.is_dir()
            and not self.created.exists()
        )


@pytest.fixture()
def victim(tmp_path: Path) -> Victim:
    return Victim(tmp_path / "user")


def _hostile(name: str, v: Victim) -> dict[str, Any]:
    """Configs that the package-prefix allowlist let through (or classes outside the registry)."""
    return {
        "write_json": {"_target_": WRITE_JSON, "path": str(v.file), "obj": "pwned"},
        "replace_folder": {
            "_target_": "layoutmvs.io.outdir.replace_folder",
            "tmp": str(v.staging),
            "path": str(v.folder),
        },
        "cli_main": {"_target_": "layoutmvs.cli.main.main", "argv": ["generate", str(v.created), "--count", "1"]},
        "train_run": {"_target_": "layoutmvs.cli.train.run", "args": [f"hydra.run.dir={v.created}"]},
        "function": {"_target_": "torch.nn.functional.relu", "input": 1},
        "torch_linear": {"_target_": "torch.nn.Linear", "in_features": 20000, "out_features": 20000},
        "exception_class": {"_target_": "layoutmvs.io.outdir.OutputFolderError"},
    }[name]


HOSTILE = ["write_json", "replace_folder", "cli_main", "train_run", "function", "torch_linear", "exception_class"]


def _one_line(exc: pytest.ExceptionInfo[BaseException], *parts: str) -> str:
    msg = str(exc.value)
    assert "\n" not in msg, msg
    for part in parts:
        assert part in msg, (part, msg)
    return msg


@pytest.fixture()
def no_hydra(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """Record any call of hydra's instantiate (the checkpoint code must never use it)."""
    calls: list[Any] = []
    monkeypatch.setattr("hydra.utils.instantiate", lambda *a, **k: calls.append(a))
    return calls


def _rss_kb(key: str) -> int:
    match = re.search(rf"^{key}:\s+(\d+) kB", Path("/proc/self/status").read_text(), re.M)
    assert match, key
    return int(match.group(1))


def _peak_growth_mb(fn: Callable[[], Any]) -> tuple[float | None, float]:
    """(growth of the peak RSS in MB during ``fn()``, or None where it cannot be measured; seconds)."""
    try:
        Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM (the peak) to the current RSS
        before = _rss_kb("VmRSS")
    except OSError:
        before = None
    t0 = time.perf_counter()
    fn()
    seconds = time.perf_counter() - t0
    if before is None:
        return None, seconds
    return (_rss_kb("VmHWM") - before) / 1024, seconds


def _tiny_mvs() -> dict[str, Any]:
    """A tiny untrained MVLayoutSystem's config (test_checkpoint's)."""
    return _tiny_config()


def _state_of(cfg: dict[str, Any]) -> dict[str, torch.Tensor]:
    return registry.build(cfg, "test", {"optimizer": None, "scheduler": None}).state_dict()


# ------------------------------------------------------------------------------------------------ the registry


def test_the_registry_is_an_explicit_list_of_classes_with_their_keywords() -> None:
    assert {t: e.kind for t, e in registry.REGISTRY.items()} == REGISTERED
    for target, entry in registry.REGISTRY.items():
        module, _, name = target.rpartition(".")
        cls = getattr(__import__(module, fromlist=[name]), name)
        assert inspect.isclass(cls), target  # never a function
        params = list(inspect.signature(cls.__init__).parameters)[1:]
        assert registry.keywords(target) == set(params) - entry.refused, target
        assert set(entry.nodes) <= registry.keywords(target), target
        for allowed in entry.nodes.values():
            assert allowed <= set(registry.REGISTRY)
    assert "params" not in registry.keywords("torch.optim.AdamW")
    assert "optimizer" not in registry.keywords("torch.optim.lr_scheduler.CosineAnnealingLR")


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_checkpoint_plans_on_meta_to_its_header_and_loads(name: str) -> None:
    path = shipped_checkpoint(name)
    model_cfg, meta, state = read_checkpoint(path)
    model = registry.build_on_meta(model_cfg, name, {"optimizer": None, "scheduler": None})
    assert all(v.device.type == "meta" for v in model.state_dict().values())
    plan = plan_system(model_cfg, name)
    names = {dtype: name for name, dtype in checkpoint._DTYPES.items()}
    with safe_open(str(path), framework="pt") as f:
        table = {k: (tuple(f.get_slice(k).get_shape()), f.get_slice(k).get_dtype()) for k in f.keys()}
    assert {k: (shape, names[dtype]) for k, (shape, dtype) in plan.items()} == table
    loaded = load_checkpoint(path)
    assert not loaded.training and loaded.checkpoint_meta == meta
    for key, value in loaded.state_dict().items():
        assert torch.equal(value, state[key])


EXPERIMENTS = sorted(p.stem for p in (conf_dir() / "experiment").glob("*.yaml"))


@pytest.mark.parametrize("experiment", [None, *EXPERIMENTS])
def test_every_training_config_passes_the_registry_and_plans_on_meta(experiment: str | None) -> None:
    overrides = ["data.root=unused"] + ([f"experiment={experiment}"] if experiment else [])
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    model_cfg = OmegaConf.to_container(cfg.model, resolve=True)
    check_config(model_cfg, str(experiment))
    plan = plan_system(model_cfg, str(experiment), inference=False)  # with its optimizer and scheduler
    assert 0 < sum(torch.Size(shape).numel() for shape, _ in plan.values()) < MAX_ELEMENTS
    exported = {k: v for k, v in model_cfg.items() if k not in ("optimizer", "scheduler")}
    assert plan_system(exported, str(experiment)) == plan


# ------------------------------------------------------------------------------------------------ hostile targets


@pytest.mark.parametrize("name", HOSTILE)
def test_a_hostile_target_in_the_shipped_layout_checkpoint_is_refused_and_nothing_runs(
    name: str,
    tmp_path: Path,
    victim: Victim,
    shipped_layout: tuple[dict[str, Any], dict[str, torch.Tensor]],
    no_hydra: list[Any],
) -> None:
    from layoutmvs.systems.layout_predict import LayoutPredictor
    from layoutmvs.systems.mvlayout import _load_layout_weights

    model_cfg, state = shipped_layout
    evil = _copy(model_cfg)
    evil["net"] = _hostile(name, victim)
    path = _file(tmp_path / "evil.safetensors", evil, state)
    target = evil["net"]["_target_"]
    for load in (
        load_checkpoint,
        read_checkpoint,
        lambda p: load_weights(torch.nn.Linear(1, 1), p),
        lambda p: _load_layout_weights(torch.nn.Linear(1, 1), str(p)),
        lambda p: LayoutPredictor(p),
    ):
        with pytest.raises(ValueError) as exc:
            load(path)
        _one_line(exc, str(path), f"model.net._target_ {target!r} is not allowed (not a class of the checkpoint")
    with pytest.raises(ValueError, match="is not allowed"):
        write_checkpoint(tmp_path / "w.safetensors", evil, state, {})
    assert victim.untouched() and no_hydra == [] and not (tmp_path / "w.safetensors").exists()


def _place(cfg: dict[str, Any], where: str, node: dict[str, Any]) -> tuple[dict[str, Any], str]:
    cfg = _copy(cfg)
    if where == "top":
        return _copy(node), "model._target_"
    if where == "list":
        cfg["net"]["channels"] = [32, 64, node, 256]
        return cfg, "model.net.channels[2]._target_"
    if where == "deep-list":
        cfg["net"]["compress_channels"] = [[{"x": [node]}]]
        return cfg, "model.net.compress_channels[0][0].x[0]._target_"
    if where == "partial":
        cfg["scale_head"] = {**node, "_partial_": True}
        return cfg, "model.scale_head._target_"
    if where == "partial-optimizer":
        cfg["optimizer"] = {**node, "_partial_": True}
        return cfg, "model.optimizer._target_"
    if where == "unknown-keyword":
        cfg["extra"] = {"deep": node}
        return cfg, "model.extra.deep._target_"
    raise AssertionError(where)


@pytest.mark.parametrize("name", ["write_json", "torch_linear"])
@pytest.mark.parametrize("where", ["top", "list", "deep-list", "partial", "partial-optimizer", "unknown-keyword"])
def test_a_hostile_target_is_refused_at_any_depth(
    name: str,
    where: str,
    tmp_path: Path,
    victim: Victim,
    shipped_layout: tuple[dict[str, Any], dict[str, torch.Tensor]],
    no_hydra: list[Any],
) -> None:
    model_cfg, state = shipped_layout
    evil, key = _place(model_cfg, where, _hostile(name, victim))
    path = _file(tmp_path / "evil.safetensors", evil, state)
    target = _hostile(name, victim)["_target_"]
    with pytest.raises(ValueError) as exc:
        load_checkpoint(path)
    _one_line(exc, f"checkpoint: {str(path)!r}: {key} {target!r} is not allowed")
    assert victim.untouched() and no_hydra == []


BASE = {
    "_target_": "layoutmvs.systems.layout.LayoutSystem",
    "net": {"_target_": "layoutmvs.models.layout_net.LayoutNet", "channels": [8, 8, 16, 16], "hidden": 16},
    "optimizer": {"_target_": "torch.optim.AdamW", "_partial_": True, "lr": 0.001},
}


def _with(path: str, value: Any) -> dict[str, Any]:
    """BASE with ``value`` at the dotted ``path`` (a key ``top`` replaces the whole config)."""
    cfg = _copy(BASE)
    if path == "top":
        return value
    *parents, last = path.split(".")
    node = cfg
    for p in parents:
        node = node[p]
    node[last] = value
    return cfg


@pytest.mark.parametrize(
    ("cfg", "expect"),
    [
        (_with("net.foo", 1), "f: model.net.foo is not allowed ('layoutmvs.models.layout_net.LayoutNet' takes no "),
        (_with("net._args_", [1]), "f: model.net._args_ is not allowed (a node holds _target_, _partial_ and keywords"),
        (_with("_recursive_", False), "f: model._recursive_ is not allowed"),
        (_with("net._convert_", "all"), "f: model.net._convert_ is not allowed"),
        (_with("net.channels", {"a": 1}), "f: model.net.channels: a dict (a node without a registry _target_) is not"),
        (_with("net.dropout", float("nan")), "f: model.net.dropout: nan is not allowed (a keyword value must be a"),
        (_with("net.hidden", float("inf")), "f: model.net.hidden: inf is not allowed"),
        (
            _with("net", "layoutmvs.models.layout_net.LayoutNet"),
            "f: model.net: 'layoutmvs.models.layout_net.LayoutNet' is not allowed (a node of ['layoutmvs.models.",
        ),
        (
            _with("net", {"_target_": "layoutmvs.models.scale_head.ScaleHead", "in_features": 4}),
            "f: model.net._target_ 'layoutmvs.models.scale_head.ScaleHead' is not allowed here (model.net takes "
            "['layoutmvs.models.layout_net.LayoutNet'])",
        ),
        (
            _with("optimizer", {"_target_": "torch.optim.lr_scheduler.StepLR", "_partial_": True, "step_size": 1}),
            "f: model.optimizer._target_ 'torch.optim.lr_scheduler.StepLR' is not allowed here",
        ),
        (
            {"_target_": "layoutmvs.models.layout_net.LayoutNet"},
            "f: model._target_ 'layoutmvs.models.layout_net.LayoutNet' is not allowed here (the top level builds a "
            "system",
        ),
        (_with("net._partial_", True), "f: model.net._partial_ is not allowed: 'layoutmvs.models.layout_net."),
        (_with("net._partial_", "yes"), "f: model.net._partial_: expected true or false, got 'yes'"),
        (_with("optimizer._partial_", False), "'torch.optim.AdamW' needs _partial_: true"),
        (_with("optimizer.params", []), "f: model.optimizer.params is not allowed ('torch.optim.AdamW' takes no"),
        (_with("net.channels", [8, 8, 16, {1: 2}]), "f: model.net.channels[3]: key 1 is not a string"),
        (_with("net.channels", json.loads("[" * 70 + "]" * 70)), "nested deeper than 64 levels"),
        (_with("net.sequence", "${oc.env:HOME}"), "f: model.net.sequence: interpolations are not allowed"),
        (_with("net", {"x": 1}), "f: model.net: a node needs a _target_"),
        ({"_target_": 7}, "f: model._target_ 7 is not allowed"),
        ({"_target_": "layoutmvs.systems.layout.LayoutSystem.__init__"}, "is not allowed (not a class of the"),
        (_with("top", [BASE]), "f: model: expected a config with a _target_, got list"),
    ],
    ids=[
        "unknown-keyword",
        "args",
        "recursive",
        "convert",
        "dict-value",
        "nan",
        "inf",
        "string-for-a-node",
        "registry-class-in-the-wrong-place",
        "scheduler-as-optimizer",
        "module-at-the-top",
        "partial-module",
        "partial-not-bool",
        "optimizer-not-partial",
        "optimizer-params",
        "non-string-key",
        "too-deep",
        "interpolation",
        "node-without-target",
        "target-not-a-string",
        "method-target",
        "not-a-dict",
    ],
)
def test_keys_and_values_outside_a_class_keywords_are_refused(cfg: Any, expect: str, no_hydra: list[Any]) -> None:
    with pytest.raises(ValueError) as exc:
        check_config(cfg, "f")
    _one_line(exc, expect)
    with pytest.raises(ValueError):
        registry.build(cfg, "f")
    assert no_hydra == []


def test_a_string_value_never_becomes_code(tmp_path: Path, victim: Victim) -> None:
    """A plain keyword may hold any string; it reaches the class as a string (which refuses it)."""
    cfg = _copy(BASE)
    cfg["net"]["sequence"] = WRITE_JSON
    cfg["net"]["hidden"] = str(victim.file)
    check_config(cfg, "f")
    path = _file(tmp_path / "s.safetensors", cfg, {"w": torch.zeros(1)})
    with pytest.raises(ValueError) as exc:
        load_checkpoint(path)
    _one_line(exc, str(path), "the model config does not build (sequence: expected one of")
    assert victim.untouched()


def test_the_good_base_config_builds() -> None:
    """The configs the refusals above start from are valid (so each refusal is the one change's)."""
    check_config(BASE, "f")
    model = registry.build(BASE, "f")
    assert model.optimizer_factory.func is torch.optim.AdamW and model.optimizer_factory.keywords == {"lr": 0.001}
    assert type(model.net).__name__ == "LayoutNet"


def test_layout_init_is_not_read_when_building_from_a_file(tmp_path: Path, victim: Victim) -> None:
    """A file's ``layout_init`` (a path the layout net would load) is ignored: the file's weights are loaded."""
    cfg = _tiny_mvs()
    cfg["layout_net"] = {"_target_": "layoutmvs.models.layout_net.LayoutNet", "channels": [8, 8, 16, 16], "hidden": 16}
    cfg["features"] = {
        "_target_": "layoutmvs.systems.mvlayout.FeatureSourceConfig",
        "layout_init": str(victim.folder / "no-such-file.ckpt"),
    }
    state = _state_of(cfg)
    path = _file(tmp_path / "m.safetensors", cfg, state)
    model = load_checkpoint(path)
    for key, value in model.state_dict().items():
        assert torch.equal(value, state[key])
    assert victim.untouched()


# ------------------------------------------------------------------------------------------------ size bounds


def _assert_cheap(fn: Callable[[], Any], limit_mb: float = 200.0) -> None:
    growth, seconds = _peak_growth_mb(fn)
    assert seconds < 10.0, seconds
    if growth is not None:
        assert growth < limit_mb, f"peak RSS grew by {growth:.0f} MB"


def test_a_huge_linear_in_a_small_file_is_refused_quickly_without_allocating(
    tmp_path: Path, shipped_layout: tuple[dict[str, Any], dict[str, torch.Tensor]]
) -> None:
    model_cfg, state = shipped_layout
    evil = _copy(model_cfg)
    evil["net"] = {"_target_": "torch.nn.Linear", "in_features": 20000, "out_features": 20000}
    path = _file(tmp_path / "evil.safetensors", evil, state)
    # the shipped weights (13.8 MB): small against the 20000 x 20000 floats (1.6 GB) the config asks for
    assert path.stat().st_size < 16 * 2**20

    def load() -> None:
        with pytest.raises(ValueError) as exc:
            load_checkpoint(path)
        _one_line(exc, str(path), "model.net._target_ 'torch.nn.Linear' is not allowed")

    _assert_cheap(load)


@pytest.mark.parametrize(
    ("hidden", "expect"),
    [
        (1_000_000, "more than the bound of 200,000,000 (refused on the meta device"),  # 256 x 1e6 weights
        (100_000, "does not fit the model: missing [], unexpected [], other shapes ['scale_head.mlp.1.bias'"),
    ],
    ids=["over-the-bound", "under-the-bound-but-not-the-file"],
)
def test_a_registry_module_larger_than_the_file_is_refused_on_the_meta_device(
    tmp_path: Path, shipped_layout: tuple[dict[str, Any], dict[str, torch.Tensor]], hidden: int, expect: str
) -> None:
    model_cfg, state = shipped_layout
    evil = _copy(model_cfg)
    evil["scale_head"]["hidden"] = hidden  # Linear(256, hidden): 1 GB / 100 MB of float32 if it were built
    path = _file(tmp_path / "big.safetensors", evil, state)

    def load() -> None:
        with pytest.raises(ValueError) as exc:
            load_checkpoint(path)
        _one_line(exc, str(path), expect)

    _assert_cheap(load, limit_mb=80.0)


def test_the_temporaries_of_init_are_bounded_too(tmp_path: Path) -> None:
    """2e9 hypotheses (16 GB of float64 in LayoutMVS.__init__, no parameter) stop the meta build."""
    cfg = _tiny_mvs()
    cfg["mvs"]["num_hypotheses"] = 2_000_000_000
    path = _file(tmp_path / "hyp.safetensors", cfg, _state_of(_tiny_mvs()))

    def load() -> None:
        with pytest.raises(ValueError) as exc:
            load_checkpoint(path)
        _one_line(exc, str(path), f"creates more than {registry.MAX_BUILD_ELEMENTS:,} tensor elements")

    _assert_cheap(load, limit_mb=80.0)


def test_a_header_over_the_bound_is_refused_unread(tmp_path: Path) -> None:
    path = tmp_path / "big-header.safetensors"
    length = checkpoint.MAX_HEADER_BYTES + 1
    with path.open("wb") as f:
        f.write(length.to_bytes(8, "little") + b"{")
        f.truncate(8 + length)  # sparse: a 8 MiB "header" of zeros
    with pytest.raises(ValueError) as exc:
        load_checkpoint(path)
    _one_line(exc, str(path), f"its header is {length:,} bytes, more than the bound of {checkpoint.MAX_HEADER_BYTES:,}")


def test_tensors_over_the_element_bound_are_refused_before_they_are_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = _tiny_mvs()
    path = _file(tmp_path / "m.safetensors", cfg, _state_of(cfg))
    monkeypatch.setattr(checkpoint, "MAX_ELEMENTS", 1000)
    with pytest.raises(ValueError) as exc:
        load_checkpoint(path)
    _one_line(exc, str(path), "its tensors hold", "elements, more than the bound of 1,000")


def test_a_config_nested_too_deep_is_refused_by_the_json_reader(tmp_path: Path) -> None:
    path = tmp_path / "deep.safetensors"
    header = {"format": FORMAT, "model": "[" * 100 + "]" * 100, "meta": "{}"}
    save_file({"w": torch.zeros(1)}, str(path), metadata=header)
    with pytest.raises(ValueError) as exc:
        load_checkpoint(path)
    _one_line(exc, str(path), "header 'model': JSON nested deeper than 64 levels")


# ------------------------------------------------------------------------------------------------ other paths


def _run_folder(tmp_path: Path, model_cfg: Any, state: dict[str, torch.Tensor] | None) -> Path:
    """A run folder as `layoutmvs train` leaves it; ``state=None``: a last.ckpt that is not even a pickle."""
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / "checkpoints").mkdir()
    OmegaConf.save(OmegaConf.create({"model": model_cfg, "seed": 0}), run / ".hydra" / "config.yaml")
    ckpt = run / "checkpoints" / "last.ckpt"
    if state is None:
        ckpt.write_bytes(b"not a checkpoint")
    else:
        torch.save({"state_dict": state}, ckpt)
    return ckpt


def test_load_from_run_and_export_check_the_run_config_before_reading_the_checkpoint(
    tmp_path: Path, victim: Victim, no_hydra: list[Any]
) -> None:
    evil = _copy(BASE)
    evil["net"] = _hostile("write_json", victim)
    ckpt = _run_folder(tmp_path, evil, None)
    config = ckpt.parent.parent / ".hydra" / "config.yaml"
    for call in (lambda: load_from_run(ckpt), lambda: export_checkpoint(ckpt, tmp_path / "out.safetensors")):
        with pytest.raises(ValueError) as exc:
            call()
        _one_line(exc, f"config: {str(config)!r}: model.net._target_ '{WRITE_JSON}' is not allowed")
    assert victim.untouched() and no_hydra == [] and not (tmp_path / "out.safetensors").exists()


def test_load_from_run_builds_registry_classes_and_ignores_layout_init(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An end-to-end run (layout_init: shipped) rebuilds from its own weights, with its optimizer factory."""
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = compose("train", overrides=["experiment=mvlayout_e2e", "data.root=unused", "model.layout_net.hidden=16"])
    model_cfg = OmegaConf.to_container(cfg.model, resolve=True)
    assert model_cfg["features"]["layout_init"] == "shipped"
    state = registry.build(model_cfg, "run").state_dict()
    ckpt = _run_folder(tmp_path, model_cfg, state)

    def refuse(*_a: Any) -> None:
        raise AssertionError("layout_init was read")

    monkeypatch.setattr("layoutmvs.systems.mvlayout._load_layout_weights", refuse)
    model = load_from_run(ckpt)
    assert not model.training and model.optimizer_factory.func is torch.optim.AdamW
    assert model.scheduler_factory.func is torch.optim.lr_scheduler.CosineAnnealingLR
    for key, value in model.state_dict().items():
        assert torch.equal(value, state[key])
    out = export_checkpoint(ckpt, tmp_path / "e2e.safetensors")
    assert load_checkpoint(out).state_dict().keys() == state.keys()
    # weights of another model: named, before the model is built for real
    ckpt.unlink()
    torch.save({"state_dict": {"w": torch.zeros(1)}}, ckpt)
    with pytest.raises(ValueError) as exc:
        load_from_run(ckpt)
    _one_line(exc, f"checkpoint: {str(ckpt)!r} does not fit the model: missing [", "unexpected ['w']")


def test_convert_checkpoint_refuses_a_hostile_config_and_writes_nothing(tmp_path: Path, victim: Victim) -> None:
    old = tmp_path / "old.pt"
    cfg = _tiny_mvs()
    state = _state_of(cfg)
    cfg["mvs"]["feature_net"] = _hostile("write_json", victim)
    torch.save({"format": PICKLE_FORMAT, "model": cfg, "state_dict": state, "meta": {}}, old)
    with pytest.raises(ValueError) as exc:
        convert_checkpoint(old, tmp_path / "new.safetensors")
    _one_line(exc, str(old), f"model.mvs.feature_net._target_ '{WRITE_JSON}' is not allowed")
    assert victim.untouched() and not (tmp_path / "new.safetensors").exists()


# ------------------------------------------------------------------------------------------------ the CLI


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("registry_cli")
    s = generate_scene(0, 0, TINY)
    layouts = root / "layouts"
    layouts.mkdir()
    for p in s.panoramas:
        write_horizonnet_json(p.layout, layouts / f"{p.id}.json")
    return write_scene(s, root / "scene"), layouts


def _cli_refuses(argv: list[str], path: Path, target: str, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and ": warning: " not in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert ": error: " in lines[0] and str(path) in lines[0] and f"{target!r} is not allowed" in lines[0], err


@pytest.fixture()
def evil_layout(
    tmp_path: Path, victim: Victim, shipped_layout: tuple[dict[str, Any], dict[str, torch.Tensor]]
) -> Iterator[Path]:
    model_cfg, state = shipped_layout
    evil = _copy(model_cfg)
    evil["net"] = _hostile("write_json", victim)
    yield _file(tmp_path / "evil.safetensors", evil, state)
    assert victim.untouched()


def test_cli_reconstruct_layout_ckpt(
    scene: tuple[Path, Path], tmp_path: Path, evil_layout: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    argv = ["reconstruct", str(scene[0]), "--out", str(out), "--method", "mono", "--layout-ckpt", str(evil_layout)]
    _cli_refuses([*argv, "--no-progress"], evil_layout, WRITE_JSON, capsys)
    assert not out.exists()


def test_cli_reconstruct_learned_ckpt(
    scene: tuple[Path, Path], tmp_path: Path, victim: Victim, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _tiny_mvs()
    state = _state_of(cfg)
    cfg["mvs"]["feature_net"] = _hostile("write_json", victim)
    path = _file(tmp_path / "evil-mvs.safetensors", cfg, state, {"input_height": 64})
    out = tmp_path / "out"
    argv = ["reconstruct", str(scene[0]), "--out", str(out), "--layouts", str(scene[1]), "--method", "learned"]
    _cli_refuses([*argv, "--ckpt", str(path), "--no-progress"], path, WRITE_JSON, capsys)
    assert victim.untouched() and not out.exists()


def test_cli_adapt_ckpt(
    scene: tuple[Path, Path], tmp_path: Path, evil_layout: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "adapted.safetensors"
    argv = ["adapt", str(scene[0]), "--out", str(out), "--ckpt", str(evil_layout), "--steps", "1", "--quiet"]
    _cli_refuses(argv, evil_layout, WRITE_JSON, capsys)
    assert not out.exists()


def test_cli_export_checkpoint(tmp_path: Path, victim: Victim, capsys: pytest.CaptureFixture[str]) -> None:
    evil = _copy(BASE)
    evil["net"] = _hostile("write_json", victim)
    ckpt = _run_folder(tmp_path, evil, {"w": torch.zeros(1)})
    out = tmp_path / "out.safetensors"
    _cli_refuses(["export-checkpoint", str(ckpt), str(out)], ckpt.parent.parent / ".hydra", WRITE_JSON, capsys)
    assert victim.untouched() and not out.exists()


def test_cli_convert_checkpoint(tmp_path: Path, victim: Victim, capsys: pytest.CaptureFixture[str]) -> None:
    old = tmp_path / "old.pt"
    cfg = _copy(BASE)
    state = _state_of(cfg)
    cfg["net"] = _hostile("write_json", victim)
    torch.save({"format": PICKLE_FORMAT, "model": cfg, "state_dict": state, "meta": {}}, old)
    new = tmp_path / "new.safetensors"
    _cli_refuses(["convert-checkpoint", str(old), str(new)], old, WRITE_JSON, capsys)
    assert victim.untouched() and not new.exists()


def test_a_run_of_the_earlier_flat_mvlayout_shape_loads_and_exports_as_the_config_nodes(tmp_path: Path) -> None:
    """A run made before MVLayoutSystem's config nodes (flat keywords in .hydra/config.yaml) still loads."""
    nested = _tiny_mvs()
    state = _state_of(nested)
    flat = {k: v for k, v in nested.items() if k != "confidence"}
    flat.update(attention=False, semantic="none", depth_weight=2.0, freeze_layout=True)
    ckpt = _run_folder(tmp_path, flat, state)
    model = load_from_run(ckpt)
    assert model.confidence_config.semantic == "none" and not model.attention
    assert model.loss_config.depth_weight == 2.0 and model.freeze_layout
    out = export_checkpoint(ckpt, tmp_path / "flat.safetensors")
    with safe_open(str(out), framework="pt") as f:
        written = json.loads(f.metadata()["model"])
    assert written["losses"] == {"_target_": "layoutmvs.systems.mvlayout.MVSLossConfig", "depth_weight": 2.0}
    assert written["confidence"]["semantic"] == "none" and "semantic" not in written  # written as the nodes
    for key, value in load_checkpoint(out).state_dict().items():
        assert torch.equal(value, state[key])
