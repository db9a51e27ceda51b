"""Pixel confidences of the MVS module (paper Sec. 3.4): ``c_p = c^a_p * c^s_p``.

* :class:`AttentionHead`, the self-attention confidence ``c^a``: a four-layer CNN on the image with a
  sigmoid, at the cost volume's 1/4 resolution. It has no target of its own: it learns only through
  the depth loss (the compression of eq. 3 is renormalised, so only relative weights matter).
* :class:`SemanticHead`: a small segmentation network (the paper uses HoHoNet) trained on the
  docs/design.md classes (0 unknown, 1 ceiling, 2 floor, 3 wall, 4 door, 5 window, 6 object), giving
  logits and features at 1/4 resolution.
* :func:`semantic_confidence`, the semantic confidence ``c^s``: ``"none"`` (1 everywhere), ``"user"``
  (1 for ceiling, floor and wall, 0 otherwise -- on predicted logits the soft version, the
  probability of those three classes; on given label maps the exact 0/1), or ``"learned"`` (an MLP,
  :class:`SemanticMLP`, on the semantic features and class probabilities, with a sigmoid).

:class:`ConfidenceConfig` holds the switches that choose them (``attention``, ``semantic`` and
``semantic_source``: the semantic head's prediction or given label maps), validated once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import torch
from torch import nn

from layoutmvs.geometry.checks import check_shape

from .layout_net import IMAGENET_MEAN, IMAGENET_STD, CircularConv2d
from .mvs import wrap_upsample

__all__ = [
    "NUM_CLASSES",
    "LAYOUT_CLASSES",
    "SEMANTIC_MODES",
    "SEMANTIC_SOURCES",
    "ConfidenceConfig",
    "AttentionHead",
    "SemanticHead",
    "SemanticMLP",
    "semantic_confidence",
    "labels_to_resolution",
]

NUM_CLASSES = 7
#: Classes that belong to the layout (docs/design.md): ceiling, floor, wall.
LAYOUT_CLASSES = (1, 2, 3)
SEMANTIC_MODES = ("none", "user", "learned")
#: Where ``"user"`` reads the classes: the semantic head's prediction or the given label maps.
SEMANTIC_SOURCES = ("predicted", "given")


@dataclass(frozen=True)
class ConfidenceConfig:
    """Which pixel confidences ``c = c^a c^s`` the MVS module uses, validated at construction.

    Attributes:
        attention: use the self-attention confidence ``c^a`` (:class:`AttentionHead`).
        semantic: ``"none"`` | ``"user"`` | ``"learned"`` semantic confidence ``c^s``
            (:func:`semantic_confidence`).
        semantic_source: ``"predicted"`` (the semantic head) or ``"given"`` (label maps that come with
            the input), for ``"user"``.
    """

    attention: bool = True
    semantic: str = "user"
    semantic_source: str = "predicted"

    def __post_init__(self) -> None:
        if not isinstance(self.attention, bool):
            raise ValueError(f"attention: expected true or false, got {self.attention!r}")
        if self.semantic not in SEMANTIC_MODES:
            raise ValueError(f"semantic: expected one of {SEMANTIC_MODES}, got {self.semantic!r}")
        if self.semantic_source not in SEMANTIC_SOURCES:
            raise ValueError(f"semantic_source: expected one of {SEMANTIC_SOURCES}, got {self.semantic_source!r}")

    @property
    def needs_semantic_head(self) -> bool:
        """The learned MLP reads the head's features; ``"user"`` reads its prediction unless labels are given."""
        return self.semantic == "learned" or (self.semantic == "user" and self.semantic_source == "predicted")

    @property
    def needs_semantic_mlp(self) -> bool:
        """``semantic="learned"``."""
        return self.semantic == "learned"

    @property
    def uses_given_labels(self) -> bool:
        """``semantic_source="given"``: the input's label maps feed ``c^s``."""
        return self.semantic_source == "given"


def _block(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    conv = CircularConv2d(c_in, c_out, 3, stride=stride)
    return nn.Sequential(conv, nn.GroupNorm(min(4, c_out), c_out), nn.ReLU(True))


class _Normalise(nn.Module):
    mean: torch.Tensor  # buffers
    std: torch.Tensor

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)


def _check_images(images: torch.Tensor) -> None:
    check_shape(images, ["B", 3, "H", "W"], "images")
    if images.shape[-1] % 4 or images.shape[-2] % 4:
        raise ValueError(f"images: H and W must be multiples of 4, got {tuple(images.shape[-2:])}")


class AttentionHead(nn.Module):
    """Self-attention confidence ``c^a``: four circular conv layers and a sigmoid.

    Args:
        hidden: channels of the hidden layers.
        init_confidence: the initial output everywhere (the last bias starts at its logit).

    Forward: ``images (B, 3, H, W)`` in ``[0, 1]`` -> ``(B, 1, H/4, W/4)`` in ``(0, 1)``.
    """

    def __init__(self, hidden: int = 16, init_confidence: float = 0.9) -> None:
        super().__init__()
        if not 0.0 < init_confidence < 1.0:
            raise ValueError(f"init_confidence: must be in (0, 1), got {init_confidence}")
        self.norm = _Normalise()
        self.body = nn.Sequential(_block(3, hidden, 2), _block(hidden, hidden, 2), _block(hidden, hidden))
        self.out = CircularConv2d(hidden, 1, 3, bias=True)
        with torch.no_grad():
            nn.init.normal_(self.out.conv.weight, std=1e-3)
            assert self.out.conv.bias is not None  # built with bias=True
            self.out.conv.bias.fill_(float(torch.logit(torch.tensor(init_confidence))))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``(B, 3, H, W)`` -> ``(B, 1, H/4, W/4)``."""
        _check_images(images)
        return torch.sigmoid(self.out(self.body(self.norm(images))))


class SemanticHead(nn.Module):
    """A small segmentation net: ``images (B, 3, H, W)`` -> ``logits (B, 7, H/4, W/4)``, ``feature (B, F, H/4, W/4)``.

    Args:
        base: channels of the first stage; the encoder reaches stride 16 and the decoder returns to 4.
        num_classes: classes (docs/design.md: 7).
    """

    def __init__(self, base: int = 16, num_classes: int = NUM_CLASSES) -> None:
        super().__init__()
        self.norm = _Normalise()
        self.enc4 = nn.Sequential(_block(3, base, 2), _block(base, base, 2), _block(base, base))
        self.enc8 = nn.Sequential(_block(base, 2 * base, 2), _block(2 * base, 2 * base))
        self.enc16 = nn.Sequential(_block(2 * base, 4 * base, 2), _block(4 * base, 4 * base))
        self.dec8 = _block(4 * base + 2 * base, 2 * base)
        self.dec4 = _block(2 * base + base, base)
        self.classifier = nn.Conv2d(base, num_classes, 1)
        self.feature_channels = base
        self.num_classes = num_classes

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """``(B, 3, H, W)`` (``H`` a multiple of 16) -> logits and features at ``H/4 x W/4``."""
        _check_images(images)
        if images.shape[-2] % 16:
            raise ValueError(f"images: H must be a multiple of 16, got {images.shape[-2]}")
        x4 = self.enc4(self.norm(images))
        x8 = self.enc8(x4)
        x16 = self.enc16(x8)
        y8 = self.dec8(torch.cat([wrap_upsample(x16, (2, 2)), x8], 1))
        y4 = self.dec4(torch.cat([wrap_upsample(y8, (2, 2)), x4], 1))
        return {"logits": self.classifier(y4), "feature": y4}


class SemanticMLP(nn.Module):
    """Learned semantic confidence: a per-pixel MLP (1x1 convs) on semantic features + class probabilities.

    Forward: ``feature (B, F, h, w)``, ``probs (B, 7, h, w)`` -> ``(B, 1, h, w)`` in ``(0, 1)``.
    """

    def __init__(self, feature_channels: int = 16, num_classes: int = NUM_CLASSES, hidden: int = 16) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Conv2d(feature_channels + num_classes, hidden, 1), nn.ReLU(True), nn.Conv2d(hidden, 1, 1)
        )
        with torch.no_grad():
            last = cast(nn.Conv2d, self.mlp[-1])  # the Conv2d built above (default bias=True)
            assert last.bias is not None
            last.bias.fill_(2.0)

    def forward(self, feature: torch.Tensor, probs: torch.Tensor) -> torch.Tensor:
        """``(B, F, h, w)``, ``(B, C, h, w)`` -> ``(B, 1, h, w)``."""
        check_shape(feature, ["B", "F", "h", "w"], "feature")
        check_shape(probs, [feature.shape[0], "C", feature.shape[2], feature.shape[3]], "probs")
        return torch.sigmoid(self.mlp(torch.cat([feature, probs], dim=1)))


def labels_to_resolution(labels: torch.Tensor, height: int) -> torch.Tensor:
    """Nearest-neighbour resize of label maps ``(B, H, W)`` to ``(B, height, 2 height)`` (pixel centres)."""
    check_shape(labels, ["B", "H", "W"], "labels")
    H, W = labels.shape[-2:]
    rows = ((torch.arange(height, device=labels.device) + 0.5) * H / height).long().clamp_max(H - 1)
    cols = ((torch.arange(2 * height, device=labels.device) + 0.5) * W / (2 * height)).long().clamp_max(W - 1)
    return labels[:, rows][:, :, cols]


def semantic_confidence(
    mode: str,
    logits: torch.Tensor | None = None,
    labels: torch.Tensor | None = None,
    feature: torch.Tensor | None = None,
    mlp: nn.Module | None = None,
) -> torch.Tensor | None:
    """``c^s`` ``(B, 1, h, w)`` (or ``None`` for ``"none"``: a confidence of 1 everywhere).

    Args:
        mode: ``"none"``, ``"user"`` or ``"learned"``.
        logits: predicted ``(B, 7, h, w)`` class logits.
        labels: given ``(B, h, w)`` class maps (used by ``"user"`` instead of ``logits`` when given).
        feature: ``(B, F, h, w)`` semantic features (``"learned"``).
        mlp: the :class:`SemanticMLP` (``"learned"``).
    """
    if mode not in SEMANTIC_MODES:
        raise ValueError(f"semantic: expected one of {SEMANTIC_MODES}, got {mode!r}")
    if mode == "none":
        return None
    if mode == "user":
        if labels is not None:
            check_shape(labels, ["B", "h", "w"], "labels")
            keep = torch.zeros_like(labels, dtype=torch.bool)
            for c in LAYOUT_CLASSES:
                keep |= labels == c
            return keep[:, None].float()
        if logits is None:
            raise ValueError("semantic='user' needs predicted logits or given labels")
        probs = torch.softmax(logits, dim=1)
        return probs[:, list(LAYOUT_CLASSES)].sum(1, keepdim=True)
    if logits is None or feature is None or mlp is None:
        raise ValueError("semantic='learned' needs logits, features and the MLP")
    return cast(torch.Tensor | None, mlp(feature, torch.softmax(logits, dim=1)))
