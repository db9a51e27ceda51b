"""``layoutmvs export-checkpoint`` and ``layoutmvs convert-checkpoint``: write inference checkpoints.

Both write the safetensors format of :mod:`layoutmvs.systems.checkpoint` (weights, and the model
config and provenance as JSON in the header; loading it runs no code).
"""

from __future__ import annotations

import argparse
import sys

from layoutmvs.cli.options import key_value


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export-checkpoint",
        help="export the inference checkpoint (.safetensors) of a `layoutmvs train` run",
        description="Write OUT (.safetensors, atomically): the weights of RUN_CKPT (a Lightning .ckpt of your own "
        "`layoutmvs train` run, read with torch.load(weights_only=True)) and the run's model config "
        "(without optimizer and scheduler) and --meta as JSON in the header.",
    )
    p.add_argument("run_ckpt", metavar="RUN_CKPT", help="the run's checkpoint, e.g. <run>/checkpoints/last.ckpt")
    p.add_argument("out", metavar="OUT", help="the .safetensors file to write")
    p.add_argument(
        "--config", default=None, metavar="CONFIG.yaml", help="the run's config (default <run>/.hydra/config.yaml)"
    )
    p.add_argument(
        "--meta",
        action="extend",
        nargs="+",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help="provenance stored in the header, e.g. --meta input_height=128 recipe='...' (values parsed as JSON)",
    )
    p.set_defaults(func=_export)

    c = sub.add_parser(
        "convert-checkpoint",
        help="convert an old pickle checkpoint (.pt) to the safetensors format (files you trust only)",
        description="Read OLD, a layoutmvs-checkpoint-v1 .pt file of torch.save, with torch.load(weights_only=True) "
        "(it unpickles: use it only on files you trust), check its config's _target_ entries against the "
        "allowlist and its weights against the model, and write NEW (.safetensors, atomically).",
    )
    c.add_argument("old", metavar="OLD", help="the old .pt checkpoint")
    c.add_argument("new", metavar="NEW", help="the .safetensors file to write")
    c.set_defaults(func=_convert)


def _export(args: argparse.Namespace) -> int:
    from layoutmvs.systems.checkpoint import export_checkpoint

    out = export_checkpoint(args.run_ckpt, args.out, config=args.config, meta=dict(args.meta))
    print(f"wrote {out}")
    return 0


def _convert(args: argparse.Namespace) -> int:
    from layoutmvs.systems.checkpoint import convert_checkpoint

    print(
        f"layoutmvs convert-checkpoint: warning: {args.old!r} is a pickle file, read with "
        "torch.load(weights_only=True); use this only on files you trust",
        file=sys.stderr,
    )
    out = convert_checkpoint(args.old, args.new)
    print(f"wrote {out}")
    return 0
