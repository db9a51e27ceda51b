"""Layout inference: the monocular layout network of a checkpoint as ``image -> (2D layout, room height)``.

:class:`LayoutPredictor` is what ``reconstruct`` (and ``adapt``, ``register``, ``tour``) use for panoramas
without a layout file; it runs a :class:`~layoutmvs.systems.layout.LayoutSystem` checkpoint, loaded as the
plain ``nn.Module`` :class:`~layoutmvs.systems.layout_model.LayoutModel`
(:func:`~layoutmvs.systems.checkpoint.load_layout_model`: the same weights and forward, and
``pytorch_lightning`` is never imported), optionally with test-time augmentation
(:func:`~layoutmvs.systems.layout_model.augmented_forward`), and post-processes like the layout
evaluation (:mod:`layoutmvs.layout.postprocess`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Literal, cast

import numpy as np
import torch

from layoutmvs.layout.layout2d import Layout2D

__all__ = ["LayoutPredictor"]


class LayoutPredictor:
    """The monocular layout network of a checkpoint, as ``image -> (2D layout, room height)``.

    Args:
        ckpt: a file of :func:`~layoutmvs.systems.checkpoint.export_checkpoint` holding a
            :class:`~layoutmvs.systems.layout.LayoutSystem` (default: the shipped ``layout_sp.safetensors``).
        height: the network's input height (width ``2 * height``); default the checkpoint's
            ``meta["input_height"]``, else 128.
        postprocess: ``"manhattan"`` / ``"general"`` (default: the checkpoint's).
        device: where the network runs.
        tta: test-time augmentation (:func:`~layoutmvs.systems.layout_model.augmented_forward`: the mirror
            image and 3 yaw shifts, outputs averaged; 8 passes; its measured effect is in docs/training.md).
        line_prior: combine the network per column with the Manhattan line prior of the image
            (:mod:`layoutmvs.layout.line_prior`; ``True`` for its default settings or a
            :class:`~layoutmvs.layout.line_prior.LinePriorConfig`) before post-processing; off by default
            (measured in docs/training.md, "A layout prior from the panorama's lines").

    Calling it with an image ``(3, H, W)`` float in ``[0, 1]`` (or ``(H, W, 3)`` uint8) resizes it to
    the network's height as the training data were (:func:`~layoutmvs.io.resize.resize_image`),
    runs the network and post-processes like :mod:`layoutmvs.eval.layout_eval`, returning the
    :class:`Layout2D` in pixels of ``H x W`` and the SP room height (m; ``None`` without a scale head).
    """

    def __init__(
        self,
        ckpt: str | os.PathLike[str] | None = None,
        height: int | None = None,
        postprocess: str | None = None,
        device: str = "cpu",
        tta: bool = False,
        line_prior: bool | object = False,
    ) -> None:
        # lazy: keeps this module free of PIL, kornia, matplotlib, safetensors, scipy, shapely until it is needed
        from layoutmvs.layout.line_prior import LinePriorConfig
        from layoutmvs.systems.checkpoint import load_layout_model, shipped_checkpoint

        self.tta = bool(tta)
        if line_prior is True:
            line_prior = LinePriorConfig()
        elif line_prior is not False and line_prior is not None and not isinstance(line_prior, LinePriorConfig):
            raise ValueError(f"line_prior: expected a bool or a LinePriorConfig, got {type(line_prior).__name__}")
        self.line_prior: LinePriorConfig | None = line_prior or None
        if self.line_prior is not None:
            self.line_prior.validate()
        #: the last call's combination (``combine_with_network``'s dict) when ``line_prior`` is on
        self.last_combination: dict[str, Any] | None = None

        self.path = shipped_checkpoint("layout_sp.safetensors") if ckpt is None else Path(ckpt)
        model = load_layout_model(self.path, map_location=device)  # refuses a file of another system
        if postprocess is not None:
            if postprocess not in ("manhattan", "general"):
                raise ValueError(f"postprocess: expected 'manhattan' or 'general', got {postprocess!r}")
            model.postprocess_mode = cast(Literal["manhattan", "general"], postprocess)  # checked above
        meta = getattr(model, "checkpoint_meta", None) or {}
        self.height = int(height if height is not None else meta.get("input_height", 128))
        if self.height < 2 or self.height % 2:
            raise ValueError(f"height: expected a positive even number, got {self.height}")
        self.model = model.to(device).eval()
        self.device = device

    @property
    def has_room_height(self) -> bool:
        """Whether the network has a room-height (SP) head."""
        return getattr(self.model, "scale_head", None) is not None

    def __call__(self, image: np.ndarray | torch.Tensor) -> tuple[Layout2D, float | None]:
        import torch

        from layoutmvs.io.resize import resize_image
        from layoutmvs.layout.postprocess import postprocess

        if isinstance(image, torch.Tensor):
            if image.ndim != 3 or image.shape[0] != 3:
                raise ValueError(f"image: expected shape (3, H, W), got {tuple(image.shape)}")
            arr = image.detach().float().cpu().permute(1, 2, 0).numpy()
        else:
            arr = np.asarray(image)
            if arr.ndim != 3 or arr.shape[2] != 3:
                raise ValueError(f"image: expected shape (H, W, 3), got {arr.shape}")
        H, W = arr.shape[:2]
        if W != 2 * H:
            raise ValueError(f"image: must be 2:1, got {H} x {W}")
        small = resize_image(arr, self.height)
        x = torch.from_numpy(small).permute(2, 0, 1)[None].float().div_(255.0).to(self.device)
        with torch.no_grad():
            if self.tta:
                from layoutmvs.systems.layout_model import augmented_forward

                out = augmented_forward(self.model, x, flip=True, shifts=3)
            else:
                out = self.model.predict_step(x)
        boundary = out["boundary"][0].detach().float().cpu().double().numpy()
        corner = torch.sigmoid(out["corner"][0, 0].detach().float()).cpu().double().numpy()
        if self.line_prior is not None:
            from layoutmvs.layout.line_prior import combine_with_network, estimate_line_prior

            combined = combine_with_network(estimate_line_prior(arr, self.line_prior), boundary, corner)
            boundary, corner = cast(np.ndarray, combined["boundary"]), cast(np.ndarray, combined["corner"])  # arrays
            self.last_combination = combined
        layout = postprocess(boundary, corner, H, W, mode=self.model.postprocess_mode)
        room_height = None
        if "room_height" in out:
            rh = float(out["room_height"][0])
            room_height = rh if math.isfinite(rh) and rh > 0 else None
        return layout, room_height
