"""scene.json's storey truth (walls, openings): round trip, older scenes, one error per broken rule."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from layoutmvs.formats.folder import SceneFormatError, read_scene, write_scene
from layoutmvs.formats.scene import Opening, Panorama, Room, Scene, Wall

H, W = 32, 64


def _pose(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


def _storey() -> Scene:
    rng = np.random.default_rng(0)
    a = Room("r0", 0.0, 2.6, np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]]))
    b = Room("r1", 0.0, 2.6, np.array([[3.2, 0.0], [6.0, 0.0], [6.0, 3.0], [3.2, 3.0]]))
    panos = [
        Panorama("p0", _pose(1.5, 1.5, 1.4), "r0", image=rng.integers(0, 256, (H, W, 3), dtype=np.uint8)),
        Panorama("p1", _pose(4.5, 1.5, 1.4), "r1", image=rng.integers(0, 256, (H, W, 3), dtype=np.uint8)),
    ]
    walls = [
        Wall(["r0", "r1"], [[3.1, 0.0], [3.1, 3.0]], 0.2, id="W1"),
        Wall(["r0"], [[-0.1, 0.0], [-0.1, 3.0]], 0.2, id="W2"),
    ]
    openings = [Opening(["r0", "r1"], [3.1, 1.2], 0.9, "door", id="O1", wall="W1")]
    return Scene("storey", panos, [a, b], {"source": "test"}, walls=walls, openings=openings)


def test_round_trip(tmp_path: Path) -> None:
    s = _storey()
    root = write_scene(s, tmp_path / "s")
    back = read_scene(root)
    assert len(back.walls) == 2 and len(back.openings) == 1
    for w, v in zip(s.walls, back.walls, strict=True):
        assert (w.id, w.rooms, w.thickness) == (v.id, v.rooms, v.thickness)
        np.testing.assert_array_equal(w.line, v.line)
    o, q = s.openings[0], back.openings[0]
    assert (o.id, o.wall, o.rooms, o.width, o.kind) == (q.id, q.wall, q.rooms, q.width, q.kind)
    np.testing.assert_array_equal(o.center, q.center)
    again = write_scene(back, tmp_path / "t")
    assert (root / "scene.json").read_bytes() == (again / "scene.json").read_bytes()


def test_older_scenes_have_neither(tmp_path: Path) -> None:
    s = _storey()
    s.walls, s.openings = [], []
    root = write_scene(s, tmp_path / "s")
    data = json.loads((root / "scene.json").read_text())
    assert "walls" not in data and "openings" not in data
    back = read_scene(root)
    assert back.walls == [] and back.openings == []


_DROP = object()


def _set(path: list[Any], value: Any):
    def edit(d: dict[str, Any]) -> None:
        obj = d
        for k in path[:-1]:
            obj = obj[k]
        if value is _DROP:
            del obj[path[-1]]
        else:
            obj[path[-1]] = value

    return edit


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_set(["walls"], {"a": 1}), "scene.json: walls: expected a list"),
        (_set(["walls", 0], 3), "scene.json: walls[0]: expected an object"),
        (_set(["walls", 1, "thickness"], _DROP), "scene.json: walls[1]: missing key 'thickness'"),
        (_set(["walls", 1, "thickness"], 0.0), "scene.json: walls[1].thickness: 0 must be > 0"),
        (_set(["walls", 0, "thickness"], 7), "scene.json: walls[0].thickness: 7 must be > 0 and <= 1"),
        (_set(["walls", 0, "thickness"], "0.2"), "scene.json: walls[0].thickness: expected a finite number"),
        (_set(["walls", 0, "thickness"], True), "scene.json: walls[0].thickness: expected a finite number"),
        (_set(["walls", 0, "rooms"], ["r0", "r9"]), "scene.json: walls[0].rooms: unknown room 'r9'"),
        (_set(["walls", 0, "rooms"], ["r0", "r0"]), "scene.json: walls[0].rooms: the room ids must differ"),
        (_set(["walls", 0, "rooms"], []), "scene.json: walls[0].rooms: expected a list of 1 or 2 room id"),
        (_set(["walls", 0, "line"], [[0, 0], [0, 0]]), "scene.json: walls[0].line: the two points must differ"),
        (_set(["walls", 0, "line"], [[0, 0]]), "scene.json: walls[0].line: expected 2 points"),
        (_set(["walls", 0, "line"], [[0, 0], [2e6, 0]]), "scene.json: walls[0].line: a coordinate is beyond"),
        (_set(["walls", 1, "id"], "W1"), "scene.json: walls[1].id: duplicate id 'W1'"),
        (_set(["openings", 0, "kind"], "window"), "scene.json: openings[0].kind: expected one of door, passage"),
        (_set(["openings", 0, "width"], -1), "scene.json: openings[0].width: -1 must be > 0"),
        (_set(["openings", 0, "rooms"], ["r0"]), "scene.json: openings[0].rooms: expected a list of 2 room id"),
        (_set(["openings", 0, "center"], [1, "x"]), "scene.json: openings[0].center: expected [x, y]"),
        (_set(["openings", 0, "center"], [1, [2]]), "scene.json: openings[0].center: expected [x, y]"),
        (_set(["openings", 0, "wall"], "W7"), "scene.json: openings[0].wall: unknown wall 'W7'"),
        (_set(["openings", 0, "wall"], "W2"), "scene.json: openings[0].wall: wall 'W2' is not between rooms"),
    ],
)
def test_broken_rules_are_one_error(tmp_path: Path, edit, message: str) -> None:
    root = write_scene(_storey(), tmp_path / "s")
    data = json.loads((root / "scene.json").read_text())
    edit(data)
    (root / "scene.json").write_text(json.dumps(data))
    with pytest.raises(SceneFormatError) as e:
        read_scene(root, load_images=False)
    assert str(e.value).startswith(message), str(e.value)
    assert "\n" not in str(e.value)


def test_write_checks_the_truth_too(tmp_path: Path) -> None:
    s = _storey()
    s.openings[0].kind = "hatch"
    with pytest.raises(SceneFormatError, match=r"scene.json: openings\[0\].kind"):
        write_scene(s, tmp_path / "s")
    assert not (tmp_path / "s").exists()
