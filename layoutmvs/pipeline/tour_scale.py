"""The tour's metric scale for an SfM model in unknown units (``layoutmvs tour --camera-height``): a probe
reconstruction measures the cameras' height in the model's units (:func:`metric_scale`)."""

from __future__ import annotations

import dataclasses
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .tour import TourConfig

__all__ = ["ScaleProbe", "metric_scale", "scene_positions"]


def scene_positions(scene_dir: Path) -> tuple[np.ndarray, Any]:
    """``((N, 3) camera positions, the scene)`` of a scene folder (read without images)."""
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.folder import read_scene

    scene = read_scene(scene_dir, load_images=False)
    return np.array([p.T_world_cam[:3, 3] for p in scene.panoramas], dtype=np.float64).reshape(-1, 3), scene


@dataclass(frozen=True)
class ScaleProbe:
    """What :func:`metric_scale` measured: the factor, the probe's median camera height (scene units) and
    the median distance between neighbouring cameras."""

    scale: float
    probe_camera_height: float
    camera_spacing: float


def metric_scale(scene_dir: Path, cfg: TourConfig, wide: bool) -> ScaleProbe:
    """The factor that makes an SfM tour in unknown units metric, from its known camera height.

    A probe reconstruction (the floor consensus, no room solve) measures the cameras' height above the
    floor in the scene's units; the scale is ``camera_height`` over its median. ``wide``: in the model's
    own units, photometric at 128 rows with camera-height hypotheses from 1/20 to 2 times the median
    distance between neighbouring cameras (which holds every indoor tour's camera height); it is a few
    per cent off, so the tour then probes again, at that scale, with the reconstruction's own method and
    options (``wide=False``), and multiplies the two. A method that does not measure lengths (no source
    views: ``mono`` and the like) never probes: the second probe is then ``photometric``.
    """
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.methods.registry import method_spec

    from .reconstruct import reconstruct_scene

    pos = scene_positions(scene_dir)[0]
    if len(pos) < 2:
        raise ValueError("--camera-height: a tour in unknown units needs at least 2 panoramas to find its scale")
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.diag(np.full(len(pos), np.inf))
    spacing = float(np.median(d.min(axis=1)))
    if not (math.isfinite(spacing) and spacing > 0):
        raise ValueError("--camera-height: the panoramas share one position; the tour's scale cannot be found")
    rc = cfg.reconstruct
    probe_cfg = dataclasses.replace(
        rc, room_solve=dataclasses.replace(rc.room_solve, enabled=False), overwrite=False, strict=False
    )
    if wide:
        options = {"height": 128, "scale_range": [spacing / 20.0, spacing * 2.0], "num_hypotheses": 96}
        probe_cfg = dataclasses.replace(probe_cfg, method="photometric", options=options, ckpt=None)
    elif not method_spec(rc.method).needs_sources:  # measures nothing: it would give its own height, H / 1.6
        options = {k: v for k, v in (rc.options or {}).items() if k == "height"}  # the others are its own
        probe_cfg = dataclasses.replace(probe_cfg, method="photometric", options=options, ckpt=None)
    with tempfile.TemporaryDirectory(prefix="layoutmvs-tour-scale-") as tmp:
        probe = reconstruct_scene(scene_dir, Path(tmp) / "probe", probe_cfg, progress=False)
    heights = [v.camera_height for v in probe.views]
    if not heights:
        raise ValueError("--camera-height: no panorama of the probe reconstruction measured its camera height")
    h = float(np.median(heights))
    assert cfg.camera_height is not None  # only called with a known camera height
    return ScaleProbe(float(cfg.camera_height) / h, round(h, 6), spacing)
