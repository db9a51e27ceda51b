"""The learned reconstruction methods: MVLayoutNet's MVS module (``learned``) and the pixel MVSNet + PF baseline.

Both load a checkpoint of :func:`~layoutmvs.systems.checkpoint.export_checkpoint` holding an
:class:`~layoutmvs.systems.mvlayout.MVLayoutSystem` (default: the shipped ``mvlayout.safetensors`` /
``mvsnet.safetensors``) once, and run it on each view at the checkpoint's training height (its
``meta["input_height"]``; option ``height``), the reference's 2D layout giving the elements at the
cost volume's ``H/4`` resolution.

* ``learned``: the regressed element distances (paper eq. 4). An element with no pixel at the cost
  volume's resolution (a sliver of wall), or -- by default, the photometric mode's rule
  (``consistency_tol=0.1``) -- whose scale disagrees with the best-supported scale of the others,
  is *inferred*: it keeps the 2D layout's shape at the scale of the measured elements
  (:func:`~layoutmvs.models.photometric.scale_inferred_elements`). Each element's confidence is
  ``1 - H(Prob(E_j, .)) / log D`` (1 for a single-peaked curve, 0 for a flat one).
* ``mvsnet-pf``: the pixel MVSNet's per-pixel ranges, then per element a robust plane fit of fixed
  orientation (:func:`~layoutmvs.models.plane_fit.plane_fit_elements`); elements the fit cannot
  measure are inferred the same way; the confidence is the fit's inlier fraction.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .reconstruct import ViewEstimate, ViewInput

__all__ = ["learned_method", "mvsnet_pf_method", "load_mvs_system"]

_DEFAULT_CKPT = {"learned": "mvlayout.safetensors", "mvsnet-pf": "mvsnet.safetensors"}


def load_mvs_system(ckpt: str | Path | None, method: str) -> tuple[Any, int]:
    """The system of ``ckpt`` (default: the shipped file of ``method``) and its training input height."""
    from layoutmvs.systems.checkpoint import load_checkpoint, shipped_checkpoint
    from layoutmvs.systems.mvlayout import MVLayoutSystem

    path = shipped_checkpoint(_DEFAULT_CKPT[method]) if ckpt is None else Path(ckpt)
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


def _run(model: Any, view: ViewInput, height: int) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    from layoutmvs.models.confidence import labels_to_resolution
    from layoutmvs.models.photometric import resize_panorama

    if height % 32:
        raise ValueError(f"height: the working height must be a multiple of 32, got {height}")
    el = view.elements(height // 4)
    if not bool(el["valid"].any()):
        raise ValueError(f"panorama {view.pano_id!r}: its 2D layout cannot be lifted to a room")
    images = torch.cat([view.image[None], view.sources], dim=0).float()
    images = resize_panorama(images, height)[None]  # (1, V, 3, h, 2h)
    labels = None
    if view.semantic is not None:
        labels = labels_to_resolution(view.semantic[None].long(), height // 4)
    with torch.no_grad():
        out = model(images, view.T_src_ref[None].float(), el["normals"], el["index"], labels)
    return out, el


def _finish(
    view: ViewInput, el: dict[str, torch.Tensor], dist: torch.Tensor, measured: torch.Tensor, conf: torch.Tensor
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    from layoutmvs.models.photometric import scale_inferred_elements

    E = view.num_elements
    measured = measured & torch.isfinite(dist) & el["valid"]
    conf = torch.where(measured, conf.clamp(0, 1), torch.zeros_like(conf))
    filled, scale = scale_inferred_elements(
        torch.where(measured, dist, torch.ones_like(dist)), measured, conf, el["unit_distances"], el["valid"]
    )
    d = filled[0, :E].double()
    planes = np.concatenate([el["normals"][0, :E].double().numpy(), d.numpy()[:, None]], axis=1)
    return planes, measured[0, :E].numpy(), conf[0, :E].double().numpy(), float(scale[0])


def learned_method(
    ckpt: str | Path | None = None,
    height: int | None = None,
    consistency_tol: float | None = 0.1,
    min_confidence: float = 0.0,
) -> Any:
    """Factory of ``learned`` (see the module docstring).

    Args:
        ckpt: the checkpoint (default: the shipped ``mvlayout.safetensors``).
        height: working height (default: the checkpoint's training height).
        consistency_tol: like the photometric mode, elements whose scale ``distance / unit distance``
            differs by more than this fraction from the best-supported scale become inferred
            (:func:`~layoutmvs.models.photometric.consistent_elements`; ``None``: off, every element with
            pixels is measured, the paper's behaviour). On the furnished benchmark with true 2D layouts
            (first 25 rooms) 0.1 took the depth RMSE from 0.51 m (off) to 0.20 m.
        min_confidence: elements whose curve confidence ``1 - H / log D`` is lower are inferred.
    """
    from layoutmvs.models.photometric import consistent_elements

    model, trained_height = load_mvs_system(ckpt, "learned")
    h = int(trained_height if height is None else height)

    def learned(view: ViewInput) -> ViewEstimate:
        out, el = _run(model, view, h)
        dist = out["element_distance"].float()
        prob = out["element_prob"].clamp_min(1e-12)
        confidence = 1.0 - (-(prob * prob.log()).sum(-1) / math.log(prob.shape[-1]))
        measured = (out["element_weight"] > 0) & (confidence >= float(min_confidence)) & el["valid"]
        if consistency_tol is not None:
            unit = el["unit_distances"]
            measured = measured & consistent_elements(dist, measured, confidence, unit, float(consistency_tol))
        planes, meas, conf, scale = _finish(view, el, dist, measured, confidence)
        info = {"working_height": h, "scale": scale, "hypotheses": int(out["hypotheses"].numel())}
        return ViewEstimate(planes, meas, conf, "learned", info)

    return learned


def mvsnet_pf_method(ckpt: str | Path | None = None, height: int | None = None, tol: float = 0.05) -> Any:
    """Factory of ``mvsnet-pf`` (see the module docstring); ``tol``: the fit's relative inlier band."""
    from layoutmvs.models.plane_fit import plane_fit_elements

    model, trained_height = load_mvs_system(ckpt, "mvsnet-pf")
    h = int(trained_height if height is None else height)

    def mvsnet_pf(view: ViewInput) -> ViewEstimate:
        out, el = _run(model, view, h)
        fit = plane_fit_elements(out["pixel_range"].double(), el["normals"].double(), el["index"], tol=tol)
        dist = fit["distance"].float()
        planes, meas, conf, scale = _finish(view, el, dist, fit["measured"], fit["inlier_fraction"].float())
        info = {"working_height": h, "scale": scale}
        return ViewEstimate(planes, meas, conf, "mvsnet-pf", info)

    return mvsnet_pf
