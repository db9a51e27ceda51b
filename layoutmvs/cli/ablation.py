"""``layoutmvs ablation-table RUNS_DIR``: the markdown table of a sweep's runs, mean +- std per row."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from layoutmvs.bench.ablation import (
    WRITTEN_BY,
    ablation_table,
    find_runs,
    format_table,
    is_ablation_table,
    replace_block,
)
from layoutmvs.io.outdir import (
    OutputFolderError,
    check_output_file,
    json_written_by,
    read_user_file,
    update_file,
    write_output_file,
)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "ablation-table",
        help="tabulate a training sweep's runs (e.g. outputs/ablation): mean +- std per row (markdown)",
        description="Read every run folder under RUNS_DIR (a folder with .hydra/config.yaml; `layoutmvs train -m "
        "sweep=ablation` writes <experiment>/seed_<seed>/): its switches, its last validation metrics from "
        "csv/version_*/metrics.csv and, if present, the benchmark means of bench/metrics.json. Group by row "
        "(task_name) and print a markdown table of mean +- std (sample std over seeds) per row. Reads YAML, CSV "
        "and JSON only (no checkpoint is opened). --out / --json are never inside a run folder (those are the "
        "inputs) and replace an existing file only with --overwrite and only a table / JSON that ablation-table "
        "wrote; --update edits only the named block of an existing plain file, atomically.",
    )
    p.add_argument("runs_dir", metavar="RUNS_DIR", help="the sweep's folder, e.g. outputs/ablation")
    p.add_argument("--out", default=None, metavar="FILE.md", help="also write the table to this file")
    p.add_argument("--json", default=None, metavar="FILE", help="write every value (per run and per row) as JSON")
    p.add_argument(
        "--overwrite", action="store_true",
        help="replace an existing --out / --json (only a table / JSON that ablation-table wrote)",
    )  # fmt: skip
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


_KIND_MD = "ablation table (markdown written by ablation-table)"
_KIND_JSON = 'ablation-table JSON (with "written_by": "layoutmvs ablation-table")'


def _json_owned(path: Path) -> bool:

    return json_written_by(path, WRITTEN_BY)


def _distinct(args: argparse.Namespace) -> None:
    """--out, --json and --update name three different files."""
    seen: dict[Path, str] = {}
    for option, value in (("--out", args.out), ("--json", args.json), ("--update", args.update)):
        if value is None:
            continue
        key = Path(value).resolve()
        if key in seen:
            raise ValueError(f"{option} {value!r}: the same file as {seen[key]}; name another file")
        seen[key] = option


def _run(args: argparse.Namespace) -> int:

    rows = None if args.rows is None else [r.strip() for r in args.rows.split(",") if r.strip()]
    if rows is not None and not rows:
        raise ValueError("--rows: name at least one row")
    if not 0 <= int(args.digits) <= 6:
        raise ValueError(f"--digits: expected 0-6, got {args.digits}")
    if (args.update is None) != (args.block is None):
        raise ValueError("--update and --block go together (the file and the name of its block)")
    _distinct(args)
    inputs = find_runs(args.runs_dir)  # the run folders: nothing is written inside one
    if args.out is not None:
        check_output_file(args.out, args.overwrite, is_ablation_table, _KIND_MD, inputs, "--out")
    if args.json is not None:
        check_output_file(args.json, args.overwrite, _json_owned, _KIND_JSON, inputs, "--json")
    update_raw = update_text = None
    if args.update is not None:
        try:
            update_raw = read_user_file(args.update, inputs, "--update")
            update_text = update_raw.decode("utf-8")  # as bytes: the file's line ends are kept
        except OutputFolderError:
            raise
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"--update: cannot read {args.update!r} ({exc.__class__.__name__})") from None
        replace_block(update_text, args.block, "", source=args.update)  # check the markers before any work
    result = ablation_table(
        args.runs_dir, rows=rows, bench_method=args.bench_method, bench_dir=args.bench_dir, val=args.val
    )
    table = format_table(result, int(args.digits))
    new_doc = None if update_text is None else replace_block(update_text, args.block, table, source=args.update)
    if args.out is not None:
        write_output_file(
            args.out, table, overwrite=args.overwrite, owned=is_ablation_table, kind=_KIND_MD, inputs=inputs
        )
    if new_doc is not None:
        assert update_raw is not None  # read with update_text
        update_file(args.update, update_raw, new_doc.encode("utf-8"), inputs, "--update")
    if args.json is not None:
        text = json.dumps({"written_by": WRITTEN_BY, **result}, indent=2, allow_nan=False) + "\n"
        write_output_file(
            args.json, text, overwrite=args.overwrite, owned=_json_owned, kind=_KIND_JSON, inputs=inputs, what="--json"
        )
    if result["skipped"]:
        shown = ", ".join(result["skipped"][:5]) + (" ..." if len(result["skipped"]) > 5 else "")
        print(f"layoutmvs ablation-table: skipped {len(result['skipped'])} run(s) without validation metrics: {shown}",
              file=sys.stderr)  # fmt: skip
    sys.stdout.write(table)
    return 0
