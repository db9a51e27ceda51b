"""The batch's aggregate, ``DIR/batch.json`` and ``DIR/table.md``: a function of the plan and the scene folders.

Every job rebuilds both after its scene (and the command before and after the launch) under an exclusive
lock (``DIR/.batch/aggregate.lock``, ``fcntl.flock``), from the plan and each ``DIR/<name>/batch_entry.json``,
and writes them through a temporary file and a rename, so parallel jobs never interleave their writes and
a reader sees the old or the new file, never a part. A writer killed while it held the lock leaves at most
a temporary file, which the next writer removes (a temporary file present while the lock is held is
nobody's). ``status`` per scene: ``done``, ``failed`` (recorded, retried with ``--retry-failed``),
``stale`` (a folder written with other settings or inputs, redone by the next run) or ``pending``.
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import json
import os
import statistics
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from layoutmvs.eval.markdown import md_cell, md_row
from layoutmvs.io.lock import is_locked, lock_path
from layoutmvs.io.outdir import check_output_file, json_written_by, write_output_file

from .plan import AGGREGATE, BATCH_FOLDER, TABLE, WRITTEN_BY, read_entry, read_plan

__all__ = [
    "METRICS",
    "aggregate_lock",
    "batch_running",
    "build_aggregate",
    "check_aggregate_files",
    "damaged_aggregate",
    "in_progress",
    "left_by_killed_jobs",
    "render_table",
    "repair_note",
    "update_aggregate",
]

#: The per-view metrics aggregated (``layoutmvs evaluate``'s names), with their table headings.
METRICS = (
    ("depth_rmse", "Depth RMSE (m)"),
    ("scale_error", "Scale error (m)"),
    ("coherency", "Coherency (m)"),
    ("iou_2d", "2D IoU"),
    ("iou_3d", "3D IoU"),
)
_TABLE_MARK = "<!-- written by layoutmvs batch"


@contextlib.contextmanager
def aggregate_lock(out: str | os.PathLike[str], name: str = "aggregate.lock", block: bool = True) -> Iterator[None]:
    """An exclusive ``flock`` on ``DIR/.batch/<name>`` for the block.

    Raises:
        BlockingIOError: ``block=False`` and another process holds it.
    """
    folder = Path(out) / BATCH_FOLDER
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder / name, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if block else fcntl.LOCK_NB))
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _stats(values: Sequence[float]) -> tuple[float | None, float | None]:
    vals = [float(v) for v in values if isinstance(v, int | float) and not isinstance(v, bool)]
    if not vals:
        return None, None
    return statistics.fmean(vals), statistics.median(vals)


def _metrics_of(entries: Sequence[Mapping[str, Any]], stage: str) -> dict[str, Any] | None:
    per_view: dict[str, list[float]] = {k: [] for k, _ in METRICS}
    views = 0
    for e in entries:
        m = (e.get("metrics") or {}).get(stage)
        if not m:
            continue
        views += int(m.get("count", 0))
        for k, _ in METRICS:
            per_view[k] += [v for v in m.get("per_view", {}).get(k, []) if v is not None]
    if not views:
        return None
    mean, median = {}, {}
    for k, _ in METRICS:
        mean[k], median[k] = _stats(per_view[k])
    return {"panoramas": views, "mean": mean, "median": median}


def in_progress(out: str | os.PathLike[str], names: Sequence[str]) -> list[str]:
    """The scenes being written: a staging folder (``DIR/.<name>.tmp-*``) whose output lock a live job holds
    (:mod:`layoutmvs.io.lock`; a job writes its scene through ``staged_output``, which holds it)."""
    out = Path(out)
    return [n for n in names if any(out.glob(f".{glob.escape(n)}.tmp-*")) and is_locked(lock_path(out / n))]


def left_by_killed_jobs(out: str | os.PathLike[str], names: Sequence[str]) -> list[str]:
    """The scenes whose staging folder exists while no process holds their lock: left by a killed job (the next
    run of the batch removes them and redoes the scene)."""
    out = Path(out)
    return [n for n in names if any(out.glob(f".{glob.escape(n)}.tmp-*")) and not is_locked(lock_path(out / n))]


def batch_running(out: str | os.PathLike[str]) -> bool:
    """Whether a ``layoutmvs batch`` holds ``DIR/.batch/run.lock`` now (read only: the lock is never created)."""
    return is_locked(Path(out) / BATCH_FOLDER / "run.lock")


def build_aggregate(out: str | os.PathLike[str], plan: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``batch.json``'s content, from the plan and the scene folders (see the module docstring)."""
    out = Path(out)
    plan = read_plan(out) if plan is None else plan
    rows: list[dict[str, Any]] = []
    done: list[dict[str, Any]] = []
    counts = {"scenes": len(plan["scenes"]), "done": 0, "failed": 0, "stale": 0, "pending": 0}
    panos = {"reconstructed": 0, "failed": 0}
    seconds: dict[str, float] = {}
    peak = None
    for s in plan["scenes"]:
        entry = read_entry(out / s["name"])
        row: dict[str, Any] = {"name": s["name"], "path": s["path"]}
        if entry is None:
            row["status"] = "pending"
        elif entry.get("key") != s["key"]:
            row["status"] = "stale"
        else:
            row["status"] = entry.get("status", "failed")
            for k in ("panoramas", "panoramas_failed", "error", "error_kind", "timings", "peak_rss_mb"):
                if k in entry:
                    row[k] = entry[k]
            metrics = entry.get("metrics") or {}
            if metrics:
                row["metrics"] = {
                    stage: {k: v for k, v in m.items() if k in ("count", "mean", "median", "rooms")}
                    for stage, m in metrics.items()
                }
            if row["status"] == "done":
                done.append(entry)
                panos["reconstructed"] += int(entry.get("panoramas", 0))
                panos["failed"] += len(entry.get("panoramas_failed", []))
                for k, v in (entry.get("timings") or {}).items():
                    seconds[k] = round(seconds.get(k, 0.0) + float(v), 4)
                if isinstance(entry.get("peak_rss_mb"), int | float):
                    peak = max(peak or 0.0, float(entry["peak_rss_mb"]))
        counts[row["status"]] = counts.get(row["status"], 0) + 1
        rows.append(row)
    metrics = {}
    for stage in ("reconstruction", "fused"):
        m = _metrics_of(done, stage)
        if m is not None:
            metrics[stage] = m
    rooms = [
        r["iou_2d"]
        for e in done
        for r in ((e.get("metrics") or {}).get("fused") or {}).get("rooms", [])
        if isinstance(r.get("iou_2d"), int | float)
    ]
    if rooms:
        metrics["fused_rooms"] = {"rooms": len(rooms), "mean_iou_2d": statistics.fmean(rooms)}
    total = seconds.get("total_s")
    return {
        "written_by": WRITTEN_BY,
        "version": 1,
        "settings": plan.get("settings"),
        "settings_hash": plan.get("settings_hash"),
        "counts": counts,
        "panoramas": panos,
        "metrics": metrics,
        "seconds": seconds,
        "views_per_second_per_worker": round(panos["reconstructed"] / total, 4) if total else None,
        "peak_rss_mb": peak,
        "scenes": rows,
    }


def _fmt(x: Any) -> str:
    return "-" if not isinstance(x, int | float) or isinstance(x, bool) else f"{x:.3f}"


def render_table(agg: Mapping[str, Any]) -> str:
    """``table.md``: counts, then the paper's metrics (mean and median over the panoramas of the done scenes)."""

    c, p = agg["counts"], agg["panoramas"]
    lines = [
        f"{_TABLE_MARK}; batch.json beside it holds every scene's figures -->",
        "",
        f"# Batch of {c['scenes']} scene(s)",
        "",
        f"{c['scenes']} scene(s): {c['done']} done, {c['failed']} failed, {c['stale']} stale, "
        f"{c['pending']} pending; {p['reconstructed']} panorama(s) reconstructed, {p['failed']} failed.",
        "",
    ]
    metrics = agg.get("metrics") or {}
    if any(s in metrics for s in ("reconstruction", "fused")):
        lines.append(md_row(["", "statistic", "panoramas", *[h for _, h in METRICS]]))
        lines.append("| " + " | ".join(["---"] * (3 + len(METRICS))) + " |")
        for stage, label in (("reconstruction", "per view"), ("fused", "fused")):
            m = metrics.get(stage)
            if m is None:
                continue
            for stat in ("mean", "median"):
                lines.append(md_row([label, stat, m["panoramas"], *[_fmt(m[stat][k]) for k, _ in METRICS]]))
        lines += [
            "",
            "Lower is better for the errors in metres (depth RMSE, scale error: |predicted - true camera height|, "
            "coherency between views), higher for the IoUs (floor polygon / room prism against the true room); "
            'over every evaluated panorama of the done scenes (docs/design.md, "Metrics").',
        ]
        if "fused_rooms" in metrics:
            fr = metrics["fused_rooms"]
            lines += ["", f"Fused rooms: {fr['rooms']} true room(s), mean 2D IoU {_fmt(fr['mean_iou_2d'])}."]
    else:
        lines.append("No metrics (run with --evaluate on scenes with their true rooms).")
    failed = [r for r in agg["scenes"] if r["status"] == "failed"]
    if failed:
        lines += ["", "## Failed scenes", ""]
        lines += [f"- {md_cell(r['name'], code=True)}: {md_cell(r.get('error', '?'))}" for r in failed]
    return "\n".join(lines) + "\n"


def _head(path: Path, n: int) -> bytes | None:
    """The first ``n`` bytes of the plain file ``path`` (``None``: absent, a link or unreadable)."""
    try:
        if path.is_symlink() or not path.is_file():
            return None
        with open(path, "rb") as f:
            return f.read(n)
    except OSError:
        return None


def _table_owned(path: Path) -> bool:
    return _head(path, len(_TABLE_MARK)) == _TABLE_MARK.encode()


#: How ``batch.json`` begins (``json.dumps(..., indent=2, sort_keys=True)``: "counts" is the first key).
_AGGREGATE_HEAD = b'{\n  "counts": {'


def damaged_aggregate(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` (``batch.json`` or ``table.md``) is a damaged copy of ours, or ``None`` (ours and whole,
    absent, or not ours at all).

    Both are rebuilt from the plan and the scenes' entries, so a damaged one is replaced, never trusted: an
    empty file, or one that begins as ours (or with a part of our first line) but is not whole -- for
    ``batch.json``, not a JSON document. A file that begins otherwise (someone's notes, JSON of another
    writer) is not ours, and stays refused.
    """
    path = Path(path)
    head = _AGGREGATE_HEAD if path.name == AGGREGATE else _TABLE_MARK.encode()
    raw = _head(path, len(head))
    if raw is None or (not head.startswith(raw) and not raw.startswith(head)):
        return None
    if not raw:
        return "empty"
    if path.name == TABLE:
        return None if raw == head else "truncated"
    try:
        json.loads(path.read_bytes())
    except (OSError, RecursionError):
        return None
    except ValueError:  # JSONDecodeError, UnicodeDecodeError
        return "truncated or damaged (not valid JSON)"
    return None  # whole JSON: ours (its written_by) or not, as it says


def _aggregate_owned(path: Path) -> bool:
    return json_written_by(path, WRITTEN_BY) or damaged_aggregate(path) is not None


def repair_note(out: str | os.PathLike[str]) -> list[str]:
    """One line per damaged aggregate file of ``out`` (``batch.json``, ``table.md``), naming what is wrong."""
    notes = []
    for name in (AGGREGATE, TABLE):
        why = damaged_aggregate(Path(out) / name)
        if why is not None:
            notes.append(f"{str(Path(out) / name)!r} was {why}")
    return notes


def _remove_leftovers(out: Path) -> None:
    """Temporary files of the aggregate left by a killed writer (none is being written: we hold the lock)."""
    for name in (AGGREGATE, TABLE):
        for tmp in out.glob(f".{name}.tmp-*"):
            if tmp.is_file() and not tmp.is_symlink():
                tmp.unlink(missing_ok=True)


_AGGREGATE_KIND = 'batch aggregate (JSON with "written_by": "layoutmvs batch")'


def _table_or_damaged(path: Path) -> bool:
    return _table_owned(path) or damaged_aggregate(path) is not None


def check_aggregate_files(out: str | os.PathLike[str]) -> None:
    """Raise (one line) when ``batch.json`` or ``table.md`` is in the way and not ours (whole or damaged): the
    command's check before it writes anything."""

    out = Path(out)
    check_output_file(out / AGGREGATE, True, _aggregate_owned, _AGGREGATE_KIND, [], "batch.json")
    check_output_file(out / TABLE, True, _table_or_damaged, "batch table", [], "table.md")


def update_aggregate(out: str | os.PathLike[str], plan: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Rebuild ``batch.json`` and ``table.md`` under the aggregate lock; returns the aggregate."""
    out = Path(out)
    with aggregate_lock(out):
        _remove_leftovers(out)
        notes = repair_note(out)
        agg = build_aggregate(out, plan)
        body = json.dumps(agg, indent=2, sort_keys=True, allow_nan=False) + "\n"
        write_output_file(
            out / AGGREGATE,
            body,
            overwrite=True,
            owned=_aggregate_owned,
            kind=_AGGREGATE_KIND,
            what="batch.json",
        )
        write_output_file(
            out / TABLE,
            render_table(agg),
            overwrite=True,
            owned=_table_or_damaged,
            kind="batch table",
            what="table.md",
        )
    if notes:  # said, on one line, once the rebuilt files are in place
        text = " and ".join(notes)
        print(f"layoutmvs batch: {text}; rebuilt from the scene folders' entries", file=sys.stderr, flush=True)
    return agg
