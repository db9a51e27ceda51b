"""Tests of the monocular layout network, the scale head and the layout losses."""

from __future__ import annotations

import math

import pytest
import torch

from layoutmvs.models.layout_net import LayoutNet, wrap_resample_columns
from layoutmvs.models.losses import layout_loss, scale_loss
from layoutmvs.models.scale_head import ScaleHead

SEQUENCES = ["lstm", "conv", "transformer"]
#: Rolling the input by 32 k columns must roll the outputs by 32 k columns to within this (radians / logits).
#: Measured at initialisation: <= 5e-7 for all three sequence models (float32).
EQUIVARIANCE_ATOL = 1e-5
#: Parameter budget of the default configuration (measured: 1.51M lstm, 1.51M conv, 1.58M transformer).
MAX_PARAMS = 2_000_000


def _synthetic_room(height: int, phase: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A two-tone ceiling/wall/floor panorama whose boundaries are known.

    Returns image ``(3, H, 2H)`` in [0, 1], boundary latitudes ``(2, 2H)`` in radians at the column
    centres, and a soft corner target ``(1, 2H)`` peaking where the boundaries have their extrema.
    """
    width = 2 * height
    u = torch.arange(width, dtype=torch.float32) + 0.5
    theta = math.pi * (1.0 - 2.0 * u / width)
    wave = torch.cos(2.0 * theta + phase)
    ceiling = 0.5 + 0.15 * wave
    floor = -0.6 - 0.15 * wave
    phi = math.pi * (0.5 - (torch.arange(height, dtype=torch.float32) + 0.5) / height)
    top = phi[:, None] > ceiling[None]
    bottom = phi[:, None] < floor[None]
    colours = torch.tensor([[0.9, 0.9, 0.85], [0.6, 0.4, 0.3], [0.2, 0.25, 0.3]])
    image = torch.where(
        top[None],
        colours[0][:, None, None],
        torch.where(bottom[None], colours[2][:, None, None], colours[1][:, None, None]),
    )
    angle = torch.remainder(2.0 * theta + phase, math.pi)
    dist_cols = torch.minimum(angle, math.pi - angle) / 2.0 * width / (2.0 * math.pi)
    corner = torch.exp(-dist_cols / 2.0)[None]
    return image, torch.stack([ceiling, floor]), corner


@pytest.mark.parametrize("sequence", SEQUENCES)
@pytest.mark.parametrize("height", [64, 128])
@pytest.mark.parametrize("batch", [1, 2])
def test_shapes_and_finite(sequence: str, height: int, batch: int) -> None:
    model = LayoutNet(sequence=sequence).eval()
    images = torch.rand(batch, 3, height, 2 * height)
    with torch.no_grad():
        out = model(images)
    assert out["boundary"].shape == (batch, 2, 2 * height)
    assert out["corner"].shape == (batch, 1, 2 * height)
    assert out["feature"].shape == (batch, model.channels[-1])
    for key, value in out.items():
        assert torch.isfinite(value).all(), key


def test_initial_prediction_is_a_plausible_room() -> None:
    model = LayoutNet().eval()
    with torch.no_grad():
        out = model(torch.rand(1, 3, 64, 128))
    assert torch.allclose(out["boundary"][:, 0], torch.full((1, 128), 0.5), atol=0.05)
    assert torch.allclose(out["boundary"][:, 1], torch.full((1, 128), -0.6), atol=0.05)
    assert (torch.sigmoid(out["corner"]) < 0.2).all()


@pytest.mark.parametrize(
    "shape",
    [(1, 3, 64, 96), (1, 3, 48, 96), (1, 3, 80, 160), (3, 64, 128), (1, 1, 64, 128)],
    ids=["not-2to1", "H-not-x32", "H80", "no-batch", "one-channel"],
)
def test_bad_input_raises(shape: tuple[int, ...]) -> None:
    model = LayoutNet(sequence="conv")
    with pytest.raises(ValueError, match="images"):
        model(torch.rand(*shape))


def test_bad_options_raise() -> None:
    with pytest.raises(ValueError, match="sequence"):
        LayoutNet(sequence="gru")
    with pytest.raises(ValueError, match="step"):
        LayoutNet(step=3)
    with pytest.raises(ValueError, match="channels"):
        LayoutNet(channels=(32, 64, 128))


@pytest.mark.parametrize("sequence", SEQUENCES)
@pytest.mark.parametrize(("height", "k"), [(64, 1), (128, 3)])
def test_roll_equivariance(sequence: str, height: int, k: int) -> None:
    model = LayoutNet(sequence=sequence).eval()
    images = torch.rand(2, 3, height, 2 * height)
    shift = 32 * k
    with torch.no_grad():
        out = model(images)
        rolled = model(torch.roll(images, shift, dims=-1))
    for key in ("boundary", "corner"):
        expected = torch.roll(out[key], shift, dims=-1)
        err = (rolled[key] - expected).abs().max().item()
        assert err <= EQUIVARIANCE_ATOL, f"{sequence} {key}: max error {err:.2e}"
    assert torch.allclose(rolled["feature"], out["feature"], atol=EQUIVARIANCE_ATOL)


def test_wrap_resample_columns_wraps_and_is_exact_on_constants() -> None:
    x = torch.arange(4, dtype=torch.float64).view(1, 1, 4)
    y = wrap_resample_columns(x, 8)
    # Output column 0 sits at input position -0.25: 0.75 * x[0] + 0.25 * x[3] (across the seam).
    assert y[0, 0, 0].item() == pytest.approx(0.75 * 0 + 0.25 * 3)
    assert y[0, 0, 1].item() == pytest.approx(0.25)
    const = torch.full((2, 3, 5), 1.5)
    assert torch.allclose(wrap_resample_columns(const, 20), torch.full((2, 3, 20), 1.5))
    shifted = wrap_resample_columns(torch.roll(x, 1, dims=-1), 8)
    assert torch.allclose(shifted, torch.roll(y, 2, dims=-1))


@pytest.mark.parametrize("sequence", SEQUENCES)
def test_gradients_reach_every_parameter(sequence: str) -> None:
    model = LayoutNet(sequence=sequence, dropout=0.1)
    head = ScaleHead(model.channels[-1])
    image, boundary, corner = _synthetic_room(64, 0.3)
    out = model(image[None])
    loss = layout_loss(out, {"boundary": boundary[None], "corner": corner[None]})["loss"]
    loss = loss + scale_loss(head(out["feature"]), torch.tensor([2.5]))
    loss.backward()
    missing = [n for n, p in [*model.named_parameters(), *head.named_parameters()] if p.grad is None]
    assert not missing, f"no gradient for {missing}"
    nonfinite = [n for n, p in model.named_parameters() if not torch.isfinite(p.grad).all()]
    assert not nonfinite


@pytest.mark.parametrize("sequence", SEQUENCES)
def test_parameter_count(sequence: str) -> None:
    model = LayoutNet(sequence=sequence)
    count = sum(p.numel() for p in model.parameters())
    encoder = sum(p.numel() for p in model.encoder.parameters())
    assert count < MAX_PARAMS, f"LayoutNet({sequence!r}) has {count:,} parameters (encoder {encoder:,})"


def test_overfits_two_synthetic_rooms() -> None:
    """80 Adam steps (lr 3e-3) on two 64x128 rooms: boundary L1 0.095 rad -> ~0.007 rad (measured); assert < 0.02."""
    data = [_synthetic_room(64, phase) for phase in (0.3, 1.4)]
    images = torch.stack([d[0] for d in data])
    target = {"boundary": torch.stack([d[1] for d in data]), "corner": torch.stack([d[2] for d in data])}
    model = LayoutNet(sequence="lstm")
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(80):
        losses = layout_loss(model(images), target)
        if first is None:
            first = losses["boundary_l1"].item()
        optimiser.zero_grad()
        losses["loss"].backward()
        optimiser.step()
    model.eval()
    with torch.no_grad():
        final = layout_loss(model(images), target)
    l1 = final["boundary_l1"].item()
    assert l1 < 0.02, f"boundary L1 {first:.4f} -> {l1:.4f} rad after 80 steps"
    assert final["corner_bce"].item() < 0.3


def test_layout_loss_hand_computed() -> None:
    boundary = torch.tensor([[[0.5, 0.4, 0.3], [-0.6, -0.5, -0.7]]])
    perfect = {"boundary": boundary, "corner": torch.zeros(1, 1, 3)}
    target = {"boundary": boundary.clone(), "corner": torch.full((1, 1, 3), 0.5)}
    out = layout_loss(perfect, target)
    assert out["boundary_l1"].item() == 0.0
    assert out["corner_bce"].item() == pytest.approx(math.log(2.0), rel=1e-6)
    assert out["loss"].item() == pytest.approx(math.log(2.0), rel=1e-6)
    assert layout_loss(perfect, target, corner_weight=0.0)["loss"].item() == 0.0

    off = {"boundary": boundary + torch.tensor([0.1, 0.0, 0.0]), "corner": torch.tensor([[[0.0, 2.0, -2.0]]])}
    hard = {"boundary": boundary, "corner": torch.tensor([[[0.5, 1.0, 0.0]]])}
    out = layout_loss(off, hard, corner_weight=2.0)
    # L1: column 0 of both rows is off by 0.1, the other four entries are exact -> 2 * 0.1 / 6.
    assert out["boundary_l1"].item() == pytest.approx(0.2 / 6, rel=1e-6)
    bce = (math.log(2.0) + 2 * math.log1p(math.exp(-2.0))) / 3
    assert out["corner_bce"].item() == pytest.approx(bce, rel=1e-6)
    assert out["loss"].item() == pytest.approx(0.2 / 6 + 2.0 * bce, rel=1e-6)


def test_layout_loss_mask() -> None:
    pred = {"boundary": torch.zeros(1, 2, 4), "corner": torch.zeros(1, 1, 4)}
    tb = torch.tensor([[[1.0, 0.0, 5.0, 5.0], [1.0, 0.0, 5.0, 5.0]]])
    target = {"boundary": tb, "corner": torch.full((1, 1, 4), 0.5), "mask": torch.tensor([[True, True, False, False]])}
    out = layout_loss(pred, target)
    assert out["boundary_l1"].item() == pytest.approx(0.5)
    assert out["corner_bce"].item() == pytest.approx(math.log(2.0), rel=1e-6)
    empty = dict(target, mask=torch.zeros(1, 4))
    assert layout_loss(pred, empty)["loss"].item() == 0.0
    with pytest.raises(ValueError, match="mask"):
        layout_loss(pred, dict(target, mask=torch.ones(4)))
    with pytest.raises(ValueError, match="target"):
        layout_loss(pred, {"boundary": torch.zeros(1, 2, 3), "corner": torch.zeros(1, 1, 4)})


def test_scale_head_and_loss() -> None:
    head = ScaleHead(256)
    features = torch.randn(4, 256) * 3.0
    height = head(features)
    assert height.shape == (4,)
    assert (height > 0).all()
    assert torch.allclose(height, torch.full((4,), 2.8), atol=0.05), height
    assert scale_loss(torch.tensor([2.0, 3.0]), torch.tensor([2.5, 2.5])).item() == pytest.approx(0.5)
    with pytest.raises(ValueError, match="feature"):
        head(torch.randn(4, 128))
    with pytest.raises(ValueError, match="pred_room_height"):
        scale_loss(torch.ones(2, 1), torch.ones(2))
    # Positive even for extreme inputs (softplus).
    assert (head(torch.randn(2, 256) * 1e4) > 0).all()
