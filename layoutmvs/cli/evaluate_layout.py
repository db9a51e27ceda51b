"""``layoutmvs evaluate-layout``: 2D / 3D IoU, corner error and monocular scale errors of a layout checkpoint."""

from __future__ import annotations

import argparse
import json

from layoutmvs.cli.options import seed_type


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "evaluate-layout",
        help="evaluate a 2D layout checkpoint on scene folders (JSON)",
        description="Run the layout network on every panorama of DATA, post-process, and print the mean and "
        "median 2D / 3D IoU (with the true camera height), corner error, and the scale errors of the "
        "fixed-1.6 m and scale-prediction (SP) baselines as one JSON object.",
    )
    p.add_argument("data", help="a scene folder or a folder of scene folders")
    p.add_argument("--checkpoint", default=None, help="exported checkpoint (default: the shipped one)")
    p.add_argument("--height", type=int, default=128, help="network input height (width 2H)")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--postprocess", choices=["manhattan", "general"], default=None)
    p.add_argument("--seed", type=seed_type, default=0)
    p.add_argument("--oracle", action="store_true", help="use the true targets instead of the network's outputs")
    p.add_argument("--tta", action="store_true", help="test-time augmentation: mirror + 3 yaw shifts, averaged")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of torch, tqdm until it is needed
    from layoutmvs.eval.layout_eval import evaluate_layout

    result = evaluate_layout(
        args.checkpoint, args.data, args.height, args.batch_size, args.postprocess, args.seed, args.oracle, args.tta
    )
    print(json.dumps(result, indent=2))
    return 0
