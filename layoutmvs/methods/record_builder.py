"""The record builder: from a method's estimate to the record of a view (docs/design.md, "Reconstruction output").

The one place a view's record is assembled, typed (:class:`~layoutmvs.formats.record_types.ViewRecord`; the
records' rules are :mod:`layoutmvs.formats.record_rules`, their files :mod:`layoutmvs.formats.reconstruction_io`):

* :func:`view_record` lifts a method's camera-frame planes to the metric layout of a view: camera height,
  floor / ceiling z, the world floor polygon, the world element planes (the geometry is
  :mod:`layoutmvs.layout.lift`'s); with ``room_fields``, the room solve's :data:`RECORD_ELEMENT_FIELDS` in
  its elements' ``extra``, and the layout sanitizer's report (``layout_sanitized`` / ``layout_repaired``):
  each typed record (the view's, its elements') is built once;
* :func:`reconstruction_output` is what ``reconstruct`` writes for a view, in one call: that record and its
  layout range (:func:`solved_layout_range`, the room solve's metric room, when it ran and rendered one; else
  :func:`estimate_layout_range`).

:func:`record_from_estimate` is :func:`view_record`'s JSON (``ViewRecord.to_json()``, for code that edits
records as dicts); :func:`estimate_layout_range` renders a view's layout range from its 2D layout's element
map. Writing and reading the files is :mod:`layoutmvs.formats.reconstruction_io`, which checks every record it
writes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from layoutmvs.formats.record_types import ElementRecord, ViewRecord
from layoutmvs.io.jsonfile import plain_json
from layoutmvs.layout.layout2d import Layout2D

from .base import ViewEstimate, ViewInput, to_numpy

if TYPE_CHECKING:  # pragma: no cover
    import torch

__all__ = [
    "ELEMENT_KINDS",
    "layout_to_json",
    "estimate_to_record",
    "record_from_estimate",
    "view_record",
    "RECORD_ELEMENT_FIELDS",
    "reconstruction_output",
    "estimate_layout_range",
    "solved_layout_range",
]

#: Pixels rendered at a time by :func:`estimate_layout_range` (2048 x 1024 in one go, larger images in strips).
RANGE_STRIP_PIXELS = 2048 * 1024
#: ``kind`` of elements 0 and 1; elements ``2..`` are walls.
ELEMENT_KINDS = ("ceiling", "floor")
#: What the room solve adds to each element of a view's record (``views/<id>.json``).
RECORD_ELEMENT_FIELDS = ("prior_distance", "measured_distance", "views_used", "sharpness", "moved", "room_plane")


def layout_to_json(layout: Layout2D) -> dict[str, Any]:
    """HorizonNet's inference JSON of ``layout`` as a dict (what
    :func:`~layoutmvs.formats.layout_io.write_horizonnet_json`
    writes): ``{"uv": [[u, v], ...]}`` normalised, ceiling then floor per corner, plus ``"occluded"`` when
    some corner is occluded."""
    out: dict[str, Any] = {"uv": []}
    for u, vc, vf in layout.corners:
        uu = float(np.mod(u, layout.width)) / layout.width
        out["uv"].append([uu, float(vc) / layout.height])
        out["uv"].append([uu, float(vf) / layout.height])
    assert layout.occluded is not None  # Layout2D.__post_init__ sets it
    if layout.occluded.any():
        out["occluded"] = [bool(o) for o in layout.occluded]
    return out


def _check_estimate(pano_id: str, est: ViewEstimate, layout: Layout2D) -> None:
    who = f"panorama {pano_id!r}, method {est.method!r}"
    E = 2 + layout.num_corners
    if est.num_elements != E:
        raise ValueError(f"{who}: {est.num_elements} planes for a layout of {E} elements (ceiling, floor, walls)")
    n = est.planes[:, :3]
    norm = np.linalg.norm(n, axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-4):
        raise ValueError(f"{who}: plane normals must be unit vectors (norms {np.round(norm, 4).tolist()})")
    if not (np.allclose(n[0], [0, 0, 1], atol=1e-3) and np.allclose(n[1], [0, 0, -1], atol=1e-3)):
        raise ValueError(f"{who}: element 0 must be the ceiling (n = +z) and element 1 the floor (n = -z)")
    d0, d1 = est.planes[0, 3], est.planes[1, 3]
    if not (d0 > 0 and d1 > 0):
        raise ValueError(f"{who}: ceiling and floor distances must be positive, got {d0:.4g} and {d1:.4g} m")


def estimate_to_record(
    view: ViewInput,
    estimate: ViewEstimate,
    layout: Layout2D | None = None,
    layout_source: str | None = None,
) -> dict[str, Any]:
    """The ``OUT/views/<id>.json`` record of a view (docs/design.md, "Reconstruction output").

    :func:`record_from_estimate` with the view's id, pose, image size and source ids; ``layout``
    defaults to ``view.layout``.
    """
    return record_from_estimate(
        view.pano_id,
        view.T_world_cam,
        (view.height, view.width),
        estimate,
        view.layout if layout is None else layout,
        source_ids=view.source_ids,
        layout_source=layout_source,
    )


def record_from_estimate(
    pano_id: str,
    T_world_cam: Any,
    image_size: tuple[int, int],
    estimate: ViewEstimate,
    layout: Layout2D,
    source_ids: tuple[str, ...] | list[str] = (),
    layout_source: str | None = None,
) -> dict[str, Any]:
    """The JSON of :func:`view_record` (``views/<id>.json``'s object, for code that edits records as dicts)."""
    return view_record(pano_id, T_world_cam, image_size, estimate, layout, source_ids, layout_source).to_json()


def view_record(
    pano_id: str,
    T_world_cam: Any,
    image_size: tuple[int, int],
    estimate: ViewEstimate,
    layout: Layout2D,
    source_ids: tuple[str, ...] | list[str] = (),
    layout_source: str | None = None,
    *,
    room_fields: bool = False,
    layout_sanitized: Mapping[str, Any] | None = None,
) -> ViewRecord:
    """The ``OUT/views/<id>.json`` record (docs/design.md, "Reconstruction output") of camera-frame planes.

    Args:
        pano_id: the panorama's id.
        T_world_cam: ``(4, 4)`` pose of the panorama (numpy or torch).
        image_size: ``(H, W)`` of the input panorama.
        estimate: the method's camera-frame planes.
        layout: the 2D layout the planes belong to.
        source_ids: the source panoramas used.
        layout_source: ``"file"`` / ``"network"``, recorded when given.
        room_fields: add the room solve's :data:`RECORD_ELEMENT_FIELDS` to every element (:func:`_room_fields`).
        layout_sanitized: the layout sanitizer's report (when it changed the layout), recorded with its
            ``repaired`` part as ``layout_repaired``.

    Returns:
        The :class:`~layoutmvs.formats.record_types.ViewRecord`: ``pano_id``, ``method``, ``camera_height``
        (``d_1``), ``floor_z`` (``cam_z - d_1``), ``ceiling_z`` (``cam_z + d_0``), ``floor_polygon`` (world xy,
        counter-clockwise, the consecutive walls' intersections of
        :func:`~layoutmvs.layout.lift.metric_layout_from_distances`, or, when those do not form a simple
        polygon around the camera, the 2D layout lifted at ``d_1``), ``polygon_source`` (``"walls"`` /
        ``"layout"``), ``elements`` (one :class:`~layoutmvs.formats.record_types.ElementRecord` per element in
        element order; world planes ``n_w . X = d_w`` with ``n_w = R n``, ``d_w = d + n_w . t`` -- in the
        world frame ``d_w`` may be <= 0), ``layout`` (HorizonNet JSON, :func:`layout_to_json`),
        ``image_size`` ``(H, W)``, ``T_world_cam``, ``source_ids``, ``method_info`` (the estimate's ``info``,
        :func:`~layoutmvs.io.jsonfile.plain_json`) and ``layout_source``.

    Raises:
        ValueError: planes that do not fit the layout (count, orientation of ceiling / floor, non-positive
            ceiling or floor distance), naming the panorama and the method.
    """
    import torch

    from layoutmvs.geometry.plane import transform_plane
    from layoutmvs.layout.lift import layout_to_room, metric_layout_from_distances

    _check_estimate(pano_id, estimate, layout)
    T = torch.as_tensor(to_numpy(T_world_cam), dtype=torch.float64)
    planes = estimate.planes
    d0, d1 = float(planes[0, 3]), float(planes[1, 3])
    cam_z = float(T[2, 3])
    try:
        room = metric_layout_from_distances(planes[:, :3], planes[:, 3])
        source = "walls"
    except ValueError:
        try:
            room = layout_to_room(layout, d1)
        except ValueError as exc:
            raise ValueError(f"panorama {pano_id!r}: {exc}") from None
        source = "layout"
    xyz = np.concatenate([room.polygon_xy, np.full((len(room.polygon_xy), 1), -d1)], axis=1)
    Tn = T.numpy()
    world_xy = (xyz @ Tn[:3, :3].T + Tn[:3, 3])[:, :2]
    normals = torch.as_tensor(planes[None, :, :3])
    normals = normals / torch.linalg.vector_norm(normals, dim=-1, keepdim=True)
    n_w, d_w = transform_plane(normals, torch.as_tensor(planes[None, :, 3]), T[None])
    E = estimate.num_elements
    method_info = plain_json(estimate.info, digits=None)
    extra: list[dict[str, Any]] = [{} for _ in range(E)]
    if room_fields:
        method_info, extra = _room_fields(pano_id, method_info, estimate, layout)
    elements = tuple(
        ElementRecord(
            kind=ELEMENT_KINDS[e] if e < 2 else "wall",
            normal=n_w[0, e].numpy(),
            distance=float(d_w[0, e]),
            frame="world",
            measured=bool(estimate.measured[e]),
            confidence=float(estimate.confidence[e]),
            extra=extra[e],
        )
        for e in range(E)
    )
    return ViewRecord(
        pano_id=pano_id,
        method=estimate.method,
        camera_height=d1,
        floor_z=cam_z - d1,
        ceiling_z=cam_z + d0,
        floor_polygon=world_xy,
        polygon_source=source,
        elements=elements,
        layout=layout_to_json(layout),
        image_size=(int(image_size[0]), int(image_size[1])),
        T_world_cam=Tn,
        source_ids=tuple(source_ids),
        method_info=method_info,
        layout_source=layout_source,
        layout_sanitized=layout_sanitized,
        layout_repaired=None if layout_sanitized is None else layout_sanitized.get("repaired"),
    )


def _room_fields(
    pano_id: str, method_info: dict[str, Any], estimate: ViewEstimate, layout: Layout2D
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``(method_info, per element its RECORD_ELEMENT_FIELDS)`` of a view's record.

    From the room solve's ``info["room_solve"]`` (moved out of ``method_info``, which keeps
    ``{"applied": true}``, written last); for a view the room solve did not change (off, or a group without
    evidence): the prior is the 2D layout at the view's camera height, the measured distance its own, the views
    used itself where the method measured the element, no sharpness, not moved, no room plane.
    """
    # lazy: keeps this module free of shapely until it is needed
    from layoutmvs.layout.lift import layout_element_planes

    method_info = dict(method_info)
    info = method_info.pop("room_solve", None)
    if info is not None:
        method_info["room_solve"] = {"applied": True}  # written last, as the key moved
        return method_info, [{k: extra[k] for k in RECORD_ELEMENT_FIELDS} for extra in info["elements"]]
    h = float(estimate.planes[1, 3])
    prior = layout_element_planes(layout, h)[:, 3]
    added = [
        {
            "prior_distance": round(float(prior[e]), 6),
            "measured_distance": round(float(estimate.planes[e, 3]), 6),
            "views_used": [pano_id] if bool(estimate.measured[e]) else [],
            "sharpness": None,
            "moved": False,
            "room_plane": None,
        }
        for e in range(estimate.num_elements)
    ]
    return method_info, added


def reconstruction_output(
    pano_id: str,
    T_world_cam: Any,
    image_size: tuple[int, int],
    estimate: ViewEstimate,
    layout: Layout2D,
    source_ids: tuple[str, ...] | list[str] = (),
    layout_source: str | None = None,
    layout_sanitized: Mapping[str, Any] | None = None,
) -> tuple[ViewRecord, torch.Tensor]:
    """What ``reconstruct`` writes for a view: ``(record, layout range (H, W) float64 m)``.

    The record (``views/<id>.json``) is :func:`view_record` with the room solve's element fields and the
    sanitizer's report (``layout_sanitized``, when it changed the layout, and its ``repaired`` part as
    ``layout_repaired``), assembled once; the range (``views/<id>.layout_depth.png``) is
    :func:`solved_layout_range` when the room solve rendered the view's metric room, else
    :func:`estimate_layout_range` (``layout``'s size).

    Raises:
        ValueError: as :func:`view_record`.
    """
    record = view_record(
        pano_id,
        T_world_cam,
        image_size,
        estimate,
        layout,
        source_ids,
        layout_source,
        room_fields=True,
        layout_sanitized=layout_sanitized,
    )
    rng = solved_layout_range(estimate, T_world_cam, image_size)
    return record, estimate_layout_range(estimate, layout) if rng is None else rng


def estimate_layout_range(estimate: ViewEstimate, layout: Layout2D, height: int | None = None) -> torch.Tensor:
    """Layout range ``(H, W)`` float64 (m) of the estimate's camera-frame planes, 0 where unknown.

    Each pixel takes the plane of its element in the 2D layout's element index map
    (:func:`~layoutmvs.layout.lift.layout_maps` at ``height x 2 height``, default the layout's size),
    and its range is :func:`~layoutmvs.layout.lift.range_from_planes`. Rendered in strips of
    :data:`RANGE_STRIP_PIXELS` pixels, so memory stays bounded on large panoramas.
    """
    import torch

    from layoutmvs.layout.lift import layout_maps, range_from_planes

    lay = layout if height is None or int(height) == layout.height else layout.resized(int(height))
    planes = torch.as_tensor(estimate.planes, dtype=torch.float64)
    H, W = lay.height, lay.width
    if H * W <= RANGE_STRIP_PIXELS:
        _, index = layout_maps(lay, 1.0, dtype=torch.float64)
        return range_from_planes(planes, index)
    out = torch.zeros(H, W, dtype=torch.float64)
    step = max(1, RANGE_STRIP_PIXELS // W)
    for r0 in range(0, H, step):
        r1 = min(H, r0 + step)
        _, index = layout_maps(lay, 1.0, dtype=torch.float64, rows=(r0, r1))
        out[r0:r1] = range_from_planes(planes, index, rows=(r0, r1, H))
    return out


def solved_layout_range(estimate: ViewEstimate, T_world_cam: Any, size: tuple[int, int]) -> torch.Tensor | None:
    """The layout range ``(H, W)`` float64 (m) of a view the room solve measured, ``None`` otherwise.

    With ``render_room`` (:class:`~layoutmvs.pipeline.config.RoomSolveConfig`) the view's range map is its
    metric room ray cast: the polygon of its solved walls (consecutive walls' intersections, as its record's
    ``floor_polygon``) between the solved floor and ceiling, so that the pixels follow the walls where the
    solve moved them (the 2D layout's element map keeps each wall's pixels where the layout put the wall).
    ``None`` too when the walls make no simple polygon around the camera (:func:`reconstruction_output` then
    renders the 2D layout's element map, :func:`estimate_layout_range`). Rendered in strips of
    :data:`RANGE_STRIP_PIXELS` pixels.
    """
    import torch

    from layoutmvs.layout.lift import metric_layout_from_distances
    from layoutmvs.layout.room_layout import room_layout_range

    info = estimate.info.get("room_solve")
    if not isinstance(info, dict) or not info.get("render_room"):
        return None
    planes = estimate.planes
    T = np.asarray(T_world_cam, dtype=np.float64)
    try:
        room = metric_layout_from_distances(planes[:, :3], planes[:, 3])
    except ValueError:
        return None
    poly = room.polygon_xy @ T[:2, :2].T + T[:2, 3]
    floor_z, ceiling_z = float(T[2, 3] - planes[1, 3]), float(T[2, 3] + planes[0, 3])
    H, W = int(size[0]), int(size[1])
    out = torch.zeros(H, W, dtype=torch.float64)
    step = max(1, RANGE_STRIP_PIXELS // W)
    try:
        for r0 in range(0, H, step):
            r1 = min(H, r0 + step)
            out[r0:r1], _ = room_layout_range(poly, floor_z, ceiling_z, T, H, W, rows=(r0, r1))
    except ValueError:
        return None
    return out
