"""scripts/call_path.py's figures on a hand-made path (the traced run itself takes half a minute: not run here)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("call_path", ROOT / "scripts" / "call_path.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["call_path"] = mod  # its dataclass looks its module up while the module runs
    try:
        spec.loader.exec_module(mod)
    finally:
        del sys.modules["call_path"]
    return mod


def test_the_layers_follow_the_importlinter_contract() -> None:
    h = _script().layer_heights(ROOT / "pyproject.toml")
    assert h["layoutmvs.cli"] > h["layoutmvs.pipeline"] > h["layoutmvs.methods"] > h["layoutmvs.layout"]
    assert h["layoutmvs.fusion"] == h["layoutmvs.eval"] and h["layoutmvs.geometry"] == 0


def test_stops_returns_climbs_and_entries() -> None:
    cp = _script()
    h = cp.layer_heights(ROOT / "pyproject.toml")
    rec, rb, lift, rt = (
        "layoutmvs/pipeline/reconstruct.py",
        "layoutmvs/methods/record_builder.py",
        "layoutmvs/layout/lift.py",
        "layoutmvs/formats/record_types.py",
    )
    calls = [
        cp.Call(rec, "", True, False, 0, ""),
        cp.Call(rb, "record_view", True, False, 1, rec),
        cp.Call(rb, "record_view", False, False, 2, rb),  # same file: one stop
        cp.Call(lift, "record_view", False, False, 2, rb),
        cp.Call(rb, "record_view", False, False, 2, rb),  # back in the builder: a return and a climb
        cp.Call(rt, "record_view", False, False, 2, rb),  # formats is below methods: no climb
        cp.Call(rec, "write", True, True, 1, rec),
    ]
    fig = cp.figures(calls, h)
    assert [p[0] for p in fig["path"]] == [rec, rb, lift, rb, rt, rec]
    assert fig["stops"] == 6 and fig["files"] == 4 and fig["returns"] == 2
    assert fig["climbs"] == 2 and fig["callbacks"] == 1  # lift -> builder, formats -> pipeline
    stages = cp.stage_figures(calls, h)
    assert stages["record_view"]["calls"] == 1 and stages["record_view"]["entered"] == {rb: 1, lift: 1, rt: 1}
    assert stages["record_view"]["entries"] == {rb: 2, lift: 1, rt: 1} and stages["write"]["stops"] == 1
