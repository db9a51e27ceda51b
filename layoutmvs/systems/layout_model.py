"""The monocular layout network for inference and fine-tuning: a plain ``nn.Module``, without Lightning.

:class:`LayoutParts` is what a layout network (+ the SP baseline's optional room-height head) is at
inference: the submodules ``net`` and ``scale_head``, the settings ``corner_weight``, ``scale_weight``,
``postprocess_mode``, ``fixed_camera_height``, and :meth:`~LayoutParts.forward` /
:meth:`~LayoutParts.predict_step`. Two classes hold it:

* :class:`LayoutModel` (``LayoutParts`` + ``nn.Module``): what ``layoutmvs reconstruct``, ``tour``,
  ``register``, ``adapt`` and :class:`~layoutmvs.systems.layout_predict.LayoutPredictor` load
  (:func:`~layoutmvs.systems.checkpoint.load_layout_model`); importing this module never imports
  ``pytorch_lightning``;
* :class:`~layoutmvs.systems.layout.LayoutSystem` (``LayoutParts`` + the LightningModule
  :class:`~layoutmvs.systems.base.BaseSystem`): the same parts with the targets, losses, metrics and
  optimiser of training.

Both register ``net`` then ``scale_head`` and nothing else, so their ``state_dict`` keys are the same and a
checkpoint of one loads into the other unchanged. :func:`augmented_forward` is the test-time augmentation
both use. The registry's light classes: docs/design.md, "Checkpoints: what a file may build".
"""

from __future__ import annotations

import math
from typing import Any, Literal, cast

import torch
from torch import nn

from layoutmvs.data.mvs_batch import MVSBatch
from layoutmvs.geometry import FIXED_CAMERA_HEIGHT

__all__ = ["POSTPROCESS_MODES", "LayoutModel", "LayoutParts", "augmented_forward"]

#: The post-processing modes of a layout network's predictions (:mod:`layoutmvs.layout.postprocess`).
POSTPROCESS_MODES = ("manhattan", "general")


class LayoutParts:
    """The inference part of a layout network (see the module docstring); a mixin of an ``nn.Module`` class.

    :meth:`setup_layout` checks the settings and sets the attributes; the class it is mixed into must be
    an ``nn.Module`` whose ``__init__`` has run (the submodules are registered by ``nn.Module``).
    """

    net: nn.Module
    scale_head: nn.Module | None
    corner_weight: float
    scale_weight: float
    postprocess_mode: Literal["manhattan", "general"]
    fixed_camera_height: float

    def setup_layout(
        self,
        net: nn.Module,
        scale_head: nn.Module | None,
        corner_weight: float,
        scale_weight: float,
        postprocess: str,
        fixed_camera_height: float,
    ) -> None:
        """Check ``postprocess`` and ``fixed_camera_height``, then set the submodules and the settings."""
        if postprocess not in POSTPROCESS_MODES:
            raise ValueError(f"postprocess: expected one of {POSTPROCESS_MODES}, got {postprocess!r}")
        if not (math.isfinite(fixed_camera_height) and fixed_camera_height > 0):
            raise ValueError(f"fixed_camera_height: expected a positive number, got {fixed_camera_height}")
        self.net = net
        self.scale_head = scale_head
        self.corner_weight = float(corner_weight)
        self.scale_weight = float(scale_weight)
        self.postprocess_mode = cast(Literal["manhattan", "general"], postprocess)  # checked above
        self.fixed_camera_height = float(fixed_camera_height)

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """``images (B, 3, H, W)`` in ``[0, 1]`` -> the net's outputs (+ ``room_height (B,)`` with a scale head)."""
        out = dict(self.net(images))
        if self.scale_head is not None:
            out["room_height"] = self.scale_head(out["feature"])
        return out

    def predict_step(
        self, batch: MVSBatch | torch.Tensor, batch_idx: int = 0, dataloader_idx: int = 0
    ) -> dict[str, torch.Tensor]:
        """The network's outputs for the reference views ``batch.reference_images`` (or ``(B, 3, H, W)`` images)."""
        call = cast(nn.Module, self)  # the nn.Module this is mixed into: its __call__ runs the hooks and forward
        if isinstance(batch, MVSBatch):
            return cast(dict[str, torch.Tensor], call(batch.reference_images))
        if not isinstance(batch, torch.Tensor) or batch.ndim != 4:
            got = tuple(batch.shape) if isinstance(batch, torch.Tensor) else type(batch).__name__
            raise TypeError(f"predict_step: expected an MVSBatch or (B, 3, H, W) images, got {got}")
        return cast(dict[str, torch.Tensor], call(batch))


class LayoutModel(LayoutParts, nn.Module):
    """A layout network (+ optional room-height head) for inference and fine-tuning, without Lightning.

    Takes the keywords of :class:`~layoutmvs.systems.layout.LayoutSystem` but its training ones (optimiser,
    scheduler and its interval and monitor): the registry builds it from a ``LayoutSystem`` config
    (:func:`~layoutmvs.systems.registry.build` with ``light=True``), and its ``state_dict`` is the
    system's.

    Args:
        net: the layout network (``images (B, 3, H, W)`` -> ``boundary (B, 2, Wc)``, ``corner (B, 1, Wc)``,
            ``feature (B, C)``), e.g. :class:`~layoutmvs.models.layout_net.LayoutNet`.
        scale_head: optional ``feature (B, C) -> room height (B,)`` (m) module (SP baseline).
        corner_weight: weight of the corner BCE in the layout loss (fine-tuning reads it).
        scale_weight: weight of the room-height L1 (kept for the system's record).
        postprocess: post-processing mode of the predictions, ``"manhattan"`` or ``"general"``.
        fixed_camera_height: camera height (m) of the fixed-height scale baseline.

    Loaded from a file (:func:`~layoutmvs.systems.checkpoint.load_layout_model`), it also holds the file's
    ``checkpoint_meta`` and ``checkpoint_config`` (plain attributes).
    """

    checkpoint_meta: dict[str, Any]
    checkpoint_config: dict[str, Any]

    def __init__(
        self,
        net: nn.Module,
        scale_head: nn.Module | None = None,
        corner_weight: float = 1.0,
        scale_weight: float = 1.0,
        postprocess: str = "manhattan",
        fixed_camera_height: float = FIXED_CAMERA_HEIGHT,
    ) -> None:
        super().__init__()
        self.setup_layout(net, scale_head, corner_weight, scale_weight, postprocess, fixed_camera_height)


def augmented_forward(model: Any, images: torch.Tensor, flip: bool = True, shifts: int = 0) -> dict[str, torch.Tensor]:
    """Test-time augmentation of a layout network (HorizonNet's ``--flip`` / ``--rotate``).

    Runs ``model`` on the panoramas, their mirror images (``flip``) and ``shifts`` extra circular
    shifts by ``k W / (shifts + 1)`` columns (yaw rotations), maps every output back to the original
    columns and averages: boundaries (rad), corner probabilities (returned as the logit of the mean)
    and ``room_height`` when the model has a scale head.

    Args:
        model: a callable ``images (B, 3, H, W) -> {"boundary" (B, 2, W), "corner" (B, 1, W), ...}``.
        images: ``(B, 3, H, W)`` in ``[0, 1]``.
        flip: also run the mirrored panoramas (column ``j`` <-> ``W - 1 - j``).
        shifts: number of extra yaw shifts (0: none).

    Returns:
        The un-augmented pass's outputs with ``boundary``, ``corner`` (and ``room_height``) averaged.
    """
    if images.dim() != 4:
        raise ValueError(f"images: expected shape (B, 3, H, W), got {tuple(images.shape)}")
    if int(shifts) < 0:
        raise ValueError(f"shifts: expected >= 0, got {shifts}")
    W = int(images.shape[-1])
    offsets = [round(k * W / (int(shifts) + 1)) for k in range(int(shifts) + 1)]
    base, bounds, probs, heights = None, [], [], []
    for mirrored in (False, True) if flip else (False,):
        for s in offsets:
            x = images.flip(-1) if mirrored else images
            out = model(torch.roll(x, s, dims=-1) if s else x)
            if base is None:
                base = dict(out)
            b = torch.roll(out["boundary"], -s, dims=-1) if s else out["boundary"]
            c = torch.sigmoid(torch.roll(out["corner"], -s, dims=-1) if s else out["corner"])
            if mirrored:
                b, c = b.flip(-1), c.flip(-1)
            bounds.append(b)
            probs.append(c)
            if "room_height" in out:
                heights.append(out["room_height"])
    assert base is not None
    p = torch.stack(probs).mean(0).clamp(1e-6, 1 - 1e-6)
    base["boundary"] = torch.stack(bounds).mean(0)
    base["corner"] = torch.log(p) - torch.log1p(-p)
    if heights:
        base["room_height"] = torch.stack(heights).mean(0)
    return base
