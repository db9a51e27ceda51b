"""What the learned methods share: loading an MVS checkpoint, running it on a view, the scale rule.

The methods themselves: :mod:`layoutmvs.methods.learned` (MVLayoutNet) and
:mod:`layoutmvs.methods.mvsnet_pf` (the pixel MVSNet + PF baseline).

Both load a checkpoint of :func:`~layoutmvs.systems.checkpoint.export_checkpoint` holding an
:class:`~layoutmvs.systems.mvlayout.MVLayoutSystem` once, and run it on each view at the
checkpoint's training height (its ``meta["input_height"]``), the reference's 2D layout giving the
elements at the cost volume's ``H/4`` resolution. :func:`run_mvs` hands the system one
:class:`~layoutmvs.data.mvs_batch.MVSBatch`, the same class the data module yields in training.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from layoutmvs.data.mvs_batch import MVSBatch, MVSElements

from .base import ViewInput

__all__ = ["load_mvs_system", "inference_batch", "run_mvs", "finish_estimate", "SHIPPED_CHECKPOINTS"]

#: The shipped checkpoint of each learned method.
SHIPPED_CHECKPOINTS = {"learned": "mvlayout.safetensors", "mvsnet-pf": "mvsnet.safetensors"}


def load_mvs_system(ckpt: str | Path | None, method: str) -> tuple[Any, int]:
    """The system of ``ckpt`` (default: the shipped file of ``method``) and its training input height."""
    # lazy: keeps this module free of PIL, matplotlib, pytorch_lightning, scipy, shapely until it is needed
    from layoutmvs.systems.checkpoint import load_checkpoint, shipped_checkpoint
    from layoutmvs.systems.mvlayout import MVLayoutSystem

    path = shipped_checkpoint(SHIPPED_CHECKPOINTS[method]) if ckpt is None else Path(ckpt)
    model = load_checkpoint(path)
    if not isinstance(model, MVLayoutSystem):
        raise ValueError(f"checkpoint: {str(path)!r} holds a {type(model).__name__}, not an MVLayoutSystem")
    want = "sphere" if method == "mvsnet-pf" else None
    if want is not None and model.mvs.sweep != want:
        raise ValueError(f"checkpoint: {str(path)!r} is not a pixel MVSNet (sweep {model.mvs.sweep!r})")
    if method == "learned" and model.depth_loss != "element":
        raise ValueError(f"checkpoint: {str(path)!r} is a pixel MVSNet; use --method mvsnet-pf with it")
    height = int(getattr(model, "checkpoint_meta", {}).get("input_height", 128))
    return model, height


def inference_batch(view: ViewInput, height: int) -> tuple[MVSBatch, dict[str, torch.Tensor]]:
    """The inference :class:`~layoutmvs.data.mvs_batch.MVSBatch` (``B = 1``) of ``view`` at ``height``, and its
    elements at ``height / 4`` (the :func:`~layoutmvs.layout.elements.batch_elements` dict)."""
    # lazy: keeps this module free of PIL, matplotlib, pytorch_lightning, scipy, shapely until it is needed
    from layoutmvs.geometry.sampling import resize_equirect
    from layoutmvs.models.confidence import labels_to_resolution

    if height % 32:
        raise ValueError(f"height: the working height must be a multiple of 32, got {height}")
    el = view.elements(height // 4)
    if not bool(el["valid"].any()):
        raise ValueError(f"panorama {view.pano_id!r}: its 2D layout cannot be lifted to a room")
    images = torch.cat([view.image[None], view.sources], dim=0).float()
    images = resize_equirect(images, height)[None]  # (1, V, 3, h, 2h)
    labels = None
    if view.semantic is not None:
        labels = labels_to_resolution(view.semantic[None].long(), height // 4)
    batch = MVSBatch(
        images=images,
        T_src_ref=view.T_src_ref[None].float(),
        elements=MVSElements.from_dict(el),  # unit_distances: used by checkpoints with scale hypotheses
        reference_labels=labels,
    )
    return batch, el


def run_mvs(
    model: Any, view: ViewInput, height: int, device: str = "cpu"
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """Run an MVS system on ``view`` at ``height``: ``(outputs, elements at height / 4)`` (:func:`inference_batch`).

    The batch goes to ``device`` (where the model is); the outputs come back to the CPU."""
    batch, el = inference_batch(view, height)
    with torch.no_grad():
        out = model.predict_step(batch if str(device) == "cpu" else batch.to(device))
    return {k: v.cpu() if isinstance(v, torch.Tensor) else v for k, v in out.items()}, el


def finish_estimate(
    view: ViewInput, el: dict[str, torch.Tensor], dist: torch.Tensor, measured: torch.Tensor, conf: torch.Tensor
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Planes, measured flags, confidences and scale: unmeasured elements at the measured elements' scale."""
    # lazy: keeps this module free of PIL, matplotlib, pytorch_lightning, scipy, shapely until it is needed
    from layoutmvs.models.scale_rule import scale_inferred_elements

    E = view.num_elements
    measured = measured & torch.isfinite(dist) & el["valid"]
    conf = torch.where(measured, conf.clamp(0, 1), torch.zeros_like(conf))
    filled, scale = scale_inferred_elements(
        torch.where(measured, dist, torch.ones_like(dist)), measured, conf, el["unit_distances"], el["valid"]
    )
    d = filled[0, :E].double()
    planes = np.concatenate([el["normals"][0, :E].double().numpy(), d.numpy()[:, None]], axis=1)
    return planes, measured[0, :E].numpy(), conf[0, :E].double().numpy(), float(scale[0])
