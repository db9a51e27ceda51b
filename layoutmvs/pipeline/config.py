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
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from types import MappingProxyType
from typing import Any

__all__ = [
    "ConsensusConfig",
    "RoomSolveConfig",
    "ReconstructConfig",
    "DEVICE_CHOICES",
    "LAYOUT_SOURCES",
    "resolve_device",
    "usable_cores",
    "cgroup_cpu_quota",
]

#: What ``--device`` takes: ``cpu`` (the default), ``cuda`` (refused when torch sees no CUDA GPU) and ``auto``
#: (``cuda`` when :func:`torch.cuda.is_available`, else ``cpu``); ``cuda:N`` names one GPU.
DEVICE_CHOICES = ("cpu", "cuda", "auto")

#: Where ``register`` takes its 2D layouts from (``--layout-source``): the shipped layout network or the line
#: prior. Here, not in ``pipeline.register``, so that the CLI's parser needs no torch to list them.
LAYOUT_SOURCES = ("network", "line-prior")


def resolve_device(device: str) -> str:
    """The torch device to run on for ``device`` (:data:`DEVICE_CHOICES` or ``cuda:N``): ``"cpu"``, ``"cuda"`` or
    ``"cuda:N"``. ``auto`` is ``cuda`` when :func:`torch.cuda.is_available`, else ``cpu``.

    Raises:
        ValueError: an unknown device, or ``cuda`` (``cuda:N``) when torch sees no such GPU (one line).
    """
    text = device.strip().lower() if isinstance(device, str) else None
    if text == "cpu":
        return "cpu"
    if text is None or not (text == "auto" or re.fullmatch(r"cuda(:[0-9]{1,3})?", text)):
        raise ValueError(f"device: expected one of cpu, cuda, auto (or cuda:N), got {device!r}")
    import torch

    available = torch.cuda.is_available()
    if text == "auto":
        return "cuda" if available else "cpu"
    if not available:
        raise ValueError(
            f"device {device!r}: torch {torch.__version__} sees no CUDA GPU here (torch.cuda.is_available() is "
            "False); use --device cpu, or --device auto to take a GPU only when there is one"
        )
    if ":" in text and int(text.partition(":")[2]) >= torch.cuda.device_count():
        raise ValueError(f"device {device!r}: there are {torch.cuda.device_count()} CUDA GPU(s) here (cuda:0...)")
    return text


def cgroup_cpu_quota(root: str | os.PathLike[str] = "/sys/fs/cgroup") -> int | None:
    """The CPU quota of this process's cgroup, in whole cores rounded up (a container's ``--cpus``), or ``None``
    when there is none or it cannot be read: cgroup v2's ``cpu.max`` (``"max 100000"``: none), else v1's
    ``cpu/cpu.cfs_quota_us`` over ``cpu/cpu.cfs_period_us`` (quota -1: none)."""
    base = os.fspath(root)
    try:
        with open(os.path.join(base, "cpu.max"), encoding="ascii") as f:
            quota, _, period = f.read().strip().partition(" ")
    except (OSError, UnicodeDecodeError):
        try:
            with open(os.path.join(base, "cpu", "cpu.cfs_quota_us"), encoding="ascii") as f:
                quota = f.read().strip()
            with open(os.path.join(base, "cpu", "cpu.cfs_period_us"), encoding="ascii") as f:
                period = f.read().strip()
        except (OSError, UnicodeDecodeError):
            return None
    try:
        q, p = int(quota), int(period)
    except ValueError:  # "max": no quota
        return None
    return max(1, math.ceil(q / p)) if q > 0 and p > 0 else None


def usable_cores() -> int:
    """The CPU cores this process may run on: its affinity mask (``os.sched_getaffinity``; ``os.cpu_count``
    where there is none), capped by its cgroup's CPU quota (:func:`cgroup_cpu_quota`); at least 1.

    torch's default thread count is the machine's cores, which a container's quota or a ``taskset`` does not
    lower: more threads than cores then wait on each other (measured on a loaded 2-core machine: the photometric
    cost sums on 2 threads took 5-25x the CPU time of 1 thread). :func:`~layoutmvs.pipeline.tour.run_tour`
    caps torch's threads at this number (never raises them)."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        n = os.cpu_count() or 1
    quota = cgroup_cpu_quota()
    return max(1, n if quota is None else min(n, quota))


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


#: The losses of ``scipy.optimize.least_squares`` the room solve accepts.
ROOM_SOLVE_LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")


@dataclass(frozen=True)
class RoomSolveConfig:
    """The room solve after the floor consensus (:mod:`layoutmvs.pipeline.room_solve`): one set of planes per
    room, measured from every view that sees them.

    Attributes:
        enabled: associate the views' walls with the room's walls, estimate each once from every view and
            refine floor, ceiling and walls jointly; ``False``: each view keeps its own walls. It runs after
            the floor consensus and only with it (its priors are the 2D layouts at the room's scale).
        angle_tol: largest angle (degrees) between two views' world normals of one wall.
        offset_tol, offset_rel: largest offset difference (m) of two views' walls, plus this fraction of
            the camera's distance to the wall.
        min_overlap: smallest overlap of two views' stretches of one wall (fraction of the shorter).
        association_passes: 2: associate the walls again where the first estimate put them (a wall that
            its 2D layout misplaced joins the others its curve agrees with); 1: once.
        prior_sigma, prior_sigma_min: bounds of the relative width of the 2D layouts' prior on each wall
            (and ceiling) distance; within them, the width is how much the room's views' layouts
            disagree on the walls they share (:func:`~layoutmvs.pipeline.room_solve.prior_sigma`).
        prior_weight: the prior's weight (1: a wall ``prior_sigma`` off its layout costs what a curve
            at its median costs).
        prior_cap: the prior's truncation in the first estimate (in its squared widths).
        estimate_sigma, estimate_weight: relative width and weight (times the method's confidence) of a
            measured distance without a cost curve (``learned``, ``mvsnet-pf``).
        floor_sigma, floor_sigma_min, floor_weight: the soft pull of the floor to the consensus: its relative
            width (of the camera height) between these bounds is how far the views' own camera heights were
            from the consensus (:func:`~layoutmvs.pipeline.room_solve.floor_sigma`).
        corner_sigma_deg, corner_sigma_min_deg, corner_weight: a corner between two world walls must lie at
            the view's corner column, within a width between these bounds (degrees; within them, how much
            the views' corner columns disagree with the first estimate's walls); weight 0: no corner terms.
        search_abs, search_rel: the first estimate searches the wall's offset within this many metres
            (or this fraction of the camera's distance, the larger) of the members' own estimates.
        match_bins: a view's curve supports a wall when it has a local minimum within this many bins.
        loss: the robust loss of the joint refinement (``scipy.optimize.least_squares``).
        max_iterations: its largest number of function evaluations.
        render_room: a solved view's layout range is its metric room ray cast (the polygon of its solved
            walls), not the 2D layout's element map with the solved planes
            (:func:`~layoutmvs.methods.record_builder.solved_layout_range`).
        refine_poses: also refine each view's yaw and horizontal position from the planes (the first view
            of a room fixes the frame); ``yaw_sigma_deg`` / ``position_sigma`` (m) keep them near the
            given poses.
    """

    enabled: bool = True
    angle_tol: float = 10.0
    offset_tol: float = 0.5
    offset_rel: float = 0.15
    min_overlap: float = 0.2
    association_passes: int = 2
    prior_sigma: float = 0.15
    prior_sigma_min: float = 0.005
    prior_weight: float = 0.25
    prior_cap: float = 1.0
    estimate_sigma: float = 0.05
    estimate_weight: float = 1.0
    floor_sigma: float = 0.02
    floor_sigma_min: float = 0.003
    floor_weight: float = 1.0
    corner_sigma_deg: float = 5.0
    corner_sigma_min_deg: float = 0.25
    corner_weight: float = 1.0
    search_abs: float = 0.5
    search_rel: float = 0.3
    match_bins: int = 3
    loss: str = "cauchy"
    max_iterations: int = 200
    render_room: bool = True
    refine_poses: bool = False
    yaw_sigma_deg: float = 2.0
    position_sigma: float = 0.1

    def __post_init__(self) -> None:
        for name in ("enabled", "refine_poses", "render_room"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"room_solve.{name}: expected true or false, got {getattr(self, name)!r}")
        if self.loss not in ROOM_SOLVE_LOSSES:
            raise ValueError(f"room_solve.loss: expected one of {', '.join(ROOM_SOLVE_LOSSES)}, got {self.loss!r}")
        for name, lo, hi, closed in (
            ("angle_tol", 0.0, 90.0, False),
            ("offset_tol", 0.0, math.inf, True),
            ("offset_rel", 0.0, math.inf, True),
            ("min_overlap", 0.0, 1.0, True),
            ("prior_sigma", 0.0, math.inf, False),
            ("prior_sigma_min", 0.0, math.inf, False),
            ("prior_weight", 0.0, math.inf, True),
            ("prior_cap", 0.0, math.inf, False),
            ("estimate_sigma", 0.0, math.inf, False),
            ("estimate_weight", 0.0, math.inf, True),
            ("floor_sigma", 0.0, math.inf, False),
            ("floor_sigma_min", 0.0, math.inf, False),
            ("floor_weight", 0.0, math.inf, True),
            ("corner_sigma_deg", 0.0, 90.0, False),
            ("corner_sigma_min_deg", 0.0, 90.0, False),
            ("corner_weight", 0.0, math.inf, True),
            ("search_abs", 0.0, math.inf, False),
            ("search_rel", 0.0, math.inf, True),
            ("yaw_sigma_deg", 0.0, 90.0, False),
            ("position_sigma", 0.0, math.inf, False),
        ):
            value = getattr(self, name)
            ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
            ok = ok and (lo <= value if closed else lo < value) and value <= hi
            if not ok:
                bounds = f"[{lo}, {hi}]" if closed else f"({lo}, {hi}]"
                raise ValueError(f"room_solve.{name}: expected a finite number in {bounds}, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.corner_sigma_min_deg > self.corner_sigma_deg:
            raise ValueError(
                f"room_solve.corner_sigma_min_deg: {self.corner_sigma_min_deg} exceeds corner_sigma_deg "
                f"{self.corner_sigma_deg}"
            )
        if self.floor_sigma_min > self.floor_sigma:
            raise ValueError(
                f"room_solve.floor_sigma_min: {self.floor_sigma_min} exceeds floor_sigma {self.floor_sigma}"
            )
        if self.prior_sigma_min > self.prior_sigma:
            raise ValueError(
                f"room_solve.prior_sigma_min: {self.prior_sigma_min} exceeds prior_sigma {self.prior_sigma}"
            )
        for name, lo in (("match_bins", 1), ("max_iterations", 1), ("association_passes", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < lo:
                raise ValueError(f"room_solve.{name}: expected an integer >= {lo}, got {value!r}")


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
        room_solve: the room solve after it (:class:`RoomSolveConfig`).
        overwrite: replace an existing reconstruction (only one that layoutmvs wrote, holding nothing else).
        device: where the methods' and the layout network's tensors live: ``cpu`` (default), ``cuda`` or
            ``auto`` (:func:`resolve_device`, applied when the config is built: the config, and
            ``summary.json``'s ``config.device``, hold the device the run used, never ``auto``).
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
    room_solve: RoomSolveConfig = field(default_factory=RoomSolveConfig)
    overwrite: bool = False
    device: str = "cpu"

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
        if not isinstance(self.room_solve, RoomSolveConfig):
            raise ValueError(f"room_solve: expected a RoomSolveConfig, got {type(self.room_solve).__name__}")
        object.__setattr__(self, "device", resolve_device(self.device))

    def to_json(self) -> dict[str, Any]:
        """The config as JSON-ready data (option values that JSON cannot hold are written as their repr)."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "overwrite"}
        out["consensus"] = asdict(self.consensus)
        out["room_solve"] = asdict(self.room_solve)
        out["options"] = {}
        for key, value in sorted(self.options.items()):
            try:
                json.dumps(value, allow_nan=False)
                out["options"][key] = value
            except (TypeError, ValueError):
                out["options"][key] = repr(value)
        return out  # without overwrite: how the folder was written, not what it holds
