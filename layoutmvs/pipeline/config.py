"""The one typed config of a reconstruction: what ``reconstruct``, ``demo``, ``adapt`` and the benchmarks run.

:class:`ReconstructConfig` is a frozen dataclass: the CLI builds it from its arguments, the other entry
points build it or derive one with :func:`dataclasses.replace`, and
:func:`~layoutmvs.pipeline.reconstruct.reconstruct_scene` takes it whole (``summary.json`` records it as
``"config"``, :meth:`ReconstructConfig.to_json`). Each component keeps its own config object: the floor
consensus's is :class:`ConsensusConfig`, a method's options are its options dataclass
(:func:`~layoutmvs.methods.base.parse_options` builds it from :attr:`ReconstructConfig.options` when the
method is made, and names a bad key or value there).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from types import MappingProxyType
from typing import Any

__all__ = ["ConsensusConfig", "ReconstructConfig"]


def _path(value: str | os.PathLike[str] | None, name: str) -> str | None:
    if value is None:
        return None
    text = os.fspath(value)
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"{name}: an empty path; give a file or folder, or leave it out")
    return text


@dataclass(frozen=True)
class ConsensusConfig:
    """The floor consensus across the views of a room (:mod:`layoutmvs.pipeline.consensus`).

    Attributes:
        enabled: estimate one floor (and ceiling) height per room and measure every view at that scale;
            ``False``: each view on its own.
        tol: relative tolerance (outlier views, elements that keep their own distance), in ``(0, 1)``.
    """

    enabled: bool = True
    tol: float = 0.05

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"consensus.enabled: expected true or false, got {self.enabled!r}")
        tol = self.tol
        if isinstance(tol, bool) or not isinstance(tol, int | float) or not (math.isfinite(tol) and 0 < tol < 1):
            raise ValueError(f"consensus tolerance: expected a number in (0, 1), got {tol!r}")
        object.__setattr__(self, "tol", float(tol))


@dataclass(frozen=True)
class ReconstructConfig:
    """Everything a reconstruction of one scene folder depends on, checked when built.

    Attributes:
        method: a registered method (:func:`~layoutmvs.methods.registry.available_methods`).
        options: the method's options (what ``-o KEY=VALUE`` gives), checked by the method's options
            dataclass when it is made; stored read-only.
        layouts_dir: folder of HorizonNet JSON 2D layouts ``<pano id>.json``; the others are predicted.
        ckpt: the method's checkpoint (methods with weights).
        layout_ckpt: the layout network's checkpoint (``None``: the shipped one).
        sources: ``K``, source views per panorama (the nearest of its room).
        seed: torch seed, ``0 <= seed < 2**32``; each panorama runs under a seed from ``(seed, index)``.
        use_semantic: give methods the scene's semantic maps.
        layout_tta: test-time augmentation of the layout network.
        strict: the first panorama that fails aborts the run (nothing is written).
        consensus: the floor consensus (:class:`ConsensusConfig`).
        overwrite: replace an existing reconstruction (only one that layoutmvs wrote, holding nothing else).
    """

    method: str = "photometric"
    options: Mapping[str, Any] = field(default_factory=dict)
    layouts_dir: str | None = None
    ckpt: str | None = None
    layout_ckpt: str | None = None
    sources: int = 3
    seed: int = 0
    use_semantic: bool = True
    layout_tta: bool = False
    strict: bool = False
    consensus: ConsensusConfig = field(default_factory=ConsensusConfig)
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or not self.method:
            raise ValueError(f"method: expected a method name, got {self.method!r}")
        if not isinstance(self.options, Mapping) or not all(isinstance(k, str) for k in self.options):
            raise ValueError(f"options: expected a mapping of option names to values, got {self.options!r}")
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))
        for name in ("layouts_dir", "ckpt", "layout_ckpt"):
            object.__setattr__(self, name, _path(getattr(self, name), name.replace("_", "-")))
        for name, lo, hi in (("sources", 1, 64), ("seed", 0, 2**32 - 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"{name}: expected an integer in [{lo}, {hi}], got {value!r}")
        for name in ("use_semantic", "layout_tta", "strict", "overwrite"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        if not isinstance(self.consensus, ConsensusConfig):
            raise ValueError(f"consensus: expected a ConsensusConfig, got {type(self.consensus).__name__}")

    def to_json(self) -> dict[str, Any]:
        """The config as JSON-ready data (option values that JSON cannot hold are written as their repr)."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "overwrite"}
        out["consensus"] = asdict(self.consensus)
        out["options"] = {}
        for key, value in sorted(self.options.items()):
            try:
                json.dumps(value, allow_nan=False)
                out["options"][key] = value
            except (TypeError, ValueError):
                out["options"][key] = repr(value)
        return out  # without overwrite: how the folder was written, not what it holds
