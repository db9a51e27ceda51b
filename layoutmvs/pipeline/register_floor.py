"""The floor search: two panoramas of one room registered from their floors alone, without their layouts.

The floor is the one plane whose place every view knows exactly: ``z = -1`` in camera heights, whatever its
predicted layout says. A predicted layout's walls are often 0.2 to 1 camera height off, so poses from its
corners are off too; the floor search does not use the layout to place anything. Lengths in camera heights
and a pose ``(yaw, t)`` as in :mod:`~layoutmvs.pipeline.register_pairs` (``X_A = R(yaw) X_B + (t, 0)``).

**Top views** (:func:`floor_views`). The *whole* lower hemisphere of a panorama (the floor, and where the
floor ends, the walls smeared over the plane) is resampled onto a square grid of ``cell`` camera heights,
``extent`` around the camera, out to ``radius``, in the view's Manhattan frame turned by ``k pi / 2 + d``
(``k = 0..3``, ``d`` in ``offsets``): the Manhattan direction is the panorama's own, from its lines
(:func:`~layoutmvs.layout.line_evidence.line_evidence`), so no layout enters. Each of three channels (the grey
level and two colour differences, red and blue minus grey) is standardised by its local mean and deviation
over ``window`` cells. Unmasked on purpose: the outline of the room, where the floor's texture gives way to the
smeared walls, and its doorways are at one place for every view of the room, and they pin the translation
where the floor's own texture repeats (stripes, tiles).

**Search** (:func:`floor_search`). Under each yaw, the translation is searched over the whole grid by FFT
correlation; the score of a shift is the products summed over the cells both views see, over the square root
of their count: a z-score, which grows with the overlap when the two agree and not when they do not. The
``peaks`` best local maxima per yaw are refined to a sub-cell peak (a parabola per axis).

**Decision** (:func:`floor_decide`). A hypothesis is *consistent* with the two predicted layouts when their
floor polygons overlap by at least ``min_overlap`` (of the smaller) and each camera lies inside the other's
polygon grown by ``inside``: coarse checks that a layout a few tenths off still passes. The best consistent
hypothesis is kept when it is decisive on its own (z-score at least ``min_z`` and at least ``ratio`` times
its best rival's, the best distinct hypothesis of any yaw, consistent or not) or when the layouts' own pair
step (:func:`~layoutmvs.pipeline.register_pairs.register_pair`) accepted the same pose (within ``agree_t``
camera heights and ``agree_yaw``): two independent kinds of evidence agreeing. The pose kept is the floor
search's (the layouts' corners place it less well).

An *open floor*: where the best hypothesis of all is **not** consistent with the layouts (the two views see one
floor through a wide opening, or a predicted layout cut the room short), it is still kept when it is decisive
on its own (as above: ``min_z``, ``ratio``) and the two cameras are at least ``open_baseline`` apart: at a
baseline near 0 the walls smeared around each camera are alike whatever the place, and such a pose is refused.

**Loops of three** (:func:`confirm_by_loops`). Where a texture repeats, the right pose's rival (one period
off) scores nearly as well and the ratio test refuses the pair. A refused pair's best consistent hypothesis is
still a *candidate* when its z-score is at least ``min_z`` and its ratio at least ``loop_ratio``; it is kept when
it closes a loop of three views with two other kept pairs or candidates: the composed pose of ``i -> j -> k``
within ``loop_t`` camera heights and ``loop_yaw`` of ``i -> k``'s. Three independent searches that agree to a few
centimetres are rarely all wrong the same way, while each rival one period off breaks the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.fft import irfft2, next_fast_len, rfft2
from shapely.geometry import Point

from layoutmvs.io.resize import resize_image

from .register_pairs import (
    Hypothesis,
    PairResult,
    RegView,
    inverse_pose,
    polygon_overlap,
    project_pixels,
    rot2,
    same_pose,
    sample_image,
    standardise,
    verify,
    wrap_angle,
)

__all__ = ["FloorConfig", "FloorViews", "floor_views", "floor_search", "floor_decide", "confirm_by_loops", "CANDIDATE"]

#: the prefix of the ``why`` of a refused pair whose first hypothesis is a loop candidate (:func:`confirm_by_loops`)
CANDIDATE = "floor search (a loop candidate)"


@dataclass(frozen=True)
class FloorConfig:
    """Settings of the floor search (lengths in camera heights, angles in radians, areas in camera heights
    squared); the module docstring says what each does."""

    cell: float = 0.04
    extent: float = 4.0
    radius: float = 3.5
    window: int = 5
    blur: float = 0.7
    offsets: tuple[float, ...] = tuple(math.radians(d) for d in (-3, -2, -1, 0, 1, 2, 3))
    fine_height: int = 512
    min_area: float = 2.0
    peaks: int = 6
    min_overlap: float = 0.5
    inside: float = 0.2
    min_z: float = 2.0
    ratio: float = 1.5
    distinct: float = 0.3
    agree_t: float = 0.3
    agree_yaw: float = math.radians(3.0)
    open_baseline: float = 0.3
    loop_ratio: float = 1.05
    loop_t: float = 0.05
    loop_yaw: float = math.radians(1.0)


@dataclass
class FloorViews:
    """One view's floor top views: ``alpha`` its Manhattan direction (from its lines), ``ref`` the rfft2 of its
    channels and mask in the unturned frame (``k = 0``, ``d = 0``; the view as *A*), and ``turned`` per ``(k, d)``
    the rfft2 of its channels and mask flipped in both axes (the view as *B*, ready to correlate; complex64,
    about 70 MB a view at the defaults: :func:`~layoutmvs.pipeline.register._floor_hypotheses` keeps one view's
    at a time)."""

    alpha: float
    n: int
    shape: tuple[int, int]
    ref: tuple[list[np.ndarray], np.ndarray]
    turned: dict[tuple[int, int], tuple[list[np.ndarray], np.ndarray]] = field(repr=False)


def _channels(image: np.ndarray, height: int) -> list[np.ndarray]:
    img = resize_image(image, height) if image.shape[0] != height else image
    x = np.asarray(img, dtype=np.float64) / 255.0
    grey = x @ np.array([0.299, 0.587, 0.114])
    return [grey, x[..., 0] - grey, x[..., 2] - grey]


def floor_views(image: np.ndarray, cfg: FloorConfig | None = None) -> FloorViews:
    """The top views of an RGB panorama (uint8 ``(H, W = 2H, 3)``, levelled) (module docstring)."""
    cfg = cfg or FloorConfig()
    from layoutmvs.layout.line_evidence import line_evidence  # lazy: kornia-free until needed

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.shape[1] != 2 * img.shape[0]:
        raise ValueError(f"image: expected (H, 2H, 3), got {img.shape}")
    alpha = float(line_evidence(resize_image(img, 256) if img.shape[0] != 256 else img).yaw)
    chans = _channels(img, min(img.shape[0], cfg.fine_height))
    h, w = chans[0].shape
    m = int(round(2 * cfg.extent / cfg.cell))
    c = -cfg.extent + (np.arange(m) + 0.5) * cfg.cell
    grid = np.stack(np.meshgrid(c, c), axis=-1)  # [row, col] = (x = col, y = row)
    valid = np.hypot(grid[..., 0], grid[..., 1]) < cfg.radius
    shape = (next_fast_len(2 * m - 1, real=True),) * 2
    turned: dict[tuple[int, int], tuple[list[np.ndarray], np.ndarray]] = {}
    centre = min(range(len(cfg.offsets)), key=lambda i: abs(cfg.offsets[i]))
    ref: tuple[list[np.ndarray], np.ndarray] | None = None
    for k in range(4):
        for d, off in enumerate(cfg.offsets):
            p = grid @ rot2(alpha - k * math.pi / 2 + off).T  # camera frame: X = R(phi) u
            pts = np.concatenate([p, -np.ones(p.shape[:-1] + (1,))], axis=-1)
            rows, cols, _ = project_pixels(pts, h, w)
            zs, seen = [], np.zeros_like(valid)
            for ch in chans:
                z, ok = standardise(ndimage.gaussian_filter(sample_image(ch, rows, cols), cfg.blur), valid, cfg.window)
                zs.append(z)
                seen |= ok
            mask = seen.astype(np.float32)
            zs32 = [z.astype(np.float32) for z in zs]
            turned[(k, d)] = ([rfft2(z[::-1, ::-1], shape) for z in zs32], rfft2(mask[::-1, ::-1], shape))
            if k == 0 and d == centre:
                ref = ([rfft2(z, shape) for z in zs32], rfft2(mask, shape))
    assert ref is not None
    return FloorViews(alpha, m, shape, ref, turned)


def _para(lo: float, mid: float, hi: float) -> float:
    den = lo - 2 * mid + hi
    return float(np.clip(0.5 * (lo - hi) / den, -0.5, 0.5)) if den < 0 and math.isfinite(lo + hi) else 0.0


def floor_search(fa: FloorViews, fb: FloorViews, cfg: FloorConfig | None = None) -> list[Hypothesis]:
    """B's candidate poses in A's frame from the two floors, best z-score first (``Hypothesis.floor``)."""
    cfg = cfg or FloorConfig()
    n, shape = fa.n, fa.shape
    za, ma = fa.ref
    out: list[Hypothesis] = []
    size = max(3, int(round(0.28 / cfg.cell)) | 1)
    if not fb.turned:
        raise ValueError("floor_search: B's turned top views were dropped (floor_views makes them)")
    for (k, d), (zb, mb) in fb.turned.items():
        prod = sum(a * z for a, z in zip(za, zb, strict=True))
        s = irfft2(prod, shape)[: 2 * n - 1, : 2 * n - 1].astype(np.float64) / len(za)
        c = irfft2(ma * mb, shape)[: 2 * n - 1, : 2 * n - 1].astype(np.float64)
        score = np.where(c * cfg.cell**2 >= cfg.min_area, s / np.sqrt(np.maximum(c, 1.0)), -np.inf)
        top = ndimage.maximum_filter(score, size=size, mode="constant", cval=-np.inf)
        idx = np.argwhere((score == top) & np.isfinite(score))
        idx = idx[np.argsort(-score[idx[:, 0], idx[:, 1]], kind="stable")[: cfg.peaks]]
        # A's cell u holds B's cell u - tau: x_A = R(alpha_A) u, x_B = R(phi_B) (u - tau)
        phi_b = fb.alpha - k * math.pi / 2 + cfg.offsets[d]
        yaw = float(wrap_angle(fa.alpha - phi_b))
        last = 2 * n - 2
        for i, j in idx:
            fi = _para(score[i - 1, j], score[i, j], score[i + 1, j]) if 0 < i < last else 0.0
            fj = _para(score[i, j - 1], score[i, j], score[i, j + 1]) if 0 < j < last else 0.0
            tau = np.array([(j - (n - 1) + fj) * cfg.cell, (i - (n - 1) + fi) * cfg.cell])
            h = Hypothesis(yaw, rot2(fa.alpha) @ tau, f"floor k={k} d={math.degrees(cfg.offsets[d]):+.0f}")
            h.floor = float(score[i, j])
            out.append(h)
    out.sort(key=lambda h: -h.floor)
    return out


def consistent(a: RegView, b: RegView, h: Hypothesis, cfg: FloorConfig) -> bool:
    """Whether ``h`` agrees with the two (predicted) layouts coarsely (module docstring)."""
    if polygon_overlap(a, b, h.yaw, h.t) < cfg.min_overlap:
        return False
    back = inverse_pose(h.yaw, h.t)[1]  # A's camera in B's frame
    return bool(a.shape.buffer(cfg.inside).contains(Point(*h.t)) and b.shape.buffer(cfg.inside).contains(Point(*back)))


def floor_decide(
    a: RegView, b: RegView, hyps: list[Hypothesis], layouts: PairResult, cfg: FloorConfig | None = None
) -> PairResult:
    """The pair's result from the floor search ``hyps`` and the layouts' own ``layouts`` (module docstring)."""
    cfg = cfg or FloorConfig()

    def against_rival(h: Hypothesis) -> tuple[list[Hypothesis], float, float]:
        """``h`` and its best distinct rival (the hypotheses to record), the ratio and the relative margin."""
        rival = next((g for g in hyps if not same_pose(g, h, cfg.distinct, math.radians(3.0))), None)
        second = rival.floor if rival is not None else 0.0
        shown = [h] + ([rival] if rival is not None else [])
        return shown, h.floor / max(second, 1e-6), (h.floor - second) / max(h.floor, 1e-6)

    ok = [h for h in hyps if consistent(a, b, h, cfg)]
    top = hyps[0] if hyps else None
    if top is not None and (not ok or ok[0] is not top) and float(np.linalg.norm(top.t)) >= cfg.open_baseline:
        shown, ratio, margin = against_rival(top)
        if top.floor >= cfg.min_z and ratio >= cfg.ratio:
            verify(a, b, top)
            why = "accepted (floor search, an open floor beyond the layouts)"
            return PairResult(layouts.a, layouts.b, shown + layouts.hypotheses, top, margin, ratio, why, "open-floor")
    if not ok:
        why = f"floor search: no hypothesis agrees with the two layouts; layouts: {layouts.why}"
        return PairResult(layouts.a, layouts.b, layouts.hypotheses + hyps[:3], None, 0.0, 0.0, why)
    best = ok[0]
    shown, ratio, margin = against_rival(best)
    agree = layouts.accepted is not None and same_pose(best, layouts.accepted, cfg.agree_t, cfg.agree_yaw)
    decisive = best.floor >= cfg.min_z and ratio >= cfg.ratio
    if not (agree or decisive):
        head = CANDIDATE if best.floor >= cfg.min_z and ratio >= cfg.loop_ratio else "floor search"
        why = (
            f"{head}: z {best.floor:.2f}, ratio {ratio:.2f} (needs {cfg.min_z} and {cfg.ratio}, the layouts' "
            f"pose or a loop of three); layouts: {layouts.why}"
        )
        return PairResult(layouts.a, layouts.b, shown + layouts.hypotheses, None, margin, ratio, why)
    verify(a, b, best)  # the photometric scores through the layouts, for the record and the edge's weight
    why = "accepted (floor search" + (", the layouts agree)" if agree else ")")
    by = "layouts-agree" if agree else "floor-search"
    return PairResult(layouts.a, layouts.b, shown + layouts.hypotheses, best, margin, ratio, why, by)


def _compose(y1: float, t1: np.ndarray, y2: float, t2: np.ndarray) -> tuple[float, np.ndarray]:
    """``i -> k`` from ``i -> j`` (``y1``, ``t1``) and ``j -> k`` (``y2``, ``t2``)."""
    return float(wrap_angle(y1 + y2)), t1 + rot2(y1) @ t2


def confirm_by_loops(
    pairs: list[PairResult], views: list[RegView | None], cfg: FloorConfig | None = None
) -> list[PairResult]:
    """``pairs`` with every loop candidate that closes a loop of three (module docstring) accepted."""
    cfg = cfg or FloorConfig()
    pose: dict[tuple[int, int], tuple[float, np.ndarray]] = {}
    candidate: dict[tuple[int, int], int] = {}
    for k, p in enumerate(pairs):
        if p.accepted is not None and p.accepted.kind == "same-room":
            pose[(p.a, p.b)] = (p.accepted.yaw, p.accepted.t)
        elif p.accepted is None and p.why.startswith(CANDIDATE) and p.hypotheses:
            pose[(p.a, p.b)] = (p.hypotheses[0].yaw, p.hypotheses[0].t)
            candidate[(p.a, p.b)] = k
    if not candidate:
        return pairs

    def get(i: int, j: int) -> tuple[float, np.ndarray] | None:
        if (i, j) in pose:
            return pose[(i, j)]
        if (j, i) in pose:
            return inverse_pose(*pose[(j, i)])
        return None

    near: dict[int, set[int]] = {}
    for i, j in pose:
        near.setdefault(i, set()).add(j)
        near.setdefault(j, set()).add(i)
    loops: dict[tuple[int, int], tuple[int, int, int]] = {}
    for i, k in candidate:
        for j in sorted(near[i] & near[k]):
            ij, jk, ik = get(i, j), get(j, k), get(i, k)
            if ij is None or jk is None or ik is None:
                continue
            y, t = _compose(*ij, *jk)
            if abs(float(wrap_angle(y - ik[0]))) <= cfg.loop_yaw and float(np.linalg.norm(t - ik[1])) <= cfg.loop_t:
                for e in ((i, j), (j, k), (i, k)):
                    e = e if e in candidate else (e[1], e[0])
                    if e in candidate and e not in loops:
                        loops[e] = (i, j, k)
    out = list(pairs)
    for e, loop in loops.items():
        p = out[candidate[e]]
        best = p.hypotheses[0]
        a, b = views[p.a], views[p.b]
        if a is not None and b is not None:
            verify(a, b, best)
        names = "-".join(str(v) if views[v] is None else views[v].id for v in sorted(loop))  # type: ignore[union-attr]
        why = f"accepted (floor search, the loop {names} closes)"
        out[candidate[e]] = PairResult(p.a, p.b, p.hypotheses, best, p.margin, p.ratio, why, "loop")
    return out
