"""Pairwise registration of two panoramas from their 2D layouts and pixels (``layoutmvs register``).

Every length here is in **camera heights** (each view's layout lifted at camera height 1: the tripod keeps
its height, so the views share that scale). A relative pose is ``(yaw, t)``: view B's camera in view A's
frame is at ``t = (x, y)`` (same height), turned by ``yaw`` about +z, so ``X_A = R(yaw) X_B + (t, 0)``.

**Hypotheses** (:func:`pair_hypotheses`). Each view's Manhattan direction ``alpha`` in ``[0, pi/2)`` is the
length-weighted circular mean of its lifted walls' directions (four-fold). The relative yaws tried are
``alpha_A - alpha_B + k pi/2`` (``k = 0..3``); under each, every corner of B is put on every corner of A
(corner-to-corner), and a hypothesis is counted by the corners of B that land within ``corner_tol`` of a
corner of A (two walls of B on two walls of A: wall-to-wall). The best distinct ones (by that count and by
the overlap of the two floor polygons) are refined by a weighted 2D Procrustes over the matched corners (the
*free* yaw, at most ``max_free_yaw`` from the Manhattan one).

**Verification** (:func:`verify`). Each hypothesis is scored by photometry through the planes both layouts
place, SALVe's bird's-eye idea without a network: (1) the *warp*: every pixel of A on its layout (range
``layout_maps``) is moved into B, kept when B's layout does not hide it, sampled from B and compared with
the local (7 x 7) NCC; both ways, averaged; (2) the *top view*: the floor (at ``z = -1``) and the ceiling
(at the two views' mean ceiling) of the part both polygons hold are resampled from each panorama onto one
grid of ``top_cell`` camera heights and compared with the local NCC. The score is the mean of the two.
A pair keeps its best hypothesis only when it is clearly better than its rivals: ``score >= min_score``
and ``(1 - second) / (1 - best) >= ratio`` (the ratio test on the dissimilarities); the margin
``best - second`` is recorded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from scipy import ndimage
from shapely.geometry import Polygon

from layoutmvs.geometry.camera import bearing_grid, project_points
from layoutmvs.io.resize import resize_image
from layoutmvs.layout.layout2d import Layout2D
from layoutmvs.layout.lift import layout_maps, layout_to_room

__all__ = [
    "PairConfig",
    "RegView",
    "Hypothesis",
    "PairResult",
    "make_view",
    "manhattan_direction",
    "pair_hypotheses",
    "verify",
    "register_pair",
    "rot2",
    "wrap_angle",
    "same_pose",
    "inverse_pose",
    "project_pixels",
    "sample_image",
    "local_ncc_map",
    "masked_box_means",
    "polygon_overlap",
    "standardise",
]


@dataclass(frozen=True)
class PairConfig:
    """Settings of the pairwise step (lengths in camera heights)."""

    corner_tol: float = 0.15
    min_overlap: float = 0.3
    candidates: int = 6
    max_free_yaw: float = math.radians(8.0)
    top_cell: float = 0.03
    window: int = 7
    min_score: float = 0.25
    ratio: float = 1.2


@dataclass
class RegView:
    """One panorama as registration sees it: grey image, layout, lifted room (camera heights)."""

    id: str
    gray: np.ndarray  # (h, w) float64 in [0, 1]
    layout: Layout2D
    polygon: np.ndarray  # (N, 2) counter-clockwise floor polygon, camera frame
    corners: np.ndarray  # (N, 2) layout corner order
    ceiling: float  # ceiling above the camera
    alpha: float  # Manhattan direction of the walls, [0, pi/2)
    range_map: np.ndarray  # (h, w) layout range
    element: np.ndarray  # (h, w) element index (0 ceiling, 1 floor, 2.. walls)
    shape: Any = field(repr=False, default=None)  # shapely polygon
    fine: np.ndarray | None = field(repr=False, default=None)  # grey at up to ``fine_height`` rows (top views)


@dataclass
class Hypothesis:
    yaw: float
    t: np.ndarray
    source: str  # "manhattan k=..", "refined"
    matches: int = 0
    overlap: float = 0.0
    warp: float = float("nan")
    top: float = float("nan")
    score: float = -1.0
    kind: str = "same-room"  # or "cross-room" (:mod:`~layoutmvs.pipeline.register_cross`)
    gap: float = float("nan")  # cross-room: the wall's thickness between the two floors
    doorway: tuple[float, float] = (float("nan"), float("nan"))  # cross-room: the floor's evidence each way
    walls: tuple[float, float] = (float("nan"), float("nan"))  # cross-room: the walls' evidence each way
    floor: float = float("nan")  # the floor search's z-score (:mod:`~layoutmvs.pipeline.register_floor`)

    def as_json(self) -> dict[str, Any]:
        def r(x: float) -> float | None:
            return round(float(x), 4) if math.isfinite(x) else None

        return {
            "yaw_deg": r(math.degrees(self.yaw)),
            "t": [r(self.t[0]), r(self.t[1])],
            "source": self.source,
            "corner_matches": self.matches,
            "overlap": r(self.overlap),
            "warp_ncc": r(self.warp),
            "top_view_ncc": r(self.top),
            "score": r(self.score),
            "kind": self.kind,
            "wall_gap": r(self.gap),
            "doorway_evidence": [r(self.doorway[0]), r(self.doorway[1])],
            "doorway_walls": [r(self.walls[0]), r(self.walls[1])],
            "floor_z": r(self.floor),
        }


@dataclass
class PairResult:
    a: int
    b: int
    hypotheses: list[Hypothesis]
    accepted: Hypothesis | None
    margin: float
    ratio: float
    why: str
    accepted_by: str | None = None  # how it was accepted (ACCEPTED_BY); None while rejected


#: How a pair was accepted (``registration.json``'s ``accepted_by``): the layouts' own pair step (its rivals may hold
#: the feature matches' same-room hypothesis, whose ``source`` then says ``features``), the floor search
#: alone (decisive), the floor search with the layouts' pose agreeing, the floor search confirmed by a loop of three,
#: an open floor beyond the layouts, the cross-room step, or the feature matches' cross-room pose with the storey
#: check agreeing (``register --features``).
ACCEPTED_BY = ("layouts", "floor-search", "layouts-agree", "loop", "open-floor", "cross-room", "features")


def rot2(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def wrap_angle(a: float | np.ndarray) -> Any:
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def same_pose(h: Hypothesis, g: Hypothesis, dt: float, dyaw: float) -> bool:
    """Whether two hypotheses are within ``dyaw`` (rad) and ``dt`` (camera heights) of each other."""
    return abs(float(wrap_angle(h.yaw - g.yaw))) <= dyaw and float(np.linalg.norm(h.t - g.t)) <= dt


def inverse_pose(yaw: float, t: np.ndarray) -> tuple[float, np.ndarray]:
    """A's pose in B's frame from B's in A's (``X_A = R(yaw) X_B + (t, 0)``)."""
    inv = float(wrap_angle(-yaw))
    return inv, -(rot2(inv) @ t)


def manhattan_direction(polygon: np.ndarray) -> float:
    """Length-weighted four-fold circular mean of the polygon's edge directions, in ``[0, pi/2)``."""
    e = np.roll(polygon, -1, axis=0) - polygon
    w = np.hypot(e[:, 0], e[:, 1])
    ang = np.arctan2(e[:, 1], e[:, 0])
    z = np.sum(w * np.exp(4j * ang))
    return float(np.angle(z) / 4.0) % (math.pi / 2)


def make_view(pid: str, image: np.ndarray, layout: Layout2D, height: int = 128, fine_height: int = 512) -> RegView:
    """A :class:`RegView` from an RGB panorama (uint8 ``(H, W, 3)``) and its 2D layout (any size); ``fine``
    is the grey image at ``min(H, fine_height)`` rows (the cross-room top views look through doorways)."""

    img = np.asarray(image)
    small = resize_image(img, height) if img.shape[0] != height else img
    to_gray = np.array([0.299, 0.587, 0.114]) / 255.0
    gray = small.astype(np.float64) @ to_gray
    fh = min(img.shape[0], max(fine_height, height))
    fine = gray if fh == height else (resize_image(img, fh) if img.shape[0] != fh else img).astype(np.float64) @ to_gray
    lay = layout if layout.height == height else layout.resized(height)
    room = layout_to_room(lay, 1.0)
    rng, elem = layout_maps(lay, 1.0, dtype=torch.float64)
    return RegView(
        id=pid,
        gray=gray,
        layout=lay,
        polygon=room.polygon_xy,
        corners=room.corners_xy,
        ceiling=float(room.ceiling_z),
        alpha=manhattan_direction(room.polygon_xy),
        range_map=rng.numpy(),
        element=elem.numpy(),
        shape=Polygon(room.polygon_xy).buffer(0),
        fine=fine,
    )


# ----------------------------------------------------------------------------------------------
# hypotheses
# ----------------------------------------------------------------------------------------------


def polygon_overlap(a: RegView, b: RegView, yaw: float, t: np.ndarray) -> float:
    """The area A's and B's floor polygons share with B at ``(yaw, t)``, over the smaller's area."""
    moved = Polygon(b.polygon @ rot2(yaw).T + t)
    if not moved.is_valid:
        moved = moved.buffer(0)
    inter = a.shape.intersection(moved).area
    return float(inter / max(min(a.shape.area, moved.area), 1e-9))


def _procrustes(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray]:
    """Yaw and t minimising ``|R src + t - dst|`` (2D, rows are points)."""
    ms, md = src.mean(0), dst.mean(0)
    h = (src - ms).T @ (dst - md)
    yaw = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    return yaw, md - rot2(yaw) @ ms


def _refine(a: RegView, b: RegView, hyp: Hypothesis, cfg: PairConfig) -> Hypothesis:
    yaw, t = hyp.yaw, hyp.t
    for _ in range(3):
        moved = b.corners @ rot2(yaw).T + t
        d = np.linalg.norm(moved[:, None] - a.corners[None], axis=-1)
        nn = d.argmin(1)
        ok = d[np.arange(len(moved)), nn] < 2 * cfg.corner_tol
        if ok.sum() < 2:
            break
        y2, t2 = _procrustes(b.corners[ok], a.corners[nn[ok]])
        if abs(wrap_angle(y2 - hyp.yaw)) > cfg.max_free_yaw:
            y2 = hyp.yaw
            t2 = (a.corners[nn[ok]] - b.corners[ok] @ rot2(y2).T).mean(0)
        yaw, t = y2, t2
    t = np.asarray(t, dtype=np.float64)
    return Hypothesis(float(yaw), t, "refined", hyp.matches, polygon_overlap(a, b, yaw, t))


def pair_hypotheses(a: RegView, b: RegView, cfg: PairConfig | None = None) -> list[Hypothesis]:
    """The distinct candidate relative poses of B in A's frame, best geometric support first (module docstring)."""
    cfg = cfg or PairConfig()
    found: list[Hypothesis] = []
    for k in range(4):
        yaw = float(wrap_angle(a.alpha - b.alpha + k * math.pi / 2))
        cb = b.corners @ rot2(yaw).T  # (Nb, 2)
        ts = (a.corners[:, None, :] - cb[None, :, :]).reshape(-1, 2)  # (Na * Nb, 2)
        moved = cb[None] + ts[:, None]  # (T, Nb, 2)
        d = np.linalg.norm(moved[:, :, None] - a.corners[None, None], axis=-1).min(-1)  # (T, Nb)
        count = (d < cfg.corner_tol).sum(1)
        for i in np.argsort(-count, kind="stable")[: 4 * cfg.candidates]:
            if count[i] < 2:
                break
            found.append(Hypothesis(yaw, ts[i].copy(), f"manhattan k={k}", int(count[i])))
    # distinct (1 corner tolerance, 3 degrees), then the overlap of the floor polygons
    distinct: list[Hypothesis] = []
    for h in sorted(found, key=lambda h: -h.matches):
        if not any(same_pose(h, g, cfg.corner_tol, math.radians(3)) for g in distinct):
            h.overlap = polygon_overlap(a, b, h.yaw, h.t)
            distinct.append(h)
    good = [h for h in distinct if h.overlap >= cfg.min_overlap]
    good.sort(key=lambda h: (-(h.matches * h.overlap), -h.overlap))
    return [_refine(a, b, h, cfg) for h in good[: cfg.candidates]]


# ----------------------------------------------------------------------------------------------
# verification
# ----------------------------------------------------------------------------------------------


def _bearings(h: int, w: int) -> np.ndarray:
    """Unit bearings of every pixel centre ``(h, w, 3)`` (the camera model of :mod:`layoutmvs.geometry.camera`)."""
    return bearing_grid(h, w, dtype=torch.float64)[0].permute(1, 2, 0).numpy()


def project_pixels(points: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows, columns (index coordinates) and ranges of camera-frame points ``(..., 3)``."""
    pix, rng = project_points(torch.from_numpy(np.ascontiguousarray(points, dtype=np.float64)), h, w)
    uv, r = pix.numpy(), rng.numpy()
    return uv[..., 1] - 0.5, np.mod(uv[..., 0], w) - 0.5, r


def sample_image(img: np.ndarray, rows: np.ndarray, cols: np.ndarray, order: int = 1) -> np.ndarray:
    out: np.ndarray = ndimage.map_coordinates(img, [rows.ravel(), cols.ravel()], order=order, mode="grid-wrap")
    return out.reshape(rows.shape)


def masked_box_means(mask: np.ndarray, window: int, *values: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """``(n, means)``: ``n`` ``(h, w)`` the share of each ``window`` x ``window`` box (zero-padded) inside ``mask``,
    and per array of ``values`` ``(h, w)`` its mean over the box's pixels in ``mask`` (0 where none)."""
    m = mask.astype(np.float64)

    def f(z: np.ndarray) -> np.ndarray:
        out: np.ndarray = ndimage.uniform_filter(z, window, mode="constant")
        return out

    n = f(m)
    nn = np.maximum(n, 1e-9)
    return n, [f(v * m) / nn for v in values]


def standardise(values: np.ndarray, valid: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """``(z, ok)``: ``values`` ``(h, w)`` standardised by their mean and deviation over the ``valid`` pixels of each
    box (:func:`masked_box_means`), clipped at 3; ``ok`` where a box is at least 0.6 valid and not flat (variance
    over 1e-4), ``z`` 0 elsewhere. Summed products of two such maps approximate a local NCC summed over the area."""
    n, (mu, mvv) = masked_box_means(valid, window, values, values * values)
    var = mvv - mu * mu
    ok = valid & (n > 0.6) & (var > 1e-4)
    z = np.where(ok, (values - mu) / np.sqrt(np.maximum(var, 1e-12)), 0.0)
    return np.clip(z, -3.0, 3.0), ok


def local_ncc_map(
    x: np.ndarray, y: np.ndarray, mask: np.ndarray, window: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The local NCC of ``x`` and ``y`` ``(h, w)`` over ``window`` x ``window`` boxes of the pixels in ``mask``:
    ``(ncc, covered, textured)``, ``covered`` where more than 0.6 of a box lies in ``mask`` (and the pixel too),
    ``textured`` where both variances also exceed 1e-4; ``ncc`` is 0 outside ``textured``."""
    n, (mx, my, mxx, myy, mxy) = masked_box_means(mask, window, x, y, x * x, y * y, x * y)
    covered = (n > 0.6) & mask
    vx = mxx - mx * mx
    vy = myy - my * my
    textured = (vx > 1e-4) & (vy > 1e-4) & covered
    ncc = np.zeros_like(x)
    ncc[textured] = (mxy - mx * my)[textured] / np.sqrt(vx[textured] * vy[textured])
    return ncc, covered, textured


def _local_ncc(x: np.ndarray, y: np.ndarray, mask: np.ndarray, window: int) -> float:
    """Mean local NCC of ``x`` and ``y`` over the windows mostly inside ``mask`` (NaN when too few)."""
    ncc, covered, textured = local_ncc_map(x, y, mask, window)
    if covered.sum() < 50 or textured.sum() < 50:
        return float("nan")
    return float(np.clip(ncc[textured], -1, 1).mean())


def _warp_ncc(a: RegView, b: RegView, yaw: float, t: np.ndarray, window: int) -> float:
    h, w = a.gray.shape
    pts = _bearings(h, w) * a.range_map[..., None]
    R = np.eye(3)
    R[:2, :2] = rot2(yaw)
    t3 = np.array([t[0], t[1], 0.0])
    pb = (pts - t3) @ R  # R^T (X - t)
    rows, cols, r = project_pixels(pb, *b.gray.shape)
    hide = sample_image(b.range_map, rows, cols, order=0)
    visible = (a.range_map > 0) & (hide > 0) & (r <= 1.03 * hide + 0.02) & (r > 0.05)
    same = sample_image(b.element.astype(np.float64), rows, cols, order=0)
    cls_a, cls_b = np.minimum(a.element, 2), np.minimum(same, 2)
    visible &= cls_a == cls_b  # floor on floor, ceiling on ceiling, wall on wall
    return _local_ncc(a.gray, sample_image(b.gray, rows, cols), visible, window)


def _top_ncc(a: RegView, b: RegView, yaw: float, t: np.ndarray, cfg: PairConfig) -> float:
    moved = Polygon(b.polygon @ rot2(yaw).T + t).buffer(0)
    both = a.shape.intersection(moved)
    if both.is_empty or both.area < 0.05:
        return float("nan")
    x0, y0, x1, y1 = both.bounds
    xs = np.arange(x0, x1, cfg.top_cell) + cfg.top_cell / 2
    ys = np.arange(y0, y1, cfg.top_cell) + cfg.top_cell / 2
    gx, gy = np.meshgrid(xs, ys)
    from shapely import contains_xy

    inside = contains_xy(both, gx, gy)
    R = np.eye(3)
    R[:2, :2] = rot2(yaw)
    t3 = np.array([t[0], t[1], 0.0])
    scores = []
    for z in (-1.0, 0.5 * (a.ceiling + b.ceiling)):
        pa = np.stack([gx, gy, np.full_like(gx, z)], axis=-1)
        pb = (pa - t3) @ R
        vals, keep = [], inside.copy()
        for view, p in ((a, pa), (b, pb)):
            rows, cols, r = project_pixels(p, *view.gray.shape)
            hide = sample_image(view.range_map, rows, cols, order=0)
            keep &= r <= 1.03 * hide + 0.02
            vals.append(sample_image(view.gray, rows, cols))
        s = _local_ncc(vals[0], vals[1], keep, cfg.window)
        if math.isfinite(s):
            scores.append(s)
    return float(np.mean(scores)) if scores else float("nan")


def verify(a: RegView, b: RegView, hyp: Hypothesis, cfg: PairConfig | None = None) -> Hypothesis:
    """Fill ``hyp``'s photometric scores (module docstring) and return it."""
    cfg = cfg or PairConfig()
    R_inv_yaw = -hyp.yaw
    t_inv = -(rot2(R_inv_yaw) @ hyp.t)
    ab = _warp_ncc(a, b, hyp.yaw, hyp.t, cfg.window)
    ba = _warp_ncc(b, a, R_inv_yaw, t_inv, cfg.window)
    warps = [s for s in (ab, ba) if math.isfinite(s)]
    hyp.warp = float(np.mean(warps)) if warps else float("nan")
    hyp.top = _top_ncc(a, b, hyp.yaw, hyp.t, cfg)
    parts = [s for s in (hyp.warp, hyp.top) if math.isfinite(s)]
    hyp.score = float(np.mean(parts)) if len(parts) == 2 else (-1.0 if not parts else 0.5 * parts[0] - 0.5)
    return hyp


def register_pair(
    a: RegView, b: RegView, ia: int, ib: int, cfg: PairConfig | None = None, extra: list[Hypothesis] | None = None
) -> PairResult:
    """Hypotheses of B in A's frame, each verified, and the ratio test (module docstring).

    ``extra``: more hypotheses, already verified (the feature matches'): one within a corner tolerance and 3
    degrees of the layouts' hypotheses replaces them when it scores higher, else it is dropped (a pose is one
    rival, whatever found it); a pose of its own joins them."""
    cfg = cfg or PairConfig()
    hyps = [verify(a, b, h, cfg) for h in pair_hypotheses(a, b, cfg)]
    for e in extra or ():
        twins = [h for h in hyps if same_pose(h, e, cfg.corner_tol, math.radians(3))]
        if not twins or e.score > max(h.score for h in twins):
            hyps = [h for h in hyps if not any(h is t for t in twins)] + [e]
    hyps.sort(key=lambda h: -h.score)
    if not hyps:
        return PairResult(
            ia, ib, [], None, 0.0, 0.0, "no hypothesis: the floor polygons never overlap under any alignment"
        )
    best = hyps[0].score
    second = hyps[1].score if len(hyps) > 1 else -1.0
    ratio = (1 - second) / max(1 - best, 1e-6)
    margin = best - second
    if best < cfg.min_score:
        return PairResult(ia, ib, hyps, None, margin, ratio, f"best score {best:.3f} < {cfg.min_score}")
    if ratio < cfg.ratio:
        return PairResult(ia, ib, hyps, None, margin, ratio, f"ratio {ratio:.3f} < {cfg.ratio}: a rival is as good")
    return PairResult(ia, ib, hyps, hyps[0], margin, ratio, "accepted", "layouts")
