"""Tests of the training-free photometric layout MVS (patch NCC on the layout cost volume).

Independent checks:

* :func:`ncc_cost` against a per-pixel numpy NCC written out here (seam wrap, pole replicate, validity);
* the scale rule on hand-made cases;
* the whole mode on an analytic box room rendered here with numpy alone (DESIGN.md's bearing formula,
  a ray / box test, a texture that is a function of the world point), its element index and normals
  computed here too;
* the whole mode on the synthetic renderer's textured and flat-paint rooms with their true 2D layouts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from layoutmvs.geometry import relative_pose
from layoutmvs.geometry.sweep import layout_homography_grids, warp_volume
from layoutmvs.layout.elements import batch_elements
from layoutmvs.models.ncc import GreyWarper, box_filter, box_sums, ncc_cost, ncc_gray, patch_all, patch_stats
from layoutmvs.models.photometric import (
    PhotometricConfig,
    _curve_quality,
    _downsample_index,
    _element_curves,
    _index_value,
    _subbin,
    photometric_element_distances,
    weighted_rows,
)
from layoutmvs.models.scale_rule import consistent_elements, scale_inferred_elements
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene


def _pe(*args, pixel_weight=None, **settings):
    """photometric_element_distances with its settings as keywords (built into a PhotometricConfig)."""
    return photometric_element_distances(*args, pixel_weight=pixel_weight, config=PhotometricConfig(**settings))


# ----------------------------------------------------------------------------------------------------------- ncc


def _ncc_numpy(ref: np.ndarray, src: np.ndarray, i: int, j: int, window: int, eps: float) -> float:
    """NCC of the grey patches centred at (i, j): columns wrap, rows are clamped (replicate)."""
    r = window // 2
    rows = np.clip(np.arange(i - r, i + r + 1), 0, ref.shape[-2] - 1)
    cols = np.arange(j - r, j + r + 1) % ref.shape[-1]
    a = ref.mean(0)[np.ix_(rows, cols)]
    b = src.mean(0)[np.ix_(rows, cols)]
    cov = (a * b).mean() - a.mean() * b.mean()
    return cov / math.sqrt((a.var() + eps) * (b.var() + eps))


def test_ncc_cost_matches_numpy_at_seam_and_poles():
    gen = torch.Generator().manual_seed(3)
    B, K, C, D, h, w = 1, 2, 3, 2, 8, 16
    ref = torch.rand(B, C, h, w, generator=gen, dtype=torch.float64)
    warped = torch.rand(B, K, C, D, h, w, generator=gen, dtype=torch.float64)
    warped[:, 0, :, 0] = 0.4 * ref + 0.3  # an affine copy: NCC ~ 1
    valid = torch.ones(B, K, D, h, w, dtype=torch.bool)
    valid[0, 1, 1, 4, 8] = False  # one invalid sample in source 1, hypothesis 1
    cost, count = ncc_cost(ref, warped, valid, window=3, eps=1e-4)
    assert cost.shape == (B, D, h, w) and count.shape == (B, D, h, w)
    r, s = ref[0].numpy(), warped[0].numpy()
    for d, i, j in [(0, 0, 0), (0, 7, 15), (1, 3, 0), (1, 4, 8), (1, 5, 9), (1, 6, 11), (0, 2, 5)]:
        nccs = []
        for k in range(K):
            bad = k == 1 and d == 1 and abs(i - 4) <= 1 and abs(j - 8) <= 1
            if not bad:
                nccs.append(_ncc_numpy(r, s[k, :, d], i, j, 3, 1e-4))
        assert count[0, d, i, j] == len(nccs)
        assert cost[0, d, i, j].item() == pytest.approx(1 - np.mean(nccs), abs=1e-9)
    # the affine copy alone: NCC 1 (cost 0) up to the eps damping
    assert ncc_cost(ref, warped[:, :1], valid[:, :1], window=3, eps=1e-12)[0][0, 0].abs().max() < 1e-6
    # the negated copy: NCC -1 -> cost 2; no valid source -> cost 1, count 0
    neg = (1 - ref)[:, None, :, None].expand(B, 1, C, 1, h, w)
    c_neg, _ = ncc_cost(ref, neg, torch.ones(B, 1, 1, h, w, dtype=torch.bool), window=3, eps=1e-12)
    assert torch.allclose(c_neg, torch.full_like(c_neg, 2.0), atol=1e-6)
    c0, n0 = ncc_cost(ref, neg, torch.zeros(B, 1, 1, h, w, dtype=torch.bool), window=3)
    assert (c0 == 1).all() and (n0 == 0).all()


def test_ncc_cost_bad_inputs_name_the_argument():
    ref = torch.rand(1, 3, 8, 16)
    warped = torch.rand(1, 2, 3, 4, 8, 16)
    valid = torch.ones(1, 2, 4, 8, 16, dtype=torch.bool)
    with pytest.raises(ValueError, match="warped"):
        ncc_cost(ref, warped[:, :, :2], valid)
    with pytest.raises(ValueError, match="valid"):
        ncc_cost(ref, warped, valid[:, :1])
    with pytest.raises(ValueError, match="window"):
        ncc_cost(ref, warped, valid, window=4)


# ------------------------------------------------------------------------------------------------ the scale rule


def test_scale_rule_hand_made():
    unit = torch.tensor([[0.8, 1.0, 2.0, 1.5, 3.0, float("nan")]])
    valid = torch.tensor([[True, True, True, True, True, False]])
    measured = torch.tensor([[False, True, True, False, False, False]])
    distance = torch.tensor([[9.0, 1.5, 3.4, 9.0, 9.0, 9.0]])  # ratios 1.5 and 1.7 -> median 1.6
    out, scale = scale_inferred_elements(distance, measured, torch.tensor([[0, 0.5, 0.5, 0, 0, 0]]), unit, valid)
    assert scale.item() == pytest.approx(1.6)
    expect = torch.tensor([0.8 * 1.6, 1.5, 3.4, 1.5 * 1.6, 3.0 * 1.6])
    assert torch.allclose(out[0, :5], expect) and torch.isnan(out[0, 5])
    # unequal confidences: the weighted median is the more confident element's ratio
    out, scale = scale_inferred_elements(distance, measured, torch.tensor([[0, 0.2, 0.9, 0, 0, 0]]), unit, valid)
    assert scale.item() == pytest.approx(1.7)
    assert out[0, 0].item() == pytest.approx(0.8 * 1.7)
    # three measured, equal weights: the ordinary median
    m3 = torch.tensor([[True, True, True, False, False, False]])
    d3 = torch.tensor([[0.8 * 1.9, 1.5, 3.4, 0.0, 0.0, 0.0]])
    _, scale = scale_inferred_elements(d3, m3, torch.ones(1, 6), unit, valid)
    assert scale.item() == pytest.approx(1.7)
    # nothing measured: the fallback camera height
    out, scale = scale_inferred_elements(distance, torch.zeros_like(measured), torch.zeros(1, 6), unit, valid, 1.45)
    assert scale.item() == pytest.approx(1.45)
    assert torch.allclose(out[0, :5], 1.45 * unit[0, :5])


def test_consistent_elements_drops_the_odd_one():
    unit = torch.tensor([[1.0, 1.0, 2.0, 0.5, 3.0], [1.0, 2.0, 1.0, 1.0, 1.0]])
    dist = torch.tensor([[1.50, 1.52, 2.98, 1.5, 4.5], [1.5, 5.0, 1.0, 1.0, 1.0]])
    measured = torch.tensor([[True, True, True, True, True], [True, True, False, False, False]])
    conf = torch.tensor([[0.5, 0.5, 0.5, 0.9, 0.5], [0.3, 0.8, 0, 0, 0]])
    ok = consistent_elements(dist, measured, conf, unit, tol=0.15)
    # view 0: ratios 1.5, 1.52, 1.49, 3.0 (odd), 1.5; view 1: two disagreeing -> the more confident wins
    assert ok.tolist() == [[True, True, True, False, True], [False, True, False, False, False]]


# --------------------------------------------------------------------------------------------- curve analysis


def test_subbin_and_index_value():
    i = torch.arange(12, dtype=torch.float64)
    a, frac = _subbin((i - 3.3) ** 2 + 0.5)
    assert a.item() == 3 and frac.item() == pytest.approx(3.3)  # a parabola is exact
    _, edge = _subbin(i)  # minimum on the first bin: no refinement
    assert edge.item() == 0.0
    hyps = 1.0 / torch.linspace(1 / 0.5, 1 / 8.0, 12, dtype=torch.float64)  # uniform in 1 / d
    v = _index_value(hyps, torch.tensor(2.25, dtype=torch.float64), inverse=True)
    assert 1 / v.item() == pytest.approx(0.75 / hyps[2].item() + 0.25 / hyps[3].item())
    lin = torch.linspace(1.0, 2.0, 11, dtype=torch.float64)
    assert _index_value(lin, torch.tensor(4.5, dtype=torch.float64), inverse=False).item() == pytest.approx(1.45)


def test_curve_quality_flags_ambiguous_minima():
    i = torch.arange(32, dtype=torch.float64)
    dip = lambda c, depth, width=1.5: depth * torch.exp(-0.5 * ((i - c) / width) ** 2)  # noqa: E731
    curves = torch.stack(
        [
            1 - dip(10, 0.6),  # one clear minimum
            1 - dip(8, 0.6) - dip(24, 0.57),  # two minima separated by a ridge: ambiguous
            1 - dip(8, 0.6) - dip(24, 0.2),  # a weak second minimum: unique
            1 - dip(15, 0.6, 6.0) + 0.01 * torch.cos(2.1 * i),  # a broad basin with wiggles: unique
        ]
    )[None]
    argmin, contrast, unique, gap = _curve_quality(curves, margin=0.25, eps=1e-9)
    assert argmin[0].tolist()[:3] == [10, 8, 8]
    assert unique[0].tolist() == [True, False, True, True]
    assert contrast[0, 0].item() == pytest.approx(0.6, abs=1e-3)
    assert gap[0, 0].item() == 1.0 and gap[0, 1].item() < 0.1 and gap[0, 2].item() > 0.6


# ----------------------------------------------------------------------------------------- analytic box room

BOX_H = 64
BOX = np.array([4.2, 3.1, 2.7])  # room [0, 4.2] x [0, 3.1] x [0, 2.7]
CAMERAS = [(np.array([1.6, 1.3, 1.45]), 0.4), (np.array([2.7, 1.9, 1.45]), -0.9), (np.array([1.1, 2.1, 1.45]), 2.2)]


def _bearings(h: int, w: int, sub: int = 1) -> np.ndarray:
    """(h sub, w sub, 3) bearings at sub x sub samples per pixel (DESIGN.md's formula)."""
    u = (np.arange(w * sub) + 0.5) / sub
    v = (np.arange(h * sub) + 0.5) / sub
    theta = np.pi * (1 - 2 * u[None, :] / w)
    phi = np.pi * (0.5 - v[:, None] / h)
    return np.stack(np.broadcast_arrays(np.cos(phi) * np.cos(theta), np.cos(phi) * np.sin(theta), np.sin(phi)), -1)


def _yaw(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# world planes n . X = c: ceiling z = sz, floor z = 0, walls x = sx, y = sy, x = 0, y = 0
_WORLD = [((0, 0, 1), BOX[2]), ((0, 0, -1), 0.0), ((1, 0, 0), BOX[0]), ((0, 1, 0), BOX[1])]
_WORLD += [((-1, 0, 0), 0.0), ((0, -1, 0), 0.0)]


def _render_box(centre: np.ndarray, yaw: float, h: int, sub: int = 3):
    """Image (3, h, 2h) (sub x sub supersampled), element index (h, 2h), camera-frame planes (6, 4)."""
    R = _yaw(yaw)
    n_w = np.array([n for n, _ in _WORLD], dtype=np.float64)
    c_w = np.array([c for _, c in _WORLD])
    d_cam = c_w - n_w @ centre  # distance of each plane from the camera
    n_cam = n_w @ R  # R^T n
    planes = np.concatenate([n_cam, d_cam[:, None]], 1)

    def hit(b):
        cos = b @ n_cam.T
        t = np.where(cos > 1e-9, d_cam / np.where(cos > 1e-9, cos, 1), np.inf)
        k = t.argmin(-1)
        return k, t.min(-1)

    b = _bearings(h, 2 * h, sub)
    _, t = hit(b)
    X = centre + (b * t[..., None]) @ R.T  # world points
    f = np.array([[7.1, 3.3, 5.2], [-4.4, 8.3, 2.9], [2.5, -3.7, 9.6], [9.9, 1.2, -6.1]])
    ph = np.array([0.3, 1.7, 2.9, 4.1])
    grey = 0.5 + 0.12 * np.sin(X @ f.T + ph).sum(-1) / 2
    img = grey.reshape(h, sub, 2 * h, sub).mean((1, 3))
    k, _ = hit(_bearings(h, 2 * h, 1))
    return np.repeat(img[None], 3, 0), k, planes


def _box_inputs(h: int = BOX_H):
    views = [_render_box(c, y, h) for c, y in CAMERAS]
    imgs = torch.as_tensor(np.stack([v[0] for v in views]), dtype=torch.float32)
    T = torch.as_tensor(
        np.stack([np.block([[_yaw(y), c[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]) for c, y in CAMERAS]),
        dtype=torch.float32,
    )
    S = torch.tensor([[1, 2], [0, 2], [0, 1]])
    planes = torch.as_tensor(np.stack([v[2] for v in views]), dtype=torch.float32)
    index = torch.as_tensor(np.stack([v[1] for v in views]))
    unit = planes[..., 3] / planes[:, 1:2, 3]
    return imgs, imgs[S], relative_pose(T[S], T), planes, index, unit


def test_box_room_distances_are_recovered():
    imgs, src, T_src_ref, planes, index, unit = _box_inputs()
    valid = torch.ones(3, 6, dtype=torch.bool)
    out = _pe(imgs, src, T_src_ref, planes[..., :3], index, unit, valid)
    assert out["cost"].shape == (3, 6, 64) and out["hypotheses"].shape == (64,)
    rel = (out["distance"] - planes[..., 3]) / planes[..., 3]
    # measured at BOX_H = 64: |rel| 0.0001-0.005 over the 18 elements, all of them measured
    assert out["measured"].all()
    assert rel.abs().max() < 0.02, rel
    assert torch.allclose(out["scale"], planes[:, 1, 3], rtol=0.01)
    assert ((out["confidence"] > 0) & (out["confidence"] <= 1)).all()


def test_box_room_flat_images_are_inferred():
    imgs, src, T_src_ref, planes, index, unit = _box_inputs(32)
    valid = torch.ones(3, 6, dtype=torch.bool)
    valid[2, 5] = False  # a padding element: NaN
    flat = torch.full_like(imgs, 0.6)
    out = _pe(
        flat,
        flat[torch.tensor([[1, 2], [0, 2], [0, 1]])],
        T_src_ref,
        planes[..., :3],
        index,
        unit,
        valid,
        fallback_camera_height=1.5,
        num_hypotheses=16,
        refine_hypotheses=4,
    )
    assert not out["measured"].any() and (out["confidence"] == 0).all()
    assert torch.allclose(out["scale"], torch.full((3,), 1.5))
    assert torch.allclose(out["distance"][valid], 1.5 * unit[valid])
    assert torch.isnan(out["distance"][2, 5])


def test_pixel_weight_and_float64():
    imgs, src, T_src_ref, planes, index, unit = _box_inputs(32)
    valid = torch.ones(3, 6, dtype=torch.bool)
    args = (imgs, src, T_src_ref, planes[..., :3], index, unit, valid)
    kw = dict(num_hypotheses=32, refine_hypotheses=8)
    # a zero weight on the floor's pixels: the floor is inferred from the walls and the ceiling
    out = _pe(*args, pixel_weight=(index != 1).float(), **kw)
    assert (out["weight"][:, 1] == 0).all() and not out["measured"][:, 1].any()
    assert torch.allclose(out["distance"][:, 1], out["scale"] * unit[:, 1])
    assert torch.allclose(out["distance"][:, 1], planes[:, 1, 3], rtol=0.02)
    # float64 gives the same answer as float32 (measured: 4e-5 m apart)
    one = [a[:1] for a in args]
    d32 = _pe(*one, **kw)
    d64 = _pe(*[a.double() if torch.is_floating_point(a) else a for a in one], **kw)
    assert d64["distance"].dtype == torch.float64
    assert torch.equal(d64["measured"], d32["measured"])
    assert torch.allclose(d64["distance"], d32["distance"].double(), atol=1e-3)


def test_resizing_and_batch_consistency():
    imgs, src, T_src_ref, planes, index, unit = _box_inputs(32)
    valid = torch.ones(3, 6, dtype=torch.bool)
    kw = dict(num_hypotheses=24, refine_hypotheses=6)
    big = F.interpolate(imgs, scale_factor=2, mode="nearest")  # 64 x 128 images on a 32 x 64 element map
    big_src = F.interpolate(src.flatten(0, 1), scale_factor=2, mode="nearest").reshape(3, 2, 3, 64, 128)
    whole = _pe(big, big_src, T_src_ref, planes[..., :3], index, unit, valid, **kw)
    small = _pe(imgs, src, T_src_ref, planes[..., :3], index, unit, valid, **kw)
    for key in ("distance", "measured", "cost", "scale"):
        assert torch.allclose(whole[key].float(), small[key].float(), atol=1e-5, equal_nan=True), key
    one = _pe(imgs[1:2], src[1:2], T_src_ref[1:2], planes[1:2, :, :3], index[1:2], unit[1:2], valid[1:2], **kw)
    for key in ("distance", "measured", "cost", "confidence"):
        assert torch.allclose(one[key].float(), small[key][1:2].float(), atol=1e-5, equal_nan=True), key


def test_bad_inputs_name_the_argument():
    imgs, src, T_src_ref, planes, index, unit = _box_inputs(16)
    valid = torch.ones(3, 6, dtype=torch.bool)
    args = [imgs, src, T_src_ref, planes[..., :3], index, unit, valid]

    def call(i, value, name, exc=ValueError, **kw):
        a = list(args)
        if i is not None:
            a[i] = value
        with pytest.raises(exc, match=name):
            _pe(*a, **kw)

    call(0, imgs[:, :2], "ref_image")
    call(1, src[:, :, :, :-2], "src_images")
    call(2, T_src_ref[:, :1], "T_src_ref")
    call(3, planes[..., :3] * 2, "element_normals")
    call(4, index[..., :-1], "element_index")
    call(4, index.float(), "element_index", TypeError)
    call(5, unit[:, :3], "unit_distances")
    call(6, valid[:1], "element_valid")
    call(None, None, "pixel_weight", pixel_weight=torch.ones(3, 16, 16))
    call(None, None, "spacing", spacing="log")


# -------------------------------------------------------------------------------------------- synthetic rooms

SYN_H = 128
SYN_KW = dict(num_hypotheses=48, refine_hypotheses=12)  # D = 48 as the learned MVS (the defaults 64 / 16 agree)


def _scene_inputs(preset: str, index: int, ref: int = 0):
    scene = generate_scene(0, index, GeneratorConfig(preset=preset, height=SYN_H, views_min=3, views_max=3))
    P = scene.panoramas
    imgs = torch.stack([torch.from_numpy(p.image).permute(2, 0, 1).float() / 255 for p in P])
    T = torch.stack([torch.from_numpy(p.T_world_cam) for p in P]).float()
    heights = [float(p.T_world_cam[2, 3] - scene.rooms[0].floor_z) for p in P]
    el = batch_elements([P[ref].layout], SYN_H, camera_heights=[heights[ref]])
    S = torch.tensor([[k for k in range(3) if k != ref]])
    args = (imgs[ref : ref + 1], imgs[S], relative_pose(T[S], T[ref : ref + 1]))
    return args, el, heights[ref]


def test_synthetic_textured_room_floor_and_scale():
    args, el, height = _scene_inputs("textured", 2)
    out = _pe(*args, el["normals"], el["index"], el["unit_distances"], el["valid"], **SYN_KW)
    # measured at SYN_H = 128 (seed 0, scene 2, view 0 against views 1, 2): floor error 0.0006 m, scale error
    # 0.0038 m, 6 of 6 elements measured, max relative error of a measured element 0.016 (scenes 0 and 5: floor
    # errors 0.003 and 0.008 m)
    assert abs(out["distance"][0, 1].item() - height) < 0.03
    assert abs(out["scale"][0].item() - height) < 0.03
    textured = el["valid"] & (out["weight"] >= 20)
    assert out["measured"][textured].float().mean() >= 0.6
    rel = ((out["distance"] - el["distances"]) / el["distances"])[out["measured"]]
    assert rel.abs().max() < 0.05
    assert torch.isfinite(out["distance"][el["valid"]]).all()


def test_synthetic_flat_paint_room_falls_back_to_the_scale_rule():
    args, el, height = _scene_inputs("textureless", 2)
    out = _pe(*args, el["normals"], el["index"], el["unit_distances"], el["valid"], **SYN_KW)
    v = el["valid"]
    assert torch.isfinite(out["distance"][v]).all() and (out["distance"][v] > 0).all()
    inferred = v & ~out["measured"]
    # the inferred elements follow the 2D layout at the common scale exactly
    assert torch.allclose(out["distance"][inferred], out["scale"][0] * el["unit_distances"][inferred])
    # flat paint leaves few pixels with texture (measured: 18% of the element pixels carry weight here, 4-18%
    # over scenes 0-5, against 33-70% on the textured preset)
    pixels = torch.bincount(el["index"][0][el["index"][0] >= 0], minlength=v.shape[1]).float()
    assert out["weight"][0][v[0]].sum() < 0.35 * pixels[v[0]].sum()
    # shading, door and window edges still fix the scale (measured: 0.002 m here, <= 0.018 m over scenes 0-5)
    assert abs(out["scale"][0].item() - height) < 0.05


# ------------------------------------------------------------------------------------------- fast internals


def test_box_sums_and_patch_all_match_box_filter():
    gen = torch.Generator().manual_seed(5)
    maps = torch.stack([torch.rand(3, 10, 20, generator=gen) for _ in range(3)], 1)
    for window in (1, 3, 5):
        rad = window // 2
        buf = torch.zeros(3, 3, 10, 20 + 2 * rad)
        buf[..., rad : rad + 20] = maps
        fast = box_sums(buf, window) / window**2
        slow = box_filter(maps, window)
        assert torch.allclose(fast, slow, atol=1e-6), window
    mask = torch.rand(2, 10, 20, generator=gen) > 0.1
    frac = box_filter(mask.float()[:, None], 5)[:, 0]
    assert torch.equal(patch_all(mask, 5), frac > 1.0 - 0.5 / 25)


def test_grey_warper_and_ncc_gray_match_the_reference_path():
    imgs, src, T_src_ref, planes, index, unit = _box_inputs(32)
    normals = planes[..., :3]
    hyp = unit[..., None] * torch.tensor([0.8, 1.4, 2.0, 2.6])  # (B, E, d)
    grids, valid = layout_homography_grids(normals, index, hyp, T_src_ref)
    warped = warp_volume(src, grids, valid)  # (B, K, 3, d, h, w)
    warper = GreyWarper(src.mean(2, keepdim=True), normals, index, T_src_ref)
    grey, valid2 = warper(hyp)
    assert torch.equal(valid, valid2)
    assert torch.allclose(grey, warped.mean(2), atol=1e-5)
    shared, _ = warper(torch.tensor([[1.0, 2.0]]).expand(3, 2))  # hypotheses shared by all elements
    assert shared.shape == (3, 2, 2, 32, 64)
    cost, count = ncc_cost(imgs, warped, valid)
    r = imgs.mean(1, keepdim=True)
    mr, vr = patch_stats(r, 5)
    for pix in (None, warper.pix_ok):  # the box filter of valid, and the shared per-pixel shortcut
        patch = None if pix is None else patch_all(pix, 5)
        c2, n2 = ncc_gray(r, mr, vr, grey, valid, 5, 1e-4, pix, patch)
        # float32 rounding: both paths lie ~3e-4 from a float64 ncc_cost on low-contrast patches
        assert torch.allclose(c2, cost, atol=1e-3) and torch.equal(n2, count)
    everywhere = torch.ones_like(valid)
    c3, n3 = ncc_gray(r, mr, vr, grey, everywhere, 5, 1e-4)
    c4, n4 = ncc_cost(imgs, warped, everywhere)
    assert torch.allclose(c3, c4, atol=1e-3) and torch.equal(n3, n4)
    # sample(): no zeros written and the validity left out (None) where it is exactly pix_ok, with the same costs
    raw, none = warper.sample(hyp)
    assert none is None and torch.equal(valid2, warper.pix_ok[:, None, None].expand_as(valid2))
    assert torch.allclose(raw.masked_fill(~valid2, 0.0), grey, atol=1e-7)
    pix = warper.pix_ok
    c5, n5 = ncc_gray(r, mr, vr, raw, None, 5, 1e-4, pix, patch_all(pix, 5))
    c6, n6 = ncc_gray(r, mr, vr, grey, valid2, 5, 1e-4, pix, patch_all(pix, 5))
    assert torch.allclose(c5, c6, atol=1e-6) and torch.equal(n5, n6)
    with pytest.raises(ValueError, match="pix_ok"):
        ncc_gray(r, mr, vr, raw, None, 5, 1e-4)
    # a hypothesis at the camera (distance 0) is invalid everywhere: the mask is given, not None
    _, at_camera = warper.sample(torch.cat([hyp[..., :1], torch.zeros_like(hyp[..., :1])], -1))
    assert at_camera is not None and not at_camera[:, :, 1].any()
    assert torch.equal(at_camera[:, :, 0], warper.pix_ok[:, None].expand_as(at_camera[:, :, 0]))


def test_downsample_index():
    index = torch.tensor([[[0, 0, 1, 1], [0, 0, 1, -1]]])
    assert _downsample_index(index, 2).tolist() == [[[0, -1]]]


def test_auto_coarse_downsample_halves_the_coarse_pass_from_512_rows():
    from layoutmvs.models.photometric import AUTO_DOWNSAMPLE_ROWS, coarse_factor

    assert AUTO_DOWNSAMPLE_ROWS == 512
    assert [coarse_factor("auto", h, 7) for h in (64, 256, 510, 512, 1024)] == [1, 1, 1, 2, 2]
    assert coarse_factor("auto", 514, 7) == 2 and coarse_factor(3, 64, 7) == 3 and coarse_factor(1, 1024, 7) == 1


def test_coarse_downsample_option():
    imgs, src, T_src_ref, planes, index, unit = _box_inputs()
    valid = torch.ones(3, 6, dtype=torch.bool)
    out = _pe(imgs, src, T_src_ref, planes[..., :3], index, unit, valid, coarse_downsample=2)
    rel = (out["distance"] - planes[..., 3]) / planes[..., 3]
    assert out["measured"].all() and rel.abs().max() < 0.02, rel
    with pytest.raises(ValueError, match="coarse_downsample"):
        PhotometricConfig(coarse_downsample=0)
    with pytest.raises(ValueError, match="coarse_downsample"):
        PhotometricConfig(coarse_downsample="half")
    assert PhotometricConfig().coarse_downsample == "auto"
    with pytest.raises(ValueError, match="coarse_downsample"):
        _pe(imgs, src, T_src_ref, planes[..., :3], index, unit, valid, coarse_downsample=3)


def test_the_cost_sums_on_the_weighted_rows_equal_those_on_the_whole_map():
    imgs, src, T_src_ref, planes, index, unit = _box_inputs(32)
    hyp = unit[..., None] * torch.tensor([0.7, 1.0, 1.3, 2.1])  # (B, E, d)
    weight = torch.rand(index.shape, generator=torch.Generator().manual_seed(1))
    weight[:, :9] = 0.0  # no weight on the top 9 and bottom 5 rows (e.g. the nadir cap)
    weight[:, 27:] = 0.0
    assert weighted_rows(weight, 5) == (7, 29)
    whole = weight.clone()  # the same sums to float rounding, but the band is the whole map
    whole[:, 0, 0] = whole[:, -1, 0] = 1e-30
    assert weighted_rows(whole, 5) == (0, 32)
    args = (imgs, src, T_src_ref, planes[..., :3], index, hyp)
    num, den = _element_curves(*args, weight, 5, 3, 1e-4)
    num2, den2 = _element_curves(*args, whole, 5, 3, 1e-4)
    assert (den > 0).any() and torch.allclose(den, den2, rtol=1e-6) and torch.allclose(num, num2, rtol=1e-5)
    zeros = _element_curves(*args, torch.zeros_like(weight), 5, 3, 1e-4)
    assert all(torch.equal(z, torch.zeros(3, 6, 4)) for z in zeros)


def test_the_pixel_mask_shortcut_gives_the_same_results_as_the_full_validity(monkeypatch):
    """GreyWarper.sample's None (the validity is the pixel mask) and the weight sums made once give the same
    distances and curves as the full per-sample validity (forced here): the same sums (a float tolerance, as
    every test here compares floats)."""
    from layoutmvs.models import ncc

    imgs, src, T_src_ref, planes, index, unit = _box_inputs(32)
    valid = torch.ones(3, 6, dtype=torch.bool)
    fast = _pe(imgs, src, T_src_ref, planes[..., :3], index, unit, valid)
    sample = ncc.GreyWarper.sample
    calls = {"none": 0}

    def full(self, hyp):
        out, v = sample(self, hyp)
        calls["none"] += v is None
        return out, (self.pix_ok[:, None, None].expand(out.shape).clone() if v is None else v)

    monkeypatch.setattr(ncc.GreyWarper, "sample", full)
    slow = _pe(imgs, src, T_src_ref, planes[..., :3], index, unit, valid)
    assert calls["none"] > 0  # the shortcut was there to be taken
    for key in ("distance", "cost", "confidence", "weight"):
        assert torch.allclose(fast[key], slow[key], rtol=1e-6, atol=1e-7, equal_nan=True), key
    assert torch.equal(fast["measured"], slow["measured"])
