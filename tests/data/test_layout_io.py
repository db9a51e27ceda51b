"""Tests for layoutmvs.formats.layout_io (HorizonNet JSON and label_cor)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from layoutmvs.formats import layout_io
from layoutmvs.formats.layout_io import (
    layout_from_corner_pairs,
    read_horizonnet_json,
    read_label_cor,
    write_horizonnet_json,
    write_label_cor,
)
from layoutmvs.layout.layout2d import Layout2D

H, W = 32, 64


def _layout() -> Layout2D:
    corners = np.array(
        [
            [3.25, 7.0, 22.75],
            [19.125, 13.0, 21.0],
            [35.5, 8.25, 23.5],
            [50.75, 12.5, 21.25],
        ]
    )
    return Layout2D(corners, H, W)


def _uv(corners: np.ndarray) -> list[list[float]]:
    """HorizonNet-style normalised uv list from (N, 3) pixel corners, in the given order."""
    out = []
    for u, vc, vf in corners:
        out.append([u / W, vc / H])
        out.append([u / W, vf / H])
    return out


# ---------------------------------------------------------------- JSON round trips


def test_json_round_trip_with_z(tmp_path: Path) -> None:
    lay = _layout()
    p = write_horizonnet_json(lay, tmp_path / "l.json", z0=50.0, z1=-55.5)
    data = json.loads(p.read_text())
    assert list(data) == ["z0", "z1", "uv"]
    assert len(data["uv"]) == 2 * lay.num_corners
    back, info = read_horizonnet_json(p, H, W)
    np.testing.assert_allclose(back.corners, lay.corners, atol=1e-6, rtol=0)
    assert (back.height, back.width) == (H, W)
    assert info["z0"] == 50.0 and info["z1"] == -55.5
    assert info["mirrored_ceiling"] is False and info["trust"] == "both"
    assert not back.occluded.any()


def test_json_uv_only(tmp_path: Path) -> None:
    lay = _layout()
    p = write_horizonnet_json(lay, tmp_path / "l.json")
    assert list(json.loads(p.read_text())) == ["uv"]
    back, info = read_horizonnet_json(p, H, W)
    assert "z0" not in info and "z1" not in info
    np.testing.assert_allclose(back.corners, lay.corners, atol=1e-6, rtol=0)


def test_json_from_dict_and_pixel_offset(tmp_path: Path) -> None:
    lay = _layout()
    p = write_horizonnet_json(lay, tmp_path / "l.json", pixel_offset=0.5)
    raw = json.loads(p.read_text())
    np.testing.assert_allclose(raw["uv"][0], [(3.25 - 0.5) / W, (7.0 - 0.5) / H])
    back, _ = read_horizonnet_json(raw, H, W, pixel_offset=0.5)
    np.testing.assert_allclose(back.corners, lay.corners, atol=1e-6, rtol=0)


def test_json_other_resolution() -> None:
    lay = _layout()
    back, _ = read_horizonnet_json({"uv": _uv(lay.corners)}, 2 * H, 2 * W)
    np.testing.assert_allclose(back.corners, lay.corners * 2, atol=1e-9)


# ---------------------------------------------------------------- ordering


def test_rotates_to_smallest_u_keeping_cyclic_order() -> None:
    lay = _layout()
    rolled = np.roll(lay.corners, 2, axis=0)  # starts at u = 35.5
    back, _ = read_horizonnet_json({"uv": _uv(rolled)}, H, W)
    np.testing.assert_allclose(back.corners, lay.corners, atol=1e-9)


def test_decreasing_u_order_is_reversed() -> None:
    lay = _layout()
    ccw = lay.corners[::-1]  # u decreasing: the file lists walls the other way round
    back, _ = read_horizonnet_json({"uv": _uv(np.roll(ccw, 1, axis=0))}, H, W)
    np.testing.assert_allclose(back.corners, lay.corners, atol=1e-9)


def test_u_wrapped_into_range() -> None:
    c = _layout().corners.copy()
    c[0, 0] = 3.25 + W  # u = 1.05 in normalised units: outside [0, 1], an error in the file's units
    with pytest.raises(ValueError, match=r"uv\[0\] = \[1.05.* is outside \[0, 1\]"):
        read_horizonnet_json({"uv": _uv(c)}, H, W)


def test_pair_u_mean_and_trust_floor() -> None:
    uv = _uv(_layout().corners)
    uv[0][0] += 0.5 / W  # ceiling u of corner 0 off by 0.5 px (within tolerance)
    both, info_b = read_horizonnet_json({"uv": uv}, H, W)
    floor, info_f = read_horizonnet_json({"uv": uv}, H, W, trust="floor")
    assert both.corners[0, 0] == pytest.approx(3.5)
    assert floor.corners[0, 0] == pytest.approx(3.25)
    assert info_b["trust"] == "both" and info_f["trust"] == "floor"


def test_pair_straddling_seam() -> None:
    c = np.array([[0.2, 9.0, 23.0], [20.0, 10.0, 22.0], [40.0, 9.5, 22.5]])
    uv = _uv(c)
    uv[0][0] = (W - 0.2) / W  # ceiling at u = 63.8, floor at u = 0.2: 0.4 px apart across the seam
    lay, _ = read_horizonnet_json({"uv": uv}, H, W)
    assert lay.corners[0, 0] == pytest.approx(0.0, abs=1e-9)


# ---------------------------------------------------------------- mirrored ceiling


def test_mirrored_ceiling_detected() -> None:
    floor_v = np.array([22.75, 21.0, 23.5, 21.25])
    c = _layout().corners.copy()
    c[:, 2] = floor_v
    c[:, 1] = H - floor_v + np.array([0.3, -0.6, 0.0, 0.9])  # within 1 px of the mirror
    lay, info = read_horizonnet_json({"uv": _uv(c)}, H, W, trust="floor")
    assert info["mirrored_ceiling"] is True and info["trust"] == "floor"
    np.testing.assert_allclose(lay.corners[:, 2], floor_v)
    c[2, 1] = H - floor_v[2] - 1.5
    _, info = read_horizonnet_json({"uv": _uv(c)}, H, W)
    assert info["mirrored_ceiling"] is False


# ---------------------------------------------------------------- malformed input


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda uv: uv[:-1], "odd number of points"),
        (lambda uv: uv[:4], "2 corner"),
        (lambda uv: [[uv[0][0] + 2 / W, uv[0][1]]] + uv[1:], "differ by more than 1"),
        (lambda uv: [[float("nan"), uv[0][1]]] + uv[1:], r"not valid JSON \(NaN is not a finite number\)"),
        (lambda uv: uv[:3] + [[uv[3][0], 1.2]] + uv[4:], r"outside \[0, 1\]"),
        (lambda uv: [uv[1], uv[0]] + uv[2:], "not above floor"),
        (lambda uv: [[uv[0][0], 0.6]] + uv[1:], "horizon"),
    ],
)
def test_malformed_json(tmp_path: Path, mutate, match: str) -> None:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"uv": mutate(_uv(_layout().corners))}))
    with pytest.raises(ValueError, match=match) as ei:
        read_horizonnet_json(p, H, W)
    assert "bad.json" in str(ei.value)


def test_malformed_json_structure(tmp_path: Path) -> None:
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(ValueError, match=r"x\.json: not valid JSON"):
        read_horizonnet_json(p, H, W)
    p.write_text(json.dumps({"z0": 50}))
    with pytest.raises(ValueError, match="missing key 'uv'"):
        read_horizonnet_json(p, H, W)
    p.write_text(json.dumps({"uv": [[0.1, 0.2, 0.3]]}))
    with pytest.raises(ValueError, match="number pairs"):
        read_horizonnet_json(p, H, W)
    p.write_text(json.dumps({"uv": _uv(_layout().corners), "z1": "low"}))
    with pytest.raises(ValueError, match="z1 must be a finite number"):
        read_horizonnet_json(p, H, W)
    with pytest.raises(ValueError, match="file not found"):
        read_horizonnet_json(tmp_path / "missing.json", H, W)
    with pytest.raises(ValueError, match="trust"):
        read_horizonnet_json({"uv": _uv(_layout().corners)}, H, W, trust="ceiling")  # type: ignore[arg-type]


# ---------------------------------------------------------------- label_cor


def test_label_cor_round_trip_float(tmp_path: Path) -> None:
    lay = _layout()
    p = write_label_cor(lay, tmp_path / "a.txt")
    lines = p.read_text().splitlines()
    assert len(lines) == 8 and lines[0] == "3.250000 7.000000" and lines[1] == "3.250000 22.750000"
    back = read_label_cor(p, H, W)
    np.testing.assert_allclose(back.corners, lay.corners, atol=1e-6, rtol=0)


def test_label_cor_round_trip_integer(tmp_path: Path) -> None:
    lay = _layout()
    p = write_label_cor(lay, tmp_path / "a.txt", decimals=0)
    assert p.read_text().splitlines()[0] == "3 7"
    back = read_label_cor(p, H, W)
    np.testing.assert_allclose(back.corners, lay.corners, atol=0.5 + 1e-9, rtol=0)


def test_label_cor_reads_integers_extra_columns_and_blank_lines(tmp_path: Path) -> None:
    p = tmp_path / "gt.txt"
    # listed in decreasing x, starting mid-way: must come out increasing from the smallest u
    p.write_text("40 9 1\n40 23 1\n\n20 10\n20 22\n5 11\n5 21\n55 8\n55 24\n")
    lay = read_label_cor(p, H, W)
    np.testing.assert_allclose(lay.corners[:, 0], [5, 20, 40, 55])
    np.testing.assert_allclose(lay.corners[0], [5, 11, 21])


def test_label_cor_pixel_offset(tmp_path: Path) -> None:
    lay = _layout()
    p = write_label_cor(lay, tmp_path / "a.txt", pixel_offset=0.5)
    assert p.read_text().splitlines()[0] == "2.750000 6.500000"
    np.testing.assert_allclose(read_label_cor(p, H, W, pixel_offset=0.5).corners, lay.corners, atol=1e-6)


def test_label_cor_malformed(tmp_path: Path) -> None:
    p = tmp_path / "bad.txt"
    p.write_text("1 2\n3\n")
    with pytest.raises(ValueError, match=r"bad\.txt: line 2"):
        read_label_cor(p, H, W)
    p.write_text("1 x\n")
    with pytest.raises(ValueError, match="two numbers"):
        read_label_cor(p, H, W)
    p.write_text("5 10\n5 22\n20 10\n20 22\n40 10\n")
    with pytest.raises(ValueError, match="odd number"):
        read_label_cor(p, H, W)
    p.write_text("5 10\n5 22\n20 10\n20 22\n40 10\n40 40\n")
    with pytest.raises(ValueError, match="outside"):
        read_label_cor(p, H, W)


# ---------------------------------------------------------------- atomic writes


@pytest.mark.parametrize("writer", ["json", "cor"])
def test_failed_write_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, writer: str) -> None:
    target = tmp_path / "out"
    target.write_text("old")

    def boom(src: str, dst: str) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(layout_io.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        if writer == "json":
            write_horizonnet_json(_layout(), target)
        else:
            write_label_cor(_layout(), target)
    assert target.read_text() == "old"
    assert sorted(os.listdir(tmp_path)) == ["out"]


def test_corner_pairs_helper_shape_errors() -> None:
    with pytest.raises(ValueError, match="2:1"):
        layout_from_corner_pairs(np.zeros((6, 2)), 32, 32)
    with pytest.raises(ValueError, match="shape"):
        layout_from_corner_pairs(np.zeros((6, 3)), H, W)


def test_occlusion_flags_round_trip_and_follow_reordering(tmp_path) -> None:
    H, W = 64, 128
    corners = np.array([[10.0, 20.0, 44.0], [40.0, 22.0, 42.0], [35.0, 25.0, 40.0], [90.0, 21.0, 43.0]])
    lay = Layout2D(corners, H, W, occluded=np.array([False, True, True, False]))
    path = write_horizonnet_json(lay, tmp_path / "occ.json")
    back, _ = read_horizonnet_json(path, H, W)
    np.testing.assert_allclose(back.corners, corners, atol=1e-9)
    assert back.occluded.tolist() == [False, True, True, False]
    # A file listing the corners the other way round, starting elsewhere: the flags move with their corners.
    data = json.loads(path.read_text())
    pairs = [data["uv"][2 * i : 2 * i + 2] for i in range(4)]
    order = [2, 1, 0, 3]
    rev = {"uv": [p for i in order for p in pairs[i]], "occluded": [data["occluded"][i] for i in order]}
    back2, _ = read_horizonnet_json(rev, H, W)
    np.testing.assert_allclose(back2.corners, corners, atol=1e-9)
    assert back2.occluded.tolist() == [False, True, True, False]
    # Files without occlusion flags (HorizonNet's own) stay loadable; bad flags are named.
    no_flags = write_horizonnet_json(Layout2D(corners, H, W), tmp_path / "plain.json")
    assert "occluded" not in json.loads(no_flags.read_text())
    with pytest.raises(ValueError, match="occluded"):
        read_horizonnet_json({"uv": data["uv"], "occluded": [True]}, H, W)


# ---------------------------------------------------------------- bounds (issue 20)


def test_layouts_of_more_than_max_corners_are_refused_before_parsing(tmp_path: Path) -> None:
    from layoutmvs.formats.validate import MAX_CORNERS

    n = MAX_CORNERS
    u = (np.arange(n) + 0.5) / n
    ok = [pt for x in u for pt in ([float(x), 0.3], [float(x), 0.7])]
    lay, _ = read_horizonnet_json({"uv": ok}, 512, 1024)
    assert lay.num_corners == MAX_CORNERS  # the bound itself is accepted
    many = [pt for x in (np.arange(10_000) + 0.5) / 10_000 for pt in ([float(x), 0.3], [float(x), 0.7])]
    p = tmp_path / "many.json"
    p.write_text(json.dumps({"uv": many}))
    with pytest.raises(ValueError, match=r"many\.json: uv: 20000 points \(10000 corners\), more than the 256"):
        read_horizonnet_json(p, 512, 1024)
    with pytest.raises(ValueError, match="257 corners, more than the 256"):
        layout_from_corner_pairs(np.array(ok + ok[:2]) * [1024, 512], 512, 1024, source="x")


def test_deep_or_non_finite_json_layouts_are_refused(tmp_path: Path) -> None:
    p = tmp_path / "deep.json"
    p.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match=r"deep\.json: JSON nested deeper than 64 levels"):
        read_horizonnet_json(p, H, W)
    with pytest.raises(ValueError, match=r"layout/p0\.json: JSON nested deeper"):  # named by ``source``
        read_horizonnet_json(p, H, W, source="layout/p0.json")
    p.write_text('{"uv": ' + json.dumps(_uv(_layout().corners)) + ', "z1": -Infinity}')
    with pytest.raises(ValueError, match="Infinity is not a finite number"):
        read_horizonnet_json(p, H, W)


def test_huge_label_cor_files_are_refused(tmp_path: Path) -> None:
    p = tmp_path / "big.txt"
    p.write_text("1 2\n" * 300_000)
    with pytest.raises(ValueError, match=r"big\.txt: \d+ bytes, more than"):
        read_label_cor(p, H, W)
