"""Property-based fuzz tests of the command line's bad-input handling (README "Safety").

The contract, for any mutation of one valid input file (or any option):

* the command succeeds (exit 0; 3 = partial result for ``reconstruct``) or exits 2 with exactly one line on
  stderr (``layoutmvs <command>: error: ...``); never exit 1 (a bug), never a traceback;
* the output folder either does not exist after a failed run or is complete;
* no hidden staging folder (``.<name>.tmp-*``) is left behind;
* the input files are unchanged, byte for byte.

Targets (one ``@given`` test each): ``scene.json``, a ``--layouts`` JSON file, a reconstruction record
(``views/<id>.json`` / ``summary.json``, then ``fuse`` and ``evaluate``), and ``reconstruct``'s options.
Besides random edits, the mutations include the hostile ones of issue 20: a value nested up to 100,000
deep, a hostile id or name (markup, ``x/../p0``, 300 characters, a lone surrogate), two corners of a
polygon or layout swapped (a bow-tie) and a polygon or layout of up to 10,000 corners.
Every fuzzed run uses ``--method mono`` (no image matching: fast).

Profiles: the default run uses ``max_examples=15`` per test, derandomized (reproducible in CI), no example
database (nothing is written to the working tree). ``HYPOTHESIS_PROFILE=long`` selects the "long" profile
(300 examples per test, random). The ``slow`` test (``pytest -m slow tests/test_fuzz.py``) runs the
``scene.json`` and ``--layouts`` targets with 200 examples each (300 under ``HYPOTHESIS_PROFILE=long``).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st
from hypothesis.control import currently_in_test_context

from layoutmvs.cli.main import main

# ---------------------------------------------------------------------------------------------- profiles

settings.register_profile(
    "layoutmvs-fuzz",
    max_examples=15,
    deadline=None,
    derandomize=True,
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
)
settings.register_profile(
    "long",
    parent=settings.get_profile("layoutmvs-fuzz"),
    max_examples=300,
    derandomize=False,
)
_LONG = os.environ.get("HYPOTHESIS_PROFILE", "") == "long"
# Applied per test (not loaded globally), so other test modules keep their settings.
FUZZ = settings(settings.get_profile("long" if _LONG else "layoutmvs-fuzz"))
SLOW = settings(FUZZ, max_examples=max(200, FUZZ.max_examples))

_STAGING = re.compile(r"^\..+\.tmp-")

# ---------------------------------------------------------------------------------------------- the valid inputs


class Valid:
    """The valid scene, layouts and reconstruction shared (read-only) by every example."""

    def __init__(self, base: Path, scene: Any) -> None:
        """``scene``: the session's tiny scene (tests/conftest.py's ``scene_mem``: seed 0, textured 64 x 128)."""
        from layoutmvs.formats.folder import write_scene
        from layoutmvs.formats.layout_io import write_horizonnet_json

        self.root = Path(write_scene(scene, base / "scene"))
        self.layouts = base / "layouts"
        self.layouts.mkdir()
        self.ids = [p.id for p in scene.panoramas]
        for p in scene.panoramas:
            write_horizonnet_json(p.layout, self.layouts / f"{p.id}.json")
        self.pred = base / "pred"
        code, err = run_cli(
            ["reconstruct", str(self.root), "--out", str(self.pred), "--layouts", str(self.layouts)]
            + ["--method", "mono", "--no-progress"]
        )
        assert code == 0, err
        assert (self.pred / "summary.json").is_file()
        self.snapshot = snapshot(base)


@pytest.fixture(scope="module")
def valid(scene_mem: Any) -> Any:
    with tempfile.TemporaryDirectory(prefix="layoutmvs-fuzz-") as d:
        v = Valid(Path(d), scene_mem)
        yield v
        assert snapshot(Path(d)) == v.snapshot, "the shared valid inputs were modified"


# ---------------------------------------------------------------------------------------------- helpers


def run_cli(argv: list[str]) -> tuple[int, str]:
    """``main(argv)`` -> (exit code, stderr); argparse's SystemExit gives its code; warnings are recorded."""
    err, out = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # pytest turns warnings into errors; the CLI does not
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else 2
    if currently_in_test_context():
        for w in caught:
            note(f"warning: {w.category.__name__}: {w.message}")
    return code, err.getvalue()


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def staging_left(folder: Path) -> list[str]:
    return [str(p) for p in folder.rglob("*") if _STAGING.match(p.name)]


def check_run(
    argv: list[str],
    code: int,
    err: str,
    allowed: set[int],
    out: Path | None,
    complete: Callable[[Path], None] | None,
    usage_ok: bool = False,
) -> None:
    """The contract of one command's result."""
    what = f"argv={argv!r}\nexit={code}\nstderr={err!r}"
    note(what)
    assert "Traceback" not in err, what
    assert code in allowed, what
    if code == 2:
        lines = err.splitlines()
        if usage_ok and len(lines) >= 2 and lines[0].startswith("usage: "):  # argparse: usage + one error line
            assert lines[-1].startswith("layoutmvs ") and ": error: " in lines[-1], what
        else:
            assert len(lines) == 1 and lines[0].strip(), what
            assert lines[0].startswith("layoutmvs "), what
    if out is not None:
        if code in (0, 3):
            assert (out / "summary.json").is_file(), what
            if complete is not None:
                complete(out)
        else:
            assert not out.exists(), f"{what}\na failed run left {out}: {sorted(os.listdir(out))}"
        assert not list(out.parent.glob(f".{out.name}.tmp-*")), what


def reconstruction_complete(out: Path) -> None:
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    for p in summary["panoramas"]:
        assert (out / "views" / f"{p['id']}.json").is_file(), p
        assert (out / "views" / f"{p['id']}.layout_depth.png").is_file(), p


def fusion_complete(out: Path) -> None:
    assert (out / "scene_layout.json").is_file()


def reconstruct_argv(root: Path, out: Path, layouts: Path, *extra: str) -> list[str]:
    return ["reconstruct", str(root), "--out", str(out), "--layouts", str(layouts), "--method", "mono",
            "--no-progress", *extra]  # fmt: skip


# ---------------------------------------------------------------------------------------------- mutations

_FLOATS = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.floats(min_value=-2.0, max_value=3.0),  # e.g. uv just outside [0, 1]
    st.sampled_from([0.0, -0.0, 1.0, -1.0, 0.5, 1e-300, 1e308, -1e308, 2.5e-324]),
)
_LEAVES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    _FLOATS,
    st.text(max_size=12),
    st.sampled_from(["", "p0", "nan", "rgb/p0.png", "../scene.json", "/", "wall", "world"]),
)
JSON_VALUES = st.recursive(
    _LEAVES,
    lambda children: st.one_of(
        st.lists(children, max_size=5),
        st.lists(_FLOATS, min_size=0, max_size=5),  # wrong-length number lists
        st.dictionaries(st.text(max_size=6), children, max_size=4),
    ),
    max_leaves=10,
)
# Python's json module reads (and writes) NaN / Infinity: a file can hold them.
_NON_FINITE = st.sampled_from([float("nan"), float("inf"), float("-inf")])

KINDS = ["delete", "replace", "replace", "insert", "non_finite", "truncate", "flip", "bytes"]
# Hostile mutations (issue 20): deep nesting, hostile ids / names, self-intersecting polygons, many corners.
KINDS += ["deep", "hostile", "bowtie", "many"]
HOSTILE_STRINGS = st.sampled_from(
    ["<img src=x onerror=alert(1)>", "x/../p0", "..", ".", "p0/", "/etc/passwd", "P0", "p1", "p 0", "p0\n",
     "a" * 300, "$\\frac{$", "a|b\n`c`", "<script>alert(1)</script>", "\x00", "\ud800", "é"]
)  # fmt: skip


def _point_lists(doc: Any) -> list[tuple]:
    """Paths of the lists of >= 3 ``[x, y]`` number pairs in ``doc`` (polygons, layouts' ``uv``)."""

    def pair(p: Any) -> bool:
        return isinstance(p, list) and len(p) == 2 and all(isinstance(c, int | float) for c in p)

    return [p for p in _paths(doc) if isinstance(v := _get(doc, p), list) and len(v) >= 3 and all(map(pair, v))]


def _many_points(path: tuple, n: int) -> list[list[float]]:
    """``n`` corners: a layout's ceiling / floor pairs under ``uv``, else a circle (a simple polygon)."""
    import math

    if path and path[-1] == "uv":
        return [[(k + 0.5) / n, v] for k in range(n) for v in (0.3, 0.7)]
    return [[1.5 + math.cos(2 * math.pi * k / n), 1.0 + math.sin(2 * math.pi * k / n)] for k in range(n)]


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, prefix + (i,))
    return out


def _get(doc: Any, path: tuple) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def mutate(data: st.DataObject, raw: bytes, label: str) -> bytes:
    """One random mutation of a JSON file's bytes (of its parsed value, or of the text, or random bytes)."""
    kind = data.draw(st.sampled_from(KINDS), label=f"{label}: mutation")
    text = raw.decode("utf-8")
    if kind == "truncate":
        cut = data.draw(st.integers(0, max(len(text) - 1, 0)), label=f"{label}: cut at")
        return text[:cut].encode("utf-8")
    if kind == "flip":
        pos = data.draw(st.integers(0, len(raw) - 1), label=f"{label}: byte at")
        byte = data.draw(st.integers(0, 255), label=f"{label}: new byte")
        return raw[:pos] + bytes([byte]) + raw[pos + 1 :]
    if kind == "bytes":
        return data.draw(st.binary(max_size=300), label=f"{label}: bytes")
    doc = json.loads(text)
    paths = _paths(doc)
    if kind == "deep":  # a value nested far deeper than any format needs (RecursionError before issue 20)
        path = data.draw(st.sampled_from(paths), label=f"{label}: deepen")
        depth = data.draw(st.sampled_from([65, 1000, 100_000]), label=f"{label}: depth")
        if not path:
            return ("[" * depth + "]" * depth).encode("utf-8")
        _get(doc, path[:-1])[path[-1]] = "@@deep@@"
        return json.dumps(doc).replace('"@@deep@@"', "[" * depth + "]" * depth).encode("utf-8")
    if kind == "hostile":  # an id, name or path that is markup, a path escape, too long, or not text
        strings = [p for p in paths if isinstance(_get(doc, p), str)] or paths
        path = data.draw(st.sampled_from(strings), label=f"{label}: hostile at")
        value = data.draw(HOSTILE_STRINGS, label=f"{label}: hostile value")
        if not path:
            return json.dumps(value).encode("utf-8")
        _get(doc, path[:-1])[path[-1]] = value
        return json.dumps(doc, indent=2).encode("utf-8")
    if kind in ("bowtie", "many"):
        lists = _point_lists(doc)
        if lists:
            path = data.draw(st.sampled_from(lists), label=f"{label}: {kind} at")
            target = _get(doc, path)
            if kind == "bowtie":  # swap two corners: a convex polygon crosses itself
                i = data.draw(st.integers(0, len(target) - 2), label=f"{label}: swap at")
                target[i], target[i + 1] = target[i + 1], target[i]
            else:
                n = data.draw(st.sampled_from([257, 1000, 10_000]), label=f"{label}: corners")
                _get(doc, path[:-1])[path[-1]] = _many_points(path, n)
            return json.dumps(doc, indent=2).encode("utf-8")
        kind = "replace"
    if kind == "delete":
        path = data.draw(st.sampled_from(paths[1:]), label=f"{label}: delete")
        del _get(doc, path[:-1])[path[-1]]
    elif kind == "insert":
        containers = [p for p in paths if isinstance(_get(doc, p), dict | list)]
        path = data.draw(st.sampled_from(containers), label=f"{label}: insert into")
        value = data.draw(JSON_VALUES, label=f"{label}: value")
        target = _get(doc, path)
        if isinstance(target, list):
            target.insert(data.draw(st.integers(0, len(target)), label=f"{label}: index"), value)
        else:
            target[data.draw(st.text(max_size=8), label=f"{label}: key")] = value
    else:  # replace / non_finite
        strategy = _NON_FINITE if kind == "non_finite" else JSON_VALUES
        path = data.draw(st.sampled_from(paths), label=f"{label}: replace")
        value = data.draw(strategy, label=f"{label}: value")
        if not path:
            doc = value
        else:
            _get(doc, path[:-1])[path[-1]] = value
    return json.dumps(doc, indent=2).encode("utf-8")


# ---------------------------------------------------------------------------------------------- targets


def _fuzz_reconstruct_input(valid: Valid, data: st.DataObject, which: str) -> None:
    """Mutate one input file of reconstruct (``which``: "scene" -> scene.json, "layout" -> a layout file), run it."""
    with tempfile.TemporaryDirectory(prefix="fuzz-") as d:
        tmp = Path(d)
        root, layouts = tmp / "scene", tmp / "layouts"
        shutil.copytree(valid.root, root)
        shutil.copytree(valid.layouts, layouts)
        if which == "scene":
            f, label = root / "scene.json", "scene.json"
        else:
            pid = data.draw(st.sampled_from(valid.ids), label="layout of")
            f, label = layouts / f"{pid}.json", f"layouts/{pid}.json"
        f.write_bytes(mutate(data, f.read_bytes(), label))
        before = snapshot(tmp)
        out = tmp / "out"
        argv = reconstruct_argv(root, out, layouts)
        code, err = run_cli(argv)
        check_run(argv, code, err, {0, 2, 3}, out, reconstruction_complete)
        after = snapshot(tmp)
        assert {k: v for k, v in after.items() if not k.startswith("out/")} == before, "inputs changed"
        assert not staging_left(tmp)


def fuzz_scene_json(valid: Valid, data: st.DataObject) -> None:
    _fuzz_reconstruct_input(valid, data, "scene")


def fuzz_layout_json(valid: Valid, data: st.DataObject) -> None:
    _fuzz_reconstruct_input(valid, data, "layout")


def fuzz_record_json(valid: Valid, data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory(prefix="fuzz-") as d:
        tmp = Path(d)
        pred = tmp / "pred"
        shutil.copytree(valid.pred, pred)
        name = data.draw(st.sampled_from(["summary.json"] + [f"views/{i}.json" for i in valid.ids]), label="record")
        f = pred / name
        f.write_bytes(mutate(data, f.read_bytes(), name))
        before = snapshot(tmp)
        fused = tmp / "fused"
        argv = ["fuse", str(pred), "--out", str(fused)]
        code, err = run_cli(argv)
        check_run(argv, code, err, {0, 2}, fused, fusion_complete)
        argv = ["evaluate", str(pred), str(valid.root)]
        code, err = run_cli(argv)
        check_run(argv, code, err, {0, 2}, None, None)
        after = snapshot(tmp)
        assert {k: v for k, v in after.items() if not k.startswith("fused/")} == before, "inputs changed"
        assert not staging_left(tmp)


_KEYS = st.one_of(
    st.sampled_from(
        ["camera_height", "height", "nope", "", "num_hypotheses", "camera-height", " camera_height", "1x", "a.b",
         "seed", "sources", "strict", "overwrite", "method", "progress", "scene_dir", "out_dir", "layouts_dir"]
    ),
    st.text(max_size=8),
)  # fmt: skip
_VALUES = st.one_of(
    st.text(max_size=12),
    JSON_VALUES.map(json.dumps),
    st.sampled_from(["1.6", "0", "-1", "1e308", "1e999", "NaN", "Infinity", "-Infinity", "[1.6]", '"1.6"', "true",
                     "null", "{}", ""]),
)  # fmt: skip
_INTS = st.one_of(st.integers(-10, 10), st.integers(-(2**70), 2**70))


def fuzz_options(valid: Valid, data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory(prefix="fuzz-") as d:
        tmp = Path(d)
        extra: list[str] = []
        for key, value in data.draw(st.lists(st.tuples(_KEYS, _VALUES), max_size=3), label="-o KEY=VALUE"):
            extra += ["-o", f"{key}={value}"]
        sources = data.draw(st.none() | _INTS, label="--sources")
        if sources is not None:
            extra += ["--sources", str(sources)]
        seed = data.draw(st.none() | _INTS, label="--seed")
        if seed is not None:
            extra += ["--seed", str(seed)]
        out = tmp / "out"
        argv = reconstruct_argv(valid.root, out, valid.layouts, *extra)
        code, err = run_cli(argv)
        check_run(argv, code, err, {0, 2}, out, reconstruction_complete, usage_ok=True)
        assert not staging_left(tmp)
        assert not staging_left(valid.root.parent)


# ---------------------------------------------------------------------------------------------- tests


@FUZZ
@given(data=st.data())
def test_fuzz_scene_json(valid: Valid, data: st.DataObject) -> None:
    fuzz_scene_json(valid, data)


@FUZZ
@given(data=st.data())
def test_fuzz_layout_json(valid: Valid, data: st.DataObject) -> None:
    fuzz_layout_json(valid, data)


@FUZZ
@given(data=st.data())
def test_fuzz_reconstruction_records(valid: Valid, data: st.DataObject) -> None:
    fuzz_record_json(valid, data)


@FUZZ
@given(data=st.data())
def test_fuzz_reconstruct_options(valid: Valid, data: st.DataObject) -> None:
    fuzz_options(valid, data)


@pytest.mark.slow
def test_fuzz_inputs_long(valid: Valid) -> None:
    """``scene.json`` and ``--layouts`` targets with 200 examples each (``pytest -m slow``)."""
    for target in (fuzz_scene_json, fuzz_layout_json):

        @SLOW
        @given(data=st.data())
        def run(data: st.DataObject) -> None:
            target(valid, data)  # noqa: B023 (called at once, in this iteration)

        run()
