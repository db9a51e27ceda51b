"""The settings of the training-free photometric cost (:class:`PhotometricConfig`), plain data without torch.

Apart from :mod:`layoutmvs.models.photometric` (which re-exports it) so that the ``photometric`` method's
options (:mod:`layoutmvs.methods.options`) and the command-line parser built from them import no torch.
See docs/design.md, "The photometric method".
"""

from __future__ import annotations

from dataclasses import dataclass

from layoutmvs.geometry.angles import FIXED_CAMERA_HEIGHT

__all__ = ["PhotometricConfig"]

_SPACINGS = ("linear", "inverse")


@dataclass(frozen=True)
class PhotometricConfig:
    """The settings of :func:`~layoutmvs.models.photometric.photometric_element_distances` (checked on construction).

    Attributes:
        d_min, d_max, num_hypotheses, spacing: the coarse hypotheses
            (:func:`~layoutmvs.models.hypotheses.depth_hypotheses`, ``"linear"`` or ``"inverse"``), used
            when ``scale_range`` is ``None``.
        scale_range: ``(s_min, s_max)`` (m): the coarse hypotheses of element ``j`` are
            ``unit_distance_j * s`` for ``num_hypotheses`` scales ``s`` spaced evenly in ``log s``
            (camera heights; the 2D layout's shape centres each element's search, the curves
            stay per element). Log spacing gives every element the same *relative* step (about
            2.9 % for 64 hypotheses over ``(0.5, 3)``), far finer than one range shared by a
            0.5 m ceiling and an 8 m wall; ``d_min``/``d_max``/``spacing`` are then unused.
            ``None``: the shared ``[d_min, d_max]`` hypotheses.
        refine_hypotheses: hypotheses per element of the second pass, spanning +-1.5 coarse bins
            around the coarse minimum (0 or 1: no second pass).
        window: NCC patch side (odd).
        min_pixels: least total pixel weight of a measured element.
        min_contrast: least ``median - min`` of a measured element's coarse curve (cost units, the
            cost lies in ``[0, 2]``).
        texture_threshold: reference patch standard deviation (grey levels in ``[0, 1]``) below
            which a pixel has no weight; the weight ramps to 1 at twice this value.
        fallback_camera_height: scale (m) when no element is measured.
        chunk_size: hypotheses warped at a time (bounds memory; the results do not depend on it). 4: on the
            CPU the buffers of 4 hypotheses x K = 3 sources at 256 x 512 stay near the caches (measured 1.4x
            faster than 8, 1 thread, docs/benchmarks.md).
        uniqueness_margin: a competing local minimum within this fraction of the contrast above
            the minimum makes the curve ambiguous.
        coarse_blur: standard deviation (pixels of the element map) of the Gaussian blur of the
            images in the coarse pass (0: none); the fine pass uses the sharp images.
        coarse_downsample: the coarse pass runs on images and an element map this many times smaller (area
            averaging; a block on two elements belongs to none; ``coarse_blur`` is divided by it), the fine pass
            at full size (1: off; the element map's height must be a multiple of it). ``"auto"`` (the default):
            2 for an element map of :data:`~layoutmvs.models.photometric.AUTO_DOWNSAMPLE_ROWS` rows or more,
            else 1. At 2 about 2.5-3x faster. At 256 rows it is not as accurate (8 furnished rooms, K = 2: floor
            median / p90 error 0.0011 / 0.32 m against 0.0007 / 0.26 m with 1); at 512 rows (8 furnished rooms,
            true layouts, K = 3) its mean wall error, 0.0116 m, lies between 512 rows without it (0.0024 m, 2.6x
            slower) and 256 rows (0.0153 m): the coarse pass at 256 rows misplaces what it misplaces at 256
            rows, and the fine pass at 512 rows refines.
        truncation: optional per-pixel cost ceiling (robust aggregation; ``None``: off).
        consistency_tol: measured elements whose scale ``distance / unit_distance`` differs by more
            than this fraction from the best-supported scale become inferred
            (:func:`~layoutmvs.models.scale_rule.consistent_elements`; ``None``: off). Loosen it for
            2D layouts that are themselves unreliable.
        ncc_eps: variance regulariser of :func:`~layoutmvs.models.ncc.ncc_cost`.
        eps: small positive number (divisions).
    """

    d_min: float = 0.3
    d_max: float = 10.0
    num_hypotheses: int = 64
    spacing: str = "inverse"
    scale_range: tuple[float, float] | None = (0.5, 3.0)
    refine_hypotheses: int = 16
    window: int = 5
    min_pixels: int = 20
    min_contrast: float = 0.15
    texture_threshold: float = 0.01
    fallback_camera_height: float = FIXED_CAMERA_HEIGHT
    chunk_size: int = 4
    uniqueness_margin: float = 0.25
    coarse_blur: float = 1.0
    coarse_downsample: int | str = "auto"
    truncation: float | None = None
    consistency_tol: float | None = 0.15
    ncc_eps: float = 1e-4
    eps: float = 1e-6

    def __post_init__(self) -> None:
        from .ncc import check_window  # lazy: torch loads when a config is made, not when this module is imported

        if self.spacing not in _SPACINGS:
            raise ValueError(f"spacing: expected one of {_SPACINGS}, got {self.spacing!r}")
        if int(self.num_hypotheses) < 3:
            raise ValueError(f"num_hypotheses: need at least 3, got {self.num_hypotheses}")
        f = self.coarse_downsample
        if f != "auto" and (isinstance(f, bool) or not isinstance(f, int) or f < 1):
            raise ValueError(f"coarse_downsample: must be a positive integer or 'auto', got {f!r}")
        if int(self.chunk_size) < 1:
            raise ValueError(f"chunk_size: must be a positive integer, got {self.chunk_size}")
        check_window(self.window)
        if self.scale_range is not None:
            if len(self.scale_range) != 2:
                raise ValueError(f"scale_range: expected (s_min, s_max), got {self.scale_range!r}")
            s_lo, s_hi = (float(x) for x in self.scale_range)
            if not 0 < s_lo < s_hi:
                raise ValueError(f"scale_range: need 0 < s_min < s_max, got {self.scale_range}")
            object.__setattr__(self, "scale_range", (s_lo, s_hi))
        if not 0 < float(self.d_min) < float(self.d_max):
            raise ValueError(f"d_min, d_max: need 0 < d_min < d_max, got {self.d_min}, {self.d_max}")
        if not float(self.fallback_camera_height) > 0:
            raise ValueError(f"fallback_camera_height: must be positive, got {self.fallback_camera_height}")
