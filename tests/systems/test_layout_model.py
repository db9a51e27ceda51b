"""The layout network without Lightning (layoutmvs.systems.layout_model, issue 34): inference loads a plain
``nn.Module`` with LayoutSystem's weights and forward, and never imports pytorch_lightning.

The import checks run in a fresh interpreter (this test process has Lightning loaded already)."""

from __future__ import annotations

import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from layoutmvs.models.layout_net import LayoutNet
from layoutmvs.models.scale_head import ScaleHead
from layoutmvs.systems import registry
from layoutmvs.systems.checkpoint import (
    LAYOUT_SYSTEM,
    load_checkpoint,
    load_layout_model,
    plan_system,
    read_checkpoint,
    shipped_checkpoint,
    write_checkpoint,
)
from layoutmvs.systems.layout import LayoutSystem
from layoutmvs.systems.layout_model import LayoutModel, LayoutParts, augmented_forward

REPO = Path(__file__).resolve().parents[2]

_PREDICT = """
import sys
import numpy as np
import layoutmvs.systems.layout_predict as p
img = np.random.default_rng(0).integers(0, 256, (512, 1024, 3), dtype=np.uint8)
layout, room_height = p.LayoutPredictor()(img)
assert len(layout.corners) >= 4 and room_height is not None and room_height > 0, (layout, room_height)
tta_layout, _ = p.LayoutPredictor(tta=True)(img)
assert len(tta_layout.corners) >= 4
from layoutmvs.systems.checkpoint import load_layout_model, shipped_checkpoint
try:
    load_layout_model(shipped_checkpoint("mvlayout.safetensors"))
except ValueError as exc:
    assert "is not a LayoutSystem checkpoint" in str(exc), exc
else:
    raise AssertionError("an MVLayoutSystem file loaded as a layout model")
loaded = sorted(m for m in sys.modules if m.split(".")[0] == "pytorch_lightning" or m in (
    "layoutmvs.systems.base", "layoutmvs.systems.layout", "layoutmvs.systems.mvlayout", "torch._dynamo"))
print("LOADED", loaded)
"""


def _python(code: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)


def test_predicting_a_panorama_imports_no_lightning() -> None:
    """The predictor's whole path (import, load, predict, TTA, a refused file): no pytorch_lightning, no
    LightningModule system, and no torch._dynamo (which the meta-device plan of normal_ would import)."""
    res = _python(_PREDICT)
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.strip().splitlines()[-1] == "LOADED []", res.stdout[-2000:]


def test_the_check_sees_lightning_when_a_system_is_built() -> None:
    """The same check in a fresh interpreter does see Lightning once the full system is loaded."""
    code = (
        "import sys\nfrom layoutmvs.systems.checkpoint import load_checkpoint, shipped_checkpoint\n"
        "load_checkpoint(shipped_checkpoint())\nassert 'pytorch_lightning' in sys.modules\n"
    )
    res = _python(code)
    assert res.returncode == 0, res.stderr[-3000:]


@pytest.fixture(scope="module")
def both() -> tuple[LayoutModel, LayoutSystem]:
    light = load_layout_model(shipped_checkpoint())
    full = load_checkpoint(shipped_checkpoint())
    assert isinstance(full, LayoutSystem)
    return light, full


def test_the_light_model_is_the_shipped_system_without_lightning(both: tuple[LayoutModel, LayoutSystem]) -> None:
    light, full = both
    assert type(light) is LayoutModel and isinstance(light, LayoutParts) and isinstance(full, LayoutParts)
    assert not any(c.__module__.startswith("pytorch_lightning") for c in type(light).__mro__)
    assert not light.training and not full.training
    assert list(light.state_dict()) == list(full.state_dict())  # the same keys, in the same order
    for key, value in light.state_dict().items():
        assert torch.equal(value, full.state_dict()[key]) and value.dtype == full.state_dict()[key].dtype, key
    for name in ("corner_weight", "scale_weight", "postprocess_mode", "fixed_camera_height", "checkpoint_meta"):
        assert getattr(light, name) == getattr(full, name), name
    assert isinstance(light.scale_head, ScaleHead) and isinstance(light.net, LayoutNet)


def test_the_light_model_and_the_system_give_the_same_outputs(both: tuple[LayoutModel, LayoutSystem]) -> None:
    light, full = both
    h = int(light.checkpoint_meta["input_height"])
    x = torch.rand(2, 3, h, 2 * h, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        outs = [(m(x), m.predict_step(x), augmented_forward(m, x, flip=True, shifts=1)) for m in (light, full)]
    for a, b in zip(outs[0], outs[1], strict=True):
        assert set(a) == set(b) and {"boundary", "corner", "feature", "room_height"} <= set(a)
        for key in a:
            torch.testing.assert_close(a[key], b[key], rtol=1e-6, atol=1e-6)


def test_what_the_light_model_writes_loads_as_the_system(tmp_path: Path) -> None:
    """A checkpoint of the light model's weights (as adapt writes it) is a LayoutSystem file like the shipped one."""
    tuned = load_layout_model(shipped_checkpoint())
    cfg, meta, _state = read_checkpoint(shipped_checkpoint())
    assert tuned.checkpoint_config == cfg and tuned.checkpoint_meta == meta  # what adapt writes back with
    with torch.no_grad():
        tuned.net.head.bias.add_(0.25)  # a fine-tuned weight
    out = write_checkpoint(tmp_path / "tuned.safetensors", cfg, tuned.state_dict(), meta)
    system = load_checkpoint(out)
    assert isinstance(system, LayoutSystem)
    assert all(torch.equal(v, tuned.state_dict()[k]) for k, v in system.state_dict().items())
    again = load_layout_model(out)
    assert all(torch.equal(v, tuned.state_dict()[k]) for k, v in again.state_dict().items())


def test_the_registry_builds_the_light_class_from_a_system_config() -> None:
    entry = registry.REGISTRY[LAYOUT_SYSTEM]
    assert entry.light == "layoutmvs.systems.layout_model.LayoutModel"
    own = set(list(inspect.signature(LayoutSystem.__init__).parameters)[1:])
    light = set(list(inspect.signature(LayoutModel.__init__).parameters)[1:])
    assert registry.keywords(LAYOUT_SYSTEM) == own == light | entry.training
    cfg = {
        "_target_": LAYOUT_SYSTEM,
        "net": {"_target_": "layoutmvs.models.layout_net.LayoutNet", "channels": [8, 8, 16, 16], "hidden": 16},
        "optimizer": {"_target_": "torch.optim.AdamW", "_partial_": True, "lr": 0.001},
        "scheduler_interval": "step",
        "postprocess": "general",
    }
    model = registry.build(cfg, "f", light=True)
    system = registry.build(cfg, "f")
    assert type(model) is LayoutModel and type(system) is LayoutSystem and model.postprocess_mode == "general"
    assert list(model.state_dict()) == list(system.state_dict())
    assert plan_system(cfg, "f", light=True) == plan_system(cfg, "f")
    # the training keywords are still checked (a registry target, plain data) before the light build
    for key, value, says in [
        ("optimizer", {"_target_": "torch.optim.lr_scheduler.StepLR", "_partial_": True}, "is not allowed here"),
        ("scheduler_monitor", {"a": 1}, "a dict (a node without a registry _target_) is not allowed"),
        ("no_such_keyword", 1, "takes no keyword 'no_such_keyword'"),
    ]:
        with pytest.raises(ValueError, match=re.escape(says)):
            registry.build({**cfg, key: value}, "f", light=True)
    with pytest.raises(ValueError, match="postprocess: expected one of"):
        registry.build({**cfg, "postprocess": "round"}, "f", light=True)


def test_a_file_of_another_system_is_refused_from_its_header(tmp_path: Path) -> None:
    path = shipped_checkpoint("mvlayout.safetensors")
    with pytest.raises(ValueError) as exc:
        load_layout_model(path, what="--ckpt")
    text = str(exc.value)
    assert "\n" not in text and text.startswith(f"--ckpt: {str(path)!r} is not a LayoutSystem checkpoint")
    assert "'layoutmvs.systems.mvlayout.MVLayoutSystem'" in text
    with pytest.raises(FileNotFoundError):
        load_layout_model(tmp_path / "missing.safetensors")
    # a system without a light class is built as it is
    assert type(load_checkpoint(path, light=True)).__name__ == "MVLayoutSystem"
