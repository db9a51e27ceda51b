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
import hashlib
import os
import tempfile
import weakref
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from layoutmvs.errors import InputError
from layoutmvs.formats.record_types import Reconstruction
from layoutmvs.formats.scene import Panorama, Scene

if TYPE_CHECKING:
    from layoutmvs.pipeline.register_record import Registration
    from layoutmvs.pipeline.tour_record import TourResult

__all__ = [
    "SceneEditedError",
    "read_scene",
    "read_reconstruction",
    "reconstruct",
    "fuse",
    "export",
    "tour",
    "register",
]

PathLike = str | os.PathLike[str]

#: Each scene returned by :func:`read_scene` (by ``id``, while the scene lives): its folder, the scene's
#: fingerprint then (:func:`_fingerprint`) and its files' ``(size, mtime)`` then (:func:`_file_stamps`).
_SCENE_FOLDERS: dict[int, tuple[Path, dict[str, str | int | None], dict[str, tuple[int, int] | None]]] = {}
#: The panorama's arrays a fingerprint holds (each ``None`` until loaded).
_ARRAYS = ("image", "semantic", "depth", "layout_depth")


class SceneEditedError(InputError):
    """A scene from :func:`read_scene` no longer matches its folder (edited in memory, or the folder on disk)."""


def _digest(value: Any) -> str:
    """A short hash of ``value``: arrays by dtype, shape and bytes; dataclasses, mappings and lists by part."""
    h = hashlib.sha256()

    def feed(v: Any) -> None:
        if isinstance(v, np.ndarray):
            a = np.ascontiguousarray(v)
            h.update(f"nd:{a.dtype.str}:{a.shape}:".encode())
            h.update(a.tobytes())
        elif dataclasses.is_dataclass(v) and not isinstance(v, type):
            h.update(f"dc:{type(v).__name__}:".encode())
            for f in dataclasses.fields(v):
                h.update(f.name.encode())
                feed(getattr(v, f.name))
        elif isinstance(v, dict):
            h.update(b"{")
            for k in sorted(v, key=str):
                h.update(repr(k).encode())
                feed(v[k])
            h.update(b"}")
        elif isinstance(v, list | tuple):
            h.update(b"[")
            for x in v:
                feed(x)
            h.update(b"]")
        else:
            h.update(f"{type(v).__name__}:{v!r};".encode())

    feed(value)
    return h.hexdigest()[:20]


def _fingerprint(scene: Scene) -> dict[str, str | int | None]:
    """What :func:`reconstruct` would read from the scene's folder, as the object holds it: field path -> hash
    (``None`` for an array not loaded). The counts come before the fields, so the first difference names it."""
    fp: dict[str, str | int | None] = {"name": scene.name, "units": scene.units, "metadata": _digest(scene.metadata)}
    fp["panoramas"] = len(scene.panoramas)
    fp["rooms"] = len(scene.rooms)
    for i, p in enumerate(scene.panoramas):
        f = f"panoramas[{i}]"
        fp[f"{f}.id"] = p.id
        fp[f"{f}.T_world_cam"] = _digest(np.asarray(p.T_world_cam, dtype=np.float64))
        fp[f"{f}.room"] = p.room
        fp[f"{f}.image_path"] = None if p.image_path is None else str(p.image_path)
        for kind in _ARRAYS:
            arr = getattr(p, kind)
            fp[f"{f}.{kind}"] = None if arr is None else _digest(np.asarray(arr))
        fp[f"{f}.extras"] = _digest(p.extras)
        fp[f"{f}.layout"] = _digest(p.layout)
        fp[f"{f}.layout_info"] = _digest(p.layout_info)
    for j, r in enumerate(scene.rooms):
        f = f"rooms[{j}]"
        fp[f"{f}.id"] = r.id
        fp[f"{f}.floor_z"] = _digest(float(r.floor_z))
        fp[f"{f}.ceiling_z"] = _digest(float(r.ceiling_z))
        fp[f"{f}.floor_polygon"] = _digest(np.asarray(r.floor_polygon, dtype=np.float64))
    return fp


def _file_stamps(folder: Path, scene: Scene) -> dict[str, tuple[int, int] | None]:
    """``(size, mtime_ns)`` of ``scene.json`` and every panorama's files (``None``: missing)."""
    files = [folder / "scene.json"]
    for p in scene.panoramas:
        files += [Path(p.image_path)] if p.image_path is not None else []
        files += [Path(x) for x in p.files.values()]
    stamps: dict[str, tuple[int, int] | None] = {}
    for path in files:
        try:
            st = path.stat()
            stamps[str(path)] = (st.st_size, st.st_mtime_ns)
        except OSError:
            stamps[str(path)] = None
    return stamps


def _loaded_from_file(p: Panorama, kind: str) -> str | None:
    """The hash of ``kind`` as the panorama's own files hold it (an array the user loaded after read_scene)."""
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.folder import load_panorama

    fresh = Panorama(id=p.id, T_world_cam=np.eye(4), image_path=p.image_path, files=dict(p.files))
    try:
        arr = getattr(load_panorama(fresh), kind)
    except (OSError, ValueError):
        return None
    return None if arr is None else _digest(np.asarray(arr))


def _edited_field(scene: Scene, then: dict[str, Any]) -> str | None:
    """The first field of ``scene`` that differs from its fingerprint ``then`` (see :func:`_fingerprint`)."""
    now = _fingerprint(scene)
    for key in ("panoramas", "rooms"):
        if now[key] != then[key]:
            return f"{key}: {then[key]} at read_scene, {now[key]} now"
    for key, value in now.items():
        old = then.get(key)
        if value == old:
            continue
        kind = key.rpartition(".")[2]
        if kind in _ARRAYS:
            if value is None:  # dropped: the folder's own is read
                continue
            if old is None:  # loaded since: the folder's own, unless it was replaced
                i = int(key[len("panoramas[") : key.index("]")])
                if _loaded_from_file(scene.panoramas[i], kind) == value:
                    continue
        return key
    return None


def _check_unedited(scene: Scene, folder: Path, then: dict[str, Any], stamps: dict[str, Any]) -> None:
    """Raise :class:`SceneEditedError` unless ``scene`` is still what :func:`read_scene` read from ``folder``."""
    edited = _edited_field(scene, then)
    if edited is not None:
        raise SceneEditedError(
            f"{str(folder)!r}: the scene was edited in memory ({edited}) since read_scene, and reconstruct reads "
            "the folder: write it with layoutmvs.formats.folder.write_scene(scene, new_folder) and pass that "
            "folder, or read the folder again"
        )
    changed = [p for p, st in _file_stamps(folder, scene).items() if st != stamps.get(p)]
    if changed:
        raise SceneEditedError(
            f"{str(folder)!r}: the scene folder changed on disk since read_scene ({changed[0]}): "
            "read it again with read_scene, or pass the folder"
        )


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
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.folder import read_scene as _read

    scene = _read(path, load_images=load_images)
    folder = Path(path).absolute()
    _SCENE_FOLDERS[id(scene)] = (folder, _fingerprint(scene), _file_stamps(folder, scene))
    weakref.finalize(scene, _SCENE_FOLDERS.pop, id(scene), None)
    return scene


def read_reconstruction(folder: PathLike) -> Reconstruction:
    """A ``reconstruct`` or ``fuse`` output folder, read and checked (typed records)."""
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
    from layoutmvs.formats.reconstruction_io import read_reconstruction as _read

    return _read(folder)


def _scene_folder(scene: Scene | PathLike, keep: list[Any]) -> Path:
    """The folder of ``scene``: its own (read with :func:`read_scene`), or a temporary one it is written to."""
    if not isinstance(scene, Scene):
        return Path(scene)
    known = _SCENE_FOLDERS.get(id(scene))
    if known is not None:
        folder, then, stamps = known
        _check_unedited(scene, folder, then, stamps)
        return folder
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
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
            images) or a scene folder. A scene from :func:`read_scene` is reconstructed from its folder, so it
            must still hold what was read: an edit in memory (a pose, a panorama removed, the units, a room,
            the pixels) or a change of the folder on disk since raises :class:`SceneEditedError` naming the
            field (write the edited scene with :func:`~layoutmvs.formats.folder.write_scene` and pass that
            folder). Loading the folder's own images is no edit.
        method: ``photometric`` (default), ``learned``, ``mvsnet-pf``, ``mono``, ``mono-sp``.
        out: the output folder (kept); default a temporary folder that lives as long as the result.
        config: a whole :class:`~layoutmvs.pipeline.config.ReconstructConfig` (then ``method`` and
            ``settings`` must not be given).
        progress: show the progress bar (stderr).
        settings: :class:`~layoutmvs.pipeline.config.ReconstructConfig` fields, e.g. ``options={"height":
            256}``, ``layouts_dir=...``, ``seed=1``, ``overwrite=True`` (replace an ``out`` that layoutmvs wrote).

    Raises:
        SceneEditedError: ``scene`` came from :func:`read_scene` and no longer matches its folder.

    Returns:
        The reconstruction (:class:`~layoutmvs.formats.record_types.Reconstruction`: ``summary``, ``views``
        (one :class:`~layoutmvs.formats.record_types.ViewRecord` per panorama), ``failed``).
    """
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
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
            rec = reconstruct_scene(folder, out, cfg, progress=progress)  # the typed records it wrote
        except FileExistsError as err:  # an output folder in the way, named as a Python user writes it
            raise _python_words(err) from None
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
        options: :func:`~layoutmvs.fusion.fuse.fuse_records`'s (``tol``, ``mode``, ``room_vote``, ...) and the
            storey plan's (``manhattan``, ``wall_thickness``, ``merge_open_plan``).

    Returns:
        :class:`~layoutmvs.fusion.formats.FusedScene`: ``rooms`` (``scene_layout.json``'s), ``recon``,
        ``units`` (``"m"`` or the capture's unit), ``name``, ``cameras``, ``plan`` (plan.json's mapping).
    """
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
    from layoutmvs.fusion.formats import FusedScene, scene_units
    from layoutmvs.fusion.fuse import fuse_records
    from layoutmvs.fusion.plan import reconstruction_plan, split_plan_options

    if not isinstance(rec, Reconstruction):
        rec = read_reconstruction(rec)
    if not rec.views:
        raise ValueError(f"{str(rec.folder)!r}: the reconstruction holds no panorama (all failed)")
    options, settings = split_plan_options(options)
    result = fuse_records(rec.views, **options)
    units, note = scene_units(rec.summary)
    name = rec.summary.scene_name or rec.folder.name
    plan = reconstruction_plan(result.scene, rec.summary, rec.views, settings, units).to_json()
    return FusedScene(rec, list(result.scene["rooms"]), units, note, True, str(name), plan=plan)


def export(fused: Any, path: PathLike, format: str | None = None, overwrite: bool = False) -> Path:
    """Write a fused scene as GLB, PLY, DXF or GeoJSON (``layoutmvs export``); the format from ``format`` or
    ``path``'s suffix. ``fused``: :func:`fuse`'s result, or a ``fuse`` output folder. Returns ``path``."""
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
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


def tour(panos_dir: PathLike, poses: PathLike | None, out: PathLike, **settings: Any) -> TourResult:
    """``layoutmvs tour``: import, adapt, reconstruct, fuse and report into the tour folder ``out`` (resumable);
    ``poses=None``: the poses from the panoramas alone (:func:`register` is the tour's first step).

    ``settings``: :class:`~layoutmvs.pipeline.tour.TourConfig` fields (``reconstruct=ReconstructConfig(...)``,
    ``adapt=False``, ``report=False``, ...). Returns :class:`~layoutmvs.pipeline.tour_record.TourResult`:
    ``out/tour.json``, typed (``result.steps["adapt"].status``, ``result.exit_code``, ``result.to_json()``).
    """
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
    from layoutmvs.pipeline.tour import TourConfig, run_tour

    return run_tour(panos_dir, poses, out, TourConfig(**settings))


def register(panos_dir: PathLike, out: PathLike, overwrite: bool = False, **settings: Any) -> Registration:
    """``layoutmvs register``: poses from the panoramas of ``panos_dir`` alone, written as the scene folder
    ``out`` with ``registration.json``.

    ``settings``: :class:`~layoutmvs.pipeline.register.RegisterConfig` fields (``camera_height=1.5``,
    ``layout_source="line-prior"``, ``seed``, ``device``, ...; an unknown one is refused, named). Returns
    :class:`~layoutmvs.pipeline.register_record.Registration`: ``registration.json``, typed, with ``scene``
    (the folder): ``reg.panoramas[0].x``, ``reg.unregistered``, ``reg.to_json()``.
    """
    import dataclasses

    from layoutmvs.pipeline.register import RegisterConfig, register_panoramas

    known = {f.name for f in dataclasses.fields(RegisterConfig)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise InputError(f"register: unknown setting {unknown[0]!r} (known: {', '.join(sorted(known))})")
    return register_panoramas(panos_dir, out, RegisterConfig(**settings), overwrite=overwrite)
