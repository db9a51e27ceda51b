"""The floor consensus across views (layoutmvs.pipeline.consensus), on hand-made evidence and on a real pair."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from layoutmvs.pipeline.consensus import ConsensusView, apply_consensus, floor_consensus, group_views

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "fixtures" / "real" / "zind_pair_1050"


def _view(pid: str, cam_z: float, own_h: float, room: str | None = "r0", curve: bool = True, weight: float = 100.0):
    """A box room's view whose floor curve has its minimum at camera height ``own_h``."""
    unit = np.array([0.8, 1.0, 2.0, 1.5, 2.0, 1.5])
    planes = np.zeros((6, 4))
    planes[:, 3] = unit * own_h
    d = 1.0 * np.logspace(np.log10(0.5), np.log10(3.0), 64)
    curves = {1: (d, (np.log(d) - np.log(own_h)) ** 2)} if curve else {}
    measured = np.array([False, True, True, True, False, False])
    return ConsensusView(pid, room, cam_z, planes, measured, np.full(6, 0.5), unit, curves, np.array([0.0, weight]))


def test_one_floor_for_the_room_and_the_outlier_is_left_out():
    # the floor is at z = 3.0 (the world's z origin is not the floor); view c puts its camera 0.6 m too low
    views = [_view("a", 4.5, 1.5), _view("b", 4.4, 1.4), _view("c", 4.5, 0.9, weight=400.0), _view("d", 4.6, 1.6)]
    (group,) = floor_consensus(views)
    assert group["floor_z"] == pytest.approx(3.0, abs=0.02)
    assert (
        group["outliers"] == ["c"] and group["used"] == ["a", "b", "d"] and group["source"] in ("curves", "estimates")
    )
    planes, measured, conf, info = apply_consensus(views[2], group["floor_z"], None)
    assert planes[1, 3] == pytest.approx(1.5, abs=0.02) and measured[1]
    assert info["rescaled_elements"] == [0, 2, 3, 4, 5]  # its walls disagreed with the new scale
    assert np.allclose(planes[2:, 3], views[2].unit[2:] * planes[1, 3])


def test_views_without_curves_use_the_weighted_median_of_measured_floors():
    views = [_view(p, 2.0, h, curve=False) for p, h in (("a", 1.5), ("b", 1.52), ("c", 1.0))]
    (group,) = floor_consensus(views)
    assert group["floor_z"] == pytest.approx(0.49, abs=0.011) and group["outliers"] == ["c"]


def test_groups_by_room_else_by_storey():
    rooms = [_view("a", 1.5, 1.5, "r0"), _view("b", 1.5, 1.5, "r1"), _view("c", 1.5, 1.5, "r0")]
    assert group_views(rooms) == [[0, 2], [1]]
    storeys = [_view("a", 1.5, 1.5, None), _view("b", 4.3, 1.5, None), _view("c", 1.7, 1.7, None)]
    assert group_views(storeys) == [[0, 2], [1]]  # a split level 2.8 m up stays apart
    groups = floor_consensus(storeys)
    assert [g["floor_z"] for g in groups] == pytest.approx([0.0, 2.8], abs=0.02)


def test_no_evidence_changes_nothing():
    views = [_view("a", 1.5, 1.5, curve=False)]
    views[0].measured[:] = False
    (group,) = floor_consensus(views)
    assert group["floor_z"] is None and apply_consensus(views[0], None, None) is None


def _real_pair_scene(tmp_path: Path) -> Path:
    from PIL import Image

    from layoutmvs.formats.folder import write_scene
    from layoutmvs.formats.scene import Panorama, Scene

    pair = json.loads((SHARED / "pair.json").read_text())
    x, y = pair["pano2_coordinates_relative_to_pano1"][0]  # ZInD's (x, y) is (y, x) here (fixture README)
    yaw = math.radians(360.0 - pair["pano2_rotation_relative_to_pano1"])

    def pose(tx: float, ty: float, a: float) -> np.ndarray:
        T = np.eye(4)
        T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
        T[:3, 3] = [tx, ty, 1.0]
        return T

    names = ("floor_01_partial_room_08_pano_18.jpg", "floor_01_partial_room_05_pano_12.jpg")
    imgs = [np.asarray(Image.open(SHARED / n).convert("RGB").resize((1024, 512), Image.BILINEAR)) for n in names]
    panos = [Panorama("p1", pose(0, 0, 0), None, imgs[0]), Panorama("p2", pose(y, x, yaw), None, imgs[1])]
    return write_scene(Scene("zind_pair_1050", panos), tmp_path / "scene")


@pytest.mark.skipif(not SHARED.is_dir(), reason="the real fixtures (../shared/fixtures/real) are absent")
def test_real_pair_camera_height_within_2_percent(tmp_path: Path):
    """zind_pair_1050: poses in camera heights, so the truth is camera height 1.0 for both panoramas.

    A strict xfail until 2026-12-18 (1.18 with the stage-2 network, docs/training.md): it passes with the
    network of "Stage 2, round 2", whose two layouts share walls."""
    from layoutmvs.pipeline.config import ConsensusConfig, ReconstructConfig
    from layoutmvs.pipeline.reconstruct import reconstruct_scene

    scene = _real_pair_scene(tmp_path)
    summary = reconstruct_scene(
        scene, tmp_path / "out", ReconstructConfig(method="photometric"), progress=False
    ).summary.to_json()
    heights = {p["id"]: p["camera_height"] for p in summary["panoramas"]}
    assert heights == pytest.approx({"p1": 1.0, "p2": 1.0}, rel=0.02), heights
    assert summary["floor_consensus"][0]["views"] == ["p1", "p2"]
    alone = reconstruct_scene(
        scene,
        tmp_path / "alone",
        ReconstructConfig(method="photometric", consensus=ConsensusConfig(enabled=False)),
        progress=False,
    ).summary.to_json()
    worst = max(abs(p["camera_height"] - 1.0) for p in alone["panoramas"])
    assert worst > 0.1  # each view on its own is far off: the consensus is what makes it right


def test_a_floor_curve_wrong_in_every_view_does_not_beat_the_estimates():
    """A periodic floor texture can put every view's floor curve at the same wrong height; the views' own
    estimates (the walls and the ceiling measured, the floor inferred from them) agree and win the tie."""
    views = []
    for pid in ("a", "b", "c"):
        v = _view(pid, 1.0, 0.91)  # the estimates: camera height 0.91
        d, _ = v.curves[1]
        v.curves[1] = (d, (np.log(d) - np.log(2.13)) ** 2)  # every curve: 2.13
        v.measured[1] = False  # the method did not trust its floor curve
        views.append(v)
    (group,) = floor_consensus(views)
    assert group["floor_z"] == pytest.approx(0.09, abs=0.01) and group["source"] == "estimates"


def test_curves_that_agree_beat_estimates_that_do_not():
    """zind_pair_1050's case: each view's own scale is off in its own way, their floor curves agree."""
    views = [_view("a", 1.0, 1.41), _view("b", 1.0, 0.71)]
    for v in views:
        d, _ = v.curves[1]
        v.curves[1] = (d, (np.log(d) - np.log(1.0)) ** 2)
    (group,) = floor_consensus(views)
    assert group["floor_z"] == pytest.approx(0.0, abs=0.02) and group["source"] == "curves"
