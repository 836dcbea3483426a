"""Training a lifter on synthetic hands: a pool of articulations, fresh placements every step, a time budget.

The articulation pool (the kinematic hand's joint angles) is drawn once from the training seed;
each batch places its hands anew (side, size, orientation, camera, 2D noise), so no batch repeats.
Validation draws its articulations and placements from a different seed (seed-disjoint).
The budget counts the training process's CPU time (one thread on a shared machine: wall time
depends on the neighbours); the wall time is reported beside it.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
import torch

from pifhands.lifter.checkpoint import LifterBundle
from pifhands.lifter.features import HandIndex, centre_on_palm, input_features, reference_bone, targets
from pifhands.lifter.graph import adjacency, normalised_adjacency
from pifhands.lifter.network import LifterConfig, create_lifter
from pifhands.lifter.synth import SynthConfig, articulations, place_hands, sample_hands
from pifhands.skeletons import get_model

#: validation seeds are offset by this from the training seed
VAL_SEED_OFFSET = 1_000_003


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings of a lifter run."""

    batch_size: int = 256
    lr: float = 8e-3           # peak (3 CPU min probes: 16.8 mm at 2e-3, 14.4 at 8e-3)
    weight_decay: float = 1e-4
    pool: int = 50_000          # articulations drawn once
    val_hands: int = 2000
    seed: int = 0
    minutes: float = 5.0        # CPU-time budget
    max_steps: int | None = None
    eval_every: int = 200

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class TrainResult:
    bundle: LifterBundle
    steps: int
    cpu_s: float
    wall_s: float
    history: list[dict] = field(default_factory=list)
    val_mpjpe_gt_scale_mm: float = float("nan")


def batch_tensors(hands: dict, idx: HandIndex) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
    """Features, targets and reference bone lengths (mm) of generated hands."""
    x = input_features(hands["uv"], hands["present"], hands["side"], idx)
    y = targets(hands["joints_mm"], idx)
    return torch.from_numpy(x), torch.from_numpy(y), reference_bone(hands["joints_mm"], idx)


def mpjpe_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean Euclidean distance per joint (in reference-bone units)."""
    return (pred - target).pow(2).sum(-1).add(1e-12).sqrt().mean()


def validation_mm(net: torch.nn.Module, x: torch.Tensor, y: torch.Tensor, bone_mm: np.ndarray, idx: HandIndex) -> float:
    """Root-relative MPJPE at the ground-truth scale (prediction x true reference bone), mm."""
    net.eval()
    with torch.no_grad():
        err = (centre_on_palm(net(x), idx) - y).norm(dim=-1).numpy() * bone_mm[:, None]
    net.train()
    return float(err.mean())


def train_lifter(lifter: LifterConfig = LifterConfig(), train: TrainConfig = TrainConfig(),
                 synth: SynthConfig = SynthConfig(), model: str = "hand",
                 progress: Callable[[int, float, float], None] | None = None,
                 should_stop: Callable[[], bool] | None = None) -> TrainResult:
    """Train one lifter network; `progress(step, fraction_of_budget, loss)` is called as it goes;
    `should_stop()` True ends the training early (the network so far is validated and kept)."""
    torch.manual_seed(train.seed)
    km = get_model(model)
    idx = HandIndex.of(km)
    a_hat = normalised_adjacency(adjacency(km))
    net = create_lifter(lifter, a_hat)
    rng = np.random.default_rng(train.seed)
    pool = articulations(train.pool, rng, synth.thumb_cmc_min_deg)
    xv, yv, bone_v = batch_tensors(sample_hands(train.val_hands, train.seed + VAL_SEED_OFFSET, synth), idx)
    opt = torch.optim.AdamW(net.parameters(), lr=train.lr, weight_decay=train.weight_decay)
    budget = train.minutes * 60.0
    cpu0, wall0 = time.process_time(), time.perf_counter()
    history: list[dict] = []
    step = 0
    loss_ema = float("nan")
    while True:
        used = time.process_time() - cpu0
        frac = used / budget if budget > 0 else 1.0
        if train.max_steps is not None:
            frac = max(frac, step / train.max_steps) if budget > 0 else step / train.max_steps
        if frac >= 1.0 or (should_stop is not None and should_stop()):
            break
        for g in opt.param_groups:  # cosine decay over the budget, a short warm-up
            g["lr"] = train.lr * min(1.0, (step + 1) / 100) * 0.5 * (1.0 + math.cos(math.pi * min(frac, 1.0)))
        hands = place_hands(pool[rng.integers(0, len(pool), train.batch_size)], rng, synth)
        x, y, _ = batch_tensors(hands, idx)
        loss = mpjpe_loss(centre_on_palm(net(x), idx), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        value = loss.item()
        loss_ema = value if math.isnan(loss_ema) else 0.98 * loss_ema + 0.02 * value
        if progress is not None:
            progress(step, min(frac, 1.0), loss_ema)
        if step % train.eval_every == 0:
            history.append({"step": step, "cpu_s": time.process_time() - cpu0, "loss": loss_ema,
                            "val_mpjpe_mm": validation_mm(net, xv, yv, bone_v, idx)})
    val = validation_mm(net, xv, yv, bone_v, idx)
    history.append({"step": step, "cpu_s": time.process_time() - cpu0, "loss": loss_ema, "val_mpjpe_mm": val})
    bundle = LifterBundle(lifter=lifter, model=km, state_dict=net.state_dict(),
                          training={"train": train.to_dict(), "synth": synth.to_dict(), "steps": step,
                                    "cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - wall0,
                                    "val_mpjpe_gt_scale_mm": val, "history": history})
    return TrainResult(bundle, step, time.process_time() - cpu0, time.perf_counter() - wall0, history, val)
