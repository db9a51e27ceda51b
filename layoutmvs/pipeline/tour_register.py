"""The tour's first step without poses: ``layoutmvs tour PANOS_DIR --out DIR`` registers the panoramas
(:func:`~layoutmvs.pipeline.register.register_panoramas`) into ``DIR/scene`` as its import step, resumable like
the others (``steps.import.source`` is ``register``; its fingerprint covers the panorama folder's listing, the
``--layouts`` folder's (its layouts are used where present), the registration's settings and
:data:`REGISTRATION_METHOD`, so that a tour registered by an earlier method is registered again)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from .tour_record import digest, listing

__all__ = ["REGISTRATION_METHOD", "register_step"]

#: The registration method's version in the import step's fingerprint: raised whenever the poses it gives for
#: the same panoramas and settings change (2: the floor search, issue 33).
REGISTRATION_METHOD = 2


def register_step(tour: Any, cfg: Any, panos_dir: Path) -> Path:
    """Run (or keep) the registration of ``panos_dir`` as the tour's import step; the scene folder."""
    # lazy: keeps this module free of kornia, scipy, shapely, torch, tqdm until it is needed
    from .register import RegisterConfig, register_panoramas

    rc = cfg.reconstruct
    layouts = None if rc.layouts_dir is None else str(rc.layouts_dir)
    reg = RegisterConfig(
        camera_height=cfg.camera_height, max_width=cfg.max_width, device=rc.device, seed=rc.seed, layouts_dir=layouts
    )
    settings = {"camera_height": reg.camera_height, "max_width": reg.max_width, "seed": reg.seed}
    settings.update(method=REGISTRATION_METHOD, floor_search=reg.floor_search)
    layouts_listing = listing(None if layouts is None else Path(layouts))
    fp = digest({"source": "register", "panos": listing(panos_dir), "layouts": layouts_listing, "settings": settings})
    if tour.up_to_date("import", fp):
        tour.keep("import")
        return Path(tour.path("import"))
    t0 = time.perf_counter()
    out = Path(tour.path("import"))
    rec = register_panoramas(panos_dir, out, reg, overwrite=True, log=lambda line: tour.log(f"register: {line}"))
    n = len(rec.panoramas)
    registered = n - len(rec.unregistered)
    sizes = [len(c.panoramas) for c in rec.components]
    line = f"registered {registered} of {n} panoramas into {out} ({len(sizes)} component(s) {sizes}, {rec.units})"
    extra: dict[str, Any] = {"source": "register", "panoramas": registered, "unregistered": rec.unregistered}
    extra["components"] = sizes
    tour.done("import", fp, "done", t0, line, **extra)
    return out
