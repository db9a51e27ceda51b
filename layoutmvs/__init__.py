"""layoutmvs: metric 3D room layouts from multi-view 360-degree panoramas (MVLayoutNet).

The Python API (:mod:`layoutmvs.api`), loaded on first use so that ``import layoutmvs`` stays light::

    import layoutmvs as lm
    scene = lm.read_scene("my_scene")
    rec = lm.reconstruct(scene, method="photometric")
    rooms = lm.fuse(rec)
    lm.export(rooms, "plan.dxf")
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"

#: The names of :mod:`layoutmvs.api` this package exports.
API = ("read_scene", "read_reconstruction", "reconstruct", "fuse", "export", "tour", "register")

__all__ = ["__version__", *API]


def __getattr__(name: str) -> Any:
    if name in API:
        from layoutmvs import api

        return getattr(api, name)
    raise AttributeError(f"module 'layoutmvs' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *API])
