"""The floor search (``pipeline.register_floor``): a pair of one room from its floors alone, predicted layouts off."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from register_fixtures import relative_truth, yaw_err

from layoutmvs.geometry.camera import bearing_grid
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.pipeline.register import RegisterConfig, register_views
from layoutmvs.pipeline.register_floor import (
    CANDIDATE,
    FloorConfig,
    confirm_by_loops,
    consistent,
    floor_decide,
    floor_search,
    floor_views,
)
from layoutmvs.pipeline.register_pairs import Hypothesis, PairResult, make_view, register_pair


def _render_floor(yaw: float, t: tuple[float, float], h: int = 256) -> np.ndarray:
    """A panorama (uint8 ``(h, 2h, 3)``) of a camera at ``t`` turned by ``yaw`` over an endless textured floor
    one camera height below (the world's ``z = -1``), rendered by casting each pixel's ray on the plane: an
    independent computation of what the floor search must invert. The texture is aperiodic (sinusoids of
    incommensurate frequencies) with dark seams along the world axes at irregular places (planks, which give
    the panorama its Manhattan lines); above the horizon a plain grey."""
    d = bearing_grid(h, 2 * h, dtype=torch.float64)[0].permute(1, 2, 0).numpy()  # (h, 2h, 3) camera frame
    c, s = math.cos(yaw), math.sin(yaw)
    world = d @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    down = world[..., 2] < -0.02
    lam = np.where(down, -1.0 / np.minimum(world[..., 2], -0.02), 0.0)
    x, y = t[0] + lam * world[..., 0], t[1] + lam * world[..., 1]
    rng = np.random.default_rng(7)
    img = np.full(d.shape, 0.6)
    for ch in range(3):
        v = np.zeros_like(x)
        for _ in range(6):
            f, a, ph = rng.uniform(1.5, 7.0), rng.uniform(0, 2 * math.pi), rng.uniform(0, 2 * math.pi)
            v += np.sin(f * (math.cos(a) * x + math.sin(a) * y) + ph)
        img[..., ch] = np.where(down, 0.5 + 0.08 * v, img[..., ch])
    seams = np.zeros_like(x, dtype=bool)
    for q in (-3.1, -1.7, -0.9, 0.4, 1.3, 2.6):
        seams |= (np.abs(x - q) < 0.02) | (np.abs(y - 0.8 * q - 0.3) < 0.02)
    img[down & seams] = 0.15
    return (np.clip(img, 0, 1) * 255).round().astype(np.uint8)


TRUE_YAW, TRUE_T = math.radians(25.0), np.array([1.2, -0.5])


@pytest.fixture(scope="module")
def floors():
    """The floor views of two rendered panoramas: A at the origin, B at ``TRUE_T`` turned by ``TRUE_YAW``."""
    return floor_views(_render_floor(0.0, (0.0, 0.0))), floor_views(_render_floor(TRUE_YAW, tuple(TRUE_T)))


def test_the_floor_search_finds_the_rendered_pose(floors):
    hyps = floor_search(*floors)
    assert hyps and all(math.isfinite(h.floor) for h in hyps)
    assert [h.floor for h in hyps] == sorted((h.floor for h in hyps), reverse=True)
    best = hyps[0]
    assert yaw_err(best.yaw, TRUE_YAW) < 1.0
    assert np.linalg.norm(best.t - TRUE_T) < 0.05
    # the rivals are clearly weaker: the best distinct one (0.3 camera heights or 3 degrees away)
    rival = next(h for h in hyps if np.linalg.norm(h.t - best.t) > 0.3 or yaw_err(h.yaw, best.yaw) > 3)
    assert best.floor > FloorConfig().ratio * rival.floor


def test_a_search_from_b_finds_the_inverse_pose(floors):
    best = floor_search(floors[1], floors[0])[0]
    c, s = math.cos(-TRUE_YAW), math.sin(-TRUE_YAW)
    inverse = -(np.array([[c, -s], [s, c]]) @ TRUE_T)  # A's camera in B's frame
    assert yaw_err(best.yaw, -TRUE_YAW) < 1.0
    assert np.linalg.norm(best.t - inverse) < 0.05


def _square(half: float, cam: tuple[float, float], yaw: float) -> Layout2D:
    """A (predicted) layout at 256 x 512: the world's square ``[-half, half]^2`` (ceiling 1.5 above the camera)
    seen from a camera at ``cam`` turned by ``yaw``, from its corners' pixels."""
    from layoutmvs.geometry.camera import project_points

    corners = []
    for cx, cy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        w = np.array([cx * half - cam[0], cy * half - cam[1]])
        c, s = math.cos(-yaw), math.sin(-yaw)
        xy = np.array([[c, -s], [s, c]]) @ w
        pts = torch.tensor([[xy[0], xy[1], -1.0], [xy[0], xy[1], 1.5]], dtype=torch.float64)
        uv = project_points(pts, 256, 512)[0].numpy()
        corners.append((uv[0, 0] % 512, uv[1, 1], uv[0, 1]))
    corners.sort(key=lambda c: c[0])
    return Layout2D(np.array(corners), 256, 512)


#: two predicted layouts of the rendered pair that disagree by a fifth and more, as a network's can (the floor
#: has no walls at all)
LAYOUTS = (_square(3.0 * 1.2, (0.0, 0.0), 0.0), _square(3.0 * 0.85, (TRUE_T[0], TRUE_T[1]), TRUE_YAW))


def test_predicted_layouts_off_by_a_fifth_still_give_the_rendered_pose(floors):
    ia, ib = _render_floor(0.0, (0.0, 0.0)), _render_floor(TRUE_YAW, tuple(TRUE_T))
    a, b = make_view("a", ia, LAYOUTS[0], 128), make_view("b", ib, LAYOUTS[1], 128)
    res = floor_decide(a, b, floor_search(*floors), register_pair(a, b, 0, 1))
    assert res.accepted is not None, res.why
    assert res.accepted.source.startswith("floor") and res.why.startswith("accepted (floor search")
    assert res.accepted_by == ("layouts-agree" if "layouts agree" in res.why else "floor-search")
    assert yaw_err(res.accepted.yaw, TRUE_YAW) < 1.0
    assert np.linalg.norm(res.accepted.t - TRUE_T) < 0.05


def test_a_pose_the_layouts_cannot_hold_is_not_consistent(pair_scene):
    a, b = (make_view(p.id, p.image, p.layout, 128) for p in pair_scene.panoramas)
    yaw, t = relative_truth(pair_scene)
    cfg = FloorConfig()
    assert consistent(a, b, Hypothesis(yaw, t.copy(), "truth"), cfg)
    far = Hypothesis(yaw, t + np.array([40.0, 0.0]), "far")  # the rooms do not overlap at all
    assert not consistent(a, b, far, cfg)


def test_views_of_two_rooms_are_not_registered(pair_scene, other_scene):
    pa, px = pair_scene.panoramas[0], other_scene.panoramas[0]
    a, x = make_view("a", pa.image, pa.layout, 128), make_view("x", px.image, px.layout, 128)
    res = floor_decide(a, x, floor_search(floor_views(pa.image), floor_views(px.image)), register_pair(a, x, 0, 1))
    assert res.accepted is None and res.why.startswith("floor search") and res.accepted_by is None


def test_register_views_uses_the_floor_search_for_predicted_layouts_only():
    images = [_render_floor(0.0, (0.0, 0.0)), _render_floor(TRUE_YAW, tuple(TRUE_T))]
    args = (["a", "b"], images, list(LAYOUTS))
    given = register_views(*args)[1][0]  # layouts given: the layouts' own pair step alone
    off = register_views(*args, RegisterConfig(floor_search=False), predicted=[True, True])[1][0]
    graph, pairs, rec = register_views(*args, predicted=[True, True])
    for res in (given, off):
        assert res.accepted is None or not res.accepted.source.startswith("floor")
        assert not any(h.source.startswith("floor") for h in res.hypotheses)
    found = pairs[0].accepted
    assert found is not None and found.source.startswith("floor")
    assert math.isfinite(found.floor) and found.as_json()["floor_z"] == pytest.approx(found.floor, abs=1e-4)
    assert graph.component.tolist() == [0, 0] and rec.pairs[0].status == "kept"
    assert rec.pairs[0].accepted_by == pairs[0].accepted_by in ("floor-search", "layouts-agree", "open-floor")
    assert rec.to_json()["pairs"][0]["accepted_by"] == rec.pairs[0].accepted_by
    assert np.linalg.norm(graph.position[1] - TRUE_T) < 0.05 and yaw_err(graph.yaw[1], TRUE_YAW) < 1.0


def test_a_panorama_that_is_not_two_to_one_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"image: expected \(H, 2H, 3\)"):
        floor_views(np.zeros((64, 100, 3), np.uint8))


def _rel(pose_i: tuple[float, np.ndarray], pose_j: tuple[float, np.ndarray]) -> tuple[float, np.ndarray]:
    """View j's pose in view i's frame from two world poses ``(yaw, xy)``: an independent composition."""
    (yi, ti), (yj, tj) = pose_i, pose_j
    c, s = math.cos(-yi), math.sin(-yi)
    return yj - yi, np.array([[c, -s], [s, c]]) @ (tj - ti)


def _result(i: int, j: int, pose: tuple[float, np.ndarray], accepted: bool) -> PairResult:
    h = Hypothesis(pose[0], np.asarray(pose[1], dtype=float), "floor k=0 d=+0")
    h.floor = 3.0
    why = "accepted (floor search)" if accepted else f"{CANDIDATE}: z 3.00, ratio 1.10 (needs ...)"
    return PairResult(i, j, [h], h if accepted else None, 0.1, 1.1, why)


def test_a_loop_of_three_confirms_its_candidates_and_not_a_rival_one_period_off():
    world = [(0.0, np.zeros(2)), (0.4, np.array([1.5, 0.3])), (-0.2, np.array([0.5, 1.7])), (1.0, np.array([2.0, 2.0]))]
    off = _rel(world[0], world[3])
    pairs = [
        _result(0, 1, _rel(world[0], world[1]), True),  # kept alone
        _result(1, 2, _rel(world[1], world[2]), False),  # candidates of the loop 0-1-2
        _result(0, 2, _rel(world[0], world[2]), False),
        _result(0, 3, (off[0], off[1] + np.array([0.3, 0.0])), False),  # one period off: breaks 0-1-3
        _result(1, 3, _rel(world[1], world[3]), False),
        _result(2, 3, (0.0, np.zeros(2)), True),  # a wrong kept pair that closes no loop
    ]
    pairs[5].why = "accepted (floor search)"
    out = confirm_by_loops(pairs, [None] * 4)
    assert [p.accepted is not None for p in out] == [True, True, True, False, False, True]
    assert out[1].why == out[2].why == "accepted (floor search, the loop 0-1-2 closes)"
    assert out[1].accepted_by == out[2].accepted_by == "loop" and out[3].accepted_by is None
    assert out[3].why.startswith(CANDIDATE) and out[4].why.startswith(CANDIDATE)
    # nothing to confirm: the same list back
    assert confirm_by_loops(pairs[:1], [None] * 4) == pairs[:1]


def test_an_open_floor_beyond_the_layouts_is_kept_and_a_near_zero_baseline_is_not(floors):
    # layouts that hold neither camera's partner (a room cut short around each camera): no consistent hypothesis
    ia, ib = _render_floor(0.0, (0.0, 0.0)), _render_floor(TRUE_YAW, tuple(TRUE_T))
    small = (_square(0.5, (0.0, 0.0), 0.0), _square(0.5, (0.0, 0.0), 0.0))  # each around its own camera
    a, b = make_view("a", ia, small[0], 128), make_view("b", ib, small[1], 128)
    hyps = floor_search(*floors)
    assert not consistent(a, b, hyps[0], FloorConfig())
    res = floor_decide(a, b, hyps, register_pair(a, b, 0, 1))
    assert res.accepted is not None and res.why == "accepted (floor search, an open floor beyond the layouts)"
    assert res.accepted_by == "open-floor"
    assert np.linalg.norm(res.accepted.t - TRUE_T) < 0.05 and yaw_err(res.accepted.yaw, TRUE_YAW) < 1.0
    # the same pose refused when the baseline it needs is longer than the cameras' distance
    far = floor_decide(a, b, hyps, register_pair(a, b, 0, 1), FloorConfig(open_baseline=2.0))
    assert far.accepted is None
