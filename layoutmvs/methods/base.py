"""The per-view interface of the reconstruction methods: what a method sees and what it returns.

A method is an object of the :class:`Method` protocol: ``method(view: ViewInput) -> ViewEstimate`` and
its capabilities as declared attributes, read by the pipeline and nowhere guessed:

* ``name``: the method's own name (a factory may be registered under other names too);
* ``working_height(height) -> int``: the pipeline resizes the reference, its sources, its layout and its
  semantic map to that height *before* they are stacked (bounded memory on large panoramas);
* ``needs_sources``: the method needs source views (``False``: it runs on a single panorama);
* ``needs_room_height``: it reads ``ViewInput.room_height`` (the layout network then runs on every view);
* ``evidence``: the keys of ``ViewEstimate.evidence`` it may return for the floor consensus
  (``"curves"``, ``"weight"``; empty: none).

Optionally ``to_device(device) -> Method`` (a torch device string, ``"cpu"`` or ``"cuda"``): the method runs
its tensors there from then on (:func:`~layoutmvs.methods.registry.make_method`'s ``device``); its estimates
are numpy on the CPU whatever the device. :class:`MethodBase` keeps the device in ``self.device``.

:class:`MethodBase` gives the defaults (the input's size, sources needed, no room height, no evidence);
:class:`FunctionMethod` wraps a plain callable (a third-party factory that returns a function).
:func:`check_method` checks an object against the protocol once, when the method is made.

Options of a method are a dataclass (:func:`parse_options` turns ``-o KEY=VALUE`` pairs into it,
naming the option on a bad name or value).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, Union, runtime_checkable

import numpy as np

from layoutmvs.layout.layout2d import Layout2D

if TYPE_CHECKING:  # pragma: no cover
    import torch

__all__ = [
    "ViewInput",
    "ViewEstimate",
    "Method",
    "MethodBase",
    "FunctionMethod",
    "check_method",
    "USER_SEMANTIC_CLASSES",
    "user_pixel_weight",
    "parse_options",
    "to_numpy",
    "even_height",
]

#: The "user-specified" semantic confidence: 1 for these classes (ceiling, floor, wall), 0 otherwise.
USER_SEMANTIC_CLASSES = (1, 2, 3)


def to_numpy(x: Any) -> Any:
    """``x`` as numpy when it is a tensor, else ``x``."""
    if hasattr(x, "detach"):
        return x.detach().cpu().numpy()
    return x


def even_height(height: int, limit: int) -> int:
    """``min(height, limit)`` rounded down to an even number (``>= 2``)."""
    h = min(int(height), int(limit))
    return max(2, h - h % 2)


@dataclass
class ViewInput:
    """Everything a method sees of one reference panorama.

    Attributes:
        pano_id: the reference panorama's id.
        image: ``(3, H, W)`` float32 RGB in ``[0, 1]``, ``W = 2H`` (the method's working size, see the
            module docstring).
        sources: ``(K, 3, H, W)`` float32 source images at the same size.
        T_src_ref: ``(K, 4, 4)`` float64 ``inv(T_world_src) @ T_world_ref``.
        T_world_cam: ``(4, 4)`` float64 pose of the reference.
        layout: the reference's 2D layout, in pixels of ``H x W``.
        room_height: the layout network's room-height (SP) prediction (m), ``None`` when it did not run.
        semantic: optional ``(H, W)`` int64 class ids (docs/design.md's classes).
        source_ids: the ``K`` source panorama ids, in the order of ``sources``.
        T_world_src: ``(K, 4, 4)`` float64 source poses (``None`` when not given).
        scene_name: the scene's name (for messages).
        image_size: ``(H, W)`` of the input panorama (default: the image's size).
    """

    pano_id: str
    image: torch.Tensor
    sources: torch.Tensor
    T_src_ref: torch.Tensor
    T_world_cam: torch.Tensor
    layout: Layout2D
    room_height: float | None = None
    semantic: torch.Tensor | None = None
    source_ids: tuple[str, ...] = ()
    T_world_src: torch.Tensor | None = None
    scene_name: str = ""
    image_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        # lazy: keeps this module free of shapely until it is needed
        from layoutmvs.geometry.checks import check_shape

        p = f"view {self.pano_id!r}: "
        check_shape(self.image, [3, "H", "W"], p + "image")
        H, W = (int(s) for s in self.image.shape[-2:])
        if W != 2 * H:
            raise ValueError(f"{p}image: must be 2:1, got {H} x {W}")
        check_shape(self.sources, ["K", 3, H, W], p + "sources")
        K = int(self.sources.shape[0])
        check_shape(self.T_src_ref, [K, 4, 4], p + "T_src_ref")
        check_shape(self.T_world_cam, [4, 4], p + "T_world_cam")
        if self.T_world_src is not None:
            check_shape(self.T_world_src, [K, 4, 4], p + "T_world_src")
        if self.semantic is not None:
            check_shape(self.semantic, [H, W], p + "semantic")
        if not isinstance(self.layout, Layout2D):
            raise TypeError(f"{p}layout: expected a Layout2D, got {type(self.layout).__name__}")
        if (self.layout.height, self.layout.width) != (H, W):
            raise ValueError(
                f"{p}layout: is for a {self.layout.width}x{self.layout.height} image but the image is {W}x{H}"
            )
        if self.room_height is not None:
            self.room_height = float(self.room_height)
        self.source_ids = tuple(self.source_ids)
        self.image_size = (H, W) if self.image_size is None else (int(self.image_size[0]), int(self.image_size[1]))

    @property
    def height(self) -> int:
        """``H``."""
        return int(self.image.shape[-2])

    @property
    def width(self) -> int:
        """``W = 2H``."""
        return int(self.image.shape[-1])

    @property
    def num_sources(self) -> int:
        """``K``."""
        return int(self.sources.shape[0])

    @property
    def num_elements(self) -> int:
        """``E = 2 + N`` (ceiling, floor, the layout's ``N`` walls)."""
        return 2 + self.layout.num_corners

    def layout_planes(self, camera_height: float) -> np.ndarray:
        """``(E, 4)`` float64 camera-frame planes of the 2D layout lifted at ``camera_height`` (m)."""
        # lazy: keeps this module free of shapely until it is needed
        from layoutmvs.layout.lift import layout_element_planes

        return layout_element_planes(self.layout, float(camera_height))

    def elements(self, height: int | None = None) -> dict[str, torch.Tensor]:
        """:func:`~layoutmvs.layout.elements.batch_elements` of the layout at ``height`` (default ``H``), ``B = 1``."""
        # lazy: keeps this module free of shapely until it is needed
        from layoutmvs.layout.elements import batch_elements

        return batch_elements([self.layout], self.height if height is None else int(height))

    def pixel_weight(self, height: int | None = None) -> torch.Tensor | None:
        """``(1, h, 2h)`` float32 user-semantic pixel weights (:func:`user_pixel_weight`), ``None`` without a map."""
        if self.semantic is None:
            return None
        return user_pixel_weight(self.semantic, self.height if height is None else int(height))[None]


@dataclass
class ViewEstimate:
    """One method's result for one view: a plane per layout element, in the **camera** frame.

    Attributes:
        planes: ``(E, 4)`` float64 rows ``(n_x, n_y, n_z, d)``, ``n`` unit and pointing from the camera to
            the plane, ``d > 0`` (m); element 0 the ceiling, 1 the floor (``d`` = camera height),
            ``2 + i`` layout wall ``i``.
        measured: ``(E,)`` bool, true where the distance was measured (false: inferred, e.g. from the
            2D layout's shape at the scale of the measured elements).
        confidence: ``(E,)`` float64, the method's confidence per element (0 when it has none).
        method: the method's name.
        info: JSON-serialisable extras (numbers, strings, lists, dicts), written as ``"method_info"``.
        evidence: what the method saw, for the floor consensus across views (not written):
            ``"curves"``: ``{element: (distances (D,), cost (D,))}`` (lower cost is better) for the
            ceiling (0) and the floor (1); ``"weight"``: per-element support of those curves.

    Torch tensors are accepted and converted to numpy.
    """

    planes: np.ndarray
    measured: np.ndarray
    confidence: np.ndarray
    method: str
    info: dict[str, Any] = field(default_factory=dict)
    evidence: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.planes = np.array(to_numpy(self.planes), dtype=np.float64)
        if self.planes.ndim != 2 or self.planes.shape[1] != 4 or self.planes.shape[0] < 5:
            raise ValueError(f"estimate.planes: expected shape (E >= 5, 4), got {self.planes.shape}")
        E = self.planes.shape[0]
        self.measured = np.array(to_numpy(self.measured), dtype=bool).reshape(-1)
        self.confidence = np.array(to_numpy(self.confidence), dtype=np.float64).reshape(-1)
        if self.measured.shape != (E,):
            raise ValueError(f"estimate.measured: expected shape ({E},), got {self.measured.shape}")
        if self.confidence.shape != (E,):
            raise ValueError(f"estimate.confidence: expected shape ({E},), got {self.confidence.shape}")
        if not np.isfinite(self.planes).all():
            raise ValueError(f"estimate.planes: contain NaN or Inf (method {self.method!r})")
        if not np.isfinite(self.confidence).all():
            raise ValueError(f"estimate.confidence: contains NaN or Inf (method {self.method!r})")
        self.info = dict(self.info)

    @property
    def num_elements(self) -> int:
        return int(self.planes.shape[0])

    @property
    def camera_height(self) -> float:
        """The floor distance ``d_1`` (m)."""
        return float(self.planes[1, 3])


#: The evidence keys a method may return (:attr:`ViewEstimate.evidence`).
EVIDENCE_KEYS = frozenset({"curves", "weight"})


@runtime_checkable
class Method(Protocol):
    """A reconstruction method: one view in, one estimate out, its capabilities declared (module docstring)."""

    name: str
    needs_sources: bool
    needs_room_height: bool
    evidence: frozenset[str]

    def working_height(self, height: int) -> int: ...

    def __call__(self, view: ViewInput) -> ViewEstimate: ...


class MethodBase:
    """Defaults of :class:`Method`: the views at the input's size, sources needed, no room height, no evidence."""

    name: ClassVar[str] = ""
    needs_sources: ClassVar[bool] = True
    needs_room_height: ClassVar[bool] = False
    evidence: ClassVar[frozenset[str]] = frozenset()
    #: the torch device the method computes on (:meth:`to_device`)
    device: str = "cpu"

    def working_height(self, height: int) -> int:
        """The height the views are resized to (default: the input's)."""
        return int(height)

    def to_device(self, device: str) -> MethodBase:
        """Compute on ``device`` from now on (a method with weights moves them there too); returns ``self``."""
        self.device = str(device)
        return self

    def __call__(self, view: ViewInput) -> ViewEstimate:  # pragma: no cover - every method defines it
        raise NotImplementedError


class FunctionMethod:
    """A plain callable ``fn(view) -> ViewEstimate`` as a :class:`Method` (views at the input's size)."""

    def __init__(
        self, fn: Callable[[ViewInput], ViewEstimate], name: str, needs_sources: bool, needs_room_height: bool
    ) -> None:
        self.fn = fn
        self.name = str(name)
        self.needs_sources = bool(needs_sources)
        self.needs_room_height = bool(needs_room_height)
        self.evidence: frozenset[str] = frozenset()

    def working_height(self, height: int) -> int:
        return int(height)

    def __call__(self, view: ViewInput) -> ViewEstimate:
        return self.fn(view)


def check_method(method: Any, name: str) -> Method:
    """``method`` if it follows :class:`Method` with well-typed capabilities, else ``TypeError`` naming it."""
    if not isinstance(method, Method):
        missing = [
            a
            for a in ("name", "needs_sources", "needs_room_height", "evidence", "working_height", "__call__")
            if not hasattr(method, a)
        ]
        raise TypeError(f"method {name!r}: {type(method).__name__} is not a Method (lacks {', '.join(missing)})")
    for attr in ("needs_sources", "needs_room_height"):
        if not isinstance(getattr(method, attr), bool):
            raise TypeError(f"method {name!r}: {attr} must be a bool, got {getattr(method, attr)!r}")
    ev = method.evidence
    if not isinstance(ev, frozenset) or not ev <= EVIDENCE_KEYS:
        raise TypeError(f"method {name!r}: evidence must be a frozenset of {sorted(EVIDENCE_KEYS)}, got {ev!r}")
    if not isinstance(method.name, str):
        raise TypeError(f"method {name!r}: its name must be a string, got {method.name!r}")
    return method


def user_pixel_weight(semantic: torch.Tensor | np.ndarray, height: int | None = None) -> torch.Tensor:
    """The user semantic confidence: ``(h, 2h)`` float32, 1 for ceiling/floor/wall, else 0.

    Args:
        semantic: ``(H, W)`` class ids.
        height: output height ``h`` (nearest-neighbour resize; default ``H``).
    """
    import torch

    from layoutmvs.io.resize import resize_nearest

    sem = np.asarray(to_numpy(semantic))
    if sem.ndim != 2:
        raise ValueError(f"semantic: expected shape (H, W), got {sem.shape}")
    if height is not None and int(height) != sem.shape[0]:
        sem = resize_nearest(sem, int(height))
    return torch.from_numpy(np.isin(sem, USER_SEMANTIC_CLASSES).astype(np.float32))


# ----------------------------------------------------------------------------------------------------------
# Options
# ----------------------------------------------------------------------------------------------------------


def _convert(value: Any, tp: Any, name: str) -> Any:
    """``value`` as type ``tp`` (int, float, bool, str, ``X | None``, ``tuple[float, float]``)."""
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, name)
            except ValueError as e:
                errors.append(str(e))
        raise ValueError(errors[0] if errors else f"option {name}: bad value {value!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ValueError(f"option {name}: expected a list of {len(args)} values, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], name) for v in value)
        if len(value) != len(args):
            raise ValueError(f"option {name}: expected {len(args)} values, got {value!r}")
        return tuple(_convert(v, a, name) for v, a in zip(value, args, strict=True))
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ValueError(f"option {name}: expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int | float) or float(value) != int(value):
            raise ValueError(f"option {name}: expected an integer, got {value!r}")
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(float(value)):
            raise ValueError(f"option {name}: expected a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ValueError(f"option {name}: expected a string, got {value!r}")
        return value
    return value


def parse_options(cls: type, options: Mapping[str, Any], method: str) -> Any:
    """Build the options dataclass ``cls`` of ``method`` from ``options`` (names and values checked).

    Raises:
        ValueError: an unknown option (listing the accepted ones) or a value of the wrong type or range,
            naming the option.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"method {method!r}: options must be a dataclass, got {cls!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(options) - set(fields))
    if unknown:
        accepted = ", ".join(fields) or "no options"
        raise ValueError(f"method {method!r}: unknown option(s) {unknown}; it accepts {accepted}")
    hints = typing.get_type_hints(cls)
    values = {k: _convert(v, hints.get(k, Any), k) for k, v in options.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as e:
        msg = str(e)
        raise ValueError(msg if msg.startswith("option") else f"method {method!r}: option {msg}") from None
