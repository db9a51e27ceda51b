"""Fine-tuning a layout system on per-column weighted targets: the training loop of ``layoutmvs adapt``.

:func:`finetune_layout` runs a bounded number of optimiser steps of a layout network (the
:class:`~layoutmvs.systems.layout_model.LayoutModel` that ``adapt`` loads, or a
:class:`~layoutmvs.systems.layout.LayoutSystem`: the same parts) on a fixed set of panoramas and their targets
(``boundary (N, 2, W)`` rad, ``corner (N, 1, W)``, ``weight (N, W)``; e.g. the pseudo-labels of
:mod:`layoutmvs.fusion.pseudo_label`), with

* the loss of eq. (1) (:func:`~layoutmvs.models.losses.layout_loss`) with ``weight`` as the column mask
  (a weighted mean over the batch's columns);
* an optional **anchor** towards the network's own outputs before fine-tuning, ``anchor_weight *
  (|B - B_0| + BCE(C, sigmoid(C_0)))`` averaged over every column: it keeps the columns the pseudo-labels
  say little about (low weight) where they were, and bounds how far a few hundred steps can drift;
* augmentation that keeps images and targets true to each other: a mirror (probability 1/2; columns
  ``j -> W - 1 - j``), a yaw roll by a uniform whole number of columns (the targets roll with the
  image) and per-image photometric jitter (:func:`~layoutmvs.data.augment.photometric_jitter`);
* AdamW at a constant learning rate (torch's fused kernel), gradients clipped to norm 1: a plain PyTorch loop
  (no Lightning ``Trainer``; nothing here imports ``pytorch_lightning``).

Randomness comes from one ``numpy.random.Generator`` seeded with ``seed`` (batches, augmentation), and
torch's generator is seeded with it too (inside :func:`torch.random.fork_rng`, so the caller's state is
left as it was): the same inputs and seed give bit-identical weights on the CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from layoutmvs.models.losses import layout_loss

__all__ = ["FinetuneConfig", "FinetuneHistory", "WeightedLoss", "finetune_layout", "weighted_loss"]


@dataclass(frozen=True)
class FinetuneConfig:
    """Settings of :func:`finetune_layout`.

    Attributes:
        steps: optimiser steps (``>= 0``).
        lr: AdamW learning rate.
        batch_size: panoramas per step (at most the number of panoramas).
        weight_decay: AdamW weight decay.
        anchor_weight: weight of the anchor towards the outputs before fine-tuning (0 = off).
        flip, roll, photometric: the augmentations (see the module docstring).
        frozen_blocks: the encoder's leading blocks held fixed (0: none; 1: the stem; 2: the stem and the first
            stage; ...): their weights are not in the optimiser and no gradient is computed for them or below
            them, which saves the costliest part of the backward pass (the full-resolution convolutions).
        seed: seed of the batches and augmentations.
    """

    steps: int = 200
    lr: float = 3e-4
    batch_size: int = 4
    weight_decay: float = 0.0
    anchor_weight: float = 0.5
    flip: bool = True
    roll: bool = True
    photometric: bool = True
    frozen_blocks: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if int(self.frozen_blocks) < 0:
            raise ValueError(f"frozen_blocks: expected >= 0, got {self.frozen_blocks}")
        if int(self.steps) < 0:
            raise ValueError(f"steps: expected >= 0, got {self.steps}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr: expected a positive number, got {self.lr}")
        if int(self.batch_size) < 1:
            raise ValueError(f"batch_size: expected >= 1, got {self.batch_size}")
        for name in ("weight_decay", "anchor_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a number >= 0, got {v}")


def _check(images: torch.Tensor, targets: dict[str, torch.Tensor]) -> None:
    if images.dim() != 4 or images.shape[1] != 3 or images.shape[-1] != 2 * images.shape[-2]:
        raise ValueError(f"images: expected shape (N, 3, H, 2H), got {tuple(images.shape)}")
    N, W = int(images.shape[0]), int(images.shape[-1])
    want = {"boundary": (N, 2, W), "corner": (N, 1, W), "weight": (N, W)}
    for key, shape in want.items():
        if key not in targets:
            raise ValueError(f"targets: missing {key!r}")
        if tuple(targets[key].shape) != shape:
            raise ValueError(f"targets[{key!r}]: expected shape {shape}, got {tuple(targets[key].shape)}")
    if N == 0:
        raise ValueError("images: need at least one panorama")


def _augment(
    x: torch.Tensor, maps: list[torch.Tensor], rng: np.random.Generator, config: FinetuneConfig
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Mirror / roll each sample (images and per-column maps together), then jitter the images.

    ``x (B, 3, H, W)``; every map ``(B, ..., W)``. The draws happen in a fixed order per sample.
    """
    B, W = int(x.shape[0]), int(x.shape[-1])
    xs: list[torch.Tensor] = []
    ms: list[list[torch.Tensor]] = [[] for _ in maps]
    for b in range(B):
        mirror = bool(rng.random() < 0.5)
        shift = int(rng.integers(0, W))
        xb, mb = x[b], [m[b] for m in maps]
        if config.flip and mirror:
            xb, mb = xb.flip(-1), [m.flip(-1) for m in mb]
        if config.roll and shift:
            xb, mb = torch.roll(xb, shift, dims=-1), [torch.roll(m, shift, dims=-1) for m in mb]
        xs.append(xb)
        for k, m in enumerate(mb):
            ms[k].append(m)
    out = torch.stack(xs)
    if config.photometric:
        from layoutmvs.data.augment import photometric_jitter

        out = photometric_jitter(out, rng)
    return out, [torch.stack(m) for m in ms]


def _adamw(params: list[torch.nn.Parameter], config: FinetuneConfig) -> torch.optim.Optimizer:
    """AdamW, torch's fused kernel where the parameters' device has one (CPU from torch 2.4, CUDA): one pass over
    every tensor, about 2 ms a step against 11-14 ms for the default on this CPU, the same update to float rounding
    (~1e-9 on the shipped network's weights); else the default implementation."""
    lr, wd = float(config.lr), float(config.weight_decay)
    try:
        return torch.optim.AdamW(params, lr=lr, weight_decay=wd, fused=True)
    except (RuntimeError, TypeError, ValueError):  # an older torch or a device without the fused kernel
        return torch.optim.AdamW(params, lr=lr, weight_decay=wd)


def frozen_parameters(model: Any, blocks: int) -> list[torch.nn.Parameter]:
    """The parameters of ``model``'s first ``blocks`` encoder blocks (``model.net.encoder.leading_blocks``);
    ``[]`` for 0. A model without such an encoder is refused for ``blocks > 0`` (one ``ValueError``)."""
    if int(blocks) == 0:
        return []
    encoder: Any = getattr(getattr(model, "net", None), "encoder", None)
    if not hasattr(encoder, "leading_blocks"):
        raise ValueError(
            f"frozen_blocks: {type(model).__name__} has no layout encoder whose blocks could be held fixed"
        )
    return [p for block in encoder.leading_blocks(int(blocks)) for p in block.parameters()]


def _anchor_loss(out: dict[str, torch.Tensor], b0: torch.Tensor, c0: torch.Tensor) -> torch.Tensor:
    l1 = (out["boundary"] - b0).abs().mean()
    bce = F.binary_cross_entropy_with_logits(out["corner"], torch.sigmoid(c0))
    return l1 + bce


@dataclass(frozen=True)
class WeightedLoss:
    """:func:`weighted_loss`: eq. (1)'s ``loss = boundary_l1 + corner_weight * corner_bce`` and its two terms,
    the weighted means over every panorama's columns."""

    loss: float
    boundary_l1: float
    corner_bce: float

    def to_json(self) -> dict[str, float]:
        return {"loss": self.loss, "boundary_l1": self.boundary_l1, "corner_bce": self.corner_bce}


@dataclass(frozen=True)
class FinetuneHistory:
    """What :func:`finetune_layout` did: its ``config``, every step's total ``losses`` (rounded to 1e-6), and
    ``loss_first`` / ``loss_last``: the means of the first / last ``min(10, steps)`` (``None`` without steps)."""

    config: FinetuneConfig
    loss_first: float | None
    loss_last: float | None
    losses: tuple[float, ...]


@torch.no_grad()
def _outputs(model: Any, images: torch.Tensor, batch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
    bs, cs = [], []
    for i in range(0, int(images.shape[0]), batch_size):
        out = model(images[i : i + batch_size])
        bs.append(out["boundary"].detach())
        cs.append(out["corner"].detach())
    return torch.cat(bs), torch.cat(cs)


@torch.no_grad()
def weighted_loss(
    model: Any, images: torch.Tensor, targets: dict[str, torch.Tensor], batch_size: int = 8
) -> WeightedLoss:
    """Eq. (1) with ``targets["weight"]`` as the column mask over all panoramas, without augmentation.

    Returns:
        :class:`WeightedLoss` (``loss``, ``boundary_l1``, ``corner_bce``: the weighted means over every
        panorama's columns).
    """

    _check(images, targets)
    was_training = model.training
    model.eval()
    b, c = _outputs(model, images, batch_size)
    model.train(was_training)
    losses = layout_loss(
        {"boundary": b, "corner": c},
        {"boundary": targets["boundary"], "corner": targets["corner"], "mask": targets["weight"]},
        corner_weight=float(getattr(model, "corner_weight", 1.0)),
    )
    return WeightedLoss(float(losses["loss"]), float(losses["boundary_l1"]), float(losses["corner_bce"]))


def finetune_layout(
    model: Any, images: torch.Tensor, targets: dict[str, torch.Tensor], config: FinetuneConfig | None = None
) -> FinetuneHistory:
    """Fine-tune ``model`` in place on ``images`` and their targets (see the module docstring).

    Args:
        model: a :class:`~layoutmvs.systems.layout_model.LayoutModel` or
            :class:`~layoutmvs.systems.layout.LayoutSystem` (or any module ``images (B, 3, H, W)`` ->
            ``{"boundary" (B, 2, W), "corner" (B, 1, W)}`` with parameters).
        images: ``(N, 3, H, 2H)`` float in ``[0, 1]``, ``H`` a multiple of 32.
        targets: ``boundary (N, 2, W)`` rad, ``corner (N, 1, W)`` in ``[0, 1]``, ``weight (N, W)`` ``>= 0``.
        config: :class:`FinetuneConfig`.

    Returns:
        :class:`FinetuneHistory` (``config``, ``loss_first`` / ``loss_last``: the means of the first / last
        ``min(10, steps)`` steps' total loss, ``None`` without steps; ``losses``: every step's). The model is
        left in eval mode.
    """

    config = config or FinetuneConfig()
    _check(images, targets)
    images = images.detach().float()
    boundary = targets["boundary"].detach().float()
    corner = targets["corner"].detach().float()
    weight = targets["weight"].detach().float()
    if not bool(torch.isfinite(boundary).all() and torch.isfinite(corner).all() and torch.isfinite(weight).all()):
        raise ValueError("targets: contain NaN or Inf")
    if bool((weight < 0).any()):
        raise ValueError("targets['weight']: must be >= 0")
    N = int(images.shape[0])
    bs = min(int(config.batch_size), N)
    corner_weight = float(getattr(model, "corner_weight", 1.0))
    losses: list[float] = []
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(config.seed))
        rng = np.random.default_rng(int(config.seed))
        model.eval()
        b0, c0 = _outputs(model, images, bs) if config.anchor_weight > 0 else (boundary, corner)
        frozen = frozen_parameters(model, config.frozen_blocks)
        held = [(p, p.requires_grad) for p in frozen]
        for p in frozen:
            p.requires_grad_(False)
        try:
            params = [p for p in model.parameters() if p.requires_grad]  # the frozen blocks left out
            opt = _adamw(params, config)
            model.train()
            _steps(
                model, opt, params, images, (boundary, corner, weight, b0, c0), rng, config, bs, corner_weight, losses
            )
        finally:  # the frozen blocks trainable again, as they were
            for p, flag in held:
                p.requires_grad_(flag)
    model.eval()
    k = min(10, len(losses))
    return FinetuneHistory(
        config,
        float(np.mean(losses[:k])) if k else None,
        float(np.mean(losses[-k:])) if k else None,
        tuple(round(v, 6) for v in losses),
    )


def _steps(
    model: Any,
    opt: torch.optim.Optimizer,
    params: list[torch.nn.Parameter],
    images: torch.Tensor,
    maps: tuple[torch.Tensor, ...],
    rng: np.random.Generator,
    config: FinetuneConfig,
    bs: int,
    corner_weight: float,
    losses: list[float],
) -> None:
    """:func:`finetune_layout`'s optimiser steps; each step's total loss is appended to ``losses``."""
    boundary, corner, weight, b0, c0 = maps
    N = int(images.shape[0])
    for _step in range(int(config.steps)):
        idx = torch.from_numpy(np.sort(rng.choice(N, size=bs, replace=False)))
        x, (tb, tc, tw, ab, ac) = _augment(
            images[idx], [boundary[idx], corner[idx], weight[idx], b0[idx], c0[idx]], rng, config
        )
        out = model(x)
        loss = layout_loss(out, {"boundary": tb, "corner": tc, "mask": tw}, corner_weight=corner_weight)["loss"]
        if config.anchor_weight > 0:
            loss = loss + float(config.anchor_weight) * _anchor_loss(out, ab, ac)
        opt.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]  # torch leaves Tensor.backward unannotated
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        losses.append(float(loss.detach()))
