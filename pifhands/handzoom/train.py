"""Training the zoom network on a crop bank, within a time (or step) budget.

Each batch is drawn from the bank and moved by one random affine map per crop (rotation,
rescale, box jitter, mirror) on the whole batch at once (`torch.nn.functional.grid_sample`);
the joints move with the same maps. The loss is the L1 distance of the soft-argmax joints to
their targets in crop sizes (labelled joints; occluded ones weighted `occluded_weight`), the
cross-entropy of each heatmap against a Gaussian at its joint (strong gradients from the first
step, where the L1 of a soft-argmax alone learns slowly: 3 CPU minutes moved hand PCK@0.2 from
the mean pose's 0.297 to 0.325 only), an optional pull of each spread towards one cell, and a
visibility BCE.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch
from torch.nn import functional as F

from pifhands._util.image_io import PAD_VALUE
from pifhands.handzoom.bank import CropBank
from pifhands.handzoom.config import ZoomConfig
from pifhands.handzoom.network import HandZoomNet


def random_maps(n: int, config: ZoomConfig, bank_size: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 2, 3) maps from bank pixels to output crop pixels: rotation, rescale, shift, mirror."""
    s_out = config.crop_size
    box = config.box_fraction * s_out                       # the box side in bank (= crop) pixels
    angle = np.deg2rad(rng.uniform(-config.rotate_degrees, config.rotate_degrees, n))
    lo, hi = config.scale_range
    scale = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
    shift = rng.uniform(-config.shift, config.shift, (n, 2)) * box
    flip = rng.random(n) < config.flip_probability
    c_in, c_out = (bank_size - 1) / 2, (s_out - 1) / 2
    cos, sin = np.cos(angle) * scale, np.sin(angle) * scale
    m = np.zeros((n, 2, 3))
    m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1] = cos, -sin, sin, cos
    m[flip, 0, :2] *= -1
    centre = np.array([c_in, c_in]) + shift
    m[:, :, 2] = c_out - np.einsum("nij,nj->ni", m[:, :, :2], centre)
    return m


def warp_batch(images: torch.Tensor, m: np.ndarray, out_size: int) -> torch.Tensor:
    """Images (B, 3, H, W) float moved by pixel maps (B, 2, 3) into (B, 3, S, S), grey outside."""
    b, _, h, w = images.shape
    full = np.zeros((b, 3, 3))
    full[:, :2] = m
    full[:, 2, 2] = 1
    inv = np.linalg.inv(full)                                # output pixel -> input pixel
    # normalised (align_corners=False) <-> pixel: x_n = (2 x + 1) / W - 1
    n_out = np.array([[out_size / 2, 0, (out_size - 1) / 2], [0, out_size / 2, (out_size - 1) / 2], [0, 0, 1]])
    n_in = np.array([[2 / w, 0, 1 / w - 1], [0, 2 / h, 1 / h - 1], [0, 0, 1]])
    theta = (n_in @ inv @ n_out)[:, :2]
    grid = F.affine_grid(torch.as_tensor(theta, dtype=images.dtype), [b, 3, out_size, out_size], align_corners=False)
    grey = torch.tensor(PAD_VALUE, dtype=images.dtype).view(1, 3, 1, 1) / 255
    return F.grid_sample(images - grey, grid, mode="bilinear", padding_mode="zeros", align_corners=False) + grey


def photometric(x: torch.Tensor, strength: float, rng: np.random.Generator) -> torch.Tensor:
    """Per-crop brightness and contrast jitter."""
    if strength <= 0:
        return x
    b = len(x)
    contrast = torch.as_tensor(rng.uniform(1 - strength, 1 + strength, (b, 1, 1, 1)), dtype=x.dtype)
    bright = torch.as_tensor(rng.uniform(-strength / 2, strength / 2, (b, 1, 1, 1)), dtype=x.dtype)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    return ((x - mean) * contrast + mean + bright).clamp_(0, 1)


def draw_batch(bank: CropBank, index: np.ndarray, config: ZoomConfig, rng: np.random.Generator,
               augment: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Augmented crops (B, 3, S, S) in 0..1 and their joints (B, J, 3) in crop pixels."""
    images = torch.from_numpy(bank.images[index]).permute(0, 3, 1, 2).float().div_(255)
    joints = bank.joints[index].copy()
    if augment:
        m = random_maps(len(index), config, bank.bank_size, rng)
    else:
        m = np.zeros((len(index), 2, 3))
        m[:, 0, 0] = m[:, 1, 1] = 1
        m[:, :, 2] = -(bank.bank_size - config.crop_size) / 2
    out = warp_batch(images, m, config.crop_size)
    if augment:
        out = photometric(out, config.jitter, rng)
    xy = np.einsum("nij,nkj->nki", m[:, :, :2], joints[:, :, :2]) + m[:, None, :, 2]
    joints[:, :, :2] = xy
    return out, torch.as_tensor(joints, dtype=torch.float32)


def heatmap_targets(joints: torch.Tensor, centres: torch.Tensor, sigma: float) -> torch.Tensor:
    """(B, J, H * W) Gaussian distributions around the joints (B, J, 2) over the cell centres."""
    d2 = ((centres[None, None] - joints[:, :, None, :2]) ** 2).sum(-1)
    t = torch.exp(-d2 / (2 * sigma ** 2))
    return t / t.sum(-1, keepdim=True).clamp_min(1e-12)


def zoom_loss(out: dict[str, torch.Tensor], joints: torch.Tensor, config: ZoomConfig,
              centres: torch.Tensor) -> dict[str, torch.Tensor]:
    """Named loss terms and their weighted sum `total` (`centres`: the heatmap cells, crop pixels)."""
    v = joints[:, :, 2]
    w = torch.where(v >= 2, 1.0, torch.where(v > 0, config.occluded_weight, 0.0))
    norm = w.sum().clamp_min(1.0)
    l1 = ((out["xy_soft"] - joints[:, :, :2]).abs().sum(-1) * w).sum() / norm / config.crop_size
    spread = ((out["spread"] - float(config.heatmap_stride)).abs() * w).sum() / norm / config.crop_size
    target = heatmap_targets(joints, centres, config.target_sigma)
    heat = (-(target * out["log_p"]).sum(-1) * w).sum() / norm
    labelled = (v > 0).float()
    vis = (F.binary_cross_entropy_with_logits(out["visible"], (v >= 2).float(), reduction="none") * labelled).sum()
    vis = vis / labelled.sum().clamp_min(1.0)
    total = l1 + config.heatmap_weight * heat + config.variance_weight * spread + config.visibility_weight * vis
    return {"total": total, "xy": l1, "heatmap": heat, "spread": spread, "visible": vis}


@dataclass
class ZoomRun:
    """What a zoom training did: steps, crops seen, seconds, and every `log_every` steps (and at the end)
    the mean loss terms of those steps with `lr`, the learning rate of the last one."""

    steps: int = 0
    crops_seen: int = 0
    seconds: float = 0.0
    history: list[dict[str, float]] = field(default_factory=list)


def train_zoom(bank: CropBank, config: ZoomConfig, minutes: float | None = None, steps: int | None = None,
               seed: int = 0, device: str = "cpu", log_every: int = 50,
               progress: Callable[[int, float, dict[str, float]], None] | None = None,
               on_evaluate: Callable[[HandZoomNet, "ZoomRun"], None] | None = None,
               evaluate_every: float | None = None,
               clock: Callable[[], float] = time.perf_counter) -> tuple[HandZoomNet, ZoomRun]:
    """A zoom network trained on the bank for `minutes` (training clock) or `steps`, whichever ends first.

    The learning rate warms up over `warmup_steps`, then follows a cosine over the budget down to
    `min_lr_ratio` at its end: its progress is the larger spent fraction of the minutes and the steps
    given, so a time budget runs it on the training clock and a step budget on the step count; each
    step takes the rate where it ends (one step, of the mean duration so far, on), so that the last
    step of the budget runs at the floor. `clock` gives the seconds the time budget counts.
    `progress(step, fraction, losses)` is called every `log_every` steps; `on_evaluate(net, run)`
    every `evaluate_every` training minutes (in eval mode, with the clock stopped: evaluation is
    not training time).
    """
    if minutes is None and steps is None:
        raise ValueError("train_zoom needs minutes or steps")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = HandZoomNet(config, bank.mean_pose(config.crop_size)).to(device)
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    run = ZoomRun()
    budget = None if minutes is None else minutes * 60.0
    t0 = clock()
    paused = 0.0
    next_eval = evaluate_every * 60 if evaluate_every else None
    sums: dict[str, float] = {}
    window = 0
    lr = config.lr

    def record() -> None:
        means = {k: v / max(1, window) for k, v in sums.items()}
        run.history.append({"step": run.steps, "seconds": clock() - t0 - paused, "lr": lr, **means})
    net.train()
    while True:
        elapsed = clock() - t0 - paused
        if on_evaluate is not None and next_eval is not None and elapsed >= next_eval:
            t_eval = clock()
            run.seconds = elapsed
            net.eval()
            on_evaluate(net, run)
            net.train()
            next_eval += evaluate_every * 60
            paused += clock() - t_eval
            continue
        # a budget of 0 (the crop cutting used the whole share) is spent, not "no budget"
        by_time = 0.0 if budget is None else (elapsed / budget if budget > 0 else 1.0)
        frac = max(by_time, run.steps / steps if steps else 0.0)
        if frac >= 1.0:
            break
        step_seconds = elapsed / run.steps if run.steps else 0.0
        at_end = max(0.0 if budget is None else (elapsed + step_seconds) / budget if budget > 0 else 1.0,
                     (run.steps + 1) / steps if steps else 0.0)
        warm = min(1.0, (run.steps + 1) / max(1, config.warmup_steps))
        cosine = config.min_lr_ratio + (1 - config.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * min(1.0, at_end)))
        lr = config.lr * warm * cosine
        for g in opt.param_groups:
            g["lr"] = lr
        index = rng.integers(0, len(bank), config.batch_size)
        crops_, joints = draw_batch(bank, index, config, rng)
        out = net(crops_.to(device))
        losses = zoom_loss(out, joints.to(device), config, net.centres)
        opt.zero_grad(set_to_none=True)
        losses["total"].backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 5.0)
        opt.step()
        run.steps += 1
        run.crops_seen += len(index)
        for k, v in losses.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach())
        window += 1
        if run.steps % log_every == 0:
            record()
            sums, window = {}, 0
            if progress is not None:
                progress(run.steps, frac, {k: v for k, v in run.history[-1].items() if k not in ("step", "seconds")})
    if window:  # the steps after the last full window
        record()
    run.seconds = clock() - t0 - paused
    net.eval()
    return net, run
