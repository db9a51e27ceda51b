"""Drawing a 2D layout over its panorama with matplotlib: the one overlay of the project.

:func:`boundary_polylines` gives the ceiling-wall and floor-wall boundaries as polylines in the
panorama's pixels (docs/design.md: ``u`` along columns, ``v`` along rows, pixel centres at ``j + 0.5``):
the layout's own per-column boundaries when it has them, else the projected 3D wall lines
(:func:`~layoutmvs.layout.lift.corners_to_boundaries`). :func:`draw_layout` plots them (and the corner
columns, and optionally wall labels) on a matplotlib ``Axes`` whose data coordinates are those pixels;
:func:`overlay_layout` renders an image with a layout drawn on it at the image's own size (the
synthetic previews and the notebooks use it; :mod:`layoutmvs.report` draws on its own figures).

matplotlib is imported only when drawing, with the Agg canvas (no display, no global pyplot state).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .layout2d import Layout2D

__all__ = ["boundary_rows", "boundary_polylines", "wall_label_points", "draw_layout", "overlay_layout"]


def boundary_rows(layout: Layout2D) -> tuple[np.ndarray, np.ndarray]:
    """Per-column ``(v_ceiling, v_floor)`` rows ``(W,)`` of the layout's boundaries at ``u = j + 0.5``.

    The layout's own boundaries when set, else the projected 3D wall lines; a layout that cannot be
    lifted (:func:`~layoutmvs.layout.lift.layout_to_room` raises) falls back to straight image lines
    between its corners (wrapping around the seam).
    """
    if layout.ceiling_boundary is not None and layout.floor_boundary is not None:
        return layout.ceiling_boundary, layout.floor_boundary
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from .lift import corners_to_boundaries

    try:
        return corners_to_boundaries(layout)
    except ValueError:
        W = layout.width
        u = np.arange(W) + 0.5
        c = layout.corners[np.argsort(layout.corners[:, 0] % W)]
        us = np.r_[c[-1, 0] - W, c[:, 0] % W, c[0, 0] + W]
        vc = np.interp(u, us, np.r_[c[-1, 1], c[:, 1], c[0, 1]])
        vf = np.interp(u, us, np.r_[c[-1, 2], c[:, 2], c[0, 2]])
        return vc, vf


def boundary_polylines(
    layout: Layout2D, max_jump: float | None = None, rows: tuple[np.ndarray, np.ndarray] | None = None
) -> dict[str, list[np.ndarray]]:
    """The boundaries as polylines of ``(n, 2)`` pixel ``(u, v)`` points, one point per column centre.

    A polyline is cut where the row jumps by more than ``max_jump`` pixels between neighbouring
    columns (an occluding wall's edge; default ``height / 8``), so no line is drawn across the jump.
    ``rows``: the layout's :func:`boundary_rows`, when the caller has them already.

    Returns:
        ``{"ceiling": [...], "floor": [...]}``.
    """
    jump = layout.height / 8 if max_jump is None else float(max_jump)
    u = np.arange(layout.width) + 0.5
    out: dict[str, list[np.ndarray]] = {}
    for name, row in zip(("ceiling", "floor"), boundary_rows(layout) if rows is None else rows, strict=True):
        cuts = np.flatnonzero(np.abs(np.diff(row)) > jump) + 1
        out[name] = [np.stack([uu, vv], 1) for uu, vv in zip(np.split(u, cuts), np.split(row, cuts), strict=True)]
    return out


def wall_label_points(
    layout: Layout2D, rows: tuple[np.ndarray, np.ndarray] | None = None
) -> list[tuple[int, float, float]]:
    """Per layout wall ``i`` (element ``2 + i``): ``(i, u, v)``, a point just above its floor boundary at the
    wall's middle column (walls seen over fewer than 4 columns are left out); ``rows`` as for
    :func:`boundary_polylines`."""
    W = layout.width
    _, vf = boundary_rows(layout) if rows is None else rows
    out = []
    for i in range(layout.num_corners):
        u0, u1 = layout.corners[i, 0], layout.corners[(i + 1) % layout.num_corners, 0]
        span = (u1 - u0) % W
        if span < 4:
            continue
        u = (u0 + span / 2) % W
        out.append((i, float(u), float(vf[min(int(u), W - 1)]) - 0.04 * layout.height))
    return out


def draw_layout(
    ax: Any,
    layout: Layout2D,
    colour: Any = "red",
    linestyle: str = "-",
    linewidth: float = 1.5,
    label: str | None = None,
    corners: bool = True,
    wall_labels: bool = False,
    scale: float = 1.0,
    antialiased: bool = True,
    corner_colours: tuple[Any, Any] | None = None,
) -> None:
    """Plot ``layout`` on ``ax`` (data coordinates: the pixels of an image ``scale`` times the layout's size).

    Boundaries as lines (:func:`boundary_polylines`), corner columns as dotted vertical lines
    (``corner_colours`` ``(visible, occluded)``, default ``colour`` and grey), and with ``wall_labels``
    the element index ``E2, E3...`` of each wall (elements 0 and 1 are the ceiling and the floor).
    """
    seen, hidden = corner_colours if corner_colours is not None else (colour, "0.6")
    rows = boundary_rows(layout)  # once: without the layout's own boundaries they are projected (the slow part)
    lines = boundary_polylines(layout, rows=rows)
    first = True
    for poly in lines["ceiling"] + lines["floor"]:
        ax.plot(
            poly[:, 0] * scale,
            poly[:, 1] * scale,
            color=colour,
            linestyle=linestyle,
            linewidth=linewidth,
            label=label if first else None,
            antialiased=antialiased,
        )
        first = False
    if corners:
        assert layout.occluded is not None  # Layout2D.__post_init__ sets it
        for (u, vc, vf), occ in zip(layout.corners, layout.occluded, strict=True):
            u = (u % layout.width) * scale
            ax.plot(
                [u, u],
                [vc * scale, vf * scale],
                color=hidden if occ else seen,
                linestyle=":",
                linewidth=max(linewidth * 0.7, 0.5),
                antialiased=antialiased,
            )
    if wall_labels:
        for i, u, v in wall_label_points(layout, rows):
            ax.text(
                u * scale,
                v * scale,
                f"E{2 + i}",
                color="white",
                fontsize=7,
                ha="center",
                va="bottom",
                bbox={"boxstyle": "round,pad=0.15", "fc": colour, "ec": "none", "alpha": 0.8},
            )


def overlay_layout(
    image: np.ndarray, layout: Layout2D, colour: Any = (1.0, 0.0, 0.0), corners: bool = True
) -> np.ndarray:
    """Copy of ``image`` ``(H, W, 3)`` uint8 with ``layout`` drawn on it: the boundaries in ``colour`` (red),
    with ``corners`` the corner columns (yellow; cyan: occluded); 1-pixel lines, no antialiasing.

    The layout may refer to another size than the image (it is scaled). Rendered by matplotlib (Agg) at
    exactly ``H x W`` pixels.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image: expected shape (H, W, 3), got {img.shape}")
    H, W = img.shape[:2]
    dpi = 100
    fig = Figure(figsize=(W / dpi, H / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.imshow(img, extent=(0, W, H, 0), interpolation="nearest")
    draw_layout(
        ax,
        layout,
        colour,
        linewidth=72 / dpi,
        corners=corners,
        scale=W / layout.width,
        antialiased=False,
        corner_colours=((1.0, 1.0, 0.0), (0.0, 1.0, 1.0)),
    )
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_axis_off()
    canvas.draw()  # type: ignore[no-untyped-call]  # matplotlib's Agg backend is unannotated
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()  # type: ignore[no-untyped-call]  # likewise
