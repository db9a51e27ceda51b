"""The MVS module (layoutmvs.models.mvs): hypotheses, variance cost, compression, regression, LayoutMVS."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from layoutmvs.geometry import relative_pose
from layoutmvs.layout.elements import batch_elements
from layoutmvs.models.mvs import (
    CircularConv3d,
    CostRegularizer3D,
    FeatureNet,
    LayoutMVS,
    compress_elements,
    depth_hypotheses,
    element_mean,
    regress_distance,
    variance_cost,
)
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene


def test_depth_hypotheses_linear_and_inverse() -> None:
    lin = depth_hypotheses(1.0, 4.0, 4)
    assert torch.allclose(lin, torch.tensor([1.0, 2.0, 3.0, 4.0]))
    inv = depth_hypotheses(1.0, 4.0, 4, spacing="inverse", dtype=torch.float64)
    # 1/d in equal steps from 1 to 1/4: 1, 0.75, 0.5, 0.25
    assert torch.allclose(inv, torch.tensor([1.0, 4 / 3, 2.0, 4.0], dtype=torch.float64))
    with pytest.raises(ValueError, match="spacing"):
        depth_hypotheses(1, 2, 4, spacing="log")
    with pytest.raises(ValueError, match="d_min"):
        depth_hypotheses(2, 1, 4)
    with pytest.raises(ValueError, match="num"):
        depth_hypotheses(1, 2, 1)


def test_variance_cost_hand_computed() -> None:
    ref = torch.ones(1, 1, 1, 1)
    warped = torch.tensor([3.0, 5.0]).view(1, 2, 1, 1, 1, 1)
    both = torch.ones(1, 2, 1, 1, 1, dtype=torch.bool)
    cost = variance_cost(ref, warped, both)
    assert cost.shape == (1, 2, 1, 1, 1)
    assert cost[0, 0].item() == pytest.approx(8.0 / 3.0)  # var of (1, 3, 5)
    assert cost[0, 1].item() == pytest.approx(1.0)  # both sources see it
    one = torch.tensor([True, False]).view(1, 2, 1, 1, 1)
    cost = variance_cost(ref, warped, one)
    assert cost[0, 0].item() == pytest.approx(1.0)  # var of (1, 3)
    assert cost[0, 1].item() == pytest.approx(0.5)
    none = torch.zeros(1, 2, 1, 1, 1, dtype=torch.bool)
    assert variance_cost(ref, warped, none)[0, 0].item() == pytest.approx(0.0)
    with pytest.raises(ValueError, match="warped"):
        variance_cost(ref, warped[:, :, :, :, :, :0], both)


def test_compress_elements_is_the_confidence_weighted_mean_curve() -> None:
    # 1 x 3 pixels, D = 2; pixels 0 and 1 are element 0, pixel 2 element 1, element 2 empty.
    prob = torch.tensor([[0.2, 0.6, 0.9], [0.8, 0.4, 0.1]]).view(1, 2, 1, 3)
    index = torch.tensor([[[0, 0, 1]]])
    conf = torch.tensor([[[1.0, 3.0, 0.5]]])
    curves, weight = compress_elements(prob, index, 3, conf)
    expect0 = (1.0 * torch.tensor([0.2, 0.8]) + 3.0 * torch.tensor([0.6, 0.4])) / 4.0
    assert torch.allclose(curves[0, 0], expect0)
    assert torch.allclose(curves[0, 1], torch.tensor([0.9, 0.1]))
    assert torch.allclose(curves[0, 2], torch.tensor([0.5, 0.5]))  # no pixel: uniform
    assert torch.allclose(weight, torch.tensor([[4.0, 0.5, 0.0]]))
    assert torch.allclose(curves.sum(-1), torch.ones(1, 3))
    hyp = torch.tensor([1.0, 3.0])
    d = regress_distance(curves, hyp)
    assert d[0, 0].item() == pytest.approx(float(expect0 @ hyp))
    mean, _ = element_mean(torch.tensor([[[1.0, 2.0, 7.0]]]), index, 3, conf)
    assert mean[0, 0].item() == pytest.approx((1 + 6) / 4) and mean[0, 1].item() == pytest.approx(7.0)
    assert math.isnan(mean[0, 2].item())
    with pytest.raises(ValueError, match="element_index"):
        compress_elements(prob, index[:, :, :2], 3)


def test_compression_and_variance_gradcheck_float64() -> None:
    torch.manual_seed(0)
    prob = torch.softmax(torch.randn(2, 4, 3, 6, dtype=torch.float64), 1).requires_grad_()
    conf = torch.rand(2, 1, 3, 6, dtype=torch.float64).add(0.1).requires_grad_()
    index = torch.randint(-1, 3, (2, 3, 6))
    hyp = torch.linspace(0.5, 2.0, 4, dtype=torch.float64)

    def f(p: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return regress_distance(compress_elements(p, index, 3, c)[0], hyp)

    assert torch.autograd.gradcheck(f, (prob, conf))
    ref = torch.randn(1, 2, 2, 4, dtype=torch.float64, requires_grad=True)
    warped = torch.randn(1, 2, 2, 3, 2, 4, dtype=torch.float64, requires_grad=True)
    valid = torch.rand(1, 2, 3, 2, 4) > 0.3
    assert torch.autograd.gradcheck(lambda r, w: variance_cost(r, w, valid), (ref, warped))


def test_circular_conv3d_is_seam_equivariant() -> None:
    torch.manual_seed(0)
    conv = CircularConv3d(2, 3)
    x = torch.randn(1, 2, 4, 8, 16)
    rolled = conv(torch.roll(x, 3, dims=-1))
    assert torch.allclose(rolled, torch.roll(conv(x), 3, dims=-1), atol=1e-6)
    reg = CostRegularizer3D(2, base=4).eval()
    assert reg(x).shape == (1, 4, 8, 16)
    with torch.no_grad():  # the whole U-Net: a roll by a multiple of its stride (8) rolls the logits
        assert torch.allclose(reg(torch.roll(x, 8, dims=-1)), torch.roll(reg(x), 8, dims=-1), atol=1e-5)
    with pytest.raises(ValueError, match="multiple of 4"):
        reg(torch.randn(1, 2, 6, 8, 16))


def _scene_batch(height: int = 64, seed: int = 3, preset: str = "textured") -> dict:
    scene = generate_scene(seed, 0, GeneratorConfig(preset=preset, height=height, views_min=3, views_max=3))
    panos = scene.panoramas[:3]
    T = torch.from_numpy(np.stack([p.T_world_cam for p in panos])).double()
    images = torch.stack([torch.from_numpy(np.asarray(p.image)).permute(2, 0, 1).double() / 255.0 for p in panos])
    room = scene.rooms[0]
    return {
        "images": images[None],
        "T_src_ref": relative_pose(T[None, 1:], T[None, 0]),
        "layout": panos[0].layout,
        "camera_height": float(panos[0].T_world_cam[2, 3] - room.floor_z),
    }


def test_layout_cost_volume_on_raw_images_finds_the_true_element_distances() -> None:
    """No learning: variance of the raw colours through the layout homography, softmax(-cost), eq. 3 + 4.

    Independent truth: the renderer's room (camera height, ceiling, walls) gives every element distance.
    """
    b = _scene_batch()
    H = b["images"].shape[-2]
    el = batch_elements([b["layout"]], H, [b["camera_height"]], dtype=torch.float64)
    hyp_module = LayoutMVS(None, feature_channels=3, num_hypotheses=96, d_min=0.3, d_max=8.0, chunk_size=16)
    hyp = hyp_module.hypotheses(dtype=torch.float64)
    from layoutmvs.geometry import bearing_grid, element_normal_map
    from layoutmvs.geometry.sweep import sweep_volume

    feats = b["images"]
    normals, _ = element_normal_map(el["normals"], el["index"])
    bearings = bearing_grid(H, 2 * H, dtype=torch.float64)
    cost, _ = sweep_volume(
        feats[:, 1:],
        bearings,
        normals,
        hyp[None],
        b["T_src_ref"],
        chunk_size=16,
        reduce=lambda vol, valid, _sl: variance_cost(feats[:, 0], vol, valid),
    )
    score = cost[:, :3].sum(1)  # colour variance (B, D, H, W)
    prob = torch.softmax(-score * 5.0, dim=1)
    curves, _ = compress_elements(prob, el["index"], el["normals"].shape[1])
    # Untrained, the per-pixel curves have heavy flat tails that bias the expectation (eq. 4) towards the
    # middle of the range -- the 3D U-Net learns to remove them; the mode of the compressed curve is
    # already right.
    d = hyp[curves[0].argmax(-1)]
    truth = el["distances"][0]
    ok = el["valid"][0]
    rel = ((d - truth).abs() / truth)[ok]
    assert rel[1].item() < 0.06, f"floor: {d[1].item():.3f} vs {truth[1].item():.3f}"
    assert torch.median(rel).item() < 0.08
    assert abs(regress_distance(curves, hyp)[0, 1].item() - truth[1].item()) > 0.1  # the bias the U-Net removes


def test_layout_mvs_shapes_batches_and_sweeps() -> None:
    torch.manual_seed(0)
    b = _scene_batch()
    H = b["images"].shape[-2]
    el = batch_elements([b["layout"]], H // 4, [b["camera_height"]])
    net = LayoutMVS(FeatureNet(8, base=4), regularizer_base=4, num_hypotheses=8).eval()
    images = b["images"].float().repeat(2, 1, 1, 1, 1)
    T = b["T_src_ref"].float().repeat(2, 1, 1, 1)
    normals, index = el["normals"].repeat(2, 1, 1), el["index"].repeat(2, 1, 1)
    with torch.no_grad():
        out = net(images, T, normals, index)
        one = net(images[:1], T[:1], normals[:1], index[:1])
    E, D = normals.shape[1], 8
    assert out["prob"].shape == (2, D, H // 4, H // 2)
    assert out["element_prob"].shape == (2, E, D) and out["element_distance"].shape == (2, E)
    assert torch.allclose(out["prob"].sum(1), torch.ones(2, H // 4, H // 2), atol=1e-5)
    assert torch.allclose(out["element_distance"][0], one["element_distance"][0], atol=1e-5)
    d = out["element_distance"][0][el["valid"][0]]
    assert ((d >= 0.3) & (d <= 10.0)).all()  # a mean of hypotheses
    net.sweep = "sphere"
    with torch.no_grad():
        sph = net(images[:1], T[:1], normals[:1], index[:1])
    assert sph["pixel_range"].shape == (1, H // 4, H // 2)
    # The sphere variant's element distance is the mean of r (n . b) over the element's pixels.
    from layoutmvs.geometry import bearing_grid

    bear = bearing_grid(H // 4, H // 2)[0]
    j = 1
    mask = index[0] == j
    cos = (bear * normals[0, j].view(3, 1, 1)).sum(0)
    expect = (sph["pixel_range"][0] * cos)[mask & (cos > 1e-6)].mean()
    assert sph["element_distance"][0, j].item() == pytest.approx(expect.item(), rel=1e-4)


def test_layout_mvs_bad_input() -> None:
    with pytest.raises(ValueError, match="sweep"):
        LayoutMVS(FeatureNet(4), sweep="cube")
    with pytest.raises(ValueError, match="num_hypotheses"):
        LayoutMVS(FeatureNet(4), num_hypotheses=10)
    net = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=8)
    images = torch.rand(1, 2, 3, 32, 64)
    T = torch.eye(4).view(1, 1, 4, 4)
    normals = torch.tensor([[[0.0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0], [-1, 0, 0]]])
    with pytest.raises(ValueError, match="element_index"):
        net(images, T, normals, torch.zeros(1, 16, 16, dtype=torch.long))
    with pytest.raises(ValueError, match="T_src_ref"):
        net(images, T.repeat(1, 2, 1, 1), normals, torch.zeros(1, 8, 16, dtype=torch.long))
    with pytest.raises(ValueError, match="at least one source"):
        net(images[:, :1], T[:, :0], normals, torch.zeros(1, 8, 16, dtype=torch.long))


def test_horizontal_elements_get_their_own_hypothesis_range() -> None:
    net = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=8, d_min=0.5, d_max=8.0,
                    horizontal_d_max=4.0)  # fmt: skip
    normals = torch.tensor([[[0.0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0], [-1, 0, 0]]])
    hyp = net.element_hypotheses(normals)
    assert torch.allclose(hyp[0, 0], torch.linspace(0.5, 4.0, 8)) and torch.allclose(hyp[0, 1], hyp[0, 0])
    assert torch.allclose(hyp[0, 2], torch.linspace(0.5, 8.0, 8)) and torch.allclose(hyp[0, 4], hyp[0, 2])
    # eq. 4 with per-element hypotheses: a one-hot curve returns its element's own hypothesis.
    curves = torch.zeros(1, 5, 8)
    curves[0, :, 3] = 1.0
    assert torch.allclose(regress_distance(curves, hyp)[0], torch.tensor([2.0, 2.0, 3.7142857, 3.7142857, 3.7142857]))
    torch.manual_seed(0)
    with torch.no_grad():
        out = net.eval()(torch.rand(1, 2, 3, 32, 64), torch.eye(4).view(1, 1, 4, 4), normals,
                         torch.randint(0, 5, (1, 8, 16)))  # fmt: skip
    d = out["element_distance"][0]
    assert (d[:2] <= 4.0).all() and (d[2:] > 0.5).all()
    assert out["pixel_hypotheses"].shape == (1, 8, 8, 16)


def test_hypothesis_keywords_become_one_frozen_config() -> None:
    import dataclasses

    from layoutmvs.models.hypotheses import HypothesisConfig

    net = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=8, hypotheses="scale", scale_min=0.6,
                    cascade_hypotheses=4)  # fmt: skip
    cfg = net.hypothesis_config
    assert cfg == HypothesisConfig(mode="scale", num=8, scale_min=0.6, cascade_num=4)
    assert (net.hypothesis_mode, net.num_hypotheses, net.scale_min, net.cascade_hypotheses) == ("scale", 8, 0.6, 4)
    assert torch.equal(net.hypotheses(), cfg.first_stage())
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.num = 16  # type: ignore[misc]
    with pytest.raises(AttributeError, match="read-only"):
        net.d_max = 5.0
    for bad, match in [
        ({"mode": "log"}, "hypotheses"),
        ({"num": 6}, "num_hypotheses"),
        ({"d_min": 3.0, "d_max": 1.0}, "d_min"),
        ({"mode": "scale", "horizontal_d_max": 4.0}, "horizontal_d_max"),
        ({"cascade_num": 4}, "cascade_hypotheses"),
        ({"mode": "scale", "cascade_num": 4, "cascade_window": 0.0}, "cascade_window"),
    ]:
        with pytest.raises(ValueError, match=match):
            HypothesisConfig(**bad)
    with pytest.raises(ValueError, match="sweep='layout'"):
        LayoutMVS(FeatureNet(4), num_hypotheses=8, hypotheses="scale", sweep="sphere")


def test_without_feature_net_shares_the_weights_and_leaves_the_module_alone() -> None:
    torch.manual_seed(0)
    net = LayoutMVS(FeatureNet(4, base=4), feature_channels=4, regularizer_base=4, num_hypotheses=8).eval()
    twin = net.without_feature_net()
    assert isinstance(net.feature_net, FeatureNet) and twin.feature_net is None and not twin.training
    assert twin.regularizer is net.regularizer and twin.regularizer2 is None and twin.sweep == net.sweep
    assert list(twin.state_dict()) == [k for k in net.state_dict() if not k.startswith("feature_net.")]
    images = torch.rand(1, 2, 3, 32, 64)
    T = torch.eye(4).view(1, 1, 4, 4)
    normals = torch.tensor([[[0.0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0], [-1, 0, 0]]])
    index = torch.randint(0, 5, (1, 8, 16))
    with torch.no_grad():
        features = net.feature_net(images.flatten(0, 1)).reshape(1, 2, 4, 8, 16)
        want = net(images, T, normals, index)
        got = twin(None, T, normals, index, features=features)
    assert torch.equal(want["element_distance"], got["element_distance"])
    with pytest.raises(ValueError, match="feature_net"):
        twin(images, T, normals, index)
