"""``layoutmvs export-checkpoint`` and ``layoutmvs convert-checkpoint``: write inference checkpoints.

Both write the safetensors format of :mod:`layoutmvs.systems.checkpoint` (weights, and the model
config and provenance as JSON in the header; loading it runs no code), through
:func:`layoutmvs.io.outdir.write_output_file`: the output is never an input (the run checkpoint,
its config, the old file), an existing file is replaced only with ``--overwrite`` and only when it is
a valid layoutmvs checkpoint (``read_checkpoint`` accepts it), never a folder, link or special file.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from layoutmvs.cli.options import key_value


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "export-checkpoint",
        help="export the inference checkpoint (.safetensors) of a `layoutmvs train` run",
        description="Write OUT (.safetensors, atomically): the weights of RUN_CKPT (a Lightning .ckpt of your own "
        "`layoutmvs train` run, read with torch.load(weights_only=True)) and the run's model config "
        "(without optimizer and scheduler) and --meta as JSON in the header.",
    )
    p.add_argument("run_ckpt", metavar="RUN_CKPT", help="the run's checkpoint, e.g. <run>/checkpoints/last.ckpt")
    p.add_argument("out", metavar="OUT", help="the .safetensors file to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUT (only a layoutmvs checkpoint)")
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
    c.add_argument("--overwrite", action="store_true", help="replace an existing NEW (only a layoutmvs checkpoint)")
    c.set_defaults(func=_convert)


_KIND = "checkpoint (layoutmvs-checkpoint-v2 .safetensors)"


def _is_checkpoint(path: Path) -> bool:
    """A valid layoutmvs checkpoint (what ``--overwrite`` may replace)."""
    # lazy: keeps this module free of PIL, matplotlib, pytorch_lightning, scipy, torch, tqdm until it is needed
    from layoutmvs.systems.checkpoint import read_checkpoint

    try:
        read_checkpoint(path, "OUT")
    except Exception:  # any reason it does not read: not ours
        return False
    return True


def _check(out: str, overwrite: bool, inputs: list[Path], what: str) -> None:
    """Whether ``out`` may be written (before the work)."""
    # lazy: keeps this module free of PIL, matplotlib, pytorch_lightning, scipy, torch, tqdm until it is needed
    from layoutmvs.io.outdir import check_output_file

    if Path(out).suffix != ".safetensors":
        raise ValueError(f"{what} {out!r}: expected a file name ending in .safetensors")
    check_output_file(out, overwrite, _is_checkpoint, _KIND, inputs, what)


def _write(out: str, writer: Callable[[Path], object], overwrite: bool, inputs: list[Path], what: str) -> Path:
    """``writer(tmp)`` writes a temporary file beside ``out`` that is renamed to it (checked again first)."""
    # lazy: keeps this module free of PIL, matplotlib, pytorch_lightning, scipy, torch, tqdm until it is needed
    from layoutmvs.io.outdir import write_output_file

    return write_output_file(
        out, writer, overwrite=overwrite, owned=_is_checkpoint, kind=_KIND, inputs=inputs, what=what,
        suffix=".safetensors",
    )  # fmt: skip


def _export(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, matplotlib, pytorch_lightning, scipy, torch, tqdm until it is needed
    from layoutmvs.systems.checkpoint import export_checkpoint

    ckpt = Path(args.run_ckpt)
    config = Path(args.config) if args.config is not None else ckpt.resolve().parent.parent / ".hydra" / "config.yaml"
    _check(args.out, args.overwrite, [ckpt, config], "OUT")
    out = _write(
        args.out,
        lambda tmp: export_checkpoint(args.run_ckpt, tmp, config=args.config, meta=dict(args.meta)),
        args.overwrite,
        [ckpt, config],
        "OUT",
    )
    print(f"wrote {out}")
    return 0


def _convert(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of PIL, matplotlib, pytorch_lightning, scipy, torch, tqdm until it is needed
    from layoutmvs.systems.checkpoint import convert_checkpoint

    _check(args.new, args.overwrite, [Path(args.old)], "NEW")
    print(
        f"layoutmvs convert-checkpoint: warning: {args.old!r} is a pickle file, read with "
        "torch.load(weights_only=True); use this only on files you trust",
        file=sys.stderr,
    )
    out = _write(args.new, lambda tmp: convert_checkpoint(args.old, tmp), args.overwrite, [Path(args.old)], "NEW")
    print(f"wrote {out}")
    return 0
