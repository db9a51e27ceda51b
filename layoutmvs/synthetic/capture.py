"""The capture of a real panorama: the tripod at the nadir and the camera's processing (per view).

* :class:`Tripod`: the mount under the lenses, the hub of the legs and three legs reaching the floor,
  ray cast exactly (planes and slanted cylinders) by :func:`tripod_hits`; it belongs to its own view
  only (the tripod moves with the camera).
* :class:`CameraEffects` and :func:`apply_camera`: on linear RGB, in this order: auto exposure (the
  median luminance brought to 0.18, times ``2 ** exposure_bias``), vignetting of two back-to-back
  fisheye lenses and the stitching seam between them (a gain step across the lenses' boundary),
  optical blur, Poisson-Gaussian sensor noise, white balance, a tone curve (extended Reinhard, gamma,
  an S-curve), 8-bit quantisation and a JPEG round trip (Pillow, in memory).

:func:`random_camera_effects` draws everything from the scene's generator in a fixed order; the noise
comes from its own generator seeded by one draw, so each view is a pure function of the scene seed.
"""

from __future__ import annotations

import io
import math
from dataclasses import asdict, dataclass
from typing import Any, cast

import numpy as np
import torch

from layoutmvs.io.jsonfile import plain_json

__all__ = ["CameraEffects", "Tripod", "apply_camera", "random_camera_effects", "tripod_hits"]


@dataclass
class Tripod:
    """A tripod under the camera (m, world azimuths in rad).

    Attributes:
        mount_drop: depth of the mount's top below the optical centre.
        mount_half: ``(2,)`` half extents of the mount's superellipse footprint; ``mount_power`` its exponent.
        mount_yaw: rotation of the mount.
        hub_height: height of the legs' hub above the floor; ``hub_radius`` its disc radius.
        feet_radius: horizontal distance of the feet from the camera axis; ``leg_radius``: leg thickness.
        leg_azimuth: world azimuth of the first leg (the others at +-120 degrees).
        albedo: ``(3,)`` colour.
    """

    mount_drop: float
    mount_half: tuple[float, float]
    mount_power: float
    mount_yaw: float
    hub_height: float
    hub_radius: float
    feet_radius: float
    leg_radius: float
    leg_azimuth: float
    albedo: tuple[float, float, float]


@dataclass
class CameraEffects:
    """One view's camera processing (see the module docstring); ``None`` fields switch a step off."""

    exposure_bias: float = 0.0
    white_balance: tuple[float, float, float] = (1.0, 1.0, 1.0)
    white_point: float = 3.0
    gamma: float = 2.2
    contrast: float = 0.0
    vignetting: float = 0.0
    lens_yaw: float = 0.0
    lens_gain: float = 1.0
    seam_width: float = 0.01
    shot_noise: float = 0.0
    read_noise: float = 0.0
    noise_seed: int = 0
    blur: float = 0.0
    jpeg_quality: int | None = None
    tripod: Tripod | None = None

    def metadata(self) -> dict[str, Any]:
        return cast(dict[str, Any], plain_json(asdict(self)))


def random_tripod(rng: np.random.Generator, camera_height: float) -> Tripod:
    """A tripod for a camera ``camera_height`` above the floor (feet inside the camera clearance)."""
    return Tripod(
        mount_drop=float(rng.uniform(0.08, 0.2)),
        mount_half=(float(rng.uniform(0.02, 0.045)), float(rng.uniform(0.02, 0.04))),
        mount_power=float(rng.uniform(2.0, 6.0)),
        mount_yaw=float(rng.uniform(-math.pi, math.pi)),
        hub_height=float(min(rng.uniform(0.35, 0.7), camera_height - 0.3)),
        hub_radius=float(rng.uniform(0.03, 0.05)),
        feet_radius=float(rng.uniform(0.3, 0.5)),
        leg_radius=float(rng.uniform(0.01, 0.018)),
        leg_azimuth=float(rng.uniform(-math.pi, math.pi)),
        albedo=cast(
            "tuple[float, float, float]",
            tuple(float(v) for v in np.full(3, rng.uniform(0.03, 0.14)) * rng.uniform(0.9, 1.1, 3)),
        ),
    )


def random_camera_effects(rng: np.random.Generator, camera_height: float) -> CameraEffects:
    """Draw one view's camera processing and tripod (fixed order of draws)."""
    wb = np.exp(rng.normal(0.0, 0.06, 3))
    return CameraEffects(
        exposure_bias=float(rng.normal(0.0, 0.35)),
        white_balance=cast("tuple[float, float, float]", tuple(float(v) for v in wb / wb[1])),
        white_point=float(rng.uniform(1.5, 4.0)),
        gamma=float(rng.uniform(2.0, 2.4)),
        contrast=float(rng.uniform(0.0, 0.35)),
        vignetting=float(rng.uniform(0.05, 0.35)),
        lens_yaw=float(rng.uniform(-math.pi, math.pi)),
        lens_gain=float(1.0 + rng.uniform(-0.05, 0.05)),
        seam_width=float(rng.uniform(0.004, 0.02)),
        shot_noise=float(10 ** rng.uniform(-3.7, -2.6)),
        read_noise=float(10 ** rng.uniform(-6.0, -4.8)),
        noise_seed=int(rng.integers(2**31)),
        blur=float(rng.uniform(0.2, 0.9)),
        jpeg_quality=int(rng.integers(60, 96)),
        tripod=random_tripod(rng, camera_height),
    )


def _first_row(phi: torch.Tensor, depression: float) -> int:
    """First row whose latitude is below ``-depression`` (rows run from the zenith down)."""
    below = torch.nonzero(phi < -depression + 1e-3, as_tuple=True)[0]
    return int(below[0]) if below.numel() else int(phi.shape[0])


def tripod_hits(
    tripod: Tripod, phi: torch.Tensor, col_dir: torch.Tensor, camera_height: float
) -> tuple[int, torch.Tensor, torch.Tensor]:
    """Ray cast the tripod on the bottom rows of a view.

    Args:
        phi: ``(H,)`` row latitudes; col_dir: ``(W, 2)`` world column directions.
        camera_height: optical centre above the floor (m).

    Returns:
        ``(r0, range, normal)``: rows ``r0 ..`` may see it; ``range`` ``(H - r0, W)`` (inf where the
        ray misses it) and world ``normal`` ``(H - r0, W, 3)``.
    """
    drop_hub = camera_height - tripod.hub_height
    r_m = _first_row(phi, math.atan2(tripod.mount_drop, math.hypot(*tripod.mount_half)))
    r_h = _first_row(phi, math.atan2(drop_hub, tripod.hub_radius))
    r_l = _first_row(phi, math.atan2(camera_height, tripod.feet_radius + tripod.leg_radius))
    r0 = min(r_m, r_h, r_l)
    ph = phi[r0:]
    cp, sp = torch.cos(ph)[:, None], torch.sin(ph)[:, None]
    b = torch.stack(
        torch.broadcast_tensors(cp * col_dir[None, :, 0], cp * col_dir[None, :, 1], sp),  # type: ignore[no-untyped-call]  # torch leaves it unannotated
        -1,
    )
    dt = b.dtype
    best = torch.full(b.shape[:2], math.inf, dtype=dt)
    normal = torch.zeros_like(b)
    normal[..., 2] = 1.0
    down = (-b[..., 2]).clamp_min(1e-6)
    # the mount: a superellipse plate facing up, mount_drop below the lenses
    sub = slice(r_m - r0, None)
    t = tripod.mount_drop / down[sub]
    c, s = math.cos(tripod.mount_yaw), math.sin(tripod.mount_yaw)
    x, y = t * b[sub][..., 0], t * b[sub][..., 1]
    xl, yl = (x * c + y * s) / tripod.mount_half[0], (-x * s + y * c) / tripod.mount_half[1]
    inside = xl.abs() ** tripod.mount_power + yl.abs() ** tripod.mount_power <= 1.0
    best[sub] = torch.where(inside, t, best[sub])
    # the hub of the legs: a disc
    sub = slice(r_h - r0, None)
    t = drop_hub / down[sub]
    hub = (t * cp[sub] <= tripod.hub_radius) & (t < best[sub])
    best[sub] = torch.where(hub, t, best[sub])
    # three legs: cylinders from the hub's rim to the floor, each within a window of columns
    az_col = torch.atan2(col_dir[:, 1], col_dir[:, 0])
    half_win = math.asin(min(1.0, tripod.leg_radius / (0.8 * tripod.hub_radius))) + 0.02
    for k in range(3):
        az = tripod.leg_azimuth + 2.0 * math.pi * k / 3.0
        delta = torch.remainder(az_col - az + math.pi, 2 * math.pi) - math.pi
        cols = torch.nonzero(delta.abs() < half_win, as_tuple=True)[0]
        if cols.numel() == 0:
            continue
        bl = b[:, cols]
        ux, uy = math.cos(az), math.sin(az)
        hr = 0.8 * tripod.hub_radius
        A = torch.tensor([hr * ux, hr * uy, tripod.hub_height - camera_height], dtype=dt)
        B = torch.tensor([tripod.feet_radius * ux, tripod.feet_radius * uy, -camera_height], dtype=dt)
        L = float(torch.linalg.vector_norm(B - A))
        e = (B - A) / L
        w0 = -A  # ray origin (the optical centre) minus A
        be = bl @ e
        d = bl @ w0
        ee = float(e @ w0)
        den = (1.0 - be * be).clamp_min(1e-9)
        tr = (be * ee - d) / den
        ul = (ee - be * d) / den
        q = w0 + tr[..., None] * bl - ul[..., None] * e
        dist2 = (q * q).sum(-1)
        th = tr - torch.sqrt((tripod.leg_radius**2 - dist2).clamp_min(0) / den)
        cur = best[:, cols]
        hit = (dist2 < tripod.leg_radius**2) & (tr > 0) & (ul >= 0) & (ul <= L) & (th < cur)
        if not bool(hit.any()):
            continue
        P = th[..., None] * bl
        axis = A + ((P - A) @ e)[..., None] * e
        nrm = P - axis
        nrm = nrm / torch.linalg.vector_norm(nrm, dim=-1, keepdim=True).clamp_min(1e-9)
        best[:, cols] = torch.where(hit, th, cur)
        normal[:, cols] = torch.where(hit[..., None], nrm, normal[:, cols])
    return r0, best, normal


def _blur(img: torch.Tensor, sigma: float) -> torch.Tensor:
    """Small separable blur of ``(H, W, C)`` with variance ``sigma^2`` (``sigma <= 1``): the 3-tap kernel
    ``(a, 1 - 2a, a)``, ``a = sigma^2 / 2``, per axis; wraps in longitude, clamps at the poles."""
    a = min(0.5 * sigma * sigma, 0.5)
    left, right = torch.roll(img, 1, 1), torch.roll(img, -1, 1)
    out = img * (1.0 - 2.0 * a)
    out.add_(left.add_(right), alpha=a)
    up = torch.cat([out[:1], out[:-1]], 0)
    down = torch.cat([out[1:], out[-1:]], 0)
    res = out.mul_(1.0 - 2.0 * a)
    return res.add_(up.add_(down), alpha=a)


def apply_camera(
    rgb: torch.Tensor, effects: CameraEffects | None, phi: torch.Tensor, theta: torch.Tensor, exposure: float
) -> tuple[np.ndarray, float]:
    """Linear RGB ``(H, W, 3)`` -> ``(H, W, 3)`` uint8 through the camera.

    Args:
        rgb: scene radiance (linear, unbounded).
        effects: the view's camera; ``None``: a neutral camera (fixed ``exposure``, gamma 2.2 and
            clipping, nothing else).
        phi: ``(H,)`` row latitudes; theta: ``(W,)`` column longitudes in the camera frame.
        exposure: the scene's reference exposure (used as is by the neutral camera).

    Returns:
        The image and the exposure applied.
    """
    if effects is None:
        y = (rgb * exposure).clamp(0, 1) ** (1.0 / 2.2)
        return (y * 255.0 + 0.5).to(torch.uint8).numpy(), float(exposure)
    fx = effects
    lum = (rgb[::4, ::4] @ rgb.new_tensor([0.2126, 0.7152, 0.0722])).reshape(-1)
    gain = 0.18 / max(float(torch.quantile(lum, 0.5)), 1e-4) * 2.0**fx.exposure_bias
    c = torch.cos(phi)[:, None] * torch.cos(theta - fx.lens_yaw)[None, :]  # cosine to the front lens' axis
    alpha = torch.acos(c.abs().clamp(max=1.0)) / (math.pi / 2)
    lens = 1.0 + (fx.lens_gain - 1.0) * torch.sigmoid(-c / max(fx.seam_width, 1e-4))
    x = rgb * ((1.0 - fx.vignetting * alpha**3) * lens * gain)[..., None]
    if fx.blur > 0:
        x = _blur(x, fx.blur)
    if fx.shot_noise > 0 or fx.read_noise > 0:
        noise = torch.from_numpy(np.random.default_rng(fx.noise_seed).standard_normal(x.shape, dtype=np.float32))
        sd = x.clamp_min(0).mul_(fx.shot_noise).add_(fx.read_noise).sqrt_()
        x = x.add_(sd.mul_(noise))
    x = x.mul_(x.new_tensor(fx.white_balance)).clamp_min_(0)
    # extended Reinhard (white at white_point), gamma, then an S-curve blend
    y = x.div(fx.white_point**2).add_(1.0).mul_(x).div_(x.add(1.0)).clamp_(0, 1).pow_(1.0 / fx.gamma)
    if fx.contrast > 0:
        y = y.mul(1.0 - fx.contrast).add_(y * y * (3.0 - 2.0 * y), alpha=fx.contrast)
    img = (y.clamp(0, 1) * 255.0 + 0.5).to(torch.uint8).numpy()
    if fx.jpeg_quality is not None:
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="JPEG", quality=int(fx.jpeg_quality))
        buf.seek(0)
        img = np.asarray(Image.open(buf).convert("RGB"))
    return np.ascontiguousarray(img), float(gain)
