"""``mvsnet-pf``: the pixel MVSNet baseline (sphere sweep) + a fixed-orientation plane fit per element.

The pixel MVSNet's per-pixel ranges, then per element a robust plane fit of fixed orientation
(:func:`~layoutmvs.models.plane_fit.plane_fit_elements`); elements the fit cannot measure keep the
2D layout's shape at the scale of the measured ones; the confidence is the fit's inlier fraction.
"""

from __future__ import annotations

from typing import Any

from layoutmvs.models.plane_fit import plane_fit_elements

from .base import MethodBase, ViewEstimate, ViewInput
from .mvs_common import finish_estimate, load_mvs_system, run_mvs
from .options import MVSNetPFOptions  # re-exported: defined with the other options, light

__all__ = ["MVSNetPFOptions", "make_mvsnet_pf"]


class _MVSNetPF(MethodBase):
    name = "mvsnet-pf"

    def __init__(self, options: MVSNetPFOptions, ckpt: Any) -> None:
        self.model, trained_height = load_mvs_system(ckpt, "mvsnet-pf")
        self.height = int(trained_height if options.height is None else options.height)
        self.tol = float(options.tol)

    def working_height(self, height: int) -> int:
        """The checkpoint's height (or the option's), whatever the input's."""
        return self.height

    def to_device(self, device: str) -> _MVSNetPF:
        """Move the network's weights to ``device``; each view's batch follows them there."""
        self.model = self.model.to(device)
        self.device = str(device)
        return self

    def __call__(self, view: ViewInput) -> ViewEstimate:

        out, el = run_mvs(self.model, view, self.height, self.device)
        fit = plane_fit_elements(out["pixel_range"].double(), el["normals"].double(), el["index"], tol=self.tol)
        dist = fit["distance"].float()
        planes, meas, conf, scale = finish_estimate(view, el, dist, fit["measured"], fit["inlier_fraction"].float())
        return ViewEstimate(planes, meas, conf, "mvsnet-pf", {"working_height": self.height, "scale": scale})


def make_mvsnet_pf(options: MVSNetPFOptions, ckpt: Any = None) -> _MVSNetPF:
    """Factory of ``mvsnet-pf``."""
    return _MVSNetPF(options, ckpt)
