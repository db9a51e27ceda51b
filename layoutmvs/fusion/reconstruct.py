"""Per-view metric 3D layouts of a scene folder: the engine behind ``layoutmvs reconstruct``.

For every panorama of a scene (DESIGN.md, "Scene folder") a *method* turns the reference image,
its ``K`` source views, their relative poses and the reference's 2D layout into one plane per
layout element (camera frame); this module lifts that to the metric layout of DESIGN.md,
"Reconstruction output" and writes it.

**The per-view interface.** A method is a callable ``method(view: ViewInput) -> ViewEstimate``.
Methods are built by *factories* kept in a registry::

    register_method("learned", "layoutmvs.systems.mvlayout:learned_method", description="...")
    method = make_method("learned", ckpt="model.safetensors", height=256)   # the factory runs once per run
    estimate = method(view)

A factory is called as ``factory(ckpt=<path or None>, **options)`` and returns the method (load
models there, once). It may be given as a callable or as a ``"module:attribute"`` string that is
imported only when the method is made, so listing the methods (``layoutmvs reconstruct --help``)
imports nothing heavy. :func:`make_method` checks the options against the factory's signature
(an unknown option is a ``ValueError`` listing the accepted ones). Factories of methods without
weights reject a checkpoint. Built in:

* ``mono``: the 2D layout at a fixed camera height (1.6 m; option ``camera_height``);
* ``mono-sp``: camera height from the layout network's room-height (SP) head,
  :func:`~layoutmvs.layout.lift.camera_height_from_room_height` (needs ``ViewInput.room_height``;
  registered with ``needs_room_height=True``, so :func:`reconstruct_scene` runs the layout network on
  every panorama for it, also where the 2D layout comes from a file);
* ``photometric``: the training-free layout cost volume on the images,
  :func:`layoutmvs.models.photometric.photometric_element_distances`, at a working height (option
  ``height``, default 256, or the input height when smaller); other options go to that function;
* ``learned`` and ``mvsnet-pf`` (:mod:`layoutmvs.fusion.learned`): MVLayoutNet's MVS module and the
  pixel MVSNet + plane-fit baseline, from a checkpoint (default: the shipped one).

**Layouts.** Without ``layouts_dir`` every 2D layout is predicted by :class:`LayoutPredictor` (the
shipped ``layout_sp.safetensors`` unless ``layout_ckpt`` names another). With ``layouts_dir``, the panoramas
that have ``<layouts_dir>/<pano id>.json`` (HorizonNet's inference JSON) use it and the others get a
predicted layout; which one each panorama used is written as ``"layout_source"`` (``"file"`` /
``"network"``) in its record and in ``summary.json``. The scene folder's own ``layout/`` (ground truth
in synthetic scenes) is **not** used unless passed as ``layouts_dir``.

**Outputs** (DESIGN.md): ``OUT/<id>.json`` (:func:`estimate_to_record`), ``OUT/<id>.layout_depth.png``
(uint16 millimetres at the input's size, 0 unknown; :func:`estimate_layout_range`) and
``OUT/summary.json``, written last. Everything goes into a temporary sibling folder that is renamed
to ``OUT`` at the end, so ``OUT`` is either absent or complete. The per-panorama files are
byte-identical for the same inputs and seed; ``summary.json`` differs only in its ``"timings"``.

The registry and the dataclasses import only numpy and the standard library; torch and the models
are imported when used.
"""

from __future__ import annotations

import importlib
import inspect
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from layoutmvs.layout.layout2d import Layout2D

if TYPE_CHECKING:  # pragma: no cover
    import torch

    from layoutmvs.data.scene import Scene

__all__ = [
    "ViewInput",
    "ViewEstimate",
    "MethodSpec",
    "Method",
    "register_method",
    "unregister_method",
    "available_methods",
    "method_spec",
    "make_method",
    "LayoutPredictor",
    "select_sources",
    "user_pixel_weight",
    "estimate_to_record",
    "record_from_estimate",
    "estimate_layout_range",
    "range_to_mm",
    "layout_to_json",
    "reconstruct_scene",
    "FIXED_CAMERA_HEIGHT",
    "USER_SEMANTIC_CLASSES",
    "ELEMENT_KINDS",
]

#: Camera height (m) of the ``mono`` baseline.
FIXED_CAMERA_HEIGHT = 1.6
#: DESIGN.md's "user-specified" semantic confidence: 1 for these classes (ceiling, floor, wall), 0 otherwise.
USER_SEMANTIC_CLASSES = (1, 2, 3)
#: ``kind`` of elements 0 and 1; elements ``2..`` are walls.
ELEMENT_KINDS = ("ceiling", "floor")
_PNG_COMPRESS_LEVEL = 6


# ----------------------------------------------------------------------------------------------------------
# The per-view interface
# ----------------------------------------------------------------------------------------------------------


@dataclass
class ViewInput:
    """Everything a method sees of one reference panorama.

    Attributes:
        pano_id: the reference panorama's id.
        image: ``(3, H, W)`` float32 RGB in ``[0, 1]`` at the input's resolution, ``W = 2H``.
        sources: ``(K, 3, H, W)`` float32 source images (resized to the reference's size if needed).
        T_src_ref: ``(K, 4, 4)`` float64 ``inv(T_world_src) @ T_world_ref``.
        T_world_cam: ``(4, 4)`` float64 pose of the reference.
        layout: the reference's 2D layout, in pixels of ``H x W``.
        room_height: the layout network's room-height (SP) prediction (m), ``None`` when it did not run.
        semantic: optional ``(H, W)`` int64 class ids (DESIGN.md's classes), e.g. the scene's label map.
        source_ids: the ``K`` source panorama ids, in the order of ``sources``.
        T_world_src: ``(K, 4, 4)`` float64 source poses (``None`` when not given).
        scene_name: the scene's name (for messages).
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

    def __post_init__(self) -> None:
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

    @property
    def height(self) -> int:
        """``H``."""
        return int(self.image.shape[-2])

    @property
    def width(self) -> int:
        """``W = 2H``."""
        return int(self.image.shape[-1])

    @property
    def num_elements(self) -> int:
        """``E = 2 + N`` (ceiling, floor, the layout's ``N`` walls)."""
        return 2 + self.layout.num_corners

    def layout_planes(self, camera_height: float) -> np.ndarray:
        """``(E, 4)`` float64 camera-frame planes of the 2D layout lifted at ``camera_height`` (m)."""
        from layoutmvs.layout.lift import layout_element_planes

        return layout_element_planes(self.layout, float(camera_height))

    def elements(self, height: int | None = None) -> dict[str, torch.Tensor]:
        """:func:`~layoutmvs.layout.elements.batch_elements` of the layout at ``height`` (default ``H``), ``B = 1``."""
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

    Torch tensors are accepted and converted to numpy.
    """

    planes: np.ndarray
    measured: np.ndarray
    confidence: np.ndarray
    method: str
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.planes = np.array(_to_numpy(self.planes), dtype=np.float64)
        if self.planes.ndim != 2 or self.planes.shape[1] != 4 or self.planes.shape[0] < 5:
            raise ValueError(f"estimate.planes: expected shape (E >= 5, 4), got {self.planes.shape}")
        E = self.planes.shape[0]
        self.measured = np.array(_to_numpy(self.measured), dtype=bool).reshape(-1)
        self.confidence = np.array(_to_numpy(self.confidence), dtype=np.float64).reshape(-1)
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


def _to_numpy(x: Any) -> Any:
    if hasattr(x, "detach"):
        return x.detach().cpu().numpy()
    return x


Method = Callable[[ViewInput], ViewEstimate]


# ----------------------------------------------------------------------------------------------------------
# Registry
# ----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MethodSpec:
    """A registered method.

    Attributes:
        name: the method's name (``--method``).
        factory: ``factory(ckpt=None, **options) -> Method``, or ``"module:attribute"`` naming it.
        description: one line for ``--help``.
        needs_room_height: the method reads ``ViewInput.room_height`` (the layout network then runs on
            every panorama, also those with a layout file).
        uses_checkpoint: the method has weights (``ckpt``); informational, for help texts and the demo.
    """

    name: str
    factory: Callable[..., Method] | str
    description: str = ""
    needs_room_height: bool = False
    uses_checkpoint: bool = False

    def resolve(self) -> Callable[..., Method]:
        """The factory callable (imports a ``"module:attribute"`` factory)."""
        if callable(self.factory):
            return self.factory
        module, _, attr = str(self.factory).partition(":")
        obj = getattr(importlib.import_module(module), attr)
        if not callable(obj):
            raise TypeError(f"method {self.name!r}: factory {self.factory!r} is not callable")
        return obj


_REGISTRY: dict[str, MethodSpec] = {}


def register_method(
    name: str,
    factory: Callable[..., Method] | str,
    *,
    description: str = "",
    needs_room_height: bool = False,
    uses_checkpoint: bool = False,
    replace: bool = False,
) -> MethodSpec:
    """Add a method to the registry (see the module docstring).

    Args:
        name: the method's name, e.g. ``"learned"`` (letters, digits, ``-``, ``_``).
        factory: ``factory(ckpt=None, **options) -> method`` or a ``"module:attribute"`` string.
        description: one line for ``--help``.
        needs_room_height: see :class:`MethodSpec`.
        uses_checkpoint: see :class:`MethodSpec`.
        replace: allow replacing a registered method of the same name.

    Returns:
        The :class:`MethodSpec`.

    Raises:
        ValueError: a bad name, a taken name without ``replace``, or a factory that is neither
            callable nor a ``"module:attribute"`` string.
    """
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in "-_" for c in name):
        raise ValueError(f"name: expected letters, digits, '-' or '_', got {name!r}")
    if name in _REGISTRY and not replace:
        raise ValueError(f"name: method {name!r} is already registered (pass replace=True to replace it)")
    if not callable(factory) and not (isinstance(factory, str) and ":" in factory):
        raise ValueError(f"factory: expected a callable or a 'module:attribute' string, got {factory!r}")
    spec = MethodSpec(name, factory, description, bool(needs_room_height), bool(uses_checkpoint))
    _REGISTRY[name] = spec
    return spec


def unregister_method(name: str) -> None:
    """Remove a method (``KeyError`` naming it when absent)."""
    if name not in _REGISTRY:
        raise KeyError(f"method {name!r} is not registered")
    del _REGISTRY[name]


def available_methods() -> list[str]:
    """Names of the registered methods, sorted."""
    return sorted(_REGISTRY)


def method_spec(name: str) -> MethodSpec:
    """The :class:`MethodSpec` of ``name`` (``ValueError`` listing the choices when unknown)."""
    if name not in _REGISTRY:
        raise ValueError(f"method: unknown method {name!r}; choose one of {', '.join(available_methods())}")
    return _REGISTRY[name]


def make_method(name: str, ckpt: str | os.PathLike[str] | None = None, **options: Any) -> Method:
    """Build the method ``name``: ``factory(ckpt=ckpt, **options)`` (once per run).

    Raises:
        ValueError: an unknown method (listing the choices) or an option the factory does not take
            (listing the ones it does); whatever the factory raises for bad values.
    """
    factory = method_spec(name).resolve()
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):  # builtins / C callables: no signature to check
        sig = None
    if sig is not None:
        try:
            sig.bind(ckpt=ckpt, **options)
        except TypeError as e:
            accepted = [
                p.name
                for p in sig.parameters.values()
                if p.name != "ckpt" and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
            ]
            raise ValueError(
                f"method {name!r}: bad options {sorted(options)} ({e}); it accepts {accepted or 'no options'}"
            ) from None
    method = factory(ckpt=ckpt, **options)
    if not callable(method):
        raise TypeError(f"method {name!r}: the factory returned {type(method).__name__}, not a callable")
    return method


def _no_checkpoint(name: str, ckpt: Any) -> None:
    if ckpt is not None:
        raise ValueError(f"method {name!r} has no learned weights; do not pass a checkpoint (got {str(ckpt)!r})")


# ----------------------------------------------------------------------------------------------------------
# Built-in methods
# ----------------------------------------------------------------------------------------------------------


def _mono_factory(ckpt: Any = None, camera_height: float = FIXED_CAMERA_HEIGHT) -> Method:
    """``mono``: the 2D layout lifted at a fixed camera height (m); nothing measured, confidence 0."""
    _no_checkpoint("mono", ckpt)
    h = float(camera_height)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"camera_height: expected a positive number (m), got {camera_height!r}")

    def mono(view: ViewInput) -> ViewEstimate:
        planes = view.layout_planes(h)
        E = planes.shape[0]
        return ViewEstimate(planes, np.zeros(E, bool), np.zeros(E), "mono", {"camera_height_source": "fixed"})

    return mono


def _mono_sp_factory(ckpt: Any = None) -> Method:
    """``mono-sp``: camera height from the SP head's room height and the 2D layout's shape."""
    _no_checkpoint("mono-sp", ckpt)

    def mono_sp(view: ViewInput) -> ViewEstimate:
        from layoutmvs.layout.lift import camera_height_from_room_height

        if view.room_height is None:
            raise ValueError(
                f"panorama {view.pano_id!r}: method 'mono-sp' needs room_height (the layout network's SP "
                "prediction), which is None; use a layout checkpoint with a scale head"
            )
        h = camera_height_from_room_height(view.layout, view.room_height)
        planes = view.layout_planes(h)
        E = planes.shape[0]
        info = {"camera_height_source": "room_height", "room_height": float(view.room_height)}
        return ViewEstimate(planes, np.zeros(E, bool), np.zeros(E), "mono-sp", info)

    return mono_sp


_PHOTOMETRIC_POSITIONAL = (
    "ref_image",
    "src_images",
    "T_src_ref",
    "element_normals",
    "element_index",
    "unit_distances",
    "element_valid",
    "pixel_weight",
)


def _resize_images(x: torch.Tensor, height: int) -> torch.Tensor:
    """``(N, 3, h, w)`` -> ``(N, 3, height, 2 height)``: area filter for whole factors, else anti-aliased bilinear."""
    import torch.nn.functional as F

    h, w = (int(s) for s in x.shape[-2:])
    H, W = int(height), 2 * int(height)
    if (h, w) == (H, W):
        return x
    if h % H == 0 and w % W == 0:
        return F.interpolate(x, size=(H, W), mode="area")
    return F.interpolate(x, size=(H, W), mode="bilinear", align_corners=False, antialias=H < h).clamp_(0.0, 1.0)


def _photometric_factory(ckpt: Any = None, height: int = 256, **options: Any) -> Method:
    """``photometric``: :func:`layoutmvs.models.photometric.photometric_element_distances` on the images.

    Args:
        ckpt: must be ``None`` (no weights).
        height: working height (even); the input height when that is smaller.
        options: passed on to ``photometric_element_distances`` (e.g. ``num_hypotheses``); names are
            checked against its signature.
    """
    _no_checkpoint("photometric", ckpt)
    from layoutmvs.models.photometric import photometric_element_distances

    height = int(height)
    if height < 2:
        raise ValueError(f"height: expected a positive even number, got {height}")
    try:
        params = inspect.signature(photometric_element_distances).parameters
    except (TypeError, ValueError):  # pragma: no cover
        params = {}
    if params and not any(p.kind == p.VAR_KEYWORD for p in params.values()):
        allowed = [n for n in params if n not in _PHOTOMETRIC_POSITIONAL]
        bad = sorted(set(options) - set(allowed))
        if bad:
            raise ValueError(f"method 'photometric': unknown option(s) {bad}; it accepts {['height', *allowed]}")
    clash = sorted(set(options) & set(_PHOTOMETRIC_POSITIONAL))
    if clash:
        raise ValueError(f"method 'photometric': {clash} are set by the method, not options")

    def photometric(view: ViewInput) -> ViewEstimate:
        import torch

        h = min(height, view.height)
        h -= h % 2
        el = view.elements(h)
        if not bool(el["valid"].any()):
            raise ValueError(f"panorama {view.pano_id!r}: its 2D layout cannot be lifted to a room")
        E = view.num_elements
        ref = _resize_images(view.image[None].float(), h)  # (1, 3, h, 2h)
        src = _resize_images(view.sources.float(), h)[None]  # (1, K, 3, h, 2h)
        out = photometric_element_distances(
            ref,
            src,
            view.T_src_ref[None].to(ref.dtype),
            el["normals"],
            el["index"],
            el["unit_distances"],
            el["valid"],
            pixel_weight=view.pixel_weight(h),
            **options,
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
        info = {"scale": scale if math.isfinite(scale) else None, "working_height": h}
        return ViewEstimate(planes, measured.numpy(), conf.numpy(), "photometric", info)

    return photometric


register_method("mono", _mono_factory, description=f"2D layout at a fixed camera height ({FIXED_CAMERA_HEIGHT} m)")
register_method(
    "mono-sp",
    _mono_sp_factory,
    description="2D layout scaled by the layout network's room-height (SP) head",
    needs_room_height=True,
)
register_method(
    "photometric",
    _photometric_factory,
    description="training-free layout cost volume on image patches (no learned weights)",
)
register_method(
    "learned",
    "layoutmvs.fusion.learned:learned_method",
    description="MVLayoutNet: learned layout cost volume, one regressed distance per element "
    "(shipped mvlayout.safetensors)",
    uses_checkpoint=True,
)
register_method(
    "mvsnet-pf",
    "layoutmvs.fusion.learned:mvsnet_pf_method",
    description="pixel MVSNet (sphere sweep) + fixed-orientation plane fit per element (shipped mvsnet.safetensors)",
    uses_checkpoint=True,
)


# ----------------------------------------------------------------------------------------------------------
# Layout network
# ----------------------------------------------------------------------------------------------------------


class LayoutPredictor:
    """The monocular layout network of a checkpoint, as ``image -> (2D layout, room height)``.

    Args:
        ckpt: a file of :func:`~layoutmvs.systems.checkpoint.export_checkpoint` holding a
            :class:`~layoutmvs.systems.layout.LayoutSystem` (default: the shipped ``layout_sp.safetensors``).
        height: the network's input height (width ``2 * height``); default the checkpoint's
            ``meta["input_height"]``, else 128.
        postprocess: ``"manhattan"`` / ``"general"`` (default: the checkpoint's).
        device: where the network runs.
        tta: test-time augmentation (:func:`~layoutmvs.systems.layout.augmented_forward`: the mirror
            image and 3 yaw shifts, outputs averaged; 8 passes). On the layout validation split it took
            the 2D IoU from 0.709 to 0.716 and the SP scale error from 0.095 to 0.091 m.

    Calling it with an image ``(3, H, W)`` float in ``[0, 1]`` (or ``(H, W, 3)`` uint8) resizes it to
    the network's height as the training data were (:func:`~layoutmvs.data.multiview.resize_image`),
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
    ) -> None:
        from layoutmvs.systems.checkpoint import load_checkpoint, shipped_checkpoint

        self.tta = bool(tta)

        self.path = shipped_checkpoint("layout_sp.safetensors") if ckpt is None else Path(ckpt)
        model = load_checkpoint(self.path, map_location=device)
        if not hasattr(model, "postprocess_mode"):
            raise ValueError(f"layout checkpoint: {str(self.path)!r} is not a layout system (LayoutSystem)")
        if postprocess is not None:
            if postprocess not in ("manhattan", "general"):
                raise ValueError(f"postprocess: expected 'manhattan' or 'general', got {postprocess!r}")
            model.postprocess_mode = postprocess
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

        from layoutmvs.data.multiview import resize_image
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
                from layoutmvs.systems.layout import augmented_forward

                out = augmented_forward(self.model, x, flip=True, shifts=3)
            else:
                out = self.model(x)
        boundary = out["boundary"][0].detach().float().cpu().double().numpy()
        corner = torch.sigmoid(out["corner"][0, 0].detach().float()).cpu().double().numpy()
        layout = postprocess(boundary, corner, H, W, mode=self.model.postprocess_mode)
        room_height = None
        if "room_height" in out:
            rh = float(out["room_height"][0])
            room_height = rh if math.isfinite(rh) and rh > 0 else None
        return layout, room_height


# ----------------------------------------------------------------------------------------------------------
# Source views
# ----------------------------------------------------------------------------------------------------------


def select_sources(scene: Scene, pano_index: int, k: int) -> list[int]:
    """The ``k`` source views of panorama ``pano_index``: indices into ``scene.panoramas``.

    The other panoramas of the same room (``room=None`` panoramas form one group per scene), nearest
    camera centre first, ties by panorama id; fewer than ``k`` there -> all of them.

    Raises:
        ValueError: ``k < 1``, or the panorama has no other panorama in its room (naming it).
    """
    if int(k) < 1:
        raise ValueError(f"sources: expected K >= 1, got {k}")
    panos = scene.panoramas
    ref = panos[pano_index]
    c = np.asarray(ref.T_world_cam, dtype=np.float64)[:3, 3]
    cand = [i for i, p in enumerate(panos) if i != pano_index and p.room == ref.room]
    if not cand:
        where = f"room {ref.room!r}" if ref.room is not None else "the scene (panoramas without a room)"
        raise ValueError(
            f"panorama {ref.id!r}: no source view: it is the only panorama of {where} in scene {scene.name!r}; "
            "multi-view reconstruction needs at least one other panorama of the same room"
        )
    dist = {i: float(np.linalg.norm(np.asarray(panos[i].T_world_cam)[:3, 3] - c)) for i in cand}
    cand.sort(key=lambda i: (dist[i], panos[i].id))
    return cand[: int(k)]


def user_pixel_weight(semantic: torch.Tensor | np.ndarray, height: int | None = None) -> torch.Tensor:
    """DESIGN.md's user semantic confidence: ``(h, 2h)`` float32, 1 for ceiling/floor/wall, else 0.

    Args:
        semantic: ``(H, W)`` class ids.
        height: output height ``h`` (nearest-neighbour resize; default ``H``).
    """
    import torch

    from layoutmvs.data.multiview import resize_nearest

    sem = np.asarray(_to_numpy(semantic))
    if sem.ndim != 2:
        raise ValueError(f"semantic: expected shape (H, W), got {sem.shape}")
    if height is not None and int(height) != sem.shape[0]:
        sem = resize_nearest(sem, int(height))
    return torch.from_numpy(np.isin(sem, USER_SEMANTIC_CLASSES).astype(np.float32))


# ----------------------------------------------------------------------------------------------------------
# From an estimate to the output files
# ----------------------------------------------------------------------------------------------------------


def layout_to_json(layout: Layout2D) -> dict[str, Any]:
    """HorizonNet's inference JSON of ``layout`` as a dict (what :func:`~layoutmvs.data.layout_io.write_horizonnet_json`
    writes): ``{"uv": [[u, v], ...]}`` normalised, ceiling then floor per corner, plus ``"occluded"`` when
    some corner is occluded."""
    out: dict[str, Any] = {"uv": []}
    for u, vc, vf in layout.corners:
        uu = float(np.mod(u, layout.width)) / layout.width
        out["uv"].append([uu, float(vc) / layout.height])
        out["uv"].append([uu, float(vf) / layout.height])
    if layout.occluded.any():
        out["occluded"] = [bool(o) for o in layout.occluded]
    return out


def _check_estimate(pano_id: str, est: ViewEstimate, layout: Layout2D) -> None:
    who = f"panorama {pano_id!r}, method {est.method!r}"
    E = 2 + layout.num_corners
    if est.num_elements != E:
        raise ValueError(f"{who}: {est.num_elements} planes for a layout of {E} elements (ceiling, floor, walls)")
    n = est.planes[:, :3]
    norm = np.linalg.norm(n, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-4):
        raise ValueError(f"{who}: plane normals must be unit vectors (norms {np.round(norm, 4).tolist()})")
    if not (np.allclose(n[0], [0, 0, 1], atol=1e-3) and np.allclose(n[1], [0, 0, -1], atol=1e-3)):
        raise ValueError(f"{who}: element 0 must be the ceiling (n = +z) and element 1 the floor (n = -z)")
    d0, d1 = est.planes[0, 3], est.planes[1, 3]
    if not (d0 > 0 and d1 > 0):
        raise ValueError(f"{who}: ceiling and floor distances must be positive, got {d0:.4g} and {d1:.4g} m")


def _jsonable(x: Any) -> Any:
    """``x`` with numpy / torch values made plain Python (non-finite floats -> ``None``)."""
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if x is None or isinstance(x, bool | int | float | str):
        return x
    return repr(x)


def estimate_to_record(
    view: ViewInput,
    estimate: ViewEstimate,
    layout: Layout2D | None = None,
    layout_source: str | None = None,
) -> dict[str, Any]:
    """The ``OUT/<id>.json`` record of a view (DESIGN.md, "Reconstruction output").

    :func:`record_from_estimate` with the view's id, pose, image size and source ids; ``layout``
    defaults to ``view.layout``.
    """
    return record_from_estimate(
        view.pano_id,
        view.T_world_cam,
        (view.height, view.width),
        estimate,
        view.layout if layout is None else layout,
        source_ids=view.source_ids,
        layout_source=layout_source,
    )


def record_from_estimate(
    pano_id: str,
    T_world_cam: Any,
    image_size: tuple[int, int],
    estimate: ViewEstimate,
    layout: Layout2D,
    source_ids: tuple[str, ...] | list[str] = (),
    layout_source: str | None = None,
) -> dict[str, Any]:
    """The ``OUT/<id>.json`` record (DESIGN.md, "Reconstruction output") of camera-frame planes.

    Args:
        pano_id: the panorama's id.
        T_world_cam: ``(4, 4)`` pose of the panorama (numpy or torch).
        image_size: ``(H, W)`` of the input panorama.
        estimate: the method's camera-frame planes.
        layout: the 2D layout the planes belong to.
        source_ids: the source panoramas used.
        layout_source: ``"file"`` / ``"network"``, recorded when given.

    Returns:
        A JSON-serialisable dict with ``pano_id``, ``method``, ``camera_height`` (``d_1``), ``floor_z``
        (``cam_z - d_1``), ``ceiling_z`` (``cam_z + d_0``), ``floor_polygon`` (world xy, counter-clockwise,
        the consecutive walls' intersections of :func:`~layoutmvs.layout.lift.metric_layout_from_distances`,
        or, when those do not form a simple polygon around the camera, the 2D layout lifted at ``d_1``),
        ``polygon_source`` (``"walls"`` / ``"layout"``), ``elements`` (one
        ``{"kind", "normal", "distance", "frame": "world", "measured", "confidence"}`` per element in
        element order; world planes ``n_w . X = d_w`` with ``n_w = R n``, ``d_w = d + n_w . t`` -- in the
        world frame ``d_w`` may be <= 0), ``layout`` (HorizonNet JSON, :func:`layout_to_json`),
        ``image_size`` ``[H, W]``, ``T_world_cam``, ``source_ids``, ``method_info`` and ``layout_source``.

    Raises:
        ValueError: planes that do not fit the layout (count, orientation of ceiling / floor, non-positive
            ceiling or floor distance), naming the panorama and the method.
    """
    import torch

    from layoutmvs.geometry.plane import transform_plane
    from layoutmvs.layout.lift import layout_to_room, metric_layout_from_distances

    _check_estimate(pano_id, estimate, layout)
    T = torch.as_tensor(_to_numpy(T_world_cam), dtype=torch.float64)
    planes = estimate.planes
    d0, d1 = float(planes[0, 3]), float(planes[1, 3])
    cam_z = float(T[2, 3])
    try:
        room = metric_layout_from_distances(planes[:, :3], planes[:, 3])
        source = "walls"
    except ValueError:
        try:
            room = layout_to_room(layout, d1)
        except ValueError as e:
            raise ValueError(f"panorama {pano_id!r}: {e}") from None
        source = "layout"
    xyz = np.concatenate([room.polygon_xy, np.full((len(room.polygon_xy), 1), -d1)], axis=1)
    Tn = T.numpy()
    world_xy = (xyz @ Tn[:3, :3].T + Tn[:3, 3])[:, :2]
    normals = torch.as_tensor(planes[None, :, :3])
    normals = normals / torch.linalg.vector_norm(normals, dim=-1, keepdim=True)
    n_w, d_w = transform_plane(normals, torch.as_tensor(planes[None, :, 3]), T[None])
    elements = []
    for e in range(estimate.num_elements):
        elements.append(
            {
                "kind": ELEMENT_KINDS[e] if e < 2 else "wall",
                "normal": [float(c) for c in n_w[0, e]],
                "distance": float(d_w[0, e]),
                "frame": "world",
                "measured": bool(estimate.measured[e]),
                "confidence": float(estimate.confidence[e]),
            }
        )
    record: dict[str, Any] = {
        "pano_id": pano_id,
        "method": estimate.method,
        "camera_height": d1,
        "floor_z": cam_z - d1,
        "ceiling_z": cam_z + d0,
        "floor_polygon": [[float(x), float(y)] for x, y in world_xy],
        "polygon_source": source,
        "elements": elements,
        "layout": layout_to_json(layout),
        "image_size": [int(image_size[0]), int(image_size[1])],
        "T_world_cam": [[float(c) for c in row] for row in Tn],
        "source_ids": list(source_ids),
        "method_info": _jsonable(estimate.info),
    }
    if layout_source is not None:
        record["layout_source"] = layout_source
    return record


def estimate_layout_range(estimate: ViewEstimate, layout: Layout2D, height: int | None = None) -> torch.Tensor:
    """Layout range ``(H, W)`` float64 (m) of the estimate's camera-frame planes, 0 where unknown.

    Each pixel takes the plane of its element in the 2D layout's element index map
    (:func:`~layoutmvs.layout.lift.layout_maps` at ``height x 2 height``, default the layout's size),
    and its range is :func:`~layoutmvs.layout.lift.range_from_planes`.
    """
    import torch

    from layoutmvs.layout.lift import layout_maps, range_from_planes

    lay = layout if height is None or int(height) == layout.height else layout.resized(int(height))
    _, index = layout_maps(lay, 1.0, dtype=torch.float64)
    return range_from_planes(torch.as_tensor(estimate.planes, dtype=torch.float64), index)


def range_to_mm(rng: torch.Tensor | np.ndarray) -> np.ndarray:
    """``(H, W)`` range (m) -> uint16 millimetres: rounded, clipped to 65535, 0 where ``<= 0`` or not finite."""
    d = np.asarray(_to_numpy(rng), dtype=np.float64)
    good = np.isfinite(d) & (d > 0)
    mm = np.where(good, np.clip(np.rint(np.where(good, d, 0.0) * 1000.0), 0, 65535), 0)
    return mm.astype(np.uint16)


def _write_png16(path: Path, mm: np.ndarray) -> None:
    from PIL import Image

    im = Image.fromarray(np.ascontiguousarray(mm.astype(np.uint16)))
    with open(path, "wb") as f:
        im.save(f, format="PNG", compress_level=_PNG_COMPRESS_LEVEL, optimize=False)


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2, ensure_ascii=True, allow_nan=False) + "\n", encoding="utf-8")


# ----------------------------------------------------------------------------------------------------------
# A whole scene
# ----------------------------------------------------------------------------------------------------------


def _check_out_dir(out: Path, overwrite: bool) -> None:
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise FileExistsError(f"--out {str(out)!r}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise FileExistsError(f"--out {str(out)!r}: exists and is not empty (pass overwrite / --overwrite)")
        if not (out / "summary.json").is_file():
            raise FileExistsError(
                f"--out {str(out)!r}: is not empty and holds no summary.json (not a reconstruction); "
                "refusing to replace it"
            )


def _read_layouts(layouts_dir: Path, scene: Scene) -> dict[str, Layout2D]:
    """Parse every ``*.json`` of ``layouts_dir``; each must name a panorama of ``scene``."""
    from PIL import Image

    from layoutmvs.data.layout_io import read_horizonnet_json
    from layoutmvs.layout.lift import layout_to_room

    if not layouts_dir.is_dir():
        raise FileNotFoundError(f"--layouts {str(layouts_dir)!r}: no such folder")
    by_id = {p.id: p for p in scene.panoramas}
    out: dict[str, Layout2D] = {}
    for path in sorted(layouts_dir.iterdir()):
        if path.suffix.lower() != ".json" or not path.is_file():
            continue
        pid = path.stem
        if pid not in by_id:
            raise ValueError(
                f"{path}: layout file for an unknown panorama {pid!r}; scene {scene.name!r} has "
                f"{', '.join(sorted(by_id))}"
            )
        pano = by_id[pid]
        with Image.open(pano.image_path) as im:  # the header only (read_scene checked the file)
            w, h = im.size
        try:
            layout, _info = read_horizonnet_json(path, h, w, source=str(path))
            layout_to_room(layout, 1.0)
        except ValueError as e:
            msg = str(e)
            raise ValueError(msg if msg.startswith(str(path)) else f"{path}: malformed layout: {msg}") from None
        out[pid] = layout
    return out


def _check_gravity(scene: Scene) -> None:
    from layoutmvs.layout.room_layout import camera_yaw_position

    for p in scene.panoramas:
        try:
            camera_yaw_position(p.T_world_cam, atol=1e-4)
        except ValueError as e:
            raise ValueError(f"panorama {p.id!r}: {e} (layouts need gravity-aligned panoramas)") from None


def _load_rgb_semantic(scene: Scene, root: Path, use_semantic: bool) -> None:
    """Decode each panorama's RGB (and semantic map) only (not depth maps)."""
    from layoutmvs.data.folder import load_panorama

    for p in scene.panoramas:
        files = p.extras.get("files", {})
        p.extras["files"] = {k: v for k, v in files.items() if k == "semantic" and use_semantic}
        try:
            load_panorama(p, root)
        finally:
            p.extras["files"] = files


def _image_tensor(img: np.ndarray, height: int | None = None) -> torch.Tensor:
    import torch

    from layoutmvs.data.multiview import resize_image

    if height is not None and img.shape[0] != height:
        img = resize_image(img, height)
    return torch.tensor(img).permute(2, 0, 1).float().div_(255.0)


def _view_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def _jsonable_options(options: Mapping[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in sorted(options.items()):
        try:
            json.dumps(v, allow_nan=False)
            out[k] = v
        except (TypeError, ValueError):
            out[k] = repr(v)
    return out


def reconstruct_scene(
    scene_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    method: str = "photometric",
    layouts_dir: str | os.PathLike[str] | None = None,
    ckpt: str | os.PathLike[str] | None = None,
    layout_ckpt: str | os.PathLike[str] | None = None,
    sources: int = 3,
    overwrite: bool = False,
    progress: bool = True,
    seed: int = 0,
    use_semantic: bool = True,
    layout_tta: bool = False,
    **method_options: Any,
) -> dict[str, Any]:
    """Reconstruct every panorama of a scene folder and write ``out_dir`` (see the module docstring).

    Everything is checked before any method runs and before anything is written: the method name,
    ``sources``, ``out_dir`` (absent, empty, or -- with ``overwrite`` -- a previous reconstruction
    holding ``summary.json``), the scene folder (:func:`~layoutmvs.data.folder.read_scene`: 2:1
    images, poses, rooms...), gravity-aligned poses, every ``layouts_dir/*.json`` (a known panorama
    id, a parsable and liftable layout), at least one source view per panorama, the images (decoded),
    the method's options and checkpoint (the factory runs) and the layout checkpoint (when needed).

    Args:
        scene_dir: the scene folder.
        out_dir: the output folder (created; replaced only with ``overwrite``).
        method: a registered method (:func:`available_methods`).
        layouts_dir: folder of HorizonNet JSON 2D layouts ``<pano id>.json``; panoramas without one
            get the layout network's prediction.
        ckpt: the method's checkpoint (only for methods with weights).
        layout_ckpt: the layout network's checkpoint (default the shipped ``layout_sp.safetensors``); used for
            panoramas without a layout file and, for methods that need it, the SP room height.
        sources: ``K``, source views per panorama (the nearest of its room; fewer when the room has fewer).
        overwrite: replace an existing reconstruction in ``out_dir``.
        progress: show a progress bar over the panoramas (stderr).
        seed: torch seed; each panorama runs under a seed drawn from ``(seed, panorama index)``.
        use_semantic: give methods the scene's ``semantic/<id>.png`` label maps (``ViewInput.semantic``).
        layout_tta: test-time augmentation of the layout network (:class:`LayoutPredictor`'s ``tta``).
        method_options: passed to the method's factory (e.g. ``height``, ``num_hypotheses``).

    Returns:
        The summary (also ``out_dir/summary.json``): ``method``, ``scene``, ``options``, ``seed``,
        ``sources``, ``ckpt``, ``layout_ckpt``, ``layouts_dir``, ``panoramas`` (per panorama ``id``,
        ``camera_height``, ``floor_z``, ``ceiling_z``, ``source_ids``, ``layout_source``, ``seconds``),
        ``timings`` (``total_s``, ``setup_s``, ``s_per_view``).

    Raises:
        ValueError / FileNotFoundError / FileExistsError: bad input, with a message naming it.
    """
    import torch
    from tqdm.auto import tqdm

    from layoutmvs.data.folder import read_scene, replace_folder, temp_sibling

    t_start = time.perf_counter()
    spec = method_spec(method)
    if int(sources) < 1:
        raise ValueError(f"sources: expected K >= 1, got {sources}")
    root, out = Path(scene_dir), Path(out_dir)
    _check_out_dir(out, overwrite)
    if not root.is_dir():
        raise FileNotFoundError(f"scene folder {str(root)!r}: no such folder")
    if not (root / "scene.json").is_file():
        raise FileNotFoundError(f"scene folder {str(root)!r}: no scene.json")
    scene = read_scene(root, load_images=False)
    if not scene.panoramas:
        raise ValueError(f"{root / 'scene.json'}: the scene has no panorama")
    _check_gravity(scene)
    file_layouts = _read_layouts(Path(layouts_dir), scene) if layouts_dir is not None else {}
    src_index = [select_sources(scene, i, sources) for i in range(len(scene.panoramas))]
    _load_rgb_semantic(scene, root, use_semantic)
    need_net = spec.needs_room_height or any(p.id not in file_layouts for p in scene.panoramas)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        fn = make_method(method, ckpt, **method_options)
        predictor = LayoutPredictor(layout_ckpt, tta=layout_tta) if need_net else None
        if spec.needs_room_height and not predictor.has_room_height:  # type: ignore[union-attr]
            raise ValueError(
                f"method {method!r} needs the layout network's room height, but the layout checkpoint "
                f"{str(predictor.path)!r} has no scale head"  # type: ignore[union-attr]
            )
        t_setup = time.perf_counter() - t_start

        out.parent.mkdir(parents=True, exist_ok=True)
        with temp_sibling(out, "tmp") as tmp:
            per_pano: list[dict[str, Any]] = []
            bar = tqdm(scene.panoramas, desc=f"reconstruct ({method})", unit="pano", disable=not progress)
            for i, pano in enumerate(bar):
                t0 = time.perf_counter()
                img = pano.image
                H = img.shape[0]
                image = _image_tensor(img)
                T_ref = torch.as_tensor(pano.T_world_cam, dtype=torch.float64)
                srcs = [scene.panoramas[j] for j in src_index[i]]
                T_src = torch.stack([torch.as_tensor(s.T_world_cam, dtype=torch.float64) for s in srcs])
                T_src_ref = torch.linalg.inv(T_src) @ T_ref
                src_imgs = torch.stack([_image_tensor(s.image, H) for s in srcs])
                room_height, pred_layout = None, None
                if predictor is not None and (spec.needs_room_height or pano.id not in file_layouts):
                    pred_layout, room_height = predictor(img)
                if pano.id in file_layouts:
                    layout, layout_source = file_layouts[pano.id], "file"
                else:
                    layout, layout_source = pred_layout, "network"
                semantic = None
                if use_semantic and pano.semantic is not None:
                    semantic = torch.from_numpy(pano.semantic.astype(np.int64))
                view = ViewInput(
                    pano_id=pano.id,
                    image=image,
                    sources=src_imgs,
                    T_src_ref=T_src_ref,
                    T_world_cam=T_ref,
                    layout=layout,
                    room_height=room_height,
                    semantic=semantic,
                    source_ids=tuple(s.id for s in srcs),
                    T_world_src=T_src,
                    scene_name=scene.name,
                )
                torch.manual_seed(_view_seed(seed, i))
                try:
                    estimate = fn(view)
                except ValueError as e:
                    if repr(pano.id) in str(e):
                        raise
                    raise ValueError(f"panorama {pano.id!r} (method {method!r}): {e}") from e
                if not isinstance(estimate, ViewEstimate):
                    raise TypeError(f"method {method!r} returned {type(estimate).__name__}, not a ViewEstimate")
                record = estimate_to_record(view, estimate, layout, layout_source)
                rng = estimate_layout_range(estimate, layout)
                _write_json(tmp / f"{pano.id}.json", record)
                _write_png16(tmp / f"{pano.id}.layout_depth.png", range_to_mm(rng))
                per_pano.append(
                    {
                        "id": pano.id,
                        "camera_height": record["camera_height"],
                        "floor_z": record["floor_z"],
                        "ceiling_z": record["ceiling_z"],
                        "source_ids": record["source_ids"],
                        "layout_source": layout_source,
                        "seconds": round(time.perf_counter() - t0, 4),
                    }
                )
            bar.close()
            total = time.perf_counter() - t_start
            run_s = sum(p["seconds"] for p in per_pano)
            summary = {
                "method": method,
                "scene": str(root),
                "scene_name": scene.name,
                "options": _jsonable_options(method_options),
                "seed": int(seed),
                "sources": int(sources),
                "use_semantic": bool(use_semantic),
                "layout_tta": bool(layout_tta),
                "ckpt": None if ckpt is None else str(ckpt),
                "layout_ckpt": None if predictor is None else str(predictor.path),
                "layouts_dir": None if layouts_dir is None else str(layouts_dir),
                "panoramas": per_pano,
                "timings": {
                    "total_s": round(total, 4),
                    "setup_s": round(t_setup, 4),
                    "s_per_view": round(run_s / len(per_pano), 4),
                },
            }
            _write_json(tmp / "summary.json", summary)
            _check_out_dir(out, overwrite)  # again: something may have appeared there meanwhile
            replace_folder(tmp, out)
    return summary
