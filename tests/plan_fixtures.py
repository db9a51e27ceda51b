"""Hand-made storey plans (``fused/plan.json``'s shape, docs/design.md "Storey plan") for the drawing and export
tests: a 3-room flat and a generated 20-room storey (rooms partitioning a rectangle, shared walls 0.1-0.2 m
thick, doors and passages, 1-4 cameras per room with long panorama ids)."""

from __future__ import annotations

import random
from typing import Any

OUTER = 0.2


def _room(rid: str, name: str | None, x0: float, y0: float, x1: float, y1: float, views: list[str]) -> dict[str, Any]:
    poly = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    w, h = x1 - x0, y1 - y0
    return {
        "id": rid,
        "name": name,
        "source_rooms": [rid.lower()],
        "polygon": poly,
        "area": w * h,
        "perimeter": 2 * (w + h),
        "floor_z": 0.0,
        "ceiling_z": 2.6,
        "ceiling_height": 2.6,
        "views": views,
        "walls": [],
    }


def _plan(rooms: list[dict], walls: list[dict], openings: list[dict], units: str = "m") -> dict[str, Any]:
    rooms = sorted(rooms, key=lambda r: -r["area"])
    return {
        "version": 1,
        "written_by": "layoutmvs fuse",
        "units": units,
        "settings": {
            "manhattan": True,
            "manhattan_tol_deg": 5.0,
            "default_thickness": 0.15,
            "max_thickness": 0.5,
            "merge_open_plan": True,
        },
        "manhattan": {"directions_deg": [0.0, 90.0], "snaps": []},
        "rooms": rooms,
        "walls": walls,
        "openings": openings,
    }


def three_rooms(units: str = "m") -> tuple[dict[str, Any], dict[str, list[float]]]:
    """A 8 x 5 m flat (centre lines): a living room on the left, a kitchen and a bedroom on the right; a door
    and a passage. Returns ``(plan, cameras)`` (panorama id -> world ``[x, y]``)."""
    t, ti = OUTER, 0.12
    h = t / 2
    rooms = [
        _room("R1", "living <&> \x1b[31m\u202eroom", h, h, 5 - ti / 2, 5 - h, ["floor_01_partial_room_01_pano_1"]),
        _room("R2", "kitchen", 5 + ti / 2, 2.5 + ti / 2, 8 - h, 5 - h, ["floor_01_partial_room_02_pano_2"]),
        _room("R3", None, 5 + ti / 2, h, 8 - h, 2.5 - ti / 2, ["floor_01_partial_room_03_pano_3", "p<4>"]),
    ]
    walls = [
        {"id": "W1", "rooms": ["R1"], "line": [[0, 0], [5, 0]], "thickness": t, "thickness_source": "assumed"},
        {"id": "W2", "rooms": ["R3"], "line": [[5, 0], [8, 0]], "thickness": t, "thickness_source": "assumed"},
        {"id": "W3", "rooms": ["R3"], "line": [[8, 0], [8, 2.5]], "thickness": t, "thickness_source": "assumed"},
        {"id": "W4", "rooms": ["R2"], "line": [[8, 2.5], [8, 5]], "thickness": t, "thickness_source": "assumed"},
        {"id": "W5", "rooms": ["R2"], "line": [[8, 5], [5, 5]], "thickness": t, "thickness_source": "assumed"},
        {"id": "W6", "rooms": ["R1"], "line": [[5, 5], [0, 5]], "thickness": t, "thickness_source": "assumed"},
        {"id": "W7", "rooms": ["R1"], "line": [[0, 5], [0, 0]], "thickness": t, "thickness_source": "assumed"},
        {
            "id": "W8",
            "rooms": ["R1", "R3"],
            "line": [[5, 0], [5, 2.5]],
            "thickness": ti,
            "thickness_source": "measured",
        },
        {
            "id": "W9",
            "rooms": ["R1", "R2"],
            "line": [[5, 2.5], [5, 5]],
            "thickness": ti,
            "thickness_source": "measured",
        },
        {
            "id": "W10",
            "rooms": ["R2", "R3"],
            "line": [[5, 2.5], [8, 2.5]],
            "thickness": ti,
            "thickness_source": "measured",
        },
    ]
    openings = [
        {
            "id": "O1",
            "wall": "W8",
            "rooms": ["R1", "R3"],
            "center": [5, 1.2],
            "width": 0.9,
            "kind": "door",
            "views": [],
        },
        {
            "id": "O2",
            "wall": "W9",
            "rooms": ["R1", "R2"],
            "center": [5, 3.8],
            "width": 1.4,
            "kind": "passage",
            "views": [],
        },
        {
            "id": "O3",
            "wall": "W10",
            "rooms": ["R2", "R3"],
            "center": [6.5, 2.5],
            "width": 0.8,
            "kind": "door",
            "views": [],
        },
    ]
    cams = {
        "floor_01_partial_room_01_pano_1": [2.4, 2.6],
        "floor_01_partial_room_02_pano_2": [6.6, 3.9],
        "floor_01_partial_room_03_pano_3": [6.0, 1.2],
        "p<4>": [7.2, 1.4],
    }
    return _plan(rooms, walls, openings, units), cams


def storey(n_cols: int = 5, n_rows: int = 4, seed: int = 1) -> tuple[dict[str, Any], dict[str, list[float]]]:
    """A generated storey of ``n_cols x n_rows`` rooms: row bands of different heights, each cut into rooms
    by its own vertical walls (0.1-0.2 m thick), horizontal walls 0.15 m; a door or passage in most shared
    walls; 1-4 cameras per room."""
    rng = random.Random(seed)
    width = 4.0 * n_cols
    ys = [0.0]
    for _ in range(n_rows):
        ys.append(ys[-1] + rng.uniform(3.0, 5.5))
    rows = []  # per row: x breakpoints (centre lines) and the thickness of each inner vertical wall
    for _ in range(n_rows):
        cuts = sorted(rng.uniform(0.6, n_cols - 0.6) * 4.0 for _ in range(n_cols - 1))
        xs = [0.0]
        for c in cuts:
            xs.append(max(c, xs[-1] + 2.2))
        xs = [x for x in xs if x < width - 2.2] + [width]
        rows.append((xs, [round(rng.uniform(0.1, 0.2), 2) for _ in xs]))
    th = 0.15
    rooms, walls, openings, cams = [], [], [], {}
    grid: dict[tuple[int, int], str] = {}
    k = 0
    names = ["kitchen", "bath", "bedroom", "study", "hall", None, None]
    for j, (xs, tv) in enumerate(rows):
        tb = OUTER if j == 0 else th
        tt = OUTER if j == n_rows - 1 else th
        for i in range(len(xs) - 1):
            k += 1
            tl = OUTER if i == 0 else tv[i]
            tr = OUTER if i == len(xs) - 2 else tv[i + 1]
            x0, x1, y0, y1 = xs[i] + tl / 2, xs[i + 1] - tr / 2, ys[j] + tb / 2, ys[j + 1] - tt / 2
            views = []
            for n in range(rng.randint(1, 4)):
                pid = f"floor_01_partial_room_{k:02d}_pano_{rng.randint(1, 60)}_{n}"
                views.append(pid)
                cams[pid] = [rng.uniform(x0 + 0.4, x1 - 0.4), rng.uniform(y0 + 0.4, y1 - 0.4)]
            name = rng.choice(names)
            rooms.append(_room(f"T{k}", name and f"{name} {k}", x0, y0, x1, y1, views))
            grid[(i, j)] = f"T{k}"
    # ids by area as the builder numbers them
    order = sorted(rooms, key=lambda r: -r["area"])
    rename = {r["id"]: f"R{n + 1}" for n, r in enumerate(order)}
    for r in rooms:
        r["id"] = rename[r["id"]]
    grid = {key: rename[v] for key, v in grid.items()}

    def room_at(j: int, x: float) -> str:
        xs = rows[j][0]
        i = max(n for n in range(len(xs) - 1) if xs[n] <= x)
        return grid[(i, j)]

    def add_wall(a, b, rs, t):
        wid = f"W{len(walls) + 1}"
        walls.append({"id": wid, "rooms": rs, "line": [a, b], "thickness": t, "thickness_source": "measured"})
        length = abs(b[0] - a[0]) + abs(b[1] - a[1])
        if len(rs) == 2 and length > 1.3 and rng.random() < 0.8:
            kind = "door" if rng.random() < 0.75 else "passage"
            w = 0.9 if kind == "door" else min(1.6, length - 0.5)
            f = rng.uniform(0.3, 0.7)
            lo, hi = w / 2 + 0.15, length - w / 2 - 0.15
            s = min(max(f * length, lo), hi)
            d = [(b[0] - a[0]) / length, (b[1] - a[1]) / length]
            c = [a[0] + d[0] * s, a[1] + d[1] * s]
            openings.append(
                {
                    "id": f"O{len(openings) + 1}",
                    "wall": wid,
                    "rooms": rs,
                    "center": c,
                    "width": w,
                    "kind": kind,
                    "views": [],
                }
            )

    for j in range(n_rows + 1):  # horizontal lines, cut at every vertical wall of the rows on either side
        brk = sorted({x for jj in (j - 1, j) if 0 <= jj < n_rows for x in rows[jj][0]})
        for a, b in zip(brk[:-1], brk[1:], strict=True):
            m = (a + b) / 2
            rs = [room_at(jj, m) for jj in (j - 1, j) if 0 <= jj < n_rows]
            add_wall([a, ys[j]], [b, ys[j]], rs, OUTER if len(rs) == 1 else th)
    for j, (xs, tv) in enumerate(rows):
        for i, x in enumerate(xs):
            rs = [grid[(ii, j)] for ii in (i - 1, i) if 0 <= ii < len(xs) - 1]
            add_wall([x, ys[j]], [x, ys[j + 1]], rs, OUTER if len(rs) == 1 else tv[i])
    return _plan(rooms, walls, openings), cams
