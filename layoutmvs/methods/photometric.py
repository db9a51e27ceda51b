"""``photometric``: the training-free layout cost volume on the images (no learned weights).

Runs :func:`~layoutmvs.models.photometric.photometric_element_distances` at a working height
(option ``height``, default 256, or the input height when smaller); its other options are the fields
of :class:`~layoutmvs.models.photometric_config.PhotometricConfig`
(:class:`~layoutmvs.methods.options.PhotometricOptions`). An element without a distance keeps the
2D layout's shape at the scale found.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from layoutmvs.geometry import row_to_latitude
from layoutmvs.geometry.sampling import resize_equirect
from layoutmvs.models.photometric import photometric_element_distances

from .base import MethodBase, ViewEstimate, ViewInput, even_height
from .options import PhotometricOptions  # re-exported: defined with the other options, light

if TYPE_CHECKING:  # pragma: no cover
    import torch

__all__ = ["PhotometricOptions", "make_photometric"]


class _Photometric(MethodBase):
    name = "photometric"
    evidence = frozenset({"curves", "weight"})

    def __init__(self, options: PhotometricOptions) -> None:
        self.height = int(options.height)
        self.nadir_mask_deg = float(options.nadir_mask_deg)
        self.config = options.config()

    def working_height(self, height: int) -> int:
        """The height the views are resized to: ``min(height, options.height)``, even."""
        return even_height(height, self.height)

    def __call__(self, view: ViewInput) -> ViewEstimate:
        import torch

        h = self.working_height(view.height)
        el = view.elements(h)
        if not bool(el["valid"].any()):
            raise ValueError(f"panorama {view.pano_id!r}: its 2D layout cannot be lifted to a room")
        E = view.num_elements
        dev = torch.device(self.device)  # the images are resized on the CPU (the same pixels on any device)
        ref = resize_equirect(view.image[None].float(), h).clamp_(0.0, 1.0).to(dev)  # (1, 3, h, 2h)
        src = resize_equirect(view.sources.float(), h).clamp_(0.0, 1.0)[None].to(dev)  # (1, K, 3, h, 2h)
        weight = self._pixel_weight(view, h)
        out = photometric_element_distances(
            ref,
            src,
            view.T_src_ref[None].to(dev, ref.dtype),
            el["normals"].to(dev),
            el["index"].to(dev),
            el["unit_distances"].to(dev),
            el["valid"].to(dev),
            pixel_weight=None if weight is None else weight.to(dev),
            config=self.config,
        )
        dist = out["distance"][0, :E].detach().double().cpu()
        measured = out["measured"][0, :E].detach().bool().cpu()
        conf = out["confidence"][0, :E].detach().double().cpu()
        scale = float(out["scale"][0]) if "scale" in out else math.nan
        unit = torch.as_tensor(view.layout_planes(1.0)[:, 3])
        bad = ~torch.isfinite(dist)
        if bool(bad.any()):  # an element without a distance keeps the layout's shape at the found scale
            if not (math.isfinite(scale) and scale > 0):
                raise ValueError(
                    f"panorama {view.pano_id!r}: the photometric method found no scale (elements {bad.nonzero()[:, 0]})"
                )
            dist = torch.where(bad, unit * scale, dist)
            measured = measured & ~bad
        conf = torch.where(torch.isfinite(conf), conf, torch.zeros_like(conf))
        planes = np.concatenate([view.layout_planes(1.0)[:, :3], dist.numpy()[:, None]], axis=1)
        hyps, cost = out["element_hypotheses"][0, :E].double().cpu(), out["cost"][0, :E].double().cpu()
        info = {
            "scale": scale if math.isfinite(scale) else None,
            "working_height": h,
            # every element's coarse cost curve (camera-frame plane distances, m; lower is better), for reports
            "cost_curves": {
                "frame": "camera",
                "distance": [[round(float(x), 5) for x in row] for row in hyps],
                "cost": [[round(float(x), 5) for x in row] for row in cost],
            },
        }
        est = ViewEstimate(planes, measured.numpy(), conf.numpy(), "photometric", info)
        # every element's coarse cost curve and pixel support: the ceiling's and the floor's for the floor
        # consensus across views, the walls' for the room solve (one set of walls per room)
        est.evidence = {
            "curves": {k: (hyps[k].numpy(), cost[k].numpy()) for k in range(E)},
            "weight": out["weight"][0, :E].double().cpu().numpy(),
        }
        return est

    def _pixel_weight(self, view: ViewInput, h: int) -> torch.Tensor | None:
        """The user-semantic weights times the nadir mask (``(1, h, 2h)``, ``None`` when neither applies)."""
        import torch

        weight = view.pixel_weight(h)
        if self.nadir_mask_deg <= 0:
            return weight
        v = torch.arange(h, dtype=torch.float32) + 0.5
        phi = row_to_latitude(v, h)  # latitude of each row (docs/design.md)
        keep = (phi > -math.pi / 2 + math.radians(self.nadir_mask_deg)).float()[:, None].expand(h, 2 * h)
        return keep[None] if weight is None else weight * keep[None]


def make_photometric(options: PhotometricOptions, ckpt: object = None) -> _Photometric:
    """Factory of ``photometric``."""
    return _Photometric(options)
