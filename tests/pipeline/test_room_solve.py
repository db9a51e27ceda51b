"""The room solve (layoutmvs.pipeline.room_solve): one set of planes per room, from every view that sees them.

The analytic rooms are built independently of the solve: the true planes of each view come from the room's
polygon (``room_element_planes``), the views' 2D layouts from polygons whose walls were moved by known
offsets (``room_to_layout2d``), and each element's cost curve has its minimum at the true plane.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from layoutmvs.cli.main import main
from layoutmvs.layout.lift import layout_element_planes
from layoutmvs.layout.room_layout import room_element_planes, room_to_layout2d
from layoutmvs.methods.base import ViewEstimate
from layoutmvs.methods.record_builder import RECORD_ELEMENT_FIELDS
from layoutmvs.pipeline.config import ReconstructConfig, RoomSolveConfig
from layoutmvs.pipeline.reconstruct import reconstruct_scene
from layoutmvs.pipeline.room_solve import (
    SolvedView,
    SolveView,
    prior_sigma,
    room_solve,
    room_solve_for_estimates,
)

ELL = np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 3.0], [3.0, 3.0], [3.0, 5.0], [0.0, 5.0]])  # counter-clockwise
FLOOR, CEIL = 0.0, 2.7
H = 128
CAMS = [(1.2, 1.0, 1.5, 0.3), (4.5, 1.5, 1.4, -2.0), (1.5, 3.8, 1.6, 1.2), (2.2, 2.0, 1.5, 2.8)]  # x, y, z, yaw


def _pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], dtype=np.float64)


def _moved(poly: np.ndarray, wall: int, offset: float) -> np.ndarray:
    """``poly`` with edge ``wall`` (vertex ``wall`` to ``wall + 1``) moved outwards by ``offset`` metres."""
    out = poly.copy()
    a, b = poly[wall], poly[(wall + 1) % len(poly)]
    e = (b - a) / np.linalg.norm(b - a)
    n = np.array([e[1], -e[0]])  # outward for a counter-clockwise polygon
    out[wall] += offset * n
    out[(wall + 1) % len(poly)] += offset * n
    return out


def _curve(d_true: float, unit: float, shift: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A cost curve over the photometric method's hypotheses with its minimum at ``d_true * shift``."""
    d = unit * np.geomspace(0.5, 3.0, 64)
    return d, 1.0 - np.exp(-(((np.log(d) - np.log(d_true * shift)) / 0.04) ** 2))


def _views(moves: dict[int, list[tuple[int, float]]], curve_shift: dict[int, float] | None = None, curves=True):
    """The analytic views: ``(estimates, meta, true planes)``; view ``v``'s layout has walls moved by ``moves[v]``,
    its floor at the true camera height (the consensus's), its walls at the moved layout (the prior)."""
    estimates, meta, truth = {}, {}, {}
    for v, (x, y, z, yaw) in enumerate(CAMS):
        T = _pose(x, y, z, yaw)
        poly = ELL
        for wall, off in moves.get(v, []):
            poly = _moved(poly, wall, off)
        layout = room_to_layout2d(poly, FLOOR, CEIL, T, H, 2 * H)
        true = room_element_planes(ELL, FLOOR, CEIL, T)
        assert np.allclose(layout_element_planes(layout, 1.0)[:, :3], true[:, :3], atol=1e-6)  # same element order
        planes = layout_element_planes(layout, z - FLOOR)
        E = planes.shape[0]
        evidence = {}
        if curves:
            unit = layout_element_planes(layout, 1.0)[:, 3]
            shift = (curve_shift or {}).get(v, 1.0)
            evidence = {
                "curves": {e: _curve(true[e, 3], unit[e], shift if e >= 2 else 1.0) for e in range(E)},
                "weight": np.full(E, 1000.0),
            }
        estimates[v] = ViewEstimate(planes, np.zeros(E, bool), np.zeros(E), "test", {}, evidence)
        meta[v] = (f"p{v}", "r0", T, layout)
        truth[v] = true
    return estimates, meta, truth


MOVES = {0: [(0, 0.25), (2, -0.2)], 1: [(1, 0.3), (3, 0.2)], 2: [(4, -0.25), (5, 0.2)], 3: [(0, -0.2), (5, -0.2)]}


def _world(T: np.ndarray, plane: np.ndarray) -> tuple[np.ndarray, float]:
    n = T[:3, :3] @ plane[:3]
    return n, float(plane[3] + n @ T[:3, 3])


def test_recovers_the_true_walls_and_every_view_sits_on_the_same_planes():
    estimates, meta, truth = _views(MOVES)
    before = {v: np.abs(estimates[v].planes[2:, 3] - truth[v][2:, 3]).max() for v in estimates}
    assert min(before.values()) > 0.15  # every view's layout is off by known offsets
    groups = room_solve_for_estimates(meta, estimates, RoomSolveConfig())
    (g,) = groups
    assert g["solved"] and g["walls"] == 6 and g["shared_walls"] == 6 and g["cost_after"] < g["cost_before"]
    for v, est in estimates.items():
        assert np.abs(est.planes[:, 3] - truth[v][:, 3]).max() < 0.02, v
        assert np.allclose(est.planes[:, :3], truth[v][:, :3], atol=1e-3)
    # coherency: every view's wall of one world plane is the same world plane
    planes_by_room_plane: dict[int, list] = {}
    for v, est in estimates.items():
        for e, el in enumerate(est.info["room_solve"]["elements"]):
            planes_by_room_plane.setdefault(el["room_plane"], []).append(_world(meta[v][2], est.planes[e]))
            assert el["moved"] == (abs(el["measured_distance"] - el["prior_distance"]) > 1e-3) or e < 2
    for same in planes_by_room_plane.values():
        for n, d in same[1:]:
            s = 1.0 if n @ same[0][0] > 0 else -1.0  # a wall seen from its back (the L's hidden arm): (-n, -d)
            assert np.allclose(s * n, same[0][0], atol=1e-9) and s * d == pytest.approx(same[0][1], abs=1e-9)


def test_one_outlier_view_does_not_move_the_room():
    """View 1's curves put every wall 30 % too far (a wrong pose, a reflection): the room keeps its walls,
    and view 1 is measured against them like the others."""
    estimates, meta, truth = _views(MOVES, curve_shift={1: 1.3})
    room_solve_for_estimates(meta, estimates, RoomSolveConfig())
    for v, est in estimates.items():
        assert np.abs(est.planes[:, 3] - truth[v][:, 3]).max() < 0.03, v
    used = {tuple(el["views_used"]) for el in estimates[0].info["room_solve"]["elements"][2:]}
    assert all("p1" not in u for u in used)  # its curves were not used


def test_estimates_without_curves_are_data_terms():
    """learned / mvsnet-pf: no cost curves; the measured distances (with their confidences) move the walls."""
    estimates, meta, truth = _views(MOVES, curves=False)
    rng = np.random.default_rng(0)
    for v, est in estimates.items():
        est.planes[2:, 3] = truth[v][2:, 3] * (1 + rng.normal(0, 0.01, len(truth[v]) - 2))
        est.measured[:] = True
        est.confidence[:] = 0.6
    prior = {v: np.abs(layout_element_planes(meta[v][3], meta[v][2][2, 3])[2:, 3] - truth[v][2:, 3]) for v in meta}
    room_solve_for_estimates(meta, estimates, RoomSolveConfig())
    after = {v: np.abs(est.planes[2:, 3] - truth[v][2:, 3]) for v, est in estimates.items()}
    assert np.mean(np.concatenate(list(after.values()))) < 0.3 * np.mean(np.concatenate(list(prior.values())))
    for est in estimates.values():
        assert est.measured[2:].all() and all(len(el["views_used"]) >= 2 for el in est.info["room_solve"]["elements"])


def test_a_room_without_evidence_is_left_alone():
    estimates, meta, _ = _views(MOVES, curves=False)
    before = {v: est.planes.copy() for v, est in estimates.items()}
    (g,) = room_solve_for_estimates(meta, estimates, RoomSolveConfig())
    assert not g["solved"]
    for v, est in estimates.items():
        assert np.array_equal(est.planes, before[v]) and "room_solve" not in est.info


def test_the_prior_width_follows_the_layouts_disagreement():
    true_layouts, meta, _ = _views({})
    views = [SolveView.from_estimate(*meta[v], true_layouts[v]) for v in meta]
    groups, results = room_solve(views, RoomSolveConfig())
    assert groups[0]["prior_sigma"] == pytest.approx(RoomSolveConfig().prior_sigma_min)  # true layouts agree
    for view, res in zip(views, results, strict=True):  # one typed result per view of the solved group
        assert isinstance(res, SolvedView) and res.planes.shape == view.planes.shape
        assert res.measured.shape == res.confidence.shape == (len(view.planes),)
        assert len(res.info["elements"]) == len(view.planes)
    rng = np.random.default_rng(1)
    noisy = {v: [(w, float(rng.normal(0, 0.15))) for w in range(len(ELL))] for v in range(len(CAMS))}
    moved, meta2, _ = _views(noisy)
    views2 = [SolveView.from_estimate(*meta2[v], moved[v]) for v in meta2]
    groups2, _ = room_solve(views2, RoomSolveConfig())
    assert groups2[0]["prior_sigma"] > 0.02
    assert prior_sigma([], [], RoomSolveConfig()) == RoomSolveConfig().prior_sigma  # nothing shared


def test_the_groups_given_are_the_groups_solved():
    """``reconstruct`` hands the consensus's groups to the room solve: given, they are what is solved (two
    groups here, each its own room), and groups that do not hold every view once are refused."""
    estimates, meta, _ = _views(MOVES)
    views = [SolveView.from_estimate(*meta[v], estimates[v]) for v in meta]
    default, default_results = room_solve(views, RoomSolveConfig())
    same, same_results = room_solve(views, RoomSolveConfig(), [["p0", "p1", "p2", "p3"]])
    assert [g["views"] for g in same] == [g["views"] for g in default] == [["p0", "p1", "p2", "p3"]]
    for a, b in zip(default_results, same_results, strict=True):
        assert a is not None and b is not None and np.allclose(a.planes, b.planes, atol=1e-9)
    split, results = room_solve(views, RoomSolveConfig(), [["p2", "p0"], ["p1", "p3"]])
    assert [g["views"] for g in split] == [["p2", "p0"], ["p1", "p3"]] and all(g["solved"] for g in split)
    assert all(r is not None for r in results)
    for g in split:  # each group's planes are seen by its own views only
        assert all(set(pl["views"]) <= set(g["views"]) for pl in g["planes"])
    for bad in ([["p0", "p1"], ["p2"]], [["p0", "p1", "p2", "p3", "p0"]], [["p0", "p1", "p2", "p9"]]):
        with pytest.raises(ValueError, match="must hold each view once"):
            room_solve(views, RoomSolveConfig(), bad)


def test_pose_refinement_recovers_a_perturbed_pose():
    """View 2's pose is given 2 degrees and 8 cm off; its layout and curves are what its camera saw."""
    estimates, meta, truth = _views({})
    pid, room, T, layout = meta[2]
    T_given = T.copy()
    a = math.radians(2.0)
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    T_given[:3, :3] = Rz @ T[:3, :3]
    T_given[:2, 3] += [0.08, -0.05]
    meta[2] = (pid, room, T_given, layout)
    plain = {
        v: ViewEstimate(e.planes.copy(), e.measured, e.confidence, "t", {}, e.evidence) for v, e in estimates.items()
    }
    room_solve_for_estimates(meta, plain, RoomSolveConfig())
    (g,) = room_solve_for_estimates(meta, estimates, RoomSolveConfig(refine_poses=True))
    dyaw, dx, dy = g["pose_corrections"]["p2"]
    assert dyaw == pytest.approx(-a, abs=math.radians(0.5))
    assert dx == pytest.approx(-0.08, abs=0.03) and dy == pytest.approx(0.05, abs=0.03)
    err_plain = np.abs(plain[2].planes[:, 3] - truth[2][:, 3]).max()
    err_refined = np.abs(estimates[2].planes[:, 3] - truth[2][:, 3]).max()
    assert err_refined < 0.5 * err_plain


def test_config_is_checked():
    with pytest.raises(ValueError, match="room_solve.loss"):
        RoomSolveConfig(loss="l2")
    with pytest.raises(ValueError, match="angle_tol"):
        RoomSolveConfig(angle_tol=120)
    with pytest.raises(ValueError, match="prior_sigma_min"):
        RoomSolveConfig(prior_sigma=0.01, prior_sigma_min=0.05)
    with pytest.raises(ValueError, match="room_solve: expected a RoomSolveConfig"):
        ReconstructConfig(room_solve={"enabled": False})  # type: ignore[arg-type]
    assert ReconstructConfig().to_json()["room_solve"]["enabled"] is True


# ------------------------------------------------------------------------------------- the pipeline


def _run(scene_dir: Path, out: Path, **kw) -> dict:
    cfg = ReconstructConfig(method="photometric", layouts_dir=str(scene_dir / "layout"), **kw)
    return reconstruct_scene(scene_dir, out, cfg, progress=False).summary.to_json()


def test_records_and_summary_of_a_reconstruction(scene_dir: Path, tmp_path: Path):
    summary = _run(scene_dir, tmp_path / "a")
    (g,) = summary["room_solve"]
    assert g["views"] == ["p0", "p1", "p2"] and g["solved"]
    for key in ("walls", "views_per_wall", "iterations", "cost_before", "cost_after", "seconds"):
        assert key in g
    assert [p["kind"] for p in g["planes"]] == ["floor", "ceiling"] + ["wall"] * g["walls"]
    assert summary["config"]["room_solve"]["enabled"] is True
    ids = {p["id"] for p in summary["panoramas"]}
    for pid in ids:
        rec = json.loads((tmp_path / "a" / "views" / f"{pid}.json").read_text())
        assert rec["method_info"]["room_solve"] == {"applied": True}
        for el in rec["elements"]:
            assert set(RECORD_ELEMENT_FIELDS) <= set(el)
            assert el["prior_distance"] > 0 and el["measured_distance"] > 0 and isinstance(el["moved"], bool)
            assert set(el["views_used"]) <= ids and (el["sharpness"] is None or el["sharpness"] >= 0)
        assert rec["camera_height"] == pytest.approx(rec["elements"][1]["measured_distance"], abs=1e-6)
    # the same seed, the same bytes
    _run(scene_dir, tmp_path / "b")
    for pid in ids:
        for suffix in (".json", ".layout_depth.png"):
            a = (tmp_path / "a" / "views" / f"{pid}{suffix}").read_bytes()
            assert a == (tmp_path / "b" / "views" / f"{pid}{suffix}").read_bytes()
    off = _run(scene_dir, tmp_path / "off", room_solve=RoomSolveConfig(enabled=False))
    assert off["room_solve"] is None
    rec = json.loads((tmp_path / "off" / "views" / "p0.json").read_text())
    assert all(el["moved"] is False and el["room_plane"] is None for el in rec["elements"])


def test_cli_flags(scene_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    base = ["reconstruct", str(scene_dir), "--layouts", str(scene_dir / "layout"), "--no-progress"]
    assert main([*base, "--out", str(tmp_path / "a"), "--no-room-solve"]) == 0
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["room_solve"] is None and s["config"]["room_solve"]["enabled"] is False
    args = ["--refine-poses", "--room-solve-loss", "huber", "-r", "angle_tol=8", "-r", "prior-sigma=0.1"]
    assert main([*base, "--out", str(tmp_path / "b"), *args]) == 0
    cfg = json.loads((tmp_path / "b" / "summary.json").read_text())["config"]["room_solve"]
    assert (cfg["refine_poses"], cfg["loss"], cfg["angle_tol"], cfg["prior_sigma"]) == (True, "huber", 8.0, 0.1)
    assert main([*base, "--out", str(tmp_path / "alone"), "--no-floor-consensus"]) == 0
    s = json.loads((tmp_path / "alone" / "summary.json").read_text())
    assert s["room_solve"] is None and s["config"]["room_solve"]["enabled"] is True  # it needs the room's scale
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "c"), "-r", "nonsense=1"]) != 0
    assert "nonsense" in capsys.readouterr().err and not (tmp_path / "c").exists()
