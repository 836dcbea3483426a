"""Composite-field losses over positive and negative cells, never over ignored (NaN) cells.

Per field (cif, caf) three named terms, each summed over cells and divided by the batch size:

- ``conf``: focal-weighted binary cross-entropy on the confidence *logit*, over positive (1) and
  negative (0) target cells; negatives can be down-weighted with ``background_weight``.
- ``reg``: Laplace negative log-likelihood of the position error, ``log(b / s) + |d| / b`` at
  positive cells, with the decoded spread ``b >= bmin`` pixels and ``s`` the target keypoint
  scale (floored at ``bmin``), i.e. the error is measured relative to the keypoint's own size
  (the ``log s`` term only shifts the value, the ``|d| / b`` term makes the floor matter: a
  1 px floor asks small hand keypoints for pixel accuracy).
- ``scale``: relative L1 error of the predicted keypoint scale, ``|s_pred - s| / s``.
- ``l1`` (weight ``position_l1``, 0 = off): the plain position error ``|d|`` in field cells at
  positive cells. The Laplace term alone pushes positions with a force of ``1 / b``; early in
  training the learned spread grows to the (large) error and the positions then learn slowly
  (measured: after 1,000 CPU steps the offsets were barely better than zero offsets). This term
  gives positions a gradient that does not fade with ``b``.

Ignored cells never reach the regression terms (only positive cells are gathered) and are
masked out of the confidence term: they contribute exactly zero loss and zero gradient.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict
from typing import Any, Mapping

import torch
import torch.nn.functional as F

from pifhands.network.heads import HeadConfig, regression_at

FIELD_TARGETS = {
    "cif": ("cif_conf", ("cif_xy",), ("cif_scale",)),
    "caf": ("caf_conf", ("caf_xy1", "caf_xy2"), ("caf_scale1", "caf_scale2")),
}


@dataclass(frozen=True)
class LossConfig:
    focal_gamma: float = 1.0
    background_weight: float = 1.0
    cif_weights: tuple[float, float, float] = (1.0, 1.0, 0.1)   # conf, reg, scale
    caf_weights: tuple[float, float, float] = (1.0, 1.0, 0.1)
    position_l1: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "LossConfig":
        d = dict(data)
        for k in ("cif_weights", "caf_weights"):
            if k in d:
                d[k] = tuple(float(v) for v in d[k])
        return cls(**d)


def confidence_loss(logit: torch.Tensor, target: torch.Tensor, gamma: float, background_weight: float) -> torch.Tensor:
    """Sum of focal BCE over cells whose target is finite.

    Ignored (NaN) cells are masked with `torch.where` on both sides of the BCE: their loss and
    their gradient are exactly zero for any finite logit (5x faster than boolean selection,
    which gathers the valid cells into new tensors on every step).
    """
    valid = torch.isfinite(target)
    x = logit.float()
    t = torch.where(valid, target.float(), 0.0)
    bce = F.binary_cross_entropy_with_logits(x, t, reduction="none")
    if gamma > 0:
        p = torch.sigmoid(x)
        p_true = torch.where(t > 0.5, p, 1.0 - p)
        bce = bce * (1.0 - p_true).pow(gamma)
    if background_weight != 1.0:
        bce = bce * torch.where(t > 0.5, 1.0, background_weight)
    return torch.where(valid, bce, 0.0).sum()


def laplace_loss(pred_xy: torch.Tensor, b: torch.Tensor, target_xy: torch.Tensor, target_scale: torch.Tensor,
                 bmin: float) -> torch.Tensor:
    """Sum of Laplace NLLs; inputs already restricted to positive cells: (P, 2), (P,), (P, 2), (P,)."""
    d = torch.sqrt(((pred_xy - target_xy) ** 2).sum(dim=1) + 1e-8)
    s = torch.nan_to_num(target_scale, nan=bmin).clamp(min=bmin)
    return (torch.log(b / s) + d / b).sum()


def scale_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return (torch.abs(pred - target) / target.clamp(min=1e-3)).sum()


def _positive_rows(raw: torch.Tensor, positive: torch.Tensor):
    """Raw channel rows (P, C) at the positive cells, with their grid columns and rows (P,)."""
    where = positive.nonzero(as_tuple=True)  # (n, f, i, j) indices
    rows = raw.permute(0, 1, 3, 4, 2)[where]
    return rows, where, where[3], where[2]


def _at(target: torch.Tensor, where, vector: bool) -> torch.Tensor:
    """A target tensor (N, F, [2,] H, W) at the positive cells: (P, 2) or (P,)."""
    n, f, i, j = where
    return (target[n, f, :, i, j] if vector else target[n, f, i, j]).float()


def field_loss(name: str, raw: torch.Tensor, targets: Mapping[str, torch.Tensor], head: HeadConfig,
               config: LossConfig) -> dict[str, torch.Tensor]:
    """The three named loss terms of one field ('cif' or 'caf'), unweighted, per image.

    The regression terms decode only the positive cells (`regression_at`, the same formulas as
    `regression_parts`): gathering those rows first keeps the loss a small part of a step.
    """
    conf_key, xy_keys, scale_keys = FIELD_TARGETS[name]
    conf_t = targets[conf_key]
    n = raw.shape[0]
    losses = {f"{name}.conf": confidence_loss(raw[:, :, 0], conf_t, config.focal_gamma, config.background_weight) / n}
    rows, where, cx, cy = _positive_rows(raw, conf_t == 1.0)
    xy, b, s = regression_at(rows, cx, cy, len(xy_keys), head)
    reg = raw.new_zeros((), dtype=torch.float32)
    sca = raw.new_zeros((), dtype=torch.float32)
    l1 = raw.new_zeros((), dtype=torch.float32)
    for p, (xy_key, scale_key) in enumerate(zip(xy_keys, scale_keys)):
        txy = _at(targets[xy_key], where, vector=True)               # (P, 2)
        tscale = _at(targets[scale_key], where, vector=False)        # (P,)
        m = torch.isfinite(txy).all(dim=1)
        if m.any():
            pred, tgt = xy[:, p][m], txy[m]
            reg = reg + laplace_loss(pred, b[:, p][m], tgt, tscale[m], head.bmin)
            if config.position_l1 > 0:
                l1 = l1 + torch.sqrt(((pred - tgt) ** 2).sum(dim=1) + 1e-8).sum() / head.stride
        ms = torch.isfinite(tscale)
        if ms.any():
            sca = sca + scale_loss(s[:, p][ms], tscale[ms])
    losses[f"{name}.reg"] = reg / n
    losses[f"{name}.scale"] = sca / n
    if config.position_l1 > 0:
        losses[f"{name}.l1"] = l1 / n
    return losses


def cif_positive_fit(raw_cif: torch.Tensor, targets: Mapping[str, torch.Tensor], head: HeadConfig
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """Confidence and position error (input px) of a raw CIF at the positive cells the regression loss sees."""
    rows, where, cx, cy = _positive_rows(raw_cif, targets["cif_conf"] == 1.0)
    xy, _, _ = regression_at(rows, cx, cy, 1, head)
    txy = _at(targets["cif_xy"], where, vector=True)
    m = torch.isfinite(txy).all(dim=1)
    err = torch.sqrt(((xy[:, 0][m] - txy[m]) ** 2).sum(dim=1))
    return torch.sigmoid(rows[:, 0].float())[m], err


def composite_loss(raw: Mapping[str, torch.Tensor], targets: Mapping[str, torch.Tensor], head: HeadConfig,
                   config: LossConfig = LossConfig()) -> tuple[torch.Tensor, dict[str, float]]:
    """Weighted total loss and every named term (as floats, unweighted) for logging."""
    total = raw["cif"].new_zeros((), dtype=torch.float32)
    parts: dict[str, float] = {}
    for name, weights in (("cif", config.cif_weights), ("caf", config.caf_weights)):
        terms = field_loss(name, raw[name], targets, head, config)
        for w, (key, value) in zip(tuple(weights) + (config.position_l1,), terms.items()):
            total = total + w * value
            parts[key] = float(value.detach())
    parts["total"] = float(total.detach())
    return total, parts
