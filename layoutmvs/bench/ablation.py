"""The ablation table of a sweep's run folders (``layoutmvs ablation-table RUNS_DIR``): mean +- std per row.

A **run folder** is any folder under ``RUNS_DIR`` that holds ``.hydra/config.yaml`` (what every
``layoutmvs train`` run writes; ``-m sweep=ablation`` puts them in ``<experiment>/seed_<seed>/``). Of
each run it reads, as plain text only (YAML, CSV, JSON; nothing is unpickled, checkpoints are not
opened):

* ``.hydra/config.yaml``: the row (``task_name``, which every experiment sets to its own name), the
  seed and the switches the table shows (``model.confidence.semantic`` and ``.attention``, ``model.mvs.sweep``,
  ``model.mvs.hypotheses`` with ``D`` and the cascade's ``D_2``, the layout net: none / frozen / e2e; a
  run made before MVLayoutSystem's config nodes holds them as ``model.semantic`` and so on);
* ``csv/version_*/metrics.csv`` (the CSV logger's): the **last** validation row (the weights of
  ``last.ckpt``), or with ``val="best"`` the best one by the run's checkpoint monitor
  (``callbacks.model_checkpoint.monitor`` / ``mode``: the weights of its ``best-*.ckpt``, and of
  ``last.ckpt`` in runs made before ``last.ckpt`` was the latest epoch, see docs/training.md):
  ``val/scale_error``, ``val/element_l1``, ``val/depth_rmse``, the row's epoch and the run's steps;
* optionally ``bench/metrics.json`` (``layoutmvs demo ... --methods learned --ckpt learned=... --out
  RUN/bench``; another subfolder name with ``bench_dir``, e.g. one per benchmark condition): the
  benchmark means ``depth_rmse``, ``scale_error``, ``coherency``, ``iou_2d`` of the method ``learned``.

Runs are grouped by row; each metric gets the mean and the sample standard deviation (``ddof = 1``,
none for a single seed) over the row's runs that have it. A run folder without validation metrics (a
run that failed or is still going) is listed under ``skipped`` and left out.

Every cell of the markdown table is escaped (:func:`markdown_cell`): a task name or a config value
holding ``|``, a newline, ``<!--`` or other markup cannot break the table, hide the rest of a document
or forge a block marker; :func:`replace_block` refuses content holding a marker or an HTML comment.
The files written (``--out``, ``--json``) are recognised as ours by :func:`is_ablation_table` /
:data:`WRITTEN_BY` (only those are replaced with ``--overwrite``).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from layoutmvs.eval.markdown import md_cell

__all__ = [
    "BENCH_METRICS",
    "VAL_METRICS",
    "RunRecord",
    "ablation_table",
    "WRITTEN_BY",
    "find_runs",
    "format_table",
    "is_ablation_table",
    "markdown_cell",
    "read_run",
    "replace_block",
]

#: The ``written_by`` of the ``--json`` file.
WRITTEN_BY = "layoutmvs ablation-table"

#: Validation metrics (key in the table, column of metrics.csv, header).
VAL_METRICS = (
    ("scale_error", "val/scale_error", "val floor (scale) error"),
    ("element_l1", "val/element_l1", "val element L1"),
    ("depth_rmse", "val/depth_rmse", "val depth RMSE"),
)
#: Benchmark metrics (key of the demo's ``results[method]["mean"]``, header).
BENCH_METRICS = (
    ("depth_rmse", "bench depth RMSE"),
    ("scale_error", "bench scale error"),
    ("coherency", "bench coherency"),
    ("iou_2d", "bench 2D IoU"),
)
_VAL_ROWS = ("last", "best")
_SWITCHES = ("c^s", "c^a", "sweep", "hypotheses", "layout net")


@dataclass(frozen=True)
class RunRecord:
    """What one run folder holds (see the module docstring)."""

    folder: Path
    row: str
    seed: int | None
    switches: dict[str, str]
    val: dict[str, float] = field(default_factory=dict)
    bench: dict[str, float] = field(default_factory=dict)
    epochs: int | None = None
    steps: int | None = None
    val_epoch: int | None = None


def find_runs(runs_dir: str | os.PathLike[str]) -> list[Path]:
    """The run folders under ``runs_dir`` (those with ``.hydra/config.yaml``), sorted.

    Raises:
        FileNotFoundError: ``runs_dir`` is not a folder.
        ValueError: it holds no run folder.
    """
    root = Path(runs_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"RUNS_DIR: no folder {str(root)!r}")
    runs = sorted(p.parent.parent for p in root.rglob("config.yaml") if p.parent.name == ".hydra")
    if not runs:
        raise ValueError(f"RUNS_DIR {str(root)!r}: no run folders (none holds .hydra/config.yaml)")
    return runs


def _get(cfg: Any, dotted: str, default: Any = None) -> Any:
    node = cfg
    for key in dotted.split("."):
        if not isinstance(node, dict) or key not in node:
            return default
        node = node[key]
    return node


def _switch(cfg: Any, node: str, key: str, default: Any) -> Any:
    """``model.<node>.<key>``, or ``model.<key>`` in a run made before MVLayoutSystem's config nodes."""
    return _get(cfg, f"model.{node}.{key}", _get(cfg, f"model.{key}", default))


def _switches(cfg: dict[str, Any]) -> dict[str, str]:
    semantic = str(_switch(cfg, "confidence", "semantic", "?"))
    mvs = _get(cfg, "model.mvs", {}) or {}
    mode = str(mvs.get("hypotheses", "range"))  # configs made before the switch: range
    hyp = f"{mode} D={mvs.get('num_hypotheses', '?')}"
    if int(mvs.get("cascade_hypotheses", 0) or 0):
        hyp += f"+{int(mvs['cascade_hypotheses'])}"
    layout = "none"
    if _get(cfg, "model.layout_net") is not None:
        layout = "frozen" if bool(_switch(cfg, "features", "freeze_layout", True)) else "e2e"
    return {
        "c^s": {"none": "1", "learned": "MLP"}.get(semantic, semantic),
        "c^a": "on" if bool(_switch(cfg, "confidence", "attention", False)) else "off",
        "sweep": str(mvs.get("sweep", "?")),
        "hypotheses": hyp,
        "layout net": layout,
    }


def _number(text: str | None) -> float | None:
    if text is None or text.strip() == "":
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _validation(
    folder: Path, which: str, monitor: str | None, mode: str
) -> tuple[dict[str, float], int | None, int | None, int | None]:
    """A validation row of the run's CSV logs (all ``version_*`` in order): its metrics and epoch, plus
    the run's epochs and steps (its last row's). ``which="last"``: the last validation row; ``"best"``: the
    first row with the best ``monitor`` value (``mode`` ``"min"`` or ``"max"``), the epoch that the
    run's best checkpoint holds."""

    def version(p: Path) -> tuple[int, str]:
        tail = p.parent.name.rpartition("_")[2]
        return (int(tail) if tail.isdigit() else -1, str(p))

    files = sorted(folder.glob("csv/version_*/metrics.csv"), key=version)
    rows: list[dict[str, str]] = []
    for path in files:
        with path.open(newline="", encoding="utf-8") as f:
            rows += [
                row for row in csv.DictReader(f) if any(_number(row.get(col)) is not None for _, col, _ in VAL_METRICS)
            ]
    if not rows:
        return {}, None, None, None
    chosen = rows[-1]
    if which == "best":
        scored = [(v, i) for i, row in enumerate(rows) if monitor and (v := _number(row.get(monitor))) is not None]
        if not scored:
            raise ValueError(f"{str(folder)!r}: no validation row has the monitored {monitor!r} (--val best)")
        sign = 1.0 if mode == "min" else -1.0
        chosen = rows[min(scored, key=lambda t: (sign * t[0], t[1]))[1]]
    values = {key: v for key, col, _ in VAL_METRICS if (v := _number(chosen.get(col))) is not None}
    epoch, last_epoch, last_step = (
        _number(r.get(k)) for r, k in ((chosen, "epoch"), (rows[-1], "epoch"), (rows[-1], "step"))
    )
    return (
        values,
        None if epoch is None else int(epoch) + 1,
        None if last_epoch is None else int(last_epoch) + 1,
        None if last_step is None else int(last_step) + 1,
    )


def _bench(folder: Path, method: str, bench_dir: str) -> dict[str, float]:
    path = folder / bench_dir / "metrics.json"
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r}: not valid JSON ({exc})") from None
    mean = _get(data, f"results.{method}.mean") if isinstance(data, dict) else None
    if not isinstance(mean, dict):
        raise ValueError(f"{str(path)!r}: has no results.{method}.mean (a `layoutmvs demo` metrics.json of {method!r})")
    return {key: v for key, _ in BENCH_METRICS if isinstance((v := mean.get(key)), int | float) and math.isfinite(v)}


def read_run(
    folder: str | os.PathLike[str], bench_method: str = "learned", bench_dir: str = "bench", val: str = "last"
) -> RunRecord:
    """One run folder's record (see the module docstring); ``val``: which validation row, ``"last"`` or
    ``"best"`` (by the run's ``callbacks.model_checkpoint.monitor`` and ``mode``).

    Raises:
        ValueError: a ``config.yaml`` that is not a YAML mapping, or a malformed ``bench/metrics.json``.
    """
    folder = Path(folder)
    path = folder / ".hydra" / "config.yaml"
    try:
        cfg = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r}: not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(cfg, dict):
        raise ValueError(f"{str(path)!r}: expected a mapping (a Hydra run's config), got {type(cfg).__name__}")
    seed = cfg.get("seed")
    if val not in _VAL_ROWS:
        raise ValueError(f"val: expected one of {_VAL_ROWS}, got {val!r}")
    monitor = _get(cfg, "callbacks.model_checkpoint.monitor")
    mode = str(_get(cfg, "callbacks.model_checkpoint.mode", "min"))
    values, val_epoch, epochs, steps = _validation(folder, val, None if monitor is None else str(monitor), mode)
    return RunRecord(
        folder=folder,
        row=str(cfg.get("task_name", folder.name)),
        seed=int(seed) if isinstance(seed, int) else None,
        switches=_switches(cfg),
        val=values,
        bench=_bench(folder, bench_method, bench_dir),
        epochs=epochs,
        steps=steps,
        val_epoch=val_epoch,
    )


def _stats(values: Sequence[float]) -> dict[str, Any]:
    a = np.asarray(values, dtype=np.float64)
    std = float(a.std(ddof=1)) if a.size >= 2 else None
    return {"mean": float(a.mean()), "std": std, "n": int(a.size), "values": [float(v) for v in a]}


def _joined(values: Sequence[Any]) -> Any:
    distinct = list(dict.fromkeys(v for v in values if v is not None))
    if not distinct:
        return None
    return distinct[0] if len(distinct) == 1 else "|".join(str(v) for v in distinct)


def ablation_table(
    runs_dir: str | os.PathLike[str],
    rows: Sequence[str] | None = None,
    bench_method: str = "learned",
    bench_dir: str = "bench",
    val: str = "last",
) -> dict[str, Any]:
    """Read every run folder under ``runs_dir`` and aggregate them per row.

    Args:
        runs_dir: a sweep's folder (e.g. ``outputs/ablation``).
        rows: optional row names (task names), in the order of the table; default: every row, sorted.
        bench_method: the method whose means ``<bench_dir>/metrics.json`` gives.
        bench_dir: the subfolder of a run that holds the benchmark's ``metrics.json`` (one plain name).
        val: the validation row of each run, ``"last"`` or ``"best"`` (see the module docstring).

    Returns:
        ``{"runs_dir", "rows": [{"row", "seeds", "runs", "switches", "epochs", "steps", "val": {metric:
        {"mean", "std", "n", "values"}}, "bench": {...}}], "skipped": [folders without validation metrics]}``.

    Raises:
        FileNotFoundError, ValueError: no such folder, no run folder, no run with validation metrics, a
        requested row without runs, or a malformed file (one line, naming it).
    """
    root = Path(runs_dir)
    if not bench_dir or Path(bench_dir).name != bench_dir or bench_dir in (".", ".."):
        raise ValueError(f"bench_dir: expected the plain name of a run's subfolder, got {bench_dir!r}")
    records: list[Any] = []
    skipped: list[Any] = []
    for folder in find_runs(root):
        rec = read_run(folder, bench_method, bench_dir, val)
        (records if rec.val else skipped).append(rec)
    if not records:
        raise ValueError(
            f"RUNS_DIR {str(root)!r}: {len(skipped)} run folder(s), none with validation metrics "
            "(csv/version_*/metrics.csv with val/...)"
        )
    groups: dict[str, list[RunRecord]] = {}
    for rec in records:
        groups.setdefault(rec.row, []).append(rec)
    names = sorted(groups) if rows is None else list(rows)
    missing = [n for n in names if n not in groups]
    if missing:
        raise ValueError(f"rows: no runs with validation metrics for {missing}; found {sorted(groups)}")
    table = []
    for name in names:
        runs = groups[name]
        entry: dict[str, Any] = {
            "row": name,
            "seeds": sorted({r.seed for r in runs if r.seed is not None}),
            "runs": [str(r.folder.relative_to(root)) for r in runs],
            "switches": {k: _joined([r.switches.get(k) for r in runs]) for k in _SWITCHES},
            "epochs": _joined([r.epochs for r in runs]),
            "steps": _joined([r.steps for r in runs]),
            "val_epochs": [r.val_epoch for r in runs],
            "val": {},
            "bench": {},
        }
        for part, keys in (("val", [k for k, _, _ in VAL_METRICS]), ("bench", [k for k, _ in BENCH_METRICS])):
            for key in keys:
                values = [getattr(r, part)[key] for r in runs if key in getattr(r, part)]
                if values:
                    entry[part][key] = _stats(values)
        table.append(entry)
    return {
        "runs_dir": str(root),
        "val": val,
        "rows": table,
        "skipped": [str(r.folder.relative_to(root)) for r in skipped],
    }


def markdown_cell(value: Any, code: bool = False) -> str:
    """``value`` as one markdown table cell (:func:`~layoutmvs.eval.markdown.md_cell`), ``-`` when empty."""
    return md_cell(value, code) or "-"


def is_ablation_table(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a table that :func:`format_table` wrote (what ``--out --overwrite`` replaces)."""
    try:
        p = Path(path)
        if p.is_symlink() or not p.is_file() or p.stat().st_size > 64 * 2**20:
            return False
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return False
    head = "| " + " | ".join(["row", *_SWITCHES, "seeds"]) + " | "
    return (
        len(lines) >= 2
        and lines[0].startswith(head)
        and set(lines[1]) <= set("|- ")
        and all(line.startswith("| ") and line.endswith(" |") for line in lines)
    )


def _cell(stat: dict[str, Any] | None, runs: int, digits: int) -> str:
    if stat is None:
        return "-"
    text = f"{stat['mean']:.{digits}f}"
    if stat["std"] is not None:
        text += f" ± {stat['std']:.{digits}f}"
    if stat["n"] != runs:
        text += f" (n={stat['n']})"
    return text


def format_table(result: dict[str, Any], digits: int = 3) -> str:
    """The markdown table of :func:`ablation_table`'s result: switches, seeds, budget, mean ± std (m)."""
    has_bench = any(entry["bench"] for entry in result["rows"])
    steps = "steps (val: the best epoch of each seed)" if result.get("val") == "best" else "steps"
    head = ["row", *_SWITCHES, "seeds", steps, *(f"{h} (m)" for _, _, h in VAL_METRICS)]
    if has_bench:
        head += [h if key == "iou_2d" else f"{h} (m)" for key, h in BENCH_METRICS]
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join(["---"] * len(head)) + " |"]
    for entry in result["rows"]:
        runs = len(entry["runs"])
        seeds = ",".join(str(s) for s in entry["seeds"]) or "-"
        cells = [str(entry["switches"][k] or "-") for k in _SWITCHES]
        steps = str(entry["steps"] or "-")
        if result.get("val") == "best":
            steps += " (best: " + ", ".join("-" if e is None else str(e) for e in entry["val_epochs"]) + ")"
        cells += [f"{runs} ({seeds})", steps]
        cells += [_cell(entry["val"].get(key), runs, digits) for key, _, _ in VAL_METRICS]
        if has_bench:
            cells += [_cell(entry["bench"].get(key), runs, digits) for key, _ in BENCH_METRICS]
        row = markdown_cell(entry["row"], code=True)
        lines.append("| " + " | ".join([row, *(markdown_cell(c) for c in cells)]) + " |")
    return "\n".join(lines) + "\n"


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- ablation-table:{name} -->", f"<!-- /ablation-table:{name} -->"


def replace_block(text: str, name: str, content: str, source: str = "the file") -> str:
    """``text`` with the block named ``name`` replaced by ``content`` (the rest byte for byte unchanged).

    A block is everything between the lines ``<!-- ablation-table:NAME -->`` and
    ``<!-- /ablation-table:NAME -->`` (each marker alone on its line; both kept). This is how
    ``ablation-table --update README.md --block NAME`` regenerates a table inside a document.

    Args:
        text: the document.
        name: the block's name: letters, digits, ``_`` and ``-``.
        content: the new text between the markers (a final newline is added if missing).
        source: the document's name for error messages.

    Raises:
        ValueError: a bad name, not exactly one opening marker followed by one closing marker, or
            ``content`` holding a marker or an HTML comment (it would move or hide the blocks).
    """
    if not name or not all(c.isascii() and (c.isalnum() or c in "_-") for c in name):
        raise ValueError(f"--block: expected letters, digits, '_' or '-', got {name!r}")
    if "<!--" in content or "-->" in content:
        raise ValueError(f"{source}: the new block content holds a marker or an HTML comment; refusing to write it")
    begin, end = _markers(name)
    lines = text.splitlines(keepends=True)
    starts = [i for i, line in enumerate(lines) if line.strip() == begin]
    stops = [i for i, line in enumerate(lines) if line.strip() == end]
    if len(starts) != 1 or len(stops) != 1 or stops[0] < starts[0]:
        raise ValueError(
            f"{source}: expected one line {begin} followed by one line {end}; found {len(starts)} and {len(stops)}"
        )
    body = content if content.endswith("\n") or not content else content + "\n"
    return "".join(lines[: starts[0] + 1]) + body + "".join(lines[stops[0] :])
