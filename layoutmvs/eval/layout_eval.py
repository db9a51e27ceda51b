"""Evaluation of a trained 2D layout module (and its monocular scale baselines) on scene folders."""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch.utils.data import DataLoader

if TYPE_CHECKING:
    from layoutmvs.data.mvs_batch import MVSBatch

__all__ = ["evaluate_layout"]


def _oracle_outputs(model: Any, batch: MVSBatch, out: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The network outputs with boundary and corner replaced by the batch's true targets."""
    # lazy: keeps this module free of PIL, kornia, matplotlib, pytorch_lightning, scipy, shapely until it is needed
    from layoutmvs.systems.layout import reference_layouts

    targets = model.build_targets(reference_layouts(batch), out["boundary"].shape[-1])
    corner = targets["corner"].clamp(1e-6, 1 - 1e-6)
    return {**out, "boundary": targets["boundary"], "corner": torch.log(corner) - torch.log1p(-corner)}


def evaluate_layout(
    checkpoint: str | Path | None,
    data: str | Path,
    height: int = 128,
    batch_size: int = 8,
    postprocess: str | None = None,
    seed: int = 0,
    oracle: bool = False,
    tta: bool = False,
    tta_shifts: int = 3,
) -> dict[str, Any]:
    """Mean and median 2D / 3D IoU (true camera height), corner error and the scale errors of the
    fixed-1.6 m and SP baselines over every panorama of the scene folders under ``data``.

    Args:
        checkpoint: a file of :func:`~layoutmvs.systems.checkpoint.export_checkpoint` (``None``: the shipped one).
        data: a scene folder or a folder of scene folders with 2D layouts (``layout/<id>.json``).
        height: input height the network runs at (width ``2 * height``).
        batch_size: panoramas per forward pass.
        postprocess: ``"manhattan"`` / ``"general"`` (default: the checkpoint's).
        seed: torch seed (inference is deterministic; kept for the entry-point convention).
        oracle: replace the network's outputs by the true training targets (boundaries and soft
            corners), so the figures are the ceiling that post-processing and the metric allow.
        tta: test-time augmentation (:func:`~layoutmvs.systems.layout.augmented_forward`: mirror and
            ``tta_shifts`` yaw shifts, outputs averaged).
        tta_shifts: extra yaw shifts with ``tta``.
    """
    # lazy: keeps this module free of PIL, kornia, matplotlib, pytorch_lightning, scipy, shapely until it is needed
    from layoutmvs.data.multiview import MultiViewDataset
    from layoutmvs.data.mvs_batch import collate_mvs
    from layoutmvs.systems.checkpoint import load_checkpoint, shipped_checkpoint
    from layoutmvs.systems.layout import augmented_forward

    torch.manual_seed(seed)
    path = shipped_checkpoint() if checkpoint is None else Path(checkpoint)
    model: Any = load_checkpoint(path)  # a LayoutSystem (its class is the checkpoint's)
    if postprocess is not None:
        if postprocess not in ("manhattan", "general"):
            raise ValueError(f"postprocess: expected 'manhattan' or 'general', got {postprocess!r}")
        model.postprocess_mode = postprocess
    dataset = MultiViewDataset(Path(data), num_sources=0, height=height)
    if len(dataset) == 0:
        raise ValueError(f"data: no panorama found under {str(data)!r}")
    loader = DataLoader(dataset, batch_size=batch_size, collate_fn=collate_mvs)
    values: dict[str, list[float]] = {}
    t0 = time.perf_counter()
    with torch.no_grad():
        for batch in loader:
            images = batch.reference_images
            out = augmented_forward(model, images, shifts=tta_shifts) if tta else model(images)
            if oracle:
                out = _oracle_outputs(model, batch, out)
            for key, vals in model.layout_metrics(out, batch).items():
                values.setdefault(key, []).extend(vals)
    elapsed = time.perf_counter() - t0
    summary: dict[str, Any] = {
        "checkpoint": str(path),
        "data": str(data),
        "height": height,
        "panoramas": len(dataset),
        "postprocess": model.postprocess_mode,
        "oracle": oracle,
        "tta": bool(tta),
        "s_per_pano": round(elapsed / len(dataset), 4),
    }
    for key, vals in values.items():
        finite = [v for v in vals if math.isfinite(v)]
        if finite:
            summary[f"{key}_mean"] = round(statistics.fmean(finite), 4)
            summary[f"{key}_median"] = round(statistics.median(finite), 4)
    return summary
