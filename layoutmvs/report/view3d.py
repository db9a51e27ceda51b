"""One self-contained interactive 3D page of a reconstruction: ``layoutmvs view`` (docs/design.md, "The 3D view").

The page (``DIR/index.html``, the folder's only file besides its manifest) shows, in the world frame:

* the **fused rooms** (:func:`layoutmvs.fusion.formats.room_solid`: the closed meshes the GLB export
  writes, translucent) with their outlines, one legend entry per room;
* **each view's own layout**: its floor polygon at its floor height, its ceiling polygon and its wall
  planes (the prism of its layout, before fusion), one legend entry per view;
* the **cameras**: each panorama's position, named, with a short line along its heading (the direction of
  the image's centre column).

Orbit (drag), zoom (scroll), pan (right-drag), hover for the figures; a legend click hides or shows one
room or view, and the buttons show a whole layer (all, rooms, views, cameras). The page is drawn by
plotly.js, **vendored into the page** from the ``plotly`` pip package's offline bundle
(``plotly.offline.get_plotlyjs()``, about 4.8 MB): nothing is fetched when it is viewed (its
Content-Security-Policy, ``default-src 'none'``, forbids it), so it opens from disk, offline, anywhere.
The scene's data is embedded as JSON (``<script type="application/json" id="layoutmvs-view-data">``, every
``<`` written ``\\u003c``); every string in it that plotly shows as text is HTML-escaped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from layoutmvs.formats.record_types import ViewRecord
from layoutmvs.fusion.formats import FusedScene, read_fused, require, room_figures, room_solid
from layoutmvs.io.outdir import check_output, staged_output
from layoutmvs.text import area, html_text, length, unit_name

__all__ = ["VIEW_KIND", "VIEW_WRITTEN_BY", "ViewWritten", "view_data", "view_figure", "view_page", "write_view"]


@dataclass(frozen=True)
class ViewWritten:
    """:func:`write_view`: the page's folder, ``index`` and size in ``bytes``, the rooms and views it shows,
    its units (and their note), and whether the reconstruction was fused for the page (``fused_here``)."""

    out: str
    index: str
    bytes: int
    rooms: list[str]
    views: list[str]
    units: str
    units_note: str
    fused_here: bool


#: The manifest kind of a ``layoutmvs view`` folder.
VIEW_KIND = "view"
VIEW_WRITTEN_BY = "layoutmvs view"
_ROOM_COLOUR = "#4c78a8"
_VIEW_COLOURS = ("#e45756", "#f58518", "#54a24b", "#b279a2", "#eeca3b", "#72b7b2", "#ff9da6", "#9d755d")
_LAYERS = ("rooms", "views", "cameras")
#: The first view's eye, relative to the scene's box (plotly's default is (1.25, 1.25, 1.25), close enough that
#: a long scene's ends and its axis labels run off the frame): farther, and a little lower.
_EYE = (1.7, 1.7, 1.15)
#: A room's name longer than this is numbered in the legend (the table of the page names it).
_LABEL_CHARS = 24
_CSP = (
    "default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; style-src 'unsafe-inline'; "
    "img-src data: blob:; font-src data:; worker-src blob:"
)


def _esc(x: Any) -> str:
    return html_text(x)  # layoutmvs.text: controls and bidi shown as escapes, then HTML (plotly reads HTML)


def _loop(poly: np.ndarray, z: float) -> list[list[float | None]]:
    """x, y, z lists of a closed polygon at height ``z`` (then a gap)."""
    ring = np.vstack([poly, poly[:1]])
    return [[*map(float, ring[:, 0]), None], [*map(float, ring[:, 1]), None], [*([float(z)] * len(ring)), None]]


def _prism_lines(poly: np.ndarray, z0: float, z1: float) -> list[list[float | None]]:
    """x, y, z lists (``None``: a gap) of a prism's edges: floor loop, ceiling loop, the vertical corners."""
    xs, ys, zs = _loop(poly, z0)
    for part in (_loop(poly, z1),):
        xs, ys, zs = xs + part[0], ys + part[1], zs + part[2]
    for x, y in poly:
        xs += [float(x), float(x), None]
        ys += [float(y), float(y), None]
        zs += [float(z0), float(z1), None]
    return [xs, ys, zs]


def _wall_mesh(poly: np.ndarray, z0: float, z1: float) -> dict[str, list[float] | list[int]]:
    """A Mesh3d's vertices and triangles of a prism's walls (two triangles per polygon edge)."""
    n = len(poly)
    x = [float(v) for v in np.r_[poly[:, 0], poly[:, 0]]]
    y = [float(v) for v in np.r_[poly[:, 1], poly[:, 1]]]
    z = [float(z0)] * n + [float(z1)] * n
    i, j, k = [], [], []
    for a in range(n):
        b = (a + 1) % n
        i += [a, a]
        j += [b, n + b]
        k += [n + b, n + a]
    return {"x": x, "y": y, "z": z, "i": i, "j": j, "k": k}


def _view_polygon(rec: ViewRecord) -> np.ndarray:
    return np.asarray(rec.floor_polygon, dtype=np.float64).reshape(-1, 2)


def view_data(fused: FusedScene) -> dict[str, Any]:
    """What the page shows, as plain JSON: the rooms (with their figures) and the views (position, heading,
    floor / ceiling height, floor polygon, camera height), in the scene's units."""
    rooms = []
    for room in fused.rooms:
        fig = room_figures(room)
        rooms.append(
            {
                "id": str(room["id"]),
                "views": list(room.get("views", [])),
                "floor_z": fig.floor_z,
                "ceiling_z": fig.ceiling_z,
                "floor_polygon": [[float(x), float(y)] for x, y in room["floor_polygon"]],
                "area": fig.area,
                "ceiling_height": fig.ceiling_height,
            }
        )
    views = []
    for rec in fused.recon.views:
        heading = np.asarray(rec.T_world_cam, dtype=np.float64)[:3, 0]
        views.append(
            {
                "id": rec.pano_id,
                "position": [float(c) for c in rec.position],
                "heading": [float(c) for c in heading],
                "floor_z": float(rec.floor_z),
                "ceiling_z": float(rec.ceiling_z),
                "camera_height": float(rec.camera_height),
                "floor_polygon": _view_polygon(rec).tolist(),
            }
        )
    return {
        "written_by": VIEW_WRITTEN_BY,
        "name": fused.name,
        "units": fused.units,
        "units_note": fused.units_note,
        "fused_here": fused.fused_here,
        "rooms": rooms,
        "views": views,
    }


def _room_traces(data: dict[str, Any], fused: FusedScene, u: str | None) -> list[dict[str, Any]]:
    traces = []
    for k, (room, info) in enumerate(zip(fused.rooms, data["rooms"], strict=True)):
        verts, tri, _ = room_solid(room)
        name = _esc(info["id"])
        hover = f"{name}<br>{_esc(area(info['area'], u))}, ceiling {_esc(length(info['ceiling_height'], u))}"
        group = f"room-{k}"
        traces.append(
            {
                "type": "mesh3d",
                "name": f"room {name}" if len(name) <= _LABEL_CHARS else f"room {k + 1}",
                "legendgroup": group,
                "x": verts[:, 0].tolist(),
                "y": verts[:, 1].tolist(),
                "z": verts[:, 2].tolist(),
                "i": tri[:, 0].tolist(),
                "j": tri[:, 1].tolist(),
                "k": tri[:, 2].tolist(),
                "color": _ROOM_COLOUR,
                "opacity": 0.18,
                "flatshading": True,
                "hovertext": hover,
                "hoverinfo": "text",
                "showlegend": True,
                "meta": {"layer": "rooms", "id": info["id"]},
            }
        )
        xs, ys, zs = _prism_lines(np.asarray(info["floor_polygon"]), info["floor_z"], info["ceiling_z"])
        traces.append(
            {
                "type": "scatter3d",
                "mode": "lines",
                "name": f"room {name} outline",
                "legendgroup": group,
                "showlegend": False,
                "x": xs,
                "y": ys,
                "z": zs,
                "line": {"color": "#1f3b63", "width": 4},
                "hovertext": hover,
                "hoverinfo": "text",
                "meta": {"layer": "rooms", "id": info["id"]},
            }
        )
    return traces


def _view_traces(data: dict[str, Any], u: str | None) -> list[dict[str, Any]]:
    traces = []
    for k, v in enumerate(data["views"]):
        colour = _VIEW_COLOURS[k % len(_VIEW_COLOURS)]
        poly = np.asarray(v["floor_polygon"], dtype=np.float64)
        name = _esc(v["id"])
        hover = f"view {k + 1}: {name}, its own layout<br>camera height {_esc(length(v['camera_height'], u, 3))}"
        group = f"view-{k}"
        xs, ys, zs = _prism_lines(poly, v["floor_z"], v["ceiling_z"])
        traces.append(
            {
                "type": "scatter3d",
                "mode": "lines",
                "name": f"view {k + 1}",  # the number the camera is labelled with; the page's table names it
                "legendgroup": group,
                "showlegend": True,
                "x": xs,
                "y": ys,
                "z": zs,
                "line": {"color": colour, "width": 3, "dash": "dash"},
                "hovertext": hover,
                "hoverinfo": "text",
                "meta": {"layer": "views", "id": v["id"]},
            }
        )
        traces.append(
            {
                "type": "mesh3d",
                "name": f"view {name} walls",
                "legendgroup": group,
                "showlegend": False,
                **_wall_mesh(poly, v["floor_z"], v["ceiling_z"]),
                "color": colour,
                "opacity": 0.1,
                "flatshading": True,
                "hovertext": hover,
                "hoverinfo": "text",
                "meta": {"layer": "views", "id": v["id"]},
            }
        )
    return traces


def _camera_traces(data: dict[str, Any], u: str | None, reach: float) -> list[dict[str, Any]]:
    views = data["views"]
    pos = np.asarray([v["position"] for v in views], dtype=np.float64).reshape(-1, 3)
    hover = [
        f"camera {k + 1}: {_esc(v['id'])}<br>({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) {_esc(unit_name(u))}"
        f"<br>camera height {_esc(length(v['camera_height'], u, 3))}"
        for k, (v, p) in enumerate(zip(views, pos, strict=True))
    ]
    xs: list[float | None] = []
    ys: list[float | None] = []
    zs: list[float | None] = []
    for v, p in zip(views, pos, strict=True):
        h = np.asarray(v["heading"], dtype=np.float64)
        tip = p + h / max(float(np.linalg.norm(h)), 1e-12) * reach
        xs += [float(p[0]), float(tip[0]), None]
        ys += [float(p[1]), float(tip[1]), None]
        zs += [float(p[2]), float(tip[2]), None]
    return [
        {
            "type": "scatter3d",
            "mode": "markers+text",
            "name": "cameras",
            "legendgroup": "cameras",
            "x": pos[:, 0].tolist(),
            "y": pos[:, 1].tolist(),
            "z": pos[:, 2].tolist(),
            "text": [str(k + 1) for k in range(len(views))],  # short: the page's table gives each number's id
            "textposition": "top center",
            "marker": {"size": 5, "color": "#222222", "symbol": "diamond"},
            "hovertext": hover,
            "hoverinfo": "text",
            "meta": {"layer": "cameras"},
        },
        {
            "type": "scatter3d",
            "mode": "lines",
            "name": "camera headings",
            "legendgroup": "cameras",
            "showlegend": False,
            "x": xs,
            "y": ys,
            "z": zs,
            "line": {"color": "#222222", "width": 5},
            "hoverinfo": "skip",
            "meta": {"layer": "cameras"},
        },
    ]


def view_figure(fused: FusedScene, data: dict[str, Any] | None = None) -> dict[str, Any]:
    """The plotly figure (``{"data": [...], "layout": {...}}``, plain JSON) of the page, checked by plotly's
    figure validation."""
    go = require("plotly.graph_objects", "view", "layoutmvs view")
    data = view_data(fused) if data is None else data
    u = fused.units
    pts = [p for r in data["rooms"] for p in r["floor_polygon"]] + [v["position"][:2] for v in data["views"]]
    xy = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    reach = max(0.1 * float(np.linalg.norm(xy.max(axis=0) - xy.min(axis=0))), 0.1) if len(xy) else 0.5
    traces = _room_traces(data, fused, u) + _view_traces(data, u) + _camera_traces(data, u, reach)
    buttons = [{"label": "all", "method": "restyle", "args": [{"visible": [True] * len(traces)}]}]
    for layer in _LAYERS:
        visible = [t["meta"]["layer"] == layer for t in traces]
        buttons.append({"label": layer, "method": "restyle", "args": [{"visible": visible}]})
    layout = {
        "title": {"text": f"{_esc(fused.name)}: {len(data['rooms'])} room(s), {len(data['views'])} view(s)"},
        "autosize": True,  # fills #view (the page sizes it to the window, and resizes the plot with it)
        "scene": {
            "aspectmode": "data",
            "camera": {"eye": dict(zip("xyz", _EYE, strict=True)), "center": {"x": 0, "y": 0, "z": 0}},
            "xaxis": {"title": {"text": f"x ({_esc(unit_name(u))})"}},
            "yaxis": {"title": {"text": f"y ({_esc(unit_name(u))})"}},
            "zaxis": {"title": {"text": f"z ({_esc(unit_name(u))})"}},
        },
        "legend": {
            "groupclick": "togglegroup",
            "itemsizing": "constant",
            "bgcolor": "rgba(255,255,255,0.75)",
            "x": 1.0,
            "xanchor": "right",
            "y": 1.0,
            "yanchor": "top",
        },
        # the legend and the buttons lie over the plot, never push its margins: the scene fills the frame
        "margin": {"l": 0, "r": 0, "t": 40, "b": 0, "autoexpand": False},
        "updatemenus": [
            {
                "type": "buttons",
                "direction": "right",
                "x": 0.0,
                "y": 1.0,
                "xanchor": "left",
                "yanchor": "top",
                "buttons": buttons,
            }
        ],
    }
    fig = go.Figure(data=traces, layout=layout)  # validates every property (a typo is an error, not ignored)
    out = fig.to_plotly_json()
    return cast(  # a JSON object
        "dict[str, Any]",
        json.loads(json.dumps({"data": out["data"], "layout": out["layout"]}, default=_plain, allow_nan=False)),
    )


def _plain(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, tuple):
        return list(x)
    raise TypeError(f"not JSON: {type(x).__name__}")


def _script_json(obj: Any) -> str:
    """JSON safe inside ``<script>``: every ``<`` (and U+2028 / U+2029) escaped."""
    text = json.dumps(obj, allow_nan=False, separators=(",", ":"), default=_plain)
    return text.replace("<", "\\u003c").replace("\u2028", "\\u2028").replace("\u2029", "\\u2029")


def view_page(fused: FusedScene, plotly_js: str | None = None) -> str:
    """The page's HTML (see the module docstring); ``plotly_js``: the bundle (default: plotly's offline one)."""
    if plotly_js is None:
        plotly_js = require("plotly.offline", "view", "layoutmvs view").get_plotlyjs()
    if "</script" in plotly_js.lower():
        raise ValueError("the plotly.js bundle holds '</script': it cannot be inlined")
    data = view_data(fused)
    figure = view_figure(fused, data)
    notes = [f"lengths in {fused.units_note}", f"source: {fused.recon.folder}"]
    if fused.fused_here:
        notes.append("rooms fused for this page with `layoutmvs fuse`'s defaults (the folder holds per-view layouts)")
    meta = "".join(f"<p class=meta>{_esc(n)}</p>" for n in notes)
    payload = _script_json({**data, "figure": figure})
    # the plot fills #view, which fills the window below the heading; resized with the window. The page writes
    # what it drew into <body data-drawn="..."> (the plot's and its frame's sizes), which the browser test reads.
    script = (
        "(function(){var d=JSON.parse(document.getElementById('layoutmvs-view-data').textContent);"
        "var el=document.getElementById('view');"
        "function box(e){var r=e.getBoundingClientRect();return [r.left,r.top,r.width,r.height].map(Math.round);}"
        "function mark(){var c=el.querySelector('.gl-container canvas')||el.querySelector('canvas');"
        "document.body.setAttribute('data-drawn',JSON.stringify({frame:box(el),"
        "svg:box(el.querySelector('svg.main-svg')),canvas:c?box(c):null}));}"
        "Plotly.newPlot(el,d.figure.data,d.figure.layout,"
        "{responsive:true,displaylogo:false,showSendToCloud:false,scrollZoom:true}).then(function(){"
        "Plotly.Plots.resize(el).then(mark);});"
        "window.addEventListener('resize',function(){Plotly.Plots.resize(el).then(mark);});})();"
    )
    rows = "".join(
        f"<tr><td>{k + 1}</td><td class=l>{_esc(v['id'])}</td><td>{_esc(length(v['camera_height'], fused.units, 3))}"
        "</td></tr>"
        for k, v in enumerate(data["views"])
    )
    cameras = (
        "<details><summary>the cameras: each number drawn is a panorama</summary>"
        f"<table><tr><th>camera</th><th class=l>panorama</th><th>camera height</th></tr>{rows}</table></details>"
    )
    return (
        "<!DOCTYPE html>\n<html lang=en>\n<head>\n<meta charset=utf-8>\n"
        f'<meta http-equiv="Content-Security-Policy" content="{_CSP}">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>layoutmvs view: {_esc(fused.name)}</title>\n"
        "<style>html,body{height:100%;margin:0}body{font-family:sans-serif;display:flex;flex-direction:column;"
        "box-sizing:border-box;padding:0.5em 1em}h1{font-size:1.2em;margin:0.2em 0}"
        ".meta{color:#555;margin:0.1em 0;font-size:0.9em}#view{flex:1 1 auto;min-height:420px;width:100%}"
        "table{border-collapse:collapse;font-size:0.85em;margin:0.3em 0}td,th{border:1px solid #bbb;"
        "padding:0.1em 0.5em;text-align:right}.l{text-align:left}details{font-size:0.9em}</style>\n"
        "</head>\n<body>\n"
        f"<h1>layoutmvs view: {_esc(fused.name)}</h1>\n{meta}\n"
        "<p class=meta>drag: orbit; scroll: zoom; right-drag: pan; a legend entry: hide or show it; "
        "the buttons: one layer; the numbers: the cameras (the table below names them)</p>\n"
        f"{cameras}\n"
        '<div id="view"></div>\n'
        f"<script>{plotly_js}</script>\n"
        f'<script type="application/json" id="layoutmvs-view-data">{payload}</script>\n'
        f"<script>{script}</script>\n</body>\n</html>\n"
    )


def write_view(
    recon_dir: str | Path,
    out_dir: str | Path,
    scene_dir: str | Path | None = None,
    overwrite: bool = False,
) -> ViewWritten:
    """Write ``out_dir/index.html`` (staged: the folder is complete or absent; manifest kind ``view``).

    Args:
        recon_dir: a ``layoutmvs fuse`` output, or a ``reconstruct`` output (fused here with the defaults).
        out_dir: the folder to write; replaced only with ``overwrite`` and only if ``layoutmvs view`` wrote it.
        scene_dir: the scene, for its units (default: the folder the summary names).

    Returns:
        :class:`ViewWritten` (``out``, ``index``, ``bytes``, ``rooms``, ``views``, ``units``, ``units_note``,
        ``fused_here``).
    """

    require("plotly", "view", "layoutmvs view")
    inputs = [recon_dir] + ([scene_dir] if scene_dir is not None else [])
    check_output(out_dir, VIEW_KIND, overwrite, inputs)  # before the reading
    fused = read_fused(recon_dir, scene_dir)
    inputs += fused.inputs  # the scene folder the summary names, found while reading, is an input too
    text = view_page(fused)
    with staged_output(out_dir, VIEW_KIND, overwrite, inputs=inputs) as tmp:
        (tmp / "index.html").write_text(text, encoding="utf-8")
    index = Path(out_dir) / "index.html"
    return ViewWritten(
        out=str(out_dir),
        index=str(index),
        bytes=index.stat().st_size,
        rooms=[str(r["id"]) for r in fused.rooms],
        views=list(fused.recon.ids),
        units=fused.units,
        units_note=fused.units_note,
        fused_here=fused.fused_here,
    )
