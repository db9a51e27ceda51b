"""Layout homography and sphere sweep: shapes, hand-computed warps, gradients, chunking, bad input,
graph breaks, and the per-op contract of every sweep op."""

from __future__ import annotations

import math

import pytest
import torch
from geometry_base import BaseTester, graph_breaks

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
BATCH_SIZES = [1, 2, 5]


def _elements(batch: int, dtype: torch.dtype, device: torch.device | str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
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
    return normals.to(device), index.to(device)


def _poses(batch: int, views: int, dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu"):
    """Reference-to-source transforms ``(B, K, 4, 4)``: random yaws, translations up to about 1 m."""
    yaw = torch.rand(batch, views, dtype=torch.float64) * 6
    return yaw_pose(yaw, torch.rand(batch, views, 3, dtype=torch.float64) - 0.5).to(device, dtype)


def _hyp(batch: int, depth: int, dtype: torch.dtype = torch.float32, device: torch.device | str = "cpu"):
    return torch.linspace(0.5, 4.0, depth, dtype=dtype, device=device)[None].repeat(batch, 1)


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
    BaseTester.skip_low_precision(dtype, "pixels map to themselves to 1e-5")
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


def test_no_graph_breaks():
    """torch._dynamo.explain: the layout homography (3 breaks before: the element-index range check read
    the data back with .max()/.min()) and the sphere sweep compile as one graph each."""
    normals, index = _elements(2, torch.float32)
    T, hyp = _poses(2, 2), _hyp(2, 3)
    count, reasons = graph_breaks(layout_homography_grids, normals, index, hyp, T)
    assert count == 0, reasons
    count, reasons = graph_breaks(layout_homography_grids, normals, index, hyp[:, None].repeat(1, 6, 1), T)
    assert count == 0, reasons
    count, reasons = graph_breaks(sphere_sweep_grids, H, W, hyp, T)
    assert count == 0, reasons


def test_index_range_check_is_eager_only():
    """Compiled, the data-dependent element-index check is skipped (no graph break); eager mode keeps it."""
    normals, index = _elements(1, torch.float32)
    bad = index.clone()
    bad[0, 0, 0] = 6
    with pytest.raises(ValueError, match="element_index: values must lie in"):
        element_normal_map(normals, bad)
    torch._dynamo.reset()
    compiled = torch.compile(element_normal_map, backend="eager", fullgraph=True)
    with pytest.raises(Exception):  # noqa: B017  (torch.gather's own index error, wrapped by dynamo)
        compiled(normals, bad)
    torch._dynamo.reset()


class TestElementNormalMap(BaseTester):
    op = staticmethod(element_normal_map)

    def test_smoke(self, device, dtype):
        normals, index = _elements(1, dtype, device)
        nmap, mask = element_normal_map(normals, index)
        assert nmap.shape == (1, 3, H, W) and nmap.dtype == dtype and mask.all()
        self.assert_close(nmap[0, :, 0, 0], normals[0, 0])

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        normals, index = _elements(batch_size, dtype, device)
        index[-1, 0] = -1
        nmap, mask = element_normal_map(normals, index)
        assert nmap.shape == (batch_size, 3, H, W) and mask.shape == (batch_size, H, W) and mask.dtype == torch.bool
        assert not mask[-1, 0].any() and (nmap[-1, :, 0] == 0).all()

    def test_exception(self):
        normals, index = _elements(1, torch.float32)
        with pytest.raises(ValueError, match="element_normals: expected shape"):
            element_normal_map(normals[0], index)
        with pytest.raises(ValueError, match="element_normals: expected unit"):
            element_normal_map(normals * 2, index)
        with pytest.raises(TypeError, match="element_normals: expected a floating-point tensor"):
            element_normal_map(normals.long(), index)
        with pytest.raises(ValueError, match="element_index: expected shape"):
            element_normal_map(normals, index[0])
        with pytest.raises(ValueError, match="element_index: expected shape"):
            element_normal_map(normals, index.repeat(2, 1, 1))
        with pytest.raises(TypeError, match="element_index: expected an integer tensor"):
            element_normal_map(normals, index.float())
        with pytest.raises(ValueError, match="element_index: values must lie in \\[-1, 5\\]"):
            element_normal_map(normals, index - 2)

    def test_gradcheck(self, device):
        normals, index = _elements(1, torch.float64, device)
        # the normals must stay unit vectors: differentiate through a normalisation
        self.gradcheck(
            lambda n: element_normal_map(torch.nn.functional.normalize(n, dim=-1), index)[0], (normals * 1.3,)
        )

    def test_dynamo(self, device, dtype):
        normals, index = _elements(2, dtype, device)
        self.check_compiled(element_normal_map, normals, index)


class TestElementHypothesisMap(BaseTester):
    op = staticmethod(element_hypothesis_map)

    def test_smoke(self, device, dtype):
        _, index = _elements(1, dtype, device)
        hyp = torch.arange(6, device=device).to(dtype)[None, :, None].repeat(1, 1, 2)
        hmap = element_hypothesis_map(hyp, index)
        assert hmap.shape == (1, 2, H, W) and hmap.dtype == dtype
        self.assert_close(hmap[0, :, 0, 0], torch.zeros(2, device=device, dtype=dtype))
        self.assert_close(hmap[0, :, -1, 0], torch.ones(2, device=device, dtype=dtype))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        _, index = _elements(batch_size, dtype, device)
        index[0, 0, 0] = -1
        hmap = element_hypothesis_map(torch.rand(batch_size, 6, 4, device=device, dtype=dtype) + 1, index)
        assert hmap.shape == (batch_size, 4, H, W) and (hmap[0, :, 0, 0] == 0).all()

    def test_exception(self):
        _, index = _elements(1, torch.float32)
        with pytest.raises(ValueError, match="hypotheses: expected shape"):
            element_hypothesis_map(torch.ones(1, 6), index)
        with pytest.raises(TypeError, match="hypotheses: expected a floating-point tensor"):
            element_hypothesis_map(torch.ones(1, 6, 2, dtype=torch.int64), index)
        with pytest.raises(ValueError, match="element_index: values must lie in"):
            element_hypothesis_map(torch.ones(1, 3, 2), index)
        with pytest.raises(ValueError, match="element_index: expected shape"):
            element_hypothesis_map(torch.ones(2, 6, 2), index)

    def test_gradcheck(self, device):
        _, index = _elements(1, torch.float64, device)
        self.gradcheck(element_hypothesis_map, (torch.rand(1, 6, 2, device=device), index))

    def test_dynamo(self, device, dtype):
        _, index = _elements(2, dtype, device)
        self.check_compiled(element_hypothesis_map, torch.rand(2, 6, 3, device=device, dtype=dtype), index)


class TestPlaneSweepGrids(BaseTester):
    op = staticmethod(plane_sweep_grids)

    def test_smoke(self, device, dtype):
        b = bearing_grid(H, W, device=device, dtype=dtype)
        T = torch.eye(4, device=device, dtype=dtype)[None, None]
        grids, valid = plane_sweep_grids(b, None, torch.ones(1, 2, device=device, dtype=dtype), T)
        assert grids.shape == (1, 1, 2, H, W, 2) and valid.all()

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        normals, index = _elements(batch_size, dtype, device)
        nmap, _ = element_normal_map(normals, index)
        b = bearing_grid(H, W, device=device, dtype=dtype).expand(batch_size, 3, H, W)
        T = _poses(batch_size, 3, dtype, device)
        for dist in (
            _hyp(batch_size, 4, dtype, device),
            torch.rand(batch_size, 4, H, W, device=device, dtype=dtype) + 1,
        ):
            for n in (None, nmap):
                grids, valid = plane_sweep_grids(b, n, dist, T)
                assert grids.shape == (batch_size, 3, 4, H, W, 2) and grids.dtype == dtype
                assert valid.shape == (batch_size, 3, 4, H, W) and valid.dtype == torch.bool

    def test_exception(self):
        b, T, d = bearing_grid(H, W), torch.eye(4)[None, None], torch.ones(1, 2)
        with pytest.raises(ValueError, match="bearings: expected shape"):
            plane_sweep_grids(b[0], None, d, T)
        with pytest.raises(TypeError, match="bearings: expected a floating-point tensor"):
            plane_sweep_grids(b.long(), None, d, T)
        with pytest.raises(ValueError, match="normals: expected shape"):
            plane_sweep_grids(b, b[:, :2], d, T)
        with pytest.raises(TypeError, match="normals: expected a floating-point tensor"):
            plane_sweep_grids(b, b.long(), d, T)
        with pytest.raises(ValueError, match="distances: expected shape"):
            plane_sweep_grids(b, None, torch.ones(2, 2), T)
        with pytest.raises(ValueError, match="distances: expected shape"):
            plane_sweep_grids(b, None, torch.ones(1, 2, H, H), T)
        with pytest.raises(TypeError, match="distances: expected a floating-point tensor"):
            plane_sweep_grids(b, None, d.long(), T)
        with pytest.raises(ValueError, match="T_src_ref: expected shape"):
            plane_sweep_grids(b, None, d, T[0])

    def test_gradcheck(self, device):
        h, w = 2, 4
        b = bearing_grid(h, w, device=device, dtype=torch.float64)
        xi = torch.tensor([[0.3, -0.2, 0.1, 0.0, 0.0, 0.4]], device=device)
        self.gradcheck(
            lambda bb, d, x: plane_sweep_grids(bb, None, d, se3_exp(x)[:, None])[0],
            (b, torch.tensor([[1.3, 2.1]], device=device), xi),
        )

    def test_dynamo(self, device, dtype):
        normals, index = _elements(2, dtype, device)
        nmap, _ = element_normal_map(normals, index)
        b = bearing_grid(H, W, device=device, dtype=dtype).expand(2, 3, H, W)
        self.check_compiled(plane_sweep_grids, b, nmap, _hyp(2, 3, dtype, device), _poses(2, 2, dtype, device))


class TestLayoutHomographyGrids(BaseTester):
    op = staticmethod(layout_homography_grids)

    def test_smoke(self, device, dtype):
        normals, index = _elements(1, dtype, device)
        T = torch.eye(4, device=device, dtype=dtype)[None, None]
        grids, valid = layout_homography_grids(normals, index, _hyp(1, 2, dtype, device), T)
        assert grids.shape == (1, 1, 2, H, W, 2) and valid.shape == (1, 1, 2, H, W)

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        normals, index = _elements(batch_size, dtype, device)
        T = _poses(batch_size, 2, dtype, device)
        for hyp in (_hyp(batch_size, 3, dtype, device), torch.rand(batch_size, 6, 3, device=device, dtype=dtype) + 1):
            grids, valid = layout_homography_grids(normals, index, hyp, T)
            assert grids.shape == (batch_size, 2, 3, H, W, 2) and valid.shape == (batch_size, 2, 3, H, W)
            assert grids.dtype == dtype

    def test_exception(self):
        test_bad_input()
        normals, index = _elements(1, torch.float32)
        T = torch.eye(4)[None, None]
        with pytest.raises(ValueError, match="distances: expected shape \\(B, D\\) or \\(B, E, D\\)"):
            layout_homography_grids(normals, index, torch.ones(2), T)
        with pytest.raises(ValueError, match="distances: expected shape"):
            layout_homography_grids(normals, index, torch.ones(1, 5, 2), T)  # 5 elements, not 6
        with pytest.raises(TypeError, match="distances: expected a floating-point tensor"):
            layout_homography_grids(normals, index, torch.ones(1, 2, dtype=torch.int64), T)

    def test_gradcheck(self, device):
        test_gradcheck_wrt_distance_and_pose()

    def test_dynamo(self, device, dtype):
        normals, index = _elements(2, dtype, device)
        T = _poses(2, 2, dtype, device)
        self.check_compiled(layout_homography_grids, normals, index, _hyp(2, 3, dtype, device), T)
        self.check_compiled(
            layout_homography_grids, normals, index, torch.rand(2, 6, 3, device=device, dtype=dtype) + 1, T
        )


class TestSphereSweepGrids(BaseTester):
    op = staticmethod(sphere_sweep_grids)

    def test_smoke(self, device, dtype):
        T = torch.eye(4, device=device, dtype=dtype)[None, None]
        grids, valid = sphere_sweep_grids(H, W, _hyp(1, 2, dtype, device), T)
        assert grids.shape == (1, 1, 2, H, W, 2) and valid.all()

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        T = _poses(batch_size, 3, dtype, device)
        for ranges in (
            _hyp(batch_size, 4, dtype, device),
            torch.rand(batch_size, 4, H, W, device=device, dtype=dtype) + 1,
        ):
            grids, valid = sphere_sweep_grids(H, W, ranges, T)
            assert grids.shape == (batch_size, 3, 4, H, W, 2) and valid.shape == (batch_size, 3, 4, H, W)

    def test_exception(self):
        T, r = torch.eye(4)[None, None], torch.ones(1, 2)
        with pytest.raises(ValueError, match="2:1"):
            sphere_sweep_grids(H, H, r, T)
        with pytest.raises(ValueError, match="ranges: expected shape"):
            sphere_sweep_grids(H, W, torch.ones(2), T)
        with pytest.raises(ValueError, match="ranges: expected shape"):
            sphere_sweep_grids(H, W, torch.ones(1, 2, H, H), T)
        with pytest.raises(TypeError, match="ranges: expected a floating-point tensor"):
            sphere_sweep_grids(H, W, r.long(), T)
        with pytest.raises(ValueError, match="T_src_ref: expected shape"):
            sphere_sweep_grids(H, W, r, torch.eye(4)[None, None].repeat(2, 1, 1, 1))

    def test_gradcheck(self, device):
        xi = torch.tensor([[0.3, -0.2, 0.1, 0.0, 0.0, 0.4]], device=device)
        self.gradcheck(
            lambda d, x: sphere_sweep_grids(2, 4, d, se3_exp(x)[:, None])[0],
            (torch.tensor([[1.3, 2.1]], device=device), xi),
        )

    def test_dynamo(self, device, dtype):
        self.check_compiled(sphere_sweep_grids, H, W, _hyp(2, 3, dtype, device), _poses(2, 2, dtype, device))


class TestWarpVolume(BaseTester):
    op = staticmethod(warp_volume)

    def test_smoke(self, device, dtype):
        feats = torch.ones(1, 1, 2, H, W, device=device, dtype=dtype)
        grids, valid = sphere_sweep_grids(H, W, _hyp(1, 3, dtype, device), _poses(1, 1, dtype, device))
        vol = warp_volume(feats, grids, valid)
        assert vol.shape == (1, 1, 2, 3, H, W) and vol.dtype == dtype
        self.assert_close(vol, valid[:, :, None].to(dtype).expand_as(vol))  # constant features stay constant

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        feats = torch.randn(batch_size, 2, 3, H // 2, W // 2, device=device, dtype=dtype)
        grids, valid = sphere_sweep_grids(
            H, W, _hyp(batch_size, 5, dtype, device), _poses(batch_size, 2, dtype, device)
        )
        for chunk in (None, 2):
            vol = warp_volume(feats, grids, valid, chunk_size=chunk)
            assert vol.shape == (batch_size, 2, 3, 5, H, W)
        assert warp_volume(feats, grids).shape == (batch_size, 2, 3, 5, H, W)

    def test_exception(self):
        g, v = sphere_sweep_grids(H, W, torch.ones(1, 2), torch.eye(4)[None, None])
        feats = torch.zeros(1, 1, 1, H, W)
        with pytest.raises(ValueError, match="src_features: expected shape"):
            warp_volume(feats[0], g, v)
        with pytest.raises(TypeError, match="src_features: expected a floating-point tensor"):
            warp_volume(feats.long(), g, v)
        with pytest.raises(ValueError, match="valid: expected shape"):
            warp_volume(feats, g, v[:, :, :1])
        with pytest.raises(TypeError, match="valid: expected a boolean mask"):
            warp_volume(feats, g, v.float())
        with pytest.raises(ValueError, match="mode"):
            warp_volume(feats, g, v, mode="area")

    def test_gradcheck(self, device):
        feats = torch.randn(1, 1, 2, 4, 8, device=device)
        grids, valid = sphere_sweep_grids(4, 8, torch.tensor([[1.3, 2.1]], device=device), _poses(1, 1, device=device))
        self.gradcheck(lambda f, g: warp_volume(f, g, valid, chunk_size=1), (feats, grids))

    def test_dynamo(self, device, dtype):
        feats = torch.randn(2, 2, 3, H, W, device=device, dtype=dtype)
        grids, valid = sphere_sweep_grids(H, W, _hyp(2, 4, dtype, device), _poses(2, 2, dtype, device))
        self.check_compiled(warp_volume, feats, grids, valid)
        self.check_compiled(warp_volume, feats, grids, valid, chunk_size=3)


class TestSweepVolume(BaseTester):
    op = staticmethod(sweep_volume)

    def test_smoke(self, device, dtype):
        b = bearing_grid(H, W, device=device, dtype=dtype)
        feats = torch.ones(1, 1, 2, H, W, device=device, dtype=dtype)
        vol, valid = sweep_volume(
            feats, b, None, _hyp(1, 3, dtype, device), torch.eye(4, device=device, dtype=dtype)[None, None]
        )
        assert vol.shape == (1, 1, 2, 3, H, W) and valid.all()
        self.assert_close(vol, torch.ones_like(vol))

    @pytest.mark.parametrize("batch_size", BATCH_SIZES)
    def test_cardinality(self, batch_size, device, dtype):
        b = bearing_grid(H, W, device=device, dtype=dtype).expand(batch_size, 3, H, W)
        feats = torch.randn(batch_size, 2, 3, H, W, device=device, dtype=dtype)
        T = _poses(batch_size, 2, dtype, device)
        vol, valid = sweep_volume(feats, b, None, _hyp(batch_size, 5, dtype, device), T, chunk_size=2)
        assert vol.shape == (batch_size, 2, 3, 5, H, W) and valid.shape == (batch_size, 2, 5, H, W)

        def mean(chunk, ok, sl):
            return chunk.mean(1)

        red, _ = sweep_volume(feats, b, None, _hyp(batch_size, 5, dtype, device), T, chunk_size=2, reduce=mean)
        assert red.shape == (batch_size, 3, 5, H, W)

    def test_exception(self):
        b, T = bearing_grid(H, W), torch.eye(4)[None, None]
        feats = torch.zeros(1, 1, 1, H, W)
        with pytest.raises(ValueError, match="distances"):
            sweep_volume(feats, b, None, torch.ones(2), T)
        with pytest.raises(TypeError, match="distances: expected a floating-point tensor"):
            sweep_volume(feats, b, None, torch.ones(1, 2, dtype=torch.int64), T)
        with pytest.raises(ValueError, match="src_features: expected shape"):
            sweep_volume(feats[0], b, None, torch.ones(1, 2), T)
        with pytest.raises(ValueError, match="chunk_size"):
            sweep_volume(feats, b, None, torch.ones(1, 2), T, chunk_size=0)

    def test_gradcheck(self, device):
        b = bearing_grid(2, 4, device=device, dtype=torch.float64)
        feats = torch.randn(1, 1, 2, 2, 4, device=device)
        xi = torch.tensor([[0.3, -0.2, 0.1, 0.0, 0.0, 0.4]], device=device)
        self.gradcheck(
            lambda f, d, x: sweep_volume(f, b, None, d, se3_exp(x)[:, None], chunk_size=1)[0],
            (feats, torch.tensor([[1.3, 2.1]], device=device), xi),
        )

    def test_dynamo(self, device, dtype):
        b = bearing_grid(H, W, device=device, dtype=dtype).expand(2, 3, H, W)
        feats = torch.randn(2, 2, 3, H, W, device=device, dtype=dtype)
        self.check_compiled(
            sweep_volume, feats, b, None, _hyp(2, 4, dtype, device), _poses(2, 2, dtype, device), chunk_size=2
        )
