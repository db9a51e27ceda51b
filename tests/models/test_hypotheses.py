"""Scale hypotheses relative to the 2D layout and the cascade (layoutmvs.models.hypotheses, LayoutMVS)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from layoutmvs.geometry import relative_pose
from layoutmvs.layout.elements import batch_elements
from layoutmvs.models.hypotheses import (
    cascade_log_scales,
    element_scale_hypotheses,
    log_scale_step,
    regress_log_scale,
    scale_hypotheses,
)
from layoutmvs.models.mvs import FeatureNet, LayoutMVS
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene


def test_scale_grid_is_log_spaced() -> None:
    for dtype in (torch.float32, torch.float64):
        s = scale_hypotheses(0.5, 4.0, 32, dtype=dtype)
        assert s.shape == (32,) and s.dtype == dtype
        assert s[0].item() == pytest.approx(0.5, rel=1e-6) and s[-1].item() == pytest.approx(4.0, rel=1e-6)
        ratio = s[1:] / s[:-1]  # one constant ratio: the same relative step for every element
        assert torch.allclose(ratio, torch.full_like(ratio, 8.0 ** (1 / 31)), rtol=1e-5)
        assert bool((s[1:] > s[:-1]).all())
    step = log_scale_step(0.5, 4.0, 32)
    assert step == pytest.approx(math.log(8.0) / 31)
    s64 = scale_hypotheses(0.5, 4.0, 32, dtype=torch.float64)
    assert torch.allclose(s64[1:].log() - s64[:-1].log(), torch.full((31,), step, dtype=torch.float64))
    with pytest.raises(ValueError, match="s_min"):
        scale_hypotheses(2.0, 1.0, 8)
    with pytest.raises(ValueError, match="s_min"):
        scale_hypotheses(0.0, 1.0, 8)
    with pytest.raises(ValueError, match="num"):
        scale_hypotheses(0.5, 3.0, 1)


def test_element_scale_hypotheses_multiply_the_unit_distances() -> None:
    unit = torch.tensor([[0.6, 1.0, 2.5, float("nan")], [1.2, 1.0, 3.0, 0.8]])
    valid = torch.tensor([[True, True, True, False], [True, True, True, False]])
    s = scale_hypotheses(0.5, 3.0, 8)
    hyp = element_scale_hypotheses(unit, s, valid)
    assert hyp.shape == (2, 4, 8) and hyp.dtype == s.dtype
    assert torch.allclose(hyp[1, 2], 3.0 * s) and torch.allclose(hyp[0, 0], 0.6 * s)
    assert torch.allclose(hyp[:, 3], s.expand(2, 8))  # padding (NaN or invalid): unit 1, finite
    assert torch.isfinite(hyp).all()
    per = element_scale_hypotheses(unit, s.expand(2, 4, 8) * 2.0)
    assert torch.allclose(per[1, :3], 2.0 * hyp[1, :3])
    with pytest.raises(ValueError, match="scales"):
        element_scale_hypotheses(unit, torch.ones(2, 3, 8))


def test_photometric_coarse_pass_uses_the_same_grid() -> None:
    """One implementation: the photometric mode's coarse hypotheses are these (same numbers)."""
    from layoutmvs.models.photometric import PhotometricConfig, photometric_element_distances

    b = _scene(height=64)
    el = batch_elements([b["layout"]], 32, dtype=torch.float32)
    cfg = PhotometricConfig(num_hypotheses=12, refine_hypotheses=0, scale_range=(0.6, 2.4), window=3)
    out = photometric_element_distances(
        b["images"][:, 0].float(), b["images"][:, 1:].float(), b["T_src_ref"].float(), el["normals"], el["index"],
        el["unit_distances"], el["valid"], config=cfg,
    )  # fmt: skip
    s = scale_hypotheses(0.6, 2.4, 12)
    assert torch.equal(out["hypotheses"], s)
    assert torch.equal(out["element_hypotheses"], element_scale_hypotheses(el["unit_distances"], s, el["valid"]))


def test_log_regression_and_cascade_window() -> None:
    s = scale_hypotheses(0.5, 3.0, 8, dtype=torch.float64)
    curves = torch.zeros(1, 2, 8, dtype=torch.float64)
    curves[0, 0, 5] = 1.0  # one-hot: that scale exactly
    curves[0, 1, 2:4] = 0.5  # two neighbours: their geometric mean
    got = regress_log_scale(curves, s.log())
    assert got[0, 0].item() == pytest.approx(s[5].item(), rel=1e-12)
    assert got[0, 1].item() == pytest.approx(math.sqrt(s[2].item() * s[3].item()), rel=1e-12)
    center = torch.tensor([[0.1, -0.3]], dtype=torch.float64)
    win = cascade_log_scales(center, 0.2, 5)
    assert win.shape == (1, 2, 5)
    assert torch.allclose(win[0, 0], torch.tensor([-0.1, 0.0, 0.1, 0.2, 0.3], dtype=torch.float64))
    with pytest.raises(ValueError, match="half_width"):
        cascade_log_scales(center, 0.0, 5)
    prob = torch.softmax(torch.randn(2, 3, 6, dtype=torch.float64), -1).requires_grad_()
    logs = torch.randn(2, 3, 6, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda p: regress_log_scale(p, logs), (prob,))


# ------------------------------------------------------------------------------------------- the module


def _scene(height: int = 64, seed: int = 3) -> dict:
    scene = generate_scene(seed, 0, GeneratorConfig(preset="textured", height=height, views_min=3, views_max=3))
    panos = scene.panoramas[:3]
    T = torch.from_numpy(np.stack([p.T_world_cam for p in panos])).double()
    images = torch.stack([torch.from_numpy(np.asarray(p.image)).permute(2, 0, 1).double() / 255.0 for p in panos])
    return {
        "images": images[None],
        "T_src_ref": relative_pose(T[None, 1:], T[None, 0]),
        "layout": panos[0].layout,
        "room": scene.rooms[0],
        "camera": panos[0].T_world_cam,
    }


def _true_distances(room, T_world_cam: np.ndarray) -> tuple[float, float, np.ndarray]:  # noqa: ANN001
    """Ceiling and floor distances and the sorted wall distances, from the room's geometry alone."""
    c = T_world_cam[:3, 3]
    poly = np.asarray(room.floor_polygon, dtype=np.float64)
    walls = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        t = b - a
        n = np.array([-t[1], t[0]]) / np.linalg.norm(t)
        walls.append(abs(float(n @ (c[:2] - a))))
    return float(room.ceiling_z - c[2]), float(c[2] - room.floor_z), np.sort(walls)


class _OneHot(nn.Module):
    """A stand-in 3D U-Net: the logits put (all but) all mass on hypothesis ``k`` at every pixel."""

    def __init__(self, k: int, num: int) -> None:
        super().__init__()
        self.k, self.num = k, num
        self.w = nn.Parameter(torch.zeros(()))

    def forward(self, cost: torch.Tensor) -> torch.Tensor:
        B, _, D, h, w = cost.shape
        assert D == self.num
        logits = torch.zeros(B, D, h, w, dtype=cost.dtype)
        logits[:, self.k] = 60.0
        return logits + self.w * cost[:, :1, 0]


def _grid_around(height: float, k: int, num: int, ratio: float = 1.08) -> tuple[float, float]:
    """``(s_min, s_max)`` of a log grid of ``num`` scales whose bin ``k`` is ``height``."""
    return height / ratio**k, height * ratio ** (num - 1 - k)


def _scale_net(b: dict, k: int, num: int, **kwargs: object) -> tuple[LayoutMVS, dict, float]:
    H = b["images"].shape[-2]
    height = float(b["camera"][2, 3] - b["room"].floor_z)
    s_min, s_max = _grid_around(height, k, num)
    torch.manual_seed(0)
    net = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=num, hypotheses="scale",
                    scale_min=s_min, scale_max=s_max, **kwargs).double().eval()  # fmt: skip
    el = batch_elements([b["layout"]], H // 4, dtype=torch.float64)
    return net, el, height


def test_a_perfect_cost_at_the_true_scale_regresses_every_true_distance() -> None:
    """One-hot at the true camera height -> every element's true distance (truth from the room itself)."""
    b = _scene()
    k, D = 3, 8
    net, el, height = _scale_net(b, k, D)
    net.regularizer = _OneHot(k, D)
    with torch.no_grad():
        out = net(b["images"], b["T_src_ref"], el["normals"], el["index"], unit_distances=el["unit_distances"])
    ceiling, floor, walls = _true_distances(b["room"], b["camera"])
    d = out["element_distance"][0]
    n = int(el["valid"][0].sum())
    has_pixels = out["element_weight"][0, :n] > 0
    assert bool(has_pixels[:2].all())
    assert d[0].item() == pytest.approx(ceiling, rel=1e-6) and d[1].item() == pytest.approx(floor, rel=1e-6)
    np.testing.assert_allclose(np.sort(d[2:n].numpy()), walls, rtol=1e-6)
    assert torch.allclose(out["element_scale"][0, :n], torch.full((n,), height, dtype=torch.float64), rtol=1e-9)
    # the sweep ran each pixel at its own element's hypothesis distances
    hyp_e = out["element_hypotheses"]
    assert hyp_e.shape == (1, el["normals"].shape[1], D)
    j = 1
    mask = el["index"][0] == j
    assert torch.allclose(out["pixel_hypotheses"][0][:, mask], hyp_e[0, j][:, None].expand(D, int(mask.sum())))
    assert out["prob"].shape == (1, D, *el["index"].shape[1:])


@pytest.mark.parametrize(("off", "contains"), [(1, True), (-2, True), (3, False)])
def test_the_cascade_window_holds_the_truth_when_stage_one_is_close(off: int, contains: bool) -> None:
    """Stage one ``off`` bins from the true scale; stage two's +-2-bin window per element."""
    b = _scene()
    k, D, D2 = 4, 8, 8
    net, el, height = _scale_net(b, k, D, cascade_hypotheses=D2, cascade_window=2.0)
    net.regularizer = _OneHot(k + off, D)
    with torch.no_grad():
        out = net(b["images"], b["T_src_ref"], el["normals"], el["index"], unit_distances=el["unit_distances"])
    first = out["stage1"]
    n = int(el["valid"][0].sum())
    assert out["element_hypotheses"].shape == (1, el["normals"].shape[1], D2) and first["prob"].shape[1] == D
    truth = el["unit_distances"][0, :n] * height
    hyp2 = out["element_hypotheses"][0, :n]
    inside = (hyp2[:, 0] <= truth * (1 + 1e-9)) & (truth <= hyp2[:, -1] * (1 + 1e-9))
    assert bool(inside.all()) == contains and bool(inside.any()) == contains
    # the window: centred on stage one's estimate (in log s), +- 2 stage-one bins
    step = math.log(net.scale_max / net.scale_min) / (D - 1)
    log2 = out["log_scale_hypotheses"][0, :n]
    assert torch.allclose(log2.mean(-1), first["element_scale"][0, :n].log(), atol=1e-9)
    assert torch.allclose(log2[:, -1] - log2[:, 0], torch.full((n,), 4 * step, dtype=torch.float64), atol=1e-9)


def test_gradients_flow_through_both_stages_and_the_window_is_detached() -> None:
    torch.manual_seed(0)
    net = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=8, hypotheses="scale",
                    cascade_hypotheses=8)  # fmt: skip
    b = _scene()
    H = b["images"].shape[-2]
    el = batch_elements([b["layout"]], H // 4)
    args = (b["images"].float(), b["T_src_ref"].float(), el["normals"], el["index"])
    out = net(*args, unit_distances=el["unit_distances"])
    ok = el["valid"] & (out["element_weight"] > 0)
    out["element_distance"][ok].sum().backward()

    def grad_norm(m: nn.Module) -> float:
        return sum(float(p.grad.abs().sum()) for p in m.parameters() if p.grad is not None)

    assert grad_norm(net.regularizer2) > 0 and grad_norm(net.feature_net) > 0
    assert grad_norm(net.regularizer) == 0.0  # stage two's hypotheses come from a detached estimate
    net.zero_grad()
    out = net(*args, unit_distances=el["unit_distances"])
    out["stage1"]["element_distance"][ok].sum().backward()
    assert grad_norm(net.regularizer) > 0 and grad_norm(net.feature_net) > 0


def test_scale_hypotheses_bad_settings() -> None:
    with pytest.raises(ValueError, match="hypotheses"):
        LayoutMVS(FeatureNet(4), hypotheses="metric")
    with pytest.raises(ValueError, match="sweep"):
        LayoutMVS(FeatureNet(4), num_hypotheses=8, hypotheses="scale", sweep="sphere")
    with pytest.raises(ValueError, match="horizontal_d_max"):
        LayoutMVS(FeatureNet(4), num_hypotheses=8, hypotheses="scale", horizontal_d_max=5.0)
    with pytest.raises(ValueError, match="s_min"):
        LayoutMVS(FeatureNet(4), num_hypotheses=8, hypotheses="scale", scale_min=3.0, scale_max=1.0)
    with pytest.raises(ValueError, match="cascade_hypotheses"):
        LayoutMVS(FeatureNet(4), num_hypotheses=8, cascade_hypotheses=8)  # range: no cascade
    with pytest.raises(ValueError, match="cascade_hypotheses"):
        LayoutMVS(FeatureNet(4), num_hypotheses=8, hypotheses="scale", cascade_hypotheses=6)
    net = LayoutMVS(FeatureNet(4, base=4), regularizer_base=4, num_hypotheses=8, hypotheses="scale")
    normals = torch.tensor([[[0.0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0], [-1, 0, 0]]])
    index = torch.zeros(1, 8, 16, dtype=torch.long)
    with pytest.raises(ValueError, match="unit_distances"):
        net(torch.rand(1, 2, 3, 32, 64), torch.eye(4).view(1, 1, 4, 4), normals, index)
    with pytest.raises(ValueError, match="unit_distances"):
        net(torch.rand(1, 2, 3, 32, 64), torch.eye(4).view(1, 1, 4, 4), normals, index, unit_distances=torch.ones(1, 4))
    assert LayoutMVS(FeatureNet(4), num_hypotheses=8).hypothesis_mode == "range"  # the default: old checkpoints
