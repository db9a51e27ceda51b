"""The report's "Registration" section: how ``layoutmvs register`` placed the panoramas (``registration.json``
of the scene folder; docs/design.md, "Registration: poses from the panoramas alone").

* a summary line (panoramas registered of the total, the components and their sizes, the units, the seconds
  per panorama), a table of the components and one of the unregistered panoramas with their ``why``, and one
  of the kept and dropped pairs;
* the **pose graph over the plan** (``img/registration_graph.png``): every registered camera at its position
  (``x``, ``y`` of its component's frame, times the camera height in metres, plus its component's ``offset_x``:
  the components laid along +x as the scene folder lays them), its id and its heading, and the kept pairs as
  lines styled by how each was accepted (:func:`acceptance`), the dropped ones dashed grey;
* **per kept pair, the evidence** (at most :data:`MAX_EVIDENCE`: the cross-room and open-floor pairs first, then
  the strongest by margin; ``img/registration_pair_<k>.png``): the two panoramas and *B seen from A through the
  floor plane* (:func:`floor_warp`), with the pair's numbers.

:func:`read_registration` reads the file with the bounded JSON reader and checks every field it uses; a file
that cannot be read or is malformed makes the section one note naming the file and what is wrong.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from layoutmvs.io.jsonfile import read_json_file
from layoutmvs.text import unit_name

from . import figures as F
from .collect import load_image
from .html import esc, figure, fmt, note, section, table

__all__ = [
    "MAX_EVIDENCE",
    "REGISTRATION_FILE",
    "RegCamera",
    "RegPairRow",
    "RegistrationRead",
    "acceptance",
    "evidence_pairs",
    "floor_warp",
    "pose_graph_figure",
    "read_registration",
    "registration_section",
]

REGISTRATION_FILE = "registration.json"
#: The most kept pairs whose evidence the section draws.
MAX_EVIDENCE = 12
#: The widest panorama of the evidence pictures (columns).
EVIDENCE_WIDTH = 512

#: How a pair was accepted (:func:`acceptance`) -> (legend entry, colour, line style, line width).
STYLES: dict[str, tuple[str, str, str, float]] = {
    "floor-search": ("floor search alone", F.METHOD_COLOURS[1], "-", 2.0),
    "layouts-agree": ("floor search, the layouts agree", F.METHOD_COLOURS[2], "-", 2.6),
    "loop": ("floor search, a loop of three closes", F.METHOD_COLOURS[3], "-", 2.0),
    "open-floor": ("floor search, an open floor", F.METHOD_COLOURS[4], "-", 2.0),
    "layouts": ("the layouts' own pair step", F.METHOD_COLOURS[0], "-", 2.0),
    "cross-room": ("cross-room (through a doorway)", F.METHOD_COLOURS[7], "-.", 2.0),
    "features": ("feature matches, two rooms", F.METHOD_COLOURS[2], "-.", 2.0),
    "other": ("kept (other)", F.METHOD_COLOURS[5], "-", 1.5),
    "dropped": ("dropped by the cycle check", "0.6", "--", 1.2),
}


@dataclass(frozen=True)
class RegCamera:
    """A registered panorama on the plan: ``x``, ``y`` in the scene's unit (its component's offset added)."""

    id: str
    component: int
    x: float
    y: float
    yaw_deg: float


@dataclass(frozen=True)
class RegPairRow:
    """A pair of ``registration.json`` (``yaw_deg`` / ``t``: its first hypothesis, B's pose in A's frame,
    camera heights; ``None`` without one)."""

    a: str
    b: str
    status: str
    kind: str | None
    why: str
    score: float | None
    margin: float | None
    ratio: float | None
    yaw_deg: float | None
    t: tuple[float, float] | None
    floor_z: float | None
    accepted_by: str | None = None


@dataclass(frozen=True)
class RegistrationRead:
    """``registration.json``, checked: ``components`` ``(id, panoramas)``, the ``cameras`` by id, the
    ``unregistered`` ``(id, why)``, the ``pairs``, the panoramas' ``total``, ``units`` and ``seconds_per_panorama``."""

    units: str
    camera_height: float | None
    components: list[tuple[int, list[str]]]
    cameras: dict[str, RegCamera]
    unregistered: list[tuple[str, str]]
    pairs: list[RegPairRow]
    total: int
    seconds_per_panorama: float | None


#: What drawing a record's numbers may raise (each turned into a note).
_DRAWING = (ValueError, OverflowError, FloatingPointError)
#: The largest magnitude of a number read (the writer caps the ratio there; a tour is never that wide).
_LIMIT = 1e6


def _number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v) and abs(v) <= _LIMIT


def _get(obj: Any, key: str, kind: type, where: str, optional: bool = False) -> Any:
    """``obj[key]`` checked to be a ``kind`` (``float``: a number of at most :data:`_LIMIT`), else one line."""
    if not isinstance(obj, Mapping):
        raise ValueError(f"{where}: expected an object, got {type(obj).__name__}")
    v = obj.get(key)
    if v is None and optional:
        return None
    if kind is float:
        if not _number(v):
            raise ValueError(f"{where}: {key!r} must be a number of at most {_LIMIT:g}, got {v!r:.40}")
        return float(cast(float, v))
    if isinstance(v, bool) and kind is int or not isinstance(v, kind):
        raise ValueError(f"{where}: {key!r} must be {kind.__name__}, got {v!r:.40}")
    return v


def read_registration(path: str | Path) -> RegistrationRead:
    """Read and check ``registration.json`` (every field the section uses).

    Raises:
        ValueError, OSError: the file cannot be read, is not JSON, or a field is missing or of the wrong type
            (the message names the field).
    """
    data = read_json_file(path, "registration record", expect=dict)
    units = _get(data, "units", str, "the record")
    height = _get(data, "camera_height", float, "the record", optional=True)
    if height is not None and height <= 0:
        raise ValueError(f"the record: 'camera_height' must be positive, got {height!r}")
    scale = height if units == "m" and height is not None else 1.0
    comps, offsets = [], {}
    for k, c in enumerate(_get(data, "components", list, "the record")):
        cid = _get(c, "id", int, f"components[{k}]")
        panos = _get(c, "panoramas", list, f"components[{k}]")
        if not all(isinstance(p, str) for p in panos):
            raise ValueError(f"components[{k}]: 'panoramas' must be a list of ids")
        comps.append((cid, list(panos)))
        offsets[cid] = _get(c, "offset_x", float, f"components[{k}]", optional=True) or 0.0
    cameras, unregistered = {}, []
    rows = _get(data, "panoramas", list, "the record")
    for k, p in enumerate(rows):
        where = f"panoramas[{k}]"
        pid = _get(p, "id", str, where)
        if not _get(p, "registered", bool, where):
            unregistered.append((pid, str(p.get("why") or "-")))
            continue
        comp = _get(p, "component", int, where)
        if comp not in offsets:
            raise ValueError(f"{where}: component {comp} is not in 'components'")
        x, y = (_get(p, key, float, where) for key in ("x", "y"))
        yaw = _get(p, "yaw_deg", float, where, optional=True) or 0.0
        cameras[pid] = RegCamera(pid, comp, scale * x + offsets[comp], scale * y, yaw)
    pairs = []
    for k, q in enumerate(_get(data, "pairs", list, "the record")):
        where = f"pairs[{k}]"
        hyps = _get(q, "hypotheses", list, where, optional=True) or []
        yaw_deg = t = floor_z = None
        if hyps:
            h = hyps[0]
            yaw_deg = _get(h, "yaw_deg", float, f"{where}.hypotheses[0]")
            tt = _get(h, "t", list, f"{where}.hypotheses[0]")
            if len(tt) != 2 or not all(_number(v) for v in tt):
                raise ValueError(f"{where}.hypotheses[0]: 't' must be two numbers of at most {_LIMIT:g}")
            t = (float(tt[0]), float(tt[1]))
            floor_z = _get(h, "floor_z", float, f"{where}.hypotheses[0]", optional=True)
        score, margin, ratio = (_get(q, key, float, where, optional=True) for key in ("score", "margin", "ratio"))
        a, b, status = (_get(q, key, str, where) for key in ("a", "b", "status"))
        kind, by = (_get(q, key, str, where, optional=True) for key in ("kind", "accepted_by"))
        row = RegPairRow(a, b, status, kind, str(q.get("why") or ""), score, margin, ratio, yaw_deg, t, floor_z, by)
        pairs.append(row)
    spp = _get(data, "seconds_per_panorama", float, "the record", optional=True)
    return RegistrationRead(units, height, comps, cameras, unregistered, pairs, len(rows), spp)


def acceptance(pair: RegPairRow) -> str:
    """How a pair was accepted, a key of :data:`STYLES`: from its ``status`` and ``accepted_by``; in a file
    written before ``accepted_by`` existed, from ``kind`` and ``why`` (the texts of ``pipeline.register_pairs`` /
    ``register_floor`` / ``register_cross``); anything else is ``"other"``."""
    if pair.status == "dropped":
        return "dropped"
    if pair.accepted_by is not None:
        return pair.accepted_by if pair.accepted_by in STYLES else "other"
    if pair.kind == "cross-room":
        return "cross-room"
    why = " ".join(pair.why.lower().split())
    if why == "accepted":
        return "layouts"
    if "floor search" not in why:
        return "other"
    if "open floor" in why:
        return "open-floor"
    if "loop" in why and "closes" in why:
        return "loop"
    if "layouts agree" in why:
        return "layouts-agree"
    return "floor-search" if why.startswith("accepted (floor search") else "other"


def evidence_pairs(reg: RegistrationRead, limit: int = MAX_EVIDENCE) -> tuple[list[RegPairRow], int]:
    """The kept pairs whose evidence is drawn (the cross-room and open-floor ones first, then by margin, the
    largest first) and how many kept pairs are left out."""
    kept = [p for p in reg.pairs if p.status == "kept" and p.t is not None and p.yaw_deg is not None]

    def key(p: RegPairRow) -> tuple[int, float]:
        first = acceptance(p) in ("cross-room", "open-floor")
        return (0 if first else 1, -(p.margin if p.margin is not None else -math.inf))

    kept.sort(key=key)
    return kept[:limit], max(0, len(kept) - limit)


def floor_warp(image_a: np.ndarray, image_b: np.ndarray, yaw_deg: float, t: Sequence[float]) -> np.ndarray:
    """*B seen from A through the floor plane*: every pixel of A's panorama ``(h, 2h, 3)`` below the horizon
    put on the floor ``z = -1`` (camera heights, A's frame), moved into B's frame by B's pose in A's frame
    (``X_A = R(yaw) X_B + (t, 0)``), projected into B (``geometry.camera``, pixel centres at ``+ 0.5`` as
    ``register_pairs.project_pixels``) and sampled from ``image_b`` (bilinear, the columns wrapping); above the
    horizon A's own pixels greyed out. Returns ``(h, 2h, 3)`` uint8."""
    import torch
    from scipy import ndimage

    from layoutmvs.geometry.camera import bearing_grid, project_points

    h, w = image_a.shape[:2]
    d = bearing_grid(h, w, dtype=torch.float64)[0].permute(1, 2, 0).numpy()
    below = d[..., 2] < -1e-9
    on_floor = d / np.where(below, -d[..., 2], 1.0)[..., None]  # z = -1 below the horizon
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    in_b = (on_floor - np.array([float(t[0]), float(t[1]), 0.0])) @ R  # R^T (X_A - t)
    hb, wb = image_b.shape[:2]
    uv, _ = project_points(torch.from_numpy(np.ascontiguousarray(in_b[below])), hb, wb)
    rows = uv[:, 1].numpy() - 0.5
    cols = np.mod(uv[:, 0].numpy(), wb) - 0.5 + 1.0  # + 1: the wrapped column padded on the left
    padded = np.concatenate([image_b[:, -1:], image_b, image_b[:, :1]], axis=1).astype(np.float64)
    out = image_a.astype(np.float64).mean(axis=2, keepdims=True).repeat(3, axis=2) * 0.4 + 140.0
    for ch in range(3):
        out[..., ch][below] = ndimage.map_coordinates(padded[..., ch], [rows, cols], order=1, mode="nearest")
    warped: np.ndarray = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return warped


def pose_graph_figure(path: Path, reg: RegistrationRead) -> list[str]:
    """The pose graph over the plan (the module docstring) at ``path``; returns the :data:`STYLES` key of each
    pair line drawn, in ``reg.pairs``' order."""
    fig = F.new_figure(9.0, 6.0)
    ax = fig.add_axes((0.08, 0.08, 0.62, 0.84))
    cams = reg.cameras
    span = max((max(c.x for c in cams.values()) - min(c.x for c in cams.values())) if cams else 1.0, 1.0)
    drawn: list[str] = []
    for pair in reg.pairs:
        if pair.status not in ("kept", "dropped") or pair.a not in cams or pair.b not in cams:
            continue
        how = acceptance(pair)
        label, colour, style, width = STYLES[how]
        a, b = cams[pair.a], cams[pair.b]
        ax.plot(
            [a.x, b.x], [a.y, b.y], color=colour, linestyle=style, linewidth=width,
            label=None if how in drawn else label, zorder=1 if how == "dropped" else 2,
        )  # fmt: skip
        drawn.append(how)
    arrow = 0.08 * span
    for cid, panos in reg.components:
        mine = [cams[p] for p in panos if p in cams]
        for k, cam in enumerate(mine):
            ax.plot([cam.x], [cam.y], "o", color="#c0392b", markersize=6, zorder=3)
            yaw = math.radians(cam.yaw_deg)
            ax.plot([cam.x, cam.x + arrow * math.cos(yaw)], [cam.y, cam.y + arrow * math.sin(yaw)], color="#c0392b")
            off = (5, 5) if k % 2 == 0 else (5, -11)  # neighbours' labels alternate above and below
            ax.annotate(F.plain(cam.id), (cam.x, cam.y), xytext=off, textcoords="offset points", fontsize=8)
        if mine and len(reg.components) > 1:
            top = max(c.y for c in mine)
            ax.annotate(
                F.plain(f"component {cid}"), (float(np.mean([c.x for c in mine])), top), xytext=(0, 14),
                textcoords="offset points", ha="center", fontsize=9, color="0.3",
            )  # fmt: skip
    ax.plot([], [], "o", color="#c0392b", label="camera (tick: its heading)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.12)
    ax.grid(True, linewidth=0.3)
    ax.set_xlabel(f"x ({F.length_unit()})")
    ax.set_ylabel(f"y ({F.length_unit()})")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    ax.set_title("registration: the pose graph", fontsize=10)
    F.save_figure(fig, path, tight=True)
    return drawn


def _evidence_figure(
    path: Path, image_a: np.ndarray, image_b: np.ndarray, warped: np.ndarray, pair: RegPairRow
) -> None:
    """A and B small side by side, below them B seen from A through the floor (at most 512 px wide)."""
    w_in, gap, m = 5.12, 0.22, 0.03  # inches: the figure's width, the titles' rows, the margin (frames never cut)
    half = (w_in - 3 * m) / 2
    h_top, h_warp = half / 2, (w_in - 2 * m) / 2
    total = m + h_warp + gap + h_top + gap
    fig = F.new_figure(w_in, total)
    low = (m + h_warp + gap) / total
    boxes = [
        ((m / w_in, low, half / w_in, h_top / total), image_a, f"A: {pair.a}"),
        ((1 - (m + half) / w_in, low, half / w_in, h_top / total), image_b, f"B: {pair.b}"),
        (
            (m / w_in, m / total, 1 - 2 * m / w_in, h_warp / total),
            warped,
            "B seen from A through the floor plane",
        ),
    ]
    for box, im, title in boxes:
        ax = fig.add_axes(box)
        ax.imshow(im, interpolation="nearest", aspect="auto")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(F.plain(title), fontsize=8, pad=2)
    F.save_figure(fig, path)


def _numbers(pair: RegPairRow) -> str:
    rows = [
        ["status", pair.status],
        ["accepted", STYLES[acceptance(pair)][0]],
        ["why", pair.why or "-"],
        ["score", fmt(pair.score)],
        ["margin", fmt(pair.margin)],
        ["ratio", fmt(pair.ratio)],
        ["yaw (deg)", fmt(pair.yaw_deg, 2)],
        ["t (camera heights)", ", ".join(f"{v:.3f}" for v in pair.t) if pair.t else "-"],
    ]
    if pair.floor_z is not None:
        rows.append(["floor z-score", fmt(pair.floor_z, 2)])
    return table(["", f"{pair.a} - {pair.b}"], rows, left=2)


def _evidence(reg: RegistrationRead, scene: Any, img: Path) -> str:
    chosen, left_out = evidence_pairs(reg)
    if not chosen:
        return note("no kept pair to show")
    have = {p.id for p in scene.panoramas} if scene is not None else set()
    body, images = "", dict[str, np.ndarray]()
    for k, pair in enumerate(chosen):
        if pair.a not in have or pair.b not in have:
            body += note(f"pair {pair.a} - {pair.b}: a panorama is not in the scene folder; not drawn")
            continue
        try:
            for pid in (pair.a, pair.b):
                if pid not in images:
                    got = load_image(scene, pid, EVIDENCE_WIDTH)
                    assert got is not None  # a scene's panorama
                    images[pid] = got
        except (OSError, ValueError) as e:
            body += note(f"pair {pair.a} - {pair.b}: its panoramas could not be read ({e}); not drawn")
            continue
        assert pair.yaw_deg is not None and pair.t is not None  # evidence_pairs keeps only those
        name = f"registration_pair_{k}.png"
        try:
            warped = floor_warp(images[pair.a], images[pair.b], pair.yaw_deg, pair.t)
            _evidence_figure(img / name, images[pair.a], images[pair.b], warped, pair)
        except _DRAWING as e:  # numbers the file holds that cannot be drawn: that pair's note, never the page's end
            body += note(f"pair {pair.a} - {pair.b}: not drawn ({e})")
            continue
        caption = (
            f"{pair.a} - {pair.b}: the two panoramas, and B's pixels seen from A through the floor plane with the "
            "kept pose (above the horizon A's own pixels, greyed): where the pose is right the floor lines up with A's"
        )
        body += f'<div class="grid">{figure(f"img/{name}", caption)}<div>{_numbers(pair)}</div></div>\n'
    if left_out:
        body += note(f"{left_out} more kept pair(s) not shown (the strongest by margin are)")
    return body


def _pair_table(reg: RegistrationRead) -> str:
    rows = [
        [p.a, p.b, p.status, p.kind or "-", STYLES[acceptance(p)][0], p.why, fmt(p.score), fmt(p.margin), fmt(p.ratio)]
        for p in reg.pairs
        if p.status in ("kept", "dropped")
    ]
    rejected = sum(p.status not in ("kept", "dropped") for p in reg.pairs)
    header = ["A", "B", "status", "kind", "accepted by", "why", "score", "margin", "ratio"]
    out = table(header, rows, left=6) if rows else note("no pair was kept")
    return out + (note(f"{rejected} other pair(s) rejected by the verification (not listed)") if rejected else "")


def registration_section(scene_root: Path, scene: Any, img: Path, shown: str | None = None) -> tuple[str, list[str]]:
    """The section (anchor ``registration``) of ``scene_root / registration.json`` (``scene``: the scene read, for
    its panoramas; ``img``: where the pictures go) and the notes for the page; a file that cannot be read or is
    malformed gives one note naming it (as ``shown``, default its path) and what is wrong."""
    path = Path(scene_root) / REGISTRATION_FILE
    try:
        reg = read_registration(path)
    except (OSError, ValueError) as e:
        why = str(e) if str(path) in str(e) else f"{path}: {e}"
        text = f"registration not shown: {why.replace(str(path), shown or str(path))}"
        return section("registration", "Registration", note(text)), [text]
    n_reg = len(reg.cameras)
    sizes = ", ".join(str(len(p)) for _, p in reg.components) or "-"
    spp = "-" if reg.seconds_per_panorama is None else f"{reg.seconds_per_panorama:.2f} s"
    units = unit_name(reg.units) + (
        f" (camera height {reg.camera_height:g} m)" if reg.camera_height is not None else ""
    )
    body = (
        f"<p>{esc(f'{n_reg} of {reg.total} panoramas registered')}, {esc(len(reg.components))} component(s) "
        f"of {esc(sizes)} panoramas; units {esc(units)}; {esc(spp)} per panorama "
        f"({esc(REGISTRATION_FILE)}, written by <code>layoutmvs register</code>)</p>\n"
    )
    notes: list[str] = []
    if scene is not None and getattr(scene, "units", reg.units) != reg.units:
        notes.append(
            f"{REGISTRATION_FILE}: units {reg.units!r}, the scene's {scene.units!r}: the plan draws the file's"
        )
        body += note(notes[-1])
    body += table(["component", "panoramas", "count"], [[c, ", ".join(p), len(p)] for c, p in reg.components], left=2)
    if reg.unregistered:
        body += "<h3>Unregistered panoramas</h3>\n" + table(["panorama", "why"], reg.unregistered, left=2)
    body += "<h3>The pose graph</h3>\n"
    if not reg.cameras:
        body += note("no registered panorama to draw")
    else:
        caption = (
            f"The registered cameras over the plan ({F.length_unit()}) with their ids and headings, and the kept pairs "
            "styled by how each was accepted; dashed grey: dropped by the cycle check."
        )
        if len(reg.components) > 1:
            caption += " Each component is in its own frame, laid along +x: their relative placement means nothing."
        try:
            pose_graph_figure(img / "registration_graph.png", reg)
            body += figure("img/registration_graph.png", caption)
        except _DRAWING as e:
            body += note(f"the pose graph could not be drawn ({e})")
    body += _pair_table(reg)
    body += "<h3>The evidence of the kept pairs</h3>\n" + _evidence(reg, scene, img)
    return section("registration", "Registration", body), notes
