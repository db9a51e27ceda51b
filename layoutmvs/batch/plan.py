"""What a batch is: its scene folders, its settings, their hashes, the output folder's layout and the plan file.

The output folder ``DIR`` of ``layoutmvs batch`` (docs/design.md, "Batch output")::

    DIR/<scene name>/         one folder per scene, written whole through a staging folder
                              (layoutmvs.io.outdir, kind "batch-scene"): batch_entry.json and the stages'
                              outputs (reconstruction/, fused/, metrics.json, fused_metrics.json, report/)
    DIR/batch.json            the aggregate (per scene: status, timings, metrics), rebuilt from the scene folders
    DIR/table.md              means and medians of the paper's metrics over the done scenes
    DIR/.batch/plan.json      the current run's plan (what the jobs read), written by the command
    DIR/.batch/*.lock         the locks (one batch command at a time; one aggregate writer at a time)
    DIR/.batch/runs/<stamp>/  Hydra's sweep folder of each launch (the launchers' logs, submitit's job files)

A scene's **key** is the hash of everything its output depends on: the settings (the reconstruction's
config, the stages and their options, the sha256 of every checkpoint it may read -- the given ones and
the shipped ones --, the layoutmvs version) and the scene folder's content (every file's path and
sha256). A scene folder whose ``batch_entry.json`` has the same key is complete and current.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from layoutmvs.fusion.config import FuseConfig
from layoutmvs.io.filekind import check_file
from layoutmvs.io.hashing import file_sha256
from layoutmvs.io.outdir import json_written_by, read_manifest
from layoutmvs.pipeline.config import ConsensusConfig, ReconstructConfig, RoomSolveConfig

__all__ = [
    "AGGREGATE",
    "BATCH_FOLDER",
    "ENTRY",
    "PLAN",
    "PLAN_VERSION",
    "SCENE_KIND",
    "TABLE",
    "WRITTEN_BY",
    "BatchSettings",
    "check_out_dir",
    "config_from_json",
    "plan_path",
    "read_entry",
    "read_plan",
    "resolve_scenes",
    "scene_hash",
    "scene_hashes",
    "scene_key",
    "settings_hash",
]

#: The ``written_by`` of every JSON file the batch writes (plan, entries, aggregate, metrics).
WRITTEN_BY = "layoutmvs batch"
#: The manifest kind of a scene folder (:mod:`layoutmvs.io.outdir`).
SCENE_KIND = "batch-scene"
BATCH_FOLDER = ".batch"
PLAN = "plan.json"
ENTRY = "batch_entry.json"
AGGREGATE = "batch.json"
TABLE = "table.md"
PLAN_VERSION = 1
_RESERVED = {AGGREGATE, TABLE, BATCH_FOLDER}
_BAD_PATH = re.compile(r"[\\\x00-\x1f\x7f]")


def plan_path(out: str | os.PathLike[str]) -> Path:
    """``DIR/.batch/plan.json``."""
    return Path(out) / BATCH_FOLDER / PLAN


# ----------------------------------------------------------------------------------------------- settings


@dataclass(frozen=True)
class BatchSettings:
    """What every scene of a batch runs.

    Attributes:
        config: the reconstruction (:class:`~layoutmvs.pipeline.config.ReconstructConfig`; ``overwrite`` and
            ``layouts_dir`` are not used: each scene folder is replaced by the batch itself, layouts predicted).
        fuse, fuse_options: fuse the reconstruction (``fuse_records``'s keywords).
        evaluate: evaluate the reconstruction (and the fused one) against the scene's rooms.
        report: write the HTML report (of the fused reconstruction when fused); ``report_max_width`` its
            widest picture.
    """

    config: ReconstructConfig = field(default_factory=ReconstructConfig)
    fuse: bool = False
    fuse_options: Mapping[str, Any] = field(default_factory=dict)
    evaluate: bool = False
    report: bool = False
    report_max_width: int = 1024

    def __post_init__(self) -> None:
        if self.config.layouts_dir is not None:
            raise ValueError("--layouts: not supported by batch (each scene's 2D layouts are predicted)")
        known = FuseConfig.names()
        unknown = sorted(set(self.fuse_options) - set(known))
        if unknown:
            raise ValueError(f"--fuse-option: unknown setting(s) {unknown}; known: {', '.join(known)}")
        if self.fuse_options and not self.fuse:
            raise ValueError("--fuse-option: needs --fuse")
        w = self.report_max_width
        if isinstance(w, bool) or not isinstance(w, int) or w < 64:
            raise ValueError(f"--report-max-width: expected an integer >= 64, got {w!r}")

    def stages(self) -> list[str]:
        return (
            ["reconstruct"]
            + [s for s, on in (("fuse", self.fuse), ("evaluate", self.evaluate)) if on]
            + (["report"] if self.report else [])
        )

    def to_json(self) -> dict[str, Any]:
        """The settings as JSON (with the sha256 of every checkpoint and the layoutmvs version)."""
        # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
        import layoutmvs

        return {
            "reconstruct": self.config.to_json(),
            "stages": self.stages(),
            "fuse_options": dict(sorted(self.fuse_options.items())),
            "report_max_width": self.report_max_width,
            "checkpoints": _checkpoint_hashes(self.config),
            "layoutmvs": layoutmvs.__version__,
        }


def _checkpoint_hashes(config: ReconstructConfig) -> dict[str, str | dict[str, str]]:
    """SHA-256 of the shipped checkpoints (``shipped``: file name -> hash) and of ``ckpt`` / ``layout_ckpt``."""
    shipped = Path(__file__).resolve().parent.parent / "checkpoints"
    out: dict[str, str | dict[str, str]] = {
        "shipped": {p.name: file_sha256(p) for p in sorted(shipped.glob("*.safetensors"))}
    }
    for name in ("ckpt", "layout_ckpt"):
        path = getattr(config, name)
        if path is not None:
            flag = f"--{name.replace('_', '-')}"
            out[name] = file_sha256(check_file(path, flag, f"{flag}: no checkpoint file {path!r}"), flag)
    return out


def config_from_json(data: Mapping[str, Any]) -> ReconstructConfig:
    """The :class:`ReconstructConfig` of its :meth:`~ReconstructConfig.to_json` (the plan's copy)."""
    body = dict(data)
    body["consensus"] = ConsensusConfig(**body.get("consensus", {}))
    body["room_solve"] = RoomSolveConfig(**body.get("room_solve", {}))
    return ReconstructConfig(**body)


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()


def settings_hash(settings_json: Mapping[str, Any]) -> str:
    """sha256 of the settings' canonical JSON."""
    return hashlib.sha256(_canonical(settings_json)).hexdigest()


def scene_key(settings_sha: str, scene_sha: str) -> str:
    """The scene's key: its settings' hash and its content's hash, hashed together."""
    return hashlib.sha256(f"{settings_sha}:{scene_sha}".encode()).hexdigest()


# --------------------------------------------------------------------------------------------------- hashes


def scene_hash(folder: str | os.PathLike[str]) -> str:
    """sha256 over every file of the scene folder: its path (relative, sorted) and its content's sha256."""
    root = Path(folder)
    rows = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames.sort()
        for f in sorted(filenames):
            p = Path(dirpath) / f
            if p.is_file():
                rows.append(f"{p.relative_to(root).as_posix()}\0{file_sha256(p)}")
    return hashlib.sha256("\n".join(sorted(rows)).encode()).hexdigest()


def scene_hashes(folders: Sequence[Path], threads: int = 4) -> list[str]:
    """:func:`scene_hash` of each folder (a few threads: the work is reading files)."""
    if len(folders) <= 1:
        return [scene_hash(f) for f in folders]
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        return list(pool.map(scene_hash, folders))


# ---------------------------------------------------------------------------------------------------- scenes


def _list_file(path: str) -> list[str]:
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.io.jsonfile import read_text_file

    base = Path(path).parent
    out = []
    for n, line in enumerate(read_text_file(path, "scene list").splitlines(), 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if "\0" in text:
            raise ValueError(f"--list {path!r}: line {n} holds a NUL character")
        p = Path(text).expanduser()
        out.append(str(p if p.is_absolute() else base / p))
    return out


def _expand(entry: str) -> list[str]:
    if glob.has_magic(entry):
        found = sorted(glob.glob(os.path.expanduser(entry)))
        if not found:
            raise FileNotFoundError(f"SCENE_DIR {entry!r}: the pattern matches nothing")
        return found
    return [entry]


def resolve_scenes(entries: Iterable[str], list_file: str | None = None) -> list[tuple[str, Path]]:
    """``(name, folder)`` of every scene: the arguments (globs expanded), then the lines of ``list_file``.

    Each must be a scene folder (a ``scene.json`` that reads as a scene); the name is the folder's own
    name, unique within the batch.

    Raises:
        ValueError / FileNotFoundError: no scene, an entry that is not a scene folder, two entries with
            the same name, a name the batch keeps for itself; each naming the entry.
    """
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.folder import read_scene

    raw: list[str] = []
    for e in entries:
        raw += _expand(e)
    if list_file is not None:
        for e in _list_file(list_file):
            raw += _expand(e)
    if not raw:
        raise ValueError("SCENE_DIR: no scene folder given (arguments, globs or --list FILE)")
    out: list[tuple[str, Path]] = []
    seen: dict[str, str] = {}
    for e in raw:
        p = Path(e)
        if not p.is_dir():
            raise FileNotFoundError(f"SCENE_DIR {e!r}: not a folder")
        if not (p / "scene.json").is_file():
            raise ValueError(f"SCENE_DIR {e!r}: not a scene folder (no scene.json)")
        read_scene(p, load_images=False)  # a scene.json that is not a scene is refused here, naming it
        name = p.resolve().name
        if name in _RESERVED or name.startswith("."):
            raise ValueError(f"SCENE_DIR {e!r}: the name {name!r} is kept for the batch's own files; rename it")
        if name in seen:
            raise ValueError(
                f"SCENE_DIR {e!r}: two scenes named {name!r} ({seen[name]!r} and {e!r}); "
                "each scene's output is DIR/<its folder name>"
            )
        seen[name] = e
        out.append((name, p.resolve()))
    return out


def _inside(a: Path, b: Path) -> bool:
    return a == b or b in a.parents


def check_out_dir(out: str | os.PathLike[str], scenes: Sequence[tuple[str, Path]], inputs: Iterable[Any] = ()) -> None:
    """Raise (one line) unless ``out`` can hold this batch: absent, empty or a batch output; writable; never an
    input, inside one or holding one; and every ``out/<name>`` absent or a scene folder the batch wrote.

    Raises:
        OutputFolderError, NotADirectoryError, PermissionError, ValueError: naming the path.
    """
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.io.outdir import OutputFolderError, check_output

    out = Path(out)
    text = str(out.resolve())
    if _BAD_PATH.search(text):
        raise ValueError(f"--out {str(out)!r}: a backslash or control character in the path (Hydra cannot pass it)")
    o = out.resolve()
    for inp in [p for _, p in scenes] + [Path(i) for i in inputs if i is not None]:
        i = Path(inp).resolve()
        if _inside(o, i) or _inside(i, o):
            rel = "is or lies inside" if _inside(o, i) else "contains"
            raise OutputFolderError(f"--out {str(out)!r}: {rel} the input {str(inp)!r}; choose another folder")
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise OutputFolderError(f"--out {str(out)!r}: exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not json_written_by(plan_path(out), WRITTEN_BY):
        raise OutputFolderError(
            f"--out {str(out)!r}: exists, is not empty and is not a layoutmvs batch output "
            f"(no {BATCH_FOLDER}/{PLAN}); refusing to write into it"
        )
    parent = out if out.exists() else next((p for p in out.absolute().parents if p.exists()), None)
    if parent is None or not parent.is_dir():
        raise NotADirectoryError(f"--out {str(out)!r}: its parent is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise PermissionError(f"--out {str(out)!r}: {str(parent)!r} is not writable")
    for name, scene in scenes:
        dest = out / name
        if dest.exists() or dest.is_symlink():
            manifest = read_manifest(dest)
            if manifest is None or manifest.get("layoutmvs_output") != SCENE_KIND:
                raise OutputFolderError(
                    f"--out {str(out)!r}: {name}/ exists and was not written by layoutmvs batch; "
                    "refusing to replace it (move it away, or choose another --out)"
                )
            check_output(dest, SCENE_KIND, True, [scene], what=f"--out {str(out)!r}: scene folder")


def read_entry(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The ``batch_entry.json`` of a complete scene folder the batch wrote (``None`` otherwise)."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest is None or manifest.get("layoutmvs_output") != SCENE_KIND or ENTRY not in manifest["files"]:
        return None
    try:
        data = json.loads((folder / ENTRY).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict) or data.get("written_by") != WRITTEN_BY:
        return None
    return data


def read_plan(out: str | os.PathLike[str]) -> dict[str, Any]:
    """``DIR/.batch/plan.json``, checked.

    Raises:
        FileNotFoundError, ValueError: not a batch output, or a plan of another version.
    """
    # lazy: keeps this module free of PIL, kornia, shapely, torch, tqdm until it is needed
    from layoutmvs.io.jsonfile import read_json_file

    path = plan_path(out)
    if not path.is_file():
        raise FileNotFoundError(f"{str(out)!r}: not a layoutmvs batch output (no {BATCH_FOLDER}/{PLAN})")
    plan: dict[str, Any] = read_json_file(path, "batch plan", dict)
    if plan.get("written_by") != WRITTEN_BY or plan.get("version") != PLAN_VERSION:
        raise ValueError(f"{str(path)!r}: not a batch plan of version {PLAN_VERSION}")
    scenes = plan.get("scenes")
    if not isinstance(scenes, list) or not all(
        isinstance(s, dict) and {"name", "path", "key"} <= set(s) for s in scenes
    ):
        raise ValueError(f"{str(path)!r}: malformed 'scenes'")
    return plan
