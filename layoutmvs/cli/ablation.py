"""``layoutmvs ablation-table RUNS_DIR``: the markdown table of a sweep's runs, mean +- std per row."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ablation-table",
        help="tabulate a training sweep's runs (e.g. outputs/ablation): mean +- std per row (markdown)",
        description="Read every run folder under RUNS_DIR (a folder with .hydra/config.yaml; `layoutmvs train -m "
        "sweep=ablation` writes <experiment>/seed_<seed>/): its switches, its last validation metrics from "
        "csv/version_*/metrics.csv and, if present, the benchmark means of bench/metrics.json. Group by row "
        "(task_name) and print a markdown table of mean +- std (sample std over seeds) per row. Reads YAML, CSV "
        "and JSON only (no checkpoint is opened).",
    )
    p.add_argument("runs_dir", metavar="RUNS_DIR", help="the sweep's folder, e.g. outputs/ablation")
    p.add_argument("--out", default=None, metavar="FILE.md", help="also write the table to this file")
    p.add_argument("--json", default=None, metavar="FILE", help="write every value (per run and per row) as JSON")
    p.add_argument("--rows", default=None, metavar="A,B,...", help="rows (task names) to show, in this order")
    p.add_argument("--bench-method", default="learned", help="method of bench/metrics.json (default: learned)")
    p.add_argument(
        "--bench-dir", default="bench", help="run subfolder with the benchmark's metrics.json (default: bench)"
    )
    p.add_argument(
        "--update", default=None, metavar="FILE.md",
        help="replace the table between the lines <!-- ablation-table:NAME --> and <!-- /ablation-table:NAME --> "
        "of this file (e.g. README.md; the rest is left unchanged); needs --block",
    )  # fmt: skip
    p.add_argument("--block", default=None, metavar="NAME", help="the block of --update to replace")
    p.add_argument(
        "--val", choices=("last", "best"), default="last",
        help="each run's validation row: the last (the weights of last.ckpt; default) or the best by the run's "
        "checkpoint monitor (the weights of best-*.ckpt)",
    )  # fmt: skip
    p.add_argument("--digits", type=int, default=3, help="decimals (default 3)")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from layoutmvs.bench.ablation import ablation_table, format_table, replace_block, write_text_atomic

    rows = None if args.rows is None else [r.strip() for r in args.rows.split(",") if r.strip()]
    if rows is not None and not rows:
        raise ValueError("--rows: name at least one row")
    if not 0 <= int(args.digits) <= 6:
        raise ValueError(f"--digits: expected 0-6, got {args.digits}")
    if (args.update is None) != (args.block is None):
        raise ValueError("--update and --block go together (the file and the name of its block)")
    update_text = None
    if args.update is not None:
        try:
            with Path(args.update).open(encoding="utf-8", newline="") as f:  # keep the file's line ends
                update_text = f.read()
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"--update: cannot read {args.update!r} ({exc.__class__.__name__})") from None
        replace_block(update_text, args.block, "", source=args.update)  # check the markers before any work
    result = ablation_table(
        args.runs_dir, rows=rows, bench_method=args.bench_method, bench_dir=args.bench_dir, val=args.val
    )
    table = format_table(result, int(args.digits))
    if args.out is not None:
        write_text_atomic(args.out, table)
    if update_text is not None:
        write_text_atomic(args.update, replace_block(update_text, args.block, table, source=args.update))
    if args.json is not None:
        write_text_atomic(args.json, json.dumps(result, indent=2, allow_nan=False) + "\n")
    if result["skipped"]:
        shown = ", ".join(result["skipped"][:5]) + (" ..." if len(result["skipped"]) > 5 else "")
        print(f"layoutmvs ablation-table: skipped {len(result['skipped'])} run(s) without validation metrics: {shown}",
              file=sys.stderr)  # fmt: skip
    sys.stdout.write(table)
    return 0
