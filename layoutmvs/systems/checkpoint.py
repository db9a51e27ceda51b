"""Small, self-describing checkpoints of trained systems, shipped with the package.

A Lightning checkpoint of ``layoutmvs train`` holds weights and optimiser state, and needs the run's
Hydra config to rebuild the modules. :func:`export_checkpoint` keeps what inference needs: the
resolved ``model`` config (without optimiser and scheduler) and the weights, in one ``.pt`` file;
:func:`load_checkpoint` rebuilds the system from it alone. The recipe that made the shipped file is
in the README.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import pytorch_lightning as pl
import torch

__all__ = ["FORMAT", "SHIPPED_DIR", "export_checkpoint", "load_checkpoint", "shipped_checkpoint"]

FORMAT = "layoutmvs-checkpoint-v1"
SHIPPED_DIR = Path(__file__).resolve().parent.parent / "checkpoints"


def shipped_checkpoint(name: str = "layout_sp.pt") -> Path:
    """Path of a checkpoint shipped in ``layoutmvs/checkpoints/`` (``FileNotFoundError`` naming it if absent)."""
    path = SHIPPED_DIR / name
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint: no shipped checkpoint {str(path)!r}")
    return path


def export_checkpoint(
    run_checkpoint: str | Path, out: str | Path, config: str | Path | None = None, meta: dict[str, Any] | None = None
) -> Path:
    """Write the inference checkpoint of a ``layoutmvs train`` run.

    Args:
        run_checkpoint: the run's ``.ckpt`` (e.g. ``<run>/checkpoints/last.ckpt``).
        out: the ``.pt`` file to write (atomically).
        config: the run's composed config (default ``<run>/.hydra/config.yaml``).
        meta: free-form provenance stored beside the weights (command, metrics, ...).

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
    payload = {
        "format": FORMAT,
        "model": model_cfg,
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "meta": dict(meta or {}),
    }
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=out.name + ".", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> pl.LightningModule:
    """Rebuild a system (in eval mode) from a file written by :func:`export_checkpoint`."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint: no file {str(path)!r}")
    payload = torch.load(path, map_location=map_location, weights_only=False)  # our own format
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"checkpoint: {str(path)!r} is not a {FORMAT} file")
    cfg = OmegaConf.create(payload["model"])
    model = instantiate(cfg, optimizer=None)
    model.load_state_dict(payload["state_dict"])
    model.checkpoint_meta = payload.get("meta", {})
    return model.eval()


def load_weights(model: torch.nn.Module, path: str | Path) -> torch.nn.Module:
    """Copy the weights of ``path`` into ``model`` (fine-tuning: new optimizer, new schedule).

    Args:
        model: the freshly built system.
        path: an exported checkpoint (:func:`export_checkpoint`) or a Lightning ``.ckpt`` of a run.

    Raises:
        FileNotFoundError: no such file.
        ValueError: neither format, or weights that do not fit ``model`` (missing / unexpected keys or
            other shapes, named).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"init_from: no checkpoint file {str(path)!r}")
    payload = torch.load(path, map_location="cpu", weights_only=False)  # our own files
    if not isinstance(payload, dict) or not isinstance(payload.get("state_dict"), dict):
        raise ValueError(f"init_from: {str(path)!r} is neither an exported checkpoint nor a Lightning .ckpt")
    state = payload["state_dict"]
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if missing or unexpected or shapes:
        raise ValueError(
            f"init_from: {str(path)!r} does not fit the model: missing {missing[:5]}, unexpected {unexpected[:5]}, "
            f"other shapes {shapes[:5]} (first 5 of each)"
        )
    model.load_state_dict(state)
    return model
