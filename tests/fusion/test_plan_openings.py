"""``layoutmvs.fusion.plan_openings``: openings seen in the panoramas (and how the plan joins them with the floor
crossings; the storey's pooled wall thickness), on a three-room storey rendered by
``generate --storey``'s renderer where the truth is known.

``A`` (0..4 x 0..3) and ``B`` (4.15..8 x 0..3) share a 0.15 m wall at x = 4.075 with a 0.9 m door (y 1.05..1.95,
2 m high, a lintel above); ``C`` (0..8 x 3.15..6) lies behind a 0.15 m wall at y = 3.075: solid along ``A``, a
1.6 m passage (x 5.2..6.8, full height) along ``B``. Two panoramas per room, 128 px high, textured.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from shapely.geometry import Polygon

from layoutmvs.formats.plan import PlanSettings
from layoutmvs.fusion.plan import _joined
from layoutmvs.fusion.plan_openings import (
    PhotoInterval,
    ViewImage,
    ViewsEvidence,
    WallPhoto,
    _Sampler,
    photometric_openings,
)
from layoutmvs.fusion.plan_partition import Room, SharedWall, pool_thickness
from layoutmvs.geometry import yaw_pose
from layoutmvs.synthetic.generate import random_look
from layoutmvs.synthetic.rooms import SyntheticRoom
from layoutmvs.synthetic.storey import Storey, StoreyOpening, StoreyRoom, StoreyWall
from layoutmvs.synthetic.storey_render import render_storey_view, storey_geometry

H = 128
FLOOR, CEIL, T = 0.0, 2.6, 0.15
DOOR = (1.05, 1.95)  # y along the A|B wall
PASSAGE = (5.2, 6.8)  # x along the B|C wall
CAMS = {
    "a1": ("A", (1.2, 1.0)),
    "a2": ("A", (2.8, 2.2)),
    "b1": ("B", (5.5, 1.6)),
    "b2": ("B", (7.0, 1.0)),
    "c1": ("C", (2.0, 4.6)),
    "c2": ("C", (6.5, 5.0)),
}


def _box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


ROOMS = {"A": _box(0, 0, 4, 3), "B": _box(4.15, 0, 8, 3), "C": _box(0, 3.15, 8, 6)}


def _storey(door: str = "AB") -> Storey:
    """The storey with its door between A and B (``"AB"``) or, instead, between A and C at x 1.0..1.9."""
    rooms = [StoreyRoom(k, p, [i]) for i, (k, p) in enumerate(ROOMS.items())]
    walls = [
        StoreyWall("W1", ("A", "B"), np.array([[4.075, 0.0], [4.075, 3.0]]), T),
        StoreyWall("W2", ("A", "C"), np.array([[0.0, 3.075], [4.075, 3.075]]), T),
        StoreyWall("W3", ("B", "C"), np.array([[4.075, 3.075], [8.0, 3.075]]), T),
    ]
    up, east = np.array([0.0, 1.0]), np.array([1.0, 0.0])
    openings = [
        StoreyOpening("O2", "W3", ("B", "C"), np.array([6.0, 3.075]), east, 1.6, T, "passage", CEIL),
    ]
    if door == "AB":
        openings.append(StoreyOpening("O1", "W1", ("A", "B"), np.array([4.075, 1.5]), up, 0.9, T, "door", 2.0))
    else:
        openings.append(StoreyOpening("O1", "W2", ("A", "C"), np.array([1.45, 3.075]), east, 0.9, T, "door", 2.0))
    return Storey(rooms, walls, openings, FLOOR, CEIL, "rectangle", False, T, 0.2, 2.0)


def _evidence(storey: Storey) -> ViewsEvidence:
    rng = np.random.default_rng(7)
    looks = [random_look(rng, SyntheticRoom(r.polygon, FLOOR, CEIL, "storey"), "textured") for r in storey.rooms]
    geom = storey_geometry(storey)
    images = {}
    for k, (pid, (room, xy)) in enumerate(CAMS.items()):
        Tw = yaw_pose(torch.tensor(0.7 * k + 0.3, dtype=torch.float64), torch.tensor([*xy, 1.5], dtype=torch.float64))
        out = render_storey_view(storey, geom, looks, room, Tw.numpy(), H, supersample=2)
        grey = np.asarray(out.image, dtype=np.float32).mean(axis=2)
        images[pid] = ViewImage(grey / 255.0 if grey.max() > 1.0 else grey, Tw.numpy())
    return ViewsEvidence(images, "test")


def _plan_geometry(shift: float = 0.0) -> tuple[list[Room], list[SharedWall]]:
    """The plan's rooms and shared walls as the plan would have them; ``shift`` moves every face (errors)."""
    rooms = []
    for k, p in ROOMS.items():
        poly = Polygon(p + shift)
        rooms.append(Room(poly, [pid for pid, (r, _) in CAMS.items() if r == k], [k], FLOOR, CEIL))

    def wall(i: int, j: int, n: tuple[float, float], mid: float, lo: float, hi: float) -> SharedWall:
        nn = np.array(n, dtype=np.float64)
        off = mid + float(nn @ np.array([shift, shift]))
        return SharedWall((i, j), nn, off, lo, hi, T, "measured", (off - T / 2, off + T / 2), (True, True), 90.0, False)

    # d = (-n_y, n_x): along y for the A|B wall, along -x for the walls facing C
    return rooms, [
        wall(0, 1, (1.0, 0.0), 4.075, 0.0, 3.0),
        wall(0, 2, (0.0, 1.0), 3.075, -4.0, 0.0),
        wall(1, 2, (0.0, 1.0), 3.075, -8.0, -4.15),
    ]


def _overlap(a: tuple[float, float], b: tuple[float, float]) -> float:
    return max(0.0, min(a[1], b[1]) - max(a[0], b[0]))


@pytest.fixture(scope="module")
def seen():
    return _evidence(_storey("AB"))


def test_the_door_and_the_passage_are_seen_and_the_solid_wall_is_not(seen) -> None:
    rooms, walls = _plan_geometry()
    door, solid, passage = photometric_openings(walls, rooms, seen, [(1.9, 1.9)] * 3)
    assert solid == []
    (d,) = door
    assert _overlap((d.s0, d.s1), DOOR) >= 0.6 * (DOOR[1] - DOOR[0])  # mostly the door
    assert d.s0 >= DOOR[0] - 0.2 and d.s1 <= DOOR[1] + 0.2  # and not much beyond it
    assert {"a1", "a2"} & d.views and {"b1", "b2"} & d.views and not d.views & {"c1", "c2"}
    assert d.score > 0
    (p,) = passage
    true = (-PASSAGE[1], -PASSAGE[0])  # along d = -x
    assert _overlap((p.s0, p.s1), true) >= 0.6 * (true[1] - true[0])
    assert p.s0 >= true[0] - 0.2 and p.s1 <= true[1] + 0.2
    # deterministic
    again = photometric_openings(walls, rooms, seen, [(1.9, 1.9)] * 3)
    assert again == [door, solid, passage]


def test_the_door_moved_to_another_wall_is_found_there() -> None:
    """The same plan, the door between A and C instead: the A|B wall is solid now, the A|C wall has it."""
    rooms, walls = _plan_geometry()
    ab, ac, bc = photometric_openings(walls, rooms, _evidence(_storey("AC")), [(1.9, 1.9)] * 3)
    assert ab == [] and len(bc) == 1
    (d,) = ac
    true = (-1.9, -1.0)  # along d = -x
    assert _overlap((d.s0, d.s1), true) >= 0.6 * 0.9 and d.s0 >= true[0] - 0.2 and d.s1 <= true[1] + 0.2


def test_faces_a_few_centimetres_off_still_find_the_door(seen) -> None:
    rooms, walls = _plan_geometry(shift=0.04)
    door, solid, _ = photometric_openings(walls, rooms, seen, [(1.9, 1.9)] * 3)
    assert solid == [] and len(door) == 1
    assert _overlap((door[0].s0, door[0].s1), (DOOR[0] + 0.04, DOOR[1] + 0.04)) >= 0.5 * (DOOR[1] - DOOR[0])


def test_without_a_view_of_the_other_room_nothing_is_open(seen) -> None:
    rooms, walls = _plan_geometry()
    only_a = ViewsEvidence({k: v for k, v in seen.images.items() if k.startswith("a")})
    assert photometric_openings(walls, rooms, only_a, [(1.9, 1.9)] * 3) == [[], [], []]


def test_a_world_point_samples_the_pixel_it_projects_to() -> None:
    """Against the camera frame's definition (docs/design.md): +x the centre column, +y a quarter turn left."""
    h = 32
    u = np.arange(2 * h) + 0.5
    img = np.tile(u / (2 * h), (h, 1)).astype(np.float32)  # grey = u / W
    Tw = yaw_pose(torch.tensor(math.pi / 2, dtype=torch.float64), torch.tensor([1.0, 2.0, 1.5], dtype=torch.float64))
    sampler = _Sampler({"v": ViewImage(img, Tw.numpy())})
    # +x of the camera is the world's +y: straight ahead is u = W/2; the world's -x is the camera's +y, u = W/4
    got = sampler.sample("v", np.array([[1.0, 5.0, 1.5], [-2.0, 2.0, 1.5]]))
    assert got == pytest.approx([0.5, 0.25], abs=0.02)
    with pytest.raises(ValueError, match=r"\(H, 2H\)"):
        ViewImage(np.zeros((16, 16), dtype=np.float32), Tw.numpy())


def _wall(t: float, source: str, length: float = 3.0) -> SharedWall:
    n = np.array([1.0, 0.0])
    return SharedWall((0, 1), n, 0.0, 0.0, length, t, source, (-t / 2, t / 2), (True, True), 90.0, False)


def test_the_storeys_measured_walls_pool_their_thickness() -> None:
    """The extent-weighted median of the measured gaps goes to the measured walls near it; a wall far from it
    keeps its own, an assumed one its default; too few measured walls pool nothing."""
    walls = [_wall(0.10, "measured"), _wall(0.14, "measured", 6.0), _wall(0.16, "measured"), _wall(0.45, "measured")]
    walls.append(_wall(0.15, "assumed"))
    assert pool_thickness(walls) == pytest.approx(0.14)  # weights 3, 6, 3, 3: the half (7.5) falls on 0.14
    assert [(w.thickness, w.source) for w in walls] == [
        (0.14, "pooled"), (0.14, "pooled"), (0.14, "pooled"), (0.45, "measured"), (0.15, "assumed"),
    ]  # fmt: skip
    two = [_wall(0.10, "measured"), _wall(0.2, "measured")]
    assert pool_thickness(two) is None and [w.thickness for w in two] == [0.10, 0.2]


def test_floor_crossings_join_the_photometric_openings_they_overlap() -> None:
    """The pixels give the extent, the floor crossing adds its views and its evidence; a crossing alone stays
    unless the images saw at least half of it closed."""
    rooms = [
        Room(Polygon(ROOMS["A"]), ["a1", "a2"], ["A"], FLOOR, CEIL),
        Room(Polygon(ROOMS["B"]), ["b1"], ["B"], 0, 2),
    ]
    walls = [_wall(0.15, "measured"), _wall(0.15, "measured")]
    ivs = [PhotoInterval(1.0, 1.9, frozenset({"a1", "b1"}), 0.5), PhotoInterval(2.0, 2.1, frozenset({"a1"}), 0.4)]
    photo = [WallPhoto(ivs, [(0.0, 0.9)]), WallPhoto([], [(0.0, 0.8), (2.3, 2.4)])]
    floor = [(0, 0.2, 1.5, ["a2"]), (1, 0.5, 1.0, ["a1"]), (1, 2.0, 2.5, ["a2"])]
    got = _joined(floor, photo, rooms, walls, PlanSettings())
    assert got == [
        (0, 1.0, 1.9, ["a1", "a2", "b1"], ("floor", "photometric"), 0.5),  # the narrow 0.1 m one dropped
        (1, 2.0, 2.5, ["a2"], ("floor",), None),  # 0.1 of its 0.5 seen closed: it stays
    ]  # 0.5..1.0 is gone: the images saw 0.3 of its 0.5 closed
    photo[1] = WallPhoto([], [])
    assert _joined(floor, photo, rooms, walls, PlanSettings())[1] == (1, 0.5, 1.0, ["a1"], ("floor",), None)
