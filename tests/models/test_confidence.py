"""Pixel confidences (layoutmvs.models.confidence): attention, semantic head, c^s modes."""

from __future__ import annotations

import pytest
import torch

from layoutmvs.models.confidence import (
    AttentionHead,
    SemanticHead,
    SemanticMLP,
    labels_to_resolution,
    semantic_confidence,
)


def test_attention_head_shape_range_and_initial_value() -> None:
    torch.manual_seed(0)
    head = AttentionHead(hidden=8, init_confidence=0.9)
    img = torch.rand(2, 3, 32, 64, requires_grad=True)
    c = head(img)
    assert c.shape == (2, 1, 8, 16)
    assert ((c > 0) & (c < 1)).all()
    assert torch.allclose(c, torch.full_like(c, 0.9), atol=0.02)
    c.sum().backward()
    assert head.out.conv.bias.grad is not None and img.grad is not None
    with pytest.raises(ValueError, match="images"):
        head(torch.rand(2, 3, 30, 60))
    with pytest.raises(ValueError, match="init_confidence"):
        AttentionHead(init_confidence=1.0)


def test_semantic_head_shapes_and_seam_equivariance() -> None:
    torch.manual_seed(0)
    head = SemanticHead(base=8).eval()
    img = torch.rand(1, 3, 32, 64)
    out = head(img)
    assert out["logits"].shape == (1, 7, 8, 16) and out["feature"].shape == (1, 8, 8, 16)
    with torch.no_grad():
        rolled = head(torch.roll(img, 16, dims=-1))["logits"]
    assert torch.allclose(rolled, torch.roll(out["logits"], 4, dims=-1), atol=1e-4)  # 16 px at stride 4


def test_user_confidence_from_labels_is_exact_and_from_logits_is_the_layout_probability() -> None:
    labels = torch.tensor([[[0, 1, 2, 3, 4, 5, 6, 3]]])
    c = semantic_confidence("user", labels=labels)
    assert c.tolist() == [[[[0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]]]]
    logits = torch.full((1, 7, 1, 2), -20.0)
    logits[0, 2, 0, 0] = 20.0  # floor
    logits[0, 6, 0, 1] = 20.0  # object
    c = semantic_confidence("user", logits=logits)
    assert c[0, 0, 0, 0].item() == pytest.approx(1.0, abs=1e-6)
    assert c[0, 0, 0, 1].item() == pytest.approx(0.0, abs=1e-6)
    # Hand-computed soft case: uniform logits -> 3 of 7 classes.
    assert semantic_confidence("user", logits=torch.zeros(1, 7, 1, 1)).item() == pytest.approx(3 / 7)
    assert semantic_confidence("none") is None
    mlp = SemanticMLP(feature_channels=4)
    learned = semantic_confidence("learned", logits=torch.zeros(1, 7, 2, 4), feature=torch.zeros(1, 4, 2, 4), mlp=mlp)
    assert learned.shape == (1, 1, 2, 4) and ((learned > 0) & (learned < 1)).all()
    with pytest.raises(ValueError, match="semantic"):
        semantic_confidence("always")
    with pytest.raises(ValueError, match="learned"):
        semantic_confidence("learned", logits=torch.zeros(1, 7, 2, 4))


def test_labels_to_resolution_takes_the_label_under_each_pixel_centre() -> None:
    labels = torch.arange(32).view(1, 4, 8)
    small = labels_to_resolution(labels, 2)
    # target pixel centres (0.5, 1.5) rows -> source rows 1, 3; cols (0.5..3.5) * 2 -> 1, 3, 5, 7
    assert small.tolist() == [[[9, 11, 13, 15], [25, 27, 29, 31]]]
