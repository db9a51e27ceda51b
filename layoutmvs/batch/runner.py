"""``layoutmvs batch``'s driver: check everything, write the plan, launch the Hydra app, aggregate.

:func:`run_batch`:

1. **Checks, before anything is written** (one line, exit 2, no output): the scene folders
   (:func:`~layoutmvs.batch.plan.resolve_scenes`), the settings (the method and its options, the
   checkpoints), ``DIR`` (:func:`~layoutmvs.batch.plan.check_out_dir`), the launcher's plugin, and that no
   other ``layoutmvs batch`` runs on ``DIR`` (``DIR/.batch/run.lock``).
2. **The plan.** Every scene's key (its settings' and content's hashes); the scenes whose folder is
   complete with that key are skipped (a failed one too, unless ``retry_failed``); the others are the
   plan's ``todo``. ``DIR/.batch/plan.json`` is written (temporary file and rename), and the aggregate.
3. **The launch**, when there is work: ``python -m layoutmvs.batch.app -m plan=... 'job=range(0,K)'
   launcher=NAME hydra.sweep.dir=DIR/.batch/runs/<stamp> [hydra.launcher.KEY=VALUE ...]`` as a
   subprocess (same interpreter, same process group: Ctrl-C reaches every job, which removes its
   staging folder; SIGTERM and the other terminating signals are passed on to it).
4. **The result**: the aggregate rebuilt, the counts of this run (skipped, done, failed), the wall time and
   the throughput (views per second).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from layoutmvs.errors import one_line
from layoutmvs.io.outdir import json_written_by, write_output_file

from .aggregate import aggregate_lock, check_aggregate_files, update_aggregate
from .job import skip_reason
from .plan import (
    ENTRY,
    PLAN_VERSION,
    WRITTEN_BY,
    BatchSettings,
    check_out_dir,
    plan_path,
    read_entry,
    resolve_scenes,
    scene_hashes,
    scene_key,
    settings_hash,
)

__all__ = ["LAUNCHERS", "BatchRun", "RunCounts", "launcher_command", "run_batch"]


@dataclass(frozen=True)
class RunCounts:
    """What this run did: scenes skipped (complete with the same settings), done, failed, launched."""

    skipped: int
    done: int
    failed: int
    launched: int


@dataclass(frozen=True, repr=False)
class BatchRun:
    """:func:`run_batch`'s result.

    Attributes:
        out: the batch folder.
        launcher: the Hydra launcher used.
        scenes: scenes in the batch.
        run: :class:`RunCounts` of this run.
        counts, panoramas: ``batch.json``'s (every scene's status so far; panoramas done).
        wall_s: this run's time.
        views_per_second: the panoramas this run did per second (``None``: it launched nothing).
        exit_code: the launch's exit code.
        aggregate: ``batch.json``'s record.

    ``dataclasses.asdict`` of it is ``layoutmvs batch --json``'s result (printed without ``aggregate``).
    """

    out: str
    launcher: str
    scenes: int
    run: RunCounts
    counts: dict[str, int]
    panoramas: int
    wall_s: float
    views_per_second: float | None
    exit_code: int
    aggregate: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        return f"BatchRun(out={self.out!r}, run={self.run}, counts={dict(self.counts)}, exit_code={self.exit_code})"


#: The launcher presets (``conf/batch/launcher/<name>.yaml``) and the plugin module each needs.
LAUNCHERS = {
    "basic": None,
    "joblib": "hydra_plugins.hydra_joblib_launcher",
    "submitit_local": "hydra_plugins.hydra_submitit_launcher",
    "submitit_slurm": "hydra_plugins.hydra_submitit_launcher",
}
_PLUGIN_PACKAGES = {"joblib": "hydra-joblib-launcher", "submitit_local": "hydra-submitit-launcher"}
_PLUGIN_PACKAGES["submitit_slurm"] = _PLUGIN_PACKAGES["submitit_local"]
#: What ``--jobs`` sets for each launcher (``None``: the launcher takes no job count).
_JOBS_KEY = {"basic": None, "joblib": "n_jobs", "submitit_local": None, "submitit_slurm": "array_parallelism"}


def _quote(value: str) -> str:
    """A Hydra override value that is ``value`` literally (quotes and ``${`` escaped)."""
    return "'" + value.replace("'", "\\'").replace("${", "\\${") + "'"


def _check_launcher(launcher: str, jobs: int | None, options: Sequence[tuple[str, str]]) -> None:
    if launcher not in LAUNCHERS:
        raise ValueError(f"--launcher: expected one of {', '.join(LAUNCHERS)}, got {launcher!r}")
    module = LAUNCHERS[launcher]
    if module is not None and importlib.util.find_spec(module) is None:
        raise ValueError(f"--launcher {launcher}: needs {_PLUGIN_PACKAGES[launcher]} (pip install 'layoutmvs[batch]')")
    if jobs is not None:
        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise ValueError(f"--jobs: expected an integer >= 1, got {jobs!r}")
        if _JOBS_KEY[launcher] is None and jobs != 1:
            raise ValueError(f"--jobs: the {launcher} launcher takes no job count (use --launcher joblib --jobs N)")
    for opt in options:
        if not (isinstance(opt, tuple | list) and len(opt) == 2 and all(isinstance(x, str) for x in opt)):
            raise ValueError(f"--launcher-option: expected KEY=VALUE (e.g. partition=cpu), got {opt!r}")
        key = opt[0]
        if not key or not key.replace("_", "a").replace(".", "a").isalnum() or key[0].isdigit():
            raise ValueError(f"--launcher-option: {key!r} is not a launcher setting name (e.g. partition, mem_gb)")
    _check_with_hydra(launcher, jobs, options)


def _compose_launcher(launcher: str, overrides: Sequence[str]) -> dict[str, Any]:
    """The launcher's settings (``hydra.launcher``) as Hydra composes them with ``overrides``."""
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    from layoutmvs.train import CONF_MODULE

    base = ["plan=plan.json", "job=0", f"launcher={launcher}", "hydra.sweep.dir=runs"]
    with initialize_config_module(version_base="1.3", config_module=f"{CONF_MODULE}.batch"):
        cfg = compose("app", overrides=[*base, *overrides], return_hydra_config=True)
        data = OmegaConf.to_container(cfg.hydra.launcher, resolve=False)
    return {str(k): v for k, v in data.items()} if isinstance(data, dict) else {}


def _check_with_hydra(launcher: str, jobs: int | None, options: Sequence[tuple[str, str]]) -> None:
    """Every launcher option a setting of ``launcher`` with a value Hydra takes: the launch's own overrides
    composed here, before anything is written (Hydra would refuse them only in the launched app)."""
    if not options:
        return
    known = sorted(k for k in _compose_launcher(launcher, []) if not k.startswith("_"))
    for key, value in options:
        if key.split(".")[0] not in known:
            raise ValueError(
                f"--launcher-option {key}={value}: the {launcher} launcher has no setting {key!r} "
                f"(its settings: {', '.join(known) or 'none'})"
            )
    overrides = [f"hydra.launcher.{_JOBS_KEY[launcher]}={jobs}"] if jobs is not None and _JOBS_KEY[launcher] else []
    for key, value in options:
        try:
            _compose_launcher(launcher, [*overrides, f"hydra.launcher.{key}={value}"])
        except Exception as exc:  # Hydra's parse and merge errors, the reason in the cause
            reason = one_line(exc.__cause__) if exc.__cause__ is not None else one_line(exc)
            raise ValueError(f"--launcher-option {key}={value}: the {launcher} launcher refuses it: {reason}") from None


def launcher_command(
    plan_file: Path, count: int, launcher: str, runs_dir: Path, jobs: int | None, options: Sequence[tuple[str, str]]
) -> list[str]:
    """The Hydra command line of the launch (see the module docstring)."""
    cmd = [sys.executable, "-m", "layoutmvs.batch.app", "-m", f"plan={_quote(str(plan_file))}"]
    cmd += [f"job=range(0,{count})", f"launcher={launcher}", f"hydra.sweep.dir={_quote(str(runs_dir))}"]
    if jobs is not None and _JOBS_KEY[launcher] is not None:
        cmd.append(f"hydra.launcher.{_JOBS_KEY[launcher]}={jobs}")
    cmd += [f"hydra.launcher.{k}={v}" for k, v in options]
    return cmd


def _child_env() -> dict[str, str]:
    # lazy: keeps this module free of hydra, kornia, omegaconf, torch, tqdm until it is needed
    import layoutmvs

    env = dict(os.environ)
    root = str(Path(layoutmvs.__file__).resolve().parent.parent)  # this layoutmvs, whatever the child's cwd
    env["PYTHONPATH"] = os.pathsep.join([root, *[p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]])
    return env


def _launch(cmd: list[str], quiet: bool) -> int:
    """Run the app; pass terminating signals on; on any interruption stop it and wait for it."""
    env = _child_env()
    if quiet:
        env["LAYOUTMVS_BATCH_QUIET"] = "1"
    out = subprocess.DEVNULL if quiet else sys.stderr  # stdout is the command's result
    try:
        child = subprocess.Popen(cmd, env=env, stdout=out, stdin=subprocess.DEVNULL)
    except ValueError:  # a closed stderr
        child = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        return child.wait()
    except BaseException as exc:  # Ctrl-C reached the whole group; a terminating signal only us
        signum = getattr(exc, "signum", None)
        if signum is not None and child.poll() is None:
            child.send_signal(signum)
        try:
            child.wait(timeout=30)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        raise


def _write_plan(out: Path, plan: dict[str, Any]) -> Path:
    path = plan_path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_output_file(
        path,
        json.dumps(plan, indent=2, sort_keys=True, allow_nan=False) + "\n",
        overwrite=True,
        owned=lambda p: json_written_by(p, WRITTEN_BY),
        kind="batch plan",
        what="the batch plan",
    )
    return path


def run_batch(
    entries: Sequence[str],
    out: str | os.PathLike[str],
    settings: BatchSettings,
    *,
    list_file: str | None = None,
    launcher: str = "basic",
    jobs: int | None = None,
    launcher_options: Sequence[tuple[str, str]] = (),
    retry_failed: bool = False,
    threads: int | None = 1,
    quiet: bool = False,
) -> BatchRun:
    """Run a batch (see the module docstring).

    Returns:
        :class:`BatchRun` (``out``, ``launcher``, ``scenes``, ``run``: skipped / done / failed / launched,
        ``counts``, ``panoramas``, ``wall_s``, ``views_per_second``, ``exit_code``: the launch's,
        ``aggregate``: batch.json).

    Raises:
        ValueError / OSError: bad input (nothing is written); RuntimeError: the launch failed.
    """
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"--threads: expected an integer >= 1, got {threads!r}")
    t0 = time.perf_counter()
    out = Path(out)
    scenes = resolve_scenes(entries, list_file)
    _check_launcher(launcher, jobs, launcher_options)
    config = settings.config
    # lazy: keeps this module free of hydra, kornia, omegaconf, torch, tqdm until it is needed
    from layoutmvs.methods.base import parse_options
    from layoutmvs.methods.registry import method_spec

    spec = method_spec(config.method)
    parse_options(spec.options, dict(config.options), config.method)
    settings_js = settings.to_json()
    inputs = [config.ckpt, config.layout_ckpt]
    check_out_dir(out, scenes, inputs)
    check_aggregate_files(out)  # a batch.json / table.md not ours refused now; a damaged one of ours is rebuilt
    out.mkdir(parents=True, exist_ok=True)
    try:
        lock = aggregate_lock(out, "run.lock", block=False)
        lock.__enter__()
    except BlockingIOError:
        raise ValueError(f"--out {str(out)!r}: another layoutmvs batch is running on it") from None
    try:
        return _run_locked(out, scenes, settings_js, launcher, jobs, launcher_options, retry_failed, threads, quiet, t0)
    finally:
        lock.__exit__(None, None, None)


def _run_locked(
    out: Path,
    scenes: list[tuple[str, Path]],
    settings_js: dict[str, Any],
    launcher: str,
    jobs: int | None,
    launcher_options: Sequence[tuple[str, str]],
    retry_failed: bool,
    threads: int | None,
    quiet: bool,
    t0: float,
) -> BatchRun:
    s_hash = settings_hash(settings_js)
    hashes = scene_hashes([p for _, p in scenes])
    rows = []
    todo, skipped = [], 0
    before: dict[str, tuple[int, int] | None] = {}
    for i, ((name, path), h) in enumerate(zip(scenes, hashes, strict=True)):
        key = scene_key(s_hash, h)
        rows.append({"name": name, "path": str(path), "scene_hash": h, "key": key})
        if skip_reason(read_entry(out / name), key, retry_failed) is None:
            todo.append(i)
        else:
            skipped += 1
        st = (out / name / ENTRY).stat() if (out / name / ENTRY).is_file() else None
        before[name] = (st.st_ino, st.st_mtime_ns) if st else None
    plan = {
        "written_by": WRITTEN_BY,
        "version": PLAN_VERSION,
        "out": str(out.resolve()),
        "settings": settings_js,
        "settings_hash": s_hash,
        "scenes": rows,
        "todo": todo,
        "retry_failed": retry_failed,
        "threads": threads,
        "quiet": quiet,
    }
    plan_file = _write_plan(out, plan)
    update_aggregate(out, plan)
    code = 0
    if todo:
        stamp = time.strftime("%Y%m%d-%H%M%S") + f"-{os.getpid()}"
        cmd = launcher_command(
            plan_file.resolve(), len(todo), launcher, out.resolve() / ".batch" / "runs" / stamp, jobs, launcher_options
        )
        if not quiet:
            print(
                f"layoutmvs batch: {len(todo)} scene(s) to run with the {launcher} launcher, {skipped} skipped "
                "(complete with the same settings)",
                file=sys.stderr,
                flush=True,
            )
        code = _launch(cmd, quiet)
    agg = update_aggregate(out, plan)
    done = failed = 0
    for i in todo:
        name = rows[i]["name"]
        p = out / name / ENTRY
        st = p.stat() if p.is_file() else None
        if st is None or before.get(name) == (st.st_ino, st.st_mtime_ns):
            continue
        entry = read_entry(out / name) or {}
        if entry.get("status") == "done":
            done += 1
        elif entry.get("status") == "failed":
            failed += 1
    wall = time.perf_counter() - t0
    views = sum(
        int(r.get("panoramas", 0))
        for r in agg["scenes"]
        if r["status"] == "done" and r["name"] in {rows[i]["name"] for i in todo}
    )
    return BatchRun(
        out=str(out),
        launcher=launcher,
        scenes=len(scenes),
        run=RunCounts(skipped, done, failed, len(todo)),
        counts=agg["counts"],
        panoramas=agg["panoramas"],
        wall_s=round(wall, 3),
        views_per_second=round(views / wall, 4) if todo and wall > 0 else None,
        exit_code=code,
        aggregate=agg,
    )
