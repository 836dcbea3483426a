"""The hand zoom network of a training run: its share of the budget, its training, its storage.

`pifhands train` trains the scene network first, for `(1 - hand_zoom.share)` of `--max-minutes`,
then the zoom network (`pifhands.handzoom`) on hand crops of the same training records (after
the same masking strategy: only labelled hands are crops) for the rest, counting the cutting of
the crops. The zoom network is written to `hand_zoom.pt` and into the run's `last.pt` under the
key `hand_zoom`, so that the one checkpoint holds what prediction needs.
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import torch

from pifhands._util.atomic import write_atomic
from pifhands.annotations.sample import Sample
from pifhands.errors import UserError
from pifhands.handzoom.bank import build_bank
from pifhands.handzoom.config import ZoomConfig
from pifhands.handzoom.groups import hand_groups
from pifhands.handzoom.network import HandZoomNet
from pifhands.handzoom.stage import zoom_state
from pifhands.handzoom.train import ZoomRun, train_zoom
from pifhands.network.checkpoint import atomic_torch_save
from pifhands.skeletons import get_model

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class ZoomPlan:
    """Whether a run trains a zoom network, and with what budget."""

    enabled: bool
    config: ZoomConfig
    share: float
    steps: int | None
    step_ratio: float

    def scene_minutes(self, total: float | None) -> float | None:
        """The scene network's part of a run's `--max-minutes` (None: no time limit)."""
        if total is None or not self.enabled:
            return total
        return total * (1.0 - self.share)

    def zoom_minutes(self, total: float | None) -> float | None:
        return None if total is None or not self.enabled else total * self.share

    def zoom_steps(self, scene_steps: int) -> int:
        """The zoom network's steps in a run without a time limit (`hand_zoom.steps`, else in
        proportion to the scene network's steps)."""
        if self.steps is not None:
            return int(self.steps)
        return max(1, round(scene_steps * self.step_ratio * self.share / (1.0 - self.share)))


def zoom_plan(config: Mapping[str, Any]) -> ZoomPlan:
    """The plan of a recipe's `hand_zoom` section; off for models without hands."""
    try:
        return _plan(config)
    except (TypeError, ValueError) as exc:
        raise UserError(f"recipe section hand_zoom: {exc}") from None


def _plan(config: Mapping[str, Any]) -> ZoomPlan:
    section = dict(config.get("hand_zoom") or {})
    enabled = bool(section.get("enabled", False)) and bool(hand_groups(get_model(config["model"])))
    share = float(section.get("share", 0.4))
    if not 0.0 < share < 1.0:
        raise ValueError(f"hand_zoom.share must lie strictly between 0 and 1, not {share}")
    steps = section.get("steps")
    if steps is not None and int(steps) < 1:
        raise ValueError(f"hand_zoom.steps must be a positive number of steps (or null), not {steps}")
    return ZoomPlan(enabled, ZoomConfig.from_dict(section), share, None if steps is None else int(steps),
                    float(section.get("step_ratio", 6.0)))


def attach_to_checkpoint(checkpoint: str | Path, state: Mapping[str, Any]) -> None:
    """Store a zoom network entry in a scene checkpoint (atomic rewrite)."""
    data = torch.load(checkpoint, map_location="cpu", weights_only=True)
    data["hand_zoom"] = dict(state)
    atomic_torch_save(data, checkpoint)


def train_run_zoom(config: Mapping[str, Any], records: Sequence[tuple[Any, Sample]], out_dir: str | Path,
                   minutes: float | None, progress: bool = True, seed: int = 0, device: str = "cpu",
                   scene_steps: int = 0,
                   on_evaluate: Callable[[HandZoomNet, ZoomRun], None] | None = None,
                   evaluate_every: float | None = None) -> dict[str, Any]:
    """Train the zoom network of a run and store it; returns its summary (also `hand_zoom.json`).

    `minutes` counts the crop cutting and the training; None trains `ZoomPlan.zoom_steps(scene_steps)` steps.
    `on_evaluate(net, run)` is called every `evaluate_every` minutes of training, outside the clock.
    """
    plan = zoom_plan(config)
    out = Path(out_dir)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        def bar(items):  # noqa: E306 - a progress wrapper for the crop cutting
            return tqdm(items, desc="hand crops", unit="img", leave=False)
    bank = build_bank(records, plan.config, progress=bar)
    bank_seconds = time.perf_counter() - t0
    remaining = None if minutes is None else max(0.0, minutes - bank_seconds / 60)
    steps = None if remaining is not None else plan.zoom_steps(scene_steps)
    LOG.info("hand zoom: %d hand crops from %d images in %.1f s; training %s", len(bank), len(records), bank_seconds,
             f"{remaining:.1f} min" if remaining is not None else f"{steps} steps")
    pbar = None
    if progress:
        from tqdm import tqdm
        pbar = tqdm(total=100, desc="hand zoom", unit="%", leave=False, bar_format="{l_bar}{bar}| {n:.0f}% [{elapsed}<{remaining}]{postfix}")

    def report(step: int, frac: float, losses: dict[str, float]) -> None:
        if pbar is not None:
            pbar.n = min(100.0, 100 * frac)
            pbar.set_postfix(step=step, loss=f"{losses['total']:.3f}", xy=f"{losses['xy']:.4f}")
    net, run = train_zoom(bank, plan.config, minutes=remaining, steps=steps,
                          seed=seed, device=device, progress=report, on_evaluate=on_evaluate,
                          evaluate_every=evaluate_every)
    if pbar is not None:
        pbar.close()
    summary = {"hand_crops": len(bank), "images": len(records), "bank_seconds": round(bank_seconds, 1),
               "steps": run.steps, "crops_seen": run.crops_seen, "train_seconds": round(run.seconds, 1),
               "model": config["model"], "sizes": bank.sizes or {}, "history": run.history}
    state = zoom_state(net, **{k: v for k, v in summary.items() if k != "history"})
    atomic_torch_save(state, out / "hand_zoom.pt")
    if (out / "last.pt").is_file():
        attach_to_checkpoint(out / "last.pt", state)
    write_atomic(out / "hand_zoom.json", lambda fh: json.dump(summary, fh, indent=1))
    return summary
