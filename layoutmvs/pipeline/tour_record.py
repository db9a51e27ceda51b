"""The tour folder's record, ``tour.json``: reading and checking it, the fingerprints of a step's inputs, and
whether a step's folder is complete (docs/design.md, "Tour folder"). :mod:`~layoutmvs.pipeline.tour` runs the
steps."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from layoutmvs.io.jsonfile import read_json_file
from layoutmvs.io.outdir import OutputFolderError, check_inputs, json_written_by, read_manifest

__all__ = [
    "FOLDERS",
    "MAX_LISTED",
    "STEPS",
    "SUMMARY",
    "VERSION",
    "WRITTEN_BY",
    "check_tour_folder",
    "check_tour_json",
    "digest",
    "listing",
    "read_tour",
    "step_complete",
]

#: ``"written_by"`` of ``tour.json``.
WRITTEN_BY = "layoutmvs tour"
#: The steps in order, and each one's folder (or file) under the tour folder.
STEPS = ("import", "adapt", "reconstruct", "fuse", "report")
FOLDERS = {"import": "scene", "adapt": "adapt", "reconstruct": "reconstruction", "fuse": "fused", "report": "report"}
SUMMARY = "tour.json"
VERSION = 1
MAX_LISTED = 200_000  # files listed for an input fingerprint


def digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode("utf-8")).hexdigest()


def listing(folder: Path | None) -> list[list[Any]] | None:
    """Names, sizes and modification times of the files under ``folder`` (what a change to it changes)."""
    if folder is None:
        return None
    out: list[list[Any]] = []
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        for name in sorted(files):
            p = Path(root) / name
            try:
                st = p.stat()
            except OSError:
                continue
            out.append([str(p.relative_to(folder)), st.st_size, st.st_mtime_ns])
            if len(out) > MAX_LISTED:
                raise ValueError(f"{str(folder)!r}: holds more than {MAX_LISTED} files; give a folder of panoramas")
    return out


def step_complete(folder: Path, kind: str) -> bool:
    """Whether ``folder`` is a whole layoutmvs output of ``kind`` (its manifest's files all there)."""
    manifest = read_manifest(folder)
    if manifest is None or manifest.get("layoutmvs_output") != kind:
        return False
    return all((folder / f).is_file() for f in manifest["files"])


def read_tour(out: str | os.PathLike[str]) -> dict[str, Any] | None:
    """``DIR/tour.json`` when ``DIR`` is a tour folder, ``None`` when it holds none; raises on another's file."""

    path = Path(out) / SUMMARY
    if not path.exists():
        return None
    if not json_written_by(path, WRITTEN_BY):
        try:  # truncated or damaged: say so, not "another program's file"
            read_json_file(path, "tour.json")
        except ValueError as err:
            raise ValueError(f"{path}: truncated or not valid JSON; remove it to start afresh ({err})") from None
        raise OutputFolderError(f"{str(path)!r}: was not written by layoutmvs tour; refusing to use {str(out)!r}")
    data: dict[str, Any] = read_json_file(path, "tour.json")  # check_tour_json checks it is a dict
    if data.get("version") != VERSION:
        return {"steps": {}}
    check_tour_json(data, path)
    return data


def check_tour_json(data: dict[str, Any], path: Path) -> None:
    """``ValueError`` naming ``path`` and the field unless ``steps`` has the shape this module writes."""
    steps = data.get("steps")
    if not isinstance(steps, dict):
        raise ValueError(f"{path}: steps: expected an object of steps, got {type(steps).__name__}")
    for name, entry in steps.items():
        where = f"{path}: steps.{ascii(name)[1:-1][:40]}"
        if name not in STEPS or not isinstance(entry, dict):
            raise ValueError(f"{where}: expected an object of one of the steps {', '.join(STEPS)}")
        for key in ("status", "line", "fingerprint"):
            if not isinstance(entry.get(key, "" if key == "fingerprint" else None), str):
                raise ValueError(f"{where}.{key}: missing or not a string")


def check_tour_folder(out: Path, inputs: list[Path]) -> dict[str, Any] | None:
    """The previous ``tour.json`` (or ``None``) of a tour folder that may be written; raises (one line) if not."""
    check_inputs(out, inputs, "--out")
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise OutputFolderError(f"--out {str(out)!r}: exists and is not a folder")
    if not out.exists() or not any(out.iterdir()):
        return None
    previous = read_tour(out)
    if previous is None:
        raise OutputFolderError(
            f"--out {str(out)!r}: exists, is not empty and is not a tour folder (no {SUMMARY}); refusing to use it"
        )
    known = {SUMMARY, *FOLDERS.values()}
    stray = sorted(p.name for p in out.iterdir() if p.name not in known and not p.name.startswith("."))
    if stray:
        raise OutputFolderError(
            f"--out {str(out)!r}: holds files layoutmvs tour did not write ({', '.join(stray[:3])}); refusing to use it"
        )
    return previous
