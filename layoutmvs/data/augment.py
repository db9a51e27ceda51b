"""Geometry-true augmentation of multi-view samples (see :mod:`layoutmvs.data.multiview`).

Roll, flip, pano stretch, photometric jitter and nadir erasing, each keeping pixels, poses and layouts
consistent, drawn from the ``numpy.random.Generator`` passed in. See docs/design.md, "Augmentation (``data.augment``)".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from layoutmvs.data.stretch import stretch_layout_corners, stretch_matrices, stretch_view_grid
from layoutmvs.geometry import relative_pose, sample_equirect, yaw_pose

__all__ = [
    "Augment",
    "roll_pose",
    "flip_pose",
    "roll_layout_corners",
    "flip_layout_corners",
    "roll_sample",
    "flip_sample",
    "stretch_sample",
    "photometric_jitter",
    "colour_jitter",
    "erase_nadir",
    "recompute_relative_poses",
]

#: per-pixel keys moved with the image columns.
PIXEL_KEYS = ("image", "semantic", "depth", "layout_depth")


def roll_pose(T_world_cam: torch.Tensor, shift: torch.Tensor | Sequence[float], width: int) -> torch.Tensor:
    """Poses of panoramas rolled right by ``shift`` columns.

    Args:
        T_world_cam: ``(V, 4, 4)`` camera-to-world poses.
        shift: ``(V,)`` columns (any real number; positive rolls the image right).
        width: image width ``W`` the shift refers to.

    Returns:
        ``(V, 4, 4)`` ``T_world_cam @ yaw_pose(2 pi shift / W)``, same dtype as the input.
    """
    T64 = T_world_cam.to(torch.float64)
    delta = 2.0 * math.pi * torch.as_tensor(shift, dtype=torch.float64).reshape(T64.shape[0]) / width
    Rz = yaw_pose(delta, torch.zeros(T64.shape[0], 3, dtype=torch.float64))
    return (T64 @ Rz).to(T_world_cam.dtype)


def flip_pose(T_world_cam: torch.Tensor) -> torch.Tensor:
    """Poses ``(*, 4, 4)`` in the world mirrored by ``M = diag(1, -1, 1, 1)``: ``M T M`` (proper)."""
    M = torch.diag(torch.tensor([1.0, -1.0, 1.0, 1.0], dtype=T_world_cam.dtype, device=T_world_cam.device))
    return M @ T_world_cam @ M


def _start_at_smallest_u(corners: np.ndarray, occluded: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = int(np.argmin(corners[:, 0]))
    return np.roll(corners, -k, axis=0), np.roll(occluded, -k)


def roll_layout_corners(
    corners: np.ndarray, shift: float, width: int, occluded: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Corners ``(N, 3)`` ``(u, v_ceiling, v_floor)`` of a panorama rolled right by ``shift`` columns.

    Returns:
        ``(corners, occluded)``: ``u -> (u + shift) mod W``, cyclically re-ordered to start at the
        smallest ``u`` (wall order unchanged); ``occluded`` ``(N,)`` bool follows the corners.
    """
    c = np.array(corners, dtype=np.float64)
    occ = np.zeros(len(c), bool) if occluded is None else np.asarray(occluded, bool).copy()
    c[:, 0] = np.mod(c[:, 0] + shift, width)
    return _start_at_smallest_u(c, occ)


def flip_layout_corners(
    corners: np.ndarray, width: int, occluded: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Corners ``(N, 3)`` of a horizontally flipped panorama (``u -> W - u``).

    Returns:
        ``(corners, occluded)``: mirrored ``u`` (``W`` wraps to 0), wall order reversed and rotated
        to start at the smallest ``u``.
    """
    c = np.array(corners, dtype=np.float64)[::-1].copy()
    occ = (np.zeros(len(c), bool) if occluded is None else np.asarray(occluded, bool))[::-1].copy()
    c[:, 0] = np.mod(width - c[:, 0], width)
    return _start_at_smallest_u(c, occ)


def recompute_relative_poses(sample: dict[str, Any]) -> None:
    """Set ``sample["T_src_ref"]`` ``(K, 4, 4)`` from ``sample["T_world_cam"]`` ``(1 + K, 4, 4)`` in place."""
    T = sample["T_world_cam"].to(torch.float64)
    if T.shape[0] < 2:
        sample["T_src_ref"] = T.new_zeros(0, 4, 4).to(sample["T_world_cam"].dtype)
        return
    rel = relative_pose(T[None, 1:], T[None, 0])[0]
    sample["T_src_ref"] = rel.to(sample["T_world_cam"].dtype)


def _layout_arrays(sample: dict[str, Any], v: int) -> tuple[np.ndarray, np.ndarray]:
    n = int(sample["layout_num_corners"][v])
    corners = sample["layout_corners"][v, :n].to(torch.float64).numpy()
    occ_t = sample.get("layout_occluded")
    occ = np.zeros(n, bool) if occ_t is None else occ_t[v, :n].numpy()
    return corners, occ


def _set_layout(sample: dict[str, Any], v: int, corners: np.ndarray, occ: np.ndarray) -> None:
    n = len(corners)
    sample["layout_corners"][v, :n] = torch.from_numpy(corners).to(sample["layout_corners"].dtype)
    if "layout_occluded" in sample:
        sample["layout_occluded"][v, :n] = torch.from_numpy(occ)


def roll_sample(sample: dict[str, Any], shifts: Sequence[int] | torch.Tensor) -> dict[str, Any]:
    """Roll each view ``i`` of a sample right by ``shifts[i]`` whole columns (a new dict; input untouched).

    Args:
        sample: a multi-view sample (module docstring).
        shifts: ``(V,)`` integer column shifts.

    Returns:
        the rolled sample with poses, ``T_src_ref`` and layout corners updated.
    """
    out = dict(sample)
    shifts = [int(s) for s in torch.as_tensor(shifts).reshape(-1).tolist()]
    V, W = sample["image"].shape[0], sample["image"].shape[-1]
    if len(shifts) != V:
        raise ValueError(f"shifts: expected {V} values (one per view), got {len(shifts)}")
    for key in PIXEL_KEYS:
        if key in sample:
            out[key] = torch.stack([torch.roll(sample[key][v], shifts[v], dims=-1) for v in range(V)])
    out["T_world_cam"] = roll_pose(sample["T_world_cam"], shifts, W)
    recompute_relative_poses(out)
    _map_layouts(sample, out, lambda v, c, occ: roll_layout_corners(c, shifts[v], W, occ))
    return out


def _map_layouts(sample: dict[str, Any], out: dict[str, Any], fn: Any) -> None:
    """Apply ``fn(view, corners, occluded) -> (corners, occluded)`` to every view's layout, into ``out``."""
    if "layout_corners" not in sample:
        return
    out["layout_corners"] = sample["layout_corners"].clone()
    if "layout_occluded" in sample:
        out["layout_occluded"] = sample["layout_occluded"].clone()
    for v in range(sample["layout_corners"].shape[0]):
        if int(sample["layout_num_corners"][v]) > 0:
            c, occ = _layout_arrays(sample, v)
            _set_layout(out, v, *fn(v, c, occ))


def flip_sample(sample: dict[str, Any]) -> dict[str, Any]:
    """Mirror every view of a sample horizontally (``u -> W - u``) and the world with it (a new dict).

    Poses become ``M T M`` with ``M = diag(1, -1, 1, 1)``; see the module docstring.
    """
    out = dict(sample)
    W = sample["image"].shape[-1]
    for key in PIXEL_KEYS:
        if key in sample:
            out[key] = torch.flip(sample[key], dims=[-1])
    out["T_world_cam"] = flip_pose(sample["T_world_cam"])
    recompute_relative_poses(out)
    _map_layouts(sample, out, lambda v, c, occ: flip_layout_corners(c, W, occ))
    return out


def stretch_sample(sample: dict[str, Any], kx: float, ky: float) -> dict[str, Any]:
    """Stretch the world of a multi-view sample by ``diag(kx, ky, 1)`` (a new dict; input untouched).

    Moves together: ``image`` (bilinear), ``semantic`` (nearest), ``depth`` / ``layout_depth``
    (nearest, times the range factor), ``T_world_cam`` (``t -> S t``), ``T_src_ref`` and the layout
    corners. Camera, floor and ceiling heights are unchanged. See :mod:`layoutmvs.data.stretch`.
    """
    out = dict(sample)
    _, _, H, W = sample["image"].shape
    T = sample["T_world_cam"].to(torch.float64)
    A = stretch_matrices(T, kx, ky)
    grid, factor = stretch_view_grid(A, H, W)
    out["image"] = sample_equirect(sample["image"], grid.to(sample["image"].dtype), mode="bilinear")
    for key, scale in (("semantic", False), ("depth", True), ("layout_depth", True)):
        if key in sample:
            s = sample_equirect(sample[key][:, None].to(torch.float32), grid, mode="nearest")[:, 0]
            out[key] = (s * factor if scale else s).to(sample[key].dtype)
    T_new = T.clone()
    T_new[:, :3, 3] = T[:, :3, 3] * torch.tensor([kx, ky, 1.0], dtype=torch.float64)
    out["T_world_cam"] = T_new.to(sample["T_world_cam"].dtype)
    recompute_relative_poses(out)
    _map_layouts(sample, out, lambda v, c, occ: stretch_layout_corners(c, A[v].numpy(), H, W, occ))
    return out


def photometric_jitter(
    image: torch.Tensor,
    rng: np.random.Generator,
    brightness: float = 0.1,
    contrast: float = 0.2,
    gamma: tuple[float, float] = (0.8, 1.25),
) -> torch.Tensor:
    """Per-view gamma, contrast and brightness jitter.

    Args:
        image: ``(V, 3, H, W)`` float in ``[0, 1]``.
        rng: the source of randomness.
        brightness: additive offset drawn from ``U(-brightness, brightness)``.
        contrast: factor drawn from ``U(1 - contrast, 1 + contrast)``, applied about the view's mean.
        gamma: exponent drawn log-uniformly from ``[gamma[0], gamma[1]]``.

    Returns:
        ``(V, 3, H, W)`` jittered image, clipped to ``[0, 1]``.
    """
    V = image.shape[0]
    g = np.exp(rng.uniform(math.log(gamma[0]), math.log(gamma[1]), V))
    c = rng.uniform(1.0 - contrast, 1.0 + contrast, V)
    b = rng.uniform(-brightness, brightness, V)
    shape = (V, 1, 1, 1)
    g_t, c_t, b_t = (torch.as_tensor(x, dtype=image.dtype, device=image.device).reshape(shape) for x in (g, c, b))
    out = image.clamp(0.0, 1.0) ** g_t
    mean = out.mean(dim=(1, 2, 3), keepdim=True)
    out = (out - mean) * c_t + mean + b_t
    return out.clamp(0.0, 1.0)


def colour_jitter(
    image: torch.Tensor, rng: np.random.Generator, gains: float = 0.1, saturation: float = 0.3
) -> torch.Tensor:
    """Per-view white-balance gains and saturation jitter.

    Args:
        image: ``(V, 3, H, W)`` float in ``[0, 1]``.
        rng: the source of randomness.
        gains: per-channel gains drawn from ``U(1 - gains, 1 + gains)`` (``(V, 3)`` draws).
        saturation: the chroma (image minus its grey) is scaled by ``U(1 - saturation, 1 + saturation)``.

    Returns:
        ``(V, 3, H, W)``, clipped to ``[0, 1]``.
    """
    V = image.shape[0]
    g = torch.as_tensor(rng.uniform(1.0 - gains, 1.0 + gains, (V, 3)), dtype=image.dtype)[..., None, None]
    s = torch.as_tensor(rng.uniform(1.0 - saturation, 1.0 + saturation, V), dtype=image.dtype).reshape(V, 1, 1, 1)
    out = image * g
    grey = out.mean(dim=1, keepdim=True)
    return (grey + (out - grey) * s).clamp(0.0, 1.0)


def erase_nadir(
    image: torch.Tensor, rng: np.random.Generator, prob: float = 0.5, rows: tuple[float, float] = (0.04, 0.14)
) -> torch.Tensor:
    """Random erasing at the nadir, where real panoramas show the tripod or the mount (image only).

    Each view, with probability ``prob``, gets its bottom ``f H`` rows (``f ~ U(rows)``) replaced by
    a random colour with noise; a random half of the erased views get a cap of varying height
    across the columns (a tripod's legs reach up in a few directions) instead of a flat band.

    Args:
        image: ``(V, 3, H, W)`` float in ``[0, 1]``.
        rng: the source of randomness (the same number of draws whatever is erased).
        prob: probability per view.
        rows: range of the band's height as a fraction of ``H``.

    Returns:
        ``(V, 3, H, W)`` (a new tensor).
    """
    V, _, H, W = image.shape
    do = rng.random(V) < prob
    frac = rng.uniform(rows[0], rows[1], V)
    colour = rng.uniform(0.05, 0.6, (V, 3))
    legs = rng.random(V) < 0.5
    phase = rng.uniform(0, 2 * math.pi, V)
    noise_seed = rng.integers(0, 2**31 - 1, V)
    out = image.clone()
    cols = torch.arange(W, dtype=torch.float64)
    for v in range(V):
        if not do[v]:
            continue
        top = frac[v] * H
        if legs[v]:  # three legs: the band reaches up to top at 3 azimuths, down to top / 3 between
            reach = top * (0.33 + 0.67 * torch.cos(3 * (2 * math.pi * cols / W) + phase[v]).clamp_min(0) ** 4)
        else:
            reach = torch.full((W,), top, dtype=torch.float64)
        rows_up = (H - torch.arange(H, dtype=torch.float64) - 0.5)[:, None]  # row centre above the bottom
        mask = (rows_up < reach[None, :]).to(image.dtype)  # (H, W)
        gen = torch.Generator().manual_seed(int(noise_seed[v]))
        fill = torch.as_tensor(colour[v], dtype=image.dtype)[:, None, None] + 0.05 * torch.randn(
            3, H, W, generator=gen
        ).to(image.dtype)
        out[v] = out[v] * (1 - mask) + fill.clamp(0, 1) * mask
    return out


@dataclass(frozen=True)
class Augment:
    """Random, geometry-true augmentation of a whole multi-view sample.

    Attributes:
        roll: roll each view by an independent uniform whole number of columns in ``[0, W)``.
        flip: mirror all views together with probability ``flip_prob``.
        flip_prob: probability of the flip.
        photometric: per-view gamma / contrast / brightness jitter of the image.
        brightness, contrast, gamma: jitter ranges (see :func:`photometric_jitter`).
        stretch_prob: probability of a pano stretch (HorizonNet: ``k ~ U(1, stretch_max)``, inverted
            with probability 1/2, independently for ``x`` and ``y``); 0 = off.
        stretch_max: largest stretch factor.
        colour: per-view white balance and saturation jitter (:func:`colour_jitter`).
        colour_gains, saturation: its ranges.
        nadir_prob: per-view probability of :func:`erase_nadir`; 0 = off.

    Call it as ``augment(sample, rng)`` with a ``numpy.random.Generator``; the draws happen in a
    fixed order (flip, shifts, photometric, then stretch, colour and nadir when enabled), so the same
    generator state gives the same sample and the defaults draw what they always drew.
    """

    roll: bool = True
    flip: bool = True
    flip_prob: float = 0.5
    photometric: bool = True
    brightness: float = 0.1
    contrast: float = 0.2
    gamma: tuple[float, float] = (0.8, 1.25)
    stretch_prob: float = 0.0
    stretch_max: float = 2.0
    colour: bool = False
    colour_gains: float = 0.1
    saturation: float = 0.3
    nadir_prob: float = 0.0

    def __post_init__(self) -> None:
        for name in ("flip_prob", "stretch_prob", "nadir_prob"):
            p = float(getattr(self, name))
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}: expected a probability in [0, 1], got {p}")
        if not float(self.stretch_max) >= 1.0:
            raise ValueError(f"stretch_max: expected a factor >= 1, got {self.stretch_max}")
        gamma = tuple(float(g) for g in self.gamma)  # Hydra passes a ListConfig
        if len(gamma) != 2 or not 0.0 < gamma[0] <= gamma[1]:
            raise ValueError(f"gamma: expected a range (low, high) with 0 < low <= high, got {list(self.gamma)}")
        object.__setattr__(self, "gamma", gamma)

    def __call__(self, sample: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
        V, W = sample["image"].shape[0], sample["image"].shape[-1]
        do_flip = bool(rng.random() < self.flip_prob)
        shifts = rng.integers(0, W, size=V)
        out = dict(sample)
        if self.stretch_prob > 0:  # drawn after flip and shifts, before the photometric draws
            do_stretch = bool(rng.random() < self.stretch_prob)
            k = rng.uniform(1.0, self.stretch_max, 2)
            inv = rng.random(2) < 0.5
            k = np.where(inv, 1.0 / k, k)
            if do_stretch:
                out = stretch_sample(out, float(k[0]), float(k[1]))
        if self.flip and do_flip:
            out = flip_sample(out)
        if self.roll:
            out = roll_sample(out, shifts.tolist())
        if self.photometric:
            out["image"] = photometric_jitter(out["image"], rng, self.brightness, self.contrast, self.gamma)
        if self.colour:
            out["image"] = colour_jitter(out["image"], rng, self.colour_gains, self.saturation)
        if self.nadir_prob > 0:
            out["image"] = erase_nadir(out["image"], rng, self.nadir_prob)
        return out
