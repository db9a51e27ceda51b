"""DuLa-Net-style metric scale prediction from a panorama's global features.

A 2D layout fixes a room only up to scale. DuLa-Net regresses the room height
(floor to ceiling) from the globally pooled deepest encoder features; the
camera height then follows from the 2D layout: on a wall column whose
ceiling and floor boundaries have latitudes ``phi_c > 0`` and ``phi_f < 0``
the wall is at horizontal distance ``r = h_cam / tan(-phi_f)`` and the ceiling
is ``h_up = r tan(phi_c)`` above the camera, so

    room_height = h_cam + h_up = h_cam * (1 + tan(phi_c) / tan(-phi_f)),
    h_cam = room_height / (1 + tan(phi_c) / tan(-phi_f)),

with the ratio averaged (robustly) over the columns. See
``layoutmvs.layout.lift.camera_height_from_room_height``. This is the scale
baseline that MVLayoutNet's multi-view stereo replaces.
"""

from __future__ import annotations

import math
from typing import cast

import torch
from torch import nn

__all__ = ["ScaleHead", "INIT_ROOM_HEIGHT"]

#: Room height in metres that the head predicts at initialisation.
INIT_ROOM_HEIGHT = 2.8


class ScaleHead(nn.Module):
    """MLP on pooled features -> positive room height in metres.

    Args:
        in_features: size ``C`` of the pooled feature vector (e.g.
            ``LayoutNet(...).channels[-1]``).
        hidden: width of the hidden layer.
        init_height: room height in metres predicted at initialisation.

    Forward:
        ``feature (B, C)`` -> ``room_height (B,)`` in metres, ``> 0`` (softplus).
    """

    def __init__(self, in_features: int, hidden: int = 64, init_height: float = INIT_ROOM_HEIGHT) -> None:
        super().__init__()
        if in_features < 1 or hidden < 1:
            raise ValueError(f"in_features, hidden: must be >= 1, got {in_features}, {hidden}")
        if init_height <= 0:
            raise ValueError(f"init_height: must be positive, got {init_height}")
        self.in_features = in_features
        self.mlp = nn.Sequential(
            nn.LayerNorm(in_features),
            nn.Linear(in_features, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, 1),
        )
        last = cast(nn.Linear, self.mlp[-1])  # the Linear built above
        with torch.no_grad():
            nn.init.normal_(last.weight, std=1e-3)
            # softplus(b) = init_height  <=>  b = log(exp(init_height) - 1)
            last.bias.fill_(init_height + math.log(-math.expm1(-init_height)))

    def forward(self, feature: torch.Tensor) -> torch.Tensor:
        """``feature (B, C)`` -> ``room_height (B,)`` in metres."""
        if feature.dim() != 2 or feature.shape[1] != self.in_features:
            raise ValueError(f"feature: expected shape (B, {self.in_features}), got {tuple(feature.shape)}")
        return nn.functional.softplus(self.mlp(feature)).squeeze(-1)
