"""Training of the MVS module of MVLayoutNet (paper Sec. 3.3-3.5) and of the pixel MVSNet baseline.

:class:`MVLayoutSystem` composes, all built by Hydra from ``conf/model/mvlayout.yaml``:

* ``mvs``: a :class:`~layoutmvs.models.mvs.LayoutMVS` (feature net, layout cost volume, 3D U-Net,
  1D compression, regression); ``mvs.sweep`` is ``"layout"`` (ours) or ``"sphere"`` (ablation);
* ``attention_head`` (:class:`~layoutmvs.models.confidence.AttentionHead`), used when ``attention``;
* ``semantic_head`` (:class:`~layoutmvs.models.confidence.SemanticHead`) and ``semantic_mlp``, used
  by ``semantic="user"`` / ``"learned"`` (with ``semantic_source="given"`` the batch's label maps
  replace the predicted ones for ``"user"``);
* optionally ``layout_net`` (:class:`~layoutmvs.models.layout_net.LayoutNet`), initialised from
  ``layout_init`` (a checkpoint file of :func:`~layoutmvs.systems.checkpoint.export_checkpoint`, or
  ``"shipped"``), frozen (``freeze_layout``) or trained end to end with the layout loss (paper eq. 6);
  with ``feature_source="layout"`` the MVS features are a 1x1 projection of its stride-4 encoder
  stage, so the depth loss reaches the layout encoder.

Unused modules are dropped at construction, so the weights match the switches.

**Elements during training** are those of the *true* 2D layout of the reference view
(:func:`~layoutmvs.layout.elements.batch_elements` at the cost volume's ``H/4`` resolution), so each
regressed distance has a target: the true element distance (paper eq. 5). At inference
(``layoutmvs reconstruct``) the elements come from the predicted or given 2D layout.

**Losses**: ``depth_weight * L1`` over the valid elements (``depth_loss="element"``, eq. 5; plus, when
``aux_pixel_weight > 0``, a dense per-pixel auxiliary L1, see :meth:`MVLayoutSystem._pixel_aux`), or, for
the pixel MVSNet baseline (``depth_loss="pixel"``, ``mvs.sweep="sphere"``), L1 of the per-pixel range
against the true depth map inside the hypothesis range; plus ``semantic_weight * CE`` of the semantic
head on the synthetic labels, plus ``layout_weight *`` eq. 1 when the layout net is trained (eq. 6).
With a cascade (``mvs.cascade_hypotheses > 0``) the element and auxiliary losses are applied to both
stages (CasMVSNet), the first stage's logged as ``stage1_depth_l1`` / ``stage1_pixel_aux_l1``.

**Hypotheses**: ``mvs.hypotheses="range"`` (the paper's metric distances, and every checkpoint made
before the switch existed) or ``"scale"`` (relative to the 2D layout: each element swept at ``s_i`` times
its distance at camera height 1, the layout's ``unit_distances``; see :mod:`layoutmvs.models.hypotheses`).

**Validation metrics** (``val/...``): ``element_l1`` (m), ``scale_error`` (``|d_floor - camera height|``),
``depth_rmse`` of the layout range through the regressed planes against the true layout range, both
at the cost volume's resolution.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from layoutmvs.geometry import FIXED_CAMERA_HEIGHT, element_hypothesis_map
from layoutmvs.layout.elements import batch_elements
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.lift import range_from_planes
from layoutmvs.models.confidence import SEMANTIC_MODES, labels_to_resolution, semantic_confidence
from layoutmvs.models.losses import layout_loss

from .base import BaseSystem, OptimizerFactory, SchedulerFactory
from .layout import layout_targets, reference_layouts

__all__ = ["MVLayoutSystem", "resize_range_nearest"]


_DEPTH_LOSSES = ("element", "pixel")
_FEATURE_SOURCES = ("own", "layout")
_SEMANTIC_SOURCES = ("predicted", "given")


def resize_range_nearest(depth: torch.Tensor, height: int) -> torch.Tensor:
    """Nearest-neighbour resize of range maps ``(B, H, W)`` to ``(B, height, 2 height)`` (0 stays unknown)."""
    return labels_to_resolution(depth, height)


def _load_layout_weights(net: nn.Module, source: str) -> None:
    """Load the ``net.*`` weights of a layout checkpoint (``"shipped"``, an exported file or a run ``.ckpt``)."""
    from layoutmvs.systems.checkpoint import read_state_dict, shipped_checkpoint

    path = shipped_checkpoint() if source == "shipped" else Path(source)
    if not path.is_file():
        raise FileNotFoundError(f"layout_init: no file {str(path)!r}")
    state = read_state_dict(path, "layout_init")  # never unpickles an exported file
    sub = {k[len("net.") :]: v for k, v in state.items() if k.startswith("net.")}
    if not sub:
        raise ValueError(f"layout_init: {str(path)!r} has no layout-network weights (keys 'net.*')")
    net.load_state_dict(sub)


class MVLayoutSystem(BaseSystem):
    """The MVLayoutNet MVS module with its confidences (see the module docstring).

    Args:
        mvs: the MVS module.
        optimizer, scheduler: factories (Hydra ``_partial_: true``).
        attention_head, semantic_head, semantic_mlp, layout_net: optional modules (see above).
        attention: use the self-attention confidence ``c^a``.
        semantic: ``"none"`` | ``"user"`` | ``"learned"`` semantic confidence ``c^s``.
        semantic_source: ``"predicted"`` (the semantic head) or ``"given"`` (the batch's label maps).
        feature_source: ``"own"`` (the MVS feature net) or ``"layout"`` (the layout net's stride-4 stage).
        freeze_layout: keep the layout net fixed (no layout loss, eval mode).
        layout_init: ``None``, ``"shipped"`` or a checkpoint path for the layout net's weights.
        depth_loss: ``"element"`` (eq. 5) or ``"pixel"`` (MVSNet baseline).
        depth_weight, semantic_weight, layout_weight, corner_weight: loss weights.
        aux_pixel_weight: weight of an auxiliary dense loss (not in the paper; 0 = off): the L1 of each
            layout pixel's expected plane distance against its element's true distance (see
            :meth:`_pixel_aux`). It gives the 3D U-Net a target per pixel instead of one per element,
            which makes short CPU trainings converge much faster.
        scheduler_interval: ``"epoch"`` or ``"step"``.
        unit_noise: in training only, each element's distance at camera height 1 (the scale
            hypotheses' unit) is multiplied by ``exp(N(0, unit_noise^2))``, drawn per element and
            step; the targets stay the true distances. A predicted 2D layout's shape is wrong by a
            factor per wall, so at inference the elements of one view peak at different scale
            indices; trained on true layouts only they never do. 0 = off (the paper's training).
    """

    def __init__(
        self,
        mvs: nn.Module,
        optimizer: OptimizerFactory | None = None,
        scheduler: SchedulerFactory | None = None,
        attention_head: nn.Module | None = None,
        semantic_head: nn.Module | None = None,
        semantic_mlp: nn.Module | None = None,
        layout_net: nn.Module | None = None,
        attention: bool = True,
        semantic: str = "user",
        semantic_source: str = "predicted",
        feature_source: str = "own",
        freeze_layout: bool = True,
        layout_init: str | None = None,
        depth_loss: str = "element",
        depth_weight: float = 1.0,
        aux_pixel_weight: float = 0.0,
        semantic_weight: float = 0.5,
        layout_weight: float = 1.0,
        corner_weight: float = 1.0,
        scheduler_interval: str = "epoch",
        unit_noise: float = 0.0,
    ) -> None:
        super().__init__(optimizer, scheduler, scheduler_interval, None, prog_bar=("loss", "scale_error"))
        if semantic not in SEMANTIC_MODES:
            raise ValueError(f"semantic: expected one of {SEMANTIC_MODES}, got {semantic!r}")
        if semantic_source not in _SEMANTIC_SOURCES:
            raise ValueError(f"semantic_source: expected one of {_SEMANTIC_SOURCES}, got {semantic_source!r}")
        if feature_source not in _FEATURE_SOURCES:
            raise ValueError(f"feature_source: expected one of {_FEATURE_SOURCES}, got {feature_source!r}")
        if depth_loss not in _DEPTH_LOSSES:
            raise ValueError(f"depth_loss: expected one of {_DEPTH_LOSSES}, got {depth_loss!r}")
        if depth_loss == "pixel" and getattr(mvs, "sweep", "layout") != "sphere":
            raise ValueError("depth_loss='pixel' (the MVSNet baseline) needs mvs.sweep='sphere'")
        if attention and attention_head is None:
            raise ValueError("attention=true needs an attention_head")
        needs_sem_head = semantic == "learned" or (semantic == "user" and semantic_source == "predicted")
        if needs_sem_head and semantic_head is None:
            raise ValueError(f"semantic={semantic!r} (source {semantic_source!r}) needs a semantic_head")
        if semantic == "learned" and semantic_mlp is None:
            raise ValueError("semantic='learned' needs a semantic_mlp")
        if feature_source == "layout" and layout_net is None:
            raise ValueError("feature_source='layout' needs a layout_net")
        self.save_hyperparameters(
            ignore=["mvs", "attention_head", "semantic_head", "semantic_mlp", "layout_net", "optimizer", "scheduler"],
            logger=False,
        )
        self.mvs = mvs
        self.attention_head = attention_head if attention else None
        self.semantic_head = semantic_head if needs_sem_head else None
        self.semantic_mlp = semantic_mlp if semantic == "learned" else None
        self.layout_net = layout_net
        self.attention = bool(attention)
        self.semantic = semantic
        self.semantic_source = semantic_source
        self.feature_source = feature_source
        self.freeze_layout = bool(freeze_layout)
        self.depth_loss = depth_loss
        self.depth_weight, self.semantic_weight = float(depth_weight), float(semantic_weight)
        if not (math.isfinite(aux_pixel_weight) and aux_pixel_weight >= 0):
            raise ValueError(f"aux_pixel_weight: expected a number >= 0, got {aux_pixel_weight}")
        self.aux_pixel_weight = float(aux_pixel_weight)
        if not (math.isfinite(unit_noise) and unit_noise >= 0):
            raise ValueError(f"unit_noise: expected a number >= 0, got {unit_noise}")
        self.unit_noise = float(unit_noise)
        self.layout_weight, self.corner_weight = float(layout_weight), float(corner_weight)
        self.feature_proj: nn.Module | None = None
        if feature_source == "layout":
            self.feature_proj = nn.Conv2d(int(layout_net.channels[0]), int(mvs.feature_channels), 1)
            mvs.feature_net = None  # features come from the layout encoder
        if layout_net is not None:
            if layout_init is not None:
                _load_layout_weights(layout_net, str(layout_init))
            if self.freeze_layout:
                layout_net.requires_grad_(False)

    def train(self, mode: bool = True) -> MVLayoutSystem:
        super().train(mode)
        if self.layout_net is not None and self.freeze_layout:
            self.layout_net.eval()
        return self

    # ------------------------------------------------------------------ model

    def confidence(
        self, images: torch.Tensor, semantic_labels: torch.Tensor | None = None
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Pixel confidences ``c = c^a c^s`` ``(B, 1, h, w)`` (``None``: 1 everywhere) and the semantic logits.

        Args:
            images: reference images ``(B, 3, H, W)``.
            semantic_labels: given class maps ``(B, h, w)`` at the cost volume's size (``semantic_source="given"``).
        """
        logits = feature = None
        if self.semantic_head is not None:
            sem = self.semantic_head(images)
            logits, feature = sem["logits"], sem["feature"]
        labels = semantic_labels if self.semantic_source == "given" else None
        c_s = semantic_confidence(self.semantic, logits=logits, labels=labels, feature=feature, mlp=self.semantic_mlp)
        c_a = self.attention_head(images) if self.attention_head is not None else None
        if c_s is None:
            return c_a, logits
        return (c_s if c_a is None else c_a * c_s), logits

    def forward(
        self,
        images: torch.Tensor,
        T_src_ref: torch.Tensor,
        element_normals: torch.Tensor,
        element_index: torch.Tensor,
        semantic_labels: torch.Tensor | None = None,
        element_unit_distances: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """``images (B, V, 3, H, W)``, ``T_src_ref (B, K, 4, 4)``, ``element_normals (B, E, 3)``,
        ``element_index (B, H/4, W/4)`` (and ``element_unit_distances (B, E)``, the distances at camera
        height 1, which ``mvs.hypotheses="scale"`` needs) -> the MVS outputs plus ``confidence (B, 1, h, w)``
        (when any), ``semantic_logits (B, 7, h, w)`` (with a semantic head) and, with a layout net, its
        reference-view outputs ``boundary``/``corner``.
        """
        B, V = images.shape[:2]
        ref = images[:, 0]
        conf, logits = self.confidence(ref, semantic_labels)
        features = None
        layout_out: dict[str, torch.Tensor] = {}
        if self.layout_net is not None:
            run_all = self.feature_proj is not None
            lay = self.layout_net(images.flatten(0, 1) if run_all else ref)
            if run_all:
                fmap = self.feature_proj(lay["feature_map"])
                features = fmap.reshape(B, V, *fmap.shape[1:])
                layout_out = {k: lay[k].reshape(B, V, *lay[k].shape[1:])[:, 0] for k in ("boundary", "corner")}
            else:
                layout_out = {k: lay[k] for k in ("boundary", "corner")}
        out = dict(
            self.mvs(
                images, T_src_ref, element_normals, element_index, conf, features=features,
                unit_distances=element_unit_distances,
            )
        )  # fmt: skip
        if conf is not None:
            out["confidence"] = conf
        if logits is not None:
            out["semantic_logits"] = logits
        out.update(layout_out)
        return out

    # ------------------------------------------------------------------ steps

    def _elements(self, batch: dict[str, Any]) -> tuple[dict[str, torch.Tensor], list[Layout2D | None]]:
        H = int(batch["image"].shape[-2])
        layouts = reference_layouts(batch)
        el = batch_elements(layouts, H // 4, batch["camera_height"][:, 0], device=self.device)
        return el, layouts

    def _layout_loss(self, out: dict[str, torch.Tensor], layouts: list[Layout2D | None]) -> torch.Tensor:
        target = layout_targets(layouts, out["boundary"].shape[-1], self.device)
        return layout_loss(out, target, corner_weight=self.corner_weight)["loss"]

    def _units(self, unit: torch.Tensor) -> torch.Tensor:
        """The scale hypotheses' units ``(B, E)``, with the training noise of ``unit_noise`` (see ``__init__``)."""
        if not self.training or self.unit_noise == 0:
            return unit
        return unit * torch.exp(torch.randn_like(unit) * self.unit_noise)

    def shared_step(self, batch: dict[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], dict]:
        el, layouts = self._elements(batch)
        h = el["index"].shape[-2]
        labels = labels_to_resolution(batch["semantic"][:, 0], h)
        out = self(
            batch["image"], batch["T_src_ref"], el["normals"], el["index"], labels, self._units(el["unit_distances"])
        )
        losses: dict[str, torch.Tensor] = {}
        zero = out["prob"].sum() * 0.0
        if self.depth_loss == "element":
            # With a cascade (mvs.cascade_hypotheses) both stages get the losses (CasMVSNet), the
            # first stage's under the "stage1_" names.
            stages = [("", out)] + ([("stage1_", out["stage1"])] if "stage1" in out else [])
            for prefix, stage in stages:
                target = el["distances"]
                ok = el["valid"] & torch.isfinite(target) & (stage["element_weight"] > 0)
                ok &= torch.isfinite(stage["element_distance"])
                pred = stage["element_distance"]
                losses[f"{prefix}depth_l1"] = (pred[ok] - target[ok]).abs().mean() if bool(ok.any()) else zero
                if self.aux_pixel_weight > 0:
                    losses[f"{prefix}pixel_aux_l1"] = self._pixel_aux(stage, el, batch, h)
        else:
            depth = resize_range_nearest(batch["depth"][:, 0], h).to(out["pixel_range"])
            ok = (depth >= self.mvs.d_min) & (depth <= self.mvs.d_max) & batch["has_depth"][:, 0, None, None]
            losses["depth_l1"] = (out["pixel_range"][ok] - depth[ok]).abs().mean() if bool(ok.any()) else zero
        total = self.depth_weight * losses["depth_l1"]
        for prefix in ("", "stage1_"):
            if f"{prefix}pixel_aux_l1" in losses:
                total = total + self.aux_pixel_weight * losses[f"{prefix}pixel_aux_l1"]
        if "stage1_depth_l1" in losses:
            total = total + self.depth_weight * losses["stage1_depth_l1"]
        if self.semantic_head is not None and "semantic_logits" in out:
            has = batch["has_semantic"][:, 0]
            if bool(has.any()):
                ce = F.cross_entropy(out["semantic_logits"][has], labels[has].long())
                losses["semantic_ce"] = ce
                total = total + self.semantic_weight * ce
        if self.layout_net is not None and not self.freeze_layout:
            losses["layout"] = self._layout_loss(out, layouts)
            total = total + self.layout_weight * losses["layout"]
        losses["loss"] = total
        return out, losses, el

    def _pixel_aux(
        self, out: dict[str, torch.Tensor], el: dict[str, torch.Tensor], batch: dict[str, Any], h: int
    ) -> torch.Tensor:
        """Auxiliary dense loss: L1 of each layout pixel's expected plane distance ``sum_d Prob(p, d) d``.

        Only pixels that see their layout element count (true depth within 5 % of the true layout
        range, so not furniture), with the element's true distance as the target (with the sphere
        sweep, whose hypotheses are ranges: the true layout range).
        """
        prob = out["prob"]
        pixel_d = (prob * out["pixel_hypotheses"]).sum(1)  # (B, h, w)
        depth = resize_range_nearest(batch["depth"][:, 0], h).to(pixel_d)
        lay = resize_range_nearest(batch["layout_depth"][:, 0], h).to(pixel_d)
        if self.mvs.sweep == "sphere":  # hypotheses are ranges: the target is the layout range
            target = lay
        else:
            target = element_hypothesis_map(el["distances"].nan_to_num(0.0)[..., None], el["index"])[:, 0]
        sees = (depth > 0) & (lay > 0) & ((depth - lay).abs() <= 0.05 * lay)
        ok = (el["index"] >= 0) & (target > 0) & sees
        ok &= (batch["has_depth"] & batch["has_layout_depth"])[:, 0, None, None]
        if not bool(ok.any()):
            return pixel_d.sum() * 0.0
        return (pixel_d[ok] - target[ok]).abs().mean()

    def eval_metrics(
        self, out: dict[str, torch.Tensor], batch: dict[str, Any], el: dict[str, torch.Tensor]
    ) -> dict[str, tuple[torch.Tensor, int]]:
        """``element_l1``, ``scale_error`` (floor) and ``depth_rmse`` (layout range), at the cost volume's size."""
        B = int(batch["image"].shape[0])
        metrics: dict[str, tuple[torch.Tensor, int]] = {}
        pred = out["element_distance"]  # the pixel baseline: its weighted-mean plane fit
        target = el["distances"]
        ok = el["valid"] & torch.isfinite(target) & torch.isfinite(pred)
        if bool(ok.any()):
            metrics["element_l1"] = ((pred[ok] - target[ok]).abs().mean(), B)
        floor_ok = ok[:, 1]
        if bool(floor_ok.any()):
            metrics["scale_error"] = ((pred[floor_ok, 1] - target[floor_ok, 1]).abs().mean(), B)
        h = el["index"].shape[-2]
        gt = resize_range_nearest(batch["layout_depth"][:, 0], h).to(pred)
        filled = torch.where(torch.isfinite(pred), pred, el["unit_distances"] * FIXED_CAMERA_HEIGHT)
        planes = torch.cat([el["normals"], filled.clamp_min(1e-3)[..., None]], dim=-1)
        rng = range_from_planes(planes, el["index"])
        mask = (gt > 0) & (rng > 0) & batch["has_layout_depth"][:, 0, None, None]
        if bool(mask.any()):
            metrics["depth_rmse"] = (torch.sqrt(((rng - gt)[mask] ** 2).mean()), B)
        return metrics

    def predict_step(self, batch: dict[str, Any], batch_idx: int = 0, dataloader_idx: int = 0) -> dict[str, Any]:
        """The MVS outputs of a batch: ``image (B, V, 3, H, W)``, ``T_src_ref``, ``element_normals``,
        ``element_index``, optional ``semantic`` (label maps at the element map's size) and
        ``element_unit_distances`` (the 2D layout's distances at camera height 1; needed by a checkpoint
        with ``mvs.hypotheses="scale"``, ignored by the range hypotheses of older ones)."""
        return self(
            batch["image"], batch["T_src_ref"], batch["element_normals"], batch["element_index"], batch.get("semantic"),
            batch.get("element_unit_distances"),
        )  # fmt: skip
