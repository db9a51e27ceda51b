"""Preview images of rendered views: colourised semantic / range / element maps (for docs and debugging)."""

from __future__ import annotations

from pathlib import Path
from typing import cast

import numpy as np

from layoutmvs.layout.draw import overlay_layout  # the one overlay (re-exported for the notebooks)
from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

__all__ = [
    "SEMANTIC_COLOURS",
    "colourise_semantic",
    "colourise_range",
    "colourise_elements",
    "preview_strip",
    "save_png",
    "overlay_layout",
]

# 0 unknown, 1 ceiling, 2 floor, 3 wall, 4 door, 5 window, 6 object
SEMANTIC_COLOURS = np.array(
    [
        [0, 0, 0],
        [230, 230, 120],
        [120, 90, 60],
        [170, 170, 200],
        [200, 60, 40],
        [60, 180, 230],
        [60, 200, 80],
    ],
    dtype=np.uint8,
)


def colourise_semantic(semantic: np.ndarray) -> np.ndarray:
    """``(H, W)`` class ids -> ``(H, W, 3)`` uint8."""
    return cast(np.ndarray, SEMANTIC_COLOURS[np.clip(semantic, 0, len(SEMANTIC_COLOURS) - 1)])


def colourise_range(rng: np.ndarray, max_range: float | None = None) -> np.ndarray:
    """``(H, W)`` range (m) -> ``(H, W, 3)`` uint8, near bright / far dark (log scale, 0 = black)."""
    r = np.asarray(rng, dtype=np.float64)
    top = max_range or float(np.percentile(r[r > 0], 99)) if (r > 0).any() else 1.0
    t = np.clip(np.log1p(r) / np.log1p(top), 0, 1)
    out = np.stack([1 - t, 0.6 * (1 - t) + 0.2, 0.3 + 0.7 * t * (1 - t) * 2], -1)
    out[r <= 0] = 0
    return cast(np.ndarray, (np.clip(out, 0, 1) * 255).astype(np.uint8))


def colourise_elements(element: np.ndarray) -> np.ndarray:
    """``(H, W)`` element ids (0 ceiling, 1 floor, 2.. walls, -1 none) -> ``(H, W, 3)`` uint8."""
    palette = np.array(
        [
            [240, 240, 240],
            [90, 70, 50],
            [228, 26, 28],
            [55, 126, 184],
            [77, 175, 74],
            [152, 78, 163],
            [255, 127, 0],
            [200, 200, 50],
            [166, 86, 40],
            [247, 129, 191],
            [100, 100, 100],
            [0, 200, 200],
            [120, 0, 200],
            [0, 120, 60],
        ],
        dtype=np.uint8,
    )
    idx = np.where(element < 0, 0, 2 + (element - 2) % (len(palette) - 2))
    idx = np.where(element < 2, np.clip(element, 0, 1), idx)
    out = palette[idx]
    out[element < 0] = 0
    return out


def preview_strip(semantic: np.ndarray, layout_depth: np.ndarray, element: np.ndarray, height: int = 128) -> np.ndarray:
    """Side-by-side ``(h, 3 * 2h, 3)`` uint8 of semantic | layout range | element index (nearest)."""
    H = semantic.shape[0]
    step = max(1, H // height)
    parts = [colourise_semantic(semantic), colourise_range(layout_depth), colourise_elements(element)]
    return np.concatenate([p[::step, ::step] for p in parts], 1)


def save_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an ``(H, W, 3)`` uint8 image as PNG (Pillow, deterministic)."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.ascontiguousarray(image)).save(path, optimize=True)
    return path


EXAMPLES = (
    ("textured_L", "textured", "L", 0),
    ("textureless_nonmanhattan", "textureless", "non_manhattan", 1),
    ("furnished_U", "furnished", "U", 2),
    ("furnished_rectilinear", "furnished", "rectilinear", 3),
    ("real_L", "real", "L", 9),
)


def render_examples(out_dir: str | Path, height: int = 256, seed: int = 1) -> list[Path]:
    """Write the example views of ``docs/renders``.

    Per example: ``<name>_rgb.png``, ``<name>_layout.png`` (the ground-truth 2D
    layout drawn on the RGB) and ``<name>_maps.png`` (semantic | layout range |
    element index).
    """

    written = []
    for name, preset, shape, index in EXAMPLES:
        cfg = GeneratorConfig(preset=preset, shapes=(shape,), height=height, views_min=2, views_max=2)
        scene = generate_scene(seed, index, cfg)
        p = scene.panoramas[0]
        assert p.image is not None and p.semantic is not None and p.layout_depth is not None  # rendered maps
        assert p.layout is not None  # the true layout
        written.append(save_png(Path(out_dir) / f"{name}_rgb.png", p.image))
        written.append(save_png(Path(out_dir) / f"{name}_layout.png", overlay_layout(p.image, p.layout)))
        strip = preview_strip(p.semantic, p.layout_depth, p.extras["element_index"], height // 2)
        written.append(save_png(Path(out_dir) / f"{name}_maps.png", strip))
    return written


if __name__ == "__main__":
    import sys

    for path in render_examples(sys.argv[1] if len(sys.argv) > 1 else "docs/renders"):
        print(path)
