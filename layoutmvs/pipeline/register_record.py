"""The registration's record, typed: what :func:`~layoutmvs.pipeline.register.register_views` found
(:class:`RegistrationGraph`) and what :func:`~layoutmvs.pipeline.register.register_panoramas` wrote
(:class:`Registration`, ``registration.json``). Each ``to_json`` gives the file's fields, so the record written
and the record returned are one. See docs/design.md, "Registration: poses from the panoramas alone"."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

__all__ = ["VERSION", "WRITTEN_BY", "RegComponent", "RegPair", "RegPanorama", "Registration", "RegistrationGraph"]

#: ``registration.json``'s ``written_by`` and ``version``.
WRITTEN_BY = "layoutmvs register"
VERSION = 1


@dataclass(frozen=True)
class RegComponent:
    """One connected set of registered panoramas (0 the largest); ``offset_x``: where the scene folder
    laid it along +x (metres or camera heights; ``None`` before the scene is laid out)."""

    id: int
    panoramas: tuple[str, ...]
    offset_x: float | None = None


#: A panorama row's fields not in the file: a registered one's ``why``, an unregistered one's pose.
_LEFT_OUT = {True: ("why",), False: ("x", "y", "yaw_deg")}


@dataclass(frozen=True)
class RegPanorama:
    """One panorama's row: its component and pose (camera heights) when registered, else ``why`` not.

    Attributes:
        id: the panorama's id.
        component: its component's id (``None``: unregistered).
        registered: it has a pose.
        confidence: 0 to 1 from its best verified pair's weight (``None``: unregistered).
        verified_pairs: its pairs kept by the cycle check.
        x, y, yaw_deg: its pose in its component's frame (registered only).
        why: the reason it has no pose (unregistered only).
    """

    id: str
    component: int | None
    registered: bool
    confidence: float | None
    verified_pairs: int
    x: float | None = None
    y: float | None = None
    yaw_deg: float | None = None
    why: str | None = None


@dataclass(frozen=True)
class RegPair:
    """One pair's row: ``status`` ``kept`` / ``dropped`` (by the cycle check) / ``rejected`` (by the
    verification), the accepted hypothesis's ``kind``, ``why``, the best ``score``, ``margin`` and ``ratio``,
    every hypothesis as ``registration.json`` lists it (``Hypothesis.as_json``'s fields), and ``accepted_by``:
    how it was accepted (one of :data:`~layoutmvs.pipeline.register_pairs.ACCEPTED_BY`; ``None`` when
    rejected; a dropped pair keeps how it had been accepted)."""

    a: str
    b: str
    status: str
    kind: str | None
    why: str
    score: float | None
    margin: float | None
    ratio: float | None
    hypotheses: tuple[Mapping[str, Any], ...] = ()
    accepted_by: str | None = None


@dataclass(frozen=True)
class RegistrationGraph:
    """What the pairs and the pose graph gave (:func:`~layoutmvs.pipeline.register.register_views`):
    ``components`` (largest first), one row per panorama in input order, one per pair tried."""

    components: tuple[RegComponent, ...]
    panoramas: tuple[RegPanorama, ...]
    pairs: tuple[RegPair, ...]

    @property
    def unregistered(self) -> list[str]:
        """The ids of the panoramas without a pose, in input order."""
        return [p.id for p in self.panoramas if not p.registered]

    def to_json(self) -> dict[str, Any]:
        """``registration.json``'s ``components``, ``panoramas``, ``unregistered`` and ``pairs``; a component's
        ``offset_x`` where it is set, a panorama's pose where it has one and its ``why`` where it has none."""
        comps = [
            {"id": c.id, "panoramas": list(c.panoramas), **({} if c.offset_x is None else {"offset_x": c.offset_x})}
            for c in self.components
        ]
        rows = [{k: v for k, v in asdict(p).items() if k not in _LEFT_OUT[p.registered]} for p in self.panoramas]
        pairs = [{**asdict(p), "hypotheses": [dict(h) for h in p.hypotheses]} for p in self.pairs]
        return {"components": comps, "panoramas": rows, "unregistered": self.unregistered, "pairs": pairs}


@dataclass(frozen=True, repr=False)
class Registration(RegistrationGraph):
    """A registered tour written as a scene folder (:func:`~layoutmvs.pipeline.register.register_panoramas`,
    ``lm.register``): ``registration.json``, typed, and the folder.

    Attributes (besides :class:`RegistrationGraph`'s, the components with their ``offset_x``):
        units: ``"camera-heights"`` or ``"m"`` (with ``camera_height``).
        camera_height: the tripod's height given (metres), else ``None``.
        settings: the :class:`~layoutmvs.pipeline.register.RegisterConfig` as the file records it.
        seconds, seconds_per_panorama: the registration's time.
        scene: the scene folder written.
    """

    units: str = "camera-heights"
    camera_height: float | None = None
    settings: Mapping[str, Any] = field(default_factory=dict)
    seconds: float = 0.0
    seconds_per_panorama: float = 0.0
    scene: Path = Path()

    def __post_init__(self) -> None:
        object.__setattr__(self, "settings", MappingProxyType(dict(self.settings)))

    def to_json(self, scene: bool = True) -> dict[str, Any]:
        """``registration.json``'s record, with ``scene`` (the folder) unless ``scene=False`` (the file's)."""
        out = {
            "written_by": WRITTEN_BY,
            "version": VERSION,
            "units": self.units,
            "camera_height": self.camera_height,
            "settings": dict(self.settings),
            **super().to_json(),
            "seconds": self.seconds,
            "seconds_per_panorama": self.seconds_per_panorama,
        }
        return {**out, "scene": str(self.scene)} if scene else out

    def __repr__(self) -> str:
        n, sizes = len(self.panoramas), [len(c.panoramas) for c in self.components]
        return (
            f"Registration(scene={str(self.scene)!r}, {n - len(self.unregistered)} of {n} panoramas in "
            f"{len(sizes)} component(s) {sizes}, units={self.units!r}, unregistered={self.unregistered})"
        )
