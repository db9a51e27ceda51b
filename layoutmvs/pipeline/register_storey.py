"""The storey check of the cross-room pairs: rooms linked together must not overlap, and loops of rooms must close.

A cross-room pair (:mod:`~layoutmvs.pipeline.register_cross`) places one room in another's frame through the
doorway between them; its evidence alone does not tell a right link from a wrong one often enough on storeys
of many rooms (docs/benchmarks.md). What a wrong link does tell is geometric: it puts a room where another
room already is, or it places a room where a loop of other links does not. Every length is in camera heights
and a pose is ``(yaw, t)`` as in :mod:`~layoutmvs.pipeline.register_pairs`.

1. **Clusters.** The components of the accepted same-room pairs (solved by the pose graph; a view in none is
   its own). A cluster's *room* is the union of its views' floor polygons in its frame, shrunk by ``shrink``
   (the layouts' noise).
2. **Links** (per two clusters). Each accepted cross-room pair places one cluster in the other's frame. The
   pairs that agree (the graph's cycle limits) with the most evidence make the link, its *support* the sum of
   their evidence; the others are rejected. The pairs between two rooms all look through the same doorway,
   so their agreement is not independent evidence (a symmetric room gives many weak pairs that agree on one
   wrong placement): a link needs its strongest pair's evidence at least ``link_area``; a link of one pair
   alone also needs ``alone_area`` and ratio ``alone_ratio``; a link whose rival placement (the support of
   the pairs that disagree with it) has more than ``1 / ratio`` of its support is ambiguous and rejected
   whole.
3. **The storey** (greedy, the strongest link first: by its strongest pair's evidence, then by support).
   Each link joins two groups of clusters already placed together. It is refused when it would make any room
   of one group overlap any room of the other by more than ``room_overlap`` of the smaller room's area (two
   rooms of one storey never share floor), and, when its two clusters are already placed together by
   stronger links (a loop of rooms), when it disagrees with that placement by more than the cycle limits at
   the room's centre (the loop does not close). A refused link is the weakest of the links that contradict
   each other: the stronger ones were placed first. The pairs of the refused links are rejected, the reason
   recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon

from .register_graph import Edge, GraphConfig, solve_pose_graph
from .register_pairs import PairResult, rot2, wrap_angle

__all__ = ["Link", "Placement", "compose", "invert", "room_overlap", "storey_check"]

Placement = tuple[float, np.ndarray]  # (yaw, t): X_parent = R(yaw) X_child + t


def compose(outer: Placement, inner: Placement) -> Placement:
    """``outer`` after ``inner``: the child of ``inner`` in ``outer``'s parent frame."""
    return float(wrap_angle(outer[0] + inner[0])), outer[1] + rot2(outer[0]) @ inner[1]


def invert(p: Placement) -> Placement:
    """The parent in the child's frame."""
    return float(wrap_angle(-p[0])), -(rot2(-p[0]) @ p[1])


def _moved(poly: Any, p: Placement) -> Any:
    return shapely.transform(poly, lambda xy: xy @ rot2(p[0]).T + p[1])


def room_overlap(a: Any, b: Any) -> float:
    """The area two rooms (shapely polygons) share, as a fraction of the smaller one's."""
    small = min(float(a.area), float(b.area))
    return float(a.intersection(b).area) / small if small > 0 else 0.0


@dataclass
class Link:
    """Cluster ``y`` in cluster ``x``'s frame (``place``), from the cross-room pairs ``pairs`` (indices)."""

    x: int
    y: int
    place: Placement
    support: float
    pairs: list[int]
    best: float = 0.0
    rival: float = 0.0
    why: str | None = None

    @property
    def ratio(self) -> float:
        return self.support / max(self.rival, 0.05)


@dataclass
class _Storey:
    """Groups of clusters placed together: each cluster's root and its placement in the root's frame."""

    root: dict[int, int]
    place: dict[int, Placement]
    members: dict[int, list[int]] = field(default_factory=dict)


def _clusters(
    n: int, polygons: list[np.ndarray | None], same: list[PairResult], graph: GraphConfig, shrink: float
) -> tuple[list[int], list[Placement], dict[int, Any]]:
    """Each view's cluster and pose in it, and each cluster's room (module docstring, step 1)."""
    edges = [Edge(p.a, p.b, p.accepted.yaw, p.accepted.t, 1.0) for p in same if p.accepted is not None]
    g = solve_pose_graph(n, edges, graph)
    big = len(g.components)
    comp = [int(c) if c >= 0 else big + v for v, c in enumerate(g.component)]
    pose: list[Placement] = [
        (0.0, np.zeros(2)) if g.component[v] < 0 else (float(g.yaw[v]), np.asarray(g.position[v], dtype=float))
        for v in range(n)
    ]
    parts: dict[int, list[Any]] = {}
    for v, poly in enumerate(polygons):
        if poly is not None and len(poly) >= 3:
            parts.setdefault(comp[v], []).append(_moved(Polygon(poly).buffer(0), pose[v]))
    rooms = {}
    for c, ps in parts.items():
        room = shapely.union_all(ps).buffer(-shrink, join_style="mitre")
        rooms[c] = room if not room.is_empty else shapely.union_all(ps)
    return comp, pose, rooms


def _links(
    comp: list[int], pose: list[Placement], cross: list[PairResult], cfg: Any, graph: GraphConfig
) -> tuple[list[Link], list[str | None]]:
    """The links between clusters and each pair's verdict so far (module docstring, step 2)."""
    verdict: list[str | None] = ["not accepted" if p.accepted is None else None for p in cross]
    groups: dict[tuple[int, int], list[tuple[int, Placement, float]]] = {}
    for k, p in enumerate(cross):
        h = p.accepted
        if h is None:
            continue
        # cluster of b in cluster of a: view b's pose through the pair, after the inverse of its cluster pose
        b_in_a = compose(pose[p.a], (float(h.yaw), np.asarray(h.t, dtype=float)))
        place = compose(b_in_a, invert(pose[p.b]))
        x, y = comp[p.a], comp[p.b]
        if x > y:
            x, y, place = y, x, invert(place)
        groups.setdefault((x, y), []).append((k, place, float(h.score)))

    def agree(u: Placement, v: Placement) -> bool:
        return abs(float(wrap_angle(u[0] - v[0]))) <= graph.cycle_yaw and float(np.linalg.norm(u[1] - v[1])) <= (
            graph.cycle_t
        )

    links = []
    for (x, y), members in groups.items():
        support = [sum(s for _, q, s in members if agree(m[1], q)) for m in members]
        best = members[int(np.argmax(support))]
        keep = [m for m in members if agree(best[1], m[1])]
        others = [m for m in members if m not in keep]
        rival = max(
            (sum(s for _, q, s in others if agree(m[1], q)) for m in others),
            default=0.0,
        )
        for m in others:
            verdict[m[0]] = "cross-room: disagrees with the other pairs between these two rooms"
        strongest = max(keep, key=lambda m: m[2])
        link = Link(x, y, best[1], float(sum(m[2] for m in keep)), [m[0] for m in keep], strongest[2], float(rival))
        p = cross[strongest[0]]
        if len(keep) < 2 and (strongest[2] < cfg.alone_area or p.ratio < cfg.alone_ratio):
            link.why = (
                f"cross-room: the only pair between these two rooms, evidence {strongest[2]:.3f} "
                f"(< {cfg.alone_area}) or ratio {p.ratio:.2f} (< {cfg.alone_ratio}) too weak alone"
            )
        elif strongest[2] < cfg.link_area:
            link.why = (
                f"cross-room: the strongest of the {len(keep)} pairs between these two rooms has evidence "
                f"{strongest[2]:.3f} (< {cfg.link_area})"
            )
        elif link.ratio < cfg.ratio:
            link.why = (
                f"cross-room: these two rooms have two placements, support {link.support:.3f} against "
                f"{link.rival:.3f} (ratio {link.ratio:.2f} < {cfg.ratio})"
            )
        links.append(link)
    return links, verdict


def _assemble(links: list[Link], rooms: dict[int, Any], clusters: set[int], cfg: Any, graph: GraphConfig) -> None:
    """Place the links greedily, the strongest first; a refused link gets its ``why`` (step 3)."""
    st = _Storey({c: c for c in clusters}, {c: (0.0, np.zeros(2)) for c in clusters}, {c: [c] for c in clusters})
    order = sorted((lk for lk in links if lk.why is None), key=lambda lk: (lk.best, lk.support), reverse=True)
    for lk in order:
        rx, ry = st.root[lk.x], st.root[lk.y]
        y_in_rx = compose(st.place[lk.x], lk.place)  # cluster y in rx's frame, through the link
        if rx == ry:
            now = st.place[lk.y]
            centre = np.asarray(rooms[lk.y].centroid.coords[0]) if lk.y in rooms else np.zeros(2)
            dy = abs(float(wrap_angle(y_in_rx[0] - now[0])))
            dt = float(np.linalg.norm(rot2(y_in_rx[0]) @ centre + y_in_rx[1] - rot2(now[0]) @ centre - now[1]))
            if dy > graph.cycle_yaw or dt > graph.cycle_t:
                lk.why = (
                    f"cross-room: a loop of rooms does not close ({math.degrees(dy):.1f} deg, {dt:.3f} camera "
                    "heights off the placement of stronger links)"
                )
            continue
        ry_in_rx = compose(y_in_rx, invert(st.place[lk.y]))
        worst, pair = 0.0, (lk.x, lk.y)
        placed = {cx: _moved(rooms[cx], st.place[cx]) for cx in st.members[rx] if cx in rooms}  # in rx's frame
        for cy in st.members[ry]:
            if cy not in rooms:
                continue
            moved = _moved(rooms[cy], compose(ry_in_rx, st.place[cy]))
            for cx, room_x in placed.items():
                f = room_overlap(room_x, moved)
                if f > worst:
                    worst, pair = f, (cx, cy)
        if worst > cfg.room_overlap:
            lk.why = (
                f"cross-room: the link would make two rooms overlap ({100 * worst:.0f} % of the smaller, "
                f"clusters {pair[0]} and {pair[1]}; > {100 * cfg.room_overlap:.0f} %)"
            )
            continue
        for cy in st.members.pop(ry):
            st.root[cy] = rx
            st.place[cy] = compose(ry_in_rx, st.place[cy])
            st.members[rx].append(cy)


def storey_check(
    n: int,
    polygons: list[np.ndarray | None],
    same: list[PairResult],
    cross: list[PairResult],
    cfg: Any,
    graph: GraphConfig,
) -> list[tuple[PairResult, str | None]]:
    """Each accepted cross-room pair checked against the others and against the storey (module docstring).

    ``polygons``: each view's floor polygon (camera frame; ``None``: no layout); ``same``: the accepted
    same-room pairs; ``cfg``: a :class:`~layoutmvs.pipeline.register_cross.CrossConfig` (``alone_area``,
    ``alone_ratio``, ``link_area``, ``ratio``, ``room_overlap``, ``shrink``). Returns each of ``cross`` with
    ``None`` (kept) or the reason it is not.
    """
    comp, pose, rooms = _clusters(n, polygons, same, graph, cfg.shrink)
    links, verdict = _links(comp, pose, cross, cfg, graph)
    _assemble(links, rooms, set(comp), cfg, graph)
    for lk in links:
        for k in lk.pairs:
            if lk.why is not None:
                verdict[k] = lk.why
    return list(zip(cross, verdict, strict=True))
