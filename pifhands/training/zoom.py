"""The hand zoom network of a training run: trained on the run's records within the budget its plan gives.

`pifhands train` trains the scene network first, then the zoom network (`pifhands.handzoom`) on
hand crops of the same training records (after the same masking strategy: only labelled hands
are crops) for the budget of the run's plan (`pifhands.training.plan.RunPlan.zoom_budget`),
counting the cutting of the crops. `train_run_zoom` returns the zoom network's checkpoint entry
(`pifhands.handzoom.stage.zoom_state`, with the plan it was trained under) and writes only its
summary (`hand_zoom.json`) and its log records (type `zoom`, with `lr`, in `log.jsonl`); the
trainer stores the entry in `last.pt` and `model.pt` (`Trainer.zoom_entry`, `Trainer.save`).
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from pifhands._util.atomic import write_atomic
from pifhands.annotations.sample import Sample
from pifhands.handzoom.bank import build_bank
from pifhands.handzoom.network import HandZoomNet
from pifhands.handzoom.stage import zoom_state
from pifhands.handzoom.train import ZoomRun, train_zoom
from pifhands.training.log import append_record, drop_records_of_type
from pifhands.training.plan import RunPlan, ZoomBudget
from pifhands.training.recipe import Recipe

LOG = logging.getLogger(__name__)


def train_run_zoom(recipe: Recipe | Mapping[str, Any], plan: RunPlan, records: Sequence[tuple[Any, Sample]],
                   out_dir: str | Path, budget: ZoomBudget, scene_steps: int, progress: bool = True,
                   device: str = "cpu", on_evaluate: Callable[[HandZoomNet, ZoomRun], None] | None = None,
                   evaluate_every: float | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """Train the zoom network of a run for `budget`; returns its checkpoint entry and its summary.

    `budget.minutes` counts the crop cutting and the training. The summary is also written to
    `out_dir/hand_zoom.json`, the loss and learning rate every 50 steps (and at the end) to
    `out_dir/log.jsonl` as `zoom` records (those of an earlier zoom training there are dropped).
    `on_evaluate(net, run)` is called every `evaluate_every` minutes of training, outside the clock.
    """
    r = Recipe.from_config(recipe)
    zoom_config = r.hand_zoom.config
    out = Path(out_dir)
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm

        def bar(items):  # noqa: E306 - a progress wrapper for the crop cutting
            return tqdm(items, desc="hand crops", unit="img", leave=False)
    bank = build_bank(records, zoom_config, progress=bar)
    bank_seconds = time.perf_counter() - t0
    remaining = None if budget.minutes is None else max(0.0, budget.minutes - bank_seconds / 60)
    LOG.info("hand zoom: %d hand crops from %d images in %.1f s; training %s", len(bank), len(records), bank_seconds,
             " and at most ".join(([f"{remaining:.1f} min"] if remaining is not None else [])
                                  + ([f"{budget.steps} steps"] if budget.steps is not None else [])))
    pbar = None
    if progress:
        from tqdm import tqdm
        pbar = tqdm(total=100, desc="hand zoom", unit="%", leave=False,
                    bar_format="{l_bar}{bar}| {n:.0f}% [{elapsed}<{remaining}]{postfix}")

    def report(step: int, frac: float, losses: dict[str, float]) -> None:
        if pbar is not None:
            pbar.n = min(100.0, 100 * frac)
            pbar.set_postfix(step=step, loss=f"{losses['total']:.3f}", xy=f"{losses['xy']:.4f}")
    net, run = train_zoom(bank, zoom_config, minutes=remaining, steps=budget.steps,
                          seed=int(r.train.seed), device=device, progress=report, on_evaluate=on_evaluate,
                          evaluate_every=evaluate_every)
    if pbar is not None:
        pbar.close()
    summary = {"hand_crops": len(bank), "images": len(records), "bank_seconds": round(bank_seconds, 1),
               "steps": run.steps, "crops_seen": run.crops_seen, "train_seconds": round(run.seconds, 1),
               "model": r.model, "sizes": bank.sizes or {},
               "budget": {"minutes": budget.minutes, "steps": budget.steps},
               "lr": zoom_config.lr, "min_lr_ratio": zoom_config.min_lr_ratio, "history": run.history}
    entry = zoom_state(net, **{k: v for k, v in summary.items() if k != "history"}, plan=plan.zoom_key(scene_steps))
    write_atomic(out / "hand_zoom.json", lambda fh: json.dump(summary, fh, indent=1))
    log_path = out / "log.jsonl"
    drop_records_of_type(log_path, "zoom")
    for h in run.history:
        terms = {k: v for k, v in h.items() if k not in ("step", "seconds", "lr")}
        append_record(log_path, {"type": "zoom", "step": h["step"], "train_seconds": round(h["seconds"], 2),
                                 "lr": h["lr"], "loss": terms})
    return entry, summary
