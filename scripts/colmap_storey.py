"""pycolmap's global mapper on a synthetic storey, against the truth (docs/benchmarks.md, "The floor search").

Usage: ``python scripts/colmap_storey.py STOREY WORK`` (STOREY: a folder of ``layoutmvs generate --storey``;
WORK: a scratch folder, replaced). SIFT (at most 8192 features) on the panoramas as one EQUIRECTANGULAR camera,
exhaustive matching, ``pycolmap.global_mapping``; per model, its registered panoramas and the median / 90th
percentile camera position error in camera heights after a 3D similarity (Umeyama) onto the truth. Prints JSON.
Needs the ``colmap`` extra (pycolmap)."""

from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import pycolmap

from layoutmvs.formats.folder import read_scene


def _errors(est: np.ndarray, true: np.ndarray) -> np.ndarray:
    ms, md = est.mean(0), true.mean(0)
    xs, xd = est - ms, true - md
    U, D, Vt = np.linalg.svd(xd.T @ xs / len(est))
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    s = np.trace(np.diag(D) @ S) / ((xs**2).sum() / len(est))
    return np.asarray(np.linalg.norm(s * xs @ R.T + md - true, axis=1))


def main(folder: Path, work: Path) -> dict:
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    db = work / "database.db"
    t0 = time.perf_counter()
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "EQUIRECTANGULAR"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = 8192
    cpu = pycolmap.Device.cpu
    pycolmap.extract_features(
        db, folder / "rgb", camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
        extraction_options=extraction, device=cpu,
    )  # fmt: skip
    pycolmap.match_exhaustive(db, device=cpu)
    models = pycolmap.global_mapping(db, folder / "rgb", work / "sparse")
    seconds = time.perf_counter() - t0
    truth = read_scene(folder, load_images=False)
    cam_h = float(np.median([p.T_world_cam[2, 3] for p in truth.panoramas])) - float(
        np.median([r.floor_z for r in truth.rooms])
    )
    poses = {p.id: p.T_world_cam for p in truth.panoramas}
    out: dict = {"storey": folder.name, "panoramas": len(poses), "seconds_per_panorama": round(seconds / len(poses), 3)}
    rows = []
    for model in models.values() if hasattr(models, "values") else models:
        ids = [Path(im.name).stem for im in model.images.values()]
        est = np.array([np.asarray(im.projection_center(), dtype=float) for im in model.images.values()])
        row: dict = {"registered": len(ids)}
        if len(ids) >= 3:
            err = _errors(est, np.array([poses[i][:3, 3] / cam_h for i in ids]))
            row["median_position_error"] = round(float(np.median(err)), 4)
            row["p90_position_error"] = round(float(np.percentile(err, 90)), 4)
        rows.append(row)
    out["models"] = sorted(rows, key=lambda r: -r["registered"])
    return out


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]), Path(sys.argv[2]))))
