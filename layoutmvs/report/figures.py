"""The report's pictures, drawn with matplotlib (Agg canvas, no pyplot state) and saved as PNG, or as JPEG
for those drawn over a photograph (:func:`save_figure`: the path's suffix says which).

Every function takes the output path and plain arrays / dicts and returns the path. Panorama pictures
use the panorama's pixels as data coordinates (docs/design.md), so a layout drawn with
:func:`~layoutmvs.layout.draw.draw_layout` lies where it projects.

Text from the inputs (panorama ids, method and room names, labels) is drawn as it is (:func:`plain`:
a ``$`` never starts matplotlib's math mode, so no name can make a figure fail to draw).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any, cast

import numpy as np

from layoutmvs.io.png16 import PNG_COMPRESS_LEVEL
from layoutmvs.layout.draw import draw_layout
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.text import CAMERA_HEIGHTS, SHORT_UNIT_LEGEND, length, terminal, unit_name

__all__ = [
    "area_unit",
    "fmt_length",
    "length_unit",
    "lengths_in",
    "METHOD_COLOURS",
    "TRUE_COLOUR",
    "new_figure",
    "save_figure",
    "panorama_figure",
    "range_error_figure",
    "cost_curve_figure",
    "floor_plan_figure",
    "mesh_figure",
    "error_histogram_figure",
    "compare_panorama_figure",
    "draw_room_solve",
    "room_solve_figure",
    "plain",
]

_UNIT: ContextVar[str] = ContextVar("layoutmvs_report_length_unit", default="m")


def length_unit() -> str:
    """The unit of the lengths on the pictures and pages being drawn, in words: ``"m"``, ``"camera heights"``,
    ``"unknown units"`` (:func:`lengths_in`, :func:`layoutmvs.text.unit_name`)."""
    return unit_name(_UNIT.get())


def area_unit() -> str:
    """The unit of areas: ``"m²"``, ``"camera heights²"``, ``"unknown units²"``."""
    return f"{length_unit()}²"


def fmt_length(x: Any, digits: int = 2, short: bool = False) -> str:
    """A length in the report's unit (:func:`layoutmvs.text.length`): ``1.58 m``, ``1.58 camera heights``
    (``1.58 ch`` when ``short``; the floor plans say what ``ch`` is), ``1.58 (unknown units)``."""
    return length(x, _UNIT.get(), digits, short)


@contextmanager
def lengths_in(units: str) -> Iterator[None]:
    """Draw with lengths in the scene's ``units`` (``m``, ``camera-heights``, ``unknown``:
    ``Scene.units``); a report of a capture in camera heights never says m."""
    token = _UNIT.set(units)
    try:
        yield
    finally:
        _UNIT.reset(token)


#: Line width (points) of the 2D layouts drawn over a panorama.
LAYOUT_LINE_WIDTH = 1.6

#: Colour-blind-safe colours (Okabe-Ito) for the methods of a page, in order.
METHOD_COLOURS = ("#d55e00", "#0072b2", "#009e73", "#cc79a7", "#e69f00", "#56b4e9", "#f0e442", "#000000")
TRUE_COLOUR = "#00e5ff"
_DPI = 100


def plain(text: Any) -> str:
    """``str(text)`` for matplotlib, drawn literally: ``$`` escaped (no math mode), controls shown as escapes
    (:func:`layoutmvs.text.terminal`; newlines kept)."""
    s = "\n".join(terminal(line) for line in str(text).split("\n"))
    return s.replace("$", "\\$")  # matplotlib shows ``\$`` of a text without math as ``$``


def new_figure(width_in: float, height_in: float) -> Any:
    """A matplotlib ``Figure`` on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


#: JPEG quality of the pictures drawn over a photograph (``.jpg``: the panoramas with their layouts);
#: chroma kept at full resolution (4:4:4), so a thin coloured line keeps its colour.
JPEG_QUALITY = 85


def save_figure(fig: Any, path: str | Path, tight: bool = False) -> Path:
    """Write ``fig`` as PNG, or as JPEG when ``path`` ends in ``.jpg`` (no timestamp in the file); ``tight``:
    the picture grows to hold every text drawn outside the axes (a legend beside them is never cut).

    The figure is drawn on its Agg canvas and written with Pillow, opaque RGB (the figure's own white
    background: no alpha channel), PNG at :data:`PNG_COMPRESS_LEVEL`, JPEG at :data:`JPEG_QUALITY`."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    jpeg = path.suffix.lower() in (".jpg", ".jpeg")
    options: dict[str, Any] = (
        {"format": "JPEG", "quality": JPEG_QUALITY, "subsampling": 0}
        if jpeg
        else {"format": "PNG", "compress_level": PNG_COMPRESS_LEVEL}
    )
    if tight:  # the tight box is savefig's; Pillow's options pass through it
        options.pop("format")
        fig.savefig(
            path, dpi=_DPI, metadata={"Software": None}, bbox_inches="tight", pad_inches=0.15, pil_kwargs=options
        )
        return path
    fig.set_dpi(_DPI)
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    Image.fromarray(np.ascontiguousarray(rgba[..., :3])).save(path, **options)
    return path


def _background(ax: Any, image: np.ndarray | None, rng: np.ndarray | None, H: int, W: int) -> None:
    """The panorama (or, without one, the predicted layout range) filling ``[0, W] x [0, H]``."""
    if image is not None:
        if image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3:  # opaque RGBA: matplotlib takes
            image = np.dstack([image, np.full(image.shape[:2], 255, np.uint8)])  # it as is, twice as fast as RGB
        ax.imshow(image, extent=(0, W, H, 0), interpolation="bilinear")
    elif rng is not None:
        r = np.where(rng > 0, rng, np.nan)
        ax.imshow(r, extent=(0, W, H, 0), cmap="Greys", interpolation="nearest")
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_xticks([])
    ax.set_yticks([])


def panorama_figure(
    path: str | Path,
    image: np.ndarray | None,
    layouts: Sequence[tuple[Layout2D, str, str, str]],
    title: str,
    rng: np.ndarray | None = None,
    width_in: float = 10.0,
) -> Path:
    """The panorama with layouts drawn over it.

    Args:
        image: ``(h, 2h, 3)`` uint8 or ``None`` (then the layout range ``rng`` is the background).
        layouts: ``(layout, colour, linestyle, label)``; the first one gets its walls labelled ``E2...``.
    """
    H, W = layouts[0][0].height, layouts[0][0].width
    fig = new_figure(width_in, width_in / 2 + 0.6)
    ax = fig.add_axes((0.01, 0.02, 0.98, 0.98 * (width_in / 2) / (width_in / 2 + 0.6)))
    _background(ax, image, rng, H, W)
    for k, (lay, colour, style, label) in enumerate(layouts):
        lw = LAYOUT_LINE_WIDTH
        draw_layout(ax, lay, colour, style, lw, plain(label), corners=True, wall_labels=k == 0, scale=W / lay.width)
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=len(layouts), frameon=False, fontsize=9)
    fig.text(0.99, 0.985, plain(title), ha="right", va="top", fontsize=10)
    return save_figure(fig, path)


def range_error_figure(path: str | Path, pred: np.ndarray, gt: np.ndarray, title: str) -> Path:
    """Predicted layout range and its error against the truth (m), where the truth is known."""
    from matplotlib.colors import TwoSlopeNorm

    known = gt > 0
    err = np.where(known, pred - gt, np.nan)
    lim = float(np.nanpercentile(np.abs(err), 99)) if known.any() else 1.0
    lim = max(lim, 0.05)
    fig = new_figure(10.0, 3.1)
    axes = fig.subplots(1, 2)
    im0 = axes[0].imshow(np.where(pred > 0, pred, np.nan), cmap="viridis", interpolation="nearest")
    axes[0].set_title(f"predicted layout range ({length_unit()})", fontsize=9)
    fig.colorbar(im0, ax=axes[0], fraction=0.046, pad=0.02)
    im1 = axes[1].imshow(err, cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -lim, lim), interpolation="nearest")
    axes[1].set_title(f"range error: predicted - true ({length_unit()}); grey: no truth", fontsize=9)
    axes[1].set_facecolor("0.8")
    fig.colorbar(im1, ax=axes[1], fraction=0.046, pad=0.02)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(plain(title), fontsize=10)
    fig.subplots_adjust(left=0.01, right=0.95, top=0.84, bottom=0.03, wspace=0.12)
    return save_figure(fig, path)


def cost_curve_figure(
    path: str | Path,
    curves: Sequence[tuple[np.ndarray, np.ndarray] | None],
    names: Sequence[str],
    final: Sequence[float],
    measured: Sequence[bool],
    truth: Mapping[int, float] | None = None,
    reuse: dict[Any, Any] | None = None,
) -> Path:
    """One small plot per element: cost against the camera-frame plane distance, the distance the
    reconstruction kept (solid line) and, where known, the true one (dashed).

    ``reuse``: a dict the caller keeps between pictures (one report's). A figure of the same element count
    and unit is drawn again in place of a new one: its axes and their ticks are made once, the larger part
    of such a picture's cost. Its artists are removed and its data limits forgotten, so every axis is scaled
    again from the new curves alone and the picture is the one a new figure gives
    (tests/report/test_figures_reuse.py). A picture with an element without a curve (whose axis limits a new
    figure takes from matplotlib's defaults) is always drawn on a new figure."""
    n = len(curves)
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    key = ("cost_curves", n, _UNIT.get())
    if any(c is None for c in curves):
        reuse = None
    kept = reuse.get(key) if reuse is not None else None
    if kept is None:
        fig = new_figure(2.5 * cols, 1.9 * rows + 0.3)
        axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
        for k, ax in enumerate(axes):
            if k >= n:
                ax.set_axis_off()
                continue
            ax.tick_params(labelsize=7)
            ax.set_xlabel(f"distance ({length_unit()})", fontsize=7)
        axes[0].set_ylabel("cost", fontsize=7)
        fig.subplots_adjust(left=0.06, right=0.99, top=0.9, bottom=0.15, hspace=0.8, wspace=0.3)
        if reuse is not None:
            reuse[key] = (fig, axes)
    else:
        fig, axes = kept
        for ax in axes[:n]:  # the previous picture's artists out, its data limits forgotten
            for artist in [*ax.lines, *ax.texts]:
                artist.remove()
            if ax.get_legend() is not None:
                ax.get_legend().remove()
            ax.relim()
    for k, ax in enumerate(axes[:n]):
        c = curves[k]
        if c is not None:
            ax.plot(c[0], c[1], color="0.2", linewidth=1.2)
        else:
            ax.text(0.5, 0.5, "no curve", ha="center", va="center", transform=ax.transAxes, fontsize=8)
        ax.axvline(final[k], color=METHOD_COLOURS[0], linewidth=1.2, label="kept")
        if truth and k in truth:
            ax.axvline(truth[k], color="black", linestyle="--", linewidth=1.0, label="true")
        ax.set_title(plain(f"{names[k]} ({'measured' if measured[k] else 'inferred'})"), fontsize=8)
    axes[0].legend(fontsize=6, frameon=False)
    return save_figure(fig, path)


def _edge_lengths(poly: np.ndarray) -> np.ndarray:
    return cast(np.ndarray, np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1))


def _save_plan(fig: Any, ax: Any, path: str | Path, title: str, margins: float) -> Path:
    """A top view's axes finished (equal scale, grid, world x / y in :func:`length_unit`, legend, title), saved."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(margins)
    ax.grid(True, linewidth=0.3)
    ax.set_xlabel(f"x ({length_unit()})")
    ax.set_ylabel(f"y ({length_unit()})")
    handles, labels = ax.get_legend_handles_labels()
    if _UNIT.get() == CAMERA_HEIGHTS:  # the short unit of the wall labels, explained
        handles.append(ax.plot([], [], linestyle="none")[0])
        labels.append(SHORT_UNIT_LEGEND)
    labels = [_wrap(t, _LEGEND_WIDTH) for t in labels]
    ax.legend(handles, labels, fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    ax.set_title(plain(title), fontsize=10)
    return save_figure(fig, path, tight=True)


#: Characters per line of a legend entry beside a top view (longer ones wrap, never cut).
_LEGEND_WIDTH = 36


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width, break_long_words=True, break_on_hyphens=False)) or text


def floor_plan_figure(
    path: str | Path,
    rooms: Sequence[tuple[str, str, Mapping[str, Any]]],
    cameras: Mapping[str, Sequence[float] | np.ndarray],
    view_polygons: Sequence[np.ndarray] = (),
    true_rooms: Sequence[np.ndarray] = (),
    title: str = "",
    lengths: bool = True,
) -> Path:
    """Top view (world xy, m): fused rooms (``(label, colour, room)``, with each wall's length), the views'
    own floor polygons (dotted), the true rooms (dashed) and the cameras."""
    fig = new_figure(9.0, 6.0)
    ax = fig.add_axes((0.08, 0.08, 0.62, 0.84))
    for poly in view_polygons:
        p = np.vstack([poly, poly[:1]])
        ax.plot(p[:, 0], p[:, 1], color="0.6", linewidth=0.8, linestyle=":")
    for k, poly in enumerate(true_rooms):
        p = np.vstack([poly, poly[:1]])
        ax.plot(p[:, 0], p[:, 1], color="black", linewidth=1.4, linestyle="--", label="true room" if k == 0 else None)
    for label, colour, room in rooms:
        poly = np.asarray(room["floor_polygon"], dtype=np.float64)
        ax.fill(poly[:, 0], poly[:, 1], color=colour, alpha=0.12)
        p = np.vstack([poly, poly[:1]])
        ax.plot(p[:, 0], p[:, 1], color=colour, linewidth=2.0, label=plain(label))
        if not lengths:
            continue
        centre = poly.mean(axis=0)
        for i, wall in enumerate(_edge_lengths(poly)):
            mid = (poly[i] + poly[(i + 1) % len(poly)]) / 2
            out = mid - centre
            out = out / max(float(np.linalg.norm(out)), 1e-9)
            ax.annotate(
                fmt_length(wall, short=True),
                mid,
                xytext=(out[0] * 14, out[1] * 14),
                textcoords="offset points",
                ha="center",
                va="center",
                fontsize=8,
                color=colour,
            )
    for name, (x, y) in cameras.items():
        ax.plot([x], [y], "o", color="#c0392b", markersize=6)
        ax.annotate(plain(name), (x, y), xytext=(5, 5), textcoords="offset points", fontsize=8)
    return _save_plan(fig, ax, path, title, 0.12)


def mesh_figure(
    path: str | Path,
    meshes: Sequence[tuple[np.ndarray, Sequence[Sequence[int]]]],
    cameras: Mapping[str, Sequence[float] | np.ndarray],
    views: Sequence[tuple[float, float]] = ((-60, 30), (30, 30), (120, 30), (-90, 80)),
) -> Path:
    """The fused rooms' mesh (:func:`~layoutmvs.fusion.export.room_mesh`) from a few viewpoints
    ``(azimuth, elevation)`` degrees: walls shaded by direction, the floor brown, no ceiling (so one sees
    in), cameras red."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = new_figure(9.0, 7.0)
    pts = np.concatenate([v for v, _ in meshes] + ([np.asarray(list(cameras.values()))] if cameras else []))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for k, (azim, elev) in enumerate(views):
        ax = fig.add_subplot(2, (len(views) + 1) // 2, k + 1, projection="3d")
        for verts, faces in meshes:
            n = len(verts) // 2
            floor = [verts[list(f)] for f in faces if len(f) == 3 and max(f) < n]
            walls = [verts[list(f)] for f in faces if len(f) == 4]
            shade = []
            for w in walls:
                d = w[3, :2] - w[0, :2]
                shade.append(0.45 + 0.4 * abs(np.cos(np.arctan2(d[1], d[0]) - np.radians(azim + 45))))
            ax.add_collection3d(Poly3DCollection(floor, facecolors="#b08a5a", edgecolors="none", alpha=0.9))
            ax.add_collection3d(
                Poly3DCollection(
                    walls,
                    facecolors=[(s * 0.75, s * 0.82, s) for s in shade],
                    edgecolors="#1f4e8c",
                    linewidths=0.6,
                    alpha=0.55,
                )
            )
        for name, (x, y, z) in cameras.items():
            ax.scatter([x], [y], [z], color="#c0392b", s=12, depthshade=False)
            if k == 0:
                ax.text(x, y, z, plain(f" {name}"), fontsize=7)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-3)))
        ax.view_init(elev=elev, azim=azim)
        ax.tick_params(labelsize=6)
        ax.set_title(f"azimuth {azim:g}, elevation {elev:g} deg", fontsize=8)
    fig.subplots_adjust(left=0.0, right=1.0, top=0.95, bottom=0.02, wspace=0.05, hspace=0.15)
    return save_figure(fig, path)


def error_histogram_figure(path: str | Path, errors: Mapping[str, np.ndarray], xlabel: str) -> Path:
    """Step histograms of per-pixel range errors (m), one per method, on shared symmetric bins."""
    fig = new_figure(10.0, 3.6)
    ax = fig.add_axes((0.07, 0.15, 0.55, 0.78))
    pooled = np.concatenate([np.abs(e) for e in errors.values() if e.size] or [np.ones(1)])
    lim = max(float(np.percentile(pooled, 98)), 0.05)
    bins = np.linspace(-lim, lim, 61)
    for k, (name, e) in enumerate(errors.items()):
        if not e.size:
            continue
        rmse = float(np.sqrt(np.mean(e**2)))
        counts, _ = np.histogram(np.clip(e, -lim, lim), bins=bins, density=True)
        ax.stairs(
            counts,
            bins,
            linewidth=1.5,
            color=METHOD_COLOURS[k % len(METHOD_COLOURS)],
            label=plain(f"{name} (RMS {fmt_length(rmse, 3)}, {e.size} px)"),
        )
    ax.axvline(0.0, color="0.3", linewidth=0.8)
    ax.set_xlabel(plain(xlabel))
    ax.set_ylabel("density")
    ax.legend(fontsize=8, frameon=False, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    return save_figure(fig, path, tight=True)


def compare_panorama_figure(
    path: str | Path,
    image: np.ndarray | None,
    rows: Sequence[tuple[str, Layout2D, str, np.ndarray]],
    truth: Layout2D | None,
    true_range: np.ndarray | None,
    width_in: float = 10.0,
) -> Path:
    """One panorama, one row per method: its 2D layout (and the true one, dashed) over the image, and
    its layout range error against the truth (without truth: its layout range).

    Args:
        rows: ``(title, layout, colour, layout range (H, W))`` per method.
    """
    from matplotlib.colors import TwoSlopeNorm

    H, W = rows[0][1].height, rows[0][1].width
    h_in = width_in / 4 + 0.35
    fig = new_figure(width_in, h_in * len(rows))
    axes = fig.subplots(len(rows), 2, squeeze=False)
    if true_range is not None:
        known = true_range > 0
        errs = [np.where(known, r - true_range, np.nan) for *_, r in rows]
        lim = max(float(np.nanpercentile(np.abs(np.concatenate([e.ravel() for e in errs])), 99)), 0.05)
    top = max(float(np.max(r)) for *_, r in rows)
    for k, (title, lay, colour, rng) in enumerate(rows):
        ax, ax_r = axes[k]
        _background(ax, image, rng, H, W)
        if truth is not None:
            draw_layout(ax, truth, TRUE_COLOUR, "--", 1.1, None, corners=False, scale=W / truth.width)
        draw_layout(ax, lay, colour, "-", 1.3, None, corners=False, scale=W / lay.width)
        ax.set_title(plain(title), fontsize=8, loc="left")
        if true_range is not None:
            im = ax_r.imshow(errs[k], cmap="RdBu_r", norm=TwoSlopeNorm(0.0, -lim, lim), interpolation="nearest")
            ax_r.set_facecolor("0.8")
            ax_r.set_title(f"range error ({length_unit()}): predicted - true", fontsize=8, loc="left")
        else:
            im = ax_r.imshow(np.where(rng > 0, rng, np.nan), cmap="viridis", vmin=0, vmax=top, interpolation="nearest")
            ax_r.set_title(f"layout range ({length_unit()})", fontsize=8, loc="left")
        fig.colorbar(im, ax=ax_r, fraction=0.046, pad=0.02).ax.tick_params(labelsize=7)
        ax_r.set_xticks([])
        ax_r.set_yticks([])
    fig.subplots_adjust(left=0.01, right=0.97, top=1 - 0.3 / h_in / len(rows), bottom=0.01, hspace=0.25, wspace=0.05)
    return save_figure(fig, path)


#: What :func:`draw_room_solve` draws per view: ``(pano id, colour, camera xy, prior (N, 2, 2) or None,
#: measured (N, 2, 2))``, segments in world xy.
RoomSolveView = tuple[str, str, "Sequence[float] | np.ndarray", "np.ndarray | None", np.ndarray]


def draw_room_solve(
    ax: Any, views: Sequence[RoomSolveView], planes: Sequence[tuple[str, np.ndarray, bool]] = ()
) -> list[Any]:
    """Draw a room of the room solve on ``ax`` (world xy): the room's planes (``(label, (2, 2) segment, shared)``)
    as grey lines, thick where several views share the plane, each view's walls at the prior distances
    (dashed) and measured (solid) in its colour, and the cameras.

    Returns:
        The wall and plane lines drawn (matplotlib ``Line2D``), each with a ``gid``: ``"plane:<label>"``,
        ``"measured:<pano id>:<k>"`` or ``"prior:<pano id>:<k>"`` for wall ``k`` of the view (element ``2 + k``).
    """
    lines = []
    named: set[bool] = set()
    for label, seg, shared in planes:
        legend = "a plane several views share" if shared else "a plane one view sees"
        (line,) = ax.plot(
            seg[:, 0],
            seg[:, 1],
            color="0.35",
            linewidth=7.0 if shared else 3.0,
            alpha=0.35,
            solid_capstyle="butt",
            gid=f"plane:{label}",
            **({"label": legend} if shared not in named else {}),
        )
        named.add(shared)
        lines.append(line)
    for j, (pid, colour, cam, prior, measured) in enumerate(views):
        thin = max(0.7, 2.2 - 0.45 * j)  # where the views agree the later (thinner) lines leave the earlier seen
        for kind, segs, style, width in (("prior", prior, "--", min(thin, 1.3)), ("measured", measured, "-", thin)):
            if segs is None:
                continue
            for k, seg in enumerate(segs):
                kw = {"label": plain(f"{pid}: {kind}")} if k == 0 else {}
                (line,) = ax.plot(
                    seg[:, 0],
                    seg[:, 1],
                    color=colour,
                    linestyle=style,
                    linewidth=width,
                    gid=f"{kind}:{pid}:{k}",
                    **kw,
                )
                lines.append(line)
        ax.plot([cam[0]], [cam[1]], "o", color=colour, markersize=6, markeredgecolor="black", markeredgewidth=0.6)
        ax.annotate(plain(pid), (cam[0], cam[1]), xytext=(5, 5), textcoords="offset points", fontsize=8)
    return lines


def room_solve_figure(
    path: str | Path, views: Sequence[RoomSolveView], planes: Sequence[tuple[str, np.ndarray, bool]], title: str = ""
) -> Path:
    """Top view of one room of the room solve (:func:`draw_room_solve`), axes in :func:`length_unit`."""
    fig = new_figure(9.0, 6.0)
    ax = fig.add_axes((0.08, 0.08, 0.62, 0.84))
    draw_room_solve(ax, views, planes)
    return _save_plan(fig, ax, path, title, 0.1)
