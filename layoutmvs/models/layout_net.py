"""Monocular 2D layout network (HorizonNet-style) for equirectangular panoramas.

The layout module of MVLayoutNet (paper Sec. 3.2) predicts, per image column,
the latitude of the ceiling-wall and floor-wall boundaries and a corner
logit. This is a small, from-scratch version of HorizonNet's design (no
pretrained weights):

1. a CNN encoder of four stages (total stride 32) whose every convolution is
   padded circularly along the width (the panorama's seam is not an edge) and
   with zeros along the height;
2. multi-scale height compression: each stage's feature map is squeezed over
   the height into one vector per column, the per-stage column sequences are
   resampled to a common ``W / step`` columns with wrap-around linear
   interpolation and concatenated;
3. a sequence model across the columns: a bidirectional LSTM (default, run on
   a circularly extended sequence), a circular dilated 1D-conv stack, or a
   small transformer encoder with a rotary positional encoding made of
   integer harmonics of the longitude (periodic across the seam, and relative,
   so a yaw of the panorama only shifts the attention pattern);
4. per-column heads at ``W / step`` columns, upsampled to ``W`` columns with
   wrap-around linear interpolation.

Conventions (docs/design.md): latitude ``phi(v) = pi * (1/2 - v / H)`` in radians,
so the ceiling boundary (row 0 of ``boundary``) is positive and the floor
boundary (row 1) is negative. Because every layer is circular along the width
and all column resampling wraps, rolling the input by a multiple of 32 columns
rolls the outputs by the same number of columns (exactly for ``"conv"`` and
``"transformer"``, up to the LSTM's fading memory of its warm-up for
``"lstm"``).
"""

from __future__ import annotations

import math
from typing import cast

import torch
import torch.nn.functional as F
from torch import nn

from layoutmvs.geometry import column_to_longitude
from layoutmvs.geometry.sampling import circular_pad_width

__all__ = ["LayoutNet", "wrap_resample_columns", "CircularConv2d"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

#: Initial boundary latitudes in radians (ceiling, floor): a plausible room
#: for a camera a bit below the middle of the room height.
INIT_BOUNDARY = (0.5, -0.6)
#: Initial corner logit: corners are sparse (sigmoid(-2) ~ 0.12).
INIT_CORNER_LOGIT = -2.0

_SEQUENCES = ("lstm", "conv", "transformer")
_STEPS = (1, 2, 4, 8, 16, 32)
_STRIDE = 32


def wrap_resample_columns(x: torch.Tensor, size: int) -> torch.Tensor:
    """Linearly resample a periodic column sequence ``(B, C, N)`` -> ``(B, C, size)``.

    Column ``j`` of the output has its centre at ``(j + 0.5) * N / size - 0.5``
    in input column units (the ``align_corners=False`` convention); the two
    neighbouring input columns are taken modulo ``N``, so the last and first
    columns blend across the seam. Shifting the input by ``s`` columns shifts
    the output by ``s * size / N`` columns whenever that is an integer.

    Args:
        x: ``(B, C, N)`` per-column features.
        size: output number of columns, ``>= 1``.

    Returns:
        ``(B, C, size)``; differentiable with respect to ``x``.
    """
    if x.dim() != 3:
        raise ValueError(f"x: expected shape (B, C, N), got {tuple(x.shape)}")
    if size < 1:
        raise ValueError(f"size: must be >= 1, got {size}")
    n = x.shape[-1]
    if size == n:
        return x
    pos = (torch.arange(size, device=x.device, dtype=torch.float64) + 0.5) * (n / size) - 0.5
    lo = torch.floor(pos)
    frac = (pos - lo).to(x.dtype)
    i0 = torch.remainder(lo.long(), n)
    i1 = torch.remainder(i0 + 1, n)
    return x[..., i0] * (1.0 - frac) + x[..., i1] * frac


class CircularConv2d(nn.Module):
    """3x3-style convolution padded circularly along the width and with zeros along the height.

    ``(B, C_in, H, W)`` -> ``(B, C_out, H_out, W_out)`` with the usual strided
    convolution sizes; with stride ``s`` along the width a shift of the input by
    ``s * k`` columns shifts the output by ``k`` columns.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        kernel_size: int = 3,
        stride: int | tuple[int, int] = 1,
        bias: bool = False,
    ) -> None:
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError(f"kernel_size: must be odd, got {kernel_size}")
        self.pad = kernel_size // 2
        self.conv = nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=(self.pad, 0), bias=bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C_in, H, W)`` -> ``(B, C_out, H', W')``."""
        return cast(torch.Tensor, self.conv(circular_pad_width(x, self.pad)))


def _norm(channels: int) -> nn.GroupNorm:
    # GroupNorm: independent of the batch size (training runs at batch 1-4 on CPU) and invariant to column rolls.
    return nn.GroupNorm(min(8, channels), channels)


class _ConvBlock(nn.Sequential):
    """Circular conv -> GroupNorm -> ReLU: ``(B, C_in, H, W)`` -> ``(B, C_out, H', W')``."""

    def __init__(self, in_channels: int, out_channels: int, stride: int | tuple[int, int] = 1) -> None:
        super().__init__(
            CircularConv2d(in_channels, out_channels, 3, stride=stride),
            _norm(out_channels),
            nn.ReLU(inplace=True),
        )


class _Encoder(nn.Module):
    """Four-stage CNN; stage ``i`` has stride ``4 * 2**i``: ``(B, 3, H, W)`` -> list of ``(B, C_i, H/s_i, W/s_i)``."""

    def __init__(self, channels: tuple[int, ...]) -> None:
        super().__init__()
        stem = max(8, channels[0] // 2)
        self.stem = _ConvBlock(3, stem, stride=2)
        stages = []
        c_in = stem
        for c in channels:
            stages.append(nn.Sequential(_ConvBlock(c_in, c, stride=2), _ConvBlock(c, c)))
            c_in = c
        self.stages = nn.ModuleList(stages)

    def leading_blocks(self, n: int) -> list[nn.Module]:
        """The first ``n`` blocks in the order the input meets them: the stem, then the stages
        (``0 <= n <= 1 + len(stages)``); what fine-tuning may hold fixed (``FinetuneConfig.frozen_blocks``)."""
        blocks: list[nn.Module] = [self.stem, *self.stages]
        if not 0 <= int(n) <= len(blocks):
            raise ValueError(
                f"frozen_blocks: expected 0 to {len(blocks)} (the stem and {len(self.stages)} stages), got {n}"
            )
        return blocks[: int(n)]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        """``(B, 3, H, W)`` -> per-stage features, strides 4, 8, 16, 32."""
        x = self.stem(x)
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        return feats


class _HeightCompression(nn.Module):
    """Squeeze one stage over the height: ``(B, C, h, w)`` -> ``(B, c_out * rows, w)``.

    A 1x1 conv reduces the channels, a height-strided circular conv halves the
    height, and an adaptive average pool brings any remaining height to
    ``rows`` rows, which are stacked into the column vector (so the vector keeps
    coarse vertical position, which the boundary latitudes need).
    """

    def __init__(self, in_channels: int, out_channels: int, rows: int = 4) -> None:
        super().__init__()
        self.rows = rows
        self.reduce = nn.Sequential(
            nn.Conv2d(in_channels, out_channels, 1, bias=False), _norm(out_channels), nn.ReLU(inplace=True)
        )
        self.down = _ConvBlock(out_channels, out_channels, stride=(2, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, C, h, w)`` -> ``(B, out_channels * rows, w)``."""
        x = self.down(self.reduce(x))
        x = F.adaptive_avg_pool2d(x, (self.rows, x.shape[-1]))
        return x.flatten(1, 2)


class _CircularLSTM(nn.Module):
    """Bidirectional LSTM over a periodic sequence: ``(B, N, d)`` -> ``(B, N, d)``.

    The sequence is extended circularly by ``ceil(context * N)`` columns on
    each side before the LSTM runs and cropped afterwards, so every output
    column has seen at least that much context across the seam in both
    directions; the dependence on where the sequence was cut fades with the
    LSTM's memory.
    """

    def __init__(self, d_model: int, num_layers: int = 2, dropout: float = 0.0, context: float = 0.5) -> None:
        super().__init__()
        if d_model % 2:
            raise ValueError(f"hidden: must be even for a bidirectional LSTM, got {d_model}")
        if not 0.0 <= context <= 1.0:
            raise ValueError(f"context: must be in [0, 1], got {context}")
        self.context = context
        self.lstm = nn.LSTM(
            d_model, d_model // 2, num_layers=num_layers, batch_first=True, bidirectional=True, dropout=dropout
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, N, d)`` -> ``(B, N, d)``."""
        n = x.shape[1]
        pad = min(n, math.ceil(self.context * n))
        if pad:
            x = torch.cat([x[:, -pad:], x, x[:, :pad]], dim=1)
        out, _ = self.lstm(x)
        return cast(torch.Tensor, out[:, pad : pad + n])


class _CircularConv1dStack(nn.Module):
    """Residual dilated 1D convs, circular along the columns: ``(B, N, d)`` -> ``(B, N, d)``."""

    def __init__(self, d_model: int, dilations: tuple[int, ...] = (1, 2, 4, 8), dropout: float = 0.0) -> None:
        super().__init__()
        self.dilations = dilations
        self.convs = nn.ModuleList(nn.Conv1d(d_model, d_model, 3, dilation=d) for d in dilations)
        self.norms = nn.ModuleList(nn.GroupNorm(min(8, d_model), d_model) for _ in dilations)
        self.out_norm = nn.LayerNorm(d_model)
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, N, d)`` -> ``(B, N, d)``."""
        y = x.transpose(1, 2)
        n = y.shape[-1]
        for d, conv, norm in zip(self.dilations, self.convs, self.norms, strict=True):
            if d > n:
                # A dilation longer than the sequence would need more than one lap of padding.
                continue
            h = conv(F.pad(y, (d, d), mode="circular"))
            y = y + self.drop(F.relu(norm(h)))
        return cast(torch.Tensor, self.out_norm(y.transpose(1, 2)))


def _rotate_half(x: torch.Tensor) -> torch.Tensor:
    x1, x2 = x.chunk(2, dim=-1)
    return torch.cat([-x2, x1], dim=-1)


class _LongitudeRotaryBlock(nn.Module):
    harmonics: torch.Tensor  # a buffer
    """Pre-norm transformer-encoder block with a rotary encoding of the longitude: ``(B, N, d)`` -> ``(B, N, d)``.

    Queries and keys of column ``j`` are rotated by angles ``f * theta_j`` for
    integer harmonics ``f = 1 .. d_head / 2`` of the column's longitude
    ``theta_j``; integer harmonics are periodic across the seam, and the
    attention logit of columns ``(i, j)`` depends on ``theta_i - theta_j`` only.
    """

    def __init__(self, d_model: int, num_heads: int, dropout: float = 0.0) -> None:
        super().__init__()
        if d_model % num_heads or (d_model // num_heads) % 2:
            raise ValueError(f"hidden: must split into {num_heads} heads of even size, got {d_model}")
        self.num_heads = num_heads
        self.head_dim = d_model // num_heads
        self.norm1 = nn.LayerNorm(d_model)
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.proj = nn.Linear(d_model, d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.mlp = nn.Sequential(nn.Linear(d_model, 2 * d_model), nn.GELU(), nn.Linear(2 * d_model, d_model))
        self.dropout = dropout
        self.drop = nn.Dropout(dropout)
        self.register_buffer(
            "harmonics", torch.arange(1, self.head_dim // 2 + 1, dtype=torch.float32), persistent=False
        )

    def forward(self, x: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        """``x (B, N, d)``, ``theta (N,)`` longitudes in radians -> ``(B, N, d)``."""
        b, n, d = x.shape
        qkv = self.qkv(self.norm1(x)).view(b, n, 3, self.num_heads, self.head_dim).permute(2, 0, 3, 1, 4)
        q, k, v = qkv.unbind(0)  # (B, heads, N, head_dim)
        ang = theta.to(x.dtype)[:, None] * self.harmonics.to(x.dtype)[None, :]  # (N, head_dim / 2)
        cos = torch.cos(ang).repeat(1, 2)
        sin = torch.sin(ang).repeat(1, 2)
        q = q * cos + _rotate_half(q) * sin
        k = k * cos + _rotate_half(k) * sin
        att = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        x = x + self.drop(self.proj(att.transpose(1, 2).reshape(b, n, d)))
        return cast(torch.Tensor, x + self.drop(self.mlp(self.norm2(x))))


class _LongitudeTransformer(nn.Module):
    """Stack of :class:`_LongitudeRotaryBlock`: ``(B, N, d)`` -> ``(B, N, d)``."""

    def __init__(self, d_model: int, num_layers: int = 2, num_heads: int = 4, dropout: float = 0.0) -> None:
        super().__init__()
        self.blocks = nn.ModuleList(_LongitudeRotaryBlock(d_model, num_heads, dropout) for _ in range(num_layers))
        self.norm = nn.LayerNorm(d_model)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, N, d)`` -> ``(B, N, d)``; column ``j`` has longitude ``pi * (1 - 2 (j + 0.5) / N)``."""
        n = x.shape[1]
        u = torch.arange(n, device=x.device, dtype=torch.float64) + 0.5
        theta = column_to_longitude(u, n).to(x.dtype)
        for block in self.blocks:
            x = block(x, theta)
        return cast(torch.Tensor, self.norm(x))


class LayoutNet(nn.Module):
    mean: torch.Tensor  # buffers
    std: torch.Tensor
    """HorizonNet-style 2D layout network for equirectangular panoramas.

    Args:
        channels: output channels of the four encoder stages (strides 4, 8, 16, 32).
        hidden: width of the per-column features in the sequence model.
        sequence: ``"lstm"`` (bidirectional, 2 layers, circular context),
            ``"conv"`` (circular dilated 1D convs) or ``"transformer"``
            (2 layers, 4 heads, rotary longitude encoding).
        dropout: dropout on the per-column features and inside the sequence model.
        step: the heads run at ``W / step`` columns; one of 1, 2, 4, 8, 16, 32.
        compress_channels: channels per compressed row for each stage
            (default ``channels[i] // 4``, at least 8); each stage contributes
            ``4 * compress_channels[i]`` features per column.

    Forward:
        ``images (B, 3, H, W)`` float in ``[0, 1]``, ``W = 2 H``, ``H`` a
        multiple of 32 -> dict with

        - ``boundary (B, 2, W)``: latitudes in radians of the ceiling-wall
          (row 0, positive) and floor-wall (row 1, negative) boundaries per
          column, ``phi(v) = pi (1/2 - v / H)``;
        - ``corner (B, 1, W)``: corner logits per column (apply a sigmoid for
          a probability);
        - ``feature (B, channels[-1])``: globally average-pooled deepest encoder
          features (the input of :class:`~layoutmvs.models.scale_head.ScaleHead`);
        - ``feature_map (B, channels[0], H/4, W/4)``: the first encoder stage (stride 4),
          which the MVS module can share (``feature_source="layout"`` of the MVLayout system).

    The default configuration has 1,509,235 parameters with the LSTM,
    1,508,979 with the 1D convs and 1,575,795 with the transformer (the
    encoder is 1,177,424 of them); a forward pass of one 256x512 panorama
    takes about 15 ms on two CPU cores.
    """

    def __init__(
        self,
        channels: tuple[int, ...] = (32, 64, 128, 256),
        hidden: int = 128,
        sequence: str = "lstm",
        dropout: float = 0.0,
        step: int = 4,
        compress_channels: tuple[int, ...] | None = None,
    ) -> None:
        super().__init__()
        channels = tuple(int(c) for c in channels)
        if len(channels) != 4:
            raise ValueError(f"channels: expected 4 stage widths (total stride 32), got {channels}")
        if sequence not in _SEQUENCES:
            raise ValueError(f"sequence: expected one of {_SEQUENCES}, got {sequence!r}")
        if step not in _STEPS:
            raise ValueError(f"step: expected one of {_STEPS}, got {step}")
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout: must be in [0, 1), got {dropout}")
        if compress_channels is None:
            compress_channels = tuple(max(8, c // 4) for c in channels)
        if len(compress_channels) != len(channels):
            raise ValueError(f"compress_channels: expected {len(channels)} entries, got {compress_channels}")
        self.channels = channels
        self.hidden = hidden
        self.sequence = sequence
        self.step = step
        rows = 4
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.encoder = _Encoder(channels)
        self.compress = nn.ModuleList(
            _HeightCompression(c, cc, rows) for c, cc in zip(channels, compress_channels, strict=True)
        )
        feat_dim = rows * sum(compress_channels)
        self.project = nn.Sequential(nn.Conv1d(feat_dim, hidden, 1), nn.ReLU(inplace=True))
        self.drop = nn.Dropout(dropout)
        if sequence == "lstm":
            self.seq: nn.Module = _CircularLSTM(hidden, num_layers=2, dropout=dropout)
        elif sequence == "conv":
            self.seq = _CircularConv1dStack(hidden, dropout=dropout)
        else:
            self.seq = _LongitudeTransformer(hidden, num_layers=2, num_heads=4, dropout=dropout)
        self.head = nn.Conv1d(hidden, 3, 1)
        with torch.no_grad():
            nn.init.normal_(self.head.weight, std=1e-3)
            assert self.head.bias is not None  # Conv1d's default bias=True
            self.head.bias.copy_(torch.tensor([*INIT_BOUNDARY, INIT_CORNER_LOGIT]))

    def _check(self, images: torch.Tensor) -> None:
        if not isinstance(images, torch.Tensor):
            raise TypeError(f"images: expected a torch.Tensor, got {type(images).__name__}")
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"images: expected shape (B, 3, H, W), got {tuple(images.shape)}")
        if not images.is_floating_point():
            raise ValueError(f"images: expected a floating-point tensor in [0, 1], got {images.dtype}")
        h, w = images.shape[-2:]
        if w != 2 * h or h % _STRIDE or h == 0:
            raise ValueError(
                f"images: expected a 2:1 panorama (W == 2H) with H a multiple of {_STRIDE}, got H={h}, W={w}"
            )

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        """``images (B, 3, H, W)`` in ``[0, 1]`` -> ``boundary (B, 2, W)``, ``corner (B, 1, W)``, ``feature (B, C)``."""
        self._check(images)
        width = images.shape[-1]
        n_cols = width // self.step
        x = (images - self.mean.to(images.dtype)) / self.std.to(images.dtype)
        feats = self.encoder(x)
        columns = [wrap_resample_columns(comp(f), n_cols) for comp, f in zip(self.compress, feats, strict=True)]
        seq = self.drop(self.project(torch.cat(columns, dim=1)))  # (B, hidden, N)
        seq = self.seq(seq.transpose(1, 2)).transpose(1, 2)
        out = wrap_resample_columns(self.head(self.drop(seq)), width)  # (B, 3, W)
        return {
            "boundary": out[:, :2],
            "corner": out[:, 2:],
            "feature": feats[-1].mean(dim=(-2, -1)),
            "feature_map": feats[0],
        }
