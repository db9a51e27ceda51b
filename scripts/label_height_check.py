"""Adapt's labelling sweep at two working heights on a scene folder with true layouts (issue 34).

For each working height: the pseudo-labels of the shipped layout network (``scene_pseudo_labels`` with the
photometric option ``height``), their CPU seconds and their mean absolute latitude error against the true
boundaries (plain and weighted by the agreement weights), then, per fine-tuning seed, the network fine-tuned
on them as ``adapt`` does (200 steps) and ``evaluate-layout`` of it on the same scene (2D / 3D IoU, corner
error). The spread between seeds is the noise the heights' difference is read against.

    PYTHONPATH=$PWD python scripts/label_height_check.py STOREY OUT --heights 256,128 --seeds 0,1

``STOREY``: e.g. ``bench tour --keep DIR``'s ``DIR/storey``. Prints one JSON line per height; torch 1 thread.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from layoutmvs.eval.layout_eval import evaluate_layout
from layoutmvs.formats.folder import load_panorama, read_scene
from layoutmvs.layout.targets import horizonnet_targets
from layoutmvs.pipeline.adapt import AdaptConfig, _images, scene_pseudo_labels
from layoutmvs.systems.checkpoint import load_checkpoint, read_checkpoint, shipped_checkpoint, write_checkpoint
from layoutmvs.systems.layout_finetune import FinetuneConfig, finetune_layout, weighted_loss

KEYS = ("iou_2d_mean", "iou_3d_mean", "corner_error_mean")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--heights", default="256,128")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    base = shipped_checkpoint("layout_sp.safetensors")
    h, width = 128, 256  # the shipped network's input height: the labels' size
    scene = read_scene(args.scene, load_images=False)
    truth = {}
    for p in scene.panoramas:
        pano = load_panorama(p, args.scene)
        assert pano.layout is not None, f"{p.id}: no true layout"
        truth[p.id] = horizonnet_targets(pano.layout, width=width)[0]
        pano.image = None
    print(json.dumps({"base": {k: evaluate_layout(base, args.scene, height=h)[k] for k in KEYS}}), flush=True)
    for text in args.heights.split(","):
        t0 = time.process_time()
        config = AdaptConfig(options={"height": int(text)})
        with tempfile.TemporaryDirectory() as tmp:
            got = scene_pseudo_labels(args.scene, base, h, Path(tmp) / "rec", config)
        label_s = time.process_time() - t0
        err = np.stack([np.abs(lab.boundary - truth[lab.pano_id]).mean(axis=0) for lab in got.labels])
        w = np.stack([lab.weight for lab in got.labels]).astype(np.float64)
        entry: dict[str, object] = {
            "labelled": len(got.labels),
            "label_cpu_s": round(label_s, 2),
            "label_err": round(float(err.mean()), 5),
            "label_err_weighted": round(float((err * w).sum() / w.sum()), 5),
            "mean_weight": round(float(w.mean()), 4),
        }
        x = _images(args.scene, [lab.pano_id for lab in got.labels], h)
        targets = {
            "boundary": torch.from_numpy(np.stack([lab.boundary for lab in got.labels])),
            "corner": torch.from_numpy(np.stack([lab.corner for lab in got.labels]))[:, None],
            "weight": torch.from_numpy(np.stack([lab.weight for lab in got.labels])),
        }
        for seed in (int(s) for s in args.seeds.split(",")):
            model = load_checkpoint(base)
            model_cfg, meta, _state = read_checkpoint(base, "--ckpt")
            t1 = time.process_time()
            finetune_layout(model, x, targets, FinetuneConfig(steps=args.steps, seed=seed))
            train_s = time.process_time() - t1
            ckpt = args.out / f"h{text}_s{seed}.safetensors"
            write_checkpoint(ckpt, model_cfg, model.state_dict(), {**meta, "input_height": h})
            scores = evaluate_layout(ckpt, args.scene, height=h)
            entry[f"seed{seed}"] = {
                "finetune_cpu_s": round(train_s, 2),
                "loss_after": round(weighted_loss(model, x, targets)["loss"], 5),
                **{k: round(float(scores[k]), 5) for k in KEYS},
            }
        print(json.dumps({text: entry}), flush=True)


if __name__ == "__main__":
    main()
