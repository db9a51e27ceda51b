"""Surface materials: periodic albedo textures mapped in metres, and view-independent shading.

A :class:`Material` is a periodic RGB albedo image that covers ``period``
metres of surface per repeat, looked up at surface coordinates in metres
(walls: distance along the room's perimeter and z; floor/ceiling: world x,
y; furniture: along-face distance and z, or x, y on tops), so every view sees
the same surface point with the same albedo. Textures:

* photographic: the grayscale textures scikit-image ships inside the package
  (``brick``, ``grass``, ``gravel``; no download), tinted and made periodic by
  mirror tiling;
* procedural (numpy, periodic by construction): ``noise`` (FFT-filtered),
  ``tiles``, ``wood`` (planks with grain), ``stripes``;
* ``flat``: one colour (textureless paint; shading only).

Shading (:func:`shade`) is lambertian from one point light plus ambient:
it depends on the surface point and normal only, never on the viewer.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import cast

import numpy as np
import torch
import torch.nn.functional as F

__all__ = [
    "PHOTO_TEXTURES",
    "PROCEDURAL_TEXTURES",
    "Material",
    "photo_texture",
    "procedural_texture",
    "flat_material",
    "random_material",
    "shade",
    "PAINTS",
    "paint_material",
    "carpet_material",
    "real_floor_material",
    "panel_material",
    "exterior_material",
]

PHOTO_TEXTURES = ("brick", "grass", "gravel")
PROCEDURAL_TEXTURES = ("noise", "tiles", "wood", "stripes")


@dataclass
class Material:
    """A periodic albedo texture.

    Attributes:
        name: texture kind (for metadata).
        texture: ``(h, w, 3)`` float32 albedo in ``[0, 1]``, periodic in both axes.
        period: ``(pu, pv)`` metres covered by one repeat along the two surface axes.
        emissive: shown without shading (windows).
    """

    name: str
    texture: np.ndarray
    period: tuple[float, float]
    emissive: bool = False

    def tensor(self) -> torch.Tensor:
        """``(1, 3, h + 2, w + 2)`` float32 texture, circularly padded by one texel (for bilinear wrap).

        Computed once and cached on the material.
        """
        cached = self.__dict__.get("_padded")
        if cached is not None:
            return cast(torch.Tensor, cached)
        t = torch.from_numpy(np.ascontiguousarray(self.texture, dtype=np.float32)).permute(2, 0, 1)[None]
        padded = F.pad(t, (1, 1, 1, 1), mode="circular")
        self.__dict__["_padded"] = padded
        return padded

    def lookup(self, st: torch.Tensor, padded: torch.Tensor | None = None) -> torch.Tensor:
        """Albedo ``(M, 3)`` at surface coordinates ``st`` ``(M, 2)`` (m), bilinear, wrapping."""
        tex = self.tensor() if padded is None else padded
        h, w = tex.shape[-2] - 2, tex.shape[-1] - 2
        if h == 1 and w == 1:
            return tex[0, :, 1, 1].to(st.dtype).expand(st.shape[0], 3)
        period = st.new_tensor(self.period)
        frac = torch.remainder(st / period, 1.0)
        # texel coordinates inside the padded texture (pixel centres at k + 0.5, padding of one)
        px = frac * st.new_tensor([w, h]) + 1.0
        grid = px * st.new_tensor([2.0 / (w + 2), 2.0 / (h + 2)]) - 1.0
        out = F.grid_sample(
            tex.to(st.dtype), grid[None, None], mode="bilinear", padding_mode="border", align_corners=False
        )
        return out[0, :, 0].T


def _periodic_noise(rng: np.random.Generator, size: int, beta: float) -> np.ndarray:
    """Periodic ``(size, size)`` noise with a ``1/f^beta`` spectrum, normalised to ``[0, 1]``."""
    f = np.fft.fftfreq(size)
    fr = np.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    fr[0, 0] = 1.0
    spec = (rng.standard_normal((size, size)) + 1j * rng.standard_normal((size, size))) / fr**beta
    spec[0, 0] = 0
    img = np.real(np.fft.ifft2(spec))
    img -= img.min()
    return img / max(img.max(), 1e-12)


@functools.lru_cache(maxsize=8)
def _photo_gray(name: str, size: int) -> np.ndarray:
    """A scikit-image texture (shipped in the package) as ``(2 size, 2 size)`` float32, mirror-tiled."""
    import skimage.data
    from skimage.transform import resize

    if name not in PHOTO_TEXTURES:
        raise ValueError(f"photo texture: expected one of {PHOTO_TEXTURES}, got {name!r}")
    img = getattr(skimage.data, name)().astype(np.float32) / 255.0
    img = resize(img, (size, size), anti_aliasing=True).astype(np.float32)  # type: ignore[no-untyped-call]  # skimage leaves it unannotated
    top = np.concatenate([img, img[:, ::-1]], 1)
    return np.concatenate([top, top[::-1]], 0)


def _random_color(rng: np.random.Generator, lo: float = 0.35, hi: float = 0.9) -> np.ndarray:
    base = rng.uniform(lo, hi)
    return np.clip(base + rng.uniform(-0.12, 0.12, 3), 0.05, 1.0)


def photo_texture(rng: np.random.Generator, name: str | None = None, size: int = 256) -> Material:
    """A tinted photographic material (``brick``, ``grass`` or ``gravel``), one repeat per 1.5-3 m."""
    name = name or str(rng.choice(PHOTO_TEXTURES))
    gray = _photo_gray(name, size)
    color = _random_color(rng, 0.5, 0.95)
    tex = np.clip((0.35 + 0.65 * gray / max(float(gray.mean()), 1e-6) * 0.6)[..., None] * color, 0, 1)
    p = float(rng.uniform(1.5, 3.0))
    return Material(name, tex.astype(np.float32), (p, p))


def procedural_texture(
    rng: np.random.Generator, name: str | None = None, size: int = 256, smooth: bool = False
) -> Material:
    """A periodic procedural material (``noise``, ``tiles``, ``wood``, ``stripes``).

    ``smooth`` keeps only low frequencies (soft noise over metres), for photo-consistency checks.
    """
    name = name or str(rng.choice(PROCEDURAL_TEXTURES))
    c1, c2 = _random_color(rng), _random_color(rng)
    yy, xx = np.mgrid[0:size, 0:size] / size  # [0, 1)
    if name == "noise":
        n = _periodic_noise(rng, size, 2.5 if smooth else 1.3)
        tex = c1 * (1 - n[..., None]) + c2 * n[..., None]
        period = (float(rng.uniform(2.0, 4.0)),) * 2 if smooth else (float(rng.uniform(0.8, 2.0)),) * 2
    elif name == "tiles":
        k = int(rng.integers(2, 6))
        tile_var = rng.uniform(0.85, 1.0, (k, k))
        ty, tx = (yy * k).astype(int), (xx * k).astype(int)
        fy, fx = (yy * k) % 1.0, (xx * k) % 1.0
        grout = np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) < 0.04
        tex = c1 * tile_var[ty, tx][..., None]
        tex[grout] = c2 * 0.6
        period = (0.3 * k,) * 2
    elif name == "wood":
        planks = int(rng.integers(3, 7))
        n = _periodic_noise(rng, size, 1.8)
        tone = rng.uniform(0.75, 1.0, planks)
        py = (yy * planks).astype(int)
        grain = 0.5 + 0.5 * np.sin(2 * np.pi * (int(rng.integers(6, 16)) * xx + 3.0 * n))
        wood = np.array([0.55, 0.36, 0.2]) * rng.uniform(0.8, 1.3)
        tex = wood * (tone[py] * (0.8 + 0.2 * grain))[..., None]
        seam = ((yy * planks) % 1.0) < 0.03
        tex[seam] *= 0.6
        period = (float(rng.uniform(1.5, 3.0)), 0.15 * planks)
    elif name == "stripes":
        k = int(rng.integers(4, 12))
        s = 0.5 + 0.5 * np.sin(2 * np.pi * k * xx)
        s = 1 / (1 + np.exp(-12 * (s - 0.5)))
        tex = c1 * (1 - s[..., None]) + c2 * s[..., None]
        period = (float(rng.uniform(1.0, 2.5)),) * 2
    else:
        raise ValueError(f"procedural texture: expected one of {PROCEDURAL_TEXTURES}, got {name!r}")
    return Material(name, np.clip(tex, 0, 1).astype(np.float32), period)


def flat_material(color: np.ndarray | tuple[float, float, float], emissive: bool = False) -> Material:
    """One colour ``(3,)`` in ``[0, 1]`` (textureless paint)."""
    c = np.asarray(color, dtype=np.float32).reshape(1, 1, 3)
    return Material("flat", np.clip(c, 0, 1), (1.0, 1.0), emissive)


def random_material(rng: np.random.Generator, style: str, smooth: bool = False) -> Material:
    """A material of ``style``: ``"photo"``, ``"procedural"``, ``"textured"`` (either) or ``"flat"``."""
    if style == "flat":
        return flat_material(_random_color(rng, 0.45, 0.92))
    if style == "textured":
        style = "photo" if rng.random() < 0.4 else "procedural"
    if style == "photo":
        return photo_texture(rng)
    if style == "procedural":
        return procedural_texture(rng, smooth=smooth)
    raise ValueError(f"material style: expected photo|procedural|textured|flat, got {style!r}")


def shade(
    points: torch.Tensor,
    normals: torch.Tensor,
    light: torch.Tensor,
    ambient: float = 0.35,
    diffuse: float = 0.75,
    falloff: float = 0.05,
) -> torch.Tensor:
    """View-independent lambertian shading factor ``(M,)``.

    Args:
        points: ``(M, 3)`` world surface points (m).
        normals: ``(M, 3)`` unit world normals facing into the room.
        light: ``(3,)`` world light position (m).
        ambient, diffuse: weights of the constant and the cosine term.
        falloff: quadratic distance attenuation ``1 / (1 + falloff r^2)``.
    """
    to_light = light - points
    dist2 = (to_light * to_light).sum(-1)
    cos = (to_light * normals).sum(-1) * torch.rsqrt(dist2.clamp_min(1e-12))
    return ambient + diffuse * cos.clamp_min(0.0) / (1.0 + falloff * dist2)


# --------------------------------------------------------------------------- real rooms (the ``real`` preset)

#: Wall paints of real rooms (linear albedo): whites, off-whites, greys, beiges, muted colours.
PAINTS = np.array(
    [
        [0.86, 0.86, 0.84],
        [0.82, 0.80, 0.74],
        [0.78, 0.76, 0.72],
        [0.70, 0.70, 0.70],
        [0.74, 0.68, 0.58],
        [0.62, 0.66, 0.68],
        [0.66, 0.70, 0.62],
        [0.80, 0.72, 0.66],
        [0.55, 0.56, 0.58],
    ]
)


def paint_material(
    rng: np.random.Generator,
    color: np.ndarray | None = None,
    amplitude: float | None = None,
    size: int = 64,
) -> Material:
    """Painted plaster: one colour (drawn from :data:`PAINTS` unless given) with low-frequency shading.

    The shading is FFT noise with a steep spectrum, ``amplitude`` (default 3-8 %) of the albedo, over
    one repeat per 3-6 m.
    """
    color = PAINTS[int(rng.integers(len(PAINTS)))] * rng.uniform(0.92, 1.06) if color is None else color
    amp = float(rng.uniform(0.03, 0.08)) if amplitude is None else amplitude
    n = _periodic_noise(rng, size, 2.6)
    tex = np.asarray(color)[None, None, :] * (1.0 + amp * (2.0 * n[..., None] - 1.0))
    p = float(rng.uniform(3.0, 6.0))
    return Material("paint", np.clip(tex, 0, 1).astype(np.float32), (p, p))


def carpet_material(rng: np.random.Generator, size: int = 128) -> Material:
    """Carpet: a fine, low-contrast fibre noise over a muted colour, one repeat per 0.5-0.9 m."""
    base = np.clip(_random_color(rng, 0.25, 0.6) * np.array([1.0, 0.97, 0.92]), 0, 1)
    fine = _periodic_noise(rng, size, 0.6)
    coarse = _periodic_noise(rng, size, 2.2)
    tex = base * (0.85 + 0.2 * fine[..., None] + 0.1 * coarse[..., None])
    p = float(rng.uniform(0.5, 0.9))
    return Material("carpet", np.clip(tex, 0, 1).astype(np.float32), (p, p))


def real_floor_material(rng: np.random.Generator, kind: str | None = None) -> Material:
    """A real floor: ``wood`` (planks), ``tile`` or ``carpet`` (default: one at random)."""
    kind = kind or str(rng.choice(["wood", "tile", "carpet"], p=[0.5, 0.3, 0.2]))
    if kind == "wood":
        return procedural_texture(rng, "wood")
    if kind == "tile":
        m = procedural_texture(rng, "tiles")
        s = float(rng.uniform(0.8, 2.0))  # tiles of 0.24-0.6 m
        return Material("tile", m.texture, (m.period[0] * s, m.period[1] * s))
    if kind == "carpet":
        return carpet_material(rng)
    raise ValueError(f"floor kind: expected wood|tile|carpet, got {kind!r}")


def panel_material(rng: np.random.Generator, color: np.ndarray | None = None, size: int = 128) -> Material:
    """Cabinet fronts: a paint or wood colour with dark grooves between doors every 0.4-0.6 m and handles."""
    c = _random_color(rng, 0.35, 0.9) if color is None else np.asarray(color)
    tex = np.broadcast_to(c, (size, size, 3)).copy()
    yy, xx = np.mgrid[0:size, 0:size] / size
    tex[(xx < 0.012) | (xx > 0.988)] *= 0.35  # the gap between two doors
    tex[(yy > 0.93) & (yy < 0.95)] *= 0.45  # the gap under the worktop
    handle = (np.abs(xx - 0.9) < 0.012) & (yy > 0.6) & (yy < 0.8)
    tex[handle] = 0.15
    w = float(rng.uniform(0.4, 0.6))
    return Material("panels", np.clip(tex, 0, 1).astype(np.float32), (w, 0.9))


def exterior_material(rng: np.random.Generator, width: float, size: int = 128) -> Material:
    """What a window shows outside: sky above a horizon, greenery or buildings below (emissive).

    ``width``: metres of wall one repeat covers (the window looks through one repeat).
    """
    v = (np.arange(size) + 0.5) / size  # texture row 0 is at the bottom of the repeat (z grows with v)
    horizon = rng.uniform(0.25, 0.55)
    sky = np.array([0.75, 0.85, 1.0]) + rng.uniform(-0.05, 0.05, 3)
    ground = _random_color(rng, 0.2, 0.5) * np.array([0.8, 1.0, 0.7])
    blob = _periodic_noise(rng, size, 1.6)
    up = (v[:, None] > horizon + 0.25 * (blob - 0.5))[..., None]
    tex = np.where(up, sky * (0.9 + 0.1 * v[:, None, None]), ground * (0.6 + 0.6 * blob[..., None]))
    return Material("exterior", np.clip(tex, 0, 1).astype(np.float32), (float(width), 3.0), emissive=True)
