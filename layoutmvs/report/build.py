"""``layoutmvs report``: a static HTML page of a reconstruction (and of others to compare it with).

:func:`write_report` writes ``REPORT_DIR/index.html`` and its pictures ``REPORT_DIR/img/`` (matplotlib,
:mod:`layoutmvs.report.figures`: ``.jpg`` over a photograph, ``.png`` for the plots); the page has no script
and loads nothing but those files, so it opens from disk anywhere. It shows

* the run: method, per-view camera height / floor / ceiling, failures, warnings, the floor consensus;
* with a scene that has its rooms: the metrics (docs/design.md, "Metrics") and the histogram of the
  per-pixel range errors;
* per panorama: the image with the 2D layout used drawn over it (and the true one), each element's
  distance from the camera, measured / inferred flag and confidence, its cost curve when the method
  wrote one (``method_info.cost_curves``), and the range-error map when the truth is known;
* per room: the fused floor plan with the cameras and each wall's length, the ceiling height, area and
  perimeter, and the fused mesh (the OBJ's, :func:`~layoutmvs.fusion.export.room_mesh`) from four
  viewpoints;
* the room solve (:mod:`layoutmvs.report.room_plan`): per room each view's walls at the prior (dashed) and
  measured (solid) distances, the room's shared planes and the cameras, and a table of its planes; without a
  room solve, one note;
* with a scene ``layoutmvs register`` wrote (``registration.json``): the registration
  (:mod:`layoutmvs.report.registration`: the components, the pose graph over the plan, each kept pair's evidence);
* with ``compare``: every reconstruction side by side per panorama, their metrics table, their error
  histogram (without truth: the difference to the first reconstruction) and their fused floor plans.

The folder is written like every output (:mod:`layoutmvs.io.outdir`, kind ``"report"``): built aside,
swapped in whole, replaced only with ``overwrite`` and only when it is a report layoutmvs wrote.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from layoutmvs.eval.layout3d_eval import evaluate_reconstruction, evaluate_scene_layout
from layoutmvs.formats.plan import read_plan
from layoutmvs.formats.record_types import ViewRecord
from layoutmvs.fusion.export import room_mesh
from layoutmvs.fusion.plan_draw import camera_numbers, plan_svg
from layoutmvs.io.outdir import check_output, staged_output
from layoutmvs.text import unit_name

from . import figures as F
from .collect import (
    ReportedReconstruction,
    check_compare,
    cost_curves,
    element_camera_distances,
    find_scene,
    load_image,
    load_reconstruction,
    room_solve_data,
    view_truth,
)
from .html import esc, figure, fmt, note, page, section, table
from .registration import REGISTRATION_FILE, registration_section
from .room_plan import room_solve_section

__all__ = ["REPORT_KIND", "ReportWritten", "write_report"]


@dataclass(frozen=True)
class ReportWritten:
    """:func:`write_report`: the report folder and its ``index``, the ``figures`` written (relative paths), the
    ``panoramas`` and ``reconstructions`` (labels) shown, whether the ``ground_truth`` and the ``room_solve``
    are drawn, and the ``notes`` (what could not be shown, and why)."""

    out: str
    index: str
    figures: list[str]
    panoramas: list[str]
    reconstructions: list[str]
    ground_truth: bool
    room_solve: bool
    notes: list[str]


#: The manifest kind of a report folder.
REPORT_KIND = "report"
_METRIC_KEYS = ("depth_rmse", "scale_error", "coherency", "iou_2d", "iou_3d", "delta1")


def _metric_cols() -> list[tuple[str, str]]:
    """The metrics' column names, lengths in the report's unit (:func:`~layoutmvs.report.figures.length_unit`)."""
    u = F.length_unit()
    names = {"depth_rmse": f"depth RMSE ({u})", "scale_error": f"scale error ({u})", "coherency": f"coherency ({u})"}
    return [(k, names.get(k, {"iou_2d": "2D IoU", "iou_3d": "3D IoU"}.get(k, k))) for k in _METRIC_KEYS]


def _labels(recons: Sequence[ReportedReconstruction]) -> None:
    """Make the labels unique: the method, then the folder's name, then a number."""
    seen: dict[str, int] = {}
    for r in recons:
        seen[r.label] = seen.get(r.label, 0) + 1
    for r in recons:
        if seen[r.label] > 1:
            r.label = f"{r.label} ({r.folder.name})"
    names = [r.label for r in recons]
    for k, r in enumerate(recons):
        if names.count(r.label) > 1:
            r.label = f"{r.label} #{k + 1}"


def _element_names(record: ViewRecord) -> list[str]:
    return ["ceiling (E0)", "floor (E1)"] + [f"wall E{k}" for k in range(2, len(record.elements))]


def _evaluate(recon: ReportedReconstruction, scene: Any, scene_root: Path | None) -> tuple[dict[str, Any] | None, str]:

    if scene is None or not scene.rooms or scene_root is None:
        return None, ""
    try:
        ev = evaluate_reconstruction(recon.folder, scene_root)
    except ValueError as e:
        return None, f"not evaluated: {e}"
    if "rooms" not in ev and recon.scene_layout is not None:
        ev["rooms"] = evaluate_scene_layout(recon.scene_layout, scene)
    return ev, ""


def _range_errors(recon: ReportedReconstruction, truths: dict[str, Any]) -> np.ndarray:
    errs = []
    for pid in recon.records:
        t = truths.get(pid)
        if t is not None and t.layout_range is not None:
            known = t.layout_range > 0
            errs.append((recon.layout_range(pid) - t.layout_range)[known])
    return np.concatenate(errs) if errs else np.zeros(0)


def _overview(main: ReportedReconstruction, truths: dict[str, Any]) -> str:
    s = main.summary
    rows = []
    for pid, rec in main.records.items():
        t = truths[pid]
        n_meas = sum(e.measured for e in rec.elements)
        rows.append(
            [
                pid,
                fmt(rec.camera_height),
                fmt(t.camera_height),
                fmt(rec.floor_z),
                fmt(rec.ceiling_z),
                f"{n_meas} / {len(rec.elements)}",
                rec.layout_source or "-",
                ", ".join(rec.source_ids) or "-",
            ]
        )
    header = [
        "panorama",
        f"camera height ({F.length_unit()})",
        f"true ({F.length_unit()})",
        "floor z",
        "ceiling z",
        "measured",
        "2D layout",
        "sources",
    ]
    if all(t.camera_height is None for t in truths.values()):
        header.pop(2)
        rows = [r[:2] + r[3:] for r in rows]
    body = table(header, rows)
    for f in main.recon.failed:
        body += note(f"panorama {f.pano_id} failed: {f.error or '?'}")
    for w in s.warnings:
        body += note(f"warning: {w}")
    groups: Sequence[Any] = s.floor_consensus or []
    if groups:
        body += "<h3>Floor consensus across views</h3>\n"
        body += table(
            [
                "views",
                f"floor z ({F.length_unit()})",
                f"ceiling z ({F.length_unit()})",
                "used",
                "outliers",
                f"spread ({F.length_unit()})",
                "from",
            ],
            [
                [
                    ", ".join(g.get("views", [])),
                    fmt(g.get("floor_z")),
                    fmt(g.get("ceiling_z")),
                    ", ".join(g.get("used", [])) or "-",
                    ", ".join(g.get("outliers", [])) or "-",
                    fmt(g.get("spread")),
                    g.get("source", "-"),
                ]
                for g in groups
                if isinstance(g, dict)
            ],
        )
        body += note(
            "floor z / ceiling z of this table: the heights the floor consensus agreed for the group's views "
            "(before the room solve); the overview's floor z / ceiling z above are each record's final planes, "
            "after the room solve measured the ceiling again with the walls, so the two ceilings can differ."
        )
    return section("overview", "Overview", body)


def _metrics_rows(evals: Sequence[tuple[str, dict[str, Any]]]) -> list[list[str]]:
    rows = []
    for label, ev in evals:
        row = [label, str(ev["count"])] + [fmt(ev["mean"].get(k)) for k, _ in _metric_cols()]
        rooms = ev.get("rooms") or []
        row.append(fmt(sum(r["iou_2d"] for r in rooms) / len(rooms)) if rooms else "-")
        rows.append(row)
    return rows


def _metrics(main: ReportedReconstruction, ev: dict[str, Any], truths: dict[str, Any], img: Path) -> str:
    rows = [
        [r["pano_id"]] + [fmt(r.get(k)) for k, _ in _metric_cols()] + [fmt(r["camera_height"])] for r in ev["panoramas"]
    ]
    rows.append(["mean"] + [fmt(ev["mean"].get(k)) for k, _ in _metric_cols()] + ["-"])
    body = table(["panorama"] + [h for _, h in _metric_cols()] + [f"camera height ({F.length_unit()})"], rows)
    errs = _range_errors(main, truths)
    if errs.size:
        F.error_histogram_figure(
            img / "error_histogram.png", {main.label: errs}, f"range error: predicted - true ({F.length_unit()})"
        )
        body += figure("img/error_histogram.png", "Per-pixel layout range error over every panorama (clipped).")
    return section("metrics", "Metrics against the ground truth", body)


def _panorama(
    main: ReportedReconstruction,
    pid: str,
    scene: Any,
    truth: Any,
    img: Path,
    max_width: int,
    curve_notes: list[str],
    kept_figures: dict[Any, Any],
) -> str:
    rec = main.records[pid]
    lay = main.layouts[pid]
    image = load_image(scene, pid, max_width)
    rng = main.layout_range(pid)
    layouts = [(lay, F.METHOD_COLOURS[0], "-", f"2D layout used ({rec.layout_source or 'record'})")]
    if truth.layout is not None:
        layouts.append((truth.layout, F.TRUE_COLOUR, "--", truth.layout_label))
    title = f"{pid}: camera height {F.fmt_length(rec.camera_height, 3)}"
    F.panorama_figure(img / f"view_{pid}_layout.jpg", image, layouts, title, rng=rng)
    body = figure(
        f"img/view_{pid}_layout.jpg",
        f"{pid}: the 2D layout used (solid, walls labelled by element) "
        + ("and the true layout (dashed)" if truth.layout is not None else "")
        + ("" if image is not None else "; no scene: drawn over the predicted layout range"),
    )
    d_cam = element_camera_distances(rec)
    names = _element_names(rec)
    true_d = {}
    if truth.camera_height is not None:
        true_d = {0: truth.ceiling_above, 1: truth.camera_height}
    fused = (rec.fusion or {}).get("fused")
    rows = []
    for k, el in enumerate(rec.elements):
        row = [
            names[k],
            fmt(d_cam[k]),
            fmt(true_d.get(k)),
            "measured" if el.measured else "inferred",
            fmt(el.confidence),
        ]
        if isinstance(fused, list) and k < len(fused):
            row.append(fmt(bool(fused[k])))
        rows.append(row)
    header = [
        "element",
        f"distance from the camera ({F.length_unit()})",
        f"true ({F.length_unit()})",
        "measured / inferred",
        "confidence",
    ]
    if isinstance(fused, list):
        header.append("fused with other views")
    if not true_d:
        header.pop(2)
        rows = [r[:2] + r[3:] for r in rows]
    body += table(header, rows)
    fc = rec.method_info.get("floor_consensus")
    if isinstance(fc, dict) and fc.get("applied"):
        rescaled = fc.get("rescaled_elements")
        body += note(
            f"floor consensus: camera height {F.fmt_length(fc.get('camera_height_before'), 3)} on its own, "
            f"{F.fmt_length(rec.camera_height, 3)} with the other views; elements rescaled: "
            f"{', '.join(f'E{k}' for k in (rescaled if isinstance(rescaled, list) else [])) or 'none'}"
        )
    if rec.layout_sanitized is not None:
        body += note(f"the 2D layout was sanitized before use: {dict(rec.layout_sanitized)}")
    curves = cost_curves(rec)
    if curves is not None and len(curves) == len(rec.elements):
        measured = [e.measured for e in rec.elements]
        F.cost_curve_figure(
            img / f"view_{pid}_cost.png", curves, names, list(d_cam), measured, true_d, reuse=kept_figures
        )
        body += figure(
            f"img/view_{pid}_cost.png",
            f"{pid}: each element's photometric cost against its plane distance (coarse pass); solid: the "
            "distance kept (after refinement and the floor consensus)" + (", dashed: the truth" if true_d else ""),
        )
    elif not curve_notes:
        curve_notes.append(f"method {main.method!r} writes no cost curves (the photometric method does)")
    if truth.layout_range is not None:
        F.range_error_figure(img / f"view_{pid}_error.png", rng, truth.layout_range, pid)
        body += figure(f"img/view_{pid}_error.png", f"{pid}: predicted layout range and its error against the truth")
    return section(f"view-{pid}", f"Panorama {pid}", body, level=3)


def _room_table(scene_layout: dict[str, Any], scene: Any, room_eval: Sequence[dict[str, Any]]) -> str:
    from shapely.geometry import Polygon

    rows = []
    for room in scene_layout["rooms"]:
        poly = np.asarray(room["floor_polygon"], dtype=np.float64)
        lengths = np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)
        row = [
            room.get("id", "?"),
            ", ".join(room.get("views", [])),
            fmt(room["ceiling_z"] - room["floor_z"], 2),
            fmt(Polygon(poly).area, 2),
            fmt(float(lengths.sum()), 2),
            ", ".join(f"{x:.2f}" for x in lengths),
        ]
        match = [r for r in room_eval if r.get("fused_room") == room.get("id")]
        if scene is not None and scene.rooms:
            if match:
                true = scene.room(match[0]["room"])
                row += [
                    fmt(true.ceiling_z - true.floor_z, 2),
                    fmt(Polygon(true.floor_polygon).area, 2),
                    fmt(match[0]["iou_2d"]),
                ]
            else:
                row += ["-", "-", "-"]
        rows.append(row)
    header = [
        "room",
        "views",
        f"ceiling height ({F.length_unit()})",
        f"area ({F.area_unit()})",
        f"perimeter ({F.length_unit()})",
        f"wall lengths ({F.length_unit()})",
    ]
    if scene is not None and scene.rooms:
        header += [f"true ceiling height ({F.length_unit()})", f"true area ({F.area_unit()})", "2D IoU"]
    return table(header, rows, left=2)


def _rooms(main: ReportedReconstruction, scene: Any, ev: dict[str, Any] | None, img: Path) -> str:

    body = f'<p class="meta">{esc(main.fusion_note)}</p>\n'
    if main.scene_layout is None or not main.scene_layout.get("rooms"):
        return section("rooms", "Rooms", body + note("no fused room to show"))
    sl = main.scene_layout
    cams2 = {pid: r.position[:2] for pid, r in main.records.items()}
    cams3 = {pid: r.position for pid, r in main.records.items()}
    true_polys = [np.asarray(r.floor_polygon) for r in scene.rooms] if scene is not None else []
    view_polys = [r.floor_polygon for r in main.records.values()]
    rooms = [(str(r.get("id", k)), F.METHOD_COLOURS[k % len(F.METHOD_COLOURS)], r) for k, r in enumerate(sl["rooms"])]
    F.floor_plan_figure(img / "floor_plan.png", rooms, cams2, view_polys, true_polys, f"{main.label}: fused floor plan")
    truth_note = "dashed: the true rooms; " if true_polys else ""
    body += figure(
        "img/floor_plan.png",
        f"Fused floor plan (world xy, {F.length_unit()}) with each wall's length; dotted: the views' own floor "
        f"polygons; {truth_note}red: the cameras",
    )
    body += _room_table(sl, scene, (ev or {}).get("rooms", []))
    body += _storey_plan(main, img)
    meshes = [room_mesh(r) for r in sl["rooms"]]
    F.mesh_figure(img / "mesh.png", meshes, cams3)
    body += figure("img/mesh.png", "The fused mesh (scene_layout.obj's faces; ceiling left out) from four viewpoints")
    return section("rooms", "Rooms", body)


def _storey_plan(main: ReportedReconstruction, img: Path) -> str:
    """The storey plan (``plan.json`` of a fused folder) as drawn for ``floor_plan.svg``, and its panoramas' table."""

    path = main.folder / "plan.json"
    if main.fused_here or not path.is_file():
        return ""
    plan = read_plan(path)  # checked, as every reader of plan.json (formats.plan)
    if plan is None:
        return ""
    cams = {pid: r.position[:2] for pid, r in main.records.items()}
    (img / "plan.svg").write_text(plan_svg(plan, cams, title=main.label), encoding="utf-8")
    rows = [[str(k), pid, room] for k, pid, room in camera_numbers(plan, cams)]  # table() escapes
    return (
        "<h3>Storey plan</h3>\n"
        + figure(
            "img/plan.svg",
            "The storey plan (plan.json): walls with their thickness, openings, room areas, the "
            "outer walls' lengths and the cameras by number",
        )
        + table(["number", "panorama", "room"], rows, left=3)
    )


def _compare(
    recons: Sequence[ReportedReconstruction],
    evals: dict[str, dict[str, Any] | None],
    truths: dict[str, Any],
    scene: Any,
    img: Path,
    max_width: int,
) -> str:
    main = recons[0]
    colours = {r.label: F.METHOD_COLOURS[k % len(F.METHOD_COLOURS)] for k, r in enumerate(recons)}
    body = ""
    have = [(r.label, got) for r in recons if (got := evals.get(r.label)) is not None]
    if have:
        body += "<h3>Metrics</h3>\n" + table(
            ["reconstruction", "views"] + [h for _, h in _metric_cols()] + ["fused room 2D IoU"], _metrics_rows(have)
        )
        errs = {r.label: _range_errors(r, truths) for r in recons}
        xlabel = f"range error: predicted - true ({F.length_unit()})"
    else:
        body += note("no ground truth: the histogram shows each reconstruction's range minus the first one's")
        errs = {}
        for r in recons[1:]:
            diffs = [(r.layout_range(p) - main.layout_range(p))[main.layout_range(p) > 0] for p in main.records]
            errs[f"{r.label} - {main.label}"] = np.concatenate(diffs)
        xlabel = f"range difference to {main.label} ({F.length_unit()})"
    if any(e.size for e in errs.values()):
        F.error_histogram_figure(img / "compare_histogram.png", errs, xlabel)
        body += figure("img/compare_histogram.png", "Per-pixel layout range errors of every reconstruction")
    body += f"<h3>Camera heights ({F.length_unit()})</h3>\n"
    rows = []
    for pid in main.records:
        t = truths[pid]
        rows.append([pid, fmt(t.camera_height)] + [fmt(r.records[pid].camera_height) for r in recons])
    body += table(["panorama", "true"] + [r.label for r in recons], rows)
    rooms = []
    for r in recons:
        for room in (r.scene_layout or {}).get("rooms", []):
            rooms.append((f"{r.label}: {room.get('id', '?')}", colours[r.label], room))
    if rooms:
        cams = {pid: rec.position[:2] for pid, rec in main.records.items()}
        true_polys = [np.asarray(x.floor_polygon) for x in scene.rooms] if scene is not None else []
        F.floor_plan_figure(img / "compare_floor_plan.png", rooms, cams, (), true_polys, "fused floor plans", False)
        body += figure("img/compare_floor_plan.png", "Every reconstruction's fused rooms (dashed: the truth)")
    for pid in main.records:
        image = load_image(scene, pid, min(max_width, 768))
        rows_f = []
        for r in recons:
            ev = evals.get(r.label)
            extra = ""
            if ev is not None:
                row = next((x for x in ev["panoramas"] if x["pano_id"] == pid), None)
                if row is not None:
                    extra = f", depth RMSE {F.fmt_length(row['depth_rmse'], 3)}"
            title = f"{r.label}: camera height {F.fmt_length(r.records[pid].camera_height, 3)}{extra}"
            rows_f.append((title, r.layouts[pid], colours[r.label], r.layout_range(pid)))
        t = truths[pid]
        F.compare_panorama_figure(img / f"compare_{pid}.jpg", image, rows_f, t.layout, t.layout_range)
        body += figure(
            f"img/compare_{pid}.jpg",
            f"{pid}: each reconstruction's 2D layout"
            + (" (dashed: the truth)" if t.layout is not None else "")
            + (" and its range error" if t.layout_range is not None else " and its layout range"),
        )
    return section("compare", "Side by side", body)


def _shown(folder: str | Path, out_dir: str | Path) -> str:
    """``folder`` as the page names it: relative to the report folder (portable, and never the name of the
    hidden folder a command builds its output in)."""
    import os

    return os.path.relpath(Path(folder).resolve(), Path(out_dir).resolve())


def write_report(
    recon_dir: str | Path,
    out_dir: str | Path,
    scene_dir: str | Path | None = None,
    compare: Sequence[str | Path] = (),
    overwrite: bool = False,
    max_width: int = 1024,
) -> ReportWritten:
    """Write the report of ``recon_dir`` to ``out_dir`` (see the module docstring).

    Args:
        recon_dir: a reconstruction folder (``layoutmvs reconstruct`` or ``layoutmvs fuse``).
        out_dir: the report folder (created; replaced only with ``overwrite``).
        scene_dir: the scene it was made from (must match); default: the folder its summary names,
            when it still exists and matches.
        compare: other reconstructions of the same scene, shown side by side.
        overwrite: replace an existing report in ``out_dir``.
        max_width: the widest panorama picture (columns; larger images are shrunk).

    Returns:
        :class:`ReportWritten` (``out``, ``index``, ``figures``, ``panoramas``, ``reconstructions``,
        ``ground_truth``, ``room_solve``: whether the room solve is drawn, ``notes``).

    Raises:
        FileNotFoundError, ValueError: not a reconstruction, a scene or a compared reconstruction that
            does not match; :class:`~layoutmvs.io.outdir.OutputFolderError`: ``out_dir`` is in the way.
    """

    if int(max_width) < 64:
        raise ValueError(f"max_width: expected at least 64 columns, got {max_width}")
    inputs = [recon_dir, scene_dir, *compare]
    check_output(out_dir, REPORT_KIND, overwrite, inputs)  # before the (slower) reading
    main = load_reconstruction(recon_dir)
    scene, scene_root, scene_note = find_scene(main, scene_dir)
    if scene_root is not None:  # the page names folders relative to itself
        scene_note = scene_note.replace(repr(str(scene_root)), repr(_shown(scene_root, out_dir)))
    others = [load_reconstruction(c) for c in compare]
    for o in others:
        check_compare(main, o, scene)
    recons = [main, *others]
    _labels(recons)
    truths = {pid: view_truth(scene, pid, rec.image_size) for pid, rec in main.records.items()}
    solve, solve_why = room_solve_data(main)
    if solve is not None and solve.folder != main.folder:
        inputs.append(solve.folder)  # the records drawn come from there: never written into
    notes: list[str] = []
    # a capture whose poses are in camera heights is reported in camera heights, never in metres
    units = "m" if scene is None else scene.units  # read_scene mapped version 1's metadata.units
    with F.lengths_in(units), staged_output(out_dir, REPORT_KIND, overwrite, inputs=[*inputs, scene_root]) as tmp:
        img = tmp / "img"
        img.mkdir()
        evals: dict[str, dict[str, Any] | None] = {}
        for r in recons:
            evals[r.label], why = _evaluate(r, scene, scene_root)
            if why:
                notes.append(f"{r.label}: {why}")
        sections = [_overview(main, truths)]
        toc = [("overview", "Overview")]
        ev = evals[main.label]
        if ev is not None:
            sections.append(_metrics(main, ev, truths, img))
            toc.append(("metrics", "Metrics"))
        curve_notes: list[str] = []
        kept: dict[Any, Any] = {}  # the cost curves' figures, drawn again per panorama (F.cost_curve_figure)
        views = "".join(
            _panorama(main, pid, scene, truths[pid], img, int(max_width), curve_notes, kept) for pid in main.records
        )
        kept.clear()
        sections.append(section("panoramas", "Panoramas", "".join(note(n) for n in curve_notes) + views))
        toc.append(("panoramas", "Panoramas"))
        sections.append(_rooms(main, scene, ev, img))
        toc.append(("rooms", "Rooms"))
        rooms_of = {p.id: str(p.room) for p in scene.panoramas if p.room is not None} if scene is not None else {}
        sections.append(room_solve_section(solve, solve_why, img, rooms_of))
        toc.append(("room-solve", "Room solve"))
        if scene_root is not None and (scene_root / REGISTRATION_FILE).exists():  # a scene `layoutmvs register` wrote
            shown = _shown(scene_root / REGISTRATION_FILE, out_dir)
            reg_html, reg_notes = registration_section(scene_root, scene, img, shown)
            sections.append(reg_html)
            toc.append(("registration", "Registration"))
            notes += reg_notes
        if others:
            sections.append(_compare(recons, evals, truths, scene, img, int(max_width)))
            toc.append(("compare", "Side by side"))
        name = main.summary.scene_name or main.summary.scene_identity.get("name") or "?"
        seed = "-" if main.summary.seed is None else main.summary.seed
        meta = [
            f"reconstruction: {_shown(main.folder, out_dir)} (method {main.method}, seed {seed})",
            f"scene: {scene_note}",
            f"lengths in {unit_name(units)}",
        ]
        if scene is not None and scene.metadata.get("units_note"):
            meta.append(f"units: {scene.metadata['units_note']}")
        meta += [f"compared with: {_shown(o.folder, out_dir)} ({o.label})" for o in others]
        meta += notes
        meta.append(  # relative to the report: never the staging folder a demo or tour builds it in
            "interactive 3D view (rooms, views, cameras), from this report's folder: "
            f"layoutmvs view {_shown(main.folder, out_dir)} --out DIR"
        )
        html_text = page(f"layoutmvs report: {name}", meta, toc, sections)
        (tmp / "index.html").write_text(html_text, encoding="utf-8")
        written = sorted(p.relative_to(tmp).as_posix() for p in img.iterdir())
    out = Path(out_dir)
    return ReportWritten(
        out=str(out),
        index=str(out / "index.html"),
        figures=written,
        panoramas=list(main.records),
        reconstructions=[r.label for r in recons],
        ground_truth=any(t.layout_range is not None for t in truths.values()),
        room_solve=solve is not None,
        notes=notes,
    )
