"""Cross-check of two independent parts: the synthetic renderer and the layout homography.

For generated rooms (textured, furnished, non-Manhattan included), warping a source view into the
reference with the renderer's own ground-truth element planes must reproduce the reference wherever the
reference sees the layout (not furniture) and the source sees the same point (its full range agrees with
the range to that point). A 10 % wrong plane must do clearly worse. The two parts share only DESIGN.md's
conventions, so a sign or frame error in either shows up here.
"""

from __future__ import annotations

import numpy as np
import torch

from layoutmvs.geometry import (
    bearing_grid,
    layout_homography_grids,
    pixel_to_normalized,
    project_points,
    relative_pose,
    sample_equirect,
    warp_volume,
)
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene


def _warp_error(scene, ref_i: int, src_i: int, scale: float = 1.0) -> tuple[float, int]:
    ref, src = scene.panoramas[ref_i], scene.panoramas[src_i]
    H, W = ref.image.shape[:2]
    planes = torch.as_tensor(ref.extras["element_planes"], dtype=torch.float64)  # (E, 4): n, d
    index = torch.as_tensor(ref.extras["element_index"].astype(np.int64))[None]
    T_src_ref = relative_pose(torch.as_tensor(src.T_world_cam)[None, None], torch.as_tensor(ref.T_world_cam)[None])
    grids, valid = layout_homography_grids(planes[None, :, :3], index, planes[None, :, 3:] * scale, T_src_ref)
    src_img = torch.as_tensor(src.image, dtype=torch.float64).permute(2, 0, 1)[None, None] / 255.0
    ref_img = torch.as_tensor(ref.image, dtype=torch.float64).permute(2, 0, 1) / 255.0
    warped = warp_volume(src_img, grids, valid)[0, 0, :, 0]
    # Visibility, computed from the renderer's range maps: the reference sees layout (not furniture) and
    # the source sees the same point (its full range there equals the distance to the point).
    b = bearing_grid(H, W, dtype=torch.float64)[0].permute(1, 2, 0)
    ref_layout = torch.as_tensor(ref.layout_depth, dtype=torch.float64)
    ref_full = torch.as_tensor(ref.depth, dtype=torch.float64)
    X = b * ref_layout[..., None]
    T = T_src_ref[0, 0]
    Xs = X @ T[:3, :3].T + T[:3, 3]
    uv, r_src = project_points(Xs, H, W)
    src_full = torch.as_tensor(src.depth, dtype=torch.float64)[None, None]
    g = pixel_to_normalized(uv, H, W)[None]
    seen = sample_equirect(src_full, g, mode="nearest")[0, 0]
    mask = valid[0, 0, 0] & ((ref_full - ref_layout).abs() < 1e-3) & ((seen - r_src).abs() < 0.02 * r_src)
    err = (warped - ref_img).abs().mean(0)[mask]
    return float(err.mean()), int(mask.sum())


def test_true_planes_reproduce_reference_on_generated_rooms():
    # Smooth procedural textures at 64 x 128: the warp with the true planes is off by bilinear interpolation
    # only (measured mean |error| 0.005-0.023 on colours in [0, 1]); a 10 % wrong plane does worse.
    cfg = GeneratorConfig(preset="furnished", height=64, views_min=2, views_max=3, supersample=1, smooth_textures=True)
    for index in range(3):
        scene = generate_scene(7, index, cfg)
        good, n = _warp_error(scene, 0, 1)
        bad, _ = _warp_error(scene, 0, 1, scale=1.1)
        assert n > 500, (index, n)
        assert good < 0.03, (index, good)
        assert bad > good, (index, good, bad)


def test_photometric_error_is_smallest_at_the_true_planes():
    # Photographed and procedural textures at 128 x 256: scaling every true plane distance by s in
    # [0.8, 1.2] (step 0.02), the error is smallest at s = 1 exactly.
    cfg = GeneratorConfig(preset="textured", height=128, views_min=2, views_max=3, supersample=1)
    scales = np.round(np.arange(0.8, 1.2001, 0.02), 3)
    for index in range(3):
        scene = generate_scene(7, index, cfg)
        errors = [_warp_error(scene, 0, 1, float(s))[0] for s in scales]
        assert scales[int(np.argmin(errors))] == 1.0, (index, dict(zip(scales.tolist(), errors, strict=True)))
