"""A synthetic storey for the plan's tests: three true rooms with walls of known thickness.

``A`` (0..5 x 0..4) and ``B`` (5.2..9.2 x 0..4) share a 0.2 m wall with a 0.9 m door at y 1.5..2.4; ``C``
(0..9.2 x 4.15..8.15, open plan) lies behind a 0.15 m wall. Views ``a1, a2`` in A (``a2``'s visible floor goes
through the door to x = 7), ``b1, b2`` in B and ``b3``, whose layout is B widened 0.3 m into A (an overlapping
neighbour); ``c1`` sees C's west part (a wall at x = 5.5 the network made up), ``c2`` its east part (x >= 3.5),
so fusion makes two rooms of C (their floors overlap by 36 % of the smaller). Planes carry 1 cm of noise.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from layoutmvs.formats.record_types import ViewRecord
from layoutmvs.layout.lift import layout_element_planes
from layoutmvs.layout.room_layout import room_to_layout2d
from layoutmvs.methods import ViewEstimate
from layoutmvs.methods.record_builder import record_from_estimate

H = 64
FLOOR, CEIL = 0.0, 2.7


def box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


TRUE_ROOMS = {"A": box(0, 0, 5, 4), "B": box(5.2, 0, 9.2, 4), "C": box(0, 4.15, 9.2, 8.15)}
DOOR = (5.1, 1.95, 0.9)  # centre x, y, width
#: pano id -> (true room, camera xy, the box its layout sees)
VIEWS = {
    "a1": ("A", (1.5, 1.5), box(0, 0, 5, 4)),
    "a2": ("A", (3.5, 2.5), box(0, 0, 5, 4)),
    "b1": ("B", (7.0, 1.5), box(5.2, 0, 9.2, 4)),
    "b2": ("B", (8.0, 3.0), box(5.2, 0, 9.2, 4)),
    "b3": ("B", (6.5, 2.5), box(4.9, 0, 9.2, 4)),
    "c1": ("C", (2.0, 6.0), box(0, 4.15, 5.5, 8.15)),
    "c2": ("C", (7.5, 6.0), box(3.5, 4.15, 9.2, 8.15)),
}
LEAK = np.array([[0, 0], [5, 0], [5, 1.5], [7, 1.5], [7, 2.4], [5, 2.4], [5, 4], [0, 4]], dtype=np.float64)


def pose(yaw: float, x: float, y: float, z: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], dtype=np.float64)


def record(pid: str, T: np.ndarray, poly: np.ndarray, rng: np.random.Generator, noise: float, measured: bool = True):
    layout = room_to_layout2d(poly, FLOOR, CEIL, T, H, 2 * H)
    planes = layout_element_planes(layout, float(T[2, 3] - FLOOR))
    planes[:, 3] += rng.normal(0.0, noise, planes.shape[0])
    E = planes.shape[0]
    est = ViewEstimate(planes, np.full(E, measured), np.full(E, 0.6), "test")
    return ViewRecord.from_json(record_from_estimate(pid, T, (H, 2 * H), est, layout), pid)


def storey_records(noise: float = 0.01, seed: int = 0, leak: bool = True) -> list[ViewRecord]:
    rng = np.random.default_rng(seed)
    out = []
    for k, (pid, (_, (x, y), poly)) in enumerate(VIEWS.items()):
        rec = record(pid, pose(0.3 * k, x, y, 1.5), poly, rng, noise)
        if pid == "a2" and leak:
            rec = replace(rec, floor_polygon=LEAK.copy())
        out.append(rec)
    return out
