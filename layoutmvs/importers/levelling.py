r"""Levelling a tour from structure from motion: the world's up found from the cameras, the world turned so
that up is ``+z``, and tilted panoramas resampled upright.

An SfM frame (COLMAP, OpenSfM) knows no gravity: its axes and its scale are whatever the solver chose. The
panoramas of a levelled capture (a tripod with a level, or a 360° camera's own horizon levelling) all share
one up direction, their camera frame's ``+z`` (docs/design.md: ``+x`` the centre column, ``+y`` left,
``+z`` up). So the tour's up is estimated from the cameras:

1. **Up** (:func:`tour_up`): the mean of the cameras' up axes (unit vectors in the model's world), refined
   over the cameras within ``max_tilt_deg`` of it to their spherical median (a few tilted cameras do not
   pull it off the others). Each camera's **tilt** is the angle between its up and the tour's; their mean,
   median and largest are the spread reported.
2. **Level** (:func:`level_rotation`): the smallest rotation taking the tour's up to ``+z`` (a half turn
   about ``+x`` when up is ``-z``); the world's yaw is the model's, turned by that rotation.
3. **Upright poses** (:func:`upright_pose`): a levelled camera ``R`` (camera to world) is split into a
   yaw and a tilt, ``R = Q Rz(psi)`` where ``Q`` is the smallest rotation taking ``+z`` to the camera's up
   ``R e_z``; the pose written is ``Rz(psi)``, a rotation about ``+z`` only, as reconstruction needs.
4. **Resampling** (:func:`resample_upright`): a panorama tilted more than a tolerance is resampled into
   its upright frame ``Rz(psi)``: the upright pixel with bearing ``b`` takes the original image at the
   bearing ``R^T Rz(psi) b`` (bilinear, longitude wrapping: :func:`~layoutmvs.geometry.sampling.sample_equirect`,
   float32, in strips of rows; a 8192 x 4096 panorama holds a 0.4 GB float copy while it is resampled).
   A panorama tilted less keeps its pixels and its tilt is ignored (it is reported).

The cameras of COLMAP and OpenSfM look along ``+z`` with ``+x`` right and ``+y`` down, and both map a
bearing ``(x, y, z)`` to the equirectangular pixel ``u = W (1/2 + atan2(x, z) / 2 pi)``,
``v = H (1/2 + asin(y / |b|) / pi)`` (COLMAP's ``EQUIRECTANGULAR`` model and its panorama example's
``spherical_img_from_cam``; OpenSfM's ``spherical`` projection, whose normalised coordinates are
``(lon / 2 pi, -lat / 2 pi)`` of the image's width). That is this project's image of the same panorama
with camera axes :data:`PANO_FROM_CV`: ``x = z_cv``, ``y = -x_cv``, ``z = -y_cv``, so no pixel moves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

__all__ = [
    "PANO_FROM_CV",
    "Levelling",
    "pose_from_cv",
    "rotation_between",
    "tour_up",
    "level_rotation",
    "level_tour",
    "upright_pose",
    "resample_upright",
]

#: This project's panorama frame from the camera frame of COLMAP / OpenSfM: ``X_pano = PANO_FROM_CV X_cv``.
PANO_FROM_CV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_E_Z = np.array([0.0, 0.0, 1.0])
#: Weiszfeld iterations of the tour's up (each is a weighted mean of N vectors).
_MEDIAN_ITERATIONS = 200
#: Output rows resampled at a time.
_STRIP_ROWS = 256


def pose_from_cv(R_cam_from_world: np.ndarray, t_cam_from_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R_world_cam, centre)`` in this project's camera frame of a COLMAP / OpenSfM pose.

    The SfM pose maps world points into its camera: ``X_cv = R X_world + t``. The camera's centre is
    ``-R^T t`` and this project's camera-to-world rotation is ``R^T PANO_FROM_CV^T``.
    """
    R = np.asarray(R_cam_from_world, dtype=np.float64).reshape(3, 3)
    t = np.asarray(t_cam_from_world, dtype=np.float64).reshape(3)
    return R.T @ PANO_FROM_CV.T, -R.T @ t


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b`` (a half turn about an axis
    perpendicular to ``a`` when they are opposite)."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-12:
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return cast(np.ndarray, 2.0 * np.outer(axis, axis) - np.eye(3))
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return cast(np.ndarray, np.eye(3) + vx + vx @ vx / (1.0 + c))


def _angles_deg(ups: np.ndarray, up: np.ndarray) -> np.ndarray:
    return cast(np.ndarray, np.degrees(np.arccos(np.clip(ups @ up, -1.0, 1.0))))


def tour_up(R_world_cams: np.ndarray, max_tilt_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """``(up, tilts_deg)``: the tour's up (unit, model world) and each camera's tilt from it (degrees).

    ``R_world_cams``: ``(N, 3, 3)`` camera-to-world rotations in this project's camera frame. The up starts
    as the normalised mean of the cameras' ``+z`` axes and is refined over the cameras within
    ``max_tilt_deg`` of it to their spherical median (Weiszfeld's iteration, weights ``1 / angle``): the
    mean when the ups scatter evenly, but a few tilted cameras do not pull it (when more than half the
    ups agree exactly, it is theirs)."""
    ups = np.asarray(R_world_cams, dtype=np.float64)[:, :, 2]
    total = ups.sum(axis=0)
    if np.linalg.norm(total) < 1e-9 * len(ups):
        raise ValueError("the cameras' up directions cancel out: no common up")
    up = total / np.linalg.norm(total)
    near = ups[_angles_deg(ups, up) <= max_tilt_deg]
    if len(near):
        up = near.sum(axis=0) / np.linalg.norm(near.sum(axis=0))
        for _ in range(_MEDIAN_ITERATIONS):
            w = 1.0 / np.maximum(np.arccos(np.clip(near @ up, -1.0, 1.0)), 1e-12)
            new = (w[:, None] * near).sum(axis=0)
            new /= np.linalg.norm(new)
            done = float(np.linalg.norm(new - up)) < 1e-15
            up = new
            if done:
                break
    return up, _angles_deg(ups, up)


def level_rotation(up: np.ndarray) -> np.ndarray:
    """The rotation (model world to levelled world) taking ``up`` to ``+z`` (:func:`rotation_between`)."""
    return rotation_between(up, _E_Z)


def upright_pose(R_world_cam: np.ndarray) -> tuple[float, np.ndarray]:
    """``(psi, R_cam_from_upright)`` of a levelled camera-to-world rotation ``R``.

    ``R = Q Rz(psi)`` with ``Q`` the smallest rotation taking ``+z`` to ``R e_z`` (the camera's up); the
    upright camera is ``Rz(psi)`` and ``R_cam_from_upright = R^T Rz(psi)`` maps its bearings into the
    camera's (the identity for an upright camera)."""
    R = np.asarray(R_world_cam, dtype=np.float64)
    yaw = rotation_between(R[:, 2], _E_Z) @ R  # Q^T R: a rotation about +z
    psi = math.atan2(yaw[1, 0], yaw[0, 0])
    Rz = np.array([[math.cos(psi), -math.sin(psi), 0.0], [math.sin(psi), math.cos(psi), 0.0], [0.0, 0.0, 1.0]])
    return psi, R.T @ Rz


@dataclass(frozen=True)
class Levelling:
    """A tour levelled (module docstring).

    Attributes:
        up: ``(3,)`` the tour's up in the model's world.
        rotation: ``(3, 3)`` model world to levelled world (``rotation @ up = +z``).
        tilts_deg: ``(N,)`` each camera's tilt from the tour's up, degrees.
        yaws: ``(N,)`` each camera's yaw in the levelled world, radians.
        cam_from_upright: ``(N, 3, 3)`` each camera's rotation from its upright frame.
    """

    up: np.ndarray
    rotation: np.ndarray
    tilts_deg: np.ndarray
    yaws: np.ndarray
    cam_from_upright: np.ndarray

    def spread(self) -> dict[str, float]:
        """The tilts' ``mean_deg``, ``median_deg`` and ``max_deg``."""
        t = self.tilts_deg
        return {"mean_deg": float(t.mean()), "median_deg": float(np.median(t)), "max_deg": float(t.max())}


def level_tour(R_world_cams: np.ndarray, names: Sequence[str], max_tilt_deg: float) -> Levelling:
    """Level a tour (module docstring); ``names[i]`` names camera ``i`` in the messages.

    Raises:
        ValueError: a camera tilted more than ``max_tilt_deg`` from the tour's up (the first, by order),
            "``<name>: its up is 31.2 degrees from the tour's up (more than --max-tilt 20): the tour was not
            captured levelled``", or ups that cancel out.
    """
    R = np.asarray(R_world_cams, dtype=np.float64).reshape(-1, 3, 3)
    up, tilts = tour_up(R, max_tilt_deg)
    for name, tilt in zip(names, tilts, strict=True):
        if tilt > max_tilt_deg:
            raise ValueError(
                f"{name}: its up is {tilt:.1f} degrees from the tour's up (more than --max-tilt {max_tilt_deg:g}; "
                f"the cameras' ups spread up to {tilts.max():.1f}): the tour was not captured levelled"
            )
    L = level_rotation(up)
    yaws, rel = [], []
    for Ri in R:
        psi, Rc = upright_pose(L @ Ri)
        yaws.append(psi)
        rel.append(Rc)
    return Levelling(up, L, tilts, np.asarray(yaws), np.asarray(rel).reshape(-1, 3, 3))


def resample_upright(image: np.ndarray, R_cam_from_upright: np.ndarray) -> np.ndarray:
    """The panorama ``image`` ``(H, 2H, 3)`` uint8 seen from its upright frame (module docstring, step 4).

    Pixel ``(u, v)`` of the result has the upright bearing ``b``; it takes ``image`` at the bearing
    ``R_cam_from_upright @ b`` (bilinear, longitude wrapping), rounded to uint8.
    """
    import torch

    from layoutmvs.geometry.camera import bearing_to_pixel, pixel_to_bearing, pixel_to_normalized
    from layoutmvs.geometry.sampling import sample_equirect

    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3 or img.shape[1] != 2 * img.shape[0]:
        raise ValueError(f"image: expected an (H, 2H, 3) uint8 panorama, got {img.dtype} {img.shape}")
    h, w = img.shape[:2]
    R = torch.as_tensor(np.asarray(R_cam_from_upright, dtype=np.float32))
    out = np.empty_like(img)
    cols = torch.arange(w, dtype=torch.float32) + 0.5
    src = torch.tensor(img).permute(2, 0, 1)[None].to(torch.float32)  # (1, 3, H, W); img may be read-only
    for r0 in range(0, h, _STRIP_ROWS):
        rows = torch.arange(r0, min(h, r0 + _STRIP_ROWS), dtype=torch.float32) + 0.5
        uv = torch.stack(torch.meshgrid(cols, rows, indexing="xy"), dim=-1)  # (rows, W, 2)
        grid = pixel_to_normalized(bearing_to_pixel(pixel_to_bearing(uv, h, w) @ R.T, h, w), h, w)[None]
        s = sample_equirect(src, grid)[0].round().clamp(0, 255).to(torch.uint8).permute(1, 2, 0).numpy()
        out[r0 : r0 + s.shape[0]] = s
    return out
