"""Training of the MVS module of MVLayoutNet (paper Sec. 3.3-3.5) and of the pixel MVSNet baseline.

:class:`MVLayoutSystem` composes the MVS module, the confidence heads and optionally the layout network (all
built by Hydra from ``conf/model/mvlayout.yaml``, switched by :class:`FeatureSourceConfig`,
:class:`MVSLossConfig` and the confidence config), with its losses and validation metrics.
See docs/design.md, "The MVS module (MVLayoutNet)".
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

from layoutmvs.data.mvs_batch import MVSBatch, MVSElements
from layoutmvs.geometry import FIXED_CAMERA_HEIGHT, element_hypothesis_map
from layoutmvs.io.filekind import check_file
from layoutmvs.layout.elements import batch_elements
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.lift import range_from_planes
from layoutmvs.models.confidence import ConfidenceConfig, labels_to_resolution, semantic_confidence
from layoutmvs.models.layout_net import LayoutNet
from layoutmvs.models.losses import layout_loss
from layoutmvs.models.mvs import LayoutMVS
from layoutmvs.systems.checkpoint import read_state_dict, shipped_checkpoint

from .base import BaseSystem, OptimizerFactory, SchedulerFactory
from .layout import layout_targets

__all__ = ["MVLayoutSystem", "MVSLossConfig", "FeatureSourceConfig", "resize_range_nearest"]


_DEPTH_LOSSES = ("element", "pixel")
_FEATURE_SOURCES = ("own", "layout")


@dataclass(frozen=True)
class MVSLossConfig:
    """The losses of :class:`MVLayoutSystem` (``losses``), validated at construction: weights are numbers >= 0."""

    depth_loss: str = "element"
    depth_weight: float = 1.0
    aux_pixel_weight: float = 0.0
    semantic_weight: float = 0.5
    layout_weight: float = 1.0
    corner_weight: float = 1.0
    unit_noise: float = 0.0

    def __post_init__(self) -> None:
        if self.depth_loss not in _DEPTH_LOSSES:
            raise ValueError(f"depth_loss: expected one of {_DEPTH_LOSSES}, got {self.depth_loss!r}")
        for name in (
            "depth_weight",
            "aux_pixel_weight",
            "semantic_weight",
            "layout_weight",
            "corner_weight",
            "unit_noise",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name}: expected a number >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))


@dataclass(frozen=True)
class FeatureSourceConfig:
    """Where :class:`MVLayoutSystem`'s MVS features come from, and what happens to its layout net."""

    feature_source: str = "own"
    freeze_layout: bool = True
    layout_init: str | None = None

    def __post_init__(self) -> None:
        if self.feature_source not in _FEATURE_SOURCES:
            raise ValueError(f"feature_source: expected one of {_FEATURE_SOURCES}, got {self.feature_source!r}")
        if not isinstance(self.freeze_layout, bool):
            raise ValueError(f"freeze_layout: expected true or false, got {self.freeze_layout!r}")
        if self.layout_init is not None and not isinstance(self.layout_init, str):
            raise ValueError(f"layout_init: expected null, 'shipped' or a path, got {self.layout_init!r}")


def resize_range_nearest(depth: torch.Tensor, height: int) -> torch.Tensor:
    """Nearest-neighbour resize of range maps ``(B, H, W)`` to ``(B, height, 2 height)`` (0 stays unknown)."""
    return labels_to_resolution(depth, height)


def _true_distances(el: MVSElements) -> torch.Tensor:
    if el.distances is None:
        raise ValueError("MVSElements.distances: the training losses need the true element distances")
    return el.distances


def _load_layout_weights(net: nn.Module, source: str) -> None:
    """Load the ``net.*`` weights of a layout checkpoint (``"shipped"``, an exported file or a run ``.ckpt``)."""

    path = shipped_checkpoint() if source == "shipped" else Path(source)

    check_file(path, "layout_init", f"layout_init: no file {str(path)!r}")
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
        confidence: the pixel confidences (:class:`~layoutmvs.models.confidence.ConfidenceConfig`:
            ``attention``, ``semantic``, ``semantic_source``).
        features: where the MVS features come from (:class:`FeatureSourceConfig`: ``feature_source``,
            ``freeze_layout``, ``layout_init``).
        losses: the losses (:class:`MVSLossConfig`).
        scheduler_interval: ``"epoch"`` or ``"step"``.

    The three configs are nested ``_target_`` nodes of ``conf/model/mvlayout.yaml``; a model config of
    the earlier flat shape (the shipped checkpoints, older runs) is rewritten into them when read
    (:func:`~layoutmvs.systems.registry.upgrade_config`). The run's hyperparameters stay the flat
    keywords (plain data, what a ``.ckpt`` read with ``weights_only=True`` may hold).
    """

    def __init__(
        self,
        mvs: LayoutMVS,
        optimizer: OptimizerFactory | None = None,
        scheduler: SchedulerFactory | None = None,
        attention_head: nn.Module | None = None,
        semantic_head: nn.Module | None = None,
        semantic_mlp: nn.Module | None = None,
        layout_net: LayoutNet | None = None,
        confidence: ConfidenceConfig | None = None,
        features: FeatureSourceConfig | None = None,
        losses: MVSLossConfig | None = None,
        scheduler_interval: str = "epoch",
    ) -> None:
        super().__init__(optimizer, scheduler, scheduler_interval, None, prog_bar=("loss", "scale_error"))
        self.confidence_config = conf = confidence if confidence is not None else ConfidenceConfig()
        self.feature_config = feat = features if features is not None else FeatureSourceConfig()
        self.loss_config = losses if losses is not None else MVSLossConfig()
        feature_source, layout_init = feat.feature_source, feat.layout_init
        if self.loss_config.depth_loss == "pixel" and getattr(mvs, "sweep", "layout") != "sphere":
            raise ValueError("depth_loss='pixel' (the MVSNet baseline) needs mvs.sweep='sphere'")
        if conf.attention and attention_head is None:
            raise ValueError("attention=true needs an attention_head")
        if conf.needs_semantic_head and semantic_head is None:
            raise ValueError(f"semantic={conf.semantic!r} (source {conf.semantic_source!r}) needs a semantic_head")
        if conf.needs_semantic_mlp and semantic_mlp is None:
            raise ValueError("semantic='learned' needs a semantic_mlp")
        if feature_source == "layout" and layout_net is None:
            raise ValueError("feature_source='layout' needs a layout_net")
        flat = {**asdict(conf), **asdict(feat), **asdict(self.loss_config), "scheduler_interval": scheduler_interval}
        self.save_hyperparameters(flat, logger=False)
        if feature_source == "layout" and getattr(mvs, "feature_net", None) is not None:
            mvs = mvs.without_feature_net()  # the features come from the layout encoder; the given module is kept
        self.mvs = mvs
        self.attention_head = attention_head if conf.attention else None
        self.semantic_head = semantic_head if conf.needs_semantic_head else None
        self.semantic_mlp = semantic_mlp if conf.needs_semantic_mlp else None
        self.layout_net = layout_net
        self.feature_proj: nn.Module | None = None
        if feature_source == "layout":
            assert layout_net is not None  # checked above
            self.feature_proj = nn.Conv2d(int(layout_net.channels[0]), int(mvs.feature_channels), 1)
        if layout_net is not None:
            if layout_init is not None:
                _load_layout_weights(layout_net, str(layout_init))
            if self.freeze_layout:
                layout_net.requires_grad_(False)

    # The switches, read from the configs (read-only).

    @property
    def attention(self) -> bool:
        """Use the self-attention confidence ``c^a``."""
        return self.confidence_config.attention

    @property
    def semantic(self) -> str:
        """The semantic confidence mode."""
        return self.confidence_config.semantic

    @property
    def feature_source(self) -> str:
        """``"own"`` or ``"layout"``."""
        return self.feature_config.feature_source

    @property
    def freeze_layout(self) -> bool:
        """The layout net stays fixed."""
        return self.feature_config.freeze_layout

    @property
    def depth_loss(self) -> str:
        """``"element"`` or ``"pixel"``."""
        return self.loss_config.depth_loss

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
        conf = self.confidence_config
        labels = semantic_labels if conf.uses_given_labels else None
        c_s = semantic_confidence(conf.semantic, logits=logits, labels=labels, feature=feature, mlp=self.semantic_mlp)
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
            if self.feature_proj is not None:  # run_all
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

    def _elements(self, batch: MVSBatch) -> tuple[MVSElements, list[Layout2D | None]]:
        """The batch's elements when it has them, else those of the reference's true 2D layout at ``H/4``."""
        layouts = batch.reference_layouts()
        if batch.elements is not None:
            return batch.elements, layouts
        heights = batch.require("camera_height", "training (the true element distances)")
        el = batch_elements(layouts, batch.height // 4, heights[:, 0], device=self.device)
        return MVSElements.from_dict(el), layouts

    def _reference_labels(self, batch: MVSBatch, h: int) -> torch.Tensor | None:
        """The reference's class map at ``h x 2h``: the batch's ``reference_labels``, else its ``semantic[:, 0]``."""
        if batch.reference_labels is not None:
            return batch.reference_labels
        return None if batch.semantic is None else labels_to_resolution(batch.semantic[:, 0], h)

    def _layout_loss(self, out: dict[str, torch.Tensor], layouts: list[Layout2D | None]) -> torch.Tensor:
        target = layout_targets(layouts, out["boundary"].shape[-1], self.device)
        return layout_loss(out, target, corner_weight=self.loss_config.corner_weight)["loss"]

    def _units(self, unit: torch.Tensor) -> torch.Tensor:
        """The scale hypotheses' units ``(B, E)``, with the training noise of ``unit_noise`` (see ``__init__``)."""
        noise = self.loss_config.unit_noise
        if not self.training or noise == 0:
            return unit
        return unit * torch.exp(torch.randn_like(unit) * noise)

    def shared_step(self, batch: MVSBatch) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], MVSElements]:
        """Outputs, losses and the elements (:class:`~layoutmvs.data.mvs_batch.MVSElements`) of a training batch."""
        el, layouts = self._elements(batch)
        cfg = self.loss_config
        h = el.height
        labels = self._reference_labels(batch, h)
        out = self(batch.images, batch.T_src_ref, el.normals, el.index, labels, self._units(el.unit_distances))
        losses: dict[str, torch.Tensor] = {}
        zero = out["prob"].sum() * 0.0
        if cfg.depth_loss == "element":
            target = _true_distances(el)
            # With a cascade (mvs.cascade_hypotheses) both stages get the losses (CasMVSNet), the
            # first stage's under the "stage1_" names.
            stages = [("", out)] + ([("stage1_", out["stage1"])] if "stage1" in out else [])
            for prefix, stage in stages:
                ok = el.valid & torch.isfinite(target) & (stage["element_weight"] > 0)
                ok &= torch.isfinite(stage["element_distance"])
                pred = stage["element_distance"]
                losses[f"{prefix}depth_l1"] = (pred[ok] - target[ok]).abs().mean() if bool(ok.any()) else zero
                if cfg.aux_pixel_weight > 0:
                    losses[f"{prefix}pixel_aux_l1"] = self._pixel_aux(stage, el, batch, h)
        else:
            why = "depth_loss='pixel'"
            depth = resize_range_nearest(batch.require("depth", why)[:, 0], h).to(out["pixel_range"])
            has_depth = batch.require("has_depth", why)[:, 0, None, None]
            hyp = self.mvs.hypothesis_config  # what mvs.d_min and d_max read
            ok = (depth >= hyp.d_min) & (depth <= hyp.d_max) & has_depth
            losses["depth_l1"] = (out["pixel_range"][ok] - depth[ok]).abs().mean() if bool(ok.any()) else zero
        total = cfg.depth_weight * losses["depth_l1"]
        for prefix in ("", "stage1_"):
            if f"{prefix}pixel_aux_l1" in losses:
                total = total + cfg.aux_pixel_weight * losses[f"{prefix}pixel_aux_l1"]
        if "stage1_depth_l1" in losses:
            total = total + cfg.depth_weight * losses["stage1_depth_l1"]
        if self.semantic_head is not None and "semantic_logits" in out and labels is not None:
            has = batch.require("has_semantic", "the semantic loss")[:, 0]
            if bool(has.any()):
                ce = F.cross_entropy(out["semantic_logits"][has], labels[has].long())
                losses["semantic_ce"] = ce
                total = total + cfg.semantic_weight * ce
        if self.layout_net is not None and not self.freeze_layout:
            losses["layout"] = self._layout_loss(out, layouts)
            total = total + cfg.layout_weight * losses["layout"]
        losses["loss"] = total
        return out, losses, el

    def _pixel_aux(self, out: dict[str, torch.Tensor], el: MVSElements, batch: MVSBatch, h: int) -> torch.Tensor:
        """Auxiliary dense loss: L1 of each layout pixel's expected plane distance ``sum_d Prob(p, d) d``.

        Only pixels that see their layout element count (true depth within 5 % of the true layout
        range, so not furniture), with the element's true distance as the target (with the sphere
        sweep, whose hypotheses are ranges: the true layout range).
        """
        why = "aux_pixel_weight > 0"
        prob = out["prob"]
        pixel_d = (prob * out["pixel_hypotheses"]).sum(1)  # (B, h, w)
        depth = resize_range_nearest(batch.require("depth", why)[:, 0], h).to(pixel_d)
        lay = resize_range_nearest(batch.require("layout_depth", why)[:, 0], h).to(pixel_d)
        if self.mvs.sweep == "sphere":  # hypotheses are ranges: the target is the layout range
            target = lay
        else:
            target = element_hypothesis_map(_true_distances(el).nan_to_num(0.0)[..., None], el.index)[:, 0]
        sees = (depth > 0) & (lay > 0) & ((depth - lay).abs() <= 0.05 * lay)
        ok = (el.index >= 0) & (target > 0) & sees
        ok &= (batch.require("has_depth", why) & batch.require("has_layout_depth", why))[:, 0, None, None]
        if not bool(ok.any()):
            return pixel_d.sum() * 0.0
        return (pixel_d[ok] - target[ok]).abs().mean()

    def eval_metrics(
        self, out: dict[str, torch.Tensor], batch: MVSBatch, el: MVSElements
    ) -> dict[str, tuple[torch.Tensor, int]]:
        """``element_l1``, ``scale_error`` (floor) and ``depth_rmse`` (layout range), at the cost volume's size."""
        B = batch.batch_size
        metrics: dict[str, tuple[torch.Tensor, int]] = {}
        pred = out["element_distance"]  # the pixel baseline: its weighted-mean plane fit
        target = el.distances
        if target is None:
            return metrics
        ok = el.valid & torch.isfinite(target) & torch.isfinite(pred)
        if bool(ok.any()):
            metrics["element_l1"] = ((pred[ok] - target[ok]).abs().mean(), B)
        floor_ok = ok[:, 1]
        if bool(floor_ok.any()):
            metrics["scale_error"] = ((pred[floor_ok, 1] - target[floor_ok, 1]).abs().mean(), B)
        if batch.layout_depth is None or batch.has_layout_depth is None:
            return metrics
        h = el.height
        gt = resize_range_nearest(batch.layout_depth[:, 0], h).to(pred)
        filled = torch.where(torch.isfinite(pred), pred, el.unit_distances * FIXED_CAMERA_HEIGHT)
        planes = torch.cat([el.normals, filled.clamp_min(1e-3)[..., None]], dim=-1)
        rng = range_from_planes(planes, el.index)
        mask = (gt > 0) & (rng > 0) & batch.has_layout_depth[:, 0, None, None]
        if bool(mask.any()):
            metrics["depth_rmse"] = (torch.sqrt(((rng - gt)[mask] ** 2).mean()), B)
        return metrics

    def predict_step(self, batch: MVSBatch, batch_idx: int = 0, dataloader_idx: int = 0) -> dict[str, torch.Tensor]:
        """The MVS outputs of an inference batch: an :class:`~layoutmvs.data.mvs_batch.MVSBatch` with ``images``,
        ``T_src_ref``, ``elements`` (their ``unit_distances`` are the 2D layout's distances at camera height 1,
        which a checkpoint with ``mvs.hypotheses="scale"`` needs) and, optionally, ``reference_labels`` (the
        class map at the elements' size, read with ``semantic_source="given"``)."""
        if not isinstance(batch, MVSBatch):
            raise TypeError(f"predict_step: expected an MVSBatch, got {type(batch).__name__}")
        el = batch.require("elements", "predict_step")
        return cast(
            dict[str, torch.Tensor],
            self(batch.images, batch.T_src_ref, el.normals, el.index, batch.reference_labels, el.unit_distances),
        )
