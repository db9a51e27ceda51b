r"""Plane-induced warps between panoramas: the layout homography and the sphere sweep.

Both are one operation. A reference pixel with bearing ``b`` and a per-pixel
plane normal ``n`` sees, for a hypothesis distance ``d``, the point

.. math:: X = b \, \frac{d}{n \cdot b},

which each source camera (``X_s = R X + t`` with ``T_src_ref``) sees at a
pixel of its own. With ``n`` gathered from the 2D layout's elements through
an element index map this is the *layout homography* of MVLayoutNet (each
pixel warped by the homography of the element plane it belongs to, all
elements at once); with ``n := b`` (so ``n . b = 1`` and ``X = b d``) it is the
standard *sphere sweep* over ranges. Both go through :func:`plane_sweep_grids`,
so they can be swapped for ablations and cost the same.

Shapes: ``B`` batch, ``K`` source views, ``E`` layout elements, ``D``
hypotheses, ``C`` feature channels, ``H x W`` reference size (2:1).
Sampling grids are normalised (``grid_sample``, ``align_corners=False``) and
resolution-free, so they sample a source image or any 2:1 feature map of it.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from .camera import bearing_grid, bearing_to_normalized
from .checks import check_equirect_size, check_floating, check_se3, check_shape, check_unit
from .sampling import sample_equirect

__all__ = [
    "element_normal_map",
    "element_hypothesis_map",
    "plane_sweep_grids",
    "layout_homography_grids",
    "sphere_sweep_grids",
    "warp_volume",
    "sweep_volume",
    "SweepReduce",
]

SweepReduce = Callable[[torch.Tensor, torch.Tensor, slice], torch.Tensor]


_INDEX_DTYPES = (torch.int64, torch.int32, torch.int16, torch.uint8, torch.int8)


def _check_index(element_index: torch.Tensor, num_elements: int) -> None:
    """Shape and dtype of an element index map; its value range in eager mode only.

    The range check reads the data back to the host (a graph break under
    ``torch.compile``), so it is skipped while compiling, like the value checks
    of :mod:`~layoutmvs.geometry.checks`. Out-of-range indices then fail in
    ``torch.gather`` instead.
    """
    check_shape(element_index, ["B", "H", "W"], "element_index")
    if element_index.dtype not in _INDEX_DTYPES:
        raise TypeError(f"element_index: expected an integer tensor, got {element_index.dtype}")
    if torch.compiler.is_compiling() or element_index.numel() == 0:
        return
    lo_t, hi_t = torch.aminmax(element_index)
    lo, hi = int(lo_t), int(hi_t)
    if hi >= num_elements or lo < -1:
        raise ValueError(
            f"element_index: values must lie in [-1, {num_elements - 1}] (E = {num_elements}), got [{lo}, {hi}]"
        )


def _gather(values: torch.Tensor, element_index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Gather ``values`` ``(B, E, F)`` through ``element_index`` ``(B, H, W)`` -> ``(B, F, H, W)``, mask."""
    B, H, W = element_index.shape
    mask = element_index >= 0
    idx = element_index.long().clamp(min=0).reshape(B, H * W, 1).expand(B, H * W, values.shape[-1])
    out = torch.gather(values, 1, idx).permute(0, 2, 1).reshape(B, values.shape[-1], H, W)
    return out * mask[:, None].to(out.dtype), mask


def element_normal_map(element_normals: torch.Tensor, element_index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel plane normals from per-element normals.

    Args:
        element_normals: unit normals ``(B, E, 3)`` in the reference frame
            (pad batches with fewer elements with any unit normal; no pixel
            indexes a padding element).
        element_index: ``(B, H, W)`` integers in ``[-1, E)``; -1 marks pixels
            of no element.

    Returns:
        ``(normals, mask)``: ``(B, 3, H, W)`` (zero where ``mask`` is false) and
        the boolean ``(B, H, W)`` mask of pixels that belong to an element.
    """
    check_shape(element_normals, ["B", "E", 3], "element_normals")
    check_unit(element_normals, "element_normals")
    _check_index(element_index, element_normals.shape[1])
    check_shape(element_index, [element_normals.shape[0], "H", "W"], "element_index")
    return _gather(element_normals, element_index)


def element_hypothesis_map(hypotheses: torch.Tensor, element_index: torch.Tensor) -> torch.Tensor:
    """Per-pixel hypotheses ``(B, D, H, W)`` from per-element ones ``(B, E, D)`` (0 where index is -1)."""
    check_shape(hypotheses, ["B", "E", "D"], "hypotheses")
    check_floating(hypotheses, "hypotheses")
    _check_index(element_index, hypotheses.shape[1])
    check_shape(element_index, [hypotheses.shape[0], "H", "W"], "element_index")
    return _gather(hypotheses, element_index)[0]


def plane_sweep_grids(
    bearings: torch.Tensor,
    normals: torch.Tensor | None,
    distances: torch.Tensor,
    T_src_ref: torch.Tensor,
    eps: float = 1e-6,
    min_range: float = 1e-3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sampling grids of a plane sweep from a reference panorama into K source panoramas.

    Args:
        bearings: reference unit bearings ``(B, 3, H, W)`` (see
            :func:`~layoutmvs.geometry.camera.bearing_grid`).
        normals: per-pixel unit plane normals ``(B, 3, H, W)`` in the
            reference frame, or ``None`` for the sphere sweep (``n := b``).
            Pixels with a zero normal are invalid.
        distances: hypotheses, shared by all pixels ``(B, D)`` or per pixel
            ``(B, D, H, W)``: plane distances (ranges for the sphere sweep).
        T_src_ref: ``(B, K, 4, 4)`` reference-to-source transforms.
        eps: a ray meets its plane only where ``n . b > eps``.
        min_range: a point closer than this to a source centre is invalid there.

    Returns:
        ``(grids, valid)``: normalised source coordinates ``(B, K, D, H, W, 2)``
        and a boolean mask ``(B, K, D, H, W)``: the ray meets the plane in
        front of the reference camera at a positive distance, and the point is
        at least ``min_range`` from the source centre (every direction is in
        front of a 360-degree camera).
    """
    check_shape(bearings, ["B", 3, "H", "W"], "bearings")
    B, _, H, W = bearings.shape
    check_floating(bearings, "bearings")
    check_shape(T_src_ref, [B, "K", 4, 4], "T_src_ref")
    check_se3(T_src_ref, "T_src_ref")
    check_floating(distances, "distances")
    if distances.dim() == 2:
        check_shape(distances, [B, "D"], "distances")
        dist = distances[:, :, None, None]
    else:
        check_shape(distances, [B, "D", H, W], "distances")
        dist = distances
    if normals is None:
        scale = dist
        valid = (dist > 0).expand(B, dist.shape[1], H, W)
    else:
        check_shape(normals, [B, 3, H, W], "normals")
        check_floating(normals, "normals")
        cos = (bearings * normals).sum(1, keepdim=True)  # (B, 1, H, W)
        hits = cos > eps
        scale = dist / torch.where(hits, cos, torch.ones_like(cos))
        valid = hits & (dist > 0)
    scale = scale.expand(B, dist.shape[1], H, W)
    R, t = T_src_ref[..., :3, :3], T_src_ref[..., :3, 3]
    rotated = torch.einsum("bkij,bjhw->bkhwi", R, bearings).contiguous()  # (B, K, H, W, 3), xyz innermost
    points = scale[:, None, :, :, :, None] * rotated[:, :, None] + t[:, :, None, None, None, :]
    grids = bearing_to_normalized(points)  # (B, K, D, H, W, 2)
    src_range = torch.linalg.vector_norm(points, dim=-1)
    valid = valid[:, None] & (src_range > min_range)
    return grids, valid


def layout_homography_grids(
    element_normals: torch.Tensor,
    element_index: torch.Tensor,
    distances: torch.Tensor,
    T_src_ref: torch.Tensor,
    eps: float = 1e-6,
    min_range: float = 1e-3,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Layout homography: warp every pixel by the plane of its layout element.

    Args:
        element_normals: unit normals ``(B, E, 3)`` of the reference view's
            layout elements, in the reference frame.
        element_index: ``(B, H, W)`` element of every reference pixel, -1 for none.
        distances: plane-distance hypotheses shared by all elements ``(B, D)``
            or one set per element ``(B, E, D)``.
        T_src_ref: ``(B, K, 4, 4)`` reference-to-source transforms.
        eps, min_range: see :func:`plane_sweep_grids`.

    Returns:
        ``(grids, valid)``: ``(B, K, D, H, W, 2)`` and ``(B, K, D, H, W)``; pixels
        of no element are invalid.
    """
    normals, mask = element_normal_map(element_normals, element_index)
    B, H, W = element_index.shape
    check_floating(distances, "distances")
    if distances.dim() not in (2, 3):
        raise ValueError(f"distances: expected shape (B, D) or (B, E, D), got {tuple(distances.shape)}")
    if distances.dim() == 3:
        check_shape(distances, [B, element_normals.shape[1], "D"], "distances")
        distances = element_hypothesis_map(distances, element_index)
    bearings = bearing_grid(H, W, device=normals.device, dtype=normals.dtype).expand(B, 3, H, W)
    grids, valid = plane_sweep_grids(bearings, normals, distances, T_src_ref, eps=eps, min_range=min_range)
    return grids, valid & mask[:, None, None]


def sphere_sweep_grids(
    height: int, width: int, ranges: torch.Tensor, T_src_ref: torch.Tensor, min_range: float = 1e-3
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sphere sweep: reference pixels at ranges ``(B, D)`` (or ``(B, D, H, W)``).

    Args:
        height: reference image height ``H``.
        width: reference image width ``W = 2H``.
        ranges: range hypotheses shared by all pixels ``(B, D)`` or per pixel ``(B, D, H, W)``.
        T_src_ref: ``(B, K, 4, 4)`` reference-to-source transforms.
        min_range: see :func:`plane_sweep_grids`.

    Returns:
        ``(grids, valid)``: ``(B, K, D, H, W, 2)`` and ``(B, K, D, H, W)``.
    """
    check_floating(ranges, "ranges")
    check_equirect_size(height, width)
    if ranges.dim() == 2:
        check_shape(ranges, ["B", "D"], "ranges")
    else:
        check_shape(ranges, ["B", "D", height, width], "ranges")
    bearings = bearing_grid(height, width, device=ranges.device, dtype=ranges.dtype)
    bearings = bearings.expand(ranges.shape[0], 3, height, width)
    return plane_sweep_grids(bearings, None, ranges, T_src_ref, min_range=min_range)


def _check_chunk(chunk_size: int | None, depth: int) -> int:
    if chunk_size is None:
        return depth
    if int(chunk_size) < 1:
        raise ValueError(f"chunk_size: must be a positive integer or None, got {chunk_size}")
    return min(int(chunk_size), depth)


def warp_volume(
    src_features: torch.Tensor,
    grids: torch.Tensor,
    valid: torch.Tensor | None = None,
    chunk_size: int | None = None,
    mode: str = "bilinear",
) -> torch.Tensor:
    """Sample source features along sweep grids into a volume.

    Args:
        src_features: ``(B, K, C, Hs, Ws)`` source feature maps (2:1).
        grids: ``(B, K, D, H, W, 2)`` from :func:`plane_sweep_grids` and friends.
        valid: optional ``(B, K, D, H, W)`` mask; invalid samples are zero.
        chunk_size: sample this many hypotheses at a time (bounds the
            temporaries of the sampler; the output is still whole).
        mode: ``grid_sample`` mode, see :func:`~layoutmvs.geometry.sampling.sample_equirect`.

    Returns:
        the warped volume ``(B, K, C, D, H, W)``.
    """
    check_shape(src_features, ["B", "K", "C", "Hs", "Ws"], "src_features")
    B, K, C, Hs, Ws = src_features.shape
    check_equirect_size(Hs, Ws, "src_features")
    check_floating(src_features, "src_features")
    check_shape(grids, [B, K, "D", "H", "W", 2], "grids")
    D, H, W = grids.shape[2:5]
    if valid is not None:
        check_shape(valid, [B, K, D, H, W], "valid")
        if valid.dtype != torch.bool:
            raise TypeError(f"valid: expected a boolean mask, got {valid.dtype}")
    step = _check_chunk(chunk_size, D)
    feats = src_features.reshape(B * K, C, Hs, Ws)
    out = src_features.new_empty(B, K, C, D, H, W) if step < D else None
    pieces = []
    for start in range(0, D, step):
        stop = min(start + step, D)
        g = grids[:, :, start:stop].reshape(B * K, (stop - start) * H, W, 2)
        piece = sample_equirect(feats, g, mode=mode).reshape(B, K, C, stop - start, H, W)
        if valid is not None:  # in place: the sampler's backward does not need its output
            piece = piece.masked_fill_(~valid[:, :, None, start:stop], 0.0)
        if out is None:
            pieces.append(piece)
        else:
            out[:, :, :, start:stop] = piece
    return pieces[0] if out is None else out


def sweep_volume(
    src_features: torch.Tensor,
    bearings: torch.Tensor,
    normals: torch.Tensor | None,
    distances: torch.Tensor,
    T_src_ref: torch.Tensor,
    chunk_size: int | None = None,
    reduce: SweepReduce | None = None,
    eps: float = 1e-6,
    min_range: float = 1e-3,
    mode: str = "bilinear",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Build grids and warp, chunk by chunk over the hypotheses, optionally reducing each chunk.

    With ``reduce`` the full ``(B, K, C, D, H, W)`` volume never exists: each
    chunk of ``d`` hypotheses is warped and passed to
    ``reduce(volume (B, K, C, d, H, W), valid (B, K, d, H, W), hypotheses slice)``
    which returns ``(B, ..., d, H, W)`` (for example a variance cost
    ``(B, C, d, H, W)``); the pieces are concatenated along the hypothesis axis.
    Peak memory is then bounded by the chunk size.

    Args:
        src_features: ``(B, K, C, Hs, Ws)``.
        bearings, normals, distances, T_src_ref, eps, min_range: see :func:`plane_sweep_grids`.
        chunk_size: hypotheses per chunk (``None``: all at once).
        reduce: optional per-chunk reduction.
        mode: sampling mode.

    Returns:
        ``(volume, valid)``: ``(B, K, C, D, H, W)`` (or the concatenated
        reduction) and the ``(B, K, D, H, W)`` validity mask.
    """
    check_shape(src_features, ["B", "K", "C", "Hs", "Ws"], "src_features")
    check_floating(distances, "distances")
    if distances.dim() not in (2, 4) or distances.shape[0] != src_features.shape[0]:
        raise ValueError(f"distances: expected shape (B, D) or (B, D, H, W), got {tuple(distances.shape)}")
    D = distances.shape[1]
    step = _check_chunk(chunk_size, D)
    volumes, masks = [], []
    for start in range(0, D, step):
        sl = slice(start, min(start + step, D))
        grids, valid = plane_sweep_grids(bearings, normals, distances[:, sl], T_src_ref, eps, min_range)
        vol = warp_volume(src_features, grids, valid, mode=mode)
        volumes.append(vol if reduce is None else reduce(vol, valid, sl))
        masks.append(valid)
    axis = 3 if reduce is None else -3
    return torch.cat(volumes, dim=axis), torch.cat(masks, dim=2)
