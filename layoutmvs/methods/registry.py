"""The method registry: built-in methods, :func:`register_method`, and third-party entry points.

A method is made by its *factory*, ``factory(options, ckpt) -> Method``, where ``options`` is an
instance of the method's options dataclass (built from ``-o KEY=VALUE`` by
:func:`~layoutmvs.methods.base.parse_options`) and ``ckpt`` the checkpoint path or ``None``. A
factory may be given as a callable or as a ``"module:attribute"`` string imported only when the
method is made, so listing the methods imports nothing heavy::

    register_method("mine", "mypkg.recon:make_mine", options=MineOptions, description="...")
    method = make_method("mine", ckpt=None, height=256)
    estimate = method(view)

**Third-party methods** need no code change here: a package declares an entry point in the group
``layoutmvs.methods`` whose value is a :class:`MethodSpec` (or a callable returning one), e.g. in its
``pyproject.toml``::

    [project.entry-points."layoutmvs.methods"]
    mine = "mypkg.recon:SPEC"

Entry points are read once, on the first look-up; one that fails to load is skipped with a warning.
"""

from __future__ import annotations

import importlib
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .base import FunctionMethod, Method, check_method, parse_options
from .options import LearnedOptions, MonoOptions, MonoSPOptions, MVSNetPFOptions, PhotometricOptions

__all__ = [
    "MethodSpec",
    "NoOptions",
    "ENTRY_POINT_GROUP",
    "register_method",
    "unregister_method",
    "available_methods",
    "method_spec",
    "make_method",
]

#: The ``importlib.metadata`` entry-point group of third-party methods.
ENTRY_POINT_GROUP = "layoutmvs.methods"


@dataclass(frozen=True)
class NoOptions:
    """The options of a method that takes none."""


@dataclass(frozen=True)
class MethodSpec:
    """A registered method.

    Attributes:
        name: the method's name (``--method``).
        factory: ``factory(options, ckpt) -> Method``, or ``"module:attribute"`` naming it.
        options: the options dataclass (default :class:`NoOptions`).
        description: one line for ``--help``.
        needs_sources: the method needs source views (multi-view); ``False`` lets it run on a single
            panorama. The built method declares the same (:class:`~layoutmvs.methods.base.Method`);
            :func:`make_method` checks that they agree, and the pipeline reads the method's.
        needs_room_height: the method reads ``ViewInput.room_height`` (the layout network then runs on
            every panorama, also those with a layout file); checked against the method's like ``needs_sources``.
        uses_checkpoint: the method has weights (``ckpt``); a checkpoint given to one without is an error.
    """

    name: str
    factory: Callable[..., Method] | str
    options: type = field(default=NoOptions)
    description: str = ""
    needs_sources: bool = True
    needs_room_height: bool = False
    uses_checkpoint: bool = False

    def resolve(self) -> Callable[..., Method]:
        """The factory callable (imports a ``"module:attribute"`` factory)."""
        if callable(self.factory):
            return self.factory
        module, _, attr = str(self.factory).partition(":")
        obj: Callable[..., Method] = getattr(importlib.import_module(module), attr)
        if not callable(obj):
            raise TypeError(f"method {self.name!r}: factory {self.factory!r} is not callable")
        return obj


_REGISTRY: dict[str, MethodSpec] = {}
_ENTRY_POINTS_LOADED = False


def _check_name(name: Any) -> None:
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in "-_" for c in name):
        raise ValueError(f"name: expected letters, digits, '-' or '_', got {name!r}")


def register_method(
    name: str,
    factory: Callable[..., Method] | str,
    *,
    options: type = NoOptions,
    description: str = "",
    needs_sources: bool = True,
    needs_room_height: bool = False,
    uses_checkpoint: bool = False,
    replace: bool = False,
) -> MethodSpec:
    """Add a method to the registry (see the module docstring and :class:`MethodSpec`).

    Raises:
        ValueError: a bad name, a taken name without ``replace``, or a factory that is neither
            callable nor a ``"module:attribute"`` string.
    """
    _check_name(name)
    if name in _REGISTRY and not replace:
        raise ValueError(f"name: method {name!r} is already registered (pass replace=True to replace it)")
    if not callable(factory) and not (isinstance(factory, str) and ":" in factory):
        raise ValueError(f"factory: expected a callable or a 'module:attribute' string, got {factory!r}")
    spec = MethodSpec(
        name, factory, options, description, bool(needs_sources), bool(needs_room_height), bool(uses_checkpoint)
    )
    _REGISTRY[name] = spec
    return spec


def unregister_method(name: str) -> None:
    """Remove a method (``KeyError`` naming it when absent)."""
    if name not in _REGISTRY:
        raise KeyError(f"method {name!r} is not registered")
    del _REGISTRY[name]


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _REGISTRY:
            continue
        try:
            obj = ep.load()
            spec = obj if isinstance(obj, MethodSpec) else obj()
            if not isinstance(spec, MethodSpec):
                raise TypeError(f"expected a MethodSpec, got {type(spec).__name__}")
            _check_name(spec.name)
            _REGISTRY.setdefault(spec.name, spec)
        except Exception as e:  # a broken plug-in must not break the tool
            warnings.warn(f"layoutmvs: skipping method entry point {ep.name!r} ({ep.value}): {e}", stacklevel=2)


def available_methods() -> list[str]:
    """Names of the registered methods (built-in, registered and entry points), sorted."""
    _load_entry_points()
    return sorted(_REGISTRY)


def method_spec(name: str) -> MethodSpec:
    """The :class:`MethodSpec` of ``name`` (``ValueError`` listing the choices when unknown)."""
    _load_entry_points()
    if name not in _REGISTRY:
        raise ValueError(f"method: unknown method {name!r}; choose one of {', '.join(available_methods())}")
    return _REGISTRY[name]


def make_method(
    name: str,
    ckpt: str | os.PathLike[str] | None = None,
    *,
    options: Any = None,
    device: str = "cpu",
    **more: Any,
) -> Method:
    """Build the method ``name`` (once per run): options checked, then ``factory(options, ckpt)``, then the
    result checked against :class:`~layoutmvs.methods.base.Method` and the spec's capabilities (a plain
    function is wrapped in :class:`~layoutmvs.methods.base.FunctionMethod`); on a ``device`` other than
    ``"cpu"`` (a torch device: ``"cuda"``, ``"cuda:1"``; ``pipeline.config.resolve_device`` turns ``auto`` into
    one) the method's ``to_device(device)``.

    Raises:
        ValueError: an unknown method, an unknown option or a bad value (naming it), a checkpoint for a
            method without weights, a device for a method without ``to_device``; whatever the factory raises
            for bad input.
    """
    options = {**dict(options or {}), **more}
    spec = method_spec(name)
    if ckpt is not None and not spec.uses_checkpoint:
        raise ValueError(f"method {name!r} has no learned weights; do not pass a checkpoint (got {str(ckpt)!r})")
    opts = parse_options(spec.options, options, name)
    method = spec.resolve()(opts, ckpt)
    if not callable(method):
        raise TypeError(f"method {name!r}: the factory returned {type(method).__name__}, not a callable")
    if not isinstance(method, Method) and not hasattr(method, "needs_sources"):
        # a plain function (a third-party factory): it runs at the input's size with the spec's capabilities
        method = FunctionMethod(method, name, spec.needs_sources, spec.needs_room_height)
    method = check_method(method, name)
    if str(device) != "cpu":
        to_device = getattr(method, "to_device", None)
        if not callable(to_device):
            raise ValueError(f"method {name!r} runs on the CPU only (it has no to_device); use --device cpu")
        method = check_method(to_device(str(device)), name)
    for attr in ("needs_sources", "needs_room_height"):
        if getattr(method, attr) != getattr(spec, attr):
            raise TypeError(
                f"method {name!r}: the method declares {attr}={getattr(method, attr)} but was registered with "
                f"{attr}={getattr(spec, attr)}"
            )
    return method


def _register_builtins() -> None:

    register_method(
        "mono",
        "layoutmvs.methods.mono:make_mono",
        options=MonoOptions,
        description="2D layout at a fixed camera height (1.6 m)",
        needs_sources=False,
    )
    register_method(
        "mono-sp",
        "layoutmvs.methods.mono_sp:make_mono_sp",
        options=MonoSPOptions,
        description="2D layout scaled by the layout network's room-height (SP) head",
        needs_sources=False,
        needs_room_height=True,
    )
    register_method(
        "photometric",
        "layoutmvs.methods.photometric:make_photometric",
        options=PhotometricOptions,
        description="training-free layout cost volume on image patches (no learned weights)",
    )

    register_method(
        "learned",
        "layoutmvs.methods.learned:make_learned",
        options=LearnedOptions,
        description="MVLayoutNet: learned layout cost volume, one regressed distance per element (shipped mvlayout)",
        uses_checkpoint=True,
    )
    register_method(
        "mvsnet-pf",
        "layoutmvs.methods.mvsnet_pf:make_mvsnet_pf",
        options=MVSNetPFOptions,
        description="pixel MVSNet (sphere sweep) + fixed-orientation plane fit per element (shipped mvsnet)",
        uses_checkpoint=True,
    )


_register_builtins()
