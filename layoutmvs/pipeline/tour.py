"""A real capture in one call: import -> adapt -> reconstruct -> fuse -> report (``layoutmvs tour``).

:func:`run_tour` takes a folder of panoramas and their poses and writes every step's output under one
*tour folder* ``DIR``::

    DIR/tour.json          the tour's summary (written last, after every step; the resumption record)
    DIR/scene/             import: the scene folder (``layoutmvs import poses``, ``import colmap`` or
                           ``import opensfm``, by what POSES is)
    DIR/adapt/layout.safetensors (+ layout.adapt.json)
                           adapt: the layout network self-trained on this tour (``layoutmvs adapt``)
    DIR/reconstruction/    reconstruct: per-view metric layouts (``layoutmvs reconstruct``)
    DIR/fused/             fuse: the rooms, scene_layout.json / .obj, floor_plan.svg (``layoutmvs fuse``)
    DIR/report/            report: index.html (``layoutmvs report``)

**Resumable, step by step.** Every step has a *fingerprint*: a SHA-256 of its settings and of what it
reads (the pose file's bytes and the panorama folder's listing of names, sizes and modification times;
the previous steps' fingerprints; the layouts folder's listing; the adapted checkpoint's bytes; the method's
default options, :func:`method_defaults`, so that new defaults redo adapt and reconstruct). A step
whose fingerprint equals the one ``tour.json`` recorded and whose output is complete (its manifest lists
files that are all there) is not redone ("up to date"); any other step is redone, and so is every step
after it. Each step writes its output complete or not at all (:mod:`layoutmvs.io.outdir`), and
``tour.json`` is rewritten after every step, so a tour killed at any point resumes at the step it was in.

**When adapt runs.** Self-training needs views that check each other (:mod:`layoutmvs.pipeline.adapt`):
adapt runs when at least ``adapt_min_views`` views each have another view of the same room (the pose
file's ``room`` labels, when every view has one) within ``adapt_max_distance`` metres (in a capture in
camera heights: that distance / :data:`~layoutmvs.geometry.angles.FIXED_CAMERA_HEIGHT`). Otherwise, with
``adapt=False``, or when ``--layouts`` gives every view its 2D layout, it is skipped, and ``tour.json``
says why. A two-photo pair is never adapted (on it adapt was a wash, docs/training.md).

**Where a tour folder may be.** ``DIR`` must be absent, empty, or a tour folder (``tour.json`` written
by ``layoutmvs tour``, holding only the step folders); never an input or inside one. A step folder that
holds files layoutmvs did not write is never replaced (one line naming it).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from layoutmvs.formats.reconstruction_io import read_reconstruction
from layoutmvs.io.filekind import check_file, check_folder
from layoutmvs.io.hashing import file_sha256
from layoutmvs.io.lock import LOCK_NAME, output_lock
from layoutmvs.io.outdir import OutputFolderError, check_inputs, json_written_by, write_output_file

from .config import ReconstructConfig, usable_cores
from .tour_record import (
    FOLDERS,
    STEPS,
    SUMMARY,
    VERSION,
    WRITTEN_BY,
    TourInputs,
    TourResult,
    TourStep,
    check_tour_folder,
    digest,
    listing,
    read_tour,
    step_complete,
)
from .tour_scale import metric_scale, scene_positions

__all__ = [
    "WRITTEN_BY",
    "STEPS",
    "TOUR_FUSION",
    "AdaptDecision",
    "TourConfig",
    "TourResult",
    "TourStep",
    "run_tour",
    "method_defaults",
    "adapt_decision",
    "read_tour",
]

#: The manifest kind of each step's folder (adapt writes two files, not a folder).
_KINDS = {"import": "scene", "reconstruct": "reconstruction", "fuse": "fusion", "report": "report"}
_CKPT = "layout.safetensors"

#: The tour's fusion: every view rendered from its room of the storey plan, walls within 0.3 m fused. On the
#: 50-room benchmark after the room solve (docs/benchmarks.md, "The room solve") it is the best of the
#: settings measured: photometric depth RMSE 0.230 -> 0.223 m, coherency 0.340 -> 0.191 m, 2D IoU 0.797 ->
#: 0.863; ``fuse``'s own defaults (elements, 0.1 m) give 0.243 / 0.357 / 0.797.
TOUR_FUSION = MappingProxyType({"mode": "room", "tol": 0.3})


@dataclass(frozen=True)
class TourConfig:
    """What ``layoutmvs tour`` runs.

    Attributes:
        reconstruct: the reconstruction's config (method, options, layouts, seed, room solve, ...); the tour
            sets its ``layout_ckpt`` (the adapted one, when adapt ran) and ``overwrite``.
        units, name, max_width: the import's (``layoutmvs import poses``; for a COLMAP / OpenSfM model
            ``units`` is ``m`` or ``unknown``, the default).
        camera_height: a COLMAP / OpenSfM model's known camera height (``import colmap --camera-height``).
        adapt: self-train the layout network on the tour when it has enough views that see each other.
        adapt_steps: fine-tuning steps (per round).
        adapt_rounds: adapt's label -> fine-tune rounds at most (``layoutmvs adapt --rounds``).
        adapt_min_views: the fewest views that have a neighbour (same room, within ``adapt_max_distance``).
        adapt_max_distance: metres between two views that see each other.
        fuse_options: ``layoutmvs fuse``'s options (:func:`~layoutmvs.fusion.fuse.fuse_records`); default
            :data:`TOUR_FUSION`.
        report: write the HTML report.
    """

    reconstruct: ReconstructConfig = field(default_factory=ReconstructConfig)
    units: str | None = None
    name: str | None = None
    max_width: int = 8192
    camera_height: float | None = None
    adapt: bool = True
    adapt_steps: int = 200
    adapt_rounds: int = 1
    adapt_min_views: int = 4
    adapt_max_distance: float = 8.0
    fuse_options: Mapping[str, Any] = field(default_factory=lambda: dict(TOUR_FUSION))
    report: bool = True

    def __post_init__(self) -> None:
        for key in ("adapt_steps", "adapt_rounds", "adapt_min_views"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{key.replace('_', '-')}: expected a whole number >= 1, got {v!r}")
        d = self.adapt_max_distance
        if isinstance(d, bool) or not isinstance(d, int | float) or not (math.isfinite(d) and d > 0):
            raise ValueError(f"adapt-max-distance: expected a positive number, got {d!r}")
        # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
        from layoutmvs.fusion.fuse import check_fusion_options

        check_fusion_options(**self.fuse_options)  # before any step runs, as the method's options
        # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
        from layoutmvs.methods.base import parse_options
        from layoutmvs.methods.registry import method_spec

        rc = self.reconstruct
        parse_options(method_spec(rc.method).options, rc.options, rc.method)
        object.__setattr__(self, "fuse_options", MappingProxyType(dict(self.fuse_options)))


@dataclass(frozen=True)
class AdaptDecision:
    """Whether the tour's adapt step runs (:func:`adapt_decision`), and why.

    Attributes:
        run: adapt runs.
        why: the reason, one line (``tour.json``'s ``steps.adapt.decision.why``).
        views: the tour's panoramas.
        with_neighbour: those with another view of the same room within ``adapt_max_distance``.
    """

    run: bool
    why: str
    views: int
    with_neighbour: int

    def to_json(self) -> dict[str, Any]:
        """``tour.json``'s ``decision``: ``{"views", "with_neighbour", "run", "why"}``, in that order."""
        return {"views": self.views, "with_neighbour": self.with_neighbour, "run": self.run, "why": self.why}


def adapt_decision(scene_dir: str | os.PathLike[str], config: TourConfig) -> AdaptDecision:
    """Whether the tour's views check each other enough to self-train on (see the module docstring)."""
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.geometry.angles import FIXED_CAMERA_HEIGHT

    pos, scene = scene_positions(Path(scene_dir))
    units = scene.units
    n = len(pos)
    if not config.adapt:
        return AdaptDecision(False, "--no-adapt", n, 0)
    layouts = config.reconstruct.layouts_dir
    if layouts is not None and all((Path(layouts) / f"{p.id}.json").is_file() for p in scene.panoramas):
        return AdaptDecision(False, "--layouts gives every view its 2D layout (the network is not used)", n, 0)
    limit = config.adapt_max_distance / (FIXED_CAMERA_HEIGHT if units == "camera-heights" else 1.0)
    rooms = np.array([p.room for p in scene.panoramas], dtype=object)
    labelled = all(r is not None for r in rooms)
    d = np.linalg.norm(pos[:, None, :2] - pos[None, :, :2], axis=-1)
    same = rooms[:, None] == rooms[None, :] if labelled else np.ones((n, n), dtype=bool)
    near = (d <= limit) & same & ~np.eye(n, dtype=bool)
    k = int(near.any(axis=1).sum())
    unit = "camera heights" if units == "camera-heights" else "m"
    where = "of the same room " if labelled else ""
    if k < config.adapt_min_views:
        why = (
            f"only {k} of {n} view(s) have another view {where}within {limit:.3g} {unit}; self-training needs "
            f"at least {config.adapt_min_views} views that see each other"
        )
        return AdaptDecision(False, why, n, k)
    why = f"{k} of {n} views have another view {where}within {limit:.3g} {unit} (at least {config.adapt_min_views})"
    return AdaptDecision(True, why, n, k)


class _Tour:
    """One run: the steps' fingerprints, the skip-or-redo rule and ``tour.json``."""

    def __init__(self, out: Path, previous: dict[str, Any] | None, log: Callable[[str], None]) -> None:
        self.out = out
        steps = (previous or {}).get("steps", {})  # as check_tour_json accepted them
        self.previous = {name: TourStep.from_json(entry) for name, entry in steps.items()}
        self.log = log
        self.steps: dict[str, TourStep] = {}
        self.redo = False  # a step was redone: every later one is redone too
        self.ran: list[str] = []  # the steps this run ran (not written: a rerun must leave tour.json as it was)
        # tour.json's other fields as they are written: inputs, then stopped or scene / outputs / exit_code
        self.fields: dict[str, Any] = {}

    def path(self, step: str) -> Path:
        return self.out / FOLDERS[step]

    def up_to_date(self, step: str, fingerprint: str) -> bool:
        old = self.previous.get(step)
        if self.redo or old is None or old.fingerprint != fingerprint:
            return False
        if step == "adapt":  # a checkpoint with the recorded hash, or a skipped step
            ckpt = self.path("adapt") / _CKPT
            return old.status == "skipped" or (
                ckpt.is_file() and old.figures.get("checkpoint_sha256") == file_sha256(ckpt)
            )
        return step_complete(self.path(step), _KINDS[step])

    def keep(self, step: str) -> TourStep:
        entry = self.previous[step]
        self.steps[step] = entry
        what = entry.line if entry.status == "skipped" else str(self.path(step))
        self.log(f"{step}: up to date ({what})")
        return entry

    def done(self, step: str, fingerprint: str, status: str, t0: float, line: str, **figures: Any) -> TourStep:
        self.redo = True
        seconds = round(time.perf_counter() - t0, 3)
        entry = TourStep(status, line, fingerprint, seconds, figures)
        self.ran.append(step)
        self.steps[step] = entry
        self.write()
        self.log(f"{step}: {line} ({seconds:.1f} s)")
        return entry

    def write(self) -> None:
        """``tour.json``: the steps so far and :attr:`fields`."""
        steps = {name: entry.to_json() for name, entry in self.steps.items()}
        record = {"written_by": WRITTEN_BY, "version": VERSION, "steps": steps, **self.fields}
        self.out.mkdir(parents=True, exist_ok=True)
        write_output_file(
            self.out / SUMMARY,
            json.dumps(record, indent=2, sort_keys=True, allow_nan=False) + "\n",
            overwrite=True,
            owned=lambda p: json_written_by(p, WRITTEN_BY),
            kind="tour summary",
            what="tour.json",
        )


def _check_step_folders(out: Path) -> None:
    """Refuse (one line naming the folder) a step folder of ``out`` that holds what layoutmvs did not write."""
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.io.outdir import check_output

    for step, kind in _KINDS.items():
        folder = out / FOLDERS[step]
        if os.path.lexists(folder):  # a link, even a dangling one, is refused (no step writes through a link)
            check_output(folder, kind, True, what=f"the tour's {step} folder")
    adapt = out / FOLDERS["adapt"]
    if os.path.lexists(adapt):
        if adapt.is_symlink() or not adapt.is_dir():
            what = "a symbolic link" if adapt.is_symlink() else "not a folder"
            raise OutputFolderError(f"the tour's adapt folder {str(adapt)!r}: is {what}; refusing to write through it")
        mine = (_CKPT, Path(_CKPT).stem + ".adapt.json")
        stray = sorted(p.name for p in adapt.iterdir() if p.name not in mine and not LOCK_NAME.fullmatch(p.name))
        stray += sorted(p.name for p in adapt.iterdir() if p.name in mine and (p.is_symlink() or not p.is_file()))
        if stray:
            raise OutputFolderError(
                f"the tour's adapt folder {str(adapt)!r}: holds files layoutmvs did not write "
                f"({', '.join(stray[:3])}); refusing to use it"
            )


def _pose_source(panos_dir: Path, poses: Path | None) -> tuple[str, Any]:
    """What POSES is and its fingerprint: ``"scene"`` (a scene folder), ``"colmap"`` (a COLMAP model folder),
    ``"opensfm"`` (a ``reconstruction.json``: a JSON list), ``"poses"`` (a pose file) or ``"register"`` (none)."""
    if poses is None:
        return "register", None
    if poses.is_dir():
        if (poses / "scene.json").is_file():
            return "scene", listing(poses)
        if any((poses / f"cameras.{e}").is_file() and (poses / f"images.{e}").is_file() for e in ("bin", "txt")):
            return "colmap", listing(poses)
        raise FileNotFoundError(
            f"POSES {str(poses)!r}: a folder but neither a scene folder (scene.json) nor a COLMAP model "
            "(cameras.bin / images.bin or cameras.txt / images.txt)"
        )
    check_file(poses, "POSES")  # a FIFO or device is named as what it is, never read
    with open(poses, "rb") as f:
        head = f.read(4096).lstrip()
    return ("opensfm" if head[:1] == b"[" else "poses"), file_sha256(poses, "POSES")


def run_tour(
    panos_dir: str | os.PathLike[str],
    poses: str | os.PathLike[str] | None,
    out: str | os.PathLike[str],
    config: TourConfig | None = None,
    log: Callable[[str], None] | None = None,
    progress: bool = False,
) -> TourResult:
    """Run (or resume) a tour into the tour folder ``out``, holding its lock (:mod:`layoutmvs.io.lock`) for
    the whole run: a second tour into the same folder is refused (one line). Arguments and result: see
    :func:`_run_tour_locked`."""
    cfg = TourConfig() if config is None else config
    for value, what in ((cfg.reconstruct.layout_ckpt, "--layout-ckpt"), (cfg.reconstruct.ckpt, "--ckpt")):
        if value is not None:
            check_file(value, what)  # before anything hashes or reads it (a FIFO / device must not hang us)
    source = _pose_source(Path(panos_dir), None if poses is None else Path(poses))
    inputs = [None if source[0] == "scene" else panos_dir, poses, cfg.reconstruct.layouts_dir]
    check_inputs(Path(out), inputs, "--out")  # before the lock file is made beside it
    # lazy: torch loads with the first step that needs it; this caps its threads at the usable cores
    import torch

    threads = torch.get_num_threads()
    if threads > usable_cores():
        torch.set_num_threads(usable_cores())
    try:
        with output_lock(out, "--out", inside=True):
            return _run_tour_locked(panos_dir, poses, out, cfg, log, progress, source)
    finally:
        torch.set_num_threads(threads)


def _run_tour_locked(
    panos_dir: str | os.PathLike[str],
    poses: str | os.PathLike[str] | None,
    out: str | os.PathLike[str],
    config: TourConfig | None = None,
    log: Callable[[str], None] | None = None,
    progress: bool = False,
    pose_source: tuple[str, Any] | None = None,
) -> TourResult:
    """Run (or resume) a tour into the tour folder ``out`` (see the module docstring).

    Args:
        panos_dir: the folder of panoramas the pose file names.
        poses: a pose file (JSON or CSV, ``layoutmvs import poses``'s formats), a COLMAP model folder
            (``import colmap``), an OpenSfM ``reconstruction.json`` (``import opensfm``), or a scene folder
            (then ``panos_dir`` is not read and the import step uses it as it is).
        out: the tour folder.
        config: :class:`TourConfig`.
        log: called with one line per step.
        progress: show the reconstruction's progress bar (stderr).

    Returns:
        :class:`~layoutmvs.pipeline.tour_record.TourResult`: ``out/tour.json``, typed (``steps``: per step a
        :class:`~layoutmvs.pipeline.tour_record.TourStep` with ``status`` ``"done"`` / ``"skipped"``,
        ``fingerprint``, ``seconds``, ``line`` and the step's ``figures``; ``inputs``, ``scene``, ``outputs``,
        ``exit_code``: 3 when some panoramas failed, else 0), and ``ran``: the steps this call ran (not in the
        file); ``.to_json()`` is the file's record with ``ran``. A step that fails leaves ``out/tour.json``
        with ``stopped`` (``step``, ``error``) and the steps before it.
    """
    cfg = TourConfig() if config is None else config
    say = log or (lambda line: None)
    panos_dir, poses, out = Path(panos_dir), None if poses is None else Path(poses), Path(out)
    source, source_digest = pose_source or _pose_source(panos_dir, poses)
    if source != "scene":
        check_folder(panos_dir, "PANOS_DIR", f"PANOS_DIR {str(panos_dir)!r}: not a folder")
    layouts = None if cfg.reconstruct.layouts_dir is None else Path(cfg.reconstruct.layouts_dir)
    if layouts is not None:
        check_folder(layouts, "--layouts", f"--layouts {str(layouts)!r}: not a folder")
    inputs = [p for p in (panos_dir if source != "scene" else None, poses, layouts) if p is not None]
    tour = _Tour(out, check_tour_folder(out, inputs), say)
    _check_step_folders(out)  # a user's file in a step folder: refused before any step runs
    inputs_record = TourInputs(str(panos_dir.resolve()), None if poses is None else str(poses.resolve()), source)
    tour.fields["inputs"] = inputs_record.to_json()
    try:
        scene_dir = _import_step(tour, cfg, source, source_digest, panos_dir, poses)
        ckpt = _adapt_step(tour, cfg, scene_dir)
        exit_code = _reconstruct_step(tour, cfg, scene_dir, ckpt, layouts, progress)
        exit_code = 3 if tour.steps["import"].figures.get("unregistered") else exit_code  # panoramas without a pose
        _fuse_step(tour, cfg)
        if cfg.report:
            _report_step(tour, scene_dir)
    except Exception as err:  # what ran is kept (a rerun resumes there) and tour.json says where it stopped
        failed = next((s for s in STEPS if s not in tour.steps), "?")
        tour.fields["stopped"] = {"step": failed, "error": str(err).splitlines()[0] if str(err) else repr(err)}
        tour.write()
        raise
    done = {s: str(tour.path(s)) for s in STEPS if s in tour.steps and tour.steps[s].status == "done"}
    result = TourResult(dict(tour.steps), inputs_record, str(scene_dir), done, exit_code, tuple(tour.ran))
    tour.fields.update(scene=result.scene, outputs=dict(result.outputs), exit_code=exit_code)
    tour.write()
    return result


def _import_step(
    tour: _Tour, cfg: TourConfig, source: str, poses_digest: Any, panos_dir: Path, poses: Path | None
) -> Path:
    if source == "register":
        from .tour_register import register_step

        return register_step(tour, cfg, panos_dir)
    assert poses is not None  # only register runs without POSES
    if source == "scene":
        tour.steps["import"] = TourStep("skipped", f"POSES is a scene folder: {poses}", figures={"scene": str(poses)})
        tour.log(f"import: skipped (POSES is a scene folder: {poses})")
        return poses
    settings = {"units": cfg.units, "name": cfg.name, "max_width": cfg.max_width, "camera_height": cfg.camera_height}
    fp = digest({"source": source, "poses": poses_digest, "panos": listing(panos_dir), "settings": settings})
    if tour.up_to_date("import", fp):
        tour.keep("import")
        return tour.path("import")
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.importers import write as importers

    t0 = time.perf_counter()
    out = tour.path("import")
    common: dict[str, Any] = {"name": cfg.name, "overwrite": True, "max_width": cfg.max_width}
    if source == "poses":
        if cfg.camera_height is not None:
            raise ValueError("--camera-height: only for COLMAP / OpenSfM models (a pose file gives the cameras' z)")
        path = importers.import_poses(panos_dir, poses, out, units=cfg.units, **common)
        extra: dict[str, float] = {}
    else:
        sfm = {**common, "units": cfg.units or "unknown", "camera_height": cfg.camera_height}
        reader = importers.import_colmap if source == "colmap" else importers.import_opensfm
        path = reader(poses, panos_dir, out, **sfm)
        extra = {}
        if sfm["units"] == "unknown" and cfg.camera_height is not None:
            # a rough scale from a wide probe, then the scale measured as the reconstruction will measure
            wide = metric_scale(path, cfg, wide=True)
            path = reader(poses, panos_dir, out, **{**sfm, "units": "m", "scale": wide.scale})
            fine = metric_scale(path, cfg, wide=False)
            extra = {"probe_scale": wide.scale, **dataclasses.asdict(fine), "scale": wide.scale * fine.scale}
            path = reader(poses, panos_dir, out, **{**sfm, "units": "m", "scale": extra["scale"]})
    n = len(scene_positions(path)[0])
    line = f"wrote {path} ({n} panoramas"
    line += f"; metric scale {extra['scale']:.6g} from the {cfg.camera_height:g} m camera height)" if extra else ")"
    tour.done("import", fp, "done", t0, line, panoramas=n, **extra)
    return path


def method_defaults(method: str) -> dict[str, Any]:
    """The default options of ``method`` (a registered method's options dataclass, as JSON-ready data): in the
    adapt and reconstruct fingerprints, so that a release that changes a method's defaults redoes those steps
    (the given options alone would not say that the method now runs otherwise). ``{}`` for a method unknown."""
    from layoutmvs.methods.registry import method_spec  # lazy: light, but not needed before these steps

    try:
        out: dict[str, Any] = json.loads(json.dumps(dataclasses.asdict(method_spec(method).options()), default=repr))
        return out
    except (KeyError, ValueError, TypeError):
        return {}


def adapt_defaults() -> dict[str, Any]:
    """:class:`~layoutmvs.pipeline.adapt.AdaptConfig`'s defaults (JSON-ready, its method options left out: the
    tour passes its own): in the adapt fingerprint, so that a release that changes how adapt labels or
    fine-tunes (its learning rate, the blocks it holds fixed, ...) redoes that step and the later ones."""
    from layoutmvs.pipeline.adapt import AdaptConfig  # lazy: imports torch, needed by this step anyway

    c = AdaptConfig()
    out: dict[str, Any] = json.loads(
        json.dumps({f.name: getattr(c, f.name) for f in dataclasses.fields(c) if f.name != "options"}, default=repr)
    )
    return out


def _import_fingerprint(tour: _Tour, scene_dir: Path) -> Any:
    """What the later steps' fingerprints take of the import: its fingerprint, else the scene folder's listing."""
    fp = tour.steps["import"].fingerprint
    return listing(scene_dir) if fp is None else fp


def _adapt_step(tour: _Tour, cfg: TourConfig, scene_dir: Path) -> Path | None:
    rc = cfg.reconstruct
    settings = {
        "steps": cfg.adapt_steps,
        "rounds": cfg.adapt_rounds,
        "seed": rc.seed,
        "base": rc.layout_ckpt,
        "base_sha256": file_sha256(Path(rc.layout_ckpt), "--layout-ckpt") if rc.layout_ckpt else None,
        "options": rc.to_json()["options"] if rc.method == "photometric" else {},
        "defaults": method_defaults("photometric"),  # the labelling sweep's method
        "adapt_defaults": adapt_defaults(),
        "sources": rc.sources,
        "device": rc.device,
        "label_height": "labels",  # the labelling sweep at the labels' height (adapt.label_options), since issue 34
    }
    decision = adapt_decision(scene_dir, cfg)
    fp = digest({"scene": _import_fingerprint(tour, scene_dir), "settings": settings,
                  "decision": decision.to_json()})  # fmt: skip
    ckpt = tour.path("adapt") / _CKPT
    if tour.up_to_date("adapt", fp):
        return ckpt if tour.keep("adapt").status == "done" else None
    t0 = time.perf_counter()
    if not decision.run:
        tour.done("adapt", fp, "skipped", t0, f"skipped: {decision.why}", decision=decision.to_json())
        return None
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.pipeline.adapt import AdaptConfig, adapt_layout

    config = AdaptConfig(
        steps=cfg.adapt_steps,
        rounds=cfg.adapt_rounds,
        seed=rc.seed,
        ckpt=rc.layout_ckpt,
        sources=rc.sources,
        overwrite=True,
        options=dict(rc.options) if rc.method == "photometric" else {},
        device=rc.device,
    )
    report = adapt_layout([scene_dir], ckpt, config, log=lambda line: tour.log(f"adapt: {line}"))
    line = (
        f"wrote {ckpt} (adapted on {len(report.views)} view(s), pseudo-label loss "
        f"{report.loss_before.loss:.4f} -> {report.loss_after.loss:.4f}; {decision.why})"
    )
    tour.done("adapt", fp, "done", t0, line, decision=decision.to_json(), checkpoint_sha256=file_sha256(ckpt))
    return ckpt


def _reconstruct_step(
    tour: _Tour, cfg: TourConfig, scene_dir: Path, ckpt: Path | None, layouts: Path | None, progress: bool
) -> int:
    rc = cfg.reconstruct if ckpt is None else dataclasses.replace(cfg.reconstruct, layout_ckpt=str(ckpt))
    rc = dataclasses.replace(rc, overwrite=True)
    fp = digest(
        {
            "scene": _import_fingerprint(tour, scene_dir),
            # the adapted network's hash as the adapt step recorded it, else the given network's
            "layout_ckpt_sha256": tour.steps["adapt"].figures["checkpoint_sha256"]
            if ckpt is not None
            else (file_sha256(Path(rc.layout_ckpt), "--layout-ckpt") if rc.layout_ckpt else None),
            "ckpt_sha256": file_sha256(Path(rc.ckpt), "--ckpt") if rc.ckpt else None,
            "layouts": listing(layouts),
            "config": rc.to_json(),
            "defaults": method_defaults(rc.method),
        }
    )
    if tour.up_to_date("reconstruct", fp):
        kept = tour.keep("reconstruct")  # the failures are the folder's (summary.json), never tour.json's
        failed = [str(f.get("error")) for f in read_reconstruction(tour.path("reconstruct")).summary.failed]
        tour.steps["reconstruct"] = dataclasses.replace(kept, figures={**kept.figures, "failed": failed})
        return 3 if failed else 0
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.pipeline.reconstruct import reconstruct_scene

    t0 = time.perf_counter()
    rec = reconstruct_scene(scene_dir, tour.path("reconstruct"), rc, progress=progress)
    heights = [round(v.camera_height, 4) for v in rec.views]
    failed = [f.error for f in rec.failed]
    line = f"wrote {tour.path('reconstruct')} ({len(heights)} panorama(s), method {rec.method}"
    line += f"; {len(failed)} failed)" if failed else ")"
    warnings = list(rec.summary.warnings)
    tour.done("reconstruct", fp, "done", t0, line, camera_heights=heights, failed=failed, warnings=warnings)
    return 3 if failed else 0


def _fuse_step(tour: _Tour, cfg: TourConfig) -> None:
    fp = digest({"reconstruct": tour.steps["reconstruct"].fingerprint, "options": dict(cfg.fuse_options)})
    if tour.up_to_date("fuse", fp):
        tour.keep("fuse")
        return
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.fusion.fuse import fuse_reconstruction

    t0 = time.perf_counter()
    summary = fuse_reconstruction(tour.path("reconstruct"), tour.path("fuse"), overwrite=True, **cfg.fuse_options)
    rooms = (summary.fusion or {}).get("rooms")
    tour.done("fuse", fp, "done", t0, f"wrote {tour.path('fuse')} ({rooms} room(s))", rooms=rooms)


def _report_step(tour: _Tour, scene_dir: Path) -> None:
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.report.build import write_report

    fp = digest({"fuse": tour.steps["fuse"].fingerprint, "scene": str(scene_dir)})
    if tour.up_to_date("report", fp):
        tour.keep("report")
        return
    t0 = time.perf_counter()
    result = write_report(tour.path("fuse"), tour.path("report"), scene_dir=scene_dir, overwrite=True)
    tour.done("report", fp, "done", t0, f"wrote {result.index}", index=result.index)
