"""Training of the monocular 2D layout module (paper Sec. 3.2) and of the scale-prediction (SP) baseline.

:class:`LayoutSystem` composes a layout network and, for the SP baseline, a scale head (built by Hydra from
``conf/model/layout.yaml``), with the targets, losses, logging and validation metrics. The network's
inference part (``net``, ``scale_head``, ``forward``, ``predict_step``, the settings) is
:class:`~layoutmvs.systems.layout_model.LayoutParts`, shared with the Lightning-free
:class:`~layoutmvs.systems.layout_model.LayoutModel` that inference loads (the same ``state_dict`` keys).
See docs/design.md, "The layout network's training".
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import torch
from torch import nn

from layoutmvs.data.mvs_batch import MVSBatch
from layoutmvs.geometry import FIXED_CAMERA_HEIGHT
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.lift import camera_height_from_room_height, layout_to_room, visible_floor_polygon
from layoutmvs.layout.postprocess import postprocess
from layoutmvs.layout.targets import horizonnet_targets
from layoutmvs.metrics import corner_error, iou_2d, iou_3d, scale_error
from layoutmvs.models.losses import layout_loss, scale_loss

from .base import BaseSystem, OptimizerFactory, SchedulerFactory
from .layout_model import LayoutParts, augmented_forward

__all__ = ["LayoutSystem", "augmented_forward", "layout_targets", "reference_layouts"]


def reference_layouts(batch: MVSBatch) -> list[Layout2D | None]:
    """The reference view's 2D layout of every sample of a batch (``None`` where it has none).

    Args:
        batch: the batch; uses ``images (B, V, 3, H, W)``, ``layout_corners (B, V, Nmax, 3)``,
            ``layout_num_corners (B, V)``, ``layout_occluded (B, V, Nmax)``.

    Returns:
        ``B`` entries: a :class:`Layout2D` in pixels of the batch's ``H x W``, or ``None`` for a sample with
        fewer than 3 reference corners (or no layout at all): :meth:`MVSBatch.reference_layouts`.
    """
    return batch.reference_layouts()


def layout_targets(
    layouts: list[Layout2D | None], width: int, device: torch.device | str | None = None
) -> dict[str, torch.Tensor]:
    """Loss targets of eq. (1) at ``width`` network columns for ``B`` reference layouts.

    Returns:
        ``boundary (B, 2, width)`` rad, ``corner (B, 1, width)`` in ``[0, 1]`` and ``mask (B, width)`` bool
        (all False for a sample without a layout, or whose layout cannot be lifted), on ``device``.
    """
    B = len(layouts)
    boundary = np.zeros((B, 2, width), np.float32)
    corner = np.zeros((B, 1, width), np.float32)
    mask = np.zeros((B, width), bool)
    for b, lay in enumerate(layouts):
        if lay is None:
            continue
        try:
            boundary[b], corner[b, 0] = horizonnet_targets(lay, width=width)
        except ValueError:
            continue  # not liftable (e.g. a corrupt layout): the sample does not count
        mask[b] = True
    return {
        "boundary": torch.from_numpy(boundary).to(device),
        "corner": torch.from_numpy(corner).to(device),
        "mask": torch.from_numpy(mask).to(device),
    }


class LayoutSystem(LayoutParts, BaseSystem):
    """2D layout network (+ optional room-height head for the SP baseline): losses, metrics, optimiser.

    Args:
        net: the layout network (``images (B, 3, H, W)`` -> ``boundary (B, 2, Wc)``, ``corner (B, 1, Wc)``,
            ``feature (B, C)``), e.g. :class:`~layoutmvs.models.layout_net.LayoutNet`.
        optimizer: a factory ``optimizer(params) -> Optimizer`` (Hydra ``_partial_: true``, e.g. AdamW).
        scheduler: optional factory ``scheduler(optimizer) -> LRScheduler`` (Hydra ``_partial_: true``).
        scale_head: optional ``feature (B, C) -> room height (B,)`` (m) module (SP baseline), e.g.
            :class:`~layoutmvs.models.scale_head.ScaleHead`.
        corner_weight: weight of the corner BCE in the layout loss.
        scale_weight: weight of the room-height L1 (only with a scale head).
        postprocess: post-processing mode of validation/test predictions, ``"manhattan"`` or ``"general"``.
        fixed_camera_height: camera height (m) of the fixed-height scale baseline that is logged too.
        scheduler_interval: ``"epoch"`` or ``"step"``: when the scheduler steps.
        scheduler_monitor: metric a ``ReduceLROnPlateau``-style scheduler watches.

    ``forward(images)`` returns the net's dict, plus ``room_height (B,)`` with a scale head.
    """

    def __init__(
        self,
        net: nn.Module,
        optimizer: OptimizerFactory,
        scheduler: SchedulerFactory | None = None,
        scale_head: nn.Module | None = None,
        corner_weight: float = 1.0,
        scale_weight: float = 1.0,
        postprocess: str = "manhattan",
        fixed_camera_height: float = FIXED_CAMERA_HEIGHT,
        scheduler_interval: str = "epoch",
        scheduler_monitor: str = "val/loss",
    ) -> None:
        super().__init__(optimizer, scheduler, scheduler_interval, scheduler_monitor, prog_bar=("loss", "iou_2d"))
        self.setup_layout(net, scale_head, corner_weight, scale_weight, postprocess, fixed_camera_height)
        # The modules are checkpointed as weights and the factories are not serialisable: the Hydra config
        # (logged by `layoutmvs train`) is the record of what they were.
        self.save_hyperparameters(ignore=["net", "scale_head", "optimizer", "scheduler"], logger=False)

    # ---------------------------------------------------------------- targets

    def build_targets(self, layouts: list[Layout2D | None], width: int) -> dict[str, torch.Tensor]:
        """Loss targets at ``width`` network columns for the batch's reference layouts.

        Returns:
            ``boundary (B, 2, width)`` rad, ``corner (B, 1, width)`` in ``[0, 1]`` and ``mask (B, width)`` bool
            (all False for a sample without a layout, or whose layout cannot be lifted), on ``self.device``.
        """
        return layout_targets(layouts, width, self.device)

    @staticmethod
    def room_heights(batch: MVSBatch) -> torch.Tensor:
        """True floor-to-ceiling heights ``(B,)`` (m) of the reference views (NaN without a room)."""
        ceiling = batch.require("ceiling_z", "the scale loss")
        return cast(torch.Tensor, (ceiling[:, 0] - batch.require("floor_z", "the scale loss")[:, 0]).float())

    # ------------------------------------------------------------------ steps

    def shared_step(
        self, batch: MVSBatch
    ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], list[Layout2D | None]]:
        images = batch.reference_images
        out = self(images)
        layouts = reference_layouts(batch)
        target = self.build_targets(layouts, out["boundary"].shape[-1])
        losses = layout_loss(out, target, corner_weight=self.corner_weight)
        total = losses["loss"]
        if self.scale_head is not None:
            true_h = self.room_heights(batch).to(out["room_height"])
            ok = torch.isfinite(true_h) & (true_h > 0)
            if bool(ok.any()):
                l_scale = scale_loss(out["room_height"][ok], true_h[ok])
            else:
                l_scale = out["room_height"].sum() * 0.0  # keeps the graph (no room: nothing to learn)
            losses["scale_l1"] = l_scale
            total = total + self.scale_weight * l_scale
        losses["loss"] = total
        return out, losses, layouts

    def eval_metrics(
        self, out: dict[str, torch.Tensor], batch: MVSBatch, layouts: list[Layout2D | None]
    ) -> dict[str, tuple[float, int]]:
        """Means of :meth:`layout_metrics` (2D / 3D IoU, corner error, scale errors), each over its samples."""
        metrics = self.layout_metrics(out, batch, layouts)
        return {name: (float(np.mean(values)), len(values)) for name, values in metrics.items() if values}

    # ---------------------------------------------------------------- metrics

    @torch.no_grad()
    def layout_metrics(
        self, out: dict[str, torch.Tensor], batch: MVSBatch, layouts: list[Layout2D | None] | None = None
    ) -> dict[str, list[float]]:
        """Per-sample metrics of post-processed predictions (see the module docstring).

        Args:
            out: :meth:`forward` outputs for the batch's reference images.
            batch: the batch (true layouts, ``camera_height``, ``floor_z``, ``ceiling_z``).
            layouts: :func:`reference_layouts` of the batch (computed when ``None``).

        Returns:
            lists of per-sample values, keys ``iou_2d``, ``iou_3d``, ``corner_error``, ``lift_failure``
            (0/1), ``postprocess_fallback`` (0/1), ``scale_error_fixed`` and, with a scale head,
            ``scale_error``. Samples without a true layout or a valid true camera height are left out.
        """
        layouts = reference_layouts(batch) if layouts is None else layouts
        H, W = batch.height, batch.width
        boundary = out["boundary"].detach().float().cpu().double().numpy()
        corner_prob = torch.sigmoid(out["corner"].detach().float())[:, 0].cpu().double().numpy()
        cam_h = batch.require("camera_height", "the layout metrics")[:, 0].detach().cpu().double().numpy()
        room_h = None if "room_height" not in out else out["room_height"].detach().cpu().double().numpy()
        keys = [
            "iou_2d",
            "iou_2d_visible",
            "iou_3d",
            "corner_error",
            "lift_failure",
            "postprocess_fallback",
            "scale_error_fixed",
        ]
        if room_h is not None:
            keys.append("scale_error")
        metrics: dict[str, list[float]] = {k: [] for k in keys}
        for b, true_layout in enumerate(layouts):
            h_true = float(cam_h[b])
            if true_layout is None or not (math.isfinite(h_true) and h_true > 0):
                continue
            try:
                true_room = layout_to_room(true_layout, h_true)
                true_visible = visible_floor_polygon(true_layout, h_true)
            except ValueError:
                continue  # a true layout that cannot be lifted: no reference to compare with
            pred_layout, info = postprocess(
                boundary[b], corner_prob[b], H, W, mode=self.postprocess_mode, return_info=True
            )
            metrics["postprocess_fallback"].append(float(info["method"] != self.postprocess_mode))
            metrics["corner_error"].append(corner_error(pred_layout.corners, true_layout.corners, H, W))
            metrics["scale_error_fixed"].append(scale_error(self.fixed_camera_height, h_true))
            try:
                pred_room = layout_to_room(pred_layout, h_true)
                i2 = iou_2d(pred_room.polygon_xy, true_room.polygon_xy)
                i2v = iou_2d(pred_room.polygon_xy, true_visible)
                i3 = iou_3d(
                    pred_room.polygon_xy,
                    pred_room.floor_z,
                    pred_room.ceiling_z,
                    true_room.polygon_xy,
                    true_room.floor_z,
                    true_room.ceiling_z,
                )
                failed = False
            except ValueError:
                i2 = i2v = i3 = 0.0
                failed = True
            metrics["iou_2d"].append(i2)
            metrics["iou_2d_visible"].append(i2v)
            metrics["iou_3d"].append(i3)
            metrics["lift_failure"].append(float(failed))
            if room_h is not None:
                h_pred = self.fixed_camera_height
                if not failed and math.isfinite(float(room_h[b])) and room_h[b] > 0:
                    try:
                        h_pred = camera_height_from_room_height(pred_layout, float(room_h[b]))
                    except ValueError:
                        h_pred = self.fixed_camera_height
                metrics["scale_error"].append(scale_error(h_pred, h_true))
        return metrics
