"""``learned``: MVLayoutNet's MVS module, one regressed distance per layout element (paper eq. 4).

Loads an :class:`~layoutmvs.systems.mvlayout.MVLayoutSystem` checkpoint once (default: the shipped
one, :data:`~layoutmvs.methods.mvs_common.SHIPPED_CHECKPOINTS`) and runs it on each view at the
checkpoint's training height (option ``height``). An element with no pixel at the cost volume's
resolution (a sliver of wall), or -- by default, the photometric mode's rule (``consistency_tol``)
-- whose scale disagrees with the best-supported scale of the others, is *inferred*: it keeps the 2D
layout's shape at the scale of the measured elements. Each element's confidence is
``1 - H(Prob(E_j, .)) / log D`` (1 for a single-peaked curve, 0 for a flat one; with a cascade, the
second stage's curve).

The hypotheses are the checkpoint's (its model config's ``mvs.hypotheses``, ``"range"`` for checkpoints
made before the switch existed): with ``"scale"`` the view's 2D layout also gives every element's
distance at camera height 1, which the module multiplies by its scale hypotheses.
"""

from __future__ import annotations

import math
from typing import Any

from layoutmvs.models.scale_rule import consistent_elements

from .base import MethodBase, ViewEstimate, ViewInput
from .mvs_common import finish_estimate, load_mvs_system, run_mvs
from .options import LearnedOptions  # re-exported: defined with the other options, light

__all__ = ["LearnedOptions", "make_learned"]


class _Learned(MethodBase):
    name = "learned"

    def __init__(self, options: LearnedOptions, ckpt: Any) -> None:
        self.model, trained_height = load_mvs_system(ckpt, "learned")
        self.height = int(trained_height if options.height is None else options.height)
        self.options = options

    def working_height(self, height: int) -> int:
        """The checkpoint's height (or the option's), whatever the input's."""
        return self.height

    def to_device(self, device: str) -> _Learned:
        """Move the network's weights to ``device``; each view's batch follows them there."""
        self.model = self.model.to(device)
        self.device = str(device)
        return self

    def __call__(self, view: ViewInput) -> ViewEstimate:

        o = self.options
        out, el = run_mvs(self.model, view, self.height, self.device)
        dist = out["element_distance"].float()
        prob = out["element_prob"].clamp_min(1e-12)
        confidence = 1.0 - (-(prob * prob.log()).sum(-1) / math.log(prob.shape[-1]))
        measured = (out["element_weight"] > 0) & (confidence >= float(o.min_confidence)) & el["valid"]
        if o.consistency_tol is not None:
            unit = el["unit_distances"]
            measured = measured & consistent_elements(dist, measured, confidence, unit, float(o.consistency_tol))
        planes, meas, conf, scale = finish_estimate(view, el, dist, measured, confidence)
        mvs = self.model.mvs
        info = {
            "working_height": self.height,
            "scale": scale,
            "hypotheses": int(out["hypotheses"].numel()),
            # the checkpoint's switch; checkpoints made before it existed are "range"
            "hypothesis_mode": str(getattr(mvs, "hypothesis_mode", "range")),
            "cascade_hypotheses": int(getattr(mvs, "cascade_hypotheses", 0)),
        }
        return ViewEstimate(planes, meas, conf, "learned", info)


def make_learned(options: LearnedOptions, ckpt: Any = None) -> _Learned:
    """Factory of ``learned``."""
    return _Learned(options, ckpt)
