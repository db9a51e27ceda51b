"""A Manhattan layout prior from a panorama's own lines, and its combination with the layout network per column.

:func:`estimate_line_prior` searches the walls column by column (a Viterbi pass over orientation and distance,
one ceiling-to-camera-height ratio per room) on the edge evidence of :mod:`layoutmvs.layout.line_evidence`;
:func:`combine_with_network` averages it with a network's boundaries. Nothing is learned; numpy and scipy only,
deterministic. See docs/design.md, "The line prior (2D layouts from the panorama's lines)".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy import ndimage

from layoutmvs.geometry import column_to_longitude, latitude_to_row

from .layout2d import Layout2D
from .line_evidence import LineEvidence, as_rgb_float, line_evidence
from .postprocess import MIN_ELEVATION, postprocess

__all__ = [
    "LinePriorConfig",
    "LinePrior",
    "wall_boundary_latitudes",
    "estimate_line_prior",
    "network_confidence",
    "combine_with_network",
    "line_prior_layout",
]


@dataclass(frozen=True)
class LinePriorConfig:
    """Settings of :func:`estimate_line_prior` (module docstring)."""

    height: int = 256
    distances: int = 128
    min_distance: float = 0.4
    max_distance: float = 20.0
    ratios: tuple[float, ...] = tuple(float(x) for x in np.geomspace(0.3, 2.5, 36))
    ceiling_weight: float = 1.0
    floor_weight: float = 0.7
    corner_penalty: float = 1.5
    jump_penalty: float = 4.0
    drift_penalty: float = 0.3
    confidence_sigma: float = 6.0
    confidence_scale: float = 0.6
    guide_sigma: float = 0.12
    guide_weight: float = 0.5
    net_scale: float = 0.5
    contrast_mix: float = 0.7
    contrast_only: float = 0.3

    def validate(self) -> None:
        if self.height < 16 or self.height % 2:
            raise ValueError(f"line prior: height must be an even number >= 16, got {self.height}")
        if self.distances < 8:
            raise ValueError(f"line prior: distances must be >= 8, got {self.distances}")
        if not 0 < self.min_distance < self.max_distance:
            raise ValueError(
                f"line prior: need 0 < min_distance < max_distance, got {self.min_distance}, {self.max_distance}"
            )
        if not self.ratios or min(self.ratios) <= 0:
            raise ValueError(f"line prior: ratios must be positive, got {self.ratios}")
        for name in ("ceiling_weight", "floor_weight", "corner_penalty", "jump_penalty", "drift_penalty"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"line prior: {name} must be >= 0, got {getattr(self, name)}")
        for name in ("confidence_sigma", "confidence_scale", "guide_sigma"):
            if not getattr(self, name) > 0:
                raise ValueError(f"line prior: {name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class LinePrior:
    """The prior of one panorama at the working width ``W`` (column centres ``u_j = j + 0.5``).

    Attributes:
        yaw: the Manhattan yaw (rad, camera frame, ``[0, pi / 2)``).
        ratio: ``kappa``, the ceiling's height above the camera over the camera's height.
        distance: ``(W,)`` horizontal distance of the wall in each column (camera heights).
        orientation: ``(W,)`` int, the wall's normal axis (``psi + o pi / 2``).
        confidence: ``(W,)`` in ``[0, 1]``.
        corner: ``(W,)`` in ``[0, 1]``, the corner signal.
        score: the best path's score (the second lap).
        support: ``(W,)`` the chosen hypotheses' line support, smoothed over ``confidence_sigma`` columns.
        evidence: the line evidence it was found from.
    """

    yaw: float
    ratio: float
    distance: np.ndarray
    orientation: np.ndarray
    confidence: np.ndarray
    corner: np.ndarray
    score: float
    support: np.ndarray = field(repr=False)
    evidence: LineEvidence = field(repr=False)
    config: LinePriorConfig = field(default_factory=LinePriorConfig, repr=False)

    @property
    def width(self) -> int:
        return int(self.distance.shape[0])

    @property
    def boundary(self) -> np.ndarray:
        """``(2, W)`` latitudes (rad): the ceiling-wall and floor-wall boundaries (post-processing's input)."""
        return np.stack([np.arctan(self.ratio / self.distance), -np.arctan(1.0 / self.distance)])

    def rows(self, height: int) -> tuple[np.ndarray, np.ndarray]:
        """The boundaries as rows of an image of height ``height`` at this prior's columns."""
        b = self.boundary
        return latitude_to_row(b[0], height), latitude_to_row(b[1], height)


def wall_boundary_latitudes(
    theta: np.ndarray, normal_angle: float, distance: float, camera_height: float, ceiling_height: float
) -> tuple[np.ndarray, np.ndarray]:
    """Closed form of one wall's boundaries (module docstring): ``(phi_ceiling, phi_floor)`` at longitudes ``theta``.

    ``distance`` is the wall's plane distance from the camera, ``camera_height`` the floor's depth below it and
    ``ceiling_height`` the ceiling's height above it; columns that do not face the wall are NaN."""
    c = np.cos(np.asarray(theta, dtype=np.float64) - normal_angle)
    c = np.where(c > 0, c, np.nan)
    return np.arctan(ceiling_height * c / distance), -np.arctan(camera_height * c / distance)


def _sample_rows(maps: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``maps (H, W)`` at fractional ``rows (..., W)`` (one per column), linear in ``v``, 0 outside."""
    H, W = maps.shape
    y = rows - 0.5
    y0 = np.floor(y)
    f = y - y0
    y0 = y0.astype(np.int64)
    cols = np.broadcast_to(np.arange(W), rows.shape)
    out = np.zeros(rows.shape)
    for dy, wt in ((0, 1 - f), (1, f)):
        yy = y0 + dy
        ok = (yy >= 0) & (yy < H)
        out += np.where(ok, maps[np.clip(yy, 0, H - 1), cols] * wt, 0.0)
    return out


class _Grid:
    """The column geometry of the search: longitudes, the ``rho`` grid, the per-state distances ``r``."""

    def __init__(self, width: int, yaw: float, cfg: LinePriorConfig) -> None:
        self.W = width
        self.theta = column_to_longitude(np.arange(width) + 0.5, width)
        self.log_rho = np.linspace(math.log(cfg.min_distance), math.log(cfg.max_distance), cfg.distances)
        self.step = float(self.log_rho[1] - self.log_rho[0])
        alpha = yaw + np.array([0.0, math.pi / 2])
        self.cos = np.abs(np.cos(self.theta[None, :] - alpha[:, None]))  # (2, W)
        with np.errstate(divide="ignore"):
            self.log_r = self.log_rho[None, :, None] - np.log(self.cos)[:, None, :]  # (2, N, W)
        self.valid = self.log_r <= math.log(cfg.max_distance) + 1e-9
        # a corner from orientation o to 1 - o between columns j - 1 and j keeps r: an index shift
        mid = self.theta - math.pi / self.W  # the longitude of the left edge of column j (u decreases theta)
        c_mid = np.abs(np.cos(mid[None, :] - alpha[:, None]))
        self.shift = np.round((np.log(np.maximum(c_mid[1], 1e-9)) - np.log(np.maximum(c_mid[0], 1e-9))) / self.step)
        self.shift = self.shift.astype(np.int64)  # rho_1 = rho_0 c_1 / c_0: index + shift from o = 0 to o = 1


def _support_maps(ev: LineEvidence, cfg: LinePriorConfig) -> list[np.ndarray]:
    """The per-pixel support of a boundary along each horizontal direction: oriented edges, gated by and added
    to the band contrast."""
    out = []
    for k in range(2):
        e = (1 - cfg.contrast_mix) * ev.edges[k] + cfg.contrast_mix * ev.edges[k] * ev.contrast
        out.append(e + cfg.contrast_only * ev.contrast)
    return out


def _unary(ev: LineEvidence, grid: _Grid, ratios: np.ndarray, cfg: LinePriorConfig) -> np.ndarray:
    """Scores ``(K, 2, N, W)`` of every state for every ratio."""
    H = ev.height
    r = np.exp(np.minimum(grid.log_r, math.log(cfg.max_distance)))
    v_floor = latitude_to_row(-np.arctan(1.0 / r), H)
    out = np.empty((len(ratios), 2, grid.log_rho.size, grid.W))
    support = _support_maps(ev, cfg)
    floor = np.stack([_sample_rows(support[1 - o], v_floor[o]) for o in range(2)])
    for k, kappa in enumerate(ratios):
        v_ceil = latitude_to_row(np.arctan(kappa / r), H)
        ceil = np.stack([_sample_rows(support[1 - o], v_ceil[o]) for o in range(2)])
        out[k] = cfg.ceiling_weight * ceil + cfg.floor_weight * floor
    return np.where(grid.valid[None], out, -1e3)


def _shift(x: np.ndarray, s: int, fill: float) -> np.ndarray:
    """``y[..., i] = x[..., i - s]`` along the last axis, ``fill`` where out of range."""
    y = np.full_like(x, fill)
    n = x.shape[-1]
    if abs(s) >= n:
        return y
    if s >= 0:
        y[..., s:] = x[..., : n - s]
    else:
        y[..., :s] = x[..., -s:]
    return y


def _viterbi(
    unary: np.ndarray, grid: _Grid, cfg: LinePriorConfig, backtrack: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Two laps of the max-sum recursion over ``unary (K, 2, N, W)``; the second lap's score per ``K`` and,
    with ``backtrack`` (``K == 1``), its state path ``(W, 2)`` of ``(o, i)``."""
    K, _, N, W = unary.shape
    neg = -1e9
    score = np.zeros((K, 2, N))
    ptr = np.empty((W, 2, N), dtype=np.int64) if backtrack else None
    lap1 = None
    idx = np.arange(2 * N).reshape(2, N)
    for step in range(2 * W):
        j = step % W
        if step == W:
            lap1 = score.max(axis=(1, 2))
        cand = [score]  # stay
        src = [np.broadcast_to(idx, score.shape)]
        for s in (1, -1):  # drift
            cand.append(_shift(score, s, neg) - cfg.drift_penalty)
            src.append(np.broadcast_to(_shift(idx, s, -1), score.shape))
        sh = int(grid.shift[j])  # corners: o = 0 -> 1 at index + sh, o = 1 -> 0 at index - sh
        turned = np.stack([_shift(score[:, 1], -sh, neg), _shift(score[:, 0], sh, neg)], axis=1)
        turned_src = np.stack([_shift(idx[1], -sh, -1), _shift(idx[0], sh, -1)])
        cand.append(turned - cfg.corner_penalty)
        src.append(np.broadcast_to(turned_src, score.shape))
        flat = score.reshape(K, -1)
        best = flat.argmax(axis=1)
        cand.append(np.broadcast_to(flat.max(axis=1)[:, None, None] - cfg.jump_penalty, score.shape))
        src.append(np.broadcast_to(best[:, None, None], score.shape))
        c = np.stack(cand)
        choice = c.argmax(axis=0)
        score = np.take_along_axis(c, choice[None], 0)[0] + unary[..., j]
        if ptr is not None and step >= W:  # ptr is set exactly when backtrack
            ptr[j] = np.take_along_axis(np.stack(src), choice[None], 0)[0][0]
    total = score.max(axis=(1, 2)) - lap1
    if ptr is None:  # not backtrack
        return total, None
    state = int(score[0].argmax())
    path = np.empty((W, 2), dtype=np.int64)
    for j in range(W - 1, -1, -1):
        path[j] = divmod(state, N)
        state = int(ptr[j][path[j][0], path[j][1]])
    return total, path


def _finish(
    ev: LineEvidence, grid: _Grid, unary: np.ndarray, path: np.ndarray, kappa: float, score: float, cfg: LinePriorConfig
) -> LinePrior:
    W = grid.W
    cols = np.arange(W)
    o, i = path[:, 0], path[:, 1]
    log_r = np.minimum(grid.log_r[o, i, cols], math.log(cfg.max_distance))
    support = unary[o, i, cols] / (cfg.ceiling_weight + cfg.floor_weight)
    smooth = ndimage.gaussian_filter1d(np.clip(support, 0, 1), cfg.confidence_sigma, mode="wrap")
    confidence = np.clip(smooth / cfg.confidence_scale, 0.0, 1.0)
    change = (path != np.roll(path, 1, axis=0)).any(axis=1) & ((o != np.roll(o, 1)) | (np.abs(i - np.roll(i, 1)) > 1))
    corner = np.zeros(W)
    for j in np.flatnonzero(change):  # between columns j - 1 and j: a bump over both
        d = np.minimum(np.abs(cols - (j - 0.5)), W - np.abs(cols - (j - 0.5)))
        corner = np.maximum(corner, np.exp(-0.5 * (d / 1.5) ** 2))
    return LinePrior(ev.yaw, float(kappa), np.exp(log_r), o.copy(), confidence, corner, float(score), smooth, ev, cfg)


def _evidence(image: np.ndarray, cfg: LinePriorConfig) -> LineEvidence:
    rgb = as_rgb_float(image)
    if rgb.shape[0] != cfg.height:
        from scipy.ndimage import zoom

        f = cfg.height / rgb.shape[0]
        if f < 1:  # anti-alias before sampling down
            rgb = ndimage.gaussian_filter(rgb, sigma=(0.5 / f, 0.5 / f, 0), mode="wrap")
        rgb = np.clip(zoom(rgb, (f, f, 1), order=1, mode="grid-wrap", grid_mode=True), 0.0, 1.0)
    return line_evidence(rgb)


def estimate_line_prior(image: np.ndarray, config: LinePriorConfig | None = None) -> LinePrior:
    """The line prior of an equirectangular RGB panorama of a levelled camera (module docstring).

    Args:
        image: ``(H, W = 2H, 3)`` uint8 or float RGB in ``[0, 1]``; it is resized to ``config.height``.
        config: the settings (:class:`LinePriorConfig`).

    Raises:
        ValueError: not a 2:1 RGB image, NaN / Inf pixels, or bad settings (one line naming it).
    """
    cfg = config or LinePriorConfig()
    cfg.validate()
    ev = _evidence(image, cfg)
    grid = _Grid(ev.width, ev.yaw, cfg)
    ratios = np.asarray(cfg.ratios, dtype=np.float64)
    unary = _unary(ev, grid, ratios, cfg)
    totals, _ = _viterbi(unary, grid, cfg, backtrack=False)
    k = int(np.argmax(totals))
    score, path = _viterbi(unary[k : k + 1], grid, cfg, backtrack=True)
    assert path is not None  # backtrack=True
    return _finish(ev, grid, unary[k], path, ratios[k], float(score[0]), cfg)


def _resample_columns(x: np.ndarray, width: int, log: bool = False) -> np.ndarray:
    """``(..., Wc)`` per-column values at the centres of ``width`` columns (periodic linear interpolation)."""
    x = np.asarray(x, dtype=np.float64)
    wc = x.shape[-1]
    if wc == width:
        return x.copy()
    src = (np.arange(wc) + 0.5) / wc
    dst = (np.arange(width) + 0.5) / width
    xs = np.concatenate([src[-1:] - 1, src, src[:1] + 1])
    v = np.log(x) if log else x
    vs = np.concatenate([v[..., -1:], v, v[..., :1]], axis=-1)
    out = np.apply_along_axis(lambda row: np.interp(dst, xs, row), -1, vs)
    return np.exp(out) if log else out


def network_confidence(boundary: np.ndarray, tol: float = 0.15) -> tuple[np.ndarray, float]:
    """Per column confidence ``(Wc,)`` of a network's ``(2, Wc)`` boundary latitudes and its ratio ``kappa``.

    ``kappa`` is the median of ``tan phi_c / tan(-phi_f)``; a column whose own ratio agrees with it (its ceiling
    and floor put the wall at the same distance) is trusted: ``exp(-(log ratio - log kappa)^2 / (2 tol^2))``."""
    b = np.asarray(boundary, dtype=np.float64)
    lo, hi = MIN_ELEVATION, math.pi / 2 - MIN_ELEVATION
    ratio = np.tan(np.clip(b[0], lo, hi)) / np.tan(-np.clip(b[1], -hi, -lo))
    kappa = float(np.median(ratio))
    return np.exp(-((np.log(ratio) - math.log(kappa)) ** 2) / (2 * tol**2)), kappa


def combine_with_network(
    prior: LinePrior, boundary: np.ndarray, corner: np.ndarray, net_weight: np.ndarray | float | None = None
) -> dict[str, np.ndarray | float]:
    """The network's ``(2, Wc)`` boundary latitudes and ``(Wc,)`` corner probabilities combined with ``prior``.

    Returns ``{"boundary" (2, Wc), "corner" (Wc,), "weight_net" (Wc,), "weight_prior" (Wc,), "guided"``
    (the guided prior's ``(Wc,)`` distances)``, "ratio"}`` (module docstring); ``net_weight`` overrides the
    network's confidence (:func:`network_confidence`)."""
    b = np.asarray(boundary, dtype=np.float64)
    c = np.asarray(corner, dtype=np.float64)
    if b.ndim != 2 or b.shape[0] != 2 or c.shape != b.shape[1:]:
        raise ValueError(f"boundary, corner: expected shapes (2, Wc) and (Wc,), got {b.shape} and {c.shape}")
    if not (np.isfinite(b).all() and np.isfinite(c).all()):
        raise ValueError("boundary, corner: contain NaN or Inf")
    cfg, wc, W = prior.config, b.shape[1], prior.width
    lo, hi = MIN_ELEVATION, math.pi / 2 - MIN_ELEVATION
    r_net = 1.0 / np.tan(-np.clip(b[1], -hi, -lo))
    conf_net, _ = network_confidence(b)
    conf_net = cfg.net_scale * conf_net
    if net_weight is not None:
        conf_net = np.broadcast_to(np.asarray(net_weight, dtype=np.float64), (wc,)).copy()
    # the search again, the network's floor boundary as an extra score
    ev = prior.evidence
    grid = _Grid(W, prior.yaw, cfg)
    unary = _unary(ev, grid, np.array([prior.ratio]), cfg)
    log_r_net = np.log(np.clip(_resample_columns(r_net, W, log=True), cfg.min_distance, cfg.max_distance))
    w_net_full = _resample_columns(conf_net, W)
    guide = np.exp(-((grid.log_r - log_r_net[None, None, :]) ** 2) / (2 * cfg.guide_sigma**2))
    unary = unary + cfg.guide_weight * w_net_full[None, None, None, :] * guide[None]
    score, path = _viterbi(unary, grid, cfg, backtrack=True)
    assert path is not None  # backtrack=True
    guided = _finish(
        ev, grid, unary[0] - cfg.guide_weight * w_net_full * guide, path, prior.ratio, float(score[0]), cfg
    )
    # the prior moves the network only where its hypothesis has more line support than the network's own rows
    support = _support_maps(ev, cfg)
    rows_c = latitude_to_row(np.clip(_resample_columns(b[0], W), lo, hi), ev.height)
    rows_f = latitude_to_row(np.clip(_resample_columns(b[1], W), -hi, -lo), ev.height)
    s_net = cfg.ceiling_weight * np.max([_sample_rows(m, rows_c[None])[0] for m in support], axis=0)
    s_net = s_net + cfg.floor_weight * np.max([_sample_rows(m, rows_f[None])[0] for m in support], axis=0)
    s_net = ndimage.gaussian_filter1d(
        s_net / (cfg.ceiling_weight + cfg.floor_weight), cfg.confidence_sigma, mode="wrap"
    )
    gain = np.clip((guided.support - s_net) / cfg.confidence_scale, 0.0, 1.0)
    r_g = _resample_columns(guided.distance, wc, log=True)
    w_p = _resample_columns(gain, wc)
    c_p = _resample_columns(guided.corner, wc)
    w_n = np.maximum(conf_net, 1e-3)
    total = np.maximum(w_n + w_p, 1e-9)
    log_r = (w_n * np.log(r_net) + w_p * np.log(r_g)) / total
    # the ceiling keeps the network's own ratio where the network is trusted, the prior's where it is
    _, kappa_net = network_confidence(b)
    kappa = math.exp(
        (w_n.mean() * math.log(kappa_net) + w_p.mean() * math.log(prior.ratio)) / max(w_n.mean() + w_p.mean(), 1e-9)
    )
    r = np.exp(log_r)
    out_b = np.stack([np.arctan(kappa / r), -np.arctan(1.0 / r)])
    out_c = (w_n * c + w_p * c_p) / total
    return {"boundary": out_b, "corner": out_c, "weight_net": w_n, "weight_prior": w_p, "guided": r_g, "ratio": kappa}


def line_prior_layout(
    image: np.ndarray, config: LinePriorConfig | None = None, mode: Literal["manhattan", "general"] = "manhattan"
) -> tuple[Layout2D, LinePrior]:
    """The line prior alone as a 2D layout in pixels of the image: its boundaries and corner signal through
    :func:`~layoutmvs.layout.postprocess.postprocess` (``mode``), and the prior itself."""
    H, W = as_rgb_float(image).shape[:2]
    prior = estimate_line_prior(image, config)
    return postprocess(prior.boundary, prior.corner, H, W, mode=mode), prior
