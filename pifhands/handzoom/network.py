"""The zoom network: a small encoder-decoder on a hand crop, one heatmap per joint.

The loss is taken on coordinates directly: the expectation of each heatmap's softmax
(integral regression, `xy_soft`), beside a cross-entropy on the heatmap. The joint the network
reports (`xy`, with `decode` "peak") is the heatmap's strongest mode: its maximum cell refined
by a Newton step on the log-probabilities around it (`peak`). For a single Gaussian mode that
is the expectation, but where a heatmap has several (which finger is which, a joint hidden
under the palm) the expectation lies between them, pulled towards the crop's centre.

Each heatmap's logits are the sum of a learnt prior (initialised as a Gaussian log-density
around the mean pose's joint) and the network's output (its last layer initialised to zero):
before any step the network answers the mean hand pose placed in the box, and training learns
corrections to it.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from pifhands.handzoom.config import ZoomConfig

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class _Residual(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.a = _conv(width, width)
        self.b = nn.Sequential(nn.Conv2d(width, width, 3, 1, 1, bias=False), nn.BatchNorm2d(width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(x + self.b(self.a(x)))


def cell_centres(crop_size: int, stride: int) -> torch.Tensor:
    """Crop-pixel coordinates of the heatmap cells' centres, (H * W, 2) as x, y."""
    n = crop_size // stride
    c = torch.arange(n, dtype=torch.float32) * stride + (stride - 1) / 2
    yy, xx = torch.meshgrid(c, c, indexing="ij")
    return torch.stack([xx.reshape(-1), yy.reshape(-1)], dim=1)


def gaussian_prior(mean_pose: np.ndarray, crop_size: int, stride: int, sigma: float) -> torch.Tensor:
    """(J, H, W) log-density logits of a Gaussian of `sigma` crop pixels around each joint."""
    centres = cell_centres(crop_size, stride)
    mp = torch.as_tensor(np.asarray(mean_pose, dtype=np.float32))
    d2 = ((centres[None] - mp[:, None]) ** 2).sum(-1)
    n = crop_size // stride
    return (-d2 / (2 * sigma ** 2)).reshape(len(mp), n, n)


def peak(log_p: torch.Tensor, centres: torch.Tensor, n: int, stride: int) -> torch.Tensor:
    """(B, J, 2) peaks of heatmaps `log_p` (B, J, n * n) over cells `centres` (n * n, 2), crop pixels:
    each heatmap's maximum cell moved by one Newton step on its log-probabilities (central
    differences over its 3x3 neighbours; no move where they are not concave, at most one cell).
    Exact for a Gaussian heatmap, whose log is quadratic; blind to modes beyond the neighbours."""
    b, j, _ = log_p.shape
    padded = F.pad(log_p.reshape(b * j, 1, n, n), (1, 1, 1, 1), mode="replicate").reshape(b, j, -1)
    top = log_p.argmax(-1)
    iy, ix = top // n + 1, top % n + 1

    def at(dy: int, dx: int) -> torch.Tensor:
        return padded.gather(-1, ((iy + dy) * (n + 2) + ix + dx)[..., None])[..., 0]

    c = at(0, 0)
    gx, gy = (at(0, 1) - at(0, -1)) / 2, (at(1, 0) - at(-1, 0)) / 2
    hxx, hyy = at(0, 1) - 2 * c + at(0, -1), at(1, 0) - 2 * c + at(-1, 0)
    hxy = (at(1, 1) - at(1, -1) - at(-1, 1) + at(-1, -1)) / 4
    det = hxx * hyy - hxy ** 2
    concave = (hxx < 0) & (det > 1e-9)
    det = torch.where(concave, det, torch.ones_like(det))
    ox = torch.where(concave, (hxy * gy - hyy * gx) / det, torch.zeros_like(det)).clamp(-1, 1)
    oy = torch.where(concave, (hxy * gx - hxx * gy) / det, torch.zeros_like(det)).clamp(-1, 1)
    return centres[top] + stride * torch.stack([ox, oy], dim=-1)


class HandZoomNet(nn.Module):
    """Crops (B, 3, S, S) floats in 0..1 -> joints `xy` (B, J, 2) in crop pixels (each heatmap's
    peak, `peak`; its whole expectation where `decode` is "soft"), the expectation
    `xy_soft` (B, J, 2) that the loss takes, the heatmap `spread` (B, J) in pixels around it,
    visibility logits `visible` (B, J) and the heatmaps' log probabilities `log_p` (B, J, H * W)."""

    def __init__(self, config: ZoomConfig, mean_pose: np.ndarray, n_joints: int = 21) -> None:
        super().__init__()
        self.config = config
        self.n_joints = n_joints
        w1, w2, w3 = config.widths
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        u = config.unshuffle
        self.stem = nn.Sequential(_conv(3 * u * u, w1, 2), _Residual(w1))         # 1/2 (of the unshuffled crop)
        self.stage2 = nn.Sequential(_conv(w1, w2, 2), _Residual(w2), _Residual(w2))   # 1/4
        self.stage3 = nn.Sequential(_conv(w2, w3, 2), _Residual(w3), _Residual(w3))   # 1/8
        self.up3 = nn.Conv2d(w3, w2, 1)
        self.fuse2 = _Residual(w2)
        s = config.heatmap_stride // u  # in the unshuffled image's pixels
        if s == 4:
            head_width = w2
        else:
            self.up2 = nn.Conv2d(w2, w1, 1)
            self.fuse1 = _Residual(w1)
            head_width = w1
        if s == 1:
            self.up1 = nn.Conv2d(w1, w1, 3, padding=1)
        self.head = nn.Conv2d(head_width, n_joints, 1)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        self.visible = nn.Linear(w3, n_joints)
        cell = config.heatmap_stride  # crop pixels
        self.prior = nn.Parameter(gaussian_prior(mean_pose, config.crop_size, cell, config.prior_sigma))
        self.register_buffer("mean_pose", torch.as_tensor(np.asarray(mean_pose, dtype=np.float32)))
        self.register_buffer("centres", cell_centres(config.crop_size, cell), persistent=False)

    def forward(self, crops: torch.Tensor) -> dict[str, torch.Tensor]:
        x = (crops - self.mean) / self.std
        if self.config.unshuffle > 1:
            x = F.pixel_unshuffle(x, self.config.unshuffle)
        f1 = self.stem(x)
        f2 = self.stage2(f1)
        f3 = self.stage3(f2)
        f = self.fuse2(f2 + F.interpolate(self.up3(f3), size=f2.shape[-2:], mode="bilinear", align_corners=False))
        s = self.config.heatmap_stride // self.config.unshuffle
        if s <= 2:
            f = self.fuse1(f1 + F.interpolate(self.up2(f), size=f1.shape[-2:], mode="bilinear", align_corners=False))
        if s == 1:
            f = self.up1(F.interpolate(f, scale_factor=2, mode="bilinear", align_corners=False))
        logits = self.config.head_gain * self.head(f) + self.prior
        log_p = torch.log_softmax(logits.flatten(2), dim=-1)                # (B, J, H*W)
        p = log_p.exp()
        xy_soft = p @ self.centres                                            # (B, J, 2)
        d2 = ((self.centres[None, None] - xy_soft[:, :, None]) ** 2).sum(-1)  # (B, J, H*W)
        spread = torch.sqrt((p * d2).sum(-1) + 1e-6)
        visible = self.visible(f3.mean(dim=(2, 3)))
        xy = xy_soft if self.config.decode == "soft" else self.joints(log_p)
        return {"xy": xy, "xy_soft": xy_soft, "spread": spread, "visible": visible, "log_p": log_p}

    def joints(self, log_p: torch.Tensor) -> torch.Tensor:
        """(B, J, 2) crop-pixel joints of heatmaps `log_p` (B, J, H * W) as `decode` says: their peaks,
        or their expectations ("soft")."""
        if self.config.decode == "soft":
            return log_p.exp() @ self.centres
        cell = self.config.heatmap_stride
        return peak(log_p, self.centres, self.config.crop_size // cell, cell)


def zoom_meta(net: HandZoomNet) -> dict[str, Any]:
    """What rebuilds the network: its config and the mean pose it started from."""
    return {"config": net.config.to_dict(), "mean_pose": net.mean_pose.tolist(), "n_joints": net.n_joints}


def build_from_meta(meta: dict[str, Any]) -> HandZoomNet:
    return HandZoomNet(ZoomConfig.from_dict(meta["config"]), np.asarray(meta["mean_pose"]), int(meta["n_joints"]))
