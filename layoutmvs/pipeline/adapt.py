"""Self-training of the layout network on a user's own tour, without labels: the engine of ``layoutmvs adapt``.

After 360-MLC (Solarte et al., 2022) and its ray-casting follow-up: the tour's views check each other.
For every scene folder:

1. **reconstruct**: every view's 2D layout is predicted by the layout network to adapt and made metric by
   the training-free photometric MVS with the floor consensus
   (:func:`~layoutmvs.pipeline.reconstruct.reconstruct_scene`, in a temporary folder; the photometric sweep
   at the labels' height unless ``options`` sets one, :func:`label_options`);
2. **fuse and project**: the views are fused per room (:func:`~layoutmvs.fusion.fuse.fuse_records`, room
   mode, majority vote of the floor polygons) and every view gets a pseudo-label: its boundaries the
   distance-weighted median of the room's views' metric layouts cast into its columns (or, ``label="fused"``,
   the fused room drawn into it), its corners the fused room's, each column weighted by how well the views
   agree there (:mod:`layoutmvs.fusion.pseudo_label` has the formula);
3. **fine-tune** the network a bounded number of steps on those views and labels
   (:func:`~layoutmvs.systems.layout_finetune.finetune_layout`: eq. (1) weighted per column, flips, yaw
   rolls, photometric jitter, an anchor to the network's own outputs), seeded;
4. **write** a checkpoint in the format of ``export-checkpoint``
   (:func:`~layoutmvs.systems.checkpoint.write_checkpoint`: the base checkpoint's model config, the new
   weights, ``meta`` with ``written_by: "layoutmvs adapt"``, the input height and the run's settings), which
   ``reconstruct --layout-ckpt`` and :class:`~layoutmvs.systems.layout_predict.LayoutPredictor` load like
   any other, and a JSON report beside it (``<name>.adapt.json``: per view the pseudo-label's statistics,
   the weighted loss before and after).

``--overwrite`` replaces only a checkpoint (and report) that ``adapt`` wrote
(:func:`~layoutmvs.io.outdir.check_output_file`); the output is never an input (a scene folder, the base
checkpoint). The same inputs and seed give bit-identical weights on the CPU.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import torch

from layoutmvs.fusion.pseudo_label import (
    DEFAULT_ROOM_VOTE,
    DEFAULT_SINGLE_WEIGHT,
    DEFAULT_TAU,
    LABEL_MODES,
    VOTE_MODES,
    PseudoLabel,
    pseudo_labels,
)
from layoutmvs.io.atomic import atomic_write
from layoutmvs.io.lock import output_lock
from layoutmvs.io.outdir import check_output_file
from layoutmvs.methods.options import PhotometricOptions

from .adapt_report import WRITTEN_BY, AdaptReport, AdaptRound

__all__ = [
    "WRITTEN_BY",
    "AdaptConfig",
    "AdaptReport",
    "ScenePseudoLabels",
    "report_path",
    "adapt_layout",
    "label_options",
    "scene_pseudo_labels",
]


def _number(name: str, value: Any, ok: Callable[[float], bool], want: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not (math.isfinite(value) and ok(value)):
        raise ValueError(f"{name}: expected {want}, got {value!r}")
    return float(value)


def _whole(name: str, value: Any, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        raise ValueError(
            f"{name}: expected a whole number >= {lo}" + (f" and <= {hi}" if hi else "") + f", got {value!r}"
        )
    return int(value)


@dataclass(frozen=True)
class AdaptConfig:
    """Every setting of a run of :func:`adapt_layout` (``layoutmvs adapt``, the tour's adapt step, the adapt
    benchmark), checked when built (one ``ValueError`` naming the setting, as ``--<name>``).

    Attributes:
        steps: optimiser steps of the fine-tuning (``>= 0``).
        seed: seed of the reconstruction and of the fine-tuning, ``0 <= seed < 2**32``.
        ckpt: the layout checkpoint to adapt (``None``: the shipped ``layout_sp.safetensors``).
        height: the network's input height, a multiple of 32 (``None``: the checkpoint's ``input_height``,
            else 128); written as the new checkpoint's ``input_height``. The layouts reconstructed in step 1
            are predicted at the base checkpoint's own input height, as ``reconstruct`` does.
        lr, batch_size, anchor_weight, frozen_blocks: :class:`~layoutmvs.systems.layout_finetune.FinetuneConfig`'s.
        tau, single_weight: :func:`~layoutmvs.fusion.pseudo_label.agreement_weight`'s.
        label, distance_weighting, room_vote, votes: :func:`~layoutmvs.fusion.pseudo_label.pseudo_labels`'s
            (``room_vote`` the fusion's; ``votes="own"``: the control without multi-view information).
        method, sources, options: the reconstruction's method (default the training-free ``photometric``),
            source views and method options (stored read-only; :func:`label_options` adds the labels' working
            height to a photometric sweep without one).
        overwrite: replace a checkpoint (and report) that adapt wrote.
        device: where the reconstruction and the fine-tuning run: ``cpu`` (default), ``cuda`` or ``auto``,
            resolved when the config is built (:func:`~layoutmvs.pipeline.config.resolve_device`: a GPU asked
            for and absent is refused before anything is read); the report's ``settings.device`` is the one used.
            The checkpoint is written from the CPU.
        rounds: label -> fine-tune rounds, at most (``steps`` each): round ``r + 1``'s pseudo-labels come
            from round ``r``'s network. It stops early when a round's labels agree (the mean column weight
            of :func:`~layoutmvs.fusion.pseudo_label.agreement_weight`) less than ``min_gain`` more than the
            previous round's, keeping the previous round's network.
        min_gain: see ``rounds``.
    """

    steps: int = 200
    seed: int = 0
    ckpt: str | None = None
    height: int | None = None
    lr: float = 3e-4
    batch_size: int = 4
    anchor_weight: float = 0.5
    frozen_blocks: int = 0
    tau: float = DEFAULT_TAU
    single_weight: float = DEFAULT_SINGLE_WEIGHT
    method: str = "photometric"
    sources: int = 3
    overwrite: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)
    label: str = "median"
    distance_weighting: bool = True
    room_vote: float = DEFAULT_ROOM_VOTE
    votes: str = "room"
    device: str = "cpu"
    rounds: int = 1
    min_gain: float = 0.005

    def __post_init__(self) -> None:
        # lazy: keeps this module free of kornia, matplotlib, pytorch_lightning, scipy, shapely until it is needed
        from .config import resolve_device

        set_ = object.__setattr__
        set_(self, "steps", _whole("--steps", self.steps, 0))
        set_(self, "seed", _whole("--seed", self.seed, 0, 2**32 - 1))
        if self.ckpt is not None:
            text = os.fspath(self.ckpt)
            if not isinstance(text, str) or not text.strip():
                raise ValueError("--ckpt: an empty path; give a checkpoint, or leave it out")
            set_(self, "ckpt", text)
        if self.height is not None and (_whole("--height", self.height, 32) % 32):
            raise ValueError(f"--height: expected a positive multiple of 32 (the network's stride), got {self.height}")
        set_(self, "lr", _number("--lr", self.lr, lambda v: v > 0, "a positive number"))
        set_(self, "batch_size", _whole("--batch-size", self.batch_size, 1))
        set_(self, "anchor_weight", _number("--anchor-weight", self.anchor_weight, lambda v: v >= 0, "a number >= 0"))
        set_(self, "frozen_blocks", _whole("--frozen-blocks", self.frozen_blocks, 0, 5))
        set_(self, "tau", _number("--tau", self.tau, lambda v: v > 0, "a positive number of radians"))
        set_(
            self,
            "single_weight",
            _number("single_weight", self.single_weight, lambda v: 0 <= v <= 1, "a number in [0, 1]"),
        )
        set_(self, "room_vote", _number("room_vote", self.room_vote, lambda v: 0 <= v < 1, "a fraction in [0, 1)"))
        set_(self, "min_gain", _number("--min-gain", self.min_gain, lambda v: True, "a number"))
        set_(self, "rounds", _whole("--rounds", self.rounds, 1))
        set_(self, "sources", _whole("--sources", self.sources, 1, 64))
        if not isinstance(self.method, str) or not self.method:
            raise ValueError(f"--method: expected a method name, got {self.method!r}")
        if self.label not in LABEL_MODES:
            raise ValueError(f"label: expected one of {LABEL_MODES}, got {self.label!r}")
        if self.votes not in VOTE_MODES:
            raise ValueError(f"votes: expected one of {VOTE_MODES}, got {self.votes!r}")
        for name in ("overwrite", "distance_weighting"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        if not isinstance(self.options, Mapping) or not all(isinstance(k, str) for k in self.options):
            raise ValueError(f"--option: expected a mapping of option names to values, got {self.options!r}")
        set_(self, "options", MappingProxyType(dict(self.options)))
        set_(self, "device", resolve_device(self.device))

    @classmethod
    def from_settings(cls, base: AdaptConfig | None = None, **settings: Any) -> AdaptConfig:
        """``base`` (default: the defaults) with ``settings`` changed; an unknown setting is refused, named."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise ValueError(f"adapt: unknown setting(s) {unknown}; known: {', '.join(sorted(known))}")
        return dataclasses.replace(base, **settings) if base is not None else cls(**settings)


def report_path(out: str | os.PathLike[str]) -> Path:
    """The report beside a checkpoint: ``x.safetensors`` -> ``x.adapt.json``."""
    out = Path(out)
    return out.with_name(out.stem + ".adapt.json")


def _is_adapt_checkpoint(path: Path) -> bool:
    # lazy: keeps this module free of kornia, matplotlib, pytorch_lightning, scipy, shapely until it is needed
    from layoutmvs.systems.checkpoint import read_checkpoint

    try:
        _cfg, meta, _state = read_checkpoint(path, "--out")
    except (ValueError, OSError):
        return False
    return meta.get("written_by") == WRITTEN_BY


def _is_adapt_report(path: Path) -> bool:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(data, dict) and data.get("written_by") == WRITTEN_BY


def _check_scene_dir(path: Path) -> None:
    if not path.is_dir():
        raise FileNotFoundError(f"scene folder {str(path)!r}: no such folder")
    if not (path / "scene.json").is_file():
        raise FileNotFoundError(f"scene folder {str(path)!r}: no scene.json")


def _images(scene_dir: Path, ids: Sequence[str], height: int) -> torch.Tensor:
    """``(len(ids), 3, height, 2 height)`` float32 in ``[0, 1]``: the panoramas resized as the predictor does."""
    # lazy: keeps this module free of kornia, matplotlib, pytorch_lightning, scipy, shapely until it is needed
    from layoutmvs.formats.folder import load_panorama, read_scene
    from layoutmvs.io.resize import resize_image

    scene = read_scene(scene_dir, load_images=False)
    by_id = {p.id: p for p in scene.panoramas}
    out = []
    for pid in ids:
        pano = by_id[pid]
        files = pano.files
        pano.files = {}  # the image only
        try:
            load_panorama(pano, scene_dir)
        finally:
            pano.files = files
        assert pano.image is not None  # load_panorama read it
        small = resize_image(pano.image, height)
        pano.image = None
        out.append(torch.from_numpy(small).permute(2, 0, 1).float().div_(255.0))
    return torch.stack(out)


@dataclass(frozen=True, eq=False)
class ScenePseudoLabels:
    """One scene's pseudo-labels (steps 1-2 of the module docstring) and what became of its views.

    Attributes:
        scene: the scene folder.
        labels: the labelled views' :class:`~layoutmvs.fusion.pseudo_label.PseudoLabel`.
        views: the scene's panoramas (reconstructed or failed).
        failed: the reconstruction's failures (``summary.failed``: ``{"id", "error"}``).
        skipped: views without a label, with the reason.
        rooms: the fused rooms' ``{"id", "views"}``.
    """

    scene: str
    labels: tuple[PseudoLabel, ...]
    views: int
    failed: tuple[Mapping[str, Any], ...] = ()
    skipped: tuple[Any, ...] = ()
    rooms: tuple[Mapping[str, Any], ...] = ()

    @property
    def labelled(self) -> int:
        """How many views got a label."""
        return len(self.labels)

    def to_json(self) -> dict[str, Any]:
        """The report's entry: ``scene``, ``views``, ``failed``, ``skipped``, ``rooms``, ``labelled``."""
        return {
            "scene": self.scene,
            "views": self.views,
            "failed": list(self.failed),
            "skipped": list(self.skipped),
            "rooms": list(self.rooms),
            "labelled": self.labelled,
        }


def label_options(method: str, options: Mapping[str, Any], height: int) -> dict[str, Any]:
    """The labelling reconstruction's method options: ``options``, and for ``photometric`` without a ``height``
    option the working height of the labels themselves, ``min(height, the method's default 256)``.

    The labels are cast at the network's input height (``height x 2 height``, 128 rows for the shipped
    network: 0.025 rad a row, half of :data:`~layoutmvs.fusion.pseudo_label.DEFAULT_TAU`); the metric
    distances of a 128-row sweep move them by far less than a row, and the sweep costs about a quarter of a
    256-row one (docs/benchmarks.md, issue 34). ``-o height=N`` still sets the labelling pass's height (and
    the reconstruction's)."""
    out = dict(options)
    if method == "photometric" and "height" not in out:
        out["height"] = min(int(height), int(PhotometricOptions.height))
    return out


def scene_pseudo_labels(
    scene_dir: str | os.PathLike[str],
    layout_ckpt: str | os.PathLike[str] | None,
    height: int,
    work_dir: str | os.PathLike[str],
    config: AdaptConfig | None = None,
    **settings: Any,
) -> ScenePseudoLabels:
    """Steps 1-2 of the module docstring for one scene folder.

    Args:
        scene_dir: the scene folder.
        layout_ckpt: the layout network whose predictions are reconstructed.
        height: the network's input height (labels at ``height x 2 height``).
        work_dir: an empty or absent folder for the reconstruction (e.g. inside a temporary folder).
        config, settings: the :class:`AdaptConfig` (``settings`` over it, :meth:`AdaptConfig.from_settings`);
            its ``seed``, ``method``, ``sources``, ``options`` and ``device`` are the reconstruction's,
            ``tau``, ``single_weight``, ``label``, ``distance_weighting``, ``room_vote``, ``votes``
            :func:`~layoutmvs.fusion.pseudo_label.pseudo_labels`'s (``room_vote`` the fusion's).
    """
    # lazy: keeps this module free of kornia, matplotlib, pytorch_lightning, scipy, shapely until it is needed
    from .config import ReconstructConfig
    from .reconstruct import reconstruct_scene

    c = AdaptConfig.from_settings(config, **settings) if settings or config is None else config
    root = Path(scene_dir)
    rc = ReconstructConfig(
        method=c.method,
        layout_ckpt=None if layout_ckpt is None else str(layout_ckpt),
        sources=c.sources,
        seed=c.seed,
        options=label_options(c.method, c.options, height),
        device=c.device,
    )
    recon = reconstruct_scene(root, work_dir, rc, progress=False)  # the records it wrote
    out = ScenePseudoLabels(str(root), (), len(recon.views) + len(recon.failed), tuple(recon.summary.failed))
    if not recon.views:
        return out
    labels, fused, skipped = pseudo_labels(
        recon.views,
        height,
        tau=c.tau,
        single_weight=c.single_weight,
        label=c.label,
        distance_weighting=c.distance_weighting,
        fusion={"room_vote": c.room_vote},
        votes=c.votes,
    )
    rooms = tuple({"id": r["id"], "views": r["views"]} for r in fused["rooms"])
    return dataclasses.replace(out, labels=tuple(labels), skipped=tuple(skipped), rooms=rooms)


def _round_labels(
    roots: Sequence[Path],
    ckpt: Path,
    h: int,
    work: Path,
    config: AdaptConfig,
    images: dict[tuple[int, str], torch.Tensor],
    say: Callable[[str], None],
) -> tuple[list[PseudoLabel], list[ScenePseudoLabels], list[torch.Tensor]]:
    """One round's pseudo-labels of every scene with the network ``ckpt``: ``(labels, scenes, images)``.

    ``images``: the panoramas read so far, by ``(scene index, id)`` (every round labels the same panoramas:
    each is read once)."""
    labels: list[PseudoLabel] = []
    scenes: list[ScenePseudoLabels] = []
    stacks: list[torch.Tensor] = []
    work.mkdir(parents=True, exist_ok=True)
    for k, root in enumerate(roots):
        say(f"scene {k + 1}/{len(roots)} {root}: reconstruct ({config.method}), fuse, pseudo-labels")
        got = scene_pseudo_labels(root, ckpt, h, work / f"rec{k}", config)
        scenes.append(got)
        if got.labels:
            missing = [x.pano_id for x in got.labels if (k, x.pano_id) not in images]
            if missing:
                images.update(zip(((k, pid) for pid in missing), _images(root, missing, h), strict=True))
            stacks.append(torch.stack([images[(k, x.pano_id)] for x in got.labels]))
            labels.extend(got.labels)
    return labels, scenes, stacks


def adapt_layout(
    scene_dirs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    config: AdaptConfig | None = None,
    *,
    log: Callable[[str], None] | None = None,
    **settings: Any,
) -> AdaptReport:
    """Self-train the layout network on the scene folders and write the adapted checkpoint ``out``.

    Holds the lock of ``out`` (:mod:`layoutmvs.io.lock`) for the whole run: a second adapt into the same
    checkpoint is refused (one line). ``settings`` are :class:`AdaptConfig` fields, applied over ``config``
    (:meth:`AdaptConfig.from_settings`: an unknown one is refused, named); ``log`` is called with a line
    per stage (e.g. ``print`` to stderr; ``None``: quiet). See :func:`_adapt_layout`.
    """
    if config is not None and not isinstance(config, AdaptConfig):
        raise TypeError(f"config: expected an AdaptConfig, got {type(config).__name__}")
    cfg = AdaptConfig.from_settings(config, **settings) if settings or config is None else config
    with output_lock(out, "--out"):
        return _adapt_layout(scene_dirs, out, cfg, log)


def _adapt_layout(
    scene_dirs: Sequence[str | os.PathLike[str]],
    out: str | os.PathLike[str],
    c: AdaptConfig,
    log: Callable[[str], None] | None = None,
) -> AdaptReport:
    """Self-train the layout network of ``c.ckpt`` on the scene folders and write the adapted checkpoint ``out``.

    Args:
        scene_dirs: one or more scene folders (a user's tour; no labels needed).
        out: the ``.safetensors`` file to write (the report goes to :func:`report_path`).
        c: the settings (:class:`AdaptConfig`).
        log: called with a line per stage; ``None``: quiet.

    Returns:
        :class:`~layoutmvs.pipeline.adapt_report.AdaptReport` (its ``to_json()`` is the report written beside
        the checkpoint): ``checkpoint``, ``base_checkpoint``, ``height``, ``seed``, ``settings``, ``scenes``
        (per scene its views, labelled views, failures, skipped views, rooms), ``views`` (per labelled view
        :meth:`PseudoLabel.stats`), ``loss_before`` / ``loss_after`` (the weighted eq. (1) on the
        pseudo-labels, no augmentation), ``finetune`` (first / last losses of the last round that
        fine-tuned), ``rounds`` (per round ``labelled``, ``agreement``, ``pseudo_labels_s``, ``s_per_view``,
        ``fine_tuned``, ``finetune_s``, ``loss_before`` / ``loss_after``), ``stopped`` (why the rounds ended)
        and ``timings``.

    Raises:
        ValueError / FileNotFoundError / FileExistsError: bad input (named), or no view got a pseudo-label.
    """
    # lazy: keeps this module free of kornia, matplotlib, pytorch_lightning, scipy, shapely until it is needed
    from layoutmvs.systems.checkpoint import load_layout_model, shipped_checkpoint, write_checkpoint
    from layoutmvs.systems.layout_finetune import FinetuneConfig, finetune_layout, weighted_loss

    steps, seed, ckpt, height, overwrite, rounds, min_gain = (
        c.steps, c.seed, c.ckpt, c.height, c.overwrite, c.rounds, c.min_gain
    )  # fmt: skip
    device = c.device  # resolved when the config was built: a GPU asked for and absent was refused then
    say = log or (lambda _line: None)
    t_start = time.perf_counter()
    out = Path(out)
    roots = [Path(s) for s in scene_dirs]
    if not roots:
        raise ValueError("scene folders: give at least one")
    if out.suffix != ".safetensors":
        raise ValueError(f"--out {str(out)!r}: expected a file name ending in .safetensors")
    base = shipped_checkpoint("layout_sp.safetensors") if ckpt is None else Path(ckpt)
    inputs = [*roots, base]
    check_output_file(out, overwrite, _is_adapt_checkpoint, "adapted checkpoint (written by adapt)", inputs)
    report_file = report_path(out)
    check_output_file(report_file, overwrite, _is_adapt_report, "adapt report", inputs, what="report")
    for root in roots:
        _check_scene_dir(root)
    config = FinetuneConfig(
        steps=steps,
        lr=c.lr,
        batch_size=c.batch_size,
        anchor_weight=c.anchor_weight,
        frozen_blocks=c.frozen_blocks,
        seed=seed,
    )
    model = load_layout_model(base, what="--ckpt")  # a LayoutModel: fine-tuned without Lightning
    model_cfg, base_meta = model.checkpoint_config, model.checkpoint_meta  # the file read once
    h = int(height if height is not None else base_meta.get("input_height", 128))
    if h < 32 or h % 32:
        raise ValueError(f"--height: expected a positive multiple of 32 (the network's stride), got {h}")

    with tempfile.TemporaryDirectory(prefix="layoutmvs-adapt-") as tmp:
        current, previous = base, None
        rounds_done: list[AdaptRound] = []
        stopped = f"{rounds} round(s) done" if rounds > 1 else "one round"
        trained = None
        read: dict[tuple[int, str], torch.Tensor] = {}
        for r in range(1, rounds + 1):
            t0 = time.perf_counter()
            labels, scenes, images = _round_labels(
                roots, current, h, Path(tmp) / f"round{r}", c, read, say if r == 1 else (lambda _: None)
            )
            label_s = time.perf_counter() - t0
            if not labels:
                if trained is not None:  # a later round lost every view: keep the last model
                    stopped = f"round {r}: no view got a pseudo-label; kept round {r - 1}"
                    break
                raise ValueError(
                    "adapt: no view got a pseudo-label (every reconstruction failed or no fused room contains its "
                    f"cameras); scenes: {[s.scene for s in scenes]}"
                )
            agreement = float(np.mean([lab.weight.mean() for lab in labels]))
            n_views = sum(s.views for s in scenes)
            entry = AdaptRound(
                r, len(labels), round(agreement, 5), round(label_s, 3), round(label_s / max(n_views, 1), 3)
            )
            say(
                f"round {r}: pseudo-labels of {len(labels)} view(s) in {label_s:.1f} s "
                f"({entry.s_per_view:.2f} s per view), agreement {agreement:.4f}"
            )
            if previous is not None and agreement < previous + float(min_gain):
                rounds_done.append(entry)
                stopped = (
                    f"round {r}: the labels agree {agreement:.4f}, not {min_gain:g} more than round {r - 1}'s "
                    f"{previous:.4f}; kept round {r - 1}'s network"
                )
                say(stopped)
                break
            model = model.to(device)
            x = torch.cat(images).to(device)
            targets = {
                "boundary": torch.from_numpy(np.stack([lab.boundary for lab in labels])).to(device),
                "corner": torch.from_numpy(np.stack([lab.corner for lab in labels]))[:, None].to(device),
                "weight": torch.from_numpy(np.stack([lab.weight for lab in labels])).to(device),
            }
            before = weighted_loss(model, x, targets)
            say(f"fine-tune: {len(labels)} view(s) at {h} x {2 * h}, {config.steps} step(s), lr {config.lr:g}")
            t1 = time.perf_counter()
            round_config = dataclasses.replace(config, seed=(int(seed) + r - 1) % 2**32)
            history = finetune_layout(model, x, targets, round_config)
            train_s = time.perf_counter() - t1
            after = weighted_loss(model, x, targets)
            rounds_done.append(
                dataclasses.replace(
                    entry, fine_tuned=True, finetune_s=round(train_s, 3), loss_before=before.loss, loss_after=after.loss
                )
            )
            trained = (labels, scenes, before, after, history, label_s, train_s)
            previous = agreement
            if r < rounds:  # the next round's labels come from this network
                current = Path(tmp) / f"round{r}.safetensors"
                write_checkpoint(current, model_cfg, model.to("cpu").state_dict(), {**base_meta, "input_height": h})
    assert trained is not None  # round 1 always fine-tunes (or raises)
    labels, scenes, before, after, history, _label_s, train_s = trained
    settings = {
        "steps": config.steps,
        "lr": config.lr,
        "batch_size": config.batch_size,
        "anchor_weight": config.anchor_weight,
        "frozen_blocks": config.frozen_blocks,
        "tau": c.tau,
        "single_weight": c.single_weight,
        "label": c.label,
        "distance_weighting": c.distance_weighting,
        "room_vote": c.room_vote,
        "votes": c.votes,
        "method": c.method,
        "sources": c.sources,
        "options": dict(c.options),
        "label_height": label_options(c.method, c.options, h).get("height"),
        "device": device,
        "rounds": rounds,
        "min_gain": c.min_gain,
    }
    meta = {
        "written_by": WRITTEN_BY,
        "input_height": h,
        "base_checkpoint": str(base),
        "base_meta": base_meta,
        "adapt": {**settings, "seed": int(seed), "scenes": [str(r) for r in roots], "views": len(labels)},
    }
    report = AdaptReport(
        checkpoint=str(out),
        base_checkpoint=str(base),
        height=h,
        seed=int(seed),
        settings=settings,
        scenes=tuple(scenes),
        views=tuple(lab.stats() for lab in labels),
        loss_before=before,
        loss_after=after,
        finetune=history,
        rounds=tuple(rounds_done),
        stopped=stopped,
        timings={
            "pseudo_labels_s": round(sum(e.pseudo_labels_s for e in rounds_done), 3),
            "finetune_s": round(sum(e.finetune_s or 0.0 for e in rounds_done), 3),
            "s_per_step": round(train_s / max(config.steps, 1), 4),
            "s_per_view_and_round": round(statistics.mean(e.s_per_view for e in rounds_done), 3),
            "total_s": round(time.perf_counter() - t_start, 3),
        },
    )
    check_output_file(out, overwrite, _is_adapt_checkpoint, "adapted checkpoint (written by adapt)", inputs)
    check_output_file(report_file, overwrite, _is_adapt_report, "adapt report", inputs, what="report")
    write_checkpoint(out, model_cfg, model.to("cpu").state_dict(), meta)
    _write_report(report_file, report.to_json())
    say(f"wrote {out} and {report_file}")
    return report


def _write_report(path: Path, report: Mapping[str, Any]) -> None:
    """The report as deterministic JSON, atomically (a temporary file beside it, then a rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(report, indent=2, ensure_ascii=True, allow_nan=False) + "\n")
