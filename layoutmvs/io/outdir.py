"""Output folders and files that are complete or absent, and ``--overwrite`` that replaces only what layoutmvs wrote.

A folder is built in a hidden sibling (:func:`temp_sibling`) and renamed into place when complete
(:func:`replace_folder`), its last file the manifest :data:`MANIFEST`; :func:`check_output` decides what
``--overwrite`` may replace (a folder of the same kind holding only its listed files, never an input);
:func:`remove_stale_staging` clears what a killed run left (:data:`STAGING_MARKER`); :func:`staged_output`
bundles the sequence under the output's lock (:mod:`layoutmvs.io.lock`). One-file outputs go through
:func:`write_output_file` (:func:`check_output_file`, a predicate such as :func:`json_written_by`), a
user's document through :func:`update_file`. The rules are docs/design.md's, section "Output folders and
``--overwrite``".
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import stat
import sys
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .atomic import NoPlainFileError, atomic_write
from .filekind import mode_kind

__all__ = [
    "MANIFEST",
    "STAGING_MARKER",
    "OutputFolderError",
    "check_inputs",
    "check_output",
    "check_output_file",
    "json_written_by",
    "read_manifest",
    "pid_gone",
    "remove_stale_staging",
    "write_manifest",
    "write_output_file",
    "read_user_file",
    "update_file",
    "staged_output",
    "temp_sibling",
    "replace_folder",
]

#: The manifest file that marks a folder as written by layoutmvs.
MANIFEST = ".layoutmvs-output.json"
#: The first file of every staging folder (who made it); removed once the folder is in place.
STAGING_MARKER = ".layoutmvs-staging"
_VERSION = 2
_STAGING_NAME = re.compile(r"\.(?P<name>.+)\.(?P<tag>tmp|old)-(?P<pid>[0-9]{1,10})-(?P<hex>[0-9a-f]{12})")
_LOCK_FILE = re.compile(r"\.(?:.+\.)?layoutmvs\.lock")  # data.lock.LOCK_NAME (no import: lock imports us)
_OWNED_MAX_BYTES = 256 * 2**20  # a file larger than this is never read to decide whether it is ours

Inputs = Iterable[str | os.PathLike[str] | None]


class OutputFolderError(FileExistsError):
    """An output folder or file cannot be written (it exists, is not ours, or would touch an input)."""


def _listing(folder: Path) -> tuple[list[str], list[str], list[str]]:
    """``(files, dirs, others)`` under ``folder``, relative posix paths; ``others`` are links and special files."""
    files: list[str] = []
    dirs: list[str] = []
    others: list[str] = []
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=False):
        base = Path(dirpath)
        for d in list(dirnames):
            rel = (base / d).relative_to(folder).as_posix()
            if (base / d).is_symlink():
                others.append(rel)
                dirnames.remove(d)
            else:
                dirs.append(rel)
        for f in filenames:
            p = base / f
            rel = p.relative_to(folder).as_posix()
            if p.is_symlink() or not p.is_file():
                others.append(rel)
            else:
                files.append(rel)
    return sorted(files), sorted(dirs), sorted(others)


def read_manifest(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """The manifest of ``folder`` (``None`` when absent or unreadable)."""
    path = Path(folder) / MANIFEST
    if not path.is_file() or path.is_symlink():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("files"), list):
        return None
    if not isinstance(data.get("layoutmvs_output"), str):
        return None
    if not all(isinstance(f, str) for f in data["files"]):
        return None
    if "dirs" in data and not (isinstance(data["dirs"], list) and all(isinstance(d, str) for d in data["dirs"])):
        return None
    return data


def write_manifest(folder: str | os.PathLike[str], kind: str) -> list[str]:
    """List every file and folder under ``folder`` in its manifest (written last); returns the listed files."""
    folder = Path(folder)
    files, dirs, others = _listing(folder)
    if others:
        raise OutputFolderError(f"{folder}: holds links or special files {others[:3]}; refusing to mark it")
    files = [f for f in files if f not in (MANIFEST, STAGING_MARKER)]
    body = {"layoutmvs_output": kind, "version": _VERSION, "files": files, "dirs": dirs}
    (folder / MANIFEST).write_text(json.dumps(body, indent=1) + "\n", encoding="utf-8")
    return files


def _inside(a: Path, b: Path) -> bool:
    """``a`` equals ``b`` or lies inside it (resolved paths)."""
    return a == b or b in a.parents


def check_inputs(out: Path, inputs: Inputs, what: str, noun: str = "folder") -> None:
    """Raise :class:`OutputFolderError` (one line) when ``out`` is, holds or lies inside one of ``inputs``, or is a
    hard link to one (``noun``: what to choose instead, in the message)."""
    o = out.resolve()
    for inp in inputs:
        if inp is None:
            continue
        i = Path(inp).resolve()
        same = o == i
        if not same and out.exists() and Path(inp).exists():
            try:
                same = os.path.samefile(out, inp)  # a hard link to the input
            except OSError:
                same = False
        if same or _inside(o, i):
            rel = "is" if same else "lies inside"
            raise OutputFolderError(f"{what} {str(out)!r}: {rel} the input {str(inp)!r}; choose another {noun}")
        if _inside(i, o):
            raise OutputFolderError(f"{what} {str(out)!r}: contains the input {str(inp)!r}; choose another {noun}")


def _stray_dirs(dirs: list[str], manifest: dict[str, Any], stray_files: list[str]) -> list[str]:
    """Folders neither listed in the manifest nor holding a listed file (shown only when no stray file
    under them is named already)."""
    ok = {str(d) for d in manifest.get("dirs", [])}
    for f in manifest["files"]:
        ok.update(p.as_posix() for p in Path(str(f)).parents if p.as_posix() != ".")
    stray = [d for d in dirs if d not in ok]
    return [d + "/" for d in stray if not any(f.startswith(d + "/") for f in stray_files)]


def check_output(
    out: str | os.PathLike[str],
    kind: str,
    overwrite: bool,
    inputs: Inputs = (),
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
    check_inputs(out, inputs, what)
    other = _kind_of(out)
    if other is not None and other != "a folder":
        raise OutputFolderError(f"{what} {str(out)!r}: exists and is {other}, not a folder; refusing to write there")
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
    files, dirs, others = _listing(out)
    listed = {str(f) for f in manifest["files"]} | {MANIFEST}
    # a marker left by a swap killed midway, and the lock files of killed runs (data.lock) are ours
    stray_files = sorted(f for f in set(files) - listed - {STAGING_MARKER} if not _LOCK_FILE.fullmatch(Path(f).name))
    stray = stray_files + _stray_dirs(dirs, manifest, stray_files) + others
    if stray:
        more = f" and {len(stray) - 3} more" if len(stray) > 3 else ""
        raise OutputFolderError(
            f"{what} {str(out)!r}: holds files or folders layoutmvs did not write ({', '.join(stray[:3])}{more}); "
            "refusing to replace it"
        )
    missing = sorted(listed - set(files))
    if missing:
        raise OutputFolderError(
            f"{what} {str(out)!r}: was changed since layoutmvs wrote it (missing {', '.join(missing[:3])}); "
            "refusing to replace it"
        )


# ------------------------------------------------------------------------------------------- single files


def json_written_by(path: str | os.PathLike[str], written_by: str) -> bool:
    """Whether ``path`` is a JSON object whose ``"written_by"`` is ``written_by`` (never raises)."""
    try:
        p = Path(path)
        if p.is_symlink() or not p.is_file() or p.stat().st_size > _OWNED_MAX_BYTES:
            return False
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return False
    return isinstance(data, dict) and data.get("written_by") == written_by


def _kind_of(out: Path) -> str | None:
    """What an existing path that is not a plain file is (``None`` for a plain file or nothing)."""
    try:
        mode = out.lstat().st_mode
    except FileNotFoundError:
        return None
    if stat.S_ISREG(mode):
        return None
    kind = mode_kind(mode)
    return "not a plain file" if kind == "a special file" else kind


def check_output_file(
    out: str | os.PathLike[str],
    overwrite: bool,
    owned: Callable[[Path], bool],
    kind: str,
    inputs: Inputs = (),
    what: str = "--out",
) -> None:
    """Raise :class:`OutputFolderError` (one line) unless the single output file ``out`` may be written.

    Args:
        out: the output file.
        overwrite: whether an existing file may be replaced.
        owned: ``owned(path) -> bool``: whether an existing plain file is one the command wrote (only
            those are replaced); an exception it raises counts as "no".
        kind: what the command writes, for the messages (e.g. ``"adapted checkpoint"``).
        inputs: the command's inputs (files or folders); ``out`` must not be one, nor lie inside one.
        what: how the file is named in messages.
    """
    out = Path(out)
    if str(out) in ("", "."):
        raise OutputFolderError(f"{what}: empty path; name the file to write")
    check_inputs(out, inputs, what, "file")
    other = _kind_of(out)
    if other is not None:
        raise OutputFolderError(f"{what} {str(out)!r}: exists and is {other}, not a plain file; refusing to write it")
    if not out.exists():
        return
    if not overwrite:
        raise OutputFolderError(f"{what} {str(out)!r}: exists (pass --overwrite to replace it)")
    try:
        mine = bool(owned(out))
    except Exception:  # a predicate that cannot read the file: not ours
        mine = False
    if not mine:
        raise OutputFolderError(f"{what} {str(out)!r}: is not a layoutmvs {kind}; refusing to replace it")


def write_output_file(
    out: str | os.PathLike[str],
    data: str | bytes | Callable[[Path], object],
    *,
    overwrite: bool,
    owned: Callable[[Path], bool],
    kind: str,
    inputs: Inputs = (),
    what: str = "--out",
    suffix: str = "",
) -> Path:
    """Write the single output file ``out`` atomically, after :func:`check_output_file`.

    Args:
        out: the file.
        data: its text (UTF-8), its bytes, or ``writer(tmp_path)`` that writes the file at ``tmp_path``
            (e.g. a checkpoint writer).
        overwrite, owned, kind, inputs, what: see :func:`check_output_file` (checked before and again
            just before the rename).
        suffix: the temporary file's suffix (for writers that insist on one, e.g. ``.safetensors``).

    Returns:
        ``out``.
    """
    # lazy: imported where it is used: a module-level import would load it (or make a cycle) for every importer
    from layoutmvs.io.lock import output_lock

    out = Path(out)
    inputs = list(inputs)
    check_output_file(out, overwrite, owned, kind, inputs, what)
    out.parent.mkdir(parents=True, exist_ok=True)
    with output_lock(out, what):
        _write_file_locked(out, data, overwrite, owned, kind, inputs, what, suffix)
    return out


def _write_file_locked(
    out: Path, data: str | bytes | Callable[[Path], object], overwrite: bool, owned: Callable[[Path], bool],
    kind: str, inputs: list[str | os.PathLike[str] | None], what: str, suffix: str,
) -> None:  # fmt: skip
    check_output_file(out, overwrite, owned, kind, inputs, what)  # another run may have written it meanwhile

    def last_check(_tmp: Path) -> None:  # something may have appeared meanwhile
        check_output_file(out, overwrite, owned, kind, inputs, what)

    try:
        atomic_write(out, data, suffix=suffix, before_replace=last_check)
    except NoPlainFileError:
        raise OutputFolderError(f"{what} {str(out)!r}: the writer left no plain file") from None


def read_user_file(
    path: str | os.PathLike[str], inputs: Inputs = (), what: str = "--update", max_bytes: int = 64 * 2**20
) -> bytes:
    """The bytes of a user's document that :func:`update_file` will rewrite: a plain file (never a link,
    a FIFO, a device: refused before it is opened), not an input, at most ``max_bytes``.

    Raises:
        OutputFolderError: an input, a link or special file; FileNotFoundError: no such file.
    """
    path = Path(path)
    check_inputs(path, inputs, what, "file")
    other = _kind_of(path)
    if other is not None:
        raise OutputFolderError(f"{what} {str(path)!r}: is {other}, not a plain file; refusing to rewrite it")
    if not path.exists():
        raise FileNotFoundError(f"{what}: no file {str(path)!r}")
    if path.stat().st_size > max_bytes:
        raise OutputFolderError(f"{what} {str(path)!r}: larger than {max_bytes >> 20} MiB; refusing to rewrite it")
    return path.read_bytes()


def update_file(
    path: str | os.PathLike[str], expected: bytes, data: bytes, inputs: Inputs = (), what: str = "--update"
) -> Path:
    """Replace the content of the user's file ``path`` (read as ``expected``) by ``data``, atomically.

    Only a plain file (no link, no special file), never an input; the new file keeps the old one's
    permission bits (and owner, where allowed); refused when the file changed since it was read
    (someone else edited it). A hard link to the file keeps the old content (the name is replaced).
    """
    path = Path(path)
    check_inputs(path, inputs, what, "file")
    other = _kind_of(path)
    if other is not None:
        raise OutputFolderError(f"{what} {str(path)!r}: is {other}, not a plain file; refusing to rewrite it")
    st = path.stat()

    def keep_owner_and_check(tmp: Path) -> None:
        if hasattr(os, "chown") and (st.st_uid, st.st_gid) != (os.geteuid(), os.getegid()):
            try:  # keep the owner where we may (root editing a user's file)
                os.chown(tmp, st.st_uid, st.st_gid)
            except OSError:
                pass
        os.chmod(tmp, stat.S_IMODE(st.st_mode))
        if _kind_of(path) is not None or path.read_bytes() != expected:
            raise OutputFolderError(f"{what} {str(path)!r}: changed while the table was made; run again")

    atomic_write(path, data, mode=0o600, before_replace=keep_owner_and_check)
    return path


# ------------------------------------------------------------------------------------------- staging


def _pid_namespace() -> int | None:
    try:
        return os.stat("/proc/self/ns/pid").st_ino
    except OSError:
        return None


def _marker_body() -> dict[str, Any]:
    return {"pid": os.getpid(), "host": socket.gethostname(), "pidns": _pid_namespace(), "time": time.time()}


def pid_gone(pid: int) -> bool:
    """Whether no process ``pid`` exists (a process we may not signal is alive)."""
    if pid <= 0 or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:  # PermissionError: someone else's live process
        return False
    return False


def _plain_tree(folder: Path) -> bool:
    """``folder`` is a real folder holding only plain files and folders."""
    if folder.is_symlink() or not folder.is_dir():
        return False
    _files, _dirs, others = _listing(folder)
    return not others


def _stale_marker(folder: Path, pid: int, locked: bool = False) -> bool:
    """The staging marker of ``folder`` names ``pid`` of this host (and pid namespace), and it is gone (or
    ``locked``: we hold the output's lock, which every writer of its staging folders holds while it runs)."""
    path = folder / STAGING_MARKER
    if path.is_symlink() or not path.is_file():
        return False
    try:
        body = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError):
        return False
    if not isinstance(body, dict) or body.get("pid") != pid or body.get("host") != socket.gethostname():
        return False
    if body.get("pidns") is not None and body.get("pidns") != _pid_namespace():
        return False
    return locked or pid_gone(pid)


def remove_stale_staging(out: str | os.PathLike[str], locked: bool = False) -> list[str]:
    """Remove the staging folders of ``out`` left by killed runs and put back a previous output that an
    interrupted swap left aside (see the module docstring); one stderr line each. Returns the lines.

    ``locked``: the caller holds ``out``'s lock (:func:`~layoutmvs.io.lock.output_lock`), so no live run is
    writing a staging folder of ``out`` and its writer's pid need not be gone: a killed writer's process
    can outlive its lock for a moment (a zombie not yet reaped)."""
    out = Path(out)
    parent = out.parent
    if not parent.is_dir():
        return []
    found = []
    try:
        names = sorted(os.listdir(parent))
    except OSError:
        return []
    for name in names:
        m = _STAGING_NAME.fullmatch(name)
        if m and m["name"] == out.name:
            found.append((m["tag"] != "old", parent / name, int(m["pid"])))  # ".old-" first
    lines = []
    for _is_tmp, folder, pid in sorted(found, key=lambda t: (t[0], str(t[1]))):
        try:
            if not _is_tmp:
                if not _plain_tree(folder) or read_manifest(folder) is None or not (locked or pid_gone(pid)):
                    continue
                if os.path.lexists(out):
                    shutil.rmtree(folder)
                    lines.append(f"removed a previous output left aside by a killed run (pid {pid}): {folder}")
                else:
                    os.replace(folder, out)
                    (out / STAGING_MARKER).unlink(missing_ok=True)
                    lines.append(f"put back the previous output that a killed run (pid {pid}) had left aside: {out}")
            elif _plain_tree(folder) and _stale_marker(folder, pid, locked):
                shutil.rmtree(folder)
                lines.append(f"removed a staging folder left by a killed run (pid {pid}): {folder}")
        except OSError:  # not ours to fight over (permissions, a race with another run): leave it
            continue
    for line in lines:
        print(f"layoutmvs: {line}", file=sys.stderr)
    return lines


@contextmanager
def temp_sibling(path: Path, tag: str = "tmp") -> Iterator[Path]:
    """A fresh hidden sibling directory of ``path`` (``.<name>.<tag>-<pid>-<random>``) to write a folder
    into before :func:`replace_folder` renames it to ``path``; its first file is :data:`STAGING_MARKER`.
    Removed on exit unless it was renamed away (also on ``KeyboardInterrupt`` and on the exception of a
    handled SIGTERM / SIGHUP / ...)."""
    path = Path(path)
    tmp = path.parent / f".{path.name}.{tag}-{os.getpid()}-{uuid.uuid4().hex[:12]}"
    tmp.mkdir()
    try:
        (tmp / STAGING_MARKER).write_text(json.dumps(_marker_body()) + "\n", encoding="utf-8")
        yield tmp
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def replace_folder(tmp: str | os.PathLike[str], path: str | os.PathLike[str]) -> None:
    """Rename the finished folder ``tmp`` to ``path``, swapping out an existing ``path`` atomically.

    An existing ``path`` is first renamed aside, ``tmp`` takes its place and only then is the old one
    deleted; if the second rename fails the old folder is put back. The staging marker is removed once
    the folder is in place. Callers check that ``path`` may be replaced (:func:`check_output`).
    """
    tmp, path = Path(tmp), Path(path)
    if not path.exists():
        os.replace(tmp, path)
    else:
        old = path.parent / f".{path.name}.old-{os.getpid()}-{uuid.uuid4().hex[:12]}"
        os.replace(path, old)
        try:
            os.replace(tmp, path)
        except BaseException:
            os.replace(old, path)
            raise
        shutil.rmtree(old, ignore_errors=True)
    (path / STAGING_MARKER).unlink(missing_ok=True)


@contextmanager
def staged_output(
    out: str | os.PathLike[str],
    kind: str,
    overwrite: bool = False,
    inputs: Inputs = (),
    what: str = "--out",
) -> Iterator[Path]:
    """Check ``out``, yield a staging folder to fill, then mark it and swap it into place.

    Leftovers of killed runs of the same output are cleaned first (:func:`remove_stale_staging`). The
    check (:func:`check_output`) runs before the body and again just before the swap (something may
    have appeared meanwhile). If the body raises, or the process is interrupted, the staging folder is
    removed and ``out`` is untouched.
    """
    # lazy: imported where it is used: a module-level import would load it (or make a cycle) for every importer
    from layoutmvs.io.lock import output_lock

    out = Path(out)
    inputs = list(inputs)
    check_output(out, kind, overwrite, inputs, what)  # refuses an input before anything is touched
    out.parent.mkdir(parents=True, exist_ok=True)
    with output_lock(out, what):  # one writer at a time (data.lock), for the whole run
        remove_stale_staging(out, locked=True)
        check_output(out, kind, overwrite, inputs, what)  # a previous output may have been put back
        with temp_sibling(out, "tmp") as tmp:
            yield tmp
            write_manifest(tmp, kind)
            check_output(out, kind, overwrite, inputs, what)
            replace_folder(tmp, out)
