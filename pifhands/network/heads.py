"""CIF and CAF heads and the one pure function that turns their raw output into decoded fields.

A head returns the same raw tensor in training and in evaluation:

- CIF raw (N, K, 5, H, W): confidence logit, dx, dy (offset to the keypoint in field cells),
  b (spread before softplus), s (scale before softplus).
- CAF raw (N, B, 9, H, W): confidence logit, dx1, dy1, dx2, dy2, b1, b2, s1, s2.

`decode_fields` maps raw to the decoded layout of `pifhands.fields.meta` (confidence in 0..1,
absolute positions, spreads and scales in input pixels). The losses read the very same decoded
positions, spreads and scales, and the confidence logit.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class HeadConfig:
    stride: int = 8        # output stride of the fields
    bmin: float = 1.0      # pixels; floor of the predicted spread b
    prior: float = 0.01    # initial confidence (sets the logit bias)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class CompositeHead(nn.Module):
    """One 1x1 convolution to n_fields x n_channels maps, optionally followed by a x2 sub-pixel upsampling."""

    def __init__(self, in_channels: int, n_fields: int, n_channels: int, upsample: int = 1,
                 prior: float = 0.01) -> None:
        super().__init__()
        self.n_fields = n_fields
        self.n_channels = n_channels
        self.upsample = upsample
        out = n_fields * n_channels * upsample * upsample
        self.conv = nn.Conv2d(in_channels, out, 1)
        self.shuffle = nn.PixelShuffle(upsample) if upsample > 1 else nn.Identity()
        with torch.no_grad():
            nn.init.normal_(self.conv.weight, std=0.01)
            bias = torch.zeros(n_fields, n_channels, upsample * upsample)
            bias[:, 0] = float(torch.logit(torch.tensor(prior)))
            self.conv.bias.copy_(bias.reshape(-1))

    def forward(self, x: torch.Tensor, out_hw: tuple[int, int]) -> torch.Tensor:
        y = self.shuffle(self.conv(x))
        n, _, h, w = y.shape
        y = y.reshape(n, self.n_fields, self.n_channels, h, w)
        oh, ow = out_hw
        if h < oh or w < ow:
            y = F.pad(y, (0, max(0, ow - w), 0, max(0, oh - h)), mode="replicate")
        return y[..., :oh, :ow]


def _grid(h: int, w: int, stride: int, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    gy = torch.arange(h, dtype=like.dtype, device=like.device).view(h, 1)
    gx = torch.arange(w, dtype=like.dtype, device=like.device).view(1, w)
    return gx, gy


def regression_parts(raw: torch.Tensor, n_points: int, config: HeadConfig):
    """Decoded positions (px), spreads (px) and scales (px) from a raw CIF/CAF tensor.

    Returns xy (N, F, n_points, 2, H, W), b (N, F, n_points, H, W), s (N, F, n_points, H, W).
    """
    n, f, _, h, w = raw.shape
    gx, gy = _grid(h, w, config.stride, raw)
    off = raw[:, :, 1:1 + 2 * n_points].float().reshape(n, f, n_points, 2, h, w)
    x = (off[:, :, :, 0] + gx) * config.stride
    y = (off[:, :, :, 1] + gy) * config.stride
    xy = torch.stack((x, y), dim=3)
    b = _spread(raw[:, :, 1 + 2 * n_points:1 + 3 * n_points].float(), config)
    s = _scale(raw[:, :, 1 + 3 * n_points:1 + 4 * n_points].float(), config)
    return xy, b, s


def regression_at(rows: torch.Tensor, cell_x: torch.Tensor, cell_y: torch.Tensor, n_points: int,
                  config: HeadConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """`regression_parts` for selected cells only: raw channel rows (P, C) of cells at grid
    columns/rows `cell_x`, `cell_y` (P,) -> xy (P, n_points, 2), b (P, n_points), s (P, n_points)."""
    rows = rows.float()
    off = rows[:, 1:1 + 2 * n_points].reshape(-1, n_points, 2)
    grid = torch.stack((cell_x, cell_y), dim=1).to(rows.dtype)[:, None, :]
    xy = (off + grid) * config.stride
    b = _spread(rows[:, 1 + 2 * n_points:1 + 3 * n_points], config)
    s = _scale(rows[:, 1 + 3 * n_points:1 + 4 * n_points], config)
    return xy, b, s


def _spread(raw_b: torch.Tensor, config: HeadConfig) -> torch.Tensor:
    return config.bmin + F.softplus(raw_b) * config.stride


def _scale(raw_s: torch.Tensor, config: HeadConfig) -> torch.Tensor:
    return F.softplus(raw_s) * config.stride


def decode_fields(raw: torch.Tensor, config: HeadConfig) -> torch.Tensor:
    """Raw head output -> decoded fields (see module docstring); CIF if 5 channels, CAF if 9."""
    n_points = {5: 1, 9: 2}[int(raw.shape[2])]  # int(): a constant when traced for ONNX export
    xy, b, s = regression_parts(raw, n_points, config)
    conf = torch.sigmoid(raw[:, :, :1].float())
    n, f, _, h, w = raw.shape
    return torch.cat((conf, xy.reshape(n, f, 2 * n_points, h, w), b, s), dim=2)
