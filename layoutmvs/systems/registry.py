"""The classes a checkpoint's model config may build, with the keywords each takes: nothing else is ever called.

A checkpoint file and a training run's ``.hydra/config.yaml`` describe the system to rebuild as a tree of
``{"_target_": "<dotted class name>", <keyword>: <value>, ...}`` nodes; this module is the only code that turns
such a tree into objects, calling only the classes of :data:`REGISTRY` (each an :class:`Entry`: its kind, the
keywords that take nested nodes and which targets, the keywords a file may not set or that name files).
:func:`check_config` checks a tree on plain containers before anything is built (one ``ValueError`` naming
the source, the key path and the target); :func:`build` builds it bottom-up; :func:`build_on_meta` builds it
on PyTorch's ``meta`` device, tallying the elements created (at most :data:`MAX_BUILD_ELEMENTS`);
:func:`upgrade_config` rewrites ``MVLayoutSystem``'s earlier flat shape into its config nodes. The rules
(nodes, plain values, ``layout_init`` never read) are docs/design.md's, section "Checkpoints: what a file
may build".

A system with a light class (:attr:`Entry.light`: ``LayoutSystem`` -> the plain ``nn.Module``
:class:`~layoutmvs.systems.layout_model.LayoutModel`) is checked and, with ``light=True``, built without
importing its own module or ``pytorch_lightning``: its keywords are the light class's and its training
ones (:attr:`Entry.training`, which the light build leaves out). Each class is imported when a config
first names it, never before.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch
from torch.overrides import TorchFunctionMode

__all__ = [
    "MAX_BUILD_ELEMENTS",
    "MAX_CONFIG_DEPTH",
    "REGISTRY",
    "Entry",
    "build",
    "build_on_meta",
    "check_config",
    "keywords",
    "upgrade_config",
]

#: The most tensor elements building one config on the meta device may create (parameters, buffers and
#: the temporaries of ``__init__``; in-place initialisation counts again): 5 x the checkpoint's 200 M bound.
MAX_BUILD_ELEMENTS = 1_000_000_000
#: The deepest nesting of dicts and lists accepted in a model config (the shipped ones need 3).
MAX_CONFIG_DEPTH = 64

_SYSTEMS = ("layoutmvs.systems.layout.LayoutSystem", "layoutmvs.systems.mvlayout.MVLayoutSystem")
_OPTIMIZERS = frozenset({"torch.optim.AdamW", "torch.optim.Adam", "torch.optim.SGD"})
_SCHEDULERS = frozenset(
    {
        "torch.optim.lr_scheduler.CosineAnnealingLR",
        "torch.optim.lr_scheduler.ReduceLROnPlateau",
        "torch.optim.lr_scheduler.StepLR",
        "torch.optim.lr_scheduler.MultiStepLR",
    }
)
_LAYOUT_NET = frozenset({"layoutmvs.models.layout_net.LayoutNet"})
_FACTORIES = {"optimizer": _OPTIMIZERS, "scheduler": _SCHEDULERS}


@dataclass(frozen=True)
class Entry:
    """One class a model config may build.

    Attributes:
        target: the dotted name a ``_target_`` gives (``module.Class``, importable as written).
        kind: ``"system"`` (a LightningModule, the top node), ``"module"`` (an ``nn.Module``),
            ``"config"`` (a frozen dataclass of a system's switches), ``"optimizer"`` or ``"scheduler"``
            (built as ``_partial_`` factories).
        nodes: keyword -> the targets its value may be a node of (``null`` is always accepted).
        refused: ``__init__`` parameters a config may not set (the code supplies them).
        from_file: keywords set to ``None`` when building from a file or a run (they name files to read).
        light: a system's light class (dotted name): a plain ``nn.Module`` (no Lightning in its bases or its
            module's imports) with the system's ``state_dict``, built instead of it for inference
            (:func:`build` with ``light=True``); it takes the system's keywords but ``training``.
        training: the system's keywords its light class does not take (checked as any keyword, then left out
            of a light build).
    """

    target: str
    kind: str
    nodes: Mapping[str, frozenset[str]] = field(default_factory=dict)
    refused: frozenset[str] = frozenset()
    from_file: frozenset[str] = frozenset()
    light: str | None = None
    training: frozenset[str] = frozenset()

    @property
    def partial(self) -> bool:
        """Whether the node is a factory (``_partial_: true``, required)."""
        return self.kind in ("optimizer", "scheduler")


_ENTRIES = (
    Entry(
        "layoutmvs.systems.layout.LayoutSystem",
        "system",
        {"net": _LAYOUT_NET, "scale_head": frozenset({"layoutmvs.models.scale_head.ScaleHead"}), **_FACTORIES},
        light="layoutmvs.systems.layout_model.LayoutModel",
        training=frozenset({"optimizer", "scheduler", "scheduler_interval", "scheduler_monitor"}),
    ),
    Entry(
        "layoutmvs.systems.mvlayout.MVLayoutSystem",
        "system",
        {
            "mvs": frozenset({"layoutmvs.models.mvs.LayoutMVS"}),
            "attention_head": frozenset({"layoutmvs.models.confidence.AttentionHead"}),
            "semantic_head": frozenset({"layoutmvs.models.confidence.SemanticHead"}),
            "semantic_mlp": frozenset({"layoutmvs.models.confidence.SemanticMLP"}),
            "layout_net": _LAYOUT_NET,
            "confidence": frozenset({"layoutmvs.models.confidence.ConfidenceConfig"}),
            "features": frozenset({"layoutmvs.systems.mvlayout.FeatureSourceConfig"}),
            "losses": frozenset({"layoutmvs.systems.mvlayout.MVSLossConfig"}),
            **_FACTORIES,
        },
    ),
    Entry("layoutmvs.models.layout_net.LayoutNet", "module"),
    Entry("layoutmvs.models.scale_head.ScaleHead", "module"),
    Entry("layoutmvs.models.mvs.LayoutMVS", "module", {"feature_net": frozenset({"layoutmvs.models.mvs.FeatureNet"})}),
    Entry("layoutmvs.models.mvs.FeatureNet", "module"),
    Entry("layoutmvs.models.confidence.AttentionHead", "module"),
    Entry("layoutmvs.models.confidence.SemanticHead", "module"),
    Entry("layoutmvs.models.confidence.SemanticMLP", "module"),
    Entry("layoutmvs.models.confidence.ConfidenceConfig", "config"),
    Entry("layoutmvs.systems.mvlayout.FeatureSourceConfig", "config", from_file=frozenset({"layout_init"})),
    Entry("layoutmvs.systems.mvlayout.MVSLossConfig", "config"),
    *(Entry(t, "optimizer", refused=frozenset({"params"})) for t in sorted(_OPTIMIZERS)),
    *(Entry(t, "scheduler", refused=frozenset({"optimizer"})) for t in sorted(_SCHEDULERS)),
)

#: target -> :class:`Entry`: every class a model config may build.
REGISTRY: Mapping[str, Entry] = {e.target: e for e in _ENTRIES}

_NODE_KEYS = ("_target_", "_partial_")
_HYDRA_KEYS = ("_args_", "_recursive_", "_convert_")


# ---------------------------------------------------------------------------------------------------
# The classes (each resolved once, from the fixed list above, when a config first names it)


def _from_lightning(cls: type) -> list[type]:
    """The classes of ``cls.__mro__`` that are pytorch_lightning's (found by their module: nothing is imported)."""
    return [c for c in getattr(cls, "__mro__", ()) if c.__module__.partition(".")[0] == "pytorch_lightning"]


def _fits(cls: type, kind: str) -> bool:
    if kind == "config":
        return dataclasses.is_dataclass(cls)
    if kind == "system":  # a LightningModule: the system's module has imported Lightning (this one never does)
        lightning = sys.modules.get("pytorch_lightning")
        return lightning is not None and issubclass(cls, lightning.LightningModule)
    if kind == "optimizer":
        return issubclass(cls, torch.optim.Optimizer)
    if kind == "scheduler":
        return issubclass(cls, torch.optim.lr_scheduler.LRScheduler | torch.optim.lr_scheduler.ReduceLROnPlateau)
    return issubclass(cls, torch.nn.Module)


def _import_class(name: str) -> Any:
    module, _, attr = name.rpartition(".")
    return getattr(importlib.import_module(module), attr)


def _init_keywords(cls: Any) -> set[str]:
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return {p.name for p in params if p.kind in named}


@functools.cache
def _resolve(target: str) -> tuple[type, frozenset[str]]:
    """A registry name's class and accepted keywords, importing the registry's own module (never a config's)."""
    entry = REGISTRY[target]
    cls = _import_class(target)
    if not (inspect.isclass(cls) and _fits(cls, entry.kind)):  # a registry bug, not a file's
        raise TypeError(f"registry: {target} is not a {entry.kind} class")
    return cls, frozenset(_init_keywords(cls) - entry.refused)


@functools.cache
def _resolve_light(target: str) -> tuple[type, frozenset[str]]:
    """A system's light class (:attr:`Entry.light`) and the system's keywords, read without importing the system."""
    entry = REGISTRY[target]
    assert entry.light is not None, target
    cls = _import_class(entry.light)
    if not (inspect.isclass(cls) and issubclass(cls, torch.nn.Module)) or _from_lightning(cls):  # a registry bug
        raise TypeError(f"registry: {entry.light} (the light class of {target}) is not a plain nn.Module class")
    return cls, frozenset((_init_keywords(cls) | entry.training) - entry.refused)


def keywords(target: str) -> frozenset[str]:
    """The keywords a node of ``target`` (a registry name) may hold, besides ``_target_`` / ``_partial_``.

    Those of a system with a light class are read from it and :attr:`Entry.training` (the system's module is
    not imported; tests/systems/test_checkpoint_registry.py checks that they are the system's own)."""
    if REGISTRY[target].light is not None:
        return _resolve_light(target)[1]
    return _resolve(target)[1]


# ---------------------------------------------------------------------------------------------------
# The earlier flat shape of MVLayoutSystem's config

_MVLAYOUT = "layoutmvs.systems.mvlayout.MVLayoutSystem"
#: MVLayoutSystem's nested config nodes, and the flat keywords that each gathers (the config's before the nodes).
_FLAT_KEYWORDS = {
    "confidence": ("layoutmvs.models.confidence.ConfidenceConfig", ("attention", "semantic", "semantic_source")),
    "features": ("layoutmvs.systems.mvlayout.FeatureSourceConfig", ("feature_source", "freeze_layout", "layout_init")),
    "losses": (
        "layoutmvs.systems.mvlayout.MVSLossConfig",
        ("depth_loss", "depth_weight", "aux_pixel_weight", "semantic_weight", "layout_weight", "corner_weight",
         "unit_noise"),
    ),
}  # fmt: skip


def upgrade_config(cfg: Any) -> Any:
    """A model config of the earlier flat ``MVLayoutSystem`` shape rewritten into its nested config nodes.

    ``{"_target_": MVLayoutSystem, "attention": true, "depth_weight": 1.0, ...}`` (the shipped checkpoints,
    runs before the nodes) becomes ``{..., "confidence": {"_target_": ConfidenceConfig, "attention": true},
    "losses": {"_target_": MVSLossConfig, "depth_weight": 1.0}, ...}``. Any other config is returned as it
    is; so is a flat keyword beside a node that already exists (the check then names it). A new dict:
    ``cfg`` is not changed.
    """
    if not isinstance(cfg, dict) or cfg.get("_target_") != _MVLAYOUT:
        return cfg
    out = dict(cfg)
    for node, (target, names) in _FLAT_KEYWORDS.items():
        present = [k for k in names if k in out]
        if present and node not in out:
            out[node] = {"_target_": target, **{k: out.pop(k) for k in present}}
    return out


# ---------------------------------------------------------------------------------------------------
# The check


def _path_of(path: str, key: Any) -> str:
    return f"{path}.{key}"


def _check_targets(cfg: Any, source: str, path: str, depth: int) -> None:
    """Pass 1: every ``_target_`` anywhere is a registry name; no interpolation; bounded depth."""
    if depth > MAX_CONFIG_DEPTH:
        raise ValueError(f"{source}: {path}: nested deeper than {MAX_CONFIG_DEPTH} levels")
    if isinstance(cfg, dict):
        if "_target_" in cfg:
            target = cfg["_target_"]
            if not isinstance(target, str) or target not in REGISTRY:
                raise ValueError(
                    f"{source}: {path}._target_ {target!r} is not allowed (not a class of the checkpoint "
                    "registry, layoutmvs.systems.registry)"
                )
        for key, value in cfg.items():
            if not isinstance(key, str):
                raise ValueError(f"{source}: {path}: key {key!r} is not a string")
            _check_targets(value, source, _path_of(path, key), depth + 1)
    elif isinstance(cfg, list | tuple):
        for i, value in enumerate(cfg):
            _check_targets(value, source, f"{path}[{i}]", depth + 1)
    elif isinstance(cfg, str) and "${" in cfg:
        raise ValueError(f"{source}: {path}: interpolations are not allowed in a checkpoint config, got {cfg!r}")


def _check_plain(value: Any, source: str, path: str, owner: str) -> None:
    """A keyword value that is not a node: null, bool, finite number, string, or a list of them."""
    if value is None or isinstance(value, bool | int | str):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{source}: {path}: {value!r} is not allowed (a keyword value must be a finite number)")
        return
    if isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _check_plain(item, source, f"{path}[{i}]", owner)
        return
    kind = "a dict (a node without a registry _target_)" if isinstance(value, dict) else f"a {type(value).__name__}"
    raise ValueError(
        f"{source}: {path}: {kind} is not allowed ({owner} takes plain data here: null, bools, numbers, "
        "strings and lists of them)"
    )


def _check_node(cfg: dict[str, Any], source: str, path: str, allowed: frozenset[str] | None) -> None:
    """Pass 2: a node's target fits where it is, its keys are its class's keywords, its values plain or nodes."""
    target = cfg.get("_target_")
    if not isinstance(target, str):
        raise ValueError(f"{source}: {path}: a node needs a _target_ (one of {sorted(allowed or REGISTRY)})")
    entry = REGISTRY[target]
    if allowed is None and entry.kind != "system":
        raise ValueError(
            f"{source}: {path}._target_ {target!r} is not allowed here (the top level builds a system: "
            f"{', '.join(_SYSTEMS)})"
        )
    if allowed is not None and target not in allowed:
        raise ValueError(f"{source}: {path}._target_ {target!r} is not allowed here ({path} takes {sorted(allowed)})")
    accepted = keywords(target)
    partial = cfg.get("_partial_", False)
    if not isinstance(partial, bool):
        raise ValueError(f"{source}: {path}._partial_: expected true or false, got {partial!r}")
    if partial != entry.partial:
        need = "needs _partial_: true (a factory)" if entry.partial else "cannot be _partial_"
        raise ValueError(f"{source}: {path}._partial_ is not allowed: {target!r} {need}")
    for key, value in cfg.items():
        sub = _path_of(path, key)
        if key in _NODE_KEYS:
            continue
        if key in _HYDRA_KEYS:
            raise ValueError(
                f"{source}: {sub} is not allowed (a node holds _target_, _partial_ and keywords of its class; "
                "Hydra's _args_, _recursive_ and _convert_ are refused)"
            )
        if key not in accepted:
            raise ValueError(
                f"{source}: {sub} is not allowed ({target!r} takes no keyword {key!r}; it takes "
                f"{', '.join(sorted(accepted))})"
            )
        if key in entry.nodes:
            if value is None:
                continue
            if not isinstance(value, dict):
                raise ValueError(
                    f"{source}: {sub}: {value!r} is not allowed (a node of {sorted(entry.nodes[key])} or null)"
                )
            _check_node(value, source, sub, entry.nodes[key])
        else:
            _check_plain(value, source, sub, target)


def check_config(cfg: Any, source: str, path: str = "model") -> None:
    """Check a model config against the registry (see the module docstring), before anything is built.

    Args:
        cfg: plain containers (dicts, lists, scalars), e.g. JSON or ``OmegaConf.to_container(..., resolve=True)``.
        source: what the config came from (``"checkpoint: '<file>'"``), the start of every message.
        path: the key path of ``cfg`` itself.

    Raises:
        ValueError: one line, ``"<source>: model.net._target_ 'x' is not allowed (...)"`` for the first
            target outside the registry (at any depth), else the first key, value or node that does not
            fit its place (named by its key path).
    """
    _check_targets(cfg, source, path, 0)
    if not isinstance(cfg, dict):
        raise ValueError(f"{source}: {path}: expected a config with a _target_, got {type(cfg).__name__}")
    _check_node(cfg, source, path, None)


# ---------------------------------------------------------------------------------------------------
# Building


def _build_node(value: Any, from_file: bool) -> Any:
    if isinstance(value, list | tuple):
        return [_build_node(v, from_file) for v in value]
    if not isinstance(value, dict):
        return value
    target = value["_target_"]
    entry = REGISTRY[target]
    cls = _resolve(target)[0]
    kwargs = {k: _build_node(v, from_file) for k, v in value.items() if k not in _NODE_KEYS}
    if from_file:
        kwargs.update(dict.fromkeys(entry.from_file & keywords(target)))
    if entry.partial:
        return functools.partial(cls, **kwargs)
    return cls(**kwargs)


def build(
    cfg: dict[str, Any],
    source: str,
    overrides: Mapping[str, Any] | None = None,
    from_file: bool = True,
    light: bool = False,
) -> Any:
    """Check ``cfg`` (:func:`check_config`) and build it: registry classes only, bottom-up.

    Args:
        cfg: the model config (plain containers).
        source: for the messages.
        overrides: keyword values of the top node that replace the config's (e.g. ``optimizer=None``).
        from_file: set the :attr:`Entry.from_file` keywords (``layout_init``) to ``None``.
        light: build the system's light class (:attr:`Entry.light`) where it has one, without its
            :attr:`Entry.training` keywords (nor importing Lightning); a system without one is built as it is.

    Returns:
        The system (a LightningModule), or with ``light`` its light class (a plain ``nn.Module``).
    """
    check_config(cfg, source)
    top = dict(cfg)
    target = top["_target_"]
    entry = REGISTRY[target]
    for key, value in (overrides or {}).items():
        if key in keywords(target):
            top[key] = value
    light = light and entry.light is not None
    if light:
        top = {k: v for k, v in top.items() if k not in entry.training}
    kwargs = {k: _build_node(v, from_file) for k, v in top.items() if k not in _NODE_KEYS}
    if from_file:
        kwargs.update(dict.fromkeys(entry.from_file & keywords(target) - (entry.training if light else frozenset())))
    cls = _resolve_light(target)[0] if light else _resolve(target)[0]
    return cls(**kwargs)


# Tensor factories sent to the meta device while building on it. Those that copy Python data
# (torch.tensor, as_tensor, asarray, from_numpy) stay real: their size is that of data in the source,
# and __init__ code may read them (float(torch.logit(torch.tensor(p))), which a meta tensor cannot do.
_META_FACTORIES = frozenset(
    {
        torch.empty,
        torch.empty_strided,
        torch.zeros,
        torch.ones,
        torch.full,
        torch.rand,
        torch.randn,
        torch.randint,
        torch.randperm,
        torch.arange,
        torch.linspace,
        torch.logspace,
        torch.eye,
        torch.scalar_tensor,
    }
)
# In-place random fills whose meta-device kernels are PyTorch's Python references, which import
# torch._dynamo (1.3 s) when first run: a meta tensor has no data to fill, so it is returned as it is
# (and counted as the call's output, as the fill's own return would be).
_META_FILLS = frozenset({torch.nn.init.normal_, torch.nn.init.trunc_normal_, torch.Tensor.normal_})


class _TooLarge(Exception):
    pass


class _MetaTally(TorchFunctionMode):
    """Tensor factories on the meta device; the elements of every tensor any torch function returns, tallied."""

    def __init__(self, limit: int) -> None:
        super().__init__()
        self.limit = limit
        self.total = 0

    def _count(self, out: Any) -> None:
        if isinstance(out, torch.Tensor):
            self.total += out.numel()
        elif isinstance(out, list | tuple):
            for item in out:
                self._count(item)
        if self.total > self.limit:
            raise _TooLarge

    def __torch_function__(self, func: Any, types: Any, args: tuple[Any, ...] = (), kwargs: Any = None) -> Any:
        kwargs = dict(kwargs or {})
        if func in _META_FILLS:
            tensor = kwargs.get("tensor", args[0] if args else None)
            if isinstance(tensor, torch.Tensor) and tensor.device.type == "meta":
                self._count(tensor)
                return tensor
        if func in _META_FACTORIES and kwargs.get("device") is None:
            kwargs["device"] = "meta"
        out = func(*args, **kwargs)
        self._count(out)
        return out


def build_on_meta(
    cfg: dict[str, Any],
    source: str,
    overrides: Mapping[str, Any] | None = None,
    from_file: bool = True,
    light: bool = False,
) -> Any:
    """:func:`build` with tensors on the meta device: the model's structure, shapes and dtypes, allocation-free.

    Raises:
        ValueError: ``cfg`` fails :func:`check_config`; building it creates more than
            :data:`MAX_BUILD_ELEMENTS` tensor elements; or its classes refuse the values (one line, named).
    """
    check_config(cfg, source)
    tally = _MetaTally(MAX_BUILD_ELEMENTS)
    try:
        with tally:
            return build(cfg, source, overrides, from_file, light)
    except _TooLarge:
        pass
    except (ValueError, TypeError, RuntimeError, NotImplementedError, OverflowError, IndexError, KeyError) as exc:
        if tally.total <= MAX_BUILD_ELEMENTS:
            text = " ".join(str(exc).split()) or type(exc).__name__
            text = text if len(text) <= 240 else text[:237] + "..."
            raise ValueError(f"{source}: the model config does not build ({text})") from None
    raise ValueError(
        f"{source}: the model config creates more than {MAX_BUILD_ELEMENTS:,} tensor elements while it is built "
        "(refused on the meta device, before anything is allocated)"
    )
