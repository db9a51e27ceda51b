"""Tests of ``layoutmvs import opensfm`` (:mod:`layoutmvs.importers.opensfm`).

``reconstruction.json`` files are written here from known poses (OpenSfM's format: shots with the axis-angle
``rotation`` and the ``translation`` of world to camera, the camera x right, y down, z forward; scipy's
rotation vector), in a model frame with a random rotation, scale and offset. The poses must come back to 1e-6
and a world point must land on the pixel of OpenSfM's spherical projection (its normalised coordinates
``(lon / 2 pi, -lat / 2 pi)`` of the image width, origin at the image centre).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from test_colmap import Tour, check_poses, cv_pose, refused

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import read_scene
from layoutmvs.geometry.camera import project_points
from layoutmvs.importers.opensfm import axis_angle_matrix
from layoutmvs.importers.write import import_opensfm

Rotation = pytest.importorskip("scipy.spatial.transform").Rotation


def reconstruction(tour: Tour, projection: str = "spherical", size: tuple[int, int] = (64, 32)) -> dict:
    cam = f"v2 unknown unknown {size[0]} {size[1]} {projection} 0"
    shots = {}
    for i, name in enumerate(tour.names):
        R_cw, t = cv_pose(*tour.model_pose(i))
        shots[name] = {
            "camera": cam,
            "rotation": Rotation.from_matrix(R_cw).as_rotvec().tolist(),
            "translation": t.tolist(),
            "capture_time": 0.0,
            "gps_dop": 999999.0,
        }
    points = {"1": {"color": [1, 2, 3], "coordinates": (tour.s * tour.Q @ [0, 0, 0.0] + tour.d).tolist()}}
    return {
        "cameras": {cam: {"projection_type": projection, "width": size[0], "height": size[1]}},
        "shots": shots,
        "points": points,
    }


def write(path: Path, recs: list, text: str | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text if text is not None else json.dumps(recs))
    return path


def opensfm_pixel(X_cam: np.ndarray, w: int, h: int) -> np.ndarray:
    """OpenSfM's spherical projection, then its normalised coordinates to continuous pixels."""
    x, y, z = X_cam
    lon = math.atan2(x, z)
    lat = math.atan2(-y, math.hypot(x, z))
    xn, yn = lon / (2 * math.pi), -lat / (2 * math.pi)
    size = max(w, h)
    return np.array([xn * size + w / 2, yn * size + h / 2])


def test_axis_angle_matrix_is_scipys() -> None:
    rng = np.random.default_rng(0)
    for r in [*rng.normal(size=(10, 3)), np.zeros(3), np.array([math.pi, 0, 0])]:
        np.testing.assert_allclose(axis_angle_matrix(r), Rotation.from_rotvec(r).as_matrix(), atol=1e-12)


@pytest.mark.parametrize("seed,projection", [(0, "spherical"), (1, "equirectangular"), (2, "spherical")])
def test_poses_come_back(tmp_path: Path, seed: int, projection: str) -> None:
    tour = Tour(seed)
    path = write(tmp_path / "sfm" / "reconstruction.json", [reconstruction(tour, projection)])
    out = import_opensfm(path, tour.images(tmp_path / "panos"), tmp_path / "scene")
    scene = read_scene(out)
    check_poses(scene, tour, tour.s)
    meta = scene.metadata
    assert meta["source"] == "opensfm" and meta["model_info"]["points"] == 1 and "notes" not in meta
    lev = meta["levelling"]
    R_lev, origin, s = np.asarray(lev["rotation"]), np.asarray(lev["origin_in_model"]), lev["scale"]
    X = tour.s * tour.Q @ np.array([-0.7, 2.5, 2.1]) + tour.d
    for i, name in enumerate(tour.names):
        R_cw, t = cv_pose(*tour.model_pose(i))
        expected = opensfm_pixel(R_cw @ X + t, 64, 32)
        T = scene.panorama(name.rsplit(".", 1)[0]).T_world_cam
        Xc = np.linalg.inv(T) @ np.append(s * R_lev @ (X - origin), 1.0)
        uv = project_points(torch.tensor(Xc[None, :3]), 32, 64)[0][0].numpy()
        du = (uv[0] - expected[0] + 32) % 64 - 32
        assert abs(du) < 1e-6 and abs(uv[1] - expected[1]) < 1e-6, (uv, expected)


def test_which_reconstruction_and_the_others_noted(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    a, b = Tour(3), Tour(4, n=3)
    path = write(tmp_path / "r.json", [reconstruction(a), reconstruction(b)])
    panos = a.images(tmp_path / "panos")
    args = ["import", "opensfm", str(path), "--images", str(panos), "--out", str(tmp_path / "s1"), "--units", "m"]
    assert main([*args, "--reconstruction", "1"]) == 0
    captured = capsys.readouterr()
    assert "reconstruction(s) 0 (4 shots) left out" in captured.err and "3 panorama(s), units m" in captured.out
    scene = read_scene(tmp_path / "s1")
    check_poses(scene, b, b.s)
    assert scene.metadata["model_info"]["reconstruction"] == 1


def test_bad_reconstructions_are_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    tour = Tour(5, n=3)
    panos = tour.images(tmp_path / "panos")
    out = tmp_path / "scene"

    def run(path: Path, *extra: str) -> list[str]:
        return ["import", "opensfm", str(path), "--images", str(panos), "--out", str(out), *extra]

    good = reconstruction(tour)
    # another projection
    path = write(tmp_path / "persp.json", [reconstruction(tour, "perspective")])
    refused(capsys, run(path), out, "persp.json: shot 'pano_00.png': camera 'v2 unknown unknown 64 32 perspective 0' ")
    # a NaN pose (OpenSfM's json writes NaN literally)
    rec = json.loads(json.dumps(good))
    rec["shots"]["pano_01.png"]["rotation"][1] = float("nan")
    path = write(tmp_path / "nan.json", [rec])
    assert "NaN" in path.read_text()
    refused(capsys, run(path), out, "nan.json: shot 'pano_01.png': rotation: the pose is not finite")
    # two shots of one name (a key given twice)
    text = json.dumps([good])
    shot = json.dumps(good["shots"]["pano_00.png"])
    text = text.replace('"shots": {', f'"shots": {{"pano_02.png": {shot}, ', 1)
    path = write(tmp_path / "dup.json", [], text=text)
    refused(capsys, run(path), out, "dup.json: duplicate name 'pano_02.png'")
    # no shots, no list, a missing camera, a translation that is not three numbers
    refused(capsys, run(write(tmp_path / "empty.json", [{"cameras": {}, "shots": {}}])), out, "no panorama image found")
    refused(capsys, run(write(tmp_path / "obj.json", [], text=json.dumps(good))), out, "a list of reconstructions")
    rec = json.loads(json.dumps(good))
    rec["shots"]["pano_00.png"]["camera"] = "other"
    refused(capsys, run(write(tmp_path / "cam.json", [rec])), out, "shot 'pano_00.png': camera 'other' is not in")
    rec = json.loads(json.dumps(good))
    rec["shots"]["pano_02.png"]["translation"] = [1, 2]
    refused(capsys, run(write(tmp_path / "t.json", [rec])), out, "shot 'pano_02.png': translation: expected three")
    # ups that disagree: not a levelled capture
    tilted = Tour(5, n=3, tilts_deg=(25.0,))
    refused(capsys, run(write(tmp_path / "tilt.json", [reconstruction(tilted)])), out, "image 'pano_02.png': its up")
    # --reconstruction out of range, an image missing
    refused(
        capsys,
        run(write(tmp_path / "g.json", [good]), "--reconstruction", "3"),
        out,
        "--reconstruction: expected 0 to 0",
    )
    (panos / "pano_01.png").unlink()
    refused(capsys, run(tmp_path / "g.json"), out, "image 'pano_01.png': image not found in --images")


def test_a_small_tilt_is_kept_and_a_larger_one_resampled(tmp_path: Path) -> None:
    tour = Tour(6, n=5, tilts_deg=(1.0, 4.0))  # three upright panoramas: the tour's up is theirs
    path = write(tmp_path / "r.json", [reconstruction(tour)])
    scene = read_scene(import_opensfm(path, tour.images(tmp_path / "panos"), tmp_path / "scene", level_tol_deg=2.0))
    lev = scene.metadata["levelling"]
    assert list(lev["resampled"]) == ["pano_03"]  # tilted 4 degrees; pano_04 (1 degree) keeps its pixels
    assert lev["tilts_deg"]["pano_04"] == pytest.approx(1.0, abs=1e-6)
    assert lev["resampled"]["pano_03"] == pytest.approx(4.0, abs=1e-6)
    original = np.asarray(Image.open(tmp_path / "panos" / "pano_04.png"))
    assert np.array_equal(scene.panorama("pano_04").image, original)
    tilted = np.asarray(Image.open(tmp_path / "panos" / "pano_03.png"))
    assert not np.array_equal(scene.panorama("pano_03").image, tilted)
