"""Pseudo-labels for self-training the layout network on a tour without labels (after 360-MLC).

Every view's columns get votes from the metric layouts of the other views of its fused room
(:func:`column_latitudes`), a pseudo-label (:func:`median_boundary`) and a per-column agreement weight
(:func:`agreement_weight`) for the fine-tuning's loss. See docs/design.md, "Adapted layout checkpoints".
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from layoutmvs.formats.record_types import ViewRecord, as_view_record
from layoutmvs.layout.layout2d import Layout2D

__all__ = [
    "DEFAULT_TAU",
    "DEFAULT_SINGLE_WEIGHT",
    "DEFAULT_ROOM_VOTE",
    "DEFAULT_MIN_MULTI_VIEW",
    "LABEL_MODES",
    "VOTE_MODES",
    "MIN_VOTE_DISTANCE",
    "LabelStats",
    "PseudoLabel",
    "column_latitudes",
    "agreement_weight",
    "median_boundary",
    "pseudo_labels",
]

#: Spread (rad) at which a column's weight falls to ``1/e``: about 2 rows at 128 x 256 (1.4 deg per row).
DEFAULT_TAU = 0.05
#: Weight of a column that only one view's metric layout covers.
DEFAULT_SINGLE_WEIGHT = 0.1
#: The fused room keeps a floor point that more than half of the room's views' polygons hold (a majority;
#: the union, ``room_vote=0``, keeps every view's overshoot).
DEFAULT_ROOM_VOTE = 0.5
#: Distances (m) below this count as this in the ``1 / d^2`` vote weights.
MIN_VOTE_DISTANCE = 0.25
#: A view with fewer columns than this share voted on by two or more views gets no label.
DEFAULT_MIN_MULTI_VIEW = 0.1
#: How the boundary target is made (:func:`pseudo_labels`).
LABEL_MODES = ("median", "fused")
#: Who votes (:func:`pseudo_labels`): the room's views, or the view alone (the control).
VOTE_MODES = ("room", "own")


@dataclass
class PseudoLabel:
    """The pseudo-label of one view.

    Attributes:
        pano_id: the panorama.
        room: the fused room's id.
        layout: the fused room seen from the view, at ``height x 2 height`` (per-column boundaries included).
        boundary: ``(2, W)`` float32 target latitudes (rad; ceiling, floor), ``W = 2 height``.
        corner: ``(W,)`` float32 soft corner target.
        weight: ``(W,)`` float32 agreement weight in ``[0, 1]``.
        spread: ``(W,)`` float64 ``s(j)`` (rad; NaN with fewer than 2 votes).
        votes: ``(W,)`` int64 number of views voting on each column.
        own_gap: ``(W,)`` float64 mean over both boundaries of ``|pseudo-label - the view's own metric
            layout|`` (rad; NaN where the view's own polygon does not cover the column).
    """

    pano_id: str
    room: str
    layout: Layout2D
    boundary: np.ndarray
    corner: np.ndarray
    weight: np.ndarray
    spread: np.ndarray
    votes: np.ndarray
    own_gap: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def stats(self) -> LabelStats:
        """The label's summary: mean weight, share of columns with 2+ votes, median spread, mean own gap."""
        finite = self.spread[np.isfinite(self.spread)]
        gap = self.own_gap[np.isfinite(self.own_gap)]
        return LabelStats(
            pano_id=self.pano_id,
            room=self.room,
            corners=self.layout.num_corners,
            mean_weight=round(float(self.weight.mean()), 4),
            multi_view_columns=round(float((self.votes >= 2).mean()), 4),
            median_spread_rad=round(float(np.median(finite)), 5) if finite.size else None,
            mean_own_gap_rad=round(float(gap.mean()), 5) if gap.size else None,
        )


@dataclass(frozen=True)
class LabelStats:
    """:meth:`PseudoLabel.stats`: one view's label in figures (the adapt report's ``views`` rows, its fields
    in the file's order).

    Attributes:
        pano_id, room: the view and its fused room.
        corners: the label's corners.
        mean_weight: the mean column weight (0 to 1; rounded to 1e-4).
        multi_view_columns: the share of columns with 2 or more votes.
        median_spread_rad: the median spread ``s(j)`` over the columns with one (``None``: none).
        mean_own_gap_rad: the mean gap to the view's own metric layout (``None``: its polygon covers no column).
    """

    pano_id: str
    room: str
    corners: int
    mean_weight: float
    multi_view_columns: float
    median_spread_rad: float | None
    mean_own_gap_rad: float | None


def column_latitudes(
    polygon_xy: np.ndarray,
    floor_z: float,
    ceiling_z: float,
    T_world_cam: np.ndarray,
    width: int,
    return_hits: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Ceiling and floor boundary latitudes of a room's walls in every column of a camera.

    Args:
        polygon_xy: ``(N, 2)`` floor polygon, world xy (m).
        floor_z, ceiling_z: world heights (m).
        T_world_cam: ``(4, 4)`` gravity-aligned camera pose.
        width: number of columns ``W`` (column centres ``u = j + 0.5``).
        return_hits: also return the wall points the columns meet.

    Returns:
        ``(2, W)`` float64 latitudes (rad; row 0 ceiling, row 1 floor) of the first wall each column's
        azimuth meets; all NaN when the camera is not inside the polygon or not between floor and
        ceiling, NaN in a column that meets no wall. With ``return_hits`` also ``(W, 2)`` float64 world xy
        of those wall points (NaN where none).
    """
    import torch
    from shapely.geometry import Point, Polygon

    from layoutmvs.layout.room_layout import camera_yaw_position, column_directions, wall_hits

    W = int(width)
    out = np.full((2, W), np.nan)
    hits = np.full((W, 2), np.nan)
    poly = np.asarray(polygon_xy, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 3 or not np.isfinite(poly).all():
        raise ValueError(f"polygon_xy: expected a finite (N >= 3, 2) array, got shape {poly.shape}")
    yaw, c = camera_yaw_position(T_world_cam, atol=1e-4)
    shape = Polygon(poly)
    if not (floor_z < c[2] < ceiling_z) or not shape.is_valid or not shape.contains(Point(c[0], c[1])):
        return (out, hits) if return_hits else out
    dirs = column_directions(W, yaw)
    r_t, wall, _ = wall_hits(torch.from_numpy(poly), torch.from_numpy(c[:2]), dirs)
    r = r_t.numpy()
    hit = (wall.numpy() >= 0) & np.isfinite(r) & (r > 0)
    out[0, hit] = np.arctan2(ceiling_z - c[2], r[hit])
    out[1, hit] = np.arctan2(floor_z - c[2], r[hit])
    hits[hit] = c[:2] + r[hit, None] * dirs.numpy()[hit]
    return (out, hits) if return_hits else out


def _weighted_median(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Per column, the weighted median of ``x (K, W)`` with weights ``w (K, W)`` (0 = no vote); NaN without votes.

    The smallest value whose cumulative weight reaches half the column's total (the lower weighted median).
    """
    K, W = x.shape
    order = np.argsort(np.where(w > 0, x, np.inf), axis=0, kind="stable")
    xs = np.take_along_axis(x, order, axis=0)
    ws = np.take_along_axis(w, order, axis=0)
    cum = np.cumsum(ws, axis=0)
    total = cum[-1]
    k = np.minimum((cum < 0.5 * total[None, :] - 1e-12).sum(axis=0), K - 1)
    med = np.take_along_axis(xs, k[None, :], axis=0)[0]
    return np.where(total > 0, med, np.nan)


def agreement_weight(
    latitudes: np.ndarray,
    tau: float = DEFAULT_TAU,
    single_weight: float = DEFAULT_SINGLE_WEIGHT,
    vote_weight: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-column weight of the views' agreement (the module docstring's ``w(j)``).

    Args:
        latitudes: ``(K, 2, W)`` the ``K`` votes' ceiling / floor latitudes (rad), NaN where a vote has none.
        tau: spread (rad) at which the weight is ``1/e``, ``> 0``.
        single_weight: weight of a column with one vote, in ``[0, 1]``.
        vote_weight: optional ``(K, W)`` weights ``> 0`` of the votes (default all 1): the standard
            deviation becomes the weighted one.

    Returns:
        ``(weight (W,) float32, spread (W,) float64 (NaN below 2 votes), votes (W,) int64)``.
    """
    lat = np.asarray(latitudes, dtype=np.float64)
    if lat.ndim != 3 or lat.shape[1] != 2:
        raise ValueError(f"latitudes: expected shape (K, 2, W), got {lat.shape}")
    if not (math.isfinite(tau) and tau > 0):
        raise ValueError(f"tau: expected a positive number of radians, got {tau!r}")
    if not 0.0 <= single_weight <= 1.0:
        raise ValueError(f"single_weight: expected a number in [0, 1], got {single_weight!r}")
    K, _, W = lat.shape
    vw = np.ones((K, W)) if vote_weight is None else np.asarray(vote_weight, dtype=np.float64)
    if vw.shape != (K, W):
        raise ValueError(f"vote_weight: expected shape ({K}, {W}), got {vw.shape}")
    ok = np.isfinite(lat).all(axis=1) & np.isfinite(vw) & (vw > 0)  # (K, W): a vote has both boundaries or none
    votes = ok.sum(axis=0).astype(np.int64)
    spread = np.full(W, np.nan)
    multi = votes >= 2
    if multi.any():
        wk = np.where(ok, vw, 0.0)[:, None, :]  # (K, 1, W)
        x = np.where(ok[:, None, :], lat, 0.0)
        total = np.maximum(wk.sum(axis=0), 1e-300)  # (1, W)
        mean = (wk * x).sum(axis=0) / total  # (2, W)
        var = (wk * np.where(ok[:, None, :], (lat - mean[None]) ** 2, 0.0)).sum(axis=0) / total
        s = np.sqrt(var.mean(axis=0))
        spread[multi] = s[multi]
    weight = np.zeros(W, np.float64)
    weight[votes == 1] = float(single_weight)
    weight[multi] = np.exp(-spread[multi] / float(tau))
    return weight.astype(np.float32), spread, votes


def median_boundary(latitudes: np.ndarray, vote_weight: np.ndarray | None = None) -> np.ndarray:
    """Per column and boundary the (weighted) median of the votes: ``(K, 2, W)`` -> ``(2, W)`` (NaN without votes)."""
    lat = np.asarray(latitudes, dtype=np.float64)
    if lat.ndim != 3 or lat.shape[1] != 2:
        raise ValueError(f"latitudes: expected shape (K, 2, W), got {lat.shape}")
    K, _, W = lat.shape
    vw = np.ones((K, W)) if vote_weight is None else np.asarray(vote_weight, dtype=np.float64)
    ok = np.isfinite(lat).all(axis=1) & np.isfinite(vw) & (vw > 0)
    w = np.where(ok, vw, 0.0)
    return np.stack([_weighted_median(np.where(ok, lat[:, b], 0.0), w) for b in (0, 1)])


def _room_of_views(rooms: Sequence[Mapping[str, Any]]) -> dict[str, Mapping[str, Any]]:
    return {pid: room for room in rooms for pid in room["views"]}


def _votes(
    rec: ViewRecord, room: Mapping[str, Any], by_id: Mapping[str, ViewRecord], width: int, distance: bool
) -> tuple[np.ndarray, np.ndarray]:
    """View ``rec``'s votes ``(K, 2, W)`` (itself first, then its room's other views) and their weights ``(K, W)``."""
    pid = rec.pano_id
    T = rec.T_world_cam
    lats, wts = [], []
    for v in [pid] + [str(v) for v in room["views"] if str(v) != pid]:
        other = by_id[v]
        lat, hits = column_latitudes(other.floor_polygon, other.floor_z, other.ceiling_z, T, width, return_hits=True)
        if distance:  # the vote's own distance to the wall point: its error grows with it
            c = other.position[:2]
            d = np.linalg.norm(hits - c[None, :], axis=1)
            w = 1.0 / np.maximum(d, MIN_VOTE_DISTANCE) ** 2
        else:
            w = np.ones(width)
        lats.append(lat)
        wts.append(np.where(np.isfinite(w), w, 0.0))
    return np.stack(lats), np.stack(wts)


def pseudo_labels(
    records: Sequence[ViewRecord | Mapping[str, Any]],
    height: int,
    tau: float = DEFAULT_TAU,
    single_weight: float = DEFAULT_SINGLE_WEIGHT,
    label: str = "median",
    distance_weighting: bool = True,
    fusion: Mapping[str, Any] | None = None,
    min_multi_view: float = DEFAULT_MIN_MULTI_VIEW,
    votes: str = "room",
) -> tuple[list[PseudoLabel], dict[str, Any], list[dict[str, str]]]:
    """The pseudo-labels of every view of one reconstruction (see the module docstring).

    Args:
        records: the per-view records of one scene's reconstruction (world frame;
            :func:`~layoutmvs.formats.reconstruction_io.read_reconstruction`'s ``views``; record dicts are read through
            :class:`~layoutmvs.formats.record_types.ViewRecord`).
        height: the network's input height ``h`` (labels at ``h x 2h``).
        tau, single_weight: see :func:`agreement_weight`.
        label: ``"median"`` (the boundary target is the weighted median of the votes, 360-MLC; the
            fused room where no view votes) or ``"fused"`` (the fused room's boundaries).
        distance_weighting: weigh each vote by ``1 / d^2``, ``d`` the voting camera's horizontal distance to
            the wall point (a view far from a wall places it less precisely); ``False``: equal votes.
        fusion: more :func:`~layoutmvs.fusion.fuse.fuse_records` settings (``mode`` is always ``"room"``;
            default ``room_vote`` :data:`DEFAULT_ROOM_VOTE`).
        min_multi_view: a view where fewer than this share of the columns have two or more votes gets no
            label (its label would be its own prediction).
        votes: ``"room"`` (every view of the fused room votes) or ``"own"``, the control without multi-view
            information: the view's own metric layout is its only vote, counted twice (weight 1 wherever it
            covers a column), so the label is the view's own reconstruction (self-distillation).

    Returns:
        ``(labels, fused scene, skipped)``: one :class:`PseudoLabel` per view that has one, the fused
        ``scene_layout.json`` content, and ``{"pano_id", "reason"}`` for the views left out (a camera
        outside its fused room, a fused room that does not make a layout from it).
    """
    # lazy: keeps this module free of kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.layout.room_layout import room_to_layout2d
    from layoutmvs.layout.targets import boundary_targets

    from .fuse import fuse_records

    h = int(height)
    if h < 2 or h % 2:
        raise ValueError(f"height: expected a positive even number, got {height}")
    if label not in LABEL_MODES:
        raise ValueError(f"label: expected one of {LABEL_MODES}, got {label!r}")
    if votes not in VOTE_MODES:
        raise ValueError(f"votes: expected one of {VOTE_MODES}, got {votes!r}")
    W = 2 * h
    records = [as_view_record(r, f"record {r.get('pano_id')!r}" if isinstance(r, Mapping) else "") for r in records]
    opts = {"room_vote": DEFAULT_ROOM_VOTE, **dict(fusion or {}), "mode": "room"}
    result = fuse_records(records, **opts)
    room_of = _room_of_views(result.scene["rooms"])
    union_of = room_of
    if float(opts["room_vote"]) > 0:  # a camera outside its voted room gets the union's layout
        union_of = _room_of_views(fuse_records(records, **{**opts, "room_vote": 0.0}).scene["rooms"])
    by_id = {r.pano_id: r for r in records}
    labels: list[PseudoLabel] = []
    skipped: list[dict[str, str]] = []
    for rec in records:
        pid = rec.pano_id
        room = room_of[pid]
        T = rec.T_world_cam
        layout, error = None, ""
        for cand in (room, union_of[pid]) if union_of[pid] is not room else (room,):
            try:
                layout = room_to_layout2d(
                    np.asarray(cand["floor_polygon"]), float(cand["floor_z"]), float(cand["ceiling_z"]), T, h, W
                )
                boundary, corner = boundary_targets(layout)
                break
            except ValueError as e:
                layout, error = None, str(e)
        if layout is None:
            skipped.append({"pano_id": pid, "reason": f"the fused room {room['id']} gives no layout from it: {error}"})
            continue
        if not np.isfinite(boundary).all():
            skipped.append({"pano_id": pid, "reason": f"the fused room {room['id']} gives no layout from it"})
            continue
        lat, vw = _votes(rec, room, by_id, W, distance_weighting)
        if votes == "own":
            lat, vw = lat[[0, 0]], vw[[0, 0]]
        weight, spread, count = agreement_weight(lat, tau, single_weight, vw)
        if float((count >= 2).mean()) < float(min_multi_view):
            share = float((count >= 2).mean())
            skipped.append({"pano_id": pid, "reason": f"only {share:.0%} of its columns are seen by another view"})
            continue
        if label == "median":
            med = median_boundary(lat, vw)
            boundary = np.where(np.isfinite(med), med, boundary).astype(np.float32)
        own_gap = np.abs(lat[0] - boundary.astype(np.float64)).mean(axis=0)
        labels.append(PseudoLabel(pid, str(room["id"]), layout, boundary, corner, weight, spread, count, own_gap))
    return labels, result.scene, skipped
