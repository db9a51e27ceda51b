"""The report's cost-curve figure drawn again in a kept figure (``reuse``) gives the picture a new figure gives."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image


def _curves(rng: np.random.Generator, n: int, scale: float) -> list[tuple[np.ndarray, np.ndarray] | None]:
    out: list[tuple[np.ndarray, np.ndarray] | None] = []
    for _ in range(n):
        d = np.sort(rng.uniform(0.5, 6.0, 32)) * scale
        out.append((d, rng.uniform(0.1, 0.9, 32) * scale))
    return out


def test_a_kept_cost_curve_figure_draws_the_same_picture(tmp_path: Path) -> None:
    from layoutmvs.report import figures as F

    rng = np.random.default_rng(0)
    kept: dict = {}
    views = [(6, 1.0, {}), (6, 30.0, {0: 2.5}), (8, 0.01, {}), (6, 0.2, {1: 1.0}), (6, 1.0, {})]
    for k, (n, scale, truth) in enumerate(views):
        curves = _curves(rng, n, scale)
        if k == 4:
            curves[2] = None  # an element without a curve: drawn on a new figure
        names = ["ceiling (E0)", "floor (E1)"] + [f"wall E{j}" for j in range(2, n)]
        final = [float(c[0][5]) if c is not None else 1.0 for c in curves]
        measured = [j % 2 == 0 for j in range(n)]
        F.cost_curve_figure(tmp_path / f"kept_{k}.png", curves, names, final, measured, truth, reuse=kept)
        F.cost_curve_figure(tmp_path / f"new_{k}.png", curves, names, final, measured, truth)
        a = np.asarray(Image.open(tmp_path / f"kept_{k}.png"))
        b = np.asarray(Image.open(tmp_path / f"new_{k}.png"))
        assert a.shape == b.shape and (a == b).all(), f"picture {k} differs"
    assert len(kept) == 2  # one figure per element count (6, 8)
