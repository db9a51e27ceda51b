"""Small, self-describing checkpoints of trained systems, shipped with the package; loading them runs no code.

A Lightning checkpoint of ``layoutmvs train`` holds weights and optimiser state, and needs the run's
Hydra config to rebuild the modules. :func:`export_checkpoint` keeps what inference needs: the
resolved ``model`` config (without optimiser and scheduler) and the weights, in one ``.safetensors``
file; :func:`load_checkpoint` rebuilds the system from it alone. The recipes that made the shipped
files are in docs/training.md.

**Format** (``layoutmvs-checkpoint-v2``): a `safetensors <https://github.com/huggingface/safetensors>`_
file. Its tensors are the system's ``state_dict``; its ``__metadata__`` header (string to string) holds

* ``format``: ``"layoutmvs-checkpoint-v2"``;
* ``model``: the JSON of the model config (a dict with ``_target_``, no interpolations);
* ``meta``: the JSON of a dict of free-form provenance (recipe, metrics, ``input_height``, ...).

Reading it parses a length-prefixed JSON header and copies raw tensor bytes: nothing is unpickled.
A malformed file (empty, truncated, random bytes, bad JSON, missing keys, another format string,
tensors of other names, dtypes or shapes than the model's) is a one-line ``ValueError`` naming the file.

**Allowlist**: the model config is given to ``hydra.utils.instantiate``, which calls its ``_target_``
objects. Before anything is instantiated, :func:`check_config` walks the whole config (nested dicts
and lists, ``_partial_`` nodes included) and accepts only ``_target_`` names under ``layoutmvs.``,
``torch.nn.`` and ``torch.optim.`` (``torch.optim.lr_scheduler.`` included) that resolve to a class or
function *defined* in those packages (``layoutmvs.x.os.system`` is refused), and no ``${...}``
interpolation (a resolver such as ``oc.create`` could make new nodes). Anything else is a
``ValueError`` naming the key path and the target. The same check guards a run's config in
:func:`~layoutmvs.systems.layout.load_from_run`. (It bounds *what* may be called, not the arguments:
any class or function of those packages may be named, with the file's arguments.)

**Old pickle checkpoints** (``layoutmvs-checkpoint-v1``, the ``.pt`` files of ``torch.save``) are
recognised by their magic bytes (zip ``PK\\x03\\x04`` or pickle ``\\x80``; a safetensors header length
may start with ``0x80`` too, so a plausible safetensors header wins) and refused unread, with the
command that converts them once: ``layoutmvs convert-checkpoint OLD NEW`` (:func:`convert_checkpoint`,
the only place that unpickles an exported checkpoint, with ``torch.load(weights_only=True)``, on files
you trust).

**Lightning run checkpoints** (``<run>/checkpoints/*.ckpt``, recognised by their suffix) are the user's
own training output, and may be nothing else: they are read (by :func:`export_checkpoint`,
:func:`~layoutmvs.systems.layout.load_from_run`, :func:`load_weights` for ``init_from``, the layout
net's ``layout_init`` and the resume of ``layoutmvs train ckpt_path=...``) only with
``torch.load(weights_only=True)``, which rebuilds tensors and plain data (dicts, lists, strings,
numbers) and refuses any other global; the checkpoints Lightning writes for these systems need no
extra safe globals. A ``.ckpt`` is not a format to exchange: export it with
``layoutmvs export-checkpoint`` and share the ``.safetensors`` file.
"""

from __future__ import annotations

import importlib
import inspect
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import pytorch_lightning as pl
import torch

__all__ = [
    "ALLOWED_TARGET_PREFIXES",
    "FORMAT",
    "PICKLE_FORMAT",
    "SHIPPED_DIR",
    "check_config",
    "convert_checkpoint",
    "export_checkpoint",
    "load_checkpoint",
    "load_weights",
    "read_checkpoint",
    "read_run_state_dict",
    "read_state_dict",
    "shipped_checkpoint",
    "write_checkpoint",
]

FORMAT = "layoutmvs-checkpoint-v2"
PICKLE_FORMAT = "layoutmvs-checkpoint-v1"  # the old torch.save format, read only by convert_checkpoint
SHIPPED_DIR = Path(__file__).resolve().parent.parent / "checkpoints"
# Packages whose classes and functions a checkpoint's config may name as _target_.
ALLOWED_TARGET_PREFIXES = ("layoutmvs", "torch.nn", "torch.optim")

_HEADER_KEYS = ("format", "model", "meta")
_PICKLE_MAGIC = (b"PK\x03\x04", b"\x80")


def shipped_checkpoint(name: str = "layout_sp.safetensors") -> Path:
    """Path of a checkpoint shipped in ``layoutmvs/checkpoints/`` (``FileNotFoundError`` naming it if absent)."""
    path = SHIPPED_DIR / name
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint: no shipped checkpoint {str(path)!r}")
    return path


# ---------------------------------------------------------------------------------------------------
# The allowlist


def _allowed_name(name: str) -> bool:
    return any(name == p or name.startswith(p + ".") for p in ALLOWED_TARGET_PREFIXES)


def _check_target(target: Any, where: str) -> None:
    """Refuse a ``_target_`` outside the allowlist (see the module docstring); imports only allowed modules."""
    allowed = ", ".join(f"{p}.*" for p in ALLOWED_TARGET_PREFIXES)
    refuse = f"{where} {target!r} is not allowed (allowed: {allowed})"
    if not isinstance(target, str) or not all(part.isidentifier() for part in target.split(".")):
        raise ValueError(refuse)
    if not _allowed_name(target):
        raise ValueError(refuse)
    parts = target.split(".")
    # The longest importable module prefix (every prefix of an allowed name is inside the allowlist or
    # is the top-level package itself), then attributes, each of which must live in an allowed package.
    obj: Any = None
    start = 0
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        start = i
        break
    if obj is None:
        raise ValueError(f"{where} {target!r} cannot be imported")
    for part in parts[start:]:
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"{where} {target!r} does not exist") from None
        home = obj.__name__ if inspect.ismodule(obj) else getattr(obj, "__module__", None)
        if not isinstance(home, str) or not _allowed_name(home):
            raise ValueError(f"{refuse}; it resolves to an object of {home!r}")
    if inspect.ismodule(obj) or not (inspect.isclass(obj) or callable(obj)):
        raise ValueError(f"{where} {target!r} is not a class or function")


def check_config(cfg: Any, source: str, path: str = "model") -> None:
    """Check every ``_target_`` of a (nested) config against the allowlist, before anything is built.

    Args:
        cfg: plain containers (dicts, lists, scalars), e.g. ``OmegaConf.to_container(..., resolve=True)``.
        source: what the config came from (a file name), for the messages.
        path: the key path of ``cfg`` itself.

    Raises:
        ValueError: ``"<source>: <key path>._target_ '...' is not allowed ..."`` for the first
            offending target, or an interpolation ``${...}`` in a string.
    """
    if isinstance(cfg, dict):
        for key, value in cfg.items():
            sub = f"{path}.{key}"
            if key == "_target_":
                _check_target(value, f"{source}: {sub}")  # "<source>: model.net._target_ 'x' is not allowed"
            else:
                check_config(value, source, sub)
    elif isinstance(cfg, list | tuple):
        for i, value in enumerate(cfg):
            check_config(value, source, f"{path}[{i}]")
    elif isinstance(cfg, str) and "${" in cfg:
        raise ValueError(f"{source}: {path}: interpolations are not allowed in a checkpoint config, got {cfg!r}")


# ---------------------------------------------------------------------------------------------------
# Reading and writing


def _one_line(exc: BaseException) -> str:
    """A short one-line form of a library's error message (the most telling line of a long one)."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    if not lines:
        return type(exc).__name__
    telling = [line for line in lines if "Unsupported global" in line or "WeightsUnpickler error" in line]
    text = telling[0].split(" Please use")[0] if telling else " ".join(lines)
    return text if len(text) <= 240 else text[:237] + "..."


def _is_pickle(path: Path) -> bool:
    """Whether ``path`` starts like a ``torch.save`` file (zip or pickle) rather than a safetensors file.

    A safetensors file starts with the little-endian length of its JSON header, whose first byte may be
    ``0x80`` too: a plausible header (in the file, starting with ``{``) wins.
    """
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(9)
    if len(head) == 9 and head[8:9] == b"{" and 8 + int.from_bytes(head[:8], "little") <= size:
        return False
    return head.startswith(_PICKLE_MAGIC)


def _pickle_error(path: Path, what: str) -> ValueError:
    new = path.with_suffix(".safetensors")
    msg = (
        f"{what}: {str(path)!r} is an old pickle checkpoint; convert it once with: "
        f"layoutmvs convert-checkpoint {path} {new}"
    )
    if path.suffix == ".ckpt":
        msg += f" (a Lightning run .ckpt: layoutmvs export-checkpoint {path} {new})"
    return ValueError(msg)


def read_checkpoint(
    path: str | Path, what: str = "checkpoint", device: str = "cpu"
) -> tuple[dict[str, Any], dict[str, Any], dict[str, torch.Tensor]]:
    """The model config, meta and weights of a ``layoutmvs-checkpoint-v2`` file, checked; nothing is built.

    Args:
        path: a file written by :func:`export_checkpoint` / :func:`write_checkpoint`.
        what: the name used in the messages (``"checkpoint"``, ``"init_from"``, ...).
        device: where the tensors are read to.

    Returns:
        ``(model_config, meta, state_dict)``; the config has passed :func:`check_config`.

    Raises:
        FileNotFoundError: no such file.
        ValueError: an old pickle checkpoint (with the command that converts it), not a safetensors
            file, or a malformed header (named field); one line, naming the file.
    """
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what}: no file {str(path)!r}")
    name = repr(str(path))
    if _is_pickle(path):
        raise _pickle_error(path, what)
    try:
        with safe_open(str(path), framework="pt", device=device) as f:
            header = f.metadata()
            state = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, RuntimeError, ValueError, TypeError) as exc:
        raise ValueError(f"{what}: {name} is not a valid safetensors file ({_one_line(exc)})") from None
    if not header:
        raise ValueError(f"{what}: {name} has no layoutmvs header (safetensors __metadata__ is empty)")
    missing = [k for k in _HEADER_KEYS if k not in header]
    if missing:
        raise ValueError(f"{what}: {name}: header lacks {', '.join(missing)} (expected keys {list(_HEADER_KEYS)})")
    if header["format"] != FORMAT:
        raise ValueError(f"{what}: {name}: header format is {header['format']!r}, expected {FORMAT!r}")
    parsed: dict[str, Any] = {}
    for key in ("model", "meta"):
        try:
            parsed[key] = json.loads(header[key])
        except json.JSONDecodeError as exc:
            raise ValueError(f"{what}: {name}: header {key!r} is not valid JSON ({exc})") from None
        if not isinstance(parsed[key], dict):
            raise ValueError(f"{what}: {name}: header {key!r} must be a JSON object, got {type(parsed[key]).__name__}")
    model_cfg, meta = parsed["model"], parsed["meta"]
    if not isinstance(model_cfg.get("_target_"), str):
        raise ValueError(f"{what}: {name}: header 'model' has no _target_")
    check_config(model_cfg, f"{what}: {name}")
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
    fd, tmp = tempfile.mkstemp(prefix=out.name + ".", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        save_file(tensors, tmp, metadata=header)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _check_fits(own: dict[str, torch.Tensor], state: dict[str, torch.Tensor], what: str, path: Path) -> None:
    """Raise naming the first 5 missing / unexpected keys and keys of other shapes or dtypes."""
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    common = sorted(set(own) & set(state))
    shapes = [k for k in common if tuple(own[k].shape) != tuple(state[k].shape)]
    dtypes = [f"{k} ({state[k].dtype}, expected {own[k].dtype})" for k in common if own[k].dtype != state[k].dtype]
    if missing or unexpected or shapes or dtypes:
        raise ValueError(
            f"{what}: {str(path)!r} does not fit the model: missing {missing[:5]}, unexpected {unexpected[:5]}, "
            f"other shapes {shapes[:5]}, other dtypes {dtypes[:5]} (first 5 of each)"
        )


def _build(model_cfg: dict[str, Any], state: dict[str, torch.Tensor], path: Path, what: str) -> pl.LightningModule:
    """Instantiate a checked config (without optimizer) and load ``state`` into it, checking that it fits."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    check_config(model_cfg, f"{what}: {str(path)!r}")  # callers have checked; never build unchecked
    try:
        model = instantiate(OmegaConf.create(model_cfg), optimizer=None)
    except Exception as exc:  # a config that does not build (hydra's InstantiationException, TypeError, ...)
        raise ValueError(f"{what}: {str(path)!r}: the model config does not build ({_one_line(exc)})") from exc
    if not isinstance(model, torch.nn.Module):
        raise ValueError(f"{what}: {str(path)!r}: model._target_ builds a {type(model).__name__}, not a module")
    _check_fits(model.state_dict(), state, what, path)
    model.load_state_dict(state)
    return model


def read_run_state_dict(
    path: str | Path, what: str = "checkpoint", map_location: str = "cpu"
) -> dict[str, torch.Tensor]:
    """The ``state_dict`` of a Lightning run ``.ckpt``, read with ``torch.load(weights_only=True)`` only."""
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # UnpicklingError, EOFError, RuntimeError (zip), ...: all mean "not readable"
        raise ValueError(
            f"{what}: {str(path)!r} cannot be read as a Lightning run checkpoint with weights_only=True "
            f"({_one_line(exc)})"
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
    if not path.is_file():
        raise FileNotFoundError(f"{what}: no checkpoint file {str(path)!r}")
    if path.suffix == ".ckpt" and _is_pickle(path):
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

    from layoutmvs.systems.layout import load_from_run

    ckpt = Path(run_checkpoint)
    cfg_path = Path(config) if config is not None else ckpt.resolve().parent.parent / ".hydra" / "config.yaml"
    model = load_from_run(ckpt, cfg_path)
    cfg = OmegaConf.load(cfg_path)
    model_cfg = OmegaConf.to_container(cfg.model, resolve=True)
    for key in ("optimizer", "scheduler"):
        model_cfg.pop(key, None)
    try:
        json.dumps(dict(meta or {}))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"meta: not JSON-serialisable ({exc})") from None
    return write_checkpoint(out, model_cfg, model.state_dict(), meta)


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> pl.LightningModule:
    """Rebuild a system (in eval mode) from a file written by :func:`export_checkpoint`.

    The header is checked (format, JSON, allowlist) before anything is instantiated, and the weights
    against the built model (names, shapes, dtypes); ``model.checkpoint_meta`` is the file's ``meta``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: one line naming the file (see :func:`read_checkpoint`), or weights that do not fit.
    """
    path = Path(path)
    model_cfg, meta, state = read_checkpoint(path, "checkpoint", device=map_location)
    model = _build(model_cfg, state, path, "checkpoint")
    model.checkpoint_meta = meta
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
    _check_fits(model.state_dict(), state, "init_from", path)
    model.load_state_dict(state)
    return model


def convert_checkpoint(old: str | Path, new: str | Path) -> Path:
    """Convert an old pickle checkpoint (``layoutmvs-checkpoint-v1``, ``.pt``) to the safetensors format.

    The only function that unpickles an exported checkpoint: with ``torch.load(weights_only=True)``
    (tensors and plain data only), so use it on files you trust. The config is checked against the
    allowlist and the weights against the model it builds before ``new`` is written.

    Args:
        old: the ``.pt`` file of the old :func:`export_checkpoint`.
        new: the ``.safetensors`` file to write (atomically).

    Returns:
        ``new``.
    """
    old = Path(old)
    if not old.is_file():
        raise FileNotFoundError(f"convert-checkpoint: no file {str(old)!r}")
    name = repr(str(old))
    try:
        payload = torch.load(old, map_location="cpu", weights_only=True)
    except Exception as exc:  # UnpicklingError, EOFError, RuntimeError (zip), ...: all mean "not readable"
        raise ValueError(
            f"convert-checkpoint: {name} cannot be read with weights_only=True ({_one_line(exc)})"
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
    check_config(model_cfg, f"convert-checkpoint: {name}")
    try:
        json.dumps(model_cfg)
        json.dumps(meta)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"convert-checkpoint: {name}: config or meta not JSON-serialisable ({exc})") from None
    _build(model_cfg, state, old, "convert-checkpoint")
    return write_checkpoint(new, model_cfg, state, meta)
