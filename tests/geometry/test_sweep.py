"""Layout homography and sphere sweep: shapes, hand-computed warps, gradients, chunking, bad input."""

from __future__ import annotations

import math

import pytest
import torch

from layoutmvs.geometry import (
    bearing_grid,
    element_hypothesis_map,
    element_normal_map,
    layout_homography_grids,
    pixel_grid,
    pixel_to_normalized,
    plane_sweep_grids,
    se3_exp,
    sphere_sweep_grids,
    sweep_volume,
    warp_volume,
    yaw_pose,
)

H, W = 8, 16


def _elements(batch: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """Ceiling (upper rows), floor (lower rows), four walls by quarter of columns in the middle rows.

    Each wall normal points at the centre longitude of its quarter (3pi/4, pi/4, -pi/4, -3pi/4), so every
    pixel faces its plane.
    """
    c = 1 / math.sqrt(2)
    normals = torch.tensor([[0, 0, 1], [0, 0, -1], [-c, c, 0], [c, c, 0], [c, -c, 0], [-c, -c, 0]], dtype=dtype)[
        None
    ].repeat(batch, 1, 1)
    index = torch.empty(batch, H, W, dtype=torch.int64)
    index[:, : H // 4] = 0
    index[:, -H // 4 :] = 1
    quarter = torch.arange(W) // (W // 4) + 2  # walls 2..5 by column quarter (not physical, just a partition)
    index[:, H // 4 : -H // 4] = quarter
    return normals, index


@pytest.mark.parametrize("batch", [1, 2, 3])
def test_shapes_and_dtypes(batch, dtype):
    normals, index = _elements(batch, dtype)
    K, D = 2, 5
    T = yaw_pose(torch.rand(batch, K, dtype=dtype), torch.rand(batch, K, 3, dtype=dtype))
    hyp = torch.linspace(0.5, 4, D, dtype=dtype)[None].repeat(batch, 1)
    grids, valid = layout_homography_grids(normals, index, hyp, T)
    assert grids.shape == (batch, K, D, H, W, 2) and grids.dtype == dtype
    assert valid.shape == (batch, K, D, H, W) and valid.dtype == torch.bool
    g2, v2 = sphere_sweep_grids(H, W, hyp, T)
    assert g2.shape == grids.shape and v2.shape == valid.shape
    feats = torch.randn(batch, K, 3, H // 2, W // 2, dtype=dtype)
    vol = warp_volume(feats, grids, valid)
    assert vol.shape == (batch, K, 3, D, H, W) and vol.dtype == dtype
    # Batch consistency: each batch item alone gives the same result.
    for b in range(batch):
        gb, vb = layout_homography_grids(normals[b : b + 1], index[b : b + 1], hyp[b : b + 1], T[b : b + 1])
        torch.testing.assert_close(gb, grids[b : b + 1])
        assert torch.equal(vb, valid[b : b + 1])


def test_element_maps_gather():
    normals, index = _elements(2, torch.float64)
    index[1, 0, 0] = -1
    nmap, mask = element_normal_map(normals, index)
    assert nmap.shape == (2, 3, H, W)
    for b, i, j in [(0, 0, 0), (0, H - 1, 3), (0, 3, 5), (0, 3, 13), (1, 5, 9)]:
        e = index[b, i, j].item()
        torch.testing.assert_close(nmap[b, :, i, j], normals[b, e])
    assert not mask[1, 0, 0] and nmap[1, :, 0, 0].abs().sum() == 0
    hyp = torch.arange(6 * 4, dtype=torch.float64).reshape(1, 6, 4).repeat(2, 1, 1)
    hmap = element_hypothesis_map(hyp, index)
    assert hmap.shape == (2, 4, H, W)
    torch.testing.assert_close(hmap[0, :, 3, 13], hyp[0, index[0, 3, 13]])


def test_identity_pose_maps_every_pixel_to_itself(dtype):
    normals, index = _elements(1, dtype)
    T = torch.eye(4, dtype=dtype)[None, None]
    hyp = torch.tensor([[0.7, 2.0, 5.0]], dtype=dtype)
    own = pixel_to_normalized(pixel_grid(H, W, dtype=dtype), H, W)  # (1, H, W, 2)
    for grids, valid in (layout_homography_grids(normals, index, hyp, T), sphere_sweep_grids(H, W, hyp, T)):
        g = grids[0, 0]
        ok = valid[0, 0]
        # Compare where valid (layout rays parallel to their plane are invalid), modulo the seam.
        diff = (g - own[0][None]).abs()
        diff[..., 0] = torch.minimum(diff[..., 0], 2 - diff[..., 0])
        assert diff[ok].max() < 1e-5
        assert ok.all()


def test_hand_computed_floor_warp():
    # Reference camera at the origin looking along +x, floor 1.5 m below. Pixel at the image centre column,
    # 45 degrees down, sees the floor point (1.5, 0, -1.5). A source camera 1 m along +y (yaw 0) sees it at
    # (1.5, -1.0, -1.5): longitude atan2(-1, 1.5), latitude atan2(-1.5, hypot(1.5, 1)).
    dtype = torch.float64
    b = torch.tensor([[1 / math.sqrt(2), 0.0, -1 / math.sqrt(2)]], dtype=dtype)
    bearings = b.T.reshape(1, 3, 1, 1)
    normals = torch.tensor([0.0, 0.0, -1.0], dtype=dtype).reshape(1, 3, 1, 1)
    T_world_src = yaw_pose(torch.zeros(1, 1, dtype=dtype), torch.tensor([[[0.0, 1.0, 0.0]]], dtype=dtype))
    T_src_ref = torch.linalg.inv(T_world_src)
    grids, valid = plane_sweep_grids(bearings, normals, torch.tensor([[1.5]], dtype=dtype), T_src_ref)
    theta = math.atan2(-1.0, 1.5)
    phi = math.atan2(-1.5, math.hypot(1.5, 1.0))
    expected = torch.tensor([-theta / math.pi, -2 * phi / math.pi], dtype=dtype)
    torch.testing.assert_close(grids[0, 0, 0, 0, 0], expected)
    assert valid.all()


def test_validity_mask():
    dtype = torch.float64
    normals, index = _elements(1, dtype)
    index[0, 0, :3] = -1
    T_world_src = yaw_pose(torch.zeros(1, 1, dtype=dtype), torch.tensor([[[0.0, 0.0, 1.0]]], dtype=dtype))
    T_src_ref = torch.linalg.inv(T_world_src)
    hyp = torch.tensor([[1.0, 2.0]], dtype=dtype)
    grids, valid = layout_homography_grids(normals, index, hyp, T_src_ref)
    assert not valid[0, 0, :, 0, :3].any()  # no element
    assert valid[0, 0, :, 1:].all()  # every other pixel faces its plane
    # A wall pixel whose normal points away from its ray (n . b <= 0) is invalid.
    away = normals.clone()
    away[0, 2:] = -away[0, 2:]
    _, valid_away = layout_homography_grids(away, index, hyp, T_src_ref)
    walls = index[0] >= 2
    assert not valid_away[0, 0, :, walls].any() and valid_away[0, 0, :, 1:][:, ~walls[1:]].all()
    # Ceiling at distance 1 with the source exactly 1 m above the reference: the pixel straight up
    # would land on the source centre (range 0) -> invalid. Use a single-pixel sweep to hit it exactly.
    up = torch.tensor([0.0, 0.0, 1.0], dtype=dtype).reshape(1, 3, 1, 1)
    g, v = plane_sweep_grids(up, up, torch.tensor([[1.0, 2.0]], dtype=dtype), T_src_ref)
    assert v[0, 0, :, 0, 0].tolist() == [False, True]
    assert torch.isfinite(g).all()


def test_per_element_hypotheses_equal_shared_when_equal():
    normals, index = _elements(2, torch.float64)
    T = yaw_pose(torch.rand(2, 3, dtype=torch.float64), torch.rand(2, 3, 3, dtype=torch.float64))
    hyp = torch.linspace(0.5, 3.0, 4, dtype=torch.float64)[None].repeat(2, 1)
    shared = layout_homography_grids(normals, index, hyp, T)
    per = layout_homography_grids(normals, index, hyp[:, None].repeat(1, 6, 1), T)
    torch.testing.assert_close(shared[0], per[0])
    assert torch.equal(shared[1], per[1])


def test_sphere_sweep_is_plane_sweep_with_bearing_normals():
    T = yaw_pose(torch.rand(1, 2, dtype=torch.float64), torch.rand(1, 2, 3, dtype=torch.float64))
    hyp = torch.tensor([[0.5, 1.0, 3.0]], dtype=torch.float64)
    b = bearing_grid(H, W, dtype=torch.float64)
    g1, v1 = sphere_sweep_grids(H, W, hyp, T)
    g2, v2 = plane_sweep_grids(b, b, hyp, T)  # n := b gives n . b = 1
    torch.testing.assert_close(g1, g2)
    assert torch.equal(v1, v2)


def test_chunked_equals_whole_and_reduce():
    dtype = torch.float64
    normals, index = _elements(1, dtype)
    T = yaw_pose(torch.rand(1, 2, dtype=dtype), torch.rand(1, 2, 3, dtype=dtype))
    hyp = torch.linspace(0.5, 3.0, 7, dtype=dtype)[None]
    feats = torch.randn(1, 2, 4, H, W, dtype=dtype)
    grids, valid = layout_homography_grids(normals, index, hyp, T)
    whole = warp_volume(feats, grids, valid)
    torch.testing.assert_close(warp_volume(feats, grids, valid, chunk_size=3), whole)
    nmap, mask = element_normal_map(normals, index)
    b = bearing_grid(H, W, dtype=dtype)
    vol, v = sweep_volume(feats, b, nmap, hyp, T, chunk_size=2)
    torch.testing.assert_close(vol * mask[:, None, None, None], whole)

    def variance(chunk: torch.Tensor, ok: torch.Tensor, sl: slice) -> torch.Tensor:
        return chunk.var(dim=1, unbiased=False)

    red, _ = sweep_volume(feats, b, nmap, hyp, T, chunk_size=3, reduce=variance)
    full, _ = sweep_volume(feats, b, nmap, hyp, T)
    torch.testing.assert_close(red, full.var(dim=1, unbiased=False))
    assert red.shape == (1, 4, 7, H, W)


def test_gradcheck_wrt_distance_and_pose():
    dtype = torch.float64
    h, w = 4, 8
    normals = torch.tensor([[[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]], dtype=dtype)
    index = torch.ones(1, h, w, dtype=torch.int64)
    index[:, h // 2 :] = 0
    feats = torch.randn(1, 1, 2, h, w, dtype=dtype)
    dist = torch.tensor([[1.3, 2.1]], dtype=dtype, requires_grad=True)
    xi = torch.tensor([[0.3, -0.2, 0.1, 0.0, 0.0, 0.4]], dtype=dtype, requires_grad=True)

    def f(d: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        T = se3_exp(x)[:, None]
        grids, valid = layout_homography_grids(normals, index, d, T)
        return warp_volume(feats, grids, valid)

    assert torch.autograd.gradcheck(f, (dist, xi), atol=1e-6)

    def g(d: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        grids, valid = sphere_sweep_grids(h, w, d, se3_exp(x)[:, None])
        return warp_volume(feats, grids, valid)

    assert torch.autograd.gradcheck(g, (dist, xi), atol=1e-6)


def test_bad_input():
    normals, index = _elements(1, torch.float32)
    T = torch.eye(4)[None, None]
    hyp = torch.tensor([[1.0, 2.0]])
    with pytest.raises(ValueError, match="element_normals: expected unit"):
        layout_homography_grids(normals * 2, index, hyp, T)
    bad_index = index.clone()
    bad_index[0, 0, 0] = 6
    with pytest.raises(ValueError, match="element_index: values must lie in"):
        layout_homography_grids(normals, bad_index, hyp, T)
    with pytest.raises(TypeError, match="element_index"):
        layout_homography_grids(normals, index.float(), hyp, T)
    not_rigid = T.clone()
    not_rigid[0, 0, 1, 1] = -1.0
    with pytest.raises(ValueError, match="T_src_ref: not an SE\\(3\\) pose"):
        layout_homography_grids(normals, index, hyp, not_rigid)
    with pytest.raises(ValueError, match="T_src_ref"):
        layout_homography_grids(normals, index, hyp, torch.eye(4)[None])
    with pytest.raises(ValueError, match="distances"):
        layout_homography_grids(normals, index, torch.ones(1, 2, 3, 4), T)
    with pytest.raises(ValueError, match="distances"):
        sweep_volume(torch.zeros(1, 1, 1, H, W), bearing_grid(H, W), None, torch.ones(2), T)
    with pytest.raises(ValueError, match="grids"):
        warp_volume(torch.zeros(1, 1, 1, H, W), torch.zeros(1, 2, 1, H, W, 2))
    with pytest.raises(ValueError, match="src_features: an equirectangular panorama must be 2:1"):
        g, v = sphere_sweep_grids(H, W, hyp, T)
        warp_volume(torch.zeros(1, 1, 1, H, H), g, v)
    with pytest.raises(ValueError, match="chunk_size"):
        g, v = sphere_sweep_grids(H, W, hyp, T)
        warp_volume(torch.zeros(1, 1, 1, H, W), g, v, chunk_size=0)
    with pytest.raises(ValueError, match="2:1"):
        sphere_sweep_grids(H, H, hyp, T)
