"""``layoutmvs demo`` and the method comparison behind the benchmark tables (paper Table 1 / Table 4 style).

:func:`compare_methods` generates a fixed synthetic test split (seeded scene folders), reconstructs
every scene with every method (:func:`~layoutmvs.pipeline.reconstruct.reconstruct_scene`), evaluates
each against the ground truth (:func:`~layoutmvs.eval.layout3d_eval.evaluate_reconstruction`), pools
the panoramas per method and writes

* ``OUT/table.md``: the markdown table (mean over panoramas; the medians in a second table);
* ``OUT/metrics.json``: the pooled results, the settings and the timings;
* ``OUT/reconstruction.png``: top views of the scenes (the first six), axes in metres: the true rooms
  (black) and each method's per-view floor polygons (one colour per method), with the cameras;
* ``OUT/scenes/``: the generated scenes; ``OUT/pred/<method>/<scene>/``: every reconstruction;
* ``OUT/fused/<method>/<scene>/``: the fused reconstructions (:mod:`layoutmvs.fusion.fuse`) of the
  methods in ``fuse``, scored as ``<method>+fusion`` rows (with the fused rooms' 2D IoU);
* ``OUT/report/<scene>/index.html``: the HTML report (:mod:`layoutmvs.report`) of each scene, the
  photometric reconstruction (fused) beside every method's; ``OUT/report/index.html`` links them.

:func:`fuse_benchmark` fuses the reconstructions of an existing ``OUT`` again with other fusion
settings (``layoutmvs fuse --bench OUT``), without reconstructing anything.

2D layouts: ``layouts="predicted"`` (the shipped layout network on every panorama: the full pipeline)
or ``"true"`` (the scenes' own ``layout/<id>.json``: isolates the metric-scale part).
"""

from __future__ import annotations

import json
import re
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

__all__ = [
    "compare_methods",
    "write_demo_reports",
    "fuse_benchmark",
    "DEMO_METHODS",
    "FUSED_METHODS",
    "draw_top_view",
    "draw_top_views",
]

DEMO_METHODS = ("mono", "mono-sp", "mvsnet-pf", "photometric", "learned")
#: What each column of the demo's table means (docs/design.md, "Metrics"), printed under it.
METRIC_LEGEND = """Columns (of both tables; lower is better for the errors in metres, higher for the IoUs):
- Depth RMSE (m, lower is better): RMS of predicted minus true layout range over the pixels with a known truth.
- Scale error (m, lower is better): |predicted - true camera height|.
- Coherency (m, lower is better): for pixels two views both see, the mean distance between the points each view
  puts there with its own layout (views of one room that agree give 0).
- 2D IoU / 3D IoU (higher is better, 1 at most): the floor polygon / the room prism against the true room.
"""
#: Methods whose reconstructions the demo also fuses (``<method>+fusion`` rows).
FUSED_METHODS = ("mono-sp", "mvsnet-pf", "photometric", "learned")
_COLOURS = {
    "mono": (230, 159, 0),
    "mono-sp": (86, 180, 233),
    "mvsnet-pf": (0, 158, 115),
    "photometric": (204, 121, 167),
    "learned": (213, 94, 0),
}


def draw_top_view(scene_dir: Path, pred_dirs: dict[str, Path], out: Path, size: int = 640) -> Path:
    """Top view (PNG) of one scene: its true rooms and each method's per-view floor polygons (world xy, m)."""
    return draw_top_views([(Path(scene_dir), dict(pred_dirs))], out, size)


def draw_top_views(scenes: Sequence[tuple[Path, dict[str, Path]]], out: Path, size: int = 640) -> Path:
    """Top views (one PNG) of several scenes, one panel each: every true room (black, dashed when the scene
    has none), each method's per-view floor polygons (one colour per method) and the cameras (red), on axes
    in metres with equal scale and a 1 m grid.

    Args:
        scenes: ``(scene folder, {method: reconstruction folder})`` per panel.
        out: the PNG file.
        size: pixels per panel side (about).
    """
    import math

    import numpy as np

    from layoutmvs.formats.folder import read_scene
    from layoutmvs.formats.reconstruction_io import read_reconstruction
    from layoutmvs.report.figures import new_figure, plain, save_figure

    n = max(len(scenes), 1)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    panel = size / 100.0
    fig = new_figure(panel * cols, panel * rows + 0.4)
    methods: dict[str, tuple[float, float, float]] = {}
    for k, (scene_dir, pred_dirs) in enumerate(scenes):
        ax = fig.add_subplot(rows, cols, k + 1)
        scene = read_scene(scene_dir, load_images=False)
        for room in scene.rooms:
            poly = np.asarray(room.floor_polygon, float)
            ax.plot(*np.vstack([poly, poly[:1]]).T, color="black", lw=2.0, label="true room" if k == 0 else None)
        for method, folder in pred_dirs.items():
            colour = cast("tuple[float, float, float]", tuple(c / 255.0 for c in _COLOURS.get(method, (128, 128, 128))))
            methods[method] = colour
            for view in read_reconstruction(folder).views:
                poly = np.asarray(view.floor_polygon, float)
                ax.plot(*np.vstack([poly, poly[:1]]).T, color=colour, lw=1.0)
        cams = np.array([p.T_world_cam[:2, 3] for p in scene.panoramas])
        ax.plot(cams[:, 0], cams[:, 1], "o", color=(0.8, 0, 0), ms=4)
        for p, (x, y) in zip(scene.panoramas, cams, strict=True):
            ax.annotate(plain(p.id), (x, y), xytext=(3, 3), textcoords="offset points", fontsize=6)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(plain(scene.name), fontsize=9)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        lo, hi = ax.get_xlim()
        ax.set_xticks(np.arange(math.floor(lo), math.ceil(hi) + 1, 1.0))
        lo, hi = ax.get_ylim()
        ax.set_yticks(np.arange(math.floor(lo), math.ceil(hi) + 1, 1.0))
        ax.grid(True, lw=0.3, alpha=0.5)
    handles = [fig.axes[0].plot([], [], color="black", lw=2.0)[0]] if fig.axes else []
    labels = ["true room"] if fig.axes else []
    for method, colour in methods.items():
        handles.append(fig.axes[0].plot([], [], color=colour, lw=1.0)[0])
        labels.append(f"{method} (per view)")
    if fig.axes:
        handles.append(fig.axes[0].plot([], [], "o", color=(0.8, 0, 0), ms=4)[0])
        labels.append("cameras")
    fig.legend(handles, labels, loc="upper center", ncol=min(len(labels), 4), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.4 / (panel * rows + 0.4)))
    out.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, out)


def compare_methods(
    out_dir: str | Path,
    rooms: int = 2,
    views: tuple[int, int] = (3, 3),
    height: int = 256,
    preset: str = "furnished",
    seed: int = 0,
    methods: Sequence[str] = DEMO_METHODS,
    layouts: str = "predicted",
    sources: int = 3,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
    method_options: dict[str, dict[str, Any]] | None = None,
    fuse: Sequence[str] = FUSED_METHODS,
    fuse_options: dict[str, Any] | None = None,
    report: bool = True,
    device: str = "cpu",
) -> dict[str, Any]:
    """Generate, reconstruct with every method, evaluate, tabulate (see the module docstring).

    Args:
        out_dir: the output folder (must not exist or be empty, unless ``overwrite``).
        rooms: scenes to generate (one room each).
        views: ``(min, max)`` panoramas per room.
        height: panorama height (width ``2 height``).
        preset: the generator preset (``furnished``, ``textured``, ``textureless``, ``real``, ``mixed``).
        seed: the generator seed (scene ``i`` is seeded from ``(seed, i)``); also the reconstruction seed.
        methods: registered reconstruction methods.
        layouts: ``"predicted"`` or ``"true"`` 2D layouts.
        sources: source views per reference.
        workers: generator processes.
        overwrite: replace an existing ``out_dir``.
        progress: progress bars.
        method_options: per-method options for :func:`~layoutmvs.methods.registry.make_method`; the key
            ``ckpt`` is the method's checkpoint (:attr:`~layoutmvs.pipeline.config.ReconstructConfig.ckpt`).
        fuse: methods (among ``methods``; others are skipped) whose reconstructions are also fused.
        fuse_options: :func:`~layoutmvs.fusion.fuse.fuse_records` parameters.
        report: also write the HTML reports ``OUT/report/`` (:func:`write_demo_reports`).
        device: where the methods and the layout network run: ``cpu`` (default), ``cuda`` or ``auto``
            (:func:`~layoutmvs.pipeline.config.resolve_device`; ``settings.device`` records the one used).

    Returns:
        the content of ``metrics.json`` (with ``table`` the markdown table).
    """
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.eval.layout3d_eval import evaluate_reconstruction, merge_results, summarise
    from layoutmvs.methods.registry import available_methods
    from layoutmvs.pipeline.config import ReconstructConfig, resolve_device
    from layoutmvs.pipeline.reconstruct import reconstruct_scene
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scenes

    device = resolve_device(device)  # a GPU asked for and absent: refused before anything is written
    if layouts not in ("predicted", "true"):
        raise ValueError(f"layouts: expected 'predicted' or 'true', got {layouts!r}")
    unknown = [m for m in methods if m not in available_methods()]
    if unknown:
        raise ValueError(f"methods: unknown {unknown}; choose from {available_methods()}")
    if not methods:
        raise ValueError("methods: need at least one")
    stray = sorted(set(method_options or {}) - set(methods))
    if stray:
        raise ValueError(f"method_options: given for {stray}, which are not among the methods {list(methods)}")
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.io.outdir import staged_output

    out = Path(out_dir)
    ckpts = [o.get("ckpt") for o in (method_options or {}).values()]
    with staged_output(out, "demo", overwrite, inputs=ckpts) as work:
        config = GeneratorConfig(preset=preset, height=int(height), views_min=int(views[0]), views_max=int(views[1]))
        t0 = time.perf_counter()
        scenes = generate_scenes(work / "scenes", rooms, seed=seed, config=config, workers=workers, progress=progress)
        t_gen = time.perf_counter() - t0
        pooled, timings = [], {}
        for method in methods:
            t0 = time.perf_counter()
            per_scene = []
            for k, scene in enumerate(scenes):
                t_scene = time.perf_counter()
                pred = work / "pred" / method / scene.name
                opts = dict((method_options or {}).get(method, {}))
                rec_config = ReconstructConfig(
                    method=method,
                    ckpt=opts.pop("ckpt", None),  # the demo's --ckpt METHOD=PATH; the rest are the method's
                    options=opts,
                    layouts_dir=str(scene / "layout") if layouts == "true" else None,
                    sources=sources,
                    seed=seed,
                    device=device,
                )
                summary = reconstruct_scene(scene, pred, rec_config, progress=False).summary
                per_scene.append(evaluate_reconstruction(pred, scene))
                _log(
                    progress,
                    f"{method}: scene {k + 1}/{len(scenes)} ({scene.name}, {len(summary.panoramas)} views) "
                    f"in {time.perf_counter() - t_scene:.1f} s",
                )
            timings[method] = time.perf_counter() - t0
            pooled.append(merge_results(per_scene, method=method))
            _log(progress, f"{method}: {len(scenes)} scenes in {timings[method]:.1f} s")
        fused = _fuse_all(work, [s.name for s in scenes], [m for m in methods if m in fuse], "fused", fuse_options)
        pooled += fused
        views_total = pooled[0]["count"]
        table = summarise(pooled) + "\n\nMedians:\n\n" + summarise(pooled, stat="median")
        if fused:
            table += "\nFused rooms (one polygon per room, against the true room):\n\n" + _room_lines(fused) + "\n"
        table += "\n" + METRIC_LEGEND
        result = {
            "settings": {
                "rooms": rooms,
                "views": list(views),
                "height": height,
                "preset": preset,
                "seed": seed,
                "layouts": layouts,
                "sources": sources,
                "methods": list(methods),
                "fuse": [m for m in methods if m in fuse],
                "fuse_options": dict(fuse_options or {}),
                "method_options": {m: {k: str(v) for k, v in o.items()} for m, o in (method_options or {}).items()},
                "device": device,
            },
            "panoramas": views_total,
            "generate_s": round(t_gen, 2),
            "reconstruct_s": {m: round(t, 2) for m, t in timings.items()},
            "s_per_view": {m: round(t / max(views_total, 1), 3) for m, t in timings.items()},
            "results": {r["method"]: _brief(r) for r in pooled},
            "table": table,
        }
        (work / "table.md").write_text(table + "\n")
        (work / "metrics.json").write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
        shown = scenes[:6]  # every room of a small demo; a large benchmark shows its first six
        draw_top_views(
            [(sc, {m: work / "pred" / m / sc.name for m in methods}) for sc in shown], work / "reconstruction.png"
        )
        if report:
            t0 = time.perf_counter()
            names = [s.name for s in scenes]
            write_demo_reports(work, names, list(methods), [m for m in methods if m in fuse], progress=progress)
            _log(progress, f"reports: {len(names)} scenes in {time.perf_counter() - t0:.1f} s")
        _final_paths(work, out)
    return result


def _final_paths(work: Path, out: Path) -> None:
    """Name ``out``, not the hidden staging folder ``work``, in the summaries written inside it (the staging
    folder is renamed to ``out`` when the demo is complete, so its name would point nowhere)."""
    old, new = json.dumps(str(work))[1:-1], json.dumps(str(out))[1:-1]
    for path in sorted(work.glob("*/*/*/summary.json")):
        text = path.read_text(encoding="utf-8")
        if old in text:
            path.write_text(text.replace(old, new), encoding="utf-8")


def _log(progress: bool, line: str) -> None:
    """One progress line of the demo on stderr (stdout holds only the result)."""
    if progress:
        print(f"[demo] {line}", file=sys.stderr, flush=True)


def write_demo_reports(
    root: Path, scene_names: Sequence[str], methods: Sequence[str], fused: Sequence[str], progress: bool = False
) -> Path:
    """``root/report/<scene>/index.html`` per scene (:func:`~layoutmvs.report.build.write_report`) and
    ``root/report/index.html`` linking them.

    Each scene's report shows the photometric reconstruction (fused when it was, else the first method's),
    compared with every method's per-view reconstruction.
    """
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.report.build import write_report
    from layoutmvs.report.html import esc, figure, href, page, section

    main_method = "photometric" if "photometric" in methods else methods[0]
    links = []
    for k, name in enumerate(scene_names):
        _log(progress, f"report {k + 1}/{len(scene_names)}: {name}")
        main = root / ("fused" if main_method in fused else "pred") / main_method / name
        others = [root / "pred" / m / name for m in methods if root / "pred" / m / name != main]
        write_report(main, root / "report" / name, scene_dir=root / "scenes" / name, compare=others)
        links.append(f'<li><a href="{href(f"{name}/index.html")}">{esc(name)}</a></li>')
    body = "<ul>\n" + "\n".join(links) + "\n</ul>\n"
    sections = [section("scenes", "Scenes", body)]
    toc = [("scenes", "Scenes")]
    results = []  # the demo's own results, copied beside the reports (the report folder holds all it shows)
    for name, what in (("table.md", "every method's metrics"), ("reconstruction.png", "top views of the rooms")):
        if (root / name).is_file():
            shutil.copyfile(root / name, root / "report" / name)
            results.append(f'<li><a href="{href(name)}">{esc(name)}</a>: {esc(what)}</li>')
    if results:
        body = "<ul>\n" + "\n".join(results) + "\n</ul>\n"
        if (root / "report" / "reconstruction.png").is_file():
            body += figure("reconstruction.png", "each method's floor polygons over the true rooms (top view)")
        sections.append(section("results", "Results", body))
        toc.append(("results", "Results"))
    html_text = page("layoutmvs demo reports", [f"methods: {', '.join(methods)}"], toc, sections)
    (root / "report" / "index.html").write_text(html_text, encoding="utf-8")
    return root / "report" / "index.html"


def _brief(r: dict[str, Any]) -> dict[str, Any]:
    out = {"mean": r["mean"], "median": r["median"], "count": r["count"]}
    if "room_mean" in r:
        out["room_mean"] = r["room_mean"]
    return out


def _room_lines(fused: Sequence[dict[str, Any]]) -> str:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.eval.markdown import md_cell

    return "\n".join(
        f"- {md_cell(r['method'])}: fused rooms' 2D IoU {r['room_mean']['iou_2d']:.3f}, "
        f"3D IoU {r['room_mean']['iou_3d']:.3f}"
        for r in fused
    )


def _fuse_all(
    root: Path, scene_names: Sequence[str], methods: Sequence[str], tag: str, fuse_options: dict[str, Any] | None
) -> list[dict[str, Any]]:
    """Fuse ``root/pred/<method>/<scene>`` into ``root/<tag>/<method>/<scene>``, evaluate, pool per method."""
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.eval.layout3d_eval import evaluate_reconstruction, merge_results
    from layoutmvs.fusion.fuse import fuse_reconstruction

    pooled = []
    for method in methods:
        per_scene = []
        for name in scene_names:
            out = root / tag / method / name
            fuse_reconstruction(root / "pred" / method / name, out, overwrite=True, **(fuse_options or {}))
            per_scene.append(evaluate_reconstruction(out, root / "scenes" / name))
        pooled.append(merge_results(per_scene, method=f"{method}+fusion"))
    return pooled


def fuse_benchmark(
    bench_dir: str | Path,
    methods: Sequence[str] | None = None,
    tag: str = "fused",
    **fuse_options: Any,
) -> dict[str, Any]:
    """Fuse an existing :func:`compare_methods` output again (other settings), evaluate, tabulate.

    Args:
        bench_dir: a :func:`compare_methods` output folder (``scenes/``, ``pred/<method>/<scene>/``).
        methods: methods to fuse (default: every method under ``pred/``).
        tag: the fused reconstructions go to ``bench_dir/<tag>/<method>/<scene>`` (replaced), the
            results to ``bench_dir/<tag>.json`` and ``bench_dir/<tag>.md``.
        fuse_options: :func:`~layoutmvs.fusion.fuse.fuse_records` parameters.

    Returns:
        ``{"settings", "results": {method and method+fusion: mean / median / count / room_mean}, "table"}``.
    """
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.eval.layout3d_eval import evaluate_reconstruction, merge_results, summarise
    from layoutmvs.io.atomic import atomic_write
    from layoutmvs.io.outdir import check_output, read_manifest, write_manifest

    root = Path(bench_dir)
    if not (root / "scenes").is_dir() or not (root / "pred").is_dir():
        raise FileNotFoundError(f"bench_dir {str(root)!r}: expected a `layoutmvs demo` output (scenes/ and pred/)")
    manifest = read_manifest(root)
    if manifest is None or manifest["layoutmvs_output"] != "demo":
        raise ValueError(f"bench_dir {str(root)!r}: is not a folder that `layoutmvs demo` wrote (no demo manifest)")
    check_output(root, "demo", overwrite=True, what="bench_dir")  # it holds nothing the user added
    # the demo's own folders and files: fused/ may be re-fused (the default), the others never replaced
    reserved = ("scenes", "pred", "report", "metrics", "table", "reconstruction")
    if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,63}", tag or "") or tag in reserved:
        raise ValueError(
            f"tag: {tag!r} is not a usable name (letters, digits and _.+-, at most 64, not one of the demo's own "
            f"{', '.join(reserved)})"
        )
    have = sorted(p.name for p in (root / "pred").iterdir() if p.is_dir())
    methods = list(methods) if methods else have
    missing = [m for m in methods if m not in have]
    if missing:
        raise ValueError(f"methods: {missing} have no reconstructions under {root / 'pred'} (there: {have})")
    scene_names = sorted(p.name for p in (root / "scenes").iterdir() if (p / "scene.json").is_file())
    base = []
    for method in methods:
        base.append(
            merge_results(
                [evaluate_reconstruction(root / "pred" / method / n, root / "scenes" / n) for n in scene_names],
                method=method,
            )
        )
    fused = _fuse_all(root, scene_names, methods, tag, fuse_options)
    rows = [r for pair in zip(base, fused, strict=True) for r in pair]
    table = summarise(rows) + "\nMedians:\n\n" + summarise(rows, stat="median")
    table += "\nFused rooms (one polygon per room, against the true room):\n\n" + _room_lines(fused) + "\n"
    result = {
        "settings": {"bench_dir": str(root), "methods": methods, "tag": tag, "fuse_options": fuse_options},
        "scenes": len(scene_names),
        "results": {r["method"]: _brief(r) for r in rows},
        "table": table,
    }
    for name, text in ((f"{tag}.md", table), (f"{tag}.json", json.dumps(result, indent=2, sort_keys=True) + "\n")):
        atomic_write(root / name, text)  # a reader never sees half a table
    write_manifest(root, "demo")  # the demo folder now also holds what this wrote
    return result
