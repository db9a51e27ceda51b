"""``layoutmvs adapt``: self-train the layout network on your own tour (no labels), after 360-MLC."""

from __future__ import annotations

import argparse
import sys
import textwrap

from layoutmvs.cli.options import (
    add_device_option,
    add_method_options,
    add_output_options,
    device_from_args,
    emit,
    seed_type,
)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "adapt",
        help="self-train the layout network on your own scene folders (no labels) -> a layout checkpoint",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "For every SCENE_DIR: predict each panorama's 2D layout with the layout network (--ckpt, default the "
            "shipped one), make it metric with the photometric MVS, fuse the views per room, and draw the fused "
            "room back into every view as its pseudo-label, each image column weighted by how well the views' "
            "metric layouts agree there. Then fine-tune the network --steps steps on those views and write CKPT "
            "(.safetensors, the format of export-checkpoint) and CKPT's report <name>.adapt.json. Use it with "
            "`layoutmvs reconstruct --layout-ckpt CKPT` (or evaluate-layout --checkpoint CKPT). The same inputs "
            "and --seed give the same weights.",
            width=100,
        ),
    )
    p.add_argument("scene_dirs", nargs="+", metavar="SCENE_DIR", help="scene folders of your tour")
    p.add_argument("--out", required=True, metavar="CKPT", help="the adapted checkpoint to write (.safetensors)")
    p.add_argument("--steps", type=int, default=200, help="fine-tuning steps (default 200)")
    p.add_argument("--seed", type=seed_type, default=0, help="random seed, 0 <= SEED < 2**32 (default 0)")
    p.add_argument("--ckpt", default=None, metavar="BASE", help="the layout checkpoint to adapt (default: shipped)")
    p.add_argument(
        "--height", type=int, default=None, help="network input height, a multiple of 32 (default: the checkpoint's)"
    )
    p.add_argument("--lr", type=float, default=3e-4, help="AdamW learning rate (default 3e-4)")
    p.add_argument("--batch-size", type=int, default=4, help="panoramas per step (default 4)")
    p.add_argument(
        "--anchor-weight",
        type=float,
        default=0.5,
        help="weight of the pull towards the network's outputs before fine-tuning (default 0.5; 0 = off)",
    )
    p.add_argument(
        "--frozen-blocks",
        type=int,
        default=0,
        metavar="N",
        help="hold the encoder's first N blocks fixed (1: the stem, 2: and its first stage, ... up to 5): fewer "
        "gradients, about 1.3x faster steps at 2, a little less gain (docs/benchmarks.md); default 0",
    )
    p.add_argument(
        "--tau", type=float, default=None, help="spread (rad) at which a column's weight is 1/e (default 0.05)"
    )
    p.add_argument("--sources", type=int, default=3, metavar="K", help="source views per panorama (default 3)")
    p.add_argument(
        "--rounds",
        type=int,
        default=1,
        help="label -> fine-tune rounds at most, each relabelling with the last round's network (default 1)",
    )
    p.add_argument(
        "--min-gain",
        type=float,
        default=0.005,
        help="stop when a round's labels agree less than this much more than the last round's (default 0.005)",
    )
    add_method_options(p, "-o height=256 (options of the photometric method)")
    p.add_argument(
        "--overwrite", action="store_true", help="replace CKPT (and its report) only when `layoutmvs adapt` wrote them"
    )
    add_device_option(p, "the reconstruction and the fine-tuning")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    add_output_options(p, quiet=False)
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, torch, tqdm until it is needed
    from layoutmvs.fusion.pseudo_label import DEFAULT_TAU
    from layoutmvs.pipeline.adapt import AdaptConfig, adapt_layout, report_path

    def log(line: str) -> None:
        if not args.quiet:
            print(f"layoutmvs adapt: {line}", file=sys.stderr)

    config = AdaptConfig(
        steps=args.steps,
        seed=args.seed,
        ckpt=args.ckpt,
        height=args.height,
        lr=args.lr,
        batch_size=args.batch_size,
        anchor_weight=args.anchor_weight,
        frozen_blocks=args.frozen_blocks,
        tau=DEFAULT_TAU if args.tau is None else args.tau,
        sources=args.sources,
        overwrite=args.overwrite,
        options=dict(args.option),
        rounds=args.rounds,
        min_gain=args.min_gain,
        device=device_from_args(args),
    )
    report = adapt_layout(args.scene_dirs, args.out, config, log=log)
    summary = {
        "checkpoint": report.checkpoint,
        "report": str(report_path(args.out)),
        "views": len(report.views),
        "loss_before": round(report.loss_before.loss, 5),
        "loss_after": round(report.loss_after.loss, 5),
        "seconds": report.timings["total_s"],
        "rounds": len(report.rounds),
        "stopped": report.stopped,
    }
    line = (
        f"wrote {summary['checkpoint']} (adapted on {summary['views']} view(s), pseudo-label loss "
        f"{summary['loss_before']} -> {summary['loss_after']}, {summary['seconds']:.0f} s); "
        f"its report: {summary['report']}"
    )
    emit(args, [line], summary)
    return 0
