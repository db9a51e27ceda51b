"""Tests of ``layoutmvs import colmap`` (:mod:`layoutmvs.importers.colmap`, :mod:`layoutmvs.importers.sfm_import`).

Models are written here from known poses: EQUIRECTANGULAR cameras by a writer of COLMAP's documented text
format (images.txt: ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME``, world to camera, the camera's x right, y
down, z forward), converted to binary by pycolmap; panorama rigs built as COLMAP's ``panorama_sfm.py`` builds
them (``Rotation.from_euler("XY", [-pitch, -yaw])`` per virtual camera, the first the reference). Each tour is
put in a model frame with a random rotation, scale and offset; the poses must come back to 1e-6 (relative
poses; translations in the model's scale), every pose a yaw, and a world point must land on the pixel that
COLMAP's own EQUIRECTANGULAR projection gives.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from test_levelling import random_rotation, render, rx, rz

from layoutmvs.cli.main import main
from layoutmvs.formats.folder import read_scene
from layoutmvs.geometry.camera import project_points
from layoutmvs.importers.write import import_colmap

pycolmap = pytest.importorskip("pycolmap", reason="the 'colmap' extra (pycolmap) is not installed")
Rotation = pytest.importorskip("scipy.spatial.transform").Rotation


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of rotation matrix ``R`` (Shepperd's method)."""
    t = np.trace(R)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k]) * 2
        q = [0.0] * 4
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    return np.asarray(q)


def cv_pose(R_world_cam: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """COLMAP's ``cam_from_world`` of a camera given in this project's frame: its axes, one by one."""
    right, down, forward = -R_world_cam[:, 1], -R_world_cam[:, 2], R_world_cam[:, 0]
    R_cw = np.stack([right, down, forward])  # rows: the camera's axes in the world
    return R_cw, -R_cw @ centre


class Tour:
    """Upright panoramas (true poses, metres) and the model frame ``X_model = s Q X + d``."""

    def __init__(self, seed: int, n: int = 4, tilts_deg: tuple[float, ...] = ()) -> None:
        rng = np.random.default_rng(seed)
        self.R = [rz(a) for a in rng.uniform(-math.pi, math.pi, n)]
        for i, t in enumerate(tilts_deg):
            self.R[n - 1 - i] = self.R[n - 1 - i] @ rx(math.radians(t))
        self.c = [
            np.array([x, y, z])
            for x, y, z in zip(rng.uniform(-4, 4, n), rng.uniform(-4, 4, n), rng.uniform(1.2, 1.7, n), strict=True)
        ]
        self.Q, self.s, self.d = random_rotation(rng), float(np.exp(rng.uniform(-2.5, 2.5))), rng.normal(size=3) * 10
        self.names = [f"pano_{i:02d}.png" for i in range(n)]

    def model_pose(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        return self.Q @ self.R[i], self.s * self.Q @ self.c[i] + self.d

    def images(self, folder: Path, h: int = 32) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        for i, name in enumerate(self.names):
            Image.fromarray(render(self.R[i], h)).save(folder / name)
        return folder


def write_equirect_text(
    tour: Tour,
    folder: Path,
    size: tuple[int, int] = (64, 32),
    names: list[str] | None = None,
    model: str = "EQUIRECTANGULAR",
    poses: dict | None = None,
    points: np.ndarray | None = None,
) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    w, h = size
    params = f"{w} {h}" if model == "EQUIRECTANGULAR" else f"{w / 2} {w / 2} {h / 2} 0"  # SIMPLE_RADIAL: f cx cy k
    (folder / "cameras.txt").write_text(f"# CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n1 {model} {w} {h} {params}\n")
    lines = ["# IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME"]
    for i, name in enumerate(tour.names if names is None else names):
        R_cw, t = (poses or {}).get(i) or cv_pose(*tour.model_pose(i))
        q = quat_wxyz(R_cw)
        lines += [" ".join(repr(float(v)) for v in [*q, *t]).join([f"{i + 1} ", f" 1 {name}"]), ""]
    (folder / "images.txt").write_text("\n".join(lines) + "\n")
    pts = (
        [] if points is None else [f"{k + 1} {p[0]!r} {p[1]!r} {p[2]!r} 128 128 128 0.5" for k, p in enumerate(points)]
    )
    (folder / "points3D.txt").write_text("\n".join(pts) + "\n")
    return folder


def to_binary(text_dir: Path, out: Path) -> Path:
    out.mkdir(parents=True)
    pycolmap.Reconstruction(str(text_dir)).write_binary(str(out))
    return out


def check_poses(scene, tour: Tour, scale: float) -> None:
    """Every pose a yaw; relative poses equal the truth (rotations 1e-6, translations 1e-6 of the scale)."""
    T = {p.id: p.T_world_cam for p in scene.panoramas}
    G = []
    for i in range(len(tour.R)):
        g = np.eye(4)
        g[:3, :3], g[:3, 3] = tour.R[i], tour.c[i]
        G.append(g)
    ids = [n.rsplit(".", 1)[0] for n in tour.names]
    for pid in ids:
        np.testing.assert_allclose(T[pid][:3, 2], [0, 0, 1], atol=1e-9)
    for i in range(len(ids)):
        for j in range(len(ids)):
            rel = np.linalg.inv(T[ids[i]]) @ T[ids[j]]
            true = np.linalg.inv(G[i]) @ G[j]
            np.testing.assert_allclose(rel[:3, :3], true[:3, :3], atol=1e-6)
            np.testing.assert_allclose(rel[:3, 3], scale * true[:3, 3], atol=1e-6 * max(scale, 1.0))


@pytest.mark.parametrize("fmt", ["txt", "bin"])
@pytest.mark.parametrize("seed", [0, 1])
def test_equirectangular_model_poses_come_back(tmp_path: Path, fmt: str, seed: int) -> None:
    tour = Tour(seed)
    model = write_equirect_text(tour, tmp_path / "txt")
    if fmt == "bin":
        model = to_binary(model, tmp_path / "bin")
        assert not (model / "images.txt").exists()
    out = import_colmap(model, tour.images(tmp_path / "panos"), tmp_path / "scene")
    scene = read_scene(out)
    check_poses(scene, tour, tour.s)
    meta = scene.metadata
    assert (
        meta["source"] == "colmap"
        and scene.units == "unknown"
        and "units" not in meta
        and "own units" in meta["units_note"]
    )
    assert meta["levelling"]["resampled"] == {} and meta["levelling"]["tilt"]["max_deg"] < 1e-6
    np.testing.assert_allclose(meta["levelling"]["up_in_model"], tour.Q @ [0, 0, 1], atol=1e-9)
    # a world point lands where COLMAP's own EQUIRECTANGULAR camera puts it
    rec = pycolmap.Reconstruction(str(model))
    lev = meta["levelling"]
    R_lev, origin, s = np.asarray(lev["rotation"]), np.asarray(lev["origin_in_model"]), lev["scale"]
    X = tour.s * tour.Q @ np.array([1.3, -2.0, 0.4]) + tour.d
    for im in rec.images.values():
        cam = rec.cameras[im.camera_id]
        uv_colmap = cam.img_from_cam((im.cam_from_world() * X)[None])[0]
        T = scene.panorama(im.name.rsplit(".", 1)[0]).T_world_cam
        Xc = np.linalg.inv(T) @ np.append(s * R_lev @ (X - origin), 1.0)
        uv = project_points(torch.tensor(Xc[None, :3]), 32, 64)[0][0].numpy()
        du = (uv[0] - uv_colmap[0] + 32) % 64 - 32
        assert abs(du) < 1e-6 and abs(uv[1] - uv_colmap[1]) < 1e-6, (uv, uv_colmap)


def example_rotations(pitches: tuple[float, ...]) -> list[np.ndarray]:
    """``cams_from_pano_r`` of COLMAP's panorama_sfm.py: 4 yaws per pitch, positive pitches offset by 45 deg."""
    out = []
    for pitch in pitches:
        for yaw in np.linspace(0, 360, 4, endpoint=False) + (45.0 if pitch > 0 else 0.0):
            out.append(Rotation.from_euler("XY", [-pitch, -yaw], degrees=True).as_matrix())
    return out


def write_rig_model(
    tour: Tour, folder: Path, pitches: tuple[float, ...], fmt: str, model: str = "SIMPLE_PINHOLE"
) -> Path:
    rots = example_rotations(pitches)
    rec = pycolmap.Reconstruction()
    rig = pycolmap.Rig(rig_id=1)
    for i, R in enumerate(rots):
        cam = pycolmap.Camera.create_from_model_name(
            camera_id=i + 1, model_name=model, focal_length=16.0, width=32, height=32
        )
        rec.add_camera(cam)
        if i == 0:
            rig.add_ref_sensor(cam.sensor_id)
        else:
            rig.add_sensor(cam.sensor_id, pycolmap.Rigid3d(pycolmap.Rotation3d(R @ rots[0].T), np.zeros(3)))
    rec.add_rig(rig)
    image_id = 1
    for f, name in enumerate(tour.names):
        R_cw, t = cv_pose(*tour.model_pose(f))  # pano_from_world; the rig is the reference camera
        frame = pycolmap.Frame(frame_id=f + 1, rig_id=1)
        frame.rig_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(rots[0] @ R_cw), rots[0] @ t)
        for i in range(len(rots)):
            sensor = pycolmap.sensor_t(type=pycolmap.SensorType.CAMERA, id=i + 1)
            frame.add_data_id(pycolmap.data_t(sensor_id=sensor, id=image_id + i))
        rec.add_frame(frame)
        for i in range(len(rots)):
            rec.add_image(
                pycolmap.Image(name=f"pano_camera{i}/{name}", camera_id=i + 1, image_id=image_id, frame_id=f + 1)
            )
            image_id += 1
        rec.register_frame(f + 1)
    folder.mkdir(parents=True)
    (rec.write_text if fmt == "txt" else rec.write_binary)(str(folder))
    return folder


@pytest.mark.parametrize("pitches,fmt", [((-35.0, 0.0, 35.0), "bin"), ((0.0,), "txt"), ((-35.0, 35.0), "txt")])
def test_panorama_rig_comes_back_as_one_pose_per_panorama(tmp_path: Path, pitches: tuple, fmt: str) -> None:
    tour = Tour(3)
    model = write_rig_model(tour, tmp_path / "model", pitches, fmt)
    scene = read_scene(import_colmap(model, tour.images(tmp_path / "panos"), tmp_path / "scene", units="m"))
    assert sorted(scene.metadata["model_names"].values()) == tour.names
    assert scene.metadata["model_info"]["cameras"] == ["rig"] and "units_note" not in scene.metadata
    check_poses(scene, tour, tour.s)


def test_a_tilted_panorama_is_resampled_upright(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    tour = Tour(4, n=4, tilts_deg=(6.0,))
    model = write_equirect_text(tour, tmp_path / "model", size=(192, 96))
    panos = tour.images(tmp_path / "panos", h=96)
    args = ["import", "colmap", str(model), "--images", str(panos), "--out", str(tmp_path / "scene")]
    assert main([*args, "--no-resample"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "images.txt: image 4 'pano_03.png': tilted 6.00 degrees" in err, err
    assert not (tmp_path / "scene").exists()
    assert main([*args, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert list(summary["resampled"]) == ["pano_03"] and summary["resampled"]["pano_03"] == pytest.approx(6.0, abs=1e-6)
    scene = read_scene(tmp_path / "scene")
    # the scene's world is the true one turned about z: find the turn from an upright camera
    T0 = scene.panorama("pano_00").T_world_cam
    alpha = math.atan2(T0[1, 0], T0[0, 0]) - math.atan2(tour.R[0][1, 0], tour.R[0][0, 0])
    T3 = scene.panorama("pano_03").T_world_cam
    expected = render(rz(-alpha) @ T3[:3, :3], 96)  # the upright panorama, rendered in the true world
    got = scene.panorama("pano_03").image
    err = np.abs(got.astype(int) - expected.astype(int))
    assert err.mean() < 0.7 and err.max() <= 8, (err.mean(), err.max())
    assert scene.metadata["levelling"]["tilts_deg"]["pano_00"] < 1e-6


def test_max_width_downsamples_and_keeps_the_source(tmp_path: Path) -> None:
    tour = Tour(5, n=3)
    model = write_equirect_text(tour, tmp_path / "model", size=(256, 128))
    scene = read_scene(import_colmap(model, tour.images(tmp_path / "panos", h=128), tmp_path / "scene", max_width=128))
    for p in scene.panoramas:
        assert p.image.shape == (64, 128, 3)
        src = scene.metadata["image_sources"][p.id]
        assert src["width"] == 256 and src["height"] == 128 and src["resized_to"] == [128, 64]
        assert src["path"].endswith(f"panos/{p.id}.png")


def test_camera_height_is_recorded(tmp_path: Path) -> None:
    tour = Tour(6, n=3)
    model = write_equirect_text(tour, tmp_path / "model")
    out = import_colmap(model, tour.images(tmp_path / "panos"), tmp_path / "scene", camera_height=1.45)
    meta = read_scene(out).metadata
    assert meta["camera_height"] == 1.45 and "1.45 m above the floor" in meta["units_note"]


def refused(capsys: pytest.CaptureFixture, args: list[str], out: Path, expect: str) -> None:
    """``args`` exit 2 with one ``layoutmvs import: error:`` line holding ``expect``; nothing at ``out``."""
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("layoutmvs import: error: "), err
    assert expect in err, err
    assert not out.exists() and not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]


def test_bad_models_are_refused_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    tour = Tour(7, n=3)
    panos = tour.images(tmp_path / "panos")
    out = tmp_path / "scene"

    def run(model: Path, *extra: str) -> list[str]:
        return ["import", "colmap", str(model), "--images", str(panos), "--out", str(out), *extra]

    # cameras of another model
    m = write_equirect_text(tour, tmp_path / "radial", model="SIMPLE_RADIAL")
    refused(
        capsys, run(m), out, "images.txt: image 1 'pano_00.png': camera 1 is SIMPLE_RADIAL; expected EQUIRECTANGULAR"
    )
    # a perspective rig: the virtual cameras must be pinhole
    m = write_rig_model(tour, tmp_path / "rig_radial", (0.0,), "bin", model="SIMPLE_RADIAL")
    refused(capsys, run(m), out, "camera 1 is SIMPLE_RADIAL in a rig of 4 cameras")
    # no panorama at all: an empty model
    m = write_equirect_text(tour, tmp_path / "empty", names=[])
    refused(capsys, run(m), out, "images.txt: no panorama image found (0 images")
    # a camera 40 degrees off the others: not a levelled capture
    tilted = Tour(7, n=3, tilts_deg=(40.0,))
    m = write_equirect_text(tilted, tmp_path / "tilted")
    refused(capsys, run(m), out, "image 3 'pano_02.png': its up is 40.0 degrees from the tour's up")
    # a NaN pose (binary: the text reader refuses 'nan' itself)
    poses = {1: (np.full((3, 3), np.nan), np.zeros(3))}
    m = write_equirect_text(tour, tmp_path / "nan_txt", poses={1: (np.eye(3), np.zeros(3))})
    rec = pycolmap.Reconstruction(str(m))
    rec.frames[2].rig_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([np.nan, 0, 0, 1.0])), np.zeros(3))
    (tmp_path / "nan").mkdir()
    rec.write_binary(str(tmp_path / "nan"))
    refused(capsys, run(tmp_path / "nan"), out, "images.bin: image 2 'pano_01.png': the pose is not finite")
    m = write_equirect_text(tour, tmp_path / "nan_text", poses=poses)
    assert "nan" in (m / "images.txt").read_text()
    refused(capsys, run(m), out, "images.txt: image 2 'pano_01.png': the pose is not finite")
    # duplicate names, and two names giving one id
    m = write_equirect_text(tour, tmp_path / "dup", names=["pano_00.png", "pano_01.png", "pano_00.png"])
    refused(capsys, run(m), out, "image 3 'pano_00.png': duplicate panorama name")
    Image.open(panos / "pano_00.png").save(panos / "pano_00.jpg")
    m = write_equirect_text(tour, tmp_path / "dup_id", names=["pano_00.png", "pano_01.png", "pano_00.jpg"])
    refused(
        capsys, run(m), out, "image 1 'pano_00.png': duplicate panorama: image 3 'pano_00.jpg' has the id 'pano_00'"
    )
    # an image missing from --images, a name out of it, a folder that is no model, a bad option
    m = write_equirect_text(tour, tmp_path / "missing", names=["pano_00.png", "pano_01.png", "nope.png"])
    refused(capsys, run(m), out, "image 3 'nope.png': image not found in --images")
    m = write_equirect_text(tour, tmp_path / "outside", names=["pano_00.png", "pano_01.png", "../x.png"])
    refused(capsys, run(m), out, "holds '..'")
    refused(capsys, run(tmp_path / "panos"), out, "not a COLMAP model (expected cameras.bin and images.bin")
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "cameras.txt").write_text("1 EQUIRECTANGULAR sixty-four 32 64 32\n")
    (tmp_path / "garbage" / "images.txt").write_text("")
    refused(
        capsys, run(tmp_path / "garbage"), out, "cameras.txt: camera 1: width: expected an integer, got 'sixty-four'"
    )
    m = write_equirect_text(tour, tmp_path / "good")
    refused(capsys, run(m, "--camera-height", "-1"), out, "--camera-height: expected metres")
    refused(capsys, run(m, "--max-width", "100000"), out, "--max-width")
    # and the good model imports
    assert main(run(m)) == 0 and out.is_dir()


def test_without_pycolmap_one_line_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    import sys

    tour = Tour(8, n=2)
    m = write_equirect_text(tour, tmp_path / "model")
    monkeypatch.setitem(sys.modules, "pycolmap", None)
    out = tmp_path / "scene"
    refused(
        capsys,
        ["import", "colmap", str(m), "--images", str(tour.images(tmp_path / "panos")), "--out", str(out)],
        out,
        "needs pycolmap, the optional extra 'colmap'",
    )
