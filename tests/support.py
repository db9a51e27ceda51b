"""Helpers shared by test folders (``tests`` is on pytest's ``pythonpath``): the real ZInD pair's pose file and
an independent polygon area."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

#: ../shared/fixtures/real beside the checkout (absent on a clean clone: tests skip).
SHARED_REAL = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "real"
#: The two ZInD panoramas of one home (CC BY-NC-ND 4.0, never copied into the repository).
PAIR_DIR = SHARED_REAL / "zind_pair_1050"

#: The pair's pose file (README, "Real captures"): ZInD's (x, y) swapped into this project's frame, in
#: camera heights; tests/data/test_importers.py derives it from pair.json.
PAIR_POSES: dict[str, Any] = {
    "units": "camera-heights",
    "panoramas": [
        {"image": "floor_01_partial_room_08_pano_18.jpg", "x": 0.0, "y": 0.0, "z": 1.0, "yaw_deg": 0.0},
        {"image": "floor_01_partial_room_05_pano_12.jpg", "x": 3.5898, "y": -0.0316, "z": 1.0, "yaw_deg": -0.505},
    ],
}


def tiny_config(**changes: Any) -> Any:
    """The generator config of the tiny scene (tests/conftest.py's ``scene_mem``): textured, 64 x 128, 3 views;
    ``changes`` replace fields (e.g. ``supersample=1``)."""
    from layoutmvs.synthetic.generate import GeneratorConfig

    return GeneratorConfig(**{"preset": "textured", "height": 64, "views_min": 3, "views_max": 3, **changes})


#: The small training network and data of the training tests (``layoutmvs train`` overrides).
TRAIN_SMALL = [
    "data.height=64",
    "data.num_workers=0",
    "data.batch_size=2",
    "model.net.channels=[8,8,16,16]",
    "model.net.hidden=16",
    "model.net.sequence=conv",
    "trainer.log_every_n_steps=1",
]


def write_pair_poses(path: Path) -> Path:
    """:data:`PAIR_POSES` as a JSON file at ``path``."""
    path.write_text(json.dumps(PAIR_POSES))
    return path


def shoelace_area(poly: Any) -> float:
    """The area of a simple polygon ``(N, 2)`` by the shoelace formula (independent of shapely)."""
    p = np.asarray(poly, dtype=np.float64)
    return 0.5 * abs(float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1))))


#: The type of tests/conftest.py's session fixture ``mono_fused``: ``(seed, *fuse_args) -> (scene, rec, fused)``.
MonoFused = Callable[..., tuple[Path, Path, Path]]


def mono_fused_scene(root: Path, seed: int, *fuse_args: str) -> tuple[Path, Path, Path]:
    """``(scene, reconstruction, fused)`` folders under ``root``: one generated room of 3 panoramas at 64 x 128,
    reconstructed with ``mono`` on its true 2D layouts and fused (``fuse_args``: more ``fuse`` options)."""
    from layoutmvs.cli.main import main

    argv = ["generate", "--out", str(root / "gen"), "--scenes", "1", "--height", "64", "--seed", str(seed)]
    assert main([*argv, "--views-min", "3", "--views-max", "3", "--no-progress"]) == 0
    scene, rec, fused = root / "gen" / "scene_00000", root / "rec", root / "fused"
    argv = ["reconstruct", str(scene), "--out", str(rec), "--method", "mono", "--layouts", str(scene / "layout")]
    assert main([*argv, "-q"]) == 0
    assert main(["fuse", str(rec), "--out", str(fused), *fuse_args]) == 0
    return scene, rec, fused


def assert_json_close(actual: Any, expected: Any, rel: float = 1e-9, abs_tol: float = 1e-12, where: str = "") -> None:
    """Assert two JSON-like trees are equal, floats within ``rel`` (relative) or ``abs_tol`` (absolute, for values
    near zero); keys, strings, booleans, ``None``, lengths and integers stay exact. A golden file written on one
    machine is compared on another, whose CPU or BLAS sums in another order (the last bits differ)."""
    at = where or "<root>"
    if isinstance(expected, dict):
        assert isinstance(actual, dict), f"{at}: {type(actual).__name__} where a dict was expected"
        assert sorted(actual) == sorted(expected), f"{at}: keys {sorted(actual)} != {sorted(expected)}"
        for k in expected:
            assert_json_close(actual[k], expected[k], rel, abs_tol, f"{where}.{k}")
    elif isinstance(expected, (list, tuple)):
        assert isinstance(actual, (list, tuple)), f"{at}: {type(actual).__name__} where a list was expected"
        assert len(actual) == len(expected), f"{at}: length {len(actual)} != {len(expected)}"
        for i, (a, e) in enumerate(zip(actual, expected, strict=True)):
            assert_json_close(a, e, rel, abs_tol, f"{where}[{i}]")
    elif isinstance(expected, float) and not isinstance(actual, bool) and isinstance(actual, (int, float)):
        tol = max(rel * max(abs(actual), abs(expected)), abs_tol)
        assert abs(actual - expected) <= tol, f"{at}: {actual!r} != {expected!r} (tolerance {tol:.3g})"
    else:
        assert type(actual) is type(expected) and actual == expected, f"{at}: {actual!r} != {expected!r}"
