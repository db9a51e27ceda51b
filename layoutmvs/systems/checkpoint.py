"""Small, self-describing checkpoints of trained systems, shipped with the package; loading them runs no code.

:func:`export_checkpoint` writes what inference needs of a ``layoutmvs train`` run (the resolved ``model``
config and the weights) as one ``.safetensors`` file (format ``layoutmvs-checkpoint-v2``);
:func:`load_checkpoint` rebuilds the system from it alone (or, ``light=True``, the system's light class:
a ``LayoutSystem`` file as the plain ``nn.Module`` :class:`~layoutmvs.systems.layout_model.LayoutModel`,
without importing ``pytorch_lightning``), :func:`load_layout_model` the layout network of a ``LayoutSystem``
file for inference and fine-tuning, :func:`load_from_run` a system from a run's ``.ckpt`` and config,
:func:`convert_checkpoint` converts an old pickle file once. The format, what a file may build
(:mod:`layoutmvs.systems.registry`: :func:`check_config` before anything is built, a config of
``MVLayoutSystem``'s earlier flat shape rewritten first), the bounds checked before anything is allocated
(:data:`MAX_HEADER_BYTES`, :data:`MAX_ELEMENTS`, the plan on the meta device), old pickle checkpoints and
Lightning's ``.ckpt`` (read with ``torch.load(weights_only=True)`` only) are docs/design.md's, section
"Checkpoints: what a file may build". Each refusal is one ``ValueError`` naming the file.

This module never imports ``pytorch_lightning`` itself: a system's module does when the registry builds it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import torch

from layoutmvs.io.atomic import atomic_write
from layoutmvs.io.filekind import check_file
from layoutmvs.io.jsonfile import parse_json_text
from layoutmvs.io.safetensors_prefix import read_prefix

from . import registry
from .registry import check_config, upgrade_config

if TYPE_CHECKING:
    from .layout_model import LayoutModel

__all__ = [
    "load_from_run",
    "FORMAT",
    "MAX_ELEMENTS",
    "MAX_HEADER_BYTES",
    "PICKLE_FORMAT",
    "SHIPPED_DIR",
    "build_system",
    "check_config",
    "convert_checkpoint",
    "export_checkpoint",
    "load_checkpoint",
    "load_layout_model",
    "load_weights",
    "plan_system",
    "read_checkpoint",
    "read_run_state_dict",
    "read_state_dict",
    "shipped_checkpoint",
    "write_checkpoint",
]

FORMAT = "layoutmvs-checkpoint-v2"
PICKLE_FORMAT = "layoutmvs-checkpoint-v1"  # the old torch.save format, read only by convert_checkpoint
SHIPPED_DIR = Path(__file__).resolve().parent.parent / "checkpoints"
#: The largest safetensors header (tensor table + ``__metadata__``) read, in bytes (the shipped: 10 kB).
MAX_HEADER_BYTES = 8 * 2**20
#: The most tensor elements a checkpoint (and the model its config builds) may hold (the shipped: 1.5 M).
MAX_ELEMENTS = 200_000_000

_HEADER_KEYS = ("format", "model", "meta")
# safetensors dtype names -> torch dtypes (others never fit a model here and are named as they are)
_DTYPES = {
    "F64": torch.float64,
    "F32": torch.float32,
    "F16": torch.float16,
    "BF16": torch.bfloat16,
    "I64": torch.int64,
    "I32": torch.int32,
    "I16": torch.int16,
    "I8": torch.int8,
    "U8": torch.uint8,
    "BOOL": torch.bool,
}
#: A tensor's (shape, dtype) as the header or a meta-device model declares it.
Spec = tuple[tuple[int, ...], Any]
# Building from a file is for inference: no optimiser or scheduler factories.
_INFERENCE = {"optimizer": None, "scheduler": None}
#: The system :func:`load_layout_model` reads.
LAYOUT_SYSTEM = "layoutmvs.systems.layout.LayoutSystem"


def shipped_checkpoint(name: str = "layout_sp.safetensors") -> Path:
    """Path of a checkpoint shipped in ``layoutmvs/checkpoints/`` (``FileNotFoundError`` naming it if absent)."""
    path = SHIPPED_DIR / name
    check_file(path, "checkpoint", f"checkpoint: no shipped checkpoint {str(path)!r}")
    return path


# ---------------------------------------------------------------------------------------------------
# Planning and building (registry classes only; shapes first, on the meta device)


def _specs(state: Mapping[str, torch.Tensor]) -> dict[str, Spec]:
    return {k: (tuple(v.shape), v.dtype) for k, v in state.items()}


def _elements(specs: Mapping[str, Spec]) -> int:
    return sum(math.prod(shape) for shape, _dtype in specs.values())


def _check_fits(own: Mapping[str, Spec], state: Mapping[str, Spec], what: str, path: Path) -> None:
    """Raise naming the first 5 missing / unexpected keys and keys of other shapes or dtypes."""
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    common = sorted(set(own) & set(state))
    shapes = [k for k in common if own[k][0] != state[k][0]]
    dtypes = [f"{k} ({state[k][1]}, expected {own[k][1]})" for k in common if own[k][1] != state[k][1]]
    if missing or unexpected or shapes or dtypes:
        raise ValueError(
            f"{what}: {str(path)!r} does not fit the model: missing {missing[:5]}, unexpected {unexpected[:5]}, "
            f"other shapes {shapes[:5]}, other dtypes {dtypes[:5]} (first 5 of each)"
        )


def plan_system(model_cfg: dict[str, Any], source: str, inference: bool = True, light: bool = False) -> dict[str, Spec]:
    """The ``state_dict`` names, shapes and dtypes the config builds, found on the meta device (no allocation).

    Args:
        model_cfg: the model config (plain containers); checked against the registry first.
        source: what it came from (``"checkpoint: '<file>'"``), the start of every message.
        inference: build without the optimiser and scheduler factories (as from a checkpoint file).
        light: build the system's light class where the registry has one (the same ``state_dict``; the
            system's training keywords are left out and Lightning is not imported).

    Raises:
        ValueError: the config fails :func:`check_config`, does not build, creates more than
            :data:`~layoutmvs.systems.registry.MAX_BUILD_ELEMENTS` tensor elements while built, or its
            ``state_dict`` holds more than :data:`MAX_ELEMENTS`.
    """
    model = registry.build_on_meta(model_cfg, source, _INFERENCE if inference else None, light=light)
    specs = _specs(model.state_dict())
    n = _elements(specs)
    if n > MAX_ELEMENTS:
        raise ValueError(
            f"{source}: the model config builds {n:,} parameter and buffer elements, more than the bound of "
            f"{MAX_ELEMENTS:,} (refused on the meta device, before anything is allocated)"
        )
    return specs


def build_system(
    model_cfg: dict[str, Any],
    state: Mapping[str, torch.Tensor],
    source: str,
    what: str,
    path: Path,
    inference: bool = True,
    plan: Mapping[str, Spec] | None = None,
    light: bool = False,
) -> torch.nn.Module:
    """Plan the config (:func:`plan_system`), check ``state`` against the plan, then build it for real and load.

    Args:
        model_cfg, source, inference, light: as :func:`plan_system`.
        state: the weights.
        what, path: the name and the file of the weights, for the messages.
        plan: the result of :func:`plan_system` when the caller has it.

    Returns:
        The system (a LightningModule), or with ``light`` its light class where it has one.

    Raises:
        ValueError: see :func:`plan_system`; or weights that do not fit (names, shapes, dtypes).
    """
    plan = plan_system(model_cfg, source, inference, light) if plan is None else plan
    _check_fits(plan, _specs(state), what, path)
    try:
        model: torch.nn.Module = registry.build(model_cfg, source, _INFERENCE if inference else None, light=light)
    except Exception as exc:  # a value the classes refuse (ValueError, TypeError, ...): planned, so unlikely
        raise ValueError(f"{source}: the model config does not build ({_library_message(exc)})") from exc
    _check_fits(_specs(model.state_dict()), _specs(state), what, path)
    model.load_state_dict(state)
    return model


# ---------------------------------------------------------------------------------------------------
# Reading and writing


def _library_message(exc: BaseException) -> str:
    """A short one-line form of a library's error message (the most telling line of a long one)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    telling = [line for line in lines if "Unsupported global" in line or "WeightsUnpickler error" in line]
    text = telling[0].split(" Please use")[0] if telling else " ".join(lines)
    return text if len(text) <= 240 else text[:237] + "..."


def _pickle_error(path: Path, what: str) -> ValueError:
    new = path.with_suffix(".safetensors")
    msg = (
        f"{what}: {str(path)!r} is an old pickle checkpoint; convert it once with: "
        f"layoutmvs convert-checkpoint {path} {new}"
    )
    if path.suffix == ".ckpt":
        msg += f" (a Lightning run .ckpt: layoutmvs export-checkpoint {path} {new})"
    return ValueError(msg)


def _read_header(
    path: Path, what: str, expect: str | None = None
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Spec]]:
    """The checked model config, the meta and the tensor table of a file, from its header alone (no data read);
    ``expect``: the system the file must hold (another registry system is refused before the config is checked,
    which would import its module; a target outside the registry is the check's to name)."""
    from safetensors import SafetensorError, safe_open

    name = repr(str(path))
    where = f"{what}: {name}"
    prefix = read_prefix(path)
    if prefix.fits and prefix.header_bytes > MAX_HEADER_BYTES:
        raise ValueError(
            f"{where}: its header is {prefix.header_bytes:,} bytes, more than the bound of {MAX_HEADER_BYTES:,}"
        )
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            header = f.metadata()
            table = {}
            for key in f.keys():
                piece = f.get_slice(key)
                dtype = piece.get_dtype()
                table[key] = (tuple(int(n) for n in piece.get_shape()), _DTYPES.get(dtype, dtype))
    except (SafetensorError, OSError, RuntimeError, ValueError, TypeError) as exc:
        raise ValueError(f"{what}: {name} is not a valid safetensors file ({_library_message(exc)})") from None
    if not header:
        raise ValueError(f"{what}: {name} has no layoutmvs header (safetensors __metadata__ is empty)")
    missing = [k for k in _HEADER_KEYS if k not in header]
    if missing:
        raise ValueError(f"{what}: {name}: header lacks {', '.join(missing)} (expected keys {list(_HEADER_KEYS)})")
    if header["format"] != FORMAT:
        raise ValueError(f"{what}: {name}: header format is {header['format']!r}, expected {FORMAT!r}")
    # finite=False: a NaN in the model config is refused by the registry with its key path; meta is free-form
    model_cfg = parse_json_text(header["model"], f"{where}: header 'model'", expect=dict, finite=False)
    meta = parse_json_text(header["meta"], f"{where}: header 'meta'", expect=dict, finite=False)
    if not isinstance(model_cfg.get("_target_"), str):
        raise ValueError(f"{what}: {name}: header 'model' has no _target_")
    model_cfg = upgrade_config(model_cfg)  # the shipped files hold MVLayoutSystem's earlier flat shape
    target = model_cfg["_target_"]
    if expect is not None and target != expect and target in registry.REGISTRY:
        raise ValueError(f"{where} is not a {expect.rpartition('.')[2]} checkpoint (its model is {target!r})")
    check_config(model_cfg, where)
    n = _elements(table)
    if n > MAX_ELEMENTS:
        raise ValueError(f"{where}: its tensors hold {n:,} elements, more than the bound of {MAX_ELEMENTS:,}")
    return model_cfg, meta, table


def _read(
    path: Path, what: str, device: str, light: bool, expect: str | None = None
) -> tuple[dict[str, Any], dict[str, Any], dict[str, torch.Tensor], dict[str, Spec]]:
    """:func:`read_checkpoint` and the plan of its config (see the module docstring for the order of checks);
    ``light``: planned as the system's light class; ``expect``: the system the file must hold (its target)."""
    from safetensors import SafetensorError, safe_open

    check_file(path, what, f"{what}: no file {str(path)!r}")  # a FIFO or device: refused before it is read
    if read_prefix(path).pickled:
        raise _pickle_error(path, what)
    name = repr(str(path))
    model_cfg, meta, table = _read_header(path, what, expect)
    plan = plan_system(model_cfg, f"{what}: {name}", light=light)
    _check_fits(plan, table, what, path)  # names, shapes and dtypes, before a byte of data is read
    try:
        with safe_open(str(path), framework="pt", device=device) as f:
            state = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, RuntimeError, ValueError, TypeError) as exc:
        raise ValueError(f"{what}: {name} is not a valid safetensors file ({_library_message(exc)})") from None
    return model_cfg, meta, state, plan


def read_checkpoint(
    path: str | Path, what: str = "checkpoint", device: str = "cpu"
) -> tuple[dict[str, Any], dict[str, Any], dict[str, torch.Tensor]]:
    """The model config, meta and weights of a ``layoutmvs-checkpoint-v2`` file, checked; nothing real is built.

    The header is read alone first and checked (format, JSON, the registry, the size bounds), the config
    is built on the meta device (a system with a light class as that class: the same ``state_dict``, and
    no Lightning imported) and its ``state_dict`` compared with the header's tensor table; only then are
    the tensors read.

    Args:
        path: a file written by :func:`export_checkpoint` / :func:`write_checkpoint`.
        what: the name used in the messages (``"checkpoint"``, ``"init_from"``, ...).
        device: where the tensors are read to.

    Returns:
        ``(model_config, meta, state_dict)``; the config has passed :func:`check_config` and its model fits
        the weights.

    Raises:
        FileNotFoundError: no such file.
        ValueError: an old pickle checkpoint (with the command that converts it), not a safetensors
            file, a malformed header (named field), a config outside the registry, sizes over the bounds,
            or tensors that do not fit the config's model; one line, naming the file.
    """
    model_cfg, meta, state, _plan = _read(Path(path), what, device, light=True)
    return model_cfg, meta, state


def write_checkpoint(
    out: str | Path, model_config: dict[str, Any], state_dict: dict[str, torch.Tensor], meta: dict[str, Any] | None
) -> Path:
    """Write a ``layoutmvs-checkpoint-v2`` file atomically (a temporary file beside ``out``, then a rename).

    Args:
        out: the ``.safetensors`` file.
        model_config: the model config (plain containers; checked by :func:`check_config`).
        state_dict: the weights (copied to contiguous CPU tensors).
        meta: JSON-serialisable provenance.

    Returns:
        ``out``.
    """
    from safetensors.torch import save_file

    out = Path(out)
    if out.suffix != ".safetensors":
        raise ValueError(f"checkpoint: {str(out)!r}: expected a file name ending in .safetensors")
    check_config(model_config, f"checkpoint: {str(out)!r}")
    header = {
        "format": FORMAT,
        "model": json.dumps(model_config, sort_keys=True),
        "meta": json.dumps(dict(meta or {}), sort_keys=True),
    }
    tensors = {k: v.detach().cpu().contiguous().clone() for k, v in state_dict.items()}
    out.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(out, lambda tmp: save_file(tensors, str(tmp), metadata=header))


def read_run_state_dict(
    path: str | Path, what: str = "checkpoint", map_location: str = "cpu"
) -> dict[str, torch.Tensor]:
    """The ``state_dict`` of a Lightning run ``.ckpt``, read with ``torch.load(weights_only=True)`` only."""
    check_file(path, what, f"{what}: no file {str(path)!r}")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # UnpicklingError, EOFError, RuntimeError (zip), ...: all mean "not readable"
        raise ValueError(
            f"{what}: {str(path)!r} cannot be read as a Lightning run checkpoint with weights_only=True "
            f"({_library_message(exc)})"
        ) from None
    state = payload.get("state_dict") if isinstance(payload, dict) else None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{what}: {str(path)!r} is not a Lightning run checkpoint (no state_dict of tensors)")
    return state


def read_state_dict(path: str | Path, what: str = "checkpoint") -> dict[str, torch.Tensor]:
    """The weights of an exported checkpoint (``.safetensors``) or of a Lightning run ``.ckpt``.

    A run ``.ckpt`` (by its suffix) is read with ``torch.load(weights_only=True)``; any other pickle file
    is refused unread as an old checkpoint (see :func:`read_checkpoint`).
    """
    path = Path(path)
    check_file(path, what, f"{what}: no checkpoint file {str(path)!r}")
    if path.suffix == ".ckpt" and read_prefix(path).pickled:
        return read_run_state_dict(path, what)
    return read_checkpoint(path, what)[2]


# ---------------------------------------------------------------------------------------------------
# The public entry points


def export_checkpoint(
    run_checkpoint: str | Path, out: str | Path, config: str | Path | None = None, meta: dict[str, Any] | None = None
) -> Path:
    """Write the inference checkpoint of a ``layoutmvs train`` run.

    Args:
        run_checkpoint: the run's ``.ckpt`` (e.g. ``<run>/checkpoints/last.ckpt``), read with
            ``torch.load(weights_only=True)``.
        out: the ``.safetensors`` file to write (atomically).
        config: the run's composed config (default ``<run>/.hydra/config.yaml``).
        meta: free-form, JSON-serialisable provenance stored beside the weights (command, metrics, ...).

    Returns:
        ``out``.
    """
    from omegaconf import OmegaConf

    ckpt = Path(run_checkpoint)
    cfg_path = Path(config) if config is not None else ckpt.resolve().parent.parent / ".hydra" / "config.yaml"
    model = load_from_run(ckpt, cfg_path)
    cfg = OmegaConf.load(cfg_path)
    # a dict (load_from_run built it above); OmegaConf types the container as any node
    model_cfg: dict[str, Any] = upgrade_config(OmegaConf.to_container(cfg.model, resolve=True))
    for key in ("optimizer", "scheduler"):
        model_cfg.pop(key, None)
    try:
        json.dumps(dict(meta or {}))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"meta: not JSON-serialisable ({exc})") from None
    return write_checkpoint(out, model_cfg, model.state_dict(), meta)


def load_checkpoint(path: str | Path, map_location: str = "cpu", light: bool = False) -> torch.nn.Module:
    """Rebuild a system (in eval mode) from a file written by :func:`export_checkpoint`.

    The header is checked (format, JSON, registry, size bounds) and the config's model planned on the
    meta device and compared with the header's tensors (names, shapes, dtypes) before anything is read or
    built (see :func:`read_checkpoint`); ``model.checkpoint_meta`` is the file's ``meta`` and
    ``model.checkpoint_config`` its model config (checked and upgraded, as :func:`read_checkpoint` gives it).

    Args:
        path: the file.
        map_location: where the weights are read to.
        light: build the system's light class where the registry has one (a ``LayoutSystem`` file: a
            :class:`~layoutmvs.systems.layout_model.LayoutModel`, the same weights, Lightning not imported);
            a system without one (``MVLayoutSystem``) is built as it is.

    Raises:
        FileNotFoundError: no such file.
        ValueError: one line naming the file (see :func:`read_checkpoint`), or weights that do not fit.
    """
    return _load(Path(path), "checkpoint", map_location, light)


def load_layout_model(path: str | Path, map_location: str = "cpu", what: str = "checkpoint") -> LayoutModel:
    """The layout network of a ``LayoutSystem`` file, for inference and fine-tuning (in eval mode).

    :func:`load_checkpoint` with ``light=True`` for a file that must hold a
    :class:`~layoutmvs.systems.layout.LayoutSystem`: a
    :class:`~layoutmvs.systems.layout_model.LayoutModel` (a plain ``nn.Module``, the system's ``state_dict``
    keys and forward) without importing ``pytorch_lightning``; ``model.checkpoint_meta`` and
    ``model.checkpoint_config`` are the file's ``meta`` and model config. What it writes back
    (``model.state_dict()`` with the file's config) loads as the system.

    Raises:
        FileNotFoundError: no such file.
        ValueError: as :func:`load_checkpoint`; or a file of another system (named from its header, before
            anything is built).
    """
    return cast("LayoutModel", _load(Path(path), what, map_location, True, LAYOUT_SYSTEM))  # the registry's light class


def _load(path: Path, what: str, map_location: str, light: bool, expect: str | None = None) -> torch.nn.Module:
    model_cfg, meta, state, plan = _read(path, what, map_location, light, expect)
    model = build_system(model_cfg, state, f"{what}: {str(path)!r}", what, path, plan=plan, light=light)
    model.checkpoint_meta = meta  # type: ignore[assignment]  # a plain attribute; nn.Module types them as Tensor | Module
    model.checkpoint_config = model_cfg  # type: ignore[assignment]  # the same: the file's checked model config
    return model.eval()


def load_weights(model: torch.nn.Module, path: str | Path) -> torch.nn.Module:
    """Copy the weights of ``path`` into ``model`` (fine-tuning: new optimizer, new schedule).

    Args:
        model: the freshly built system.
        path: an exported checkpoint (:func:`export_checkpoint`, ``.safetensors``) or a Lightning ``.ckpt``
            of a run (read with ``weights_only=True``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: neither format (an old pickle checkpoint: with the command that converts it), or
            weights that do not fit ``model`` (missing / unexpected keys, other shapes or dtypes, named).
    """
    path = Path(path)
    state = read_state_dict(path, "init_from")
    _check_fits(_specs(model.state_dict()), _specs(state), "init_from", path)
    model.load_state_dict(state)
    return model


def convert_checkpoint(old: str | Path, new: str | Path) -> Path:
    """Convert an old pickle checkpoint (``layoutmvs-checkpoint-v1``, ``.pt``) to the safetensors format.

    The only function that unpickles an exported checkpoint: with ``torch.load(weights_only=True)``
    (tensors and plain data only), so use it on files you trust. The config is checked against the
    registry, its model planned on the meta device (bounds, names, shapes, dtypes against the weights) and
    built, before ``new`` is written.

    Args:
        old: the ``.pt`` file of the old :func:`export_checkpoint`.
        new: the ``.safetensors`` file to write (atomically).

    Returns:
        ``new``.
    """
    old = Path(old)
    check_file(old, "convert-checkpoint", f"convert-checkpoint: no file {str(old)!r}")
    name = repr(str(old))
    try:
        payload = torch.load(old, map_location="cpu", weights_only=True)
    except Exception as exc:  # UnpicklingError, EOFError, RuntimeError (zip), ...: all mean "not readable"
        raise ValueError(
            f"convert-checkpoint: {name} cannot be read with weights_only=True ({_library_message(exc)})"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != PICKLE_FORMAT:
        raise ValueError(f"convert-checkpoint: {name} is not a {PICKLE_FORMAT} file")
    model_cfg, state, meta = payload.get("model"), payload.get("state_dict"), payload.get("meta", {})
    if not isinstance(model_cfg, dict) or not isinstance(model_cfg.get("_target_"), str):
        raise ValueError(f"convert-checkpoint: {name}: 'model' is not a config with a _target_")
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"convert-checkpoint: {name}: 'state_dict' is not a dict of tensors")
    if not isinstance(meta, dict):
        raise ValueError(f"convert-checkpoint: {name}: 'meta' is not a dict")
    model_cfg = upgrade_config(model_cfg)
    check_config(model_cfg, f"convert-checkpoint: {name}")
    try:
        json.dumps(model_cfg)
        json.dumps(meta)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"convert-checkpoint: {name}: config or meta not JSON-serialisable ({exc})") from None
    build_system(model_cfg, state, f"convert-checkpoint: {name}", "convert-checkpoint", old)
    return write_checkpoint(new, model_cfg, state, meta)


def load_from_run(
    checkpoint: str | Path, config: str | Path | None = None, map_location: str = "cpu"
) -> torch.nn.Module:
    """Rebuild a trained system from a checkpoint of ``layoutmvs train`` and the run's composed config.

    Args:
        checkpoint: a ``.ckpt`` file, e.g. ``<run>/checkpoints/last.ckpt``.
        config: the run's config (default ``<run>/.hydra/config.yaml``, two folders above the checkpoint).
        map_location: where to load the weights.

    Returns:
        the system (a LightningModule) built from the config's ``model`` entry with the checkpoint's weights,
        in eval mode.

    The checkpoint is the user's own training output, read with ``torch.load(weights_only=True)``
    (tensors and plain data only). The config's ``model`` entry must pass the registry of
    :mod:`~layoutmvs.systems.registry` (the classes a checkpoint may build, their keywords, plain values)
    and is planned on the meta device (:func:`plan_system`: size bounds)
    before the checkpoint is read; the weights must fit the plan (names, shapes, dtypes) before the model
    is built for real. ``layout_init`` is ignored (the run's weights are loaded over the layout net).

    Raises:
        FileNotFoundError: no checkpoint or config file.
        ValueError: one line naming the config (a class, keyword or value outside the registry, a model
            over the bounds) or the checkpoint (not readable with ``weights_only=True``, weights that do
            not fit).
    """
    from omegaconf import OmegaConf

    ckpt = Path(checkpoint)
    cfg_path = Path(config) if config is not None else ckpt.resolve().parent.parent / ".hydra" / "config.yaml"
    # lazy: imported where it is used: a module-level import would load it (or make a cycle) for every importer
    from layoutmvs.io.filekind import check_file

    check_file(ckpt, "checkpoint", f"checkpoint: no file {str(ckpt)!r}")
    check_file(cfg_path, "config", f"config: no run config {str(cfg_path)!r} (pass config=...)")
    cfg = OmegaConf.load(cfg_path)
    if "model" not in cfg:
        raise ValueError(f"config: {str(cfg_path)!r} has no 'model' entry")
    # a dict for any config that builds (plan_system checks it); OmegaConf types the container as any node
    model_cfg: dict[str, Any] = upgrade_config(
        OmegaConf.to_container(cfg.model, resolve=True)
    )  # a run before the nodes
    source = f"config: {str(cfg_path)!r}"
    plan = plan_system(model_cfg, source, inference=False)  # the registry check, then the meta-device build
    state = read_run_state_dict(ckpt, "checkpoint", map_location=map_location)
    model = build_system(model_cfg, state, source, "checkpoint", ckpt, inference=False, plan=plan)
    return model.eval()
