"""``layoutmvs batch``: many scene folders reconstructed (fused, evaluated, reported) through Hydra's launchers."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import TYPE_CHECKING

from layoutmvs.cli.options import add_output_options, emit, key_value

if TYPE_CHECKING:
    from layoutmvs.batch.plan import BatchSettings


def _launcher_option(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. partition=cpu), got {text!r}")
    return key.strip(), value


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.batch.runner import LAUNCHERS
    from layoutmvs.methods.registry import available_methods

    from .reconstruct import add_reconstruction_arguments

    methods = available_methods()
    p = sub.add_parser(
        "batch",
        help="reconstruct many scene folders into DIR/<scene>/ (serial, joblib or SLURM), resumable, aggregated",
        description="Reconstruct every SCENE_DIR (arguments, globs, or the lines of --list FILE) into "
        "DIR/<scene folder name>/ (reconstruction/; with --fuse fused/, --evaluate metrics.json, --report report/), "
        "one Hydra job per scene through a launcher: basic (serial), joblib (--jobs N), submitit_local, "
        "submitit_slurm (-L partition=... -L timeout_min=... -L mem_gb=...). A scene whose folder is complete "
        "with the same inputs and settings is skipped; a failed one is recorded in its folder and batch.json and "
        "retried only with --retry-failed. DIR/batch.json and DIR/table.md are rebuilt as scenes finish. "
        "`layoutmvs batch --status DIR` prints the progress.",
    )
    p.add_argument("scene_dirs", metavar="SCENE_DIR", nargs="*", help="scene folders or glob patterns")
    p.add_argument("--list", dest="list_file", default=None, metavar="FILE", help="a file of scene folders, one a line")
    p.add_argument("--out", default=None, metavar="DIR", help="the batch's output folder")
    p.add_argument("--status", default=None, metavar="DIR", help="print the progress of the batch in DIR and stop")
    p.add_argument("--launcher", choices=list(LAUNCHERS), default="basic", help="Hydra launcher (default basic)")
    p.add_argument("--jobs", type=int, default=None, help="parallel jobs (joblib: n_jobs; submitit_slurm: array)")
    p.add_argument(
        "-L",
        "--launcher-option",
        action="append",
        type=_launcher_option,
        default=[],
        metavar="KEY=VALUE",
        help="a setting of the launcher (hydra.launcher.KEY=VALUE), e.g. -L partition=cpu -L mem_gb=8",
    )
    p.add_argument("--retry-failed", action="store_true", help="run the scenes that failed before again")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads per job (default 1: outputs then do not depend on the launcher)",
    )
    p.add_argument("--fuse", action="store_true", help="also fuse each reconstruction (fused/)")
    p.add_argument(
        "-F",
        "--fuse-option",
        action="append",
        type=key_value,
        default=[],
        metavar="KEY=VALUE",
        help="a fusion setting (layoutmvs fuse's: tol, angle_tol, min_overlap, room_overlap, mode, ...)",
    )
    p.add_argument("--evaluate", action="store_true", help="also evaluate against the scenes' true rooms")
    p.add_argument("--report", action="store_true", help="also write each scene's HTML report (report/)")
    p.add_argument("--report-max-width", type=int, default=1024, help="widest report picture (default 1024)")
    add_reconstruction_arguments(p, methods, layouts=False)
    add_output_options(p)
    p.set_defaults(func=_run)


def _settings(args: argparse.Namespace) -> BatchSettings:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.batch.plan import BatchSettings

    from .reconstruct import config_from_args

    config = config_from_args(args)
    return BatchSettings(
        config=config,
        fuse=args.fuse,
        fuse_options=dict(args.fuse_option),
        evaluate=args.evaluate,
        report=args.report,
        report_max_width=args.report_max_width,
    )


def _status(args: argparse.Namespace) -> int:
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.batch.aggregate import (
        batch_running,
        build_aggregate,
        in_progress,
        left_by_killed_jobs,
        repair_note,
        update_aggregate,
    )
    from layoutmvs.batch.plan import read_plan

    plan = read_plan(args.status)
    if repair_note(args.status):  # a damaged batch.json / table.md: rebuilt (and said) like a run would
        try:
            update_aggregate(args.status, plan)
        except OSError as exc:
            print(f"layoutmvs batch: {'; '.join(repair_note(args.status))}; not rebuilt: {exc}", file=sys.stderr)
    agg = build_aggregate(args.status, plan)
    names = [s["name"] for s in plan["scenes"]]
    busy, killed = in_progress(args.status, names), left_by_killed_jobs(args.status, names)
    running = batch_running(args.status)
    c = agg["counts"]
    rate = agg["views_per_second_per_worker"]
    now = f"{len(busy)} in progress" if running or busy else "no batch running"
    if killed:
        now += f"; {len(killed)} left half-written by a killed run, redone by the next run"
    line = (
        f"{args.status}: {c['done']} of {c['scenes']} scene(s) done, {c['failed']} failed, {c['stale']} stale, "
        f"{c['pending']} pending ({now}); {agg['panoramas']['reconstructed']} panorama(s)"
        + (f", {rate:.3f} views/s per worker" if rate else "")
    )
    failed = [f"failed: {r['name']}: {r.get('error', '?')}" for r in agg["scenes"] if r["status"] == "failed"]
    data = {"counts": c, "in_progress": busy, "killed": killed, "running": running}
    emit(args, [line, *failed], {**data, **{k: agg[k] for k in ("panoramas", "metrics")}})
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.status is not None:
        if args.scene_dirs or args.out or args.list_file:
            raise ValueError("--status DIR: give no SCENE_DIR, --list or --out with it")
        return _status(args)
    if args.out is None:
        raise ValueError("--out: required (the batch's output folder), or --status DIR")
    # lazy: keeps this module free of kornia, torch, tqdm until it is needed
    from layoutmvs.batch.runner import run_batch

    result = run_batch(
        args.scene_dirs,
        args.out,
        _settings(args),
        list_file=args.list_file,
        launcher=args.launcher,
        jobs=args.jobs,
        launcher_options=args.launcher_option,
        retry_failed=args.retry_failed,
        threads=args.threads,
        quiet=args.quiet,
    )
    code = result.exit_code
    if code != 0:
        print(f"layoutmvs batch: the {args.launcher} launch exited with code {code}", file=sys.stderr)
    c, r = result.counts, result.run
    rate = result.views_per_second
    line = (
        f"{args.out}: {c['done']} of {c['scenes']} scene(s) done, {c['failed']} failed, {c['pending'] + c['stale']} "
        f"left; this run: {r.done} done, {r.failed} failed, {r.skipped} skipped in {result.wall_s:.1f} s"
        + (f" ({rate:.3f} views/s)" if rate else "")
        + "; batch.json and table.md written"
    )
    emit(args, [line], {k: v for k, v in dataclasses.asdict(result).items() if k != "aggregate"})
    if code != 0:
        return code if code in (1, 2) else 1
    return 3 if c["failed"] else 0
