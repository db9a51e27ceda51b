"""``layoutmvs adapt``'s report, typed: what :func:`~layoutmvs.pipeline.adapt.adapt_layout` returns and
writes beside the checkpoint (``<name>.adapt.json``, :meth:`AdaptReport.to_json`; docs/design.md,
"Adapted layout checkpoints")."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from layoutmvs.fusion.pseudo_label import LabelStats
    from layoutmvs.systems.layout_finetune import FinetuneHistory, WeightedLoss

    from .adapt import ScenePseudoLabels

__all__ = ["WRITTEN_BY", "AdaptReport", "AdaptRound"]

#: ``meta["written_by"]`` of the checkpoints (and ``"written_by"`` of the reports) adapt writes.
WRITTEN_BY = "layoutmvs adapt"


#: A round's fields only a round that fine-tuned has (in the report).
_TRAINING = ("finetune_s", "loss_before", "loss_after")


@dataclass(frozen=True)
class AdaptRound:
    """One label -> fine-tune round.

    Attributes:
        round: 1, 2, ...
        labelled: views with a pseudo-label.
        agreement: their mean column weight.
        pseudo_labels_s, s_per_view: the labelling's time, in all and per view of the scenes.
        fine_tuned: the round fine-tuned (``False``: its labels agreed no better, and it stopped there).
        finetune_s, loss_before, loss_after: the fine-tuning's time and weighted eq. (1) loss before and
            after (``None`` when it did not fine-tune).
    """

    round: int
    labelled: int
    agreement: float
    pseudo_labels_s: float
    s_per_view: float
    fine_tuned: bool = False
    finetune_s: float | None = None
    loss_before: float | None = None
    loss_after: float | None = None


@dataclass(frozen=True, repr=False)
class AdaptReport:
    """An adapt run: the checkpoint written and how it was made.

    Attributes:
        checkpoint, base_checkpoint: the adapted checkpoint and the network it started from.
        height: the network's input height.
        seed: the run's seed.
        settings: the fine-tuning's and the pseudo-labels' settings as the report records them.
        scenes: per scene folder its :class:`~layoutmvs.pipeline.adapt.ScenePseudoLabels` (views, labelled
            views, failures, skipped views, rooms) of the last round that fine-tuned.
        views: per labelled view :class:`~layoutmvs.fusion.pseudo_label.LabelStats`.
        loss_before, loss_after: the weighted eq. (1) on the pseudo-labels, no augmentation
            (:class:`~layoutmvs.systems.layout_finetune.WeightedLoss`).
        finetune: the last fine-tuning's :class:`~layoutmvs.systems.layout_finetune.FinetuneHistory`
            (the report keeps its ``loss_first`` / ``loss_last``).
        rounds: :class:`AdaptRound` per round run.
        stopped: why the rounds ended.
        timings: ``pseudo_labels_s``, ``finetune_s``, ``s_per_step``, ``s_per_view_and_round``, ``total_s``.
    """

    checkpoint: str
    base_checkpoint: str
    height: int
    seed: int
    settings: Mapping[str, Any]
    scenes: tuple[ScenePseudoLabels, ...]
    views: tuple[LabelStats, ...]
    loss_before: WeightedLoss
    loss_after: WeightedLoss
    finetune: FinetuneHistory
    rounds: tuple[AdaptRound, ...]
    stopped: str
    timings: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "settings", MappingProxyType(dict(self.settings)))
        object.__setattr__(self, "timings", MappingProxyType(dict(self.timings)))

    def to_json(self) -> dict[str, Any]:
        """The report file's record (``<name>.adapt.json``), its fields in the file's order."""
        return {
            "written_by": WRITTEN_BY,
            "checkpoint": self.checkpoint,
            "base_checkpoint": self.base_checkpoint,
            "height": self.height,
            "seed": self.seed,
            "settings": dict(self.settings),
            "scenes": [s.to_json() for s in self.scenes],
            "views": [asdict(v) for v in self.views],
            "loss_before": self.loss_before.to_json(),
            "loss_after": self.loss_after.to_json(),
            "finetune": {"loss_first": self.finetune.loss_first, "loss_last": self.finetune.loss_last},
            "rounds": [{k: v for k, v in asdict(r).items() if r.fine_tuned or k not in _TRAINING} for r in self.rounds],
            "stopped": self.stopped,
            "timings": dict(self.timings),
        }

    def __repr__(self) -> str:
        return (
            f"AdaptReport(checkpoint={self.checkpoint!r}, views={len(self.views)}, loss "
            f"{self.loss_before.loss:.4f} -> {self.loss_after.loss:.4f}, rounds={len(self.rounds)}, "
            f"stopped={self.stopped!r})"
        )
