"""Synthetic storeys as scenes (``layoutmvs generate --storey``): a plan, a look per room, rendered views.

Every storey is a pure function of ``(seed, index)`` and the settings (its generator is
``numpy.random.default_rng([seed, index])``, as for single rooms). The scene's truth: ``rooms`` (one per true
room: an open-plan space is one room), ``walls`` and ``openings`` (docs/design.md "Storey plan"), and per
panorama its ``room``.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np
import torch

from layoutmvs.formats.scene import Room, Scene
from layoutmvs.geometry import yaw_pose

from .generate import GeneratorConfig, generator_metadata, random_look, scene_rng
from .rooms import SyntheticRoom
from .storey import StoreyConfig, random_storey, storey_cameras
from .storey_render import render_storey_view, storey_geometry

__all__ = ["STOREY_PRESETS", "generate_storey_scene"]

#: The presets a storey is rendered with.
STOREY_PRESETS = ("textured", "textureless")


def generate_storey_scene(
    seed: int, index: int, config: GeneratorConfig | None = None, storey: StoreyConfig | None = None
) -> Scene:
    """Draw and render storey ``index`` of a run seeded ``seed`` (``config``: preset, height, supersample,
    jitter; its ``views_*`` are ignored for ``storey``'s per-room ``views_min`` / ``views_max``).

    Returns:
        A :class:`Scene` ``scene_<index>`` with rooms ``r0 ...``, walls, openings and panoramas ``p0 ...``
        carrying image, semantic, depth, layout_depth and the own room's ``layout``,
        ``extras["element_index"]``, ``extras["element_planes"]``.
    """
    config = config or GeneratorConfig()
    config.validate()
    storey = storey or StoreyConfig()
    storey.validate()
    if config.preset not in STOREY_PRESETS:
        raise ValueError(f"preset: a storey is rendered with one of {STOREY_PRESETS}, got {config.preset!r}")
    rng = scene_rng(seed, index)
    plan = random_storey(rng, storey)
    cams = storey_cameras(rng, plan, storey)
    style = "flat" if config.preset == "textureless" else "textured"
    looks = [
        random_look(
            rng, SyntheticRoom(r.polygon, plan.floor_z, plan.ceiling_z, "storey"), style, config.smooth_textures
        )
        for r in plan.rooms
    ]
    geom = storey_geometry(plan)
    panoramas = []
    for v, (room_id, c) in enumerate(cams):
        yaw = float(rng.uniform(-math.pi, math.pi))
        T = yaw_pose(torch.tensor(yaw, dtype=torch.float64), torch.as_tensor(c, dtype=torch.float64)).numpy()
        exposure, wb = 1.0, (1.0, 1.0, 1.0)
        if config.jitter > 0:
            exposure = float(math.exp(rng.uniform(-config.jitter, config.jitter)))
            g = 1.0 + rng.uniform(-config.jitter / 3, config.jitter / 3, 3)
            wb = (float(g[0]), float(g[1]), float(g[2]))
        out = render_storey_view(plan, geom, looks, room_id, T, config.height, config.supersample, exposure, wb)
        panoramas.append(out.panorama(f"p{v}", T, room_id))
    storey_settings: dict[str, Any] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(storey).items()}
    metadata: dict[str, Any] = {
        **generator_metadata(config, seed, index, config.preset),
        "storey": {
            "settings": storey_settings,
            "footprint": plan.footprint,
            "non_manhattan": plan.skewed,
            "thickness": plan.thickness,
            "outer_thickness": plan.outer_thickness,
            "door_height": plan.door_height,
            "cells": {r.id: len(r.cells) for r in plan.rooms},
        },
        "materials": {
            r.id: {k: getattr(lk, k).name for k in ("wall", "floor", "ceiling")}
            for r, lk in zip(plan.rooms, looks, strict=True)
        },
    }
    rooms = [Room(r.id, plan.floor_z, plan.ceiling_z, np.array(r.polygon)) for r in plan.rooms]
    return Scene(
        f"scene_{index:05d}",
        panoramas,
        rooms,
        metadata,
        walls=[w.truth() for w in plan.walls],
        openings=[o.truth() for o in plan.openings],
    )
