"""The call path of ``reconstruct``: how often it changes module, comes back to one and climbs a layer.

Usage (from the repository root; about half a minute on one core)::

    PYTHONPATH=$PWD .venv/bin/python scripts/call_path.py [--method photometric] [--depth N] [--path]
        [--stage-path STAGE]

It generates a small synthetic scene (seed 0, scene 0 of ``GeneratorConfig(preset="textured", height=64,
views_min=3, views_max=3)``: three panoramas of one room, 64 x 128; the tiny scene of tests/conftest.py),
writes it and its true 2D layouts (``layouts_dir``, so that no layout network runs) to a temporary folder, and
runs :func:`layoutmvs.pipeline.reconstruct.reconstruct_scene` (what ``lm.reconstruct`` and ``layoutmvs
reconstruct`` call; the floor consensus and the room solve on, their defaults) under :func:`sys.setprofile`.
From the call of ``reconstruct_scene`` to its return (the written records) it keeps every Python call whose
code lives in ``layoutmvs/`` (imports excluded: module bodies and what they run) and prints JSON:

* ``stops``: the kept calls with consecutive calls in the same file collapsed into one stop (the path is the
  sequence of the callees' files);
* ``files``: the distinct files on the path;
* ``returns``: stops in a file that an earlier stop was already in (the path comes back to a file it had left);
* ``climbs``: stops whose file is in a higher layer than the previous stop's, the layers being the order of
  ``[tool.importlinter]``'s ``layers`` contract in pyproject.toml (``cli`` highest; modules of one layer,
  ``:`` or ``|``, are level); a call runs down or level, so a climb is the path coming back up to a caller's
  layer after a call into a lower one returned;
* ``callbacks``: calls into a file that has a frame on the stack other than the caller's own file, i.e. a
  module calling back into a module that (indirectly) called it -- the ping-pong between modules;
* ``stages``: the same figures per direct callee of ``reconstruct_scene`` (``calls``: how many times it was
  called; the figures are summed over its calls, ``files`` is their union), ``entries``: per file, the
  stops in it (a stop after a call into a lower module returned counts), and ``entered``: per file, the calls
  into it from another file (a stage entered once per call has ``entered == calls`` for its module), both
  summed over the stage's calls.

``by_depth`` gives the whole path's figures keeping only the calls at most 1, 2, 3 and 4 layoutmvs frames
below ``reconstruct_scene`` (1: its own calls): the call tree read that many levels deep. ``--depth N`` applies
that to every figure above; ``--path`` adds the stops themselves (file, layer height), ``--stage-path STAGE``
those of the first call of one stage (e.g. ``record_view``). The figures count the
calls of one run, so the loops count (each view's record is one pass through the record builder); they do not
depend on timing.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def layer_heights(pyproject: Path) -> dict[str, int]:
    """``{module: height}`` of the importlinter ``layers`` contract (0 the bottom layer)."""
    data = tomllib.loads(pyproject.read_text())
    (contract,) = [c for c in data["tool"]["importlinter"]["contracts"] if c["type"] == "layers"]
    layers = contract["layers"]
    out = {}
    for k, layer in enumerate(layers):
        for name in layer.replace("|", ":").split(":"):
            out[name.strip()] = len(layers) - 1 - k
    return out


class Tracer:
    """Records the layoutmvs calls made inside one function's frame (``target``: its code object)."""

    def __init__(self, package: Path, target: Any) -> None:
        self.package = str(package.parent) + "/"
        self.target = target
        self.frame: FrameType | None = None
        self.calls: list[Call] = []

    def _file(self, frame: FrameType) -> str | None:
        f = frame.f_code.co_filename
        return f[len(self.package) :] if f.startswith(self.package + "layoutmvs/") else None

    def __call__(self, frame: FrameType, event: str, arg: Any) -> None:
        if event == "call":
            if self.frame is None:
                if frame.f_code is self.target:
                    self.frame = frame
                    self.calls.append(Call(self._file(frame) or "?", "", True, False, 0, ""))
                return
            name = self._file(frame)
            if name is None or frame.f_code.co_name == "<module>":
                return
            chain: list[tuple[str, str]] = []  # the layoutmvs frames between the call and the target, inner first
            f: FrameType | None = frame.f_back
            while f is not None and f is not self.frame:
                if f.f_code.co_name == "<module>":
                    return  # an import (a class body run by a module's code)
                here = self._file(f)
                if here is not None:
                    chain.append((here, f.f_code.co_qualname))
                f = f.f_back
            if f is None:
                return  # not below the target (another thread)
            top = self._file(self.frame)
            stage = chain[-1][1] if chain else frame.f_code.co_qualname
            caller = chain[0][0] if chain else top
            above = {file for file, _ in chain[1:]} | ({top} if chain else set())
            self.calls.append(Call(name, stage, not chain, name != caller and name in above, len(chain) + 1, caller))
        elif event == "return" and frame is self.frame:
            self.frame = None


@dataclass
class Call:
    file: str  # the callee's file, relative to the repository
    stage: str  # the direct callee of the target this call is under (its qualified name; "" the target)
    starts: bool  # a direct call of the target (a new call of ``stage``)
    callback: bool  # into a file with a frame further up the stack than the caller's
    depth: int  # layoutmvs frames from the target (1: a direct call of it)
    caller: str  # the file of the nearest layoutmvs frame that called it


def figures(calls: Sequence[Call], heights: dict[str, int]) -> dict[str, Any]:
    """``stops``, ``files``, ``returns``, ``climbs``, ``callbacks`` and the stops of one path."""

    def height(file: str) -> int:
        parts = file.removesuffix(".py").split("/")
        for n in (2, 1):
            name = ".".join(parts[:n])
            if name in heights:
                return heights[name]
        return max(heights.values()) + 1  # layoutmvs/__init__.py: above every layer

    stops: list[str] = []
    for c in calls:
        if not stops or stops[-1] != c.file:
            stops.append(c.file)
    seen: set[str] = set()
    returns = climbs = 0
    for k, s in enumerate(stops):
        returns += s in seen
        seen.add(s)
        climbs += k > 0 and height(s) > height(stops[k - 1])
    return {
        "stops": len(stops),
        "files": len(seen),
        "returns": returns,
        "climbs": climbs,
        "callbacks": sum(c.callback for c in calls),
        "path": [[s, height(s)] for s in stops],
    }


def stage_figures(calls: Sequence[Call], heights: dict[str, int]) -> dict[str, Any]:
    """Per stage (direct callee of the target): its calls' figures, summed; ``entries`` per file."""
    runs: list[list[Call]] = []
    for c in calls[1:]:
        if c.starts or not runs:
            runs.append([])
        runs[-1].append(c)
    out: dict[str, dict[str, Any]] = {}
    for run in runs:
        fig = figures(run, heights)
        keys = ("stops", "returns", "climbs", "callbacks")
        entry = out.setdefault(
            run[0].stage, {"calls": 0, **dict.fromkeys(keys, 0), "files": set(), "entries": {}, "entered": {}}
        )
        entry["calls"] += 1
        for k in keys:
            entry[k] += fig[k]
        entry["files"] |= {p[0] for p in fig["path"]}
        for file, _ in fig["path"]:
            entry["entries"][file] = entry["entries"].get(file, 0) + 1
        for c in run:
            if c.caller != c.file:
                entry["entered"][c.file] = entry["entered"].get(c.file, 0) + 1
    for entry in out.values():
        entry["files"] = len(entry["files"])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--method", default="photometric")
    parser.add_argument("--path", action="store_true", help="print the stops too")
    parser.add_argument("--stage-path", default=None, help="print the stops of this stage's first call")
    parser.add_argument(
        "--depth", type=int, default=None, help="keep the calls at most this deep (1: reconstruct_scene's)"
    )
    args = parser.parse_args(argv)

    from layoutmvs.formats.folder import write_scene
    from layoutmvs.formats.layout_io import write_horizonnet_json
    from layoutmvs.pipeline import reconstruct
    from layoutmvs.pipeline.config import ReconstructConfig
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

    heights = layer_heights(ROOT / "pyproject.toml")
    with tempfile.TemporaryDirectory() as tmp:
        scene = generate_scene(0, 0, GeneratorConfig(preset="textured", height=64, views_min=3, views_max=3))
        layouts = Path(tmp) / "layouts"
        layouts.mkdir()
        for p in scene.panoramas:
            write_horizonnet_json(p.layout, layouts / f"{p.id}.json")
        scene_dir = write_scene(scene, Path(tmp) / "scene")
        config = ReconstructConfig(method=args.method, layouts_dir=str(layouts))
        tracer = Tracer(Path(reconstruct.__file__).resolve().parents[1], reconstruct.reconstruct_scene.__code__)
        sys.setprofile(tracer)
        try:
            reconstruct.reconstruct_scene(scene_dir, Path(tmp) / "out", config, progress=False)
        finally:
            sys.setprofile(None)
    calls = [c for c in tracer.calls if args.depth is None or c.depth <= args.depth]
    whole = figures(calls, heights)
    path = whole.pop("path")
    out: dict[str, Any] = {
        "method": args.method,
        "scene": "synthetic textured, height 64, 3 views, seed 0 (true layouts)",
        **whole,
        "depth": args.depth,
        "by_depth": {
            str(n): {k: v for k, v in figures([c for c in calls if c.depth <= n], heights).items() if k != "path"}
            for n in (1, 2, 3, 4)
        },
        "stages": stage_figures(calls, heights),
    }
    if args.path:
        out["path"] = path
    if args.stage_path:
        k = next(k for k, c in enumerate(calls) if c.starts and c.stage == args.stage_path)
        end = next((j for j in range(k + 1, len(calls)) if calls[j].starts), len(calls))
        out["stage_path"] = figures(calls[k:end], heights)["path"]
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
