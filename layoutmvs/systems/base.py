"""The base LightningModule of the project's systems: the common step, logging and optimiser code.

A system implements three things:

* :meth:`BaseSystem.shared_step` ``(batch) -> (outputs, losses, extra)``: the forward pass and the
  losses (``losses["loss"]`` the total), shared by training, validation and test;
* :meth:`BaseSystem.eval_metrics` ``(outputs, batch, extra) -> {name: (value, count)}``: the metrics
  logged in validation and test (``count`` is the number of samples the value averages);
* :meth:`BaseSystem.predict_step` ``(batch, batch_idx) -> outputs``: inference, what
  ``trainer.predict`` and the reconstruction methods call.

A batch is the data module's :class:`~layoutmvs.data.mvs_batch.MVSBatch`, read by attribute (the layout
system's inference also takes bare ``(B, 3, H, W)`` images); :func:`batch_size_of` gives its ``B`` for the logs.

Everything else lives here: ``training_step`` / ``validation_step`` / ``test_step`` log
``<stage>/<name>`` with ``log_dict`` (per step and per epoch in training, per epoch otherwise,
synchronised across ranks with DDP), and ``configure_optimizers`` builds the optimiser and the optional
scheduler from their Hydra factories (``optimizer(params=...)``, ``scheduler(optimizer=...)``) over the
parameters that require gradients.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

import pytorch_lightning as pl
import torch
from torch import nn

from layoutmvs.data.mvs_batch import MVSBatch

__all__ = ["BaseSystem", "OptimizerFactory", "SchedulerFactory", "batch_size_of"]

OptimizerFactory = Callable[..., torch.optim.Optimizer]
SchedulerFactory = Callable[..., Any]
_INTERVALS = ("epoch", "step")


def batch_size_of(batch: MVSBatch) -> int:
    """``B`` of an :class:`~layoutmvs.data.mvs_batch.MVSBatch` (``TypeError`` for anything else)."""
    if not isinstance(batch, MVSBatch):
        raise TypeError(f"expected an MVSBatch, got {type(batch).__name__}")
    return batch.batch_size


class BaseSystem(pl.LightningModule):
    """The common part of :class:`~layoutmvs.systems.layout.LayoutSystem` and
    :class:`~layoutmvs.systems.mvlayout.MVLayoutSystem` (see the module docstring).

    Args:
        optimizer: ``optimizer(params=...) -> Optimizer`` (a Hydra ``_partial_``), or ``None`` for an
            inference-only system.
        scheduler: optional ``scheduler(optimizer=...)``.
        scheduler_interval: ``"epoch"`` or ``"step"``.
        scheduler_monitor: the metric a plateau scheduler watches.
        prog_bar: the names shown in the progress bar.
    """

    def __init__(
        self,
        optimizer: OptimizerFactory | None = None,
        scheduler: SchedulerFactory | None = None,
        scheduler_interval: str = "epoch",
        scheduler_monitor: str | None = "val/loss",
        prog_bar: Iterable[str] = ("loss",),
    ) -> None:
        super().__init__()
        if scheduler_interval not in _INTERVALS:
            raise ValueError(f"scheduler_interval: expected 'epoch' or 'step', got {scheduler_interval!r}")
        self.optimizer_factory = optimizer
        self.scheduler_factory = scheduler
        self.scheduler_interval = scheduler_interval
        self.scheduler_monitor = scheduler_monitor
        self.prog_bar_names = frozenset(prog_bar)

    # ------------------------------------------------------------------ to implement

    def shared_step(self, batch: Any) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor], Any]:
        """``(outputs, losses, extra)`` of a batch; ``losses["loss"]`` is the total."""
        raise NotImplementedError

    def eval_metrics(
        self, out: dict[str, torch.Tensor], batch: Any, extra: Any
    ) -> Mapping[str, tuple[float | torch.Tensor, int]]:
        """Validation / test metrics ``{name: (value, count)}`` (default: none besides the losses)."""
        return {}

    def predict_step(self, batch: Any, batch_idx: int = 0, dataloader_idx: int = 0) -> Any:
        """Inference on a batch (``trainer.predict`` and the reconstruction methods)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ steps

    def log_values(self, stage: str, values: Mapping[str, float | torch.Tensor], batch_size: int) -> None:
        """``log_dict`` of ``<stage>/<name>`` values averaged over ``batch_size`` samples."""
        if not values:
            return
        train = stage == "train"
        as_tensors = {
            f"{stage}/{k}": (v.detach() if isinstance(v, torch.Tensor) else torch.tensor(float(v)))
            for k, v in values.items()
        }
        for bar in (True, False):
            part = {k: v for k, v in as_tensors.items() if (k.split("/", 1)[1] in self.prog_bar_names) == bar}
            if part:
                self.log_dict(part, on_step=train, on_epoch=True, prog_bar=bar, batch_size=batch_size, sync_dist=True)

    def training_step(self, batch: Any, batch_idx: int) -> torch.Tensor:
        """The losses of the batch, logged as ``train/...``; returns the total."""
        _out, losses, _extra = self.shared_step(batch)
        self.log_values("train", losses, batch_size_of(batch))
        return losses["loss"]

    def validation_step(self, batch: Any, batch_idx: int) -> None:
        """Losses and :meth:`eval_metrics`, logged as ``val/...``."""
        self._eval_step("val", batch)

    def test_step(self, batch: Any, batch_idx: int) -> None:
        """As :meth:`validation_step`, logged as ``test/...``."""
        self._eval_step("test", batch)

    def _eval_step(self, stage: str, batch: Any) -> None:
        out, losses, extra = self.shared_step(batch)
        self.log_values(stage, losses, batch_size_of(batch))
        by_count: dict[int, dict[str, float | torch.Tensor]] = {}
        for name, (value, count) in self.eval_metrics(out, batch, extra).items():
            if count > 0:
                by_count.setdefault(int(count), {})[name] = value
        for count, values in sorted(by_count.items()):
            self.log_values(stage, values, count)

    # ------------------------------------------------------------------ optimiser

    def configure_optimizers(self) -> Any:
        """The optimiser over the trainable parameters; with a scheduler factory, Lightning's dict form."""
        if self.optimizer_factory is None:
            raise ValueError("optimizer: no optimizer factory was given (an inference-only system)")
        params: list[nn.Parameter] = [p for p in self.parameters() if p.requires_grad]
        optimizer = self.optimizer_factory(params=params)
        if self.scheduler_factory is None:
            return optimizer
        scheduler: dict[str, Any] = {
            "scheduler": self.scheduler_factory(optimizer=optimizer),
            "interval": self.scheduler_interval,
        }
        if self.scheduler_monitor is not None:
            scheduler["monitor"] = self.scheduler_monitor
        return {"optimizer": optimizer, "lr_scheduler": scheduler}
