"""The tour folder's record, ``tour.json``: reading and checking it, the fingerprints of a step's inputs, and
whether a step's folder is complete (docs/design.md, "Tour folder"). :mod:`~layoutmvs.pipeline.tour` runs the
steps."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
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
    "TourInputs",
    "TourResult",
    "TourStep",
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


@dataclass(frozen=True)
class TourStep:
    """One step's entry of ``tour.json`` (``steps.<step>``).

    Attributes:
        status: ``"done"`` (this run or an earlier one ran it) or ``"skipped"``.
        line: what the step did, one line.
        fingerprint: the SHA-256 of its settings and inputs (``None``: an import skipped for a scene folder).
        seconds: how long it ran (``None`` where the entry has none).
        figures: the step's own fields, read-only (``panoramas``, ``scale``, ``decision``,
            ``checkpoint_sha256``, ``camera_heights``, ``failed``, ``warnings``, ``rooms``, ``index``, ...;
            docs/design.md, "Tour folder").
    """

    status: str
    line: str
    fingerprint: str | None = None
    seconds: float | None = None
    figures: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "figures", MappingProxyType(dict(self.figures)))

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> TourStep:
        """The entry as :func:`check_tour_json` accepted it (``seconds`` that is not a number stays a figure)."""
        seconds = data.get("seconds")
        number = isinstance(seconds, int | float) and not isinstance(seconds, bool)
        known = ("status", "line", "fingerprint", "seconds") if number else ("status", "line", "fingerprint")
        return cls(
            status=data["status"],
            line=data["line"],
            fingerprint=data.get("fingerprint"),
            seconds=seconds if number else None,
            figures={k: v for k, v in data.items() if k not in known},
        )

    def to_json(self) -> dict[str, Any]:
        """The entry as ``tour.json`` holds it (``fingerprint`` and ``seconds`` only where known)."""
        out: dict[str, Any] = {"status": self.status, "line": self.line}
        if self.fingerprint is not None:
            out["fingerprint"] = self.fingerprint
        if self.seconds is not None:
            out["seconds"] = self.seconds
        return {**out, **self.figures}


@dataclass(frozen=True)
class TourInputs:
    """``tour.json``'s ``inputs``: the panorama folder and POSES (both resolved) and what POSES is
    (``"poses"``, ``"colmap"``, ``"opensfm"``, ``"scene"`` or ``"register"``: none given)."""

    panos_dir: str
    poses: str | None
    source: str

    def to_json(self) -> dict[str, str | None]:
        return {"panos_dir": self.panos_dir, "poses": self.poses, "source": self.source}


@dataclass(frozen=True, repr=False)
class TourResult:
    """A finished tour (:func:`~layoutmvs.pipeline.tour.run_tour`, ``lm.tour``): ``tour.json``, typed, and
    the steps this call ran.

    Attributes:
        steps: step name -> :class:`TourStep`, in :data:`STEPS` order (``report`` absent with
            ``report=False``).
        inputs: :class:`TourInputs`.
        scene: the scene folder the tour reconstructed.
        outputs: step -> its folder, for the steps that are ``"done"``.
        exit_code: 3 when some panoramas failed or had no pose, else 0.
        ran: the steps this call ran (not in the file: a rerun that ran none leaves it as it was).
    """

    steps: Mapping[str, TourStep]
    inputs: TourInputs
    scene: str
    outputs: Mapping[str, str]
    exit_code: int
    ran: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "steps", MappingProxyType(dict(self.steps)))
        object.__setattr__(self, "outputs", MappingProxyType(dict(self.outputs)))
        object.__setattr__(self, "ran", tuple(self.ran))

    def to_json(self) -> dict[str, Any]:
        """``tour.json``'s record with ``ran`` added (what ``layoutmvs tour --json`` prints)."""
        return {
            "written_by": WRITTEN_BY,
            "version": VERSION,
            "steps": {name: step.to_json() for name, step in self.steps.items()},
            "inputs": self.inputs.to_json(),
            "scene": self.scene,
            "outputs": dict(self.outputs),
            "exit_code": self.exit_code,
            "ran": list(self.ran),
        }

    def __repr__(self) -> str:
        steps = ", ".join(f"{name}: {step.status}" for name, step in self.steps.items())
        ran = ", ".join(self.ran) or "none (up to date)"
        return f"TourResult(scene={self.scene!r}, steps={{{steps}}}, ran: {ran}, exit_code={self.exit_code})"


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
