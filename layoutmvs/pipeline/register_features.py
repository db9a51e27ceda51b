"""Feature-match hypotheses of a pair of panoramas (``layoutmvs register --features``).

Lengths in camera heights, poses as in :mod:`~layoutmvs.pipeline.register_pairs` (``X_A = R(yaw) X_B + (t, 0)``).

1. **Keypoints** (:func:`extract_features`): SIFT on the grey panorama at ``height`` rows (pycolmap's CPU
   SIFT: the ``colmap`` extra; without pycolmap there are no feature hypotheses, and the run says so), each
   keypoint's unit bearing by the camera model of :mod:`layoutmvs.geometry.camera`, its descriptor L2-normalised.
2. **Matches** (:func:`match_features`): mutual nearest neighbours whose distance passes Lowe's ratio test.
3. **An upright relative pose** (:func:`upright_ransac`). Both panoramas are level (the layouts assume it), so
   the rotation is a yaw and the baseline is horizontal (the tripod keeps its height): the essential matrix
   ``E = [t]x Rz(yaw)`` with ``t = (tx, ty, 0)`` has the form ``[[0, 0, a], [0, 0, b], [p, q, 0]]``, linear in
   ``(a, b, p, q)``: three matches give it (the null vector of a ``3 x 4`` system), more a least-squares fit.
   Then ``t ~ (-b, a)`` and ``(cos yaw, sin yaw)`` solve ``[p, q] = [[-a, -b], [-b, a]] [c, s]``. RANSAC over
   3-match samples (all drawn at once, seeded) keeps the model with the most matches within a threshold of
   their epipolar planes (``threshold_px``); the sign of ``t`` is the one that puts the triangulated inliers in
   front of both cameras.
4. **The scale** (:func:`feature_pair`, :func:`feature_hypotheses`): the baseline's length from the layouts.
   An inlier triangulated with a unit baseline lies at ``lambda`` along its bearing; the layout puts the room's
   surface at range ``r`` there, so a point on the surface gives ``s = r / lambda``, one on furniture (in front
   of the surface) a larger one, and one seen through a doorway (beyond the layout) a smaller one.
5. **Same room or two rooms.** Placed at the cross-room scale (:func:`cross_scale`), a pose that puts either
   camera inside the other's room is a *same-room* hypothesis: low quantiles of the scales are each verified
   photometrically by the pair step (:func:`~layoutmvs.pipeline.register_pairs.verify`), the best one joins the
   layouts' hypotheses in the ratio test (``source`` ``features inliers=N``). Otherwise it is a *cross-room*
   hypothesis, which no photometric check through the two layouts can see: the register step gives it to the
   storey check (:func:`~layoutmvs.pipeline.register_storey.storey_check`: linked rooms must not overlap and
   loops of rooms must close), its evidence the inlier count (``link_inliers``, ``alone_inliers``).

The panoramas must be level (as everywhere in layoutmvs). Synthetic rooms whose walls repeat one texture give
consistent wrong models (a quarter or half turn with a hundred inliers): the verification and the storey check
are what reject them (docs/benchmarks.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from shapely.geometry import Point

from layoutmvs.geometry.camera import pixel_to_bearing
from layoutmvs.io.resize import resize_image

from .register_pairs import Hypothesis, RegView, inverse_pose, polygon_overlap, verify

__all__ = [
    "FeatureConfig",
    "ViewFeatures",
    "UprightPose",
    "features_available",
    "extract_features",
    "match_features",
    "upright_essential",
    "upright_ransac",
    "triangulate",
    "FeaturePair",
    "feature_pair",
    "cross_scale",
    "feature_hypotheses",
]


@dataclass(frozen=True)
class FeatureConfig:
    """Settings of the feature hypotheses.

    Attributes:
        height: rows of the panorama the keypoints are found at (width ``2 * height``; never upsampled).
        max_features: SIFT keypoints per panorama asked for (COLMAP keeps whole scale levels, so somewhat more
            may come).
        ratio: Lowe's ratio (best over second-best descriptor distance), below which a mutual match is kept.
        threshold_px: RANSAC's inlier threshold, the angle of a bearing to its epipolar plane, in pixels of the
            keypoints' panorama (``threshold_px * 360 / (2 * height)`` degrees at the height they were found at).
        iterations: RANSAC's 3-match samples.
        min_inliers: a pose with fewer inliers gives no hypothesis.
        scale_quantiles: the quantiles of the per-inlier scales tried (each verified).
        min_score: a same-room hypothesis scoring less (the pair step's verification) is dropped: a wrong pose of
            two rooms taken for one scores 0.25-0.36 on the development storeys, right ones 0.6-0.87.
        manhattan_tol_deg: the pose's yaw must be within this of a quarter turn of the two layouts' Manhattan
            directions (the rooms of one storey share their axes, as the layouts' post-processing assumes): a
            model of a few degrees off that repeated textures give is dropped.
        link_inliers, alone_inliers: a cross-room link of the storey check needs its strongest pair to have
            ``link_inliers`` inliers, a link of one pair alone ``alone_inliers`` (the evidence is the inlier count
            over ``link_inliers``, in the storey check's ``link_area`` units).
        seed: RANSAC's seed (``layoutmvs register`` uses its own ``--seed`` here, ``RegisterConfig.seed``).
    """

    height: int = 512
    max_features: int = 4000
    ratio: float = 0.85
    threshold_px: float = 1.0
    iterations: int = 2000
    min_inliers: int = 12
    scale_quantiles: tuple[float, ...] = (0.15, 0.3, 0.5)
    min_score: float = 0.5
    manhattan_tol_deg: float = 2.5
    link_inliers: int = 20
    alone_inliers: int = 40
    seed: int = 0


@dataclass
class ViewFeatures:
    """One panorama's keypoints: unit ``bearings (N, 3)``, index coordinates ``rows, cols (N,)`` at
    ``height`` rows, and L2-normalised ``descriptors (N, 128)`` float32."""

    bearings: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    descriptors: np.ndarray
    height: int


@dataclass(frozen=True)
class UprightPose:
    """An upright relative pose up to scale: ``yaw`` (rad), unit horizontal ``direction (2,)`` of B's camera in
    A's frame, the ``inliers`` (indices into the matches), the fraction of them in front of both cameras."""

    yaw: float
    direction: np.ndarray
    inliers: np.ndarray
    front: float


def features_available() -> bool:
    """Whether pycolmap (the ``colmap`` extra) is importable: the feature hypotheses need its SIFT."""
    try:
        import pycolmap  # noqa: F401
    except ImportError:
        return False
    return True


_SIFT: dict[int, Any] = {}


def _sift_extract(gray: np.ndarray, max_features: int) -> tuple[np.ndarray, np.ndarray]:
    """pycolmap's CPU SIFT of a grey image ``(h, w)`` float32 in ``[0, 1]``: keypoints ``(N, 2)`` (x, y pixel
    coordinates, the first pixel's centre at 0.5) and descriptors ``(N, 128)``. The extractor is made once per
    ``max_features`` (pycolmap 3.13+: ``FeatureExtractor``; before it, ``Sift``)."""
    import pycolmap

    if max_features not in _SIFT:
        if hasattr(pycolmap, "FeatureExtractor"):
            opts = pycolmap.FeatureExtractionOptions()
            opts.sift.max_num_features = int(max_features)
            opts.use_gpu = False
            _SIFT[max_features] = pycolmap.FeatureExtractor.create(opts, device=pycolmap.Device.cpu)
        else:  # an older pycolmap (3.x): Sift and its own options
            old: Any = pycolmap.SiftExtractionOptions()
            old.max_num_features = int(max_features)
            _SIFT[max_features] = pycolmap.Sift(old, device=pycolmap.Device.cpu)
    ex = _SIFT[max_features]
    image = np.ascontiguousarray(gray, dtype=np.float32)
    if hasattr(ex, "extract_from_float32_array"):
        kps, desc = ex.extract_from_float32_array(image)
        xy = np.array([[k.x, k.y] for k in kps], dtype=np.float64).reshape(-1, 2)
        data = np.asarray(desc.data, dtype=np.float32)
        return xy, (data.reshape(len(xy), -1) if len(xy) else np.zeros((0, 128), np.float32))
    kp, d = ex.extract(image)
    xy = np.asarray(kp, dtype=np.float64).reshape(-1, 4)[:, :2]
    return xy, (np.asarray(d, dtype=np.float32).reshape(len(xy), -1) if len(xy) else np.zeros((0, 128), np.float32))


def extract_features(image: np.ndarray, cfg: FeatureConfig | None = None) -> ViewFeatures:
    """SIFT keypoints of an RGB panorama ``(H, 2H, 3)`` uint8 at ``min(H, cfg.height)`` rows."""
    cfg = cfg or FeatureConfig()
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.shape[1] != 2 * img.shape[0]:
        raise ValueError(f"image: expected an (H, 2H, 3) panorama, got {img.shape}")
    h = min(int(img.shape[0]), int(cfg.height))
    small = resize_image(img, h) if img.shape[0] != h else img
    gray = (small.astype(np.float32) @ np.array([0.299, 0.587, 0.114], dtype=np.float32)) / 255.0
    uv, d = _sift_extract(gray, int(cfg.max_features))  # the first pixel's centre at 0.5, as the camera model's
    bearings = pixel_to_bearing(torch.from_numpy(uv), h, 2 * h).numpy() if len(uv) else np.zeros((0, 3))
    d = d / (np.linalg.norm(d, axis=1, keepdims=True) + 1e-9)
    return ViewFeatures(bearings, uv[:, 1] - 0.5, uv[:, 0] - 0.5, d, h)


def match_features(a: ViewFeatures, b: ViewFeatures, ratio: float = 0.85) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(ia, ib)`` of the mutual nearest neighbours whose distance is below ``ratio`` times the
    second-nearest's (both ways' nearest, A's second-nearest)."""
    if len(a.descriptors) < 2 or len(b.descriptors) < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    sim = a.descriptors @ b.descriptors.T  # cosine similarity of unit descriptors
    j = sim.argmax(1)
    mutual = sim.argmax(0)[j] == np.arange(len(sim))
    top2 = -np.partition(-sim, 1, axis=1)[:, :2]
    dist = np.sqrt(np.maximum(2.0 - 2.0 * top2, 0.0))  # unit vectors: |x - y|^2 = 2 - 2 x.y
    ok = mutual & (dist[:, 0] < float(ratio) * dist[:, 1])
    ia = np.nonzero(ok)[0]
    return ia, j[ia]


def _rows(fa: np.ndarray, fb: np.ndarray) -> np.ndarray:
    """The epipolar constraint's rows ``(..., 4)`` in ``(a, b, p, q)``: ``fa^T E fb = 0``."""
    return np.stack(
        [fa[..., 0] * fb[..., 2], fa[..., 1] * fb[..., 2], fa[..., 2] * fb[..., 0], fa[..., 2] * fb[..., 1]], -1
    )


def _decompose(v: np.ndarray, eps: float = 1e-12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(yaw (...,), direction (..., 2), ok (...,))`` of null vectors ``v (..., 4)``."""
    a, b, p, q = v[..., 0], v[..., 1], v[..., 2], v[..., 3]
    n2 = a * a + b * b
    ok = n2 > eps
    n2s = np.where(ok, n2, 1.0)
    # [p, q] = M [c, s] with M = [[-a, -b], [-b, a]]; M M = (a^2 + b^2) I, so M^-1 = M / (a^2 + b^2)
    c = (a * p + b * q) / -n2s
    s = (b * p - a * q) / -n2s
    yaw = np.arctan2(s, c)
    d = np.stack([-b, a], -1) / np.sqrt(n2s)[..., None]
    return yaw, d, ok


def upright_essential(fa: np.ndarray, fb: np.ndarray) -> tuple[float, np.ndarray] | None:
    """The least-squares upright pose ``(yaw, unit direction (2,))`` of matched bearings ``(N, 3)``, ``N >= 3``
    (the sign of the direction is not fixed here); ``None`` when degenerate."""
    if len(fa) < 3:
        return None
    _, _, vt = np.linalg.svd(_rows(fa, fb))
    yaw, d, ok = _decompose(vt[-1])
    return (float(yaw), d) if bool(ok) else None


def _turned(f: np.ndarray, c: Any, s: Any) -> np.ndarray:
    """Bearings ``f (..., 3)`` turned about +z by the yaw of cosine ``c`` and sine ``s`` (broadcast against
    ``f``'s leading dimensions): ``R(yaw) f``."""
    x, y = c * f[..., 0] - s * f[..., 1], s * f[..., 0] + c * f[..., 1]
    return np.stack([x, y, np.broadcast_to(f[..., 2], x.shape)], -1)


def _residuals(fa: np.ndarray, fb: np.ndarray, yaw: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``|sin|`` of each bearing of A's angle to the epipolar plane of each model: ``(M, N)`` for ``M`` models."""
    rb = _turned(fb[None], np.cos(yaw)[:, None], np.sin(yaw)[:, None])  # (M, N, 3)
    tx, ty = d[:, 0:1], d[:, 1:2]
    # n = t x (R fb), t = (tx, ty, 0)
    nx, ny, nz = ty * rb[..., 2], -tx * rb[..., 2], tx * rb[..., 1] - ty * rb[..., 0]
    norm = np.sqrt(nx * nx + ny * ny + nz * nz) + 1e-12
    out: np.ndarray = np.abs(fa[None, :, 0] * nx + fa[None, :, 1] * ny + fa[None, :, 2] * nz) / norm
    return out


def triangulate(fa: np.ndarray, fb: np.ndarray, yaw: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ranges ``(lambda_a, lambda_b)`` along the bearings of the midpoint triangulation with B at ``(yaw, t)``."""
    rb = _turned(fb, math.cos(yaw), math.sin(yaw))
    t3 = np.array([t[0], t[1], 0.0])
    a11, a12, a22 = (fa * fa).sum(1), -(fa * rb).sum(1), (rb * rb).sum(1)
    b1, b2 = fa @ t3, -(rb @ t3)
    det = a11 * a22 - a12 * a12
    det = np.where(np.abs(det) < 1e-12, 1e-12, det)
    return (b1 * a22 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det


def upright_ransac(
    fa: np.ndarray, fb: np.ndarray, cfg: FeatureConfig | None = None, height: int | None = None
) -> UprightPose | None:
    """RANSAC of the upright pose over matched bearings ``fa, fb (N, 3)`` (module docstring, step 3), the
    keypoints found at ``height`` rows (default ``cfg.height``: the threshold's pixel size); ``None`` with fewer
    than ``cfg.min_inliers`` inliers."""
    cfg = cfg or FeatureConfig()
    n = len(fa)
    if n < max(3, int(cfg.min_inliers)):
        return None
    h_px = int(cfg.height if height is None else height)
    thr = math.sin(float(cfg.threshold_px) * math.pi / h_px)  # one pixel is 2 pi / (2 rows) rad
    rng = np.random.default_rng(int(cfg.seed))
    # 3 matches per sample: a random permutation's first three (distinct); beyond 512 matches drawn with
    # replacement, so a few samples repeat a match: their system is degenerate, they find few inliers and lose
    idx = (
        np.argsort(rng.random((int(cfg.iterations), n)), axis=1)[:, :3]
        if n <= 512
        else rng.choice(n, size=(int(cfg.iterations), 3))
    )
    _, _, vt = np.linalg.svd(_rows(fa[idx], fb[idx]))  # (M, 3, 4) systems
    yaw, d, ok = _decompose(vt[:, -1])
    yaw, d = yaw[ok], d[ok]
    if len(yaw) == 0:
        return None
    inl = _residuals(fa, fb, yaw, d) < thr
    best = int(inl.sum(1).argmax())
    mask, y, dirn = inl[best], float(yaw[best]), np.asarray(d[best], dtype=np.float64)
    for _ in range(2):  # least squares on the inliers, then their inliers again, while they do not shrink
        fit = upright_essential(fa[mask], fb[mask])
        if fit is None:
            break
        grown = _residuals(fa, fb, np.array([fit[0]]), fit[1][None])[0] < thr
        if grown.sum() < mask.sum():
            break
        mask, y, dirn = grown, fit[0], np.asarray(fit[1], dtype=np.float64)
    if int(mask.sum()) < int(cfg.min_inliers):
        return None
    la, lb = triangulate(fa[mask], fb[mask], y, dirn)
    front, back = float(np.mean((la > 0) & (lb > 0))), float(np.mean((la < 0) & (lb < 0)))
    if back > front:
        dirn, front = -dirn, back
    return UprightPose(y, dirn, np.nonzero(mask)[0], front)


def _ranges_at(view: RegView, feats: ViewFeatures, k: np.ndarray) -> np.ndarray:
    """The layout range (camera heights) of ``view`` at keypoints ``k`` (nearest pixel of its range map)."""
    h, w = view.range_map.shape
    f = h / feats.height
    r = np.clip(np.rint((feats.rows[k] + 0.5) * f - 0.5).astype(np.int64), 0, h - 1)
    c = np.mod(np.rint((feats.cols[k] + 0.5) * f - 0.5).astype(np.int64), w)
    out: np.ndarray = view.range_map[r, c]
    return out


@dataclass
class FeaturePair:
    """What the features of a pair found: the ``matches`` count, and with a pose its ``pose``
    (:class:`UprightPose`), the inliers' keypoint indices ``ka`` / ``kb`` into A's and B's features, the
    per-inlier ``scales`` from both layouts (``(2, n)``: A's ``r_A / lambda_A`` and B's ``r_B / lambda_B``),
    ``why`` there is none."""

    matches: int
    pose: UprightPose | None = None
    ka: np.ndarray | None = None
    kb: np.ndarray | None = None
    scales: np.ndarray | None = None
    why: str = ""


def feature_pair(
    a: RegView, b: RegView, fa: ViewFeatures, fb: ViewFeatures, cfg: FeatureConfig | None = None
) -> FeaturePair:
    """Match, RANSAC and the per-inlier scales of a pair (module docstring, steps 2-4)."""
    cfg = cfg or FeatureConfig()
    ia, ib = match_features(fa, fb, cfg.ratio)
    pose = upright_ransac(fa.bearings[ia], fb.bearings[ib], cfg, min(fa.height, fb.height))
    if pose is None:
        return FeaturePair(int(len(ia)), why=f"fewer than {cfg.min_inliers} inliers")
    ka, kb = ia[pose.inliers], ib[pose.inliers]
    la, lb = triangulate(fa.bearings[ka], fb.bearings[kb], pose.yaw, pose.direction)
    ra, rb = _ranges_at(a, fa, ka), _ranges_at(b, fb, kb)
    ok = (la > 1e-6) & (lb > 1e-6) & (ra > 0) & (rb > 0)
    scales = np.stack([ra[ok] / la[ok], rb[ok] / lb[ok]])
    scales = scales[:, np.isfinite(scales).all(0) & (scales > 0.05).all(0) & (scales < 50.0).all(0)]
    if scales.shape[1] < 3:
        return FeaturePair(int(len(ia)), pose, ka, kb, None, "too few inliers on the layouts to fix the scale")
    return FeaturePair(int(len(ia)), pose, ka, kb, scales)


def _inside(view: RegView, xy: np.ndarray, margin: float = 0.1) -> bool:
    return bool(view.shape.buffer(margin).contains(Point(float(xy[0]), float(xy[1]))))


def cross_scale(fp: FeaturePair) -> float:
    """The baseline's length of a pair whose cameras are in two rooms: the median over the inliers of the larger
    of the two layouts' scales. A point in B's room seen from A through the doorway lies beyond A's layout (A's
    scale too small there), one in A's room beyond B's; on its own room's surfaces a point gives the true scale."""
    assert fp.scales is not None
    return float(np.median(fp.scales.max(0)))


def feature_hypotheses(
    a: RegView, b: RegView, fp: FeaturePair, cfg: FeatureConfig | None = None, pair: Any = None
) -> tuple[list[Hypothesis], list[Hypothesis]]:
    """The pair's feature hypotheses of B in A's frame: ``(same_room, cross_room)``, at most one of them
    non-empty.

    With the cross-room scale (:func:`cross_scale`), a pose that puts either camera inside the other's room
    (grown by 0.1) is a *same-room* hypothesis: the low quantiles ``cfg.scale_quantiles`` of the pooled
    per-inlier scales (furniture in front of the room's surfaces gives too large a scale) are each verified
    photometrically by the pair step (:func:`~layoutmvs.pipeline.register_pairs.verify`, ``pair`` its
    :class:`~layoutmvs.pipeline.register_pairs.PairConfig`), the best kept when it scores ``cfg.min_score``, to
    join the layouts' hypotheses in the ratio test. Otherwise it is a *cross-room* hypothesis
    (``kind="cross-room"``, ``score`` the inliers over ``cfg.link_inliers``) for the storey check: a photometric
    check through the two layouts cannot see it. A pose whose yaw is not within ``cfg.manhattan_tol_deg`` of a
    quarter turn of the two layouts' Manhattan directions gives neither.
    """
    cfg = cfg or FeatureConfig()
    if fp.pose is None or fp.scales is None:
        return [], []
    n = len(fp.pose.inliers)
    d, yaw = fp.pose.direction, fp.pose.yaw
    off = (yaw - (a.alpha - b.alpha) + math.pi / 4) % (math.pi / 2) - math.pi / 4  # to the nearest quarter turn
    if abs(off) > math.radians(cfg.manhattan_tol_deg):
        return [], []
    t_cross = cross_scale(fp) * d
    back = inverse_pose(yaw, t_cross)[1]  # A's camera in B's frame
    if not (_inside(a, t_cross) or _inside(b, back)):
        h = Hypothesis(yaw, t_cross, f"features inliers={n}", n, kind="cross-room")
        h.score = n / float(cfg.link_inliers)
        return [], [h]
    pooled = fp.scales.ravel()
    best: Hypothesis | None = None
    for q in cfg.scale_quantiles:
        t = float(np.quantile(pooled, q)) * d
        h = Hypothesis(yaw, t, f"features inliers={n}", n, polygon_overlap(a, b, yaw, t))
        verify(a, b, h, pair)
        if best is None or h.score > best.score:
            best = h
    return ([best] if best is not None and best.score >= cfg.min_score else []), []
