"""One job of a batch: one scene, reconstructed (and fused, evaluated, reported) into ``DIR/<name>/``.

:func:`batch_task` is the Hydra task function (:mod:`layoutmvs.batch.app`): ``cfg.plan`` names the plan,
``cfg.job`` the job's index into the plan's ``todo`` list. :func:`run_scene` does the work:

1. A scene folder that is already complete with the scene's key (another job, or a run that was
   killed after it) is left as it is.
2. Else the stages run into a staging folder beside ``DIR/<name>`` (:func:`~layoutmvs.io.outdir.staged_output`,
   kind ``batch-scene``) that is renamed into place only when ``batch_entry.json`` (written last) is in
   it: ``DIR/<name>`` is always absent, or complete. The in-process functions of the commands run:
   :func:`~layoutmvs.pipeline.reconstruct.reconstruct_scene` into ``reconstruction/``,
   :func:`~layoutmvs.fusion.fuse.fuse_reconstruction` into ``fused/``,
   :func:`~layoutmvs.eval.layout3d_eval.evaluate_reconstruction` into ``metrics.json`` (and
   ``fused_metrics.json``), :func:`~layoutmvs.report.build.write_report` into ``report/``. Paths that
   the outputs record name the final folder, never the staging one (the fused summary's
   ``source_reconstruction``, the metrics' ``pred_dir``), so the bytes do not depend on the run.
3. A stage that raises makes the scene **failed**: the staging folder goes, and ``DIR/<name>`` becomes a
   folder holding only ``batch_entry.json`` with ``"status": "failed"``, the error's one line and
   whether it was bad input or a bug. The job itself does not fail (the other scenes go on).
4. The aggregate is rebuilt (:func:`~layoutmvs.batch.aggregate.update_aggregate`).
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from layoutmvs.errors import is_input_error, one_line
from layoutmvs.io.outdir import staged_output

from .aggregate import METRICS, update_aggregate
from .plan import ENTRY, SCENE_KIND, WRITTEN_BY, config_from_json, read_entry, read_plan

__all__ = ["SceneOutcome", "batch_task", "run_scene", "skip_reason"]


@dataclass(frozen=True)
class SceneOutcome:
    """:func:`run_scene`: what it did (``"skipped"``, ``"done"`` or ``"failed"``) and the scene's entry
    (its ``entry.json`` record as it stands; ``{}`` for a skipped scene that has none)."""

    action: str
    entry: Mapping[str, Any]


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n", encoding="utf-8")


def _peak_rss_mb() -> float:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(peak / (2**20 if sys.platform == "darwin" else 2**10), 1)


def skip_reason(entry: Mapping[str, Any] | None, key: str, retry_failed: bool) -> str | None:
    """Why a scene with this entry needs no run (``"done"``, ``"failed"``), or ``None`` if it must run."""
    if entry is None or entry.get("key") != key:
        return None
    if entry.get("status") == "done":
        return "done"
    if entry.get("status") == "failed" and not retry_failed:
        return "failed"
    return None


def _metrics_entry(result: Mapping[str, Any]) -> dict[str, Any]:
    rows = result.get("panoramas", [])
    out: dict[str, Any] = {
        "count": result.get("count", len(rows)),
        "mean": {k: result.get("mean", {}).get(k) for k, _ in METRICS},
        "median": {k: result.get("median", {}).get(k) for k, _ in METRICS},
        "per_view": {k: [r.get(k) for r in rows] for k, _ in METRICS},
    }
    if "rooms" in result:
        out["rooms"] = [
            {"room": r.get("room"), "iou_2d": r.get("iou_2d"), "iou_3d": r.get("iou_3d")} for r in result["rooms"]
        ]
    return out


def _stages(tmp: Path, dest: Path, scene: Path, settings: Mapping[str, Any], log: Any) -> dict[str, Any]:
    """Run the settings' stages for ``scene`` into the staging folder ``tmp`` (final place ``dest``)."""
    # lazy: keeps this module free of PIL, kornia, torch, tqdm until it is needed
    from layoutmvs.pipeline.reconstruct import reconstruct_scene

    stages = settings["stages"]
    timings: dict[str, float] = {}
    t = time.perf_counter()
    summary = reconstruct_scene(
        scene, tmp / "reconstruction", config_from_json(settings["reconstruct"]), progress=False
    ).summary
    timings["reconstruct_s"] = round(time.perf_counter() - t, 4)
    entry: dict[str, Any] = {
        "panoramas": len(summary.panoramas),
        "panoramas_failed": [f["id"] for f in summary.failed],
        "warnings": len(summary.warnings),
        "camera_heights": {p["id"]: p["camera_height"] for p in summary.panoramas},
    }
    recon = tmp / "reconstruction"
    if "fuse" in stages:
        from layoutmvs.formats.reconstruction_io import read_reconstruction, write_summary
        from layoutmvs.fusion.fuse import fuse_reconstruction

        log("fuse")
        t = time.perf_counter()
        fuse_reconstruction(recon, tmp / "fused", **dict(settings.get("fuse_options") or {}))
        fused = read_reconstruction(tmp / "fused").summary  # name the final folder, not the staging one
        write_summary(tmp / "fused", replace(fused, source_reconstruction=str(dest / "reconstruction")))
        timings["fuse_s"] = round(time.perf_counter() - t, 4)
    if "evaluate" in stages:
        from layoutmvs.eval.layout3d_eval import evaluate_reconstruction

        log("evaluate")
        t = time.perf_counter()
        metrics = {}
        for stage, folder, name in (
            ("reconstruction", "reconstruction", "metrics.json"),
            ("fused", "fused", "fused_metrics.json"),
        ):
            if not (tmp / folder).is_dir():
                continue
            result = evaluate_reconstruction(tmp / folder, scene)
            result["pred_dir"] = str(dest / folder)
            _write_json(tmp / name, {"written_by": WRITTEN_BY, **result})
            metrics[stage] = _metrics_entry(result)
        entry["metrics"] = metrics
        timings["evaluate_s"] = round(time.perf_counter() - t, 4)
    if "report" in stages:
        from layoutmvs.report.build import write_report

        log("report")
        t = time.perf_counter()
        source = tmp / "fused" if (tmp / "fused").is_dir() else recon
        write_report(source, tmp / "report", scene_dir=scene, max_width=int(settings.get("report_max_width", 1024)))
        timings["report_s"] = round(time.perf_counter() - t, 4)
    entry["timings"] = timings
    return entry


def run_scene(plan: Mapping[str, Any], index: int, quiet: bool = False) -> SceneOutcome:
    """Run scene ``plan["scenes"][index]`` (see the module docstring); returns :class:`SceneOutcome`."""
    out = Path(plan["out"])
    s = plan["scenes"][index]
    name, scene, key = s["name"], Path(s["path"]), s["key"]
    dest = out / name
    total = len(plan["scenes"])

    def log(what: str) -> None:
        if not quiet:
            print(f"layoutmvs batch: [{index + 1}/{total}] {name}: {what}", file=sys.stderr, flush=True)

    current = read_entry(dest)
    if skip_reason(current, key, bool(plan.get("retry_failed"))) is not None:
        return SceneOutcome("skipped", current or {})
    base = {
        "written_by": WRITTEN_BY,
        "version": 1,
        "scene": name,
        "scene_dir": str(scene),
        "key": key,
        "scene_hash": s.get("scene_hash"),
        "settings_hash": plan.get("settings_hash"),
        "stages": plan["settings"]["stages"],
    }
    inputs = [scene, *[plan["settings"]["reconstruct"].get(k) for k in ("ckpt", "layout_ckpt")]]
    t0 = time.perf_counter()
    log("reconstruct")
    try:
        with staged_output(dest, SCENE_KIND, True, inputs, what="scene folder") as tmp:
            entry = {**base, "status": "done", **_stages(tmp, dest, scene, plan["settings"], log)}
            entry["timings"]["total_s"] = round(time.perf_counter() - t0, 4)
            entry["peak_rss_mb"] = _peak_rss_mb()
            _write_json(tmp / ENTRY, entry)
        log(f"done in {entry['timings']['total_s']:.1f} s")
    except Exception as exc:  # the scene fails, the batch goes on; the folder records why
        entry = {
            **base,
            "status": "failed",
            "error": one_line(exc),
            "error_kind": "input" if is_input_error(exc) else f"internal ({type(exc).__name__})",
            "timings": {"total_s": round(time.perf_counter() - t0, 4)},
            "peak_rss_mb": _peak_rss_mb(),
        }
        with staged_output(dest, SCENE_KIND, True, inputs, what="scene folder") as tmp:
            _write_json(tmp / ENTRY, entry)
        log(f"failed: {entry['error']}")
    update_aggregate(out)
    return SceneOutcome(entry["status"], entry)


def batch_task(cfg: Any) -> str:
    """Hydra's task function: the job ``cfg.job`` of the plan ``cfg.plan``; returns the scene's action."""
    import torch

    plan = read_plan(Path(str(cfg.plan)).parent.parent)
    todo = plan.get("todo", [])
    job = int(cfg.job)
    if not 0 <= job < len(todo):
        raise ValueError(f"job={job}: the plan has {len(todo)} job(s)")
    threads = plan.get("threads")
    if threads:
        torch.set_num_threads(int(threads))
    quiet = bool(plan.get("quiet")) or os.environ.get("LAYOUTMVS_BATCH_QUIET") == "1"
    return run_scene(plan, int(todo[job]), quiet=quiet).action
