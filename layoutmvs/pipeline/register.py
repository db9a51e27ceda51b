"""Poses from the panoramas alone (``layoutmvs register PANOS_DIR --out SCENE``, ``lm.register``).

Every panorama of ``PANOS_DIR`` (``.jpg``, ``.jpeg``, ``.png``, ``.webp``, ``.tif``, ``.tiff``, ``.bmp``, sorted
by name; ids from the file stems as ``import poses`` makes them) gets a 2D layout (the shipped layout network,
:class:`~layoutmvs.systems.layout_predict.LayoutPredictor`; the line prior, ``layout_source="line-prior"``;
or a folder of HorizonNet JSON ``<id>.json``), lifted at camera height 1. Every pair is registered
(:mod:`~layoutmvs.pipeline.register_pairs`: hypotheses from the layouts, photometric verification, the ratio
test; then, for the pairs no same-room pair joins, :mod:`~layoutmvs.pipeline.register_cross`: two
neighbouring rooms through their doorway, checked against the whole storey by
:mod:`~layoutmvs.pipeline.register_storey`: no two rooms overlap, loops of rooms close), the verified pairs make
a pose graph
(:mod:`~layoutmvs.pipeline.register_graph`: cycle checks, yaw averaging, a translation solve), and the
result is a scene folder in the import format (``formats.folder.write_scene_files`` in
``io.outdir.staged_output``, as ``write_scene`` stages it; manifest kind ``scene``) holding
``registration.json``.

Units: camera heights (``units`` ``camera-heights``, cameras at ``z = 1``), or metres with ``camera_height``
(every length times it, ``units`` ``m``). A panorama no verified pair reaches is *unregistered*: listed in
``registration.json`` and ``metadata.registration.unregistered``, never given a pose (it is not in
``scene.json``'s panoramas). When the tour falls apart, each component keeps its own frame (its first view at
the origin, yaw 0) and the components are laid side by side along +x, ``COMPONENT_GAP`` camera heights apart,
so that no two overlap; their relative placement means nothing. ``metadata.pano_components`` gives each
registered panorama's component (0 the largest).
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .config import LAYOUT_SOURCES
from .register_cross import CrossConfig, cross_pair, top_views
from .register_features import FeatureConfig, extract_features, feature_hypotheses, feature_pair, features_available
from .register_floor import FloorConfig, FloorViews, confirm_by_loops, floor_decide, floor_search, floor_views
from .register_graph import Edge, GraphConfig, GraphResult, solve_pose_graph
from .register_pairs import PairConfig, PairResult, RegView, make_view, register_pair
from .register_record import WRITTEN_BY, RegComponent, Registration, RegistrationGraph, RegPair, RegPanorama
from .register_storey import storey_check

__all__ = [
    "IMAGE_SUFFIXES",
    "COMPONENT_GAP",
    "LAYOUT_SOURCES",
    "WRITTEN_BY",
    "RegisterConfig",
    "Registration",
    "RegistrationGraph",
    "find_panoramas",
    "predict_layouts",
    "register_views",
    "register_panoramas",
]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".webp", ".tif", ".tiff", ".bmp")
COMPONENT_GAP = 5.0


@dataclass(frozen=True)
class RegisterConfig:
    """What ``layoutmvs register`` runs.

    Attributes:
        camera_height: the tripod's height (m): the scene in metres; ``None``: in camera heights.
        max_width: the import's ``--max-width``.
        device: where the layout network runs.
        seed: torch's seed before the network runs (the rest is deterministic).
        height: the working height of the photometric checks (rows; width ``2 * height``).
        layout_source: ``network`` or ``line-prior`` (unless ``layouts_dir`` gives a view its layout).
        layouts_dir: a folder of HorizonNet JSON ``<id>.json`` layouts, used where present.
        pair, graph: :class:`PairConfig`, :class:`GraphConfig`.
        cross_room: also try the cross-room hypotheses (:mod:`~layoutmvs.pipeline.register_cross`) on the
            pairs whose views no same-room pair has joined, checked against the storey
            (:func:`~layoutmvs.pipeline.register_storey.storey_check`) (``--cross-room``; off by default: it
            was not shown better on every synthetic storey with network layouts, docs/benchmarks.md);
            ``cross``: their :class:`CrossConfig`.
        features: add each pair's feature-match hypothesis (:mod:`~layoutmvs.pipeline.register_features`: SIFT,
            an upright essential matrix by RANSAC, the scale from the layouts) to the layouts' own before the
            verification and the ratio test (``--features``; needs pycolmap); ``feature``: its :class:`FeatureConfig`.
        floor_search: register the pairs of which a view's layout is *predicted* (not from ``layouts_dir``) by
            the floor search (:mod:`~layoutmvs.pipeline.register_floor`: the two floors alone, checked against
            the two layouts and the layouts' own pair step) instead of by the layouts' pair step alone
            (``--no-floor-search`` turns it off); ``floor``: its :class:`FloorConfig`.
    """

    camera_height: float | None = None
    max_width: int = 8192
    device: str = "cpu"
    seed: int = 0
    height: int = 128
    layout_source: str = "network"
    layouts_dir: str | None = None
    pair: PairConfig = field(default_factory=PairConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    cross_room: bool = False
    cross: CrossConfig = field(default_factory=CrossConfig)
    floor_search: bool = True
    floor: FloorConfig = field(default_factory=FloorConfig)
    features: bool = False
    feature: FeatureConfig = field(default_factory=FeatureConfig)

    def __post_init__(self) -> None:
        h = self.camera_height
        if h is not None and (
            isinstance(h, bool) or not isinstance(h, int | float) or not (math.isfinite(h) and h > 0)
        ):
            raise ValueError(f"--camera-height: expected a positive number of metres, got {h!r}")
        if self.layout_source not in LAYOUT_SOURCES:
            raise ValueError(
                f"--layout-source: expected one of {', '.join(LAYOUT_SOURCES)}, got {self.layout_source!r}"
            )
        if isinstance(self.height, bool) or not isinstance(self.height, int) or self.height < 32 or self.height % 2:
            raise ValueError(f"height: expected an even whole number >= 32, got {self.height!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"--seed: expected a whole number, got {self.seed!r}")


def find_panoramas(panos_dir: Path) -> list[tuple[str, Path]]:
    """``(id, path)`` of the panoramas of ``panos_dir``, sorted by name; one line for too few or a shared id."""
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.importers.pose_file import sanitise_id
    from layoutmvs.io.filekind import check_folder

    check_folder(panos_dir, "PANOS_DIR", f"PANOS_DIR {str(panos_dir)!r}: not a folder")
    files = sorted(p for p in panos_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith("."))
    if len(files) < 2:
        raise ValueError(
            f"PANOS_DIR {str(panos_dir)!r}: holds {len(files)} panorama(s) ({', '.join(IMAGE_SUFFIXES)}); "
            "registration needs at least 2"
        )
    seen: dict[str, Path] = {}
    for p in files:
        pid = sanitise_id(p.stem)
        if pid.lower() in seen:
            raise ValueError(f"PANOS_DIR: {p.name!r} and {seen[pid.lower()].name!r} give one panorama id {pid!r}")
        seen[pid.lower()] = p
    return [(sanitise_id(p.stem), p) for p in files]


def predicted_layouts(ids: list[str], cfg: RegisterConfig) -> list[bool]:
    """Per view, whether :func:`predict_layouts` predicts its layout (no ``<id>.json`` in ``layouts_dir``)."""
    return [not (cfg.layouts_dir and (Path(cfg.layouts_dir) / f"{pid}.json").is_file()) for pid in ids]


def predict_layouts(
    ids: list[str], images: list[np.ndarray], cfg: RegisterConfig, log: Callable[[str], None]
) -> list[Any]:
    """Each view's :class:`Layout2D` (or the one-line reason it has none)."""
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.formats.layout_io import read_horizonnet_json

    out: list[Any] = [None] * len(ids)
    missing = []
    for k, (pid, img, predicted) in enumerate(zip(ids, images, predicted_layouts(ids, cfg), strict=True)):
        if predicted:
            missing.append(k)
        else:
            out[k] = read_horizonnet_json(Path(str(cfg.layouts_dir)) / f"{pid}.json", img.shape[0], img.shape[1])[0]
    if not missing:
        return out
    if cfg.layout_source == "line-prior":
        from layoutmvs.layout.line_prior import line_prior_layout

        for k in missing:
            out[k] = line_prior_layout(images[k])[0]
        return out
    import torch

    from layoutmvs.systems.layout_predict import LayoutPredictor

    torch.manual_seed(cfg.seed)
    predictor = LayoutPredictor(device=cfg.device)
    for n, k in enumerate(missing):
        out[k] = predictor(images[k])[0]
        log(f"layout {n + 1}/{len(missing)} {ids[k]}")
    return out


def register_views(
    ids: list[str],
    images: list[np.ndarray],
    layouts: list[Any],
    config: RegisterConfig | None = None,
    log: Callable[[str], None] | None = None,
    predicted: list[bool] | None = None,
) -> tuple[GraphResult, list[PairResult], RegistrationGraph]:
    """Register views given their images (uint8 ``(H, W, 3)``) and 2D layouts (``None``: no layout).

    ``predicted``: per view, whether its layout was predicted (the floor search registers a pair with a
    predicted layout, ``RegisterConfig.floor_search``); default: every layout is given (exact).

    Returns:
        The pose graph's result (yaws and positions in camera heights, per component), every pair's result
        and :class:`~layoutmvs.pipeline.register_record.RegistrationGraph` (``registration.json`` without the
        file-level fields).
    """
    cfg = config or RegisterConfig()
    say = log or (lambda line: None)
    views: list[RegView | None] = []
    why: dict[int, str] = {}
    for k, (pid, img, lay) in enumerate(zip(ids, images, layouts, strict=True)):
        try:
            if lay is None:
                raise ValueError("no 2D layout")
            views.append(make_view(pid, img, lay, cfg.height))
        except ValueError as err:
            views.append(None)
            why[k] = f"its 2D layout cannot be lifted: {str(err).splitlines()[0]}"
    pairs: list[PairResult] = []
    crossing: dict[tuple[int, int], Any] = {}  # the feature matches' cross-room hypotheses, for the storey check
    n = len(ids)
    floor = (
        _floor_hypotheses(images, views, predicted, cfg, say)
        if cfg.floor_search and predicted and any(predicted)
        else {}
    )
    fcfg = replace(cfg.feature, seed=cfg.seed)
    feats = _features(images, views, fcfg, say) if cfg.features else [None] * n
    for i in range(n):
        for j in range(i + 1, n):
            vi, vj = views[i], views[j]
            if vi is None or vj is None:
                continue
            fi, fj = feats[i], feats[j]
            extra = None
            if fi is not None and fj is not None:
                extra, across = feature_hypotheses(vi, vj, feature_pair(vi, vj, fi, fj, fcfg), fcfg, cfg.pair)
                if across:
                    crossing[(i, j)] = across[0]
            res = register_pair(vi, vj, i, j, cfg.pair, extra)
            pairs.append(floor_decide(vi, vj, floor[(i, j)], res, cfg.floor) if (i, j) in floor else res)
        say(f"pairs of {ids[i]} ({i + 1}/{n})")
    if floor:
        pairs = confirm_by_loops(pairs, views, cfg.floor)
    if crossing:
        pairs = _feature_cross(views, pairs, crossing, cfg, say)
    if cfg.cross_room:
        pairs = _cross_room(views, pairs, cfg, say)
    edges = [
        Edge(p.a, p.b, p.accepted.yaw, p.accepted.t, _weight(p.accepted, p.margin))
        for p in pairs
        if p.accepted is not None
    ]
    graph = solve_pose_graph(n, edges, cfg.graph)
    return graph, pairs, _record(ids, views, why, graph, pairs, edges)


def _features(
    images: list[np.ndarray], views: list[RegView | None], cfg: FeatureConfig, say: Callable[[str], None]
) -> list[Any]:
    """Each view's SIFT keypoints (``None`` without a view); all ``None``, said once, without pycolmap."""
    if not features_available():
        say("features: pycolmap is not installed (pip install 'layoutmvs[colmap]'): no feature hypotheses")
        return [None] * len(views)
    out = [None if v is None else extract_features(img, cfg) for img, v in zip(images, views, strict=True)]
    say(f"features: {sum(f is not None for f in out)} panoramas, SIFT at up to {cfg.height} rows")
    return out


def _floor_hypotheses(
    images: list[np.ndarray],
    views: list[RegView | None],
    predicted: list[bool],
    cfg: RegisterConfig,
    say: Callable[[str], None],
) -> dict[tuple[int, int], list[Any]]:
    """The floor search's hypotheses of every pair ``(i, j)`` (``i < j``) of which a view's layout is predicted.
    Each view's turned top views are made once and dropped after its pairs (only the reference ones are kept)."""
    refs: list[FloorViews | None] = [None] * len(views)
    out: dict[tuple[int, int], list[Any]] = {}
    for j, vj in enumerate(views):
        if vj is None:
            continue
        fv = floor_views(images[j], cfg.floor)
        for i in range(j):
            ref = refs[i]
            if ref is not None and (predicted[i] or predicted[j]):
                out[(i, j)] = floor_search(ref, fv, cfg.floor)
        fv.turned = {}
        refs[j] = fv
        say(f"floor search of {vj.id} ({j + 1}/{len(views)})")
    return out


def _weight(h: Any, margin: float) -> float:
    """An edge's weight: a same-room pair's score plus margin; a cross-room one's evidence area, capped below
    the same-room pairs' (the spanning tree prefers them)."""
    return max(h.score, 0.05) + margin if h.kind == "same-room" else 0.5 * min(1.0, h.score)


def _joined(n: int, pairs: list[PairResult]) -> Callable[[int], int]:
    """The root of each view's component under the accepted pairs (union-find)."""
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            x = parent[x]
        return x

    for p in pairs:
        if p.accepted is not None:
            parent[find(p.a)] = find(p.b)
    return find


def _storey_checked(
    views: list[RegView | None],
    pairs: list[PairResult],
    tried: dict[int, PairResult],
    check: CrossConfig,
    graph: GraphConfig,
    label: str,
) -> list[PairResult]:
    """``pairs`` with the cross-room results ``tried`` (by index into ``pairs``) that the storey check keeps in their
    place (their hypotheses first), and the others rejected with the reason (``label`` names the step)."""
    same = [p for p in pairs if p.accepted is not None]
    polygons = [None if v is None else v.polygon for v in views]
    verdicts = storey_check(len(views), polygons, same, list(tried.values()), check, graph)
    checked = dict(zip(tried, verdicts, strict=True))
    out = []
    for k, p in enumerate(pairs):
        if k not in checked:
            out.append(p)
            continue
        c, veto = checked[k]
        if c.accepted is not None and veto is None:
            out.append(
                PairResult(p.a, p.b, c.hypotheses + p.hypotheses, c.accepted, c.margin, c.ratio, c.why, c.accepted_by)
            )
        else:
            why = f"{p.why}; {label}{c.why if c.accepted is None else veto}"
            out.append(PairResult(p.a, p.b, p.hypotheses + c.hypotheses, None, p.margin, p.ratio, why))
    return out


def _feature_cross(
    views: list[RegView | None],
    pairs: list[PairResult],
    crossing: dict[tuple[int, int], Any],
    cfg: RegisterConfig,
    say: Callable[[str], None],
) -> list[PairResult]:
    """The feature matches' cross-room hypotheses of the pairs that the accepted pairs do not join, checked
    against the storey (:func:`storey_check`, evidence in ``link_inliers`` units: ``link_area`` 1, a lone link
    ``alone_inliers / link_inliers``, no ratio test: a pose from matches has no rival placement)."""
    find = _joined(len(views), pairs)
    tried = {}
    for k, p in enumerate(pairs):
        h = crossing.get((p.a, p.b))
        if h is not None and p.accepted is None and find(p.a) != find(p.b):
            why = f"accepted (features: {h.matches} inliers, cross-room, the storey check agrees)"
            tried[k] = PairResult(p.a, p.b, [h], h, 0.0, math.inf, why, "features")
    if not tried:
        return pairs
    f = cfg.feature
    check = replace(cfg.cross, link_area=1.0, alone_area=f.alone_inliers / f.link_inliers, alone_ratio=1.0)
    out = _storey_checked(views, pairs, tried, check, cfg.graph, "features: ")
    say(f"feature cross-room pairs: {sum(p.accepted_by == 'features' for p in out)} kept of {len(tried)} tried")
    return out


def _cross_room(
    views: list[RegView | None], pairs: list[PairResult], cfg: RegisterConfig, say: Callable[[str], None]
) -> list[PairResult]:
    """Every pair whose views the accepted same-room pairs do not join tries the cross-room hypotheses."""
    find = _joined(len(views), pairs)
    tops = [None if v is None else top_views(v, cfg.cross) for v in views]
    tried: dict[int, PairResult] = {}
    for k, p in enumerate(pairs):
        va, vb, ta, tb = views[p.a], views[p.b], tops[p.a], tops[p.b]
        if p.accepted is None and find(p.a) != find(p.b) and va and vb and ta and tb:
            tried[k] = cross_pair(va, vb, ta, tb, p.a, p.b, cfg.cross)
    out = _storey_checked(views, pairs, tried, cfg.cross, cfg.graph, "")
    say(f"cross-room pairs: {sum(p.accepted is not None and p.accepted.kind == 'cross-room' for p in out)} kept")
    return out


def _r(x: float, nd: int = 4) -> float | None:
    return round(float(x), nd) if math.isfinite(float(x)) else None


def _record(
    ids: list[str],
    views: list[RegView | None],
    why: dict[int, str],
    graph: GraphResult,
    pairs: list[PairResult],
    edges: list[Edge],
) -> RegistrationGraph:
    edge_of = {(e.i, e.j): e for e in edges}
    pair_rows = []
    for p in pairs:
        e = edge_of.get((p.a, p.b))
        status = "rejected" if p.accepted is None else ("dropped" if e is not None and e.dropped else "kept")
        pair_rows.append(
            RegPair(
                a=ids[p.a],
                b=ids[p.b],
                status=status,
                kind=None if p.accepted is None else p.accepted.kind,
                why=e.dropped if status == "dropped" and e is not None and e.dropped else p.why,
                score=_r(p.hypotheses[0].score) if p.hypotheses else None,
                margin=_r(p.margin),
                ratio=_r(min(p.ratio, 1e6)),
                hypotheses=tuple(h.as_json() for h in p.hypotheses),
                accepted_by=None if p.accepted is None else p.accepted_by,
            )
        )
    rows = []
    for k, pid in enumerate(ids):
        c = int(graph.component[k])
        mine = [e for e in edges if k in (e.i, e.j)]
        kept = [e for e in mine if e.dropped is None]
        if c >= 0:
            rows.append(
                RegPanorama(
                    pid,
                    c,
                    True,
                    confidence=_r(min(1.0, max(e.weight for e in kept) / 1.5)),
                    verified_pairs=len(kept),
                    x=_r(graph.position[k, 0], 6),
                    y=_r(graph.position[k, 1], 6),
                    yaw_deg=_r(math.degrees(graph.yaw[k]), 4),
                )
            )
        else:
            if k in why:
                reason = why[k]
            elif mine:
                reason = f"its {len(mine)} verified pair(s) were dropped by the cycle check"
            else:
                mine_p = [p for p in pairs if k in (p.a, p.b) and p.hypotheses]
                best = max(mine_p, key=lambda p: p.hypotheses[0].score, default=None)
                reason = "no pair passed the verification" + (
                    f" (its best, with {ids[best.b if best.a == k else best.a]!r}: {best.why})"
                    if best
                    else " (no hypothesis with any other view)"
                )
            rows.append(RegPanorama(pid, None, False, confidence=None, verified_pairs=0, why=reason))
    comps = [RegComponent(c, tuple(ids[v] for v in views_)) for c, views_ in enumerate(graph.components)]
    return RegistrationGraph(tuple(comps), tuple(rows), tuple(pair_rows))


def _scene(
    ids: list[str], paths: list[Path], images: list[np.ndarray], graph: GraphResult, cfg: RegisterConfig
) -> tuple[Any, list[float]]:
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.formats.scene import Panorama

    s = 1.0 if cfg.camera_height is None else float(cfg.camera_height)
    offsets, x = [], 0.0
    for views in graph.components:
        xs = graph.position[views, 0]
        offsets.append(x - float(xs.min()))
        x += float(xs.max() - xs.min()) + COMPONENT_GAP
    panos = []
    for k, pid in enumerate(ids):
        c = int(graph.component[k])
        if c < 0:
            continue
        a = float(graph.yaw[k])
        T = np.eye(4)
        T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
        T[:3, 3] = [s * (graph.position[k, 0] + offsets[c]), s * graph.position[k, 1], s]
        panos.append(Panorama(id=pid, T_world_cam=T, image=images[k], image_path=paths[k]))
    return panos, offsets


def register_panoramas(
    panos_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    config: RegisterConfig | None = None,
    overwrite: bool = False,
    log: Callable[[str], None] | None = None,
) -> Registration:
    """Register the panoramas of ``panos_dir`` and write the scene folder ``out`` (module docstring).

    Returns:
        :class:`~layoutmvs.pipeline.register_record.Registration`: ``registration.json``, typed, with
        ``scene`` (the folder); ``.to_json()`` is the file's record with ``scene``.
    """
    # lazy: keeps this module free of PIL until it is needed
    from layoutmvs.formats.folder import validate_scene, write_scene_files
    from layoutmvs.formats.scene import Scene
    from layoutmvs.io.images import check_max_width, import_rgb_panorama
    from layoutmvs.io.outdir import check_output, staged_output

    cfg = config or RegisterConfig()
    say = log or (lambda line: None)
    max_width = check_max_width(cfg.max_width)
    panos_dir, out = Path(panos_dir), Path(out)
    found = find_panoramas(panos_dir)
    inputs = [panos_dir] + ([Path(cfg.layouts_dir)] if cfg.layouts_dir else [])
    check_output(out, "scene", overwrite, inputs=inputs)
    t0 = time.perf_counter()
    ids, paths, images, sources = [], [], [], {}
    for k, (pid, path) in enumerate(found):
        image, source = import_rgb_panorama(path, f"PANOS_DIR: {path.name}", max_width, source_name=str(path))
        ids.append(pid)
        paths.append(path)
        images.append(image)
        sources[pid] = source.as_json()
        say(f"{k + 1}/{len(found)} {pid}: {path.name} ({image.shape[1]}x{image.shape[0]})")
    layouts = predict_layouts(ids, images, cfg, say)
    graph, _pairs, found_graph = register_views(ids, images, layouts, cfg, say, predicted_layouts(ids, cfg))
    panos, offsets = _scene(ids, paths, images, graph, cfg)
    if not panos:
        raise ValueError(
            f"PANOS_DIR {str(panos_dir)!r}: no two of its {len(ids)} panoramas could be registered to each other "
            "(no pair passed the photometric verification); nothing written"
        )
    seconds = time.perf_counter() - t0
    units = "camera-heights" if cfg.camera_height is None else "m"
    comps = [
        replace(comp, offset_x=_r(off * (cfg.camera_height or 1.0), 6))
        for comp, off in zip(found_graph.components, offsets, strict=True)
    ]
    settings = {k: v for k, v in asdict(cfg).items() if k not in ("pair", "graph", "cross", "floor")}
    settings.update(pair=asdict(cfg.pair), graph=asdict(cfg.graph), cross=asdict(cfg.cross), floor=asdict(cfg.floor))
    result = Registration(
        tuple(comps),
        found_graph.panoramas,
        found_graph.pairs,
        units=units,
        camera_height=cfg.camera_height,
        settings=settings,
        seconds=round(seconds, 3),
        seconds_per_panorama=round(seconds / len(ids), 3),
        scene=out,
    )
    meta: dict[str, Any] = {
        "source": "register",
        "panos_dir": str(panos_dir),
        "image_sources": sources,
        "pano_components": {r.id: r.component for r in result.panoramas if r.registered},
        "registration": {"components": len(result.components), "unregistered": result.unregistered},
    }
    if cfg.camera_height is None:
        meta["units_note"] = "lengths are in camera heights (layoutmvs register without --camera-height)"
    else:
        meta["camera_height"] = float(cfg.camera_height)
    scene = Scene(name=panos_dir.resolve().name, panoramas=panos, metadata=meta, units=units)
    text = json.dumps(result.to_json(scene=False), indent=2, sort_keys=True, allow_nan=False) + "\n"
    validate_scene(scene)
    with staged_output(out, "scene", overwrite, inputs=inputs, what="scene folder") as tmp:  # as write_scene
        write_scene_files(scene, tmp)
        (tmp / "registration.json").write_text(text, encoding="utf-8")
    return result
