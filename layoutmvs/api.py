"""The Python API: a scene in, typed results out, in a few lines (``import layoutmvs as lm``).

>>> import layoutmvs as lm                                                 # doctest: +SKIP
>>> scene = lm.read_scene("my_scene")                                      # doctest: +SKIP
>>> rec = lm.reconstruct(scene, method="photometric")                      # doctest: +SKIP
>>> rec.views[0].camera_height                                             # doctest: +SKIP
>>> rooms = lm.fuse(rec)                                                   # doctest: +SKIP
>>> lm.export(rooms, "plan.dxf")                                           # doctest: +SKIP

Every function here calls the same pipeline functions as the command of the same name
(:func:`~layoutmvs.pipeline.reconstruct.reconstruct_scene`, :func:`~layoutmvs.fusion.fuse.fuse_records`,
:mod:`layoutmvs.fusion.formats`, :func:`~layoutmvs.pipeline.tour.run_tour`), with the same checks and the
same numbers for the same seed. Results are the typed records of :mod:`layoutmvs.formats.record_types`
(:class:`~layoutmvs.formats.record_types.Reconstruction`, :class:`~layoutmvs.formats.record_types.ViewRecord`)
and :class:`~layoutmvs.fusion.formats.FusedScene`. A reconstruction is written to ``out`` when given,
else to a temporary folder that lives as long as the returned object (``rec.folder``; pass ``out`` to
keep it). Bad input raises ``ValueError`` / ``FileNotFoundError`` / ``FileExistsError`` with the one-line
message the command prints.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import weakref
from pathlib import Path
from typing import Any

from layoutmvs.formats.record_types import Reconstruction
from layoutmvs.formats.scene import Scene

__all__ = ["read_scene", "read_reconstruction", "reconstruct", "fuse", "export", "tour"]

PathLike = str | os.PathLike[str]

#: The folder each scene returned by :func:`read_scene` was read from (by ``id``, while the scene lives).
_SCENE_FOLDERS: dict[int, Path] = {}


def _python_words(err: Exception) -> Exception:
    """The command's one-line message in the API's words (``out=``, ``overwrite=True``)."""
    text = str(err).replace("--out ", "out=").replace("pass --overwrite", "pass overwrite=True")
    return type(err)(text.replace("--overwrite", "overwrite=True"))


def read_scene(path: PathLike, load_images: bool = False) -> Scene:
    """The scene folder ``path`` (``scene.json``, ``rgb/``, ...) as a :class:`~layoutmvs.formats.scene.Scene`.

    Args:
        path: a scene folder (``layoutmvs import`` / ``generate`` / ``tour`` writes them).
        load_images: read every panorama's pixels now (``False``: only poses and file names; :func:`reconstruct`
            reads the images itself).
    """
    from layoutmvs.formats.folder import read_scene as _read

    scene = _read(path, load_images=load_images)
    _SCENE_FOLDERS[id(scene)] = Path(path)
    weakref.finalize(scene, _SCENE_FOLDERS.pop, id(scene), None)
    return scene


def read_reconstruction(folder: PathLike) -> Reconstruction:
    """A ``reconstruct`` or ``fuse`` output folder, read and checked (typed records)."""
    from layoutmvs.formats.records import read_reconstruction as _read

    return _read(folder)


def _scene_folder(scene: Scene | PathLike, keep: list[Any]) -> Path:
    """The folder of ``scene``: its own (read with :func:`read_scene`), or a temporary one it is written to."""
    if not isinstance(scene, Scene):
        return Path(scene)
    folder = _SCENE_FOLDERS.get(id(scene))
    if folder is not None and (folder / "scene.json").is_file():
        return folder
    from layoutmvs.formats.folder import load_panorama, write_scene

    tmp = tempfile.TemporaryDirectory(prefix="layoutmvs-scene-")
    keep.append(tmp)
    copy = dataclasses.replace(scene, panoramas=[dataclasses.replace(p) for p in scene.panoramas])
    for p in copy.panoramas:
        if p.image is None:
            load_panorama(p)
    return write_scene(copy, Path(tmp.name) / "scene")


def reconstruct(
    scene: Scene | PathLike,
    method: str = "photometric",
    *,
    out: PathLike | None = None,
    config: Any = None,
    progress: bool = False,
    **settings: Any,
) -> Reconstruction:
    """Reconstruct every panorama of ``scene`` (``layoutmvs reconstruct``).

    Args:
        scene: a :class:`~layoutmvs.formats.scene.Scene` (from :func:`read_scene`, or built in memory with its
            images) or a scene folder.
        method: ``photometric`` (default), ``learned``, ``mvsnet-pf``, ``mono``, ``mono-sp``.
        out: the output folder (kept); default a temporary folder that lives as long as the result.
        config: a whole :class:`~layoutmvs.pipeline.config.ReconstructConfig` (then ``method`` and
            ``settings`` must not be given).
        progress: show the progress bar (stderr).
        settings: :class:`~layoutmvs.pipeline.config.ReconstructConfig` fields, e.g. ``options={"height":
            256}``, ``layouts_dir=...``, ``seed=1``, ``overwrite=True`` (replace an ``out`` that layoutmvs wrote).

    Returns:
        The reconstruction (:class:`~layoutmvs.formats.record_types.Reconstruction`: ``summary``, ``views``
        (one :class:`~layoutmvs.formats.record_types.ViewRecord` per panorama), ``failed``).
    """
    from layoutmvs.pipeline.config import ReconstructConfig
    from layoutmvs.pipeline.reconstruct import reconstruct_scene

    if config is not None:
        if settings or method != "photometric":
            raise ValueError("reconstruct: give either config or method / settings, not both")
        cfg = config
    else:
        known = {f.name for f in dataclasses.fields(ReconstructConfig)}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise ValueError(f"reconstruct: unknown setting(s) {unknown}; known: {', '.join(sorted(known))}")
        cfg = ReconstructConfig(method=method, **settings)
    keep: list[Any] = []
    try:
        folder = _scene_folder(scene, keep)
        if out is None:
            tmp = tempfile.TemporaryDirectory(prefix="layoutmvs-rec-")
            keep.append(tmp)
            out = Path(tmp.name) / "reconstruction"
        try:
            reconstruct_scene(folder, out, cfg, progress=progress)
        except FileExistsError as err:  # an output folder in the way, named as a Python user writes it
            raise _python_words(err) from None
        rec = read_reconstruction(out)
    except BaseException:
        for t in keep:
            t.cleanup()
        raise
    for t in keep:
        weakref.finalize(rec, t.cleanup)
    return rec


def fuse(rec: Reconstruction | PathLike, **options: Any) -> Any:
    """Fuse a reconstruction's views into rooms (``layoutmvs fuse``, in memory).

    Args:
        rec: a :class:`~layoutmvs.formats.record_types.Reconstruction` or its folder.
        options: :func:`~layoutmvs.fusion.fuse.fuse_records`'s (``tol``, ``mode``, ``room_vote``, ...).

    Returns:
        :class:`~layoutmvs.fusion.formats.FusedScene`: ``rooms`` (``scene_layout.json``'s), ``recon``,
        ``units`` (``"m"`` or the capture's unit), ``name``, ``cameras``.
    """
    from layoutmvs.fusion.formats import FusedScene, scene_units
    from layoutmvs.fusion.fuse import fuse_records

    if not isinstance(rec, Reconstruction):
        rec = read_reconstruction(rec)
    if not rec.views:
        raise ValueError(f"{str(rec.folder)!r}: the reconstruction holds no panorama (all failed)")
    result = fuse_records(rec.views, **options)
    units, note = scene_units(rec.summary)
    name = rec.summary.scene_name or rec.folder.name
    return FusedScene(rec, list(result.scene["rooms"]), units, note, True, str(name))


def export(fused: Any, path: PathLike, format: str | None = None, overwrite: bool = False) -> Path:
    """Write a fused scene as GLB, PLY, DXF or GeoJSON (``layoutmvs export``); the format from ``format`` or
    ``path``'s suffix. ``fused``: :func:`fuse`'s result, or a ``fuse`` output folder. Returns ``path``."""
    from layoutmvs.fusion.formats import FusedScene, export_data, format_of, read_fused, written_by_export
    from layoutmvs.io.outdir import write_output_file

    fmt = format_of(format, path)
    if not isinstance(fused, FusedScene):
        fused = read_fused(fused)
    inputs = [p for p in fused.inputs if Path(p).exists()]  # the fused folder and the scene folder it names
    try:
        return write_output_file(
            path,
            export_data(fused, fmt),
            overwrite=overwrite,
            owned=written_by_export,
            kind=f"{fmt} export",
            inputs=inputs,
            what="export",
        )
    except FileExistsError as err:
        raise _python_words(err) from None


def tour(panos_dir: PathLike, poses: PathLike, out: PathLike, **settings: Any) -> dict[str, Any]:
    """``layoutmvs tour``: import, adapt, reconstruct, fuse and report into the tour folder ``out`` (resumable).

    ``settings``: :class:`~layoutmvs.pipeline.tour.TourConfig` fields (``reconstruct=ReconstructConfig(...)``,
    ``adapt=False``, ``report=False``, ...). Returns the tour's summary (``out/tour.json``).
    """
    from layoutmvs.pipeline.tour import TourConfig, run_tour

    return run_tour(panos_dir, poses, out, TourConfig(**settings))
