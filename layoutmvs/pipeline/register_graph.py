"""The whole tour from its verified pairs: components, cycle checks, yaw averaging and a translation solve.

An edge ``(i, j, yaw, t, weight)`` says view j sits at ``t`` in view i's frame, turned by ``yaw``: with world
yaws ``y`` and positions ``p``, ``y_j - y_i = yaw`` and ``p_j - p_i = R(y_i) t``. Per connected component:

1. a maximum-weight spanning tree gives the initial poses; every edge off the tree is a cycle, checked
   against it (yaw within ``cycle_yaw``, position within ``cycle_t`` camera heights) and dropped when not;
2. the yaws are averaged (``scipy.optimize.least_squares`` on the wrapped residuals, soft-L1), then the
   positions solved with the yaws fixed (linear, soft-L1); edges whose residual is still over the cycle
   limits are dropped and the component solved again (its tree may split it: the parts stay apart).

A component's frame is its first view's (yaw 0 at the origin). A view with no kept edge is unregistered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

__all__ = ["Edge", "GraphConfig", "GraphResult", "solve_pose_graph"]


@dataclass
class Edge:
    i: int
    j: int
    yaw: float
    t: np.ndarray
    weight: float
    dropped: str | None = None


@dataclass(frozen=True)
class GraphConfig:
    cycle_yaw: float = math.radians(5.0)
    cycle_t: float = 0.25


@dataclass
class GraphResult:
    """``component[v]`` (-1: unregistered), ``yaw`` / ``position`` ``(N, 2)`` in each component's frame (NaN
    for unregistered views), the edges (with ``dropped`` reasons) and each component's views, largest first."""

    component: np.ndarray
    yaw: np.ndarray
    position: np.ndarray
    edges: list[Edge]
    components: list[list[int]] = field(default_factory=list)


def _rot(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


def _wrap(a: np.ndarray | float) -> np.ndarray:
    out: np.ndarray = (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi
    return out


def _components(n: int, edges: list[Edge]) -> list[list[int]]:
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for e in edges:
        parent[find(e.i)] = find(e.j)
    groups: dict[int, list[int]] = {}
    for v in range(n):
        groups.setdefault(find(v), []).append(v)
    comps = [sorted(g) for g in groups.values() if len(g) > 1]
    return sorted(comps, key=lambda g: (-len(g), g[0]))


def _tree(views: list[int], edges: list[Edge]) -> tuple[dict[int, float], dict[int, np.ndarray], set[int]]:
    """Poses along a maximum-weight spanning tree (Prim from the first view) and the tree's edge ids."""
    root = views[0]
    yaw, pos = {root: 0.0}, {root: np.zeros(2)}
    used: set[int] = set()
    while len(yaw) < len(views):
        best = None
        for k, e in enumerate(edges):
            if (e.i in yaw) != (e.j in yaw) and (best is None or e.weight > edges[best].weight):
                best = k
        if best is None:
            break
        e = edges[best]
        used.add(best)
        if e.i in yaw:
            yaw[e.j] = float(_wrap(yaw[e.i] + e.yaw))
            pos[e.j] = pos[e.i] + _rot(yaw[e.i]) @ e.t
        else:
            yaw[e.i] = float(_wrap(yaw[e.j] - e.yaw))
            pos[e.i] = pos[e.j] - _rot(yaw[e.i]) @ e.t
    return yaw, pos, used


def _residual(e: Edge, yaw: dict[int, float], pos: dict[int, np.ndarray]) -> tuple[float, float]:
    dy = abs(float(_wrap(yaw[e.j] - yaw[e.i] - e.yaw)))
    dt = float(np.linalg.norm(pos[e.j] - pos[e.i] - _rot(yaw[e.i]) @ e.t))
    return dy, dt


def _solve(views: list[int], edges: list[Edge], yaw0: dict[int, float], pos0: dict[int, np.ndarray]):  # type: ignore[no-untyped-def]
    idx = {v: k for k, v in enumerate(views)}
    w = np.array([math.sqrt(max(e.weight, 1e-3)) for e in edges])
    ii = np.array([idx[e.i] for e in edges])
    jj = np.array([idx[e.j] for e in edges])
    ey = np.array([e.yaw for e in edges])
    n = len(views)

    def ry(x: np.ndarray) -> np.ndarray:
        y = np.concatenate([[0.0], x])
        out: np.ndarray = w * _wrap(y[jj] - y[ii] - ey)
        return out

    x0 = np.array([yaw0[v] for v in views[1:]])
    y = np.concatenate([[0.0], least_squares(ry, x0, loss="soft_l1", f_scale=0.05).x]) if n > 1 else np.zeros(1)
    rt = np.stack([_rot(y[i]) @ e.t for i, e in zip(ii, edges, strict=True)])  # world offsets

    def rp(x: np.ndarray) -> np.ndarray:
        p = np.concatenate([np.zeros((1, 2)), x.reshape(-1, 2)])
        out: np.ndarray = (w[:, None] * (p[jj] - p[ii] - rt)).ravel()
        return out

    p0 = np.stack([pos0[v] for v in views[1:]]).ravel() if n > 1 else np.zeros(0)
    p = np.concatenate([np.zeros((1, 2)), least_squares(rp, p0, loss="soft_l1", f_scale=0.1).x.reshape(-1, 2)])
    return {v: float(_wrap(y[k])) for v, k in idx.items()}, {v: p[k] for v, k in idx.items()}


def solve_pose_graph(n: int, edges: list[Edge], config: GraphConfig | None = None) -> GraphResult:
    """Poses of ``n`` views from the verified pairs (module docstring)."""
    cfg = config or GraphConfig()
    yaws = np.full(n, np.nan)
    pos = np.full((n, 2), np.nan)
    comp = np.full(n, -1, dtype=np.int64)
    for _round in range(3):
        live = [e for e in edges if e.dropped is None]
        changed = False
        for views in _components(n, live):
            sub = [e for e in live if e.i in views]
            y0, p0, used = _tree(views, sub)
            for k, e in enumerate(sub):  # the cycle check: an edge off the tree against the tree
                if k not in used:
                    dy, dt = _residual(e, y0, p0)
                    if dy > cfg.cycle_yaw or dt > cfg.cycle_t:
                        e.dropped = f"cycle check: {math.degrees(dy):.1f} deg, {dt:.3f} camera heights off the tree"
                        changed = True
            sub = [e for e in sub if e.dropped is None]
            y, p = _solve(views, sub, y0, p0)
            for e in sub:
                dy, dt = _residual(e, y, p)
                if dy > cfg.cycle_yaw or dt > cfg.cycle_t:
                    e.dropped = f"after the solve: {math.degrees(dy):.1f} deg, {dt:.3f} camera heights off"
                    changed = True
            for v in views:
                yaws[v], pos[v] = y[v], p[v]
        if not changed:
            break
    live = [e for e in edges if e.dropped is None]
    comps = _components(n, live)
    yaws[:] = np.nan
    pos[:] = np.nan
    for c, views in enumerate(comps):
        sub = [e for e in live if e.i in views]
        y0, p0, _ = _tree(views, sub)
        y, p = _solve(views, sub, y0, p0)
        for v in views:
            comp[v], yaws[v], pos[v] = c, y[v], p[v]
    return GraphResult(comp, yaws, pos, edges, comps)
