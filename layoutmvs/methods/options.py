"""The options dataclasses of the built-in methods, plain data without torch (one per method).

Apart from the methods' own modules, which import their class from here, so that the registry and the
command-line parser built from it import no torch; the methods themselves load when one is made
(:func:`~layoutmvs.methods.registry.make_method`). ``-o KEY=VALUE`` pairs become these through
:func:`~layoutmvs.methods.base.parse_options`; each checks its values on construction.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from layoutmvs.geometry.angles import FIXED_CAMERA_HEIGHT
from layoutmvs.models.photometric_config import PhotometricConfig

__all__ = ["MonoOptions", "MonoSPOptions", "PhotometricOptions", "LearnedOptions", "MVSNetPFOptions"]


def _check_height(height: int | None) -> None:
    """A learned method's working height: ``None`` (the checkpoint's) or a positive multiple of 32."""
    if height is not None and (int(height) < 32 or int(height) % 32):
        raise ValueError(f"option height: expected a positive multiple of 32, got {height}")


@dataclass(frozen=True)
class MonoOptions:
    """Options of ``mono``.

    Attributes:
        camera_height: the assumed camera height (m).
    """

    camera_height: float = FIXED_CAMERA_HEIGHT

    def __post_init__(self) -> None:
        h = float(self.camera_height)
        if not (math.isfinite(h) and 0.05 <= h <= 50.0):
            raise ValueError(f"option camera_height: expected a height in [0.05, 50] m, got {self.camera_height!r}")


@dataclass(frozen=True)
class MonoSPOptions:
    """``mono-sp`` takes no options."""


@dataclass(frozen=True)
class PhotometricOptions(PhotometricConfig):
    """Options of ``photometric``: ``height`` (the working height, even), ``nadir_mask_deg`` (the cap
    around the nadir, in degrees, whose pixels are not matched: the tripod or mount of a real capture,
    which moves with the camera and would vote for "no parallax"; 0 = off) and every
    :class:`~layoutmvs.models.photometric_config.PhotometricConfig` field."""

    height: int = 256
    nadir_mask_deg: float = 20.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= float(self.nadir_mask_deg) < 90.0:
            raise ValueError(f"option nadir_mask_deg: expected degrees in [0, 90), got {self.nadir_mask_deg}")
        if int(self.height) < 2 or int(self.height) % 2:
            raise ValueError(f"option height: expected a positive even number, got {self.height}")

    def config(self) -> PhotometricConfig:
        """The :class:`PhotometricConfig` part."""
        names = [f.name for f in dataclasses.fields(PhotometricConfig)]
        return PhotometricConfig(**{n: getattr(self, n) for n in names})


@dataclass(frozen=True)
class LearnedOptions:
    """Options of ``learned``.

    Attributes:
        height: working height, a multiple of 32 (default: the checkpoint's training height).
        consistency_tol: elements whose scale ``distance / unit distance`` differs by more than this
            fraction from the best-supported scale become inferred
            (:func:`~layoutmvs.models.scale_rule.consistent_elements`; ``None``: off, every element with
            pixels is measured, the paper's behaviour).
        min_confidence: elements whose curve confidence ``1 - H / log D`` is lower are inferred.
    """

    height: int | None = None
    consistency_tol: float | None = 0.1
    min_confidence: float = 0.0

    def __post_init__(self) -> None:
        _check_height(self.height)
        if self.consistency_tol is not None and not float(self.consistency_tol) > 0:
            raise ValueError(f"option consistency_tol: expected a positive number or null, got {self.consistency_tol}")


@dataclass(frozen=True)
class MVSNetPFOptions:
    """Options of ``mvsnet-pf``.

    Attributes:
        height: working height, a multiple of 32 (default: the checkpoint's training height).
        tol: the plane fit's relative inlier band.
    """

    height: int | None = None
    tol: float = 0.05

    def __post_init__(self) -> None:
        _check_height(self.height)
        if not float(self.tol) > 0:
            raise ValueError(f"option tol: expected a positive number, got {self.tol}")
