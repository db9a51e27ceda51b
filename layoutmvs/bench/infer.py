"""``layoutmvs bench infer``: seconds per view of the learned layout MVS at a given input size.

One synthetic room (furnished, ``1 + K`` panoramas at ``height x 2 height``) gives a reference view,
its ``K`` sources and its true 2D layout; the timed call is the whole ``learned`` method on it
(element maps from the 2D layout, semantic and attention heads, feature net on all views, layout
cost volume, 3D U-Net, compression, regression), run at the input's own resolution (no resizing).
The network is the architecture of ``conf/model/mvlayout.yaml`` with ``D`` hypotheses (weights do
not change the time), or a given checkpoint. Median of ``repeats`` after one warm-up call.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from pathlib import Path
from typing import Any, cast

import torch

from layoutmvs.data.mvs_batch import MVSBatch

__all__ = ["bench_infer"]


def _model(ckpt: str | Path | None, hypotheses: int) -> Any:
    if ckpt is not None:
        from layoutmvs.systems.checkpoint import load_checkpoint

        return load_checkpoint(ckpt)
    from hydra.utils import instantiate

    from layoutmvs.train import compose_config

    cfg = compose_config(["experiment=mvlayout", f"model.mvs.num_hypotheses={hypotheses}"])
    return instantiate(cfg.model, optimizer=None).eval()


def bench_infer(
    height: int = 256,
    sources: int = 3,
    hypotheses: int = 48,
    repeats: int = 5,
    ckpt: str | Path | None = None,
    threads: int | None = None,
    device: str = "cpu",
    seed: int = 0,
) -> dict[str, Any]:
    """Time the learned method per view (see the module docstring); returns the JSON-able result."""
    import numpy as np

    from layoutmvs.geometry import relative_pose
    from layoutmvs.methods.mvs_common import run_mvs
    from layoutmvs.synthetic.generate import GeneratorConfig, generate_scene

    if height % 32:
        raise ValueError(f"height: must be a multiple of 32, got {height}")
    if sources < 1 or repeats < 1:
        raise ValueError(f"sources and repeats: must be >= 1, got {sources}, {repeats}")
    if threads is not None:
        torch.set_num_threads(int(threads))
    torch.manual_seed(seed)
    config = GeneratorConfig(preset="furnished", height=height, views_min=1 + sources, views_max=1 + sources)
    scene = generate_scene(seed, 0, config)
    panos = scene.panoramas[: 1 + sources]
    # lazy: keeps this module free of hydra, kornia, omegaconf, shapely until it is needed
    from layoutmvs.methods.base import ViewInput

    assert panos[0].layout is not None  # the renderer's true layout
    T = torch.from_numpy(np.stack([p.T_world_cam for p in panos])).double()
    imgs = torch.stack([torch.from_numpy(np.asarray(p.image)).permute(2, 0, 1).float() / 255.0 for p in panos])
    view = ViewInput(
        pano_id=panos[0].id,
        image=imgs[0],
        sources=imgs[1:],
        T_src_ref=relative_pose(T[None, 1:], T[None, 0])[0],
        T_world_cam=T[0],
        layout=panos[0].layout,
    )
    model = _model(ckpt, hypotheses).to(device)

    class _OnDevice:
        """Moves the inputs to ``device`` inside the timed call."""

        def predict_step(self, batch: MVSBatch) -> dict[str, torch.Tensor]:
            out = model.predict_step(dataclasses.replace(batch, reference_labels=None).to(device))
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            return cast(dict[str, torch.Tensor], out)

    runner = _OnDevice()
    run_mvs(runner, view, height)  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_mvs(runner, view, height)
        times.append(time.perf_counter() - t0)
    name = torch.cuda.get_device_name(0) if device.startswith("cuda") else "cpu"
    return {
        "s_per_view": round(statistics.median(times), 4),
        "times_s": [round(t, 4) for t in times],
        "height": height,
        "width": 2 * height,
        "sources": sources,
        "hypotheses": int(model.mvs.num_hypotheses),
        "cost_volume": [int(model.mvs.num_hypotheses), height // 4, height // 2],
        "checkpoint": None if ckpt is None else str(ckpt),
        "device": name,
        "threads": torch.get_num_threads(),
        "repeats": repeats,
    }
