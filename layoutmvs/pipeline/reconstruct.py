"""Per-view metric 3D layouts of a scene folder: the engine behind ``layoutmvs reconstruct``.

Three stages, each its own function:

1. :func:`plan_reconstruction` checks everything before any method runs and before anything is
   written: the method and its options (the factory runs: checkpoints load), the output folder
   (:func:`~layoutmvs.io.outdir.check_output`: never an input, never a folder layoutmvs did not
   write), the scene folder, gravity-aligned poses, every layout file, the source views of every
   panorama, the images (decoded one at a time and resized at once to the method's working height,
   so memory stays bounded on large panoramas) and the layout network when it is needed.
2. :func:`estimate_view` runs the method on one panorama and :func:`record_view` builds its record, a
   :class:`~layoutmvs.formats.record_types.ViewRecord`, and its layout range, in one call of the record builder
   (:func:`~layoutmvs.methods.record_builder.reconstruction_output`).
   Sources closer to the reference than :data:`MIN_BASELINE` give no parallax and are dropped; a view
   left without a usable source (every source too near, or alone in its room) falls back to its 2D layout,
   lifted at the median camera height of the views that have sources (:func:`scale_fallbacks`; the fixed
   camera height when none has) and says so in its record.
3. :func:`reconstruct_scene` loops over the panoramas (the estimates, then the floor consensus and the room solve
   over them, one call each of :func:`~layoutmvs.pipeline.consensus.consensus_for_estimates` and
   :func:`~layoutmvs.pipeline.room_solve.room_solve_for_estimates`, then the records), writes the folder
   (:mod:`layoutmvs.formats.reconstruction_io`) atomically and returns it as a
   :class:`~layoutmvs.formats.record_types.Reconstruction` (the typed records it wrote). A panorama that fails is
   recorded as failed (a :class:`~layoutmvs.formats.record_types.FailedView`: ``summary.failed`` and
   ``views/<id>.json`` with ``"status": "failed"``) and the others are written; ``strict=True`` makes the first
   failure abort the run with nothing written.

**Layouts.** Without ``layouts_dir`` every 2D layout is predicted by
:class:`~layoutmvs.systems.layout_predict.LayoutPredictor`. With ``layouts_dir``, the panoramas that
have ``<layouts_dir>/<pano id>.json`` (HorizonNet's inference JSON) use it and the others are predicted;
``"layout_source"`` (``"file"`` / ``"network"``) says which. Every layout, from a file or from the
network, that does not lift at every working size goes through
:func:`~layoutmvs.layout.sanitize.sanitize_layout` before anything else uses it;
when that changed it, the view's record has ``"layout_sanitized"`` (the report) and its summary entry
``"layout_sanitized": true``; a layout whose corner polygon could not be lifted at all is repaired as the
star-shaped room through its corners (:func:`~layoutmvs.layout.sanitize.star_layout`): the record then
has ``"layout_repaired"`` (how and why), the summary entry ``"layout_repaired": true`` and a warning. A
layout file that is not a layout (bad JSON, odd point count, ...) stops the run up front; a layout that
even the repair cannot make usable (fewer than 3 distinct corners) fails that panorama only.

The per-panorama files are byte-identical for the same inputs and seed; ``summary.json`` differs only
in its ``"timings"``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from layoutmvs.formats.reconstruction_io import scene_identity, write_summary, write_view
from layoutmvs.formats.record_types import FailedView, Reconstruction, ReconstructionSummary, ViewRecord
from layoutmvs.formats.scene import Scene
from layoutmvs.io.filekind import check_file, check_folder
from layoutmvs.io.outdir import check_output, staged_output
from layoutmvs.io.progress import Progress
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.methods.base import Method, ViewEstimate, ViewInput
from layoutmvs.methods.mono import FIXED_CAMERA_HEIGHT, layout_at_height
from layoutmvs.methods.record_builder import reconstruction_output
from layoutmvs.methods.registry import MethodSpec, make_method, method_spec

from .config import ReconstructConfig

__all__ = [
    "MIN_BASELINE",
    "ReconstructionPlan",
    "PreparedView",
    "plan_reconstruction",
    "reconstruct_scene",
    "select_sources",
    "scale_fallbacks",
    "ViewFailed",
]

#: The keys of a reconstruction's ``summary.json``, in their order (``room_solve`` after ``floor_consensus``).
_SUMMARY_ORDER = (
    "config", "method", "scene", "scene_name", "scene_identity", "options", "seed", "sources", "use_semantic",
    "layout_tta", "ckpt", "layout_ckpt", "layouts_dir", "panoramas", "failed", "warnings", "floor_consensus",
    "room_solve", "timings",
)  # fmt: skip

#: Sources closer than this (m) to the reference are dropped: at 512 px width a floor 1.6 m below moves
#: by less than 2.5 px, too little parallax for any hypothesis range.
MIN_BASELINE = 0.05


class ViewFailed(ValueError):
    """One panorama could not be reconstructed (the message names it and says why)."""


@dataclass
class PreparedView:
    """One panorama, decoded and at the method's working size."""

    id: str
    image: torch.Tensor  # (3, h, 2h) float32
    size: tuple[int, int]  # the input's (H, W)
    T_world_cam: np.ndarray
    layout: Layout2D | None  # pixels of the input's size, sanitized; None when that failed
    layout_source: str
    room_height: float | None
    semantic: torch.Tensor | None  # (h, 2h) int64
    layout_sanitized: dict[str, Any] | None = None  # sanitize_layout's report when it changed the layout
    layout_error: str | None = None  # why the layout is unusable (the view fails)


@dataclass
class ReconstructionPlan:
    """Everything :func:`estimate_view` and :func:`record_view` need, checked by :func:`plan_reconstruction`."""

    scene: Scene
    root: Path
    out: Path
    method: str
    spec: MethodSpec
    fn: Method
    views: list[PreparedView]
    sources: list[list[int]]
    seed: int
    inputs: list[Any] = field(default_factory=list)
    layout_ckpt: str | None = None
    setup_s: float = 0.0


def select_sources(scene: Scene, pano_index: int, k: int, required: bool = True) -> list[int]:
    """The ``k`` source views of panorama ``pano_index``: indices into ``scene.panoramas``.

    The other panoramas of the same room (``room=None`` panoramas form one group per scene), nearest
    camera centre first, ties by panorama id; fewer than ``k`` there -> all of them.

    Raises:
        ValueError: ``k < 1``, or (``required``) the panorama has no other panorama in its room (naming it).
    """
    if int(k) < 1:
        raise ValueError(f"sources: expected K >= 1, got {k}")
    panos = scene.panoramas
    ref = panos[pano_index]
    c = np.asarray(ref.T_world_cam, dtype=np.float64)[:3, 3]
    cand = [i for i, p in enumerate(panos) if i != pano_index and p.room == ref.room]
    if not cand and required:
        where = f"room {ref.room!r}" if ref.room is not None else "the scene (panoramas without a room)"
        raise ValueError(
            f"panorama {ref.id!r}: no source view: it is the only panorama of {where} in scene {scene.name!r}; "
            "multi-view reconstruction needs at least one other panorama of the same room (or use mono / mono-sp)"
        )
    dist = {i: float(np.linalg.norm(np.asarray(panos[i].T_world_cam)[:3, 3] - c)) for i in cand}
    cand.sort(key=lambda i: (dist[i], panos[i].id))
    return cand[: int(k)]


def _read_layouts(layouts_dir: Path, scene: Scene) -> dict[str, Layout2D]:
    """Parse every ``*.json`` of ``layouts_dir``; each must name a panorama of ``scene``.

    Only a file that is not a layout is an error here; whether the layout can be lifted is
    :func:`_sanitized`'s (per panorama) question.
    """
    from PIL import Image

    from layoutmvs.formats.layout_io import read_horizonnet_json

    check_folder(layouts_dir, "--layouts", f"--layouts {str(layouts_dir)!r}: no such folder")  # a FIFO: named so
    by_id = {p.id: p for p in scene.panoramas}
    out: dict[str, Layout2D] = {}
    for path in sorted(layouts_dir.iterdir()):
        if path.suffix.lower() != ".json" or path.name.startswith("."):
            continue  # hidden files: the manifest of a folder `layoutmvs import layouts` wrote
        check_file(path, "--layouts: layout file")  # a FIFO / device named *.json is refused, never read
        pid = path.stem
        if pid not in by_id:
            raise ValueError(
                f"{path}: layout file for an unknown panorama {pid!r}; scene {scene.name!r} has "
                f"{', '.join(sorted(by_id))}"
            )
        image_path = by_id[pid].image_path
        assert image_path is not None  # read_scene sets every panorama's path
        with Image.open(image_path) as im:  # the header only (read_scene checked the file)
            w, h = im.size
        try:
            layout, _info = read_horizonnet_json(path, h, w, source=str(path))
        except ValueError as e:
            msg = str(e)
            raise ValueError(msg if msg.startswith(str(path)) else f"{path}: malformed layout: {msg}") from None
        out[pid] = layout
    return out


def _check_gravity(scene: Scene) -> None:
    # lazy: keeps this module free of shapely until it is needed
    from layoutmvs.layout.room_layout import camera_yaw_position

    for p in scene.panoramas:
        try:
            camera_yaw_position(p.T_world_cam, atol=1e-4)
        except ValueError as e:
            raise ValueError(f"panorama {p.id!r}: {e} (layouts need gravity-aligned panoramas)") from None


def _sanitized(
    layout: Layout2D, pano_id: str, source: str, height: int
) -> tuple[Layout2D | None, dict[str, Any] | None, str | None]:
    """``(layout, report when it changed, error)`` of :func:`~layoutmvs.layout.sanitize.sanitize_layout`.

    Checked at the method's working height ``height`` and at its quarter (the MVS methods' element maps) too.
    """
    # lazy: keeps this module free of shapely until it is needed
    from layoutmvs.layout.sanitize import CHECK_HEIGHTS, check_layout, sanitize_layout

    extra = {h for h in (height, height // 4) if h >= 2 and h % 2 == 0}
    heights = tuple(sorted(set(CHECK_HEIGHTS) | extra))
    try:  # a layout that already works at every size is used as it is (sanitizing only repairs)
        check_layout(layout, heights)
        return layout, None, None
    except ValueError:
        pass
    try:
        clean, report = sanitize_layout(layout, check_heights=heights)
    except ValueError as e:
        return None, None, f"panorama {pano_id!r}: unusable 2D layout (from {source}): {e}"
    return clean, (report if report["changed"] else None), None


def _prepare_view(
    pano: Any, root: Path, fn: Method, predictor: Any, file_layouts: dict[str, Any], use_semantic: bool
) -> PreparedView:
    """Decode one panorama, run the layout network if needed, resize to the working height, drop the rest."""
    # lazy: keeps this module free of shapely until it is needed
    from layoutmvs.formats.folder import load_panorama
    from layoutmvs.geometry.sampling import resize_equirect
    from layoutmvs.io.resize import resize_nearest

    files = pano.files
    pano.files = {k: v for k, v in files.items() if k == "semantic" and use_semantic}
    try:
        load_panorama(pano, root)
    finally:
        pano.files = files
    img = pano.image
    H, W = (int(s) for s in img.shape[:2])
    h = int(fn.working_height(H))
    room_height, layout, source = None, file_layouts.get(pano.id), "file"
    if predictor is not None and (fn.needs_room_height or layout is None):
        pred_layout, room_height = predictor(img)
        if layout is None:
            layout, source = pred_layout, "network"
    x = torch.tensor(img).permute(2, 0, 1)[None].float().div_(255.0)
    image = resize_equirect(x, h).clamp_(0.0, 1.0)[0] if h != H else x[0]
    semantic = None
    if use_semantic and pano.semantic is not None:
        sem = pano.semantic if h == H else resize_nearest(pano.semantic, h)
        semantic = torch.from_numpy(sem.astype(np.int64))
    pano.image, pano.semantic = None, None  # the full-size arrays are not kept
    T = np.asarray(pano.T_world_cam, dtype=np.float64)
    assert layout is not None  # a predictor is made whenever a panorama has no layout file
    layout, report, error = _sanitized(layout, pano.id, "the layout file" if source == "file" else "the network", h)
    return PreparedView(pano.id, image.contiguous(), (H, W), T, layout, source, room_height, semantic, report, error)


def plan_reconstruction(
    scene_dir: str | os.PathLike[str], out_dir: str | os.PathLike[str], config: ReconstructConfig
) -> ReconstructionPlan:
    """Stage 1: check every input and prepare the views (see the module docstring)."""
    # lazy: keeps this module free of shapely until it is needed
    from layoutmvs.formats.folder import read_scene

    c = config
    method, sources, layouts_dir = c.method, c.sources, c.layouts_dir
    t_start = time.perf_counter()
    spec = method_spec(method)
    root, out = Path(scene_dir), Path(out_dir)
    inputs = [root, layouts_dir, c.ckpt, c.layout_ckpt]
    check_output(out, "reconstruction", c.overwrite, inputs)
    check_folder(root, "scene folder", f"scene folder {str(root)!r}: no such folder")
    if not (root / "scene.json").is_file():
        raise FileNotFoundError(f"scene folder {str(root)!r}: no scene.json")
    scene = read_scene(root, load_images=False)
    if not scene.panoramas:
        raise ValueError(f"{root / 'scene.json'}: the scene has no panorama")
    _check_gravity(scene)
    file_layouts = _read_layouts(Path(layouts_dir), scene) if layouts_dir is not None else {}
    # the registered capabilities (the built method declares the same: make_method checks it) decide the
    # sources before any checkpoint loads; a panorama alone in its room gets none (estimate_view falls back)
    src_index = [
        select_sources(scene, i, sources, required=False) if spec.needs_sources else []
        for i in range(len(scene.panoramas))
    ]
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(c.seed)
        fn = make_method(method, c.ckpt, options=c.options, device=c.device)
        predictor = None
        if fn.needs_room_height or any(p.id not in file_layouts for p in scene.panoramas):
            from layoutmvs.systems.layout_predict import LayoutPredictor

            predictor = LayoutPredictor(c.layout_ckpt, tta=c.layout_tta, device=c.device)
        if fn.needs_room_height and not predictor.has_room_height:  # type: ignore[union-attr]
            raise ValueError(
                f"method {method!r} needs the layout network's room height, but the layout checkpoint "
                f"{str(predictor.path)!r} has no scale head"  # type: ignore[union-attr]
            )
        views = [_prepare_view(p, root, fn, predictor, file_layouts, c.use_semantic) for p in scene.panoramas]
    return ReconstructionPlan(
        scene=scene,
        root=root,
        out=out,
        method=method,
        spec=spec,
        fn=fn,
        views=views,
        sources=src_index,
        seed=c.seed,
        inputs=inputs,
        layout_ckpt=None if predictor is None else str(predictor.path),
        setup_s=time.perf_counter() - t_start,
    )


def _view_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def estimate_view(plan: ReconstructionPlan, index: int) -> tuple[ViewEstimate, tuple[str, ...], list[str]]:
    """Stage 2: ``(estimate, source ids used, warnings)`` of panorama ``index`` (the method's planes).

    Raises:
        ViewFailed: the method cannot reconstruct this panorama (the message names it and says why).
    """
    v = plan.views[index]
    if v.layout is None:
        raise ViewFailed(v.layout_error or f"panorama {v.id!r}: no usable 2D layout")
    h = int(v.image.shape[-2])
    warnings: list[str] = []
    srcs = [plan.views[j] for j in plan.sources[index]]
    c = v.T_world_cam[:3, 3]
    near = [s.id for s in srcs if float(np.linalg.norm(s.T_world_cam[:3, 3] - c)) < MIN_BASELINE]
    usable = [s for s in srcs if s.id not in near]
    T_ref = torch.as_tensor(v.T_world_cam, dtype=torch.float64)
    if usable:
        T_src = torch.stack([torch.as_tensor(s.T_world_cam, dtype=torch.float64) for s in usable])
        src_imgs = torch.stack([s.image for s in usable])
    else:
        T_src = torch.zeros(0, 4, 4, dtype=torch.float64)
        src_imgs = torch.zeros(0, 3, h, 2 * h)
    layout = v.layout.resized(h) if v.layout.height != h else v.layout
    view = ViewInput(
        pano_id=v.id,
        image=v.image,
        sources=src_imgs,
        T_src_ref=torch.linalg.inv(T_src) @ T_ref if usable else T_src,
        T_world_cam=T_ref,
        layout=layout,
        room_height=v.room_height,
        semantic=v.semantic,
        source_ids=tuple(s.id for s in usable),
        T_world_src=T_src,
        scene_name=plan.scene.name,
        image_size=v.size,
    )
    torch.manual_seed(_view_seed(plan.seed, index))
    if plan.fn.needs_sources and not usable:
        if near:
            reason = f"every source ({', '.join(near)}) is within {MIN_BASELINE} m of the reference: no parallax"
        else:
            room = plan.scene.panoramas[index].room
            where = f"room {room!r}" if room is not None else "the scene"
            reason = f"it is the only panorama of {where}: no source view"
        warnings.append(
            f"panorama {v.id!r}: {reason}; fell back to its 2D layout at the other views' median camera height "
            f"({FIXED_CAMERA_HEIGHT} m when no view has one)"
        )
        info = {"fallback": "mono", "fallback_reason": reason, "camera_height_source": "fixed"}
        estimate = layout_at_height(view, FIXED_CAMERA_HEIGHT, plan.method, info)
    else:
        if near:
            warnings.append(f"panorama {v.id!r}: dropped source(s) {near} within {MIN_BASELINE} m (no parallax)")
        try:
            estimate = plan.fn(view)
        except ValueError as e:
            msg = str(e)
            raise ViewFailed(msg if repr(v.id) in msg else f"panorama {v.id!r} (method {plan.method!r}): {msg}") from e
        if not isinstance(estimate, ViewEstimate):
            raise TypeError(f"method {plan.method!r} returned {type(estimate).__name__}, not a ViewEstimate")
        if not set(estimate.evidence) <= plan.fn.evidence:
            raise TypeError(
                f"method {plan.method!r} returned evidence {sorted(estimate.evidence)} "
                f"but declares {sorted(plan.fn.evidence)}"
            )
        if near:
            estimate.info["dropped_sources"] = near
    return estimate, view.source_ids, warnings


def record_view(
    plan: ReconstructionPlan, index: int, estimate: ViewEstimate, source_ids: tuple[str, ...]
) -> tuple[ViewRecord, torch.Tensor]:
    """Stage 3: ``(record, layout range (H, W) m)`` of panorama ``index`` from its (final) estimate.

    Raises:
        ViewFailed: the planes do not make a room around the camera (the message says why).
    """
    v = plan.views[index]
    assert v.layout is not None  # estimate_view refused a view without one
    try:  # the record with the room solve's fields and the sanitizer's report; the range of its solved room
        return reconstruction_output(
            v.id, v.T_world_cam, v.size, estimate, v.layout, source_ids, v.layout_source, v.layout_sanitized
        )
    except ValueError as e:
        raise ViewFailed(str(e)) from e


def scale_fallbacks(estimates: dict[int, ViewEstimate]) -> float | None:
    """The views that fell back to their 2D layout at :data:`FIXED_CAMERA_HEIGHT` (no usable source view), put at
    the median camera height of the views that did not, in place (a layout lifted at a height scales with it about
    the camera, so every plane's distance is scaled by ``median / FIXED_CAMERA_HEIGHT``); their ``info`` says
    ``camera_height_source: "median_of_views"`` and ``camera_height_views`` (how many). Returns the median, or
    ``None`` (every view fell back, or none did: nothing changes)."""
    heights = [e.camera_height for e in estimates.values() if "fallback" not in e.info]
    fell = [e for e in estimates.values() if e.info.get("camera_height_source") == "fixed" and "fallback" in e.info]
    if not heights or not fell:
        return None
    h = float(np.median(heights))
    for e in fell:
        e.planes[:, 3] *= h / FIXED_CAMERA_HEIGHT
        e.info.update(camera_height_source="median_of_views", camera_height_views=len(heights))
    return h


def _stage_meta(
    plan: ReconstructionPlan, estimates: dict[int, ViewEstimate]
) -> dict[int, tuple[str, str | None, np.ndarray, Any]]:
    """Per estimated view ``(id, room, T_world_cam, 2D layout)``: what the consensus and the room solve read."""
    return {
        i: (plan.views[i].id, plan.scene.panoramas[i].room, plan.views[i].T_world_cam, plan.views[i].layout)
        for i in estimates
    }


def reconstruct_scene(
    scene_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config: ReconstructConfig | None = None,
    progress: bool = True,
) -> Reconstruction:
    """Reconstruct every panorama of a scene folder and write ``out_dir`` (see the module docstring).

    Args:
        scene_dir: the scene folder.
        out_dir: the output folder (created; replaced only with ``config.overwrite``, and only a
            reconstruction that layoutmvs wrote holding nothing else).
        config: what to run (:class:`~layoutmvs.pipeline.config.ReconstructConfig`; default: its defaults,
            the photometric method with predicted layouts).
        progress: show a progress bar over the panoramas (stderr).

    Returns:
        The folder written, as :func:`~layoutmvs.formats.reconstruction_io.read_reconstruction` reads it: ``views`` (the
        :class:`~layoutmvs.formats.record_types.ViewRecord` of each reconstructed panorama), ``failed`` (a
        :class:`~layoutmvs.formats.record_types.FailedView` each) and ``summary``
        (:class:`~layoutmvs.formats.record_types.ReconstructionSummary`, ``out_dir/summary.json``): ``config``
        (:meth:`ReconstructConfig.to_json`), ``method``, ``scene``, ``scene_name``, ``scene_identity``,
        ``options``, ``seed``, ``sources``, ``ckpt``, ``layout_ckpt``, ``layouts_dir``, ``panoramas`` (per
        reconstructed panorama ``id``, ``camera_height``, ``floor_z``, ``ceiling_z``, ``source_ids``,
        ``layout_source``, ``layout_sanitized`` (bool), ``layout_repaired`` (bool), ``seconds``), ``failed``
        (``id``, ``error``), ``warnings``, ``floor_consensus``, ``extra["room_solve"]`` (per room:
        :func:`~layoutmvs.pipeline.room_solve.room_solve`'s entry), ``timings`` (``total_s``, ``setup_s``,
        ``s_per_view``).

    Raises:
        ValueError / FileNotFoundError / FileExistsError: bad input, with a message naming it.
    """
    c = ReconstructConfig() if config is None else config
    if not isinstance(c, ReconstructConfig):
        raise TypeError(f"config: expected a ReconstructConfig, got {type(c).__name__}")
    t_start = time.perf_counter()
    method, strict, overwrite = c.method, c.strict, c.overwrite
    plan = plan_reconstruction(scene_dir, out_dir, c)
    per_pano: list[dict[str, Any]] = []
    records: list[ViewRecord] = []
    failed: dict[str, FailedView] = {}
    warnings: list[str] = []
    estimates: dict[int, ViewEstimate] = {}
    sources_used: dict[int, tuple[str, ...]] = {}
    seconds: dict[int, float] = {}
    with torch.random.fork_rng(devices=[]), staged_output(plan.out, "reconstruction", overwrite, plan.inputs) as tmp:
        (tmp / "views").mkdir()

        def fail(i: int, e: Exception) -> None:
            failure = FailedView(plan.views[i].id, str(e))
            write_view(tmp, failure)
            failed[failure.pano_id] = failure

        bar = Progress(len(plan.views), f"reconstruct ({method})", "pano", enabled=progress)
        for i in range(len(plan.views)):
            t0 = time.perf_counter()
            try:
                estimates[i], sources_used[i], warn = estimate_view(plan, i)
            except ViewFailed as e:
                if strict:
                    raise
                fail(i, e)
                continue
            finally:
                bar.update()
            warnings += warn
            seconds[i] = time.perf_counter() - t0
        bar.close()
        scale_fallbacks(estimates)  # a view without a source view: the others' median camera height
        groups: list[Any] = []
        solved: list[Any] = []
        if estimates and c.consensus.enabled:  # else each view on its own: no room scale for the walls' priors
            # lazy: keeps this module free of shapely until it is needed
            from .consensus import consensus_for_estimates
            from .room_solve import room_solve_for_estimates

            meta = _stage_meta(plan, estimates)
            groups = consensus_for_estimates(meta, estimates, c.consensus.tol)
            if c.room_solve.enabled:  # on the consensus's groups of views
                solved = room_solve_for_estimates(meta, estimates, c.room_solve, [g["views"] for g in groups])
        for i in sorted(estimates):
            pid = plan.views[i].id
            try:
                record, rng = record_view(plan, i, estimates[i], sources_used[i])
            except ViewFailed as e:
                if strict:
                    raise
                fail(i, e)
                continue
            write_view(tmp, record, rng)
            records.append(record)
            if record.layout_repaired is not None:
                warnings.append(
                    f"panorama {pid!r}: its 2D layout could not be lifted ({record.layout_repaired['reason']}); "
                    "it was repaired as the star-shaped room through its corners"
                )
            per_pano.append(
                {
                    "id": pid,
                    "camera_height": record.camera_height,
                    "floor_z": record.floor_z,
                    "ceiling_z": record.ceiling_z,
                    "source_ids": list(record.source_ids),
                    "layout_source": record.layout_source,
                    "layout_sanitized": record.layout_sanitized is not None,
                    "layout_repaired": record.layout_repaired is not None,
                    "seconds": round(seconds[i], 4),
                }
            )
        failures = [failed[v.id] for v in plan.views if v.id in failed]  # in the scene's order
        run_s = sum(p["seconds"] for p in per_pano)
        config_json = c.to_json()
        keys: dict[str, Any] = {  # summary.json's keys in this order, nulls written
            "config": config_json,
            "method": method,
            "scene": str(plan.root),
            "scene_name": plan.scene.name,
            "scene_identity": scene_identity(plan.scene.name, [(v.id, v.T_world_cam, v.size) for v in plan.views]),
            "options": config_json["options"],
            "seed": c.seed,
            "sources": c.sources,
            "use_semantic": c.use_semantic,
            "layout_tta": c.layout_tta,
            "ckpt": c.ckpt,
            "layout_ckpt": plan.layout_ckpt,
            "layouts_dir": c.layouts_dir,
            "panoramas": per_pano,
            "failed": [{"id": f.pano_id, "error": f.error} for f in failures],
            "warnings": warnings,
            "floor_consensus": groups if c.consensus.enabled else None,
            "room_solve": solved if c.room_solve.enabled and c.consensus.enabled else None,
            "timings": {
                "total_s": round(time.perf_counter() - t_start, 4),
                "setup_s": round(plan.setup_s, 4),
                "s_per_view": round(run_s / max(len(per_pano), 1), 4),
            },
        }
        room_solve = keys.pop("room_solve")
        summary = ReconstructionSummary(**keys, extra={"room_solve": room_solve}, key_order=_SUMMARY_ORDER)
        write_summary(tmp, summary)
    return Reconstruction(plan.out, summary, records, failures)
