"""What the registration tests share: two-view synthetic rooms, their true relative pose and a yaw difference."""

from __future__ import annotations

import math

import numpy as np

from layoutmvs.synthetic.generate import GeneratorConfig

#: two views of one textured room at 128 x 256 (``generate_scene(0, k, TWO_VIEWS)``)
TWO_VIEWS = GeneratorConfig(preset="textured", height=128, views_min=2, views_max=2)


def relative_truth(scene, a: int = 0, b: int = 1) -> tuple[float, np.ndarray]:
    """Yaw (rad) and position (camera heights) of view b in view a's frame, from the generator's poses."""
    pa, pb = scene.panoramas[a], scene.panoramas[b]
    h = pa.T_world_cam[2, 3] - scene.rooms[0].floor_z
    T = np.linalg.inv(pa.T_world_cam) @ pb.T_world_cam
    return math.atan2(T[1, 0], T[0, 0]), T[:2, 3] / h


def yaw_err(a: float, b: float) -> float:
    """``|a - b|`` in degrees, wrapped to ``[0, 180]``."""
    return abs(math.degrees((a - b + math.pi) % (2 * math.pi) - math.pi))
