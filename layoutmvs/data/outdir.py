"""Output folders that are complete or absent, and ``--overwrite`` that deletes only what layoutmvs wrote.

Every folder a layoutmvs command writes (a scene folder, a reconstruction, a fused reconstruction, a
demo output, an imported tour) is built in a hidden sibling folder (:func:`temp_sibling`) and renamed
into place when it is complete (:func:`replace_folder`), so the folder is either absent or whole.
Its last file is the *manifest* :data:`MANIFEST` (``.layoutmvs-output.json``)::

    {"layoutmvs_output": "reconstruction", "version": 1, "files": ["summary.json", "views/p0.json", ...]}

``--overwrite`` replaces a folder only when (:func:`check_output`):

* it holds a manifest of the **same kind** (a reconstruction replaces a reconstruction, never a
  scene folder or a demo output), and
* it holds **nothing else**: every file under it is listed in the manifest (a file the user added, a
  folder, a link or a missing listed file is "in the way", and named);
* in any case (with or without ``--overwrite``) the output must not equal, contain or lie inside any
  input of the command (the scene folder, a layouts folder, a checkpoint), so an input can never be
  replaced or written into.

The old folder is renamed aside only once the new one is complete, then deleted; if the swap fails
the old folder is put back. :func:`staged_output` bundles the whole sequence.

A command whose output is **one file** (``layoutmvs adapt`` writes a checkpoint) checks it with
:func:`check_output_file`: the same rules, with "a folder the same kind of command wrote" read as "a
file that the command recognises as its own" (a predicate the command gives); the file itself is
written atomically by its writer (a temporary file beside it, then a rename).
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = [
    "MANIFEST",
    "OutputFolderError",
    "check_output",
    "check_output_file",
    "read_manifest",
    "write_manifest",
    "staged_output",
    "temp_sibling",
    "replace_folder",
]

#: The manifest file that marks a folder as written by layoutmvs.
MANIFEST = ".layoutmvs-output.json"
_VERSION = 1


class OutputFolderError(FileExistsError):
    """An output folder cannot be written (it exists, is not ours, or would touch an input)."""


def _listing(folder: Path) -> tuple[list[str], list[str]]:
    """``(files, others)`` under ``folder``, relative posix paths; ``others`` are links and special files."""
    files: list[str] = []
    others: list[str] = []
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=False):
        base = Path(dirpath)
        for d in list(dirnames):
            if (base / d).is_symlink():
                others.append((base / d).relative_to(folder).as_posix())
                dirnames.remove(d)
        for f in filenames:
            p = base / f
            rel = p.relative_to(folder).as_posix()
            if p.is_symlink() or not p.is_file():
                others.append(rel)
            else:
                files.append(rel)
    return sorted(files), sorted(others)


def read_manifest(folder: str | os.PathLike[str]) -> dict | None:
    """The manifest of ``folder`` (``None`` when absent or unreadable)."""
    path = Path(folder) / MANIFEST
    if not path.is_file() or path.is_symlink():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("files"), list):
        return None
    if not isinstance(data.get("layoutmvs_output"), str):
        return None
    return data


def write_manifest(folder: str | os.PathLike[str], kind: str) -> list[str]:
    """List every file under ``folder`` in its manifest (written last); returns the listed files."""
    folder = Path(folder)
    files, others = _listing(folder)
    if others:
        raise OutputFolderError(f"{folder}: holds links or special files {others[:3]}; refusing to mark it")
    files = [f for f in files if f != MANIFEST]
    body = {"layoutmvs_output": kind, "version": _VERSION, "files": files}
    (folder / MANIFEST).write_text(json.dumps(body, indent=1) + "\n", encoding="utf-8")
    return files


def _inside(a: Path, b: Path) -> bool:
    """``a`` equals ``b`` or lies inside it (resolved paths)."""
    return a == b or b in a.parents


def _check_inputs(out: Path, inputs: Iterable[str | os.PathLike[str] | None], what: str) -> None:
    o = out.resolve()
    for inp in inputs:
        if inp is None:
            continue
        i = Path(inp).resolve()
        if _inside(o, i):
            rel = "is" if o == i else "lies inside"
            raise OutputFolderError(f"{what} {str(out)!r}: {rel} the input {str(inp)!r}; choose another folder")
        if _inside(i, o):
            raise OutputFolderError(f"{what} {str(out)!r}: contains the input {str(inp)!r}; choose another folder")


def check_output(
    out: str | os.PathLike[str],
    kind: str,
    overwrite: bool,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    what: str = "--out",
) -> None:
    """Raise :class:`OutputFolderError` (one line naming what is in the way) unless ``out`` may be written.

    Args:
        out: the output folder.
        kind: the kind of output the command writes (``"reconstruction"``, ``"fusion"``, ``"scene"``...).
        overwrite: whether an existing output of the same kind may be replaced.
        inputs: the command's input paths; ``out`` must not equal, contain or lie inside any of them.
        what: how the folder is named in messages (e.g. ``"--out"``).
    """
    out = Path(out)
    _check_inputs(out, inputs, what)
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise OutputFolderError(f"{what} {str(out)!r}: exists and is not a folder")
    if not out.exists() or not any(out.iterdir()):
        return
    if not overwrite:
        raise OutputFolderError(f"{what} {str(out)!r}: exists and is not empty (pass --overwrite to replace it)")
    manifest = read_manifest(out)
    if manifest is None:
        raise OutputFolderError(
            f"{what} {str(out)!r}: was not written by layoutmvs (no {MANIFEST}); refusing to replace it"
        )
    if manifest["layoutmvs_output"] != kind:
        raise OutputFolderError(
            f"{what} {str(out)!r}: holds a layoutmvs {manifest['layoutmvs_output']} output, not a {kind}; "
            "refusing to replace it"
        )
    files, others = _listing(out)
    listed = {str(f) for f in manifest["files"]} | {MANIFEST}
    stray = sorted(set(files) - listed) + others
    if stray:
        more = f" and {len(stray) - 3} more" if len(stray) > 3 else ""
        raise OutputFolderError(
            f"{what} {str(out)!r}: holds files layoutmvs did not write ({', '.join(stray[:3])}{more}); "
            "refusing to replace it"
        )
    missing = sorted(listed - set(files))
    if missing:
        raise OutputFolderError(
            f"{what} {str(out)!r}: was changed since layoutmvs wrote it (missing {', '.join(missing[:3])}); "
            "refusing to replace it"
        )


def check_output_file(
    out: str | os.PathLike[str],
    overwrite: bool,
    owned: Callable[[Path], bool],
    kind: str,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    what: str = "--out",
) -> None:
    """Raise :class:`OutputFolderError` (one line) unless the single output file ``out`` may be written.

    Args:
        out: the output file.
        overwrite: whether an existing file may be replaced.
        owned: ``owned(path) -> bool``: whether an existing file is one the command wrote (only those
            are replaced); it must not raise.
        kind: what the command writes, for the messages (e.g. ``"adapted checkpoint"``).
        inputs: the command's inputs; ``out`` must not equal, contain or lie inside any of them.
        what: how the file is named in messages.
    """
    out = Path(out)
    _check_inputs(out, inputs, what)
    if out.is_symlink() or (out.exists() and not out.is_file()):
        raise OutputFolderError(f"{what} {str(out)!r}: exists and is not a plain file")
    if not out.exists():
        return
    if not overwrite:
        raise OutputFolderError(f"{what} {str(out)!r}: exists (pass --overwrite to replace it)")
    if not owned(out):
        raise OutputFolderError(f"{what} {str(out)!r}: is not a layoutmvs {kind}; refusing to replace it")


@contextmanager
def temp_sibling(path: Path, tag: str = "tmp") -> Iterator[Path]:
    """A fresh hidden sibling directory of ``path`` (``.<name>.<tag>-<pid>-<random>``) to write a folder
    into before :func:`replace_folder` renames it to ``path``; removed on exit unless it was renamed away
    (also on ``KeyboardInterrupt`` and on the ``SystemExit`` of a handled SIGTERM)."""
    path = Path(path)
    tmp = path.parent / f".{path.name}.{tag}-{os.getpid()}-{uuid.uuid4().hex[:12]}"
    tmp.mkdir()
    try:
        yield tmp
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def replace_folder(tmp: str | os.PathLike[str], path: str | os.PathLike[str]) -> None:
    """Rename the finished folder ``tmp`` to ``path``, swapping out an existing ``path`` atomically.

    An existing ``path`` is first renamed aside, ``tmp`` takes its place and only then is the old one
    deleted; if the second rename fails the old folder is put back. Callers check that ``path`` may
    be replaced (:func:`check_output`).
    """
    tmp, path = Path(tmp), Path(path)
    if not path.exists():
        os.replace(tmp, path)
        return
    old = path.parent / f".{path.name}.old-{os.getpid()}-{uuid.uuid4().hex[:12]}"
    os.replace(path, old)
    try:
        os.replace(tmp, path)
    except BaseException:
        os.replace(old, path)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged_output(
    out: str | os.PathLike[str],
    kind: str,
    overwrite: bool = False,
    inputs: Iterable[str | os.PathLike[str] | None] = (),
    what: str = "--out",
) -> Iterator[Path]:
    """Check ``out``, yield a staging folder to fill, then mark it and swap it into place.

    The check (:func:`check_output`) runs before the body and again just before the swap (something
    may have appeared meanwhile). If the body raises, or the process is interrupted, the staging folder
    is removed and ``out`` is untouched.
    """
    out = Path(out)
    inputs = list(inputs)
    check_output(out, kind, overwrite, inputs, what)
    out.parent.mkdir(parents=True, exist_ok=True)
    with temp_sibling(out, "tmp") as tmp:
        yield tmp
        write_manifest(tmp, kind)
        check_output(out, kind, overwrite, inputs, what)
        replace_folder(tmp, out)
