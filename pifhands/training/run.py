"""A training run from start to end: the scene network, then the hand zoom network, within one plan.

    >>> reason = finished_run(config, "runs/h1/last.pt")          # doctest: +SKIP
    >>> rows = train_networks(Trainer(config, "runs/h1", train, val, resume=True), train)  # doctest: +SKIP

`train_networks` trains what the run's plan (`pifhands.training.plan.RunPlan`) still has to train:
the scene network unless its budget is spent, then the zoom network unless the checkpoint holds
one trained under this plan (a scene network that trained on retrains it: its time budget is what
the scene network left). The trainer is the one writer of `last.pt` and `model.pt`: after the zoom
network it saves again with the zoom network's entry. `finished_run` tells, from a checkpoint
alone, whether a resumed run has anything left to train, so that resuming a finished run writes
nothing.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from pifhands.network.checkpoint import read_checkpoint
from pifhands.training.plan import RunPlan
from pifhands.training.recipe import Recipe
from pifhands.training.trainer import Trainer
from pifhands.training.zoom import train_run_zoom


def finished_run(config: Mapping[str, Any] | Recipe, checkpoint: str | Path) -> str | None:
    """What finished the run of `checkpoint` under the recipe `config` (None: it has training left)."""
    data = read_checkpoint(checkpoint)
    return RunPlan.from_recipe(config).finished(data.get("train_state"), data.get("hand_zoom"))


def finished_message(config: Mapping[str, Any] | Recipe, folder: str | Path, reason: str) -> str:
    """What `pifhands train --resume` says of a finished run: what ended it, and how to train on."""
    t = Recipe.from_config(config).train
    limits = [f"--epochs (now {t.epochs})"]
    limits.append(f"--max-minutes (now {t.max_minutes:g})" if t.max_minutes else "--max-minutes")
    limits.append(f"--max-steps (now {t.max_steps})" if t.max_steps else "--max-steps")
    return (f"{folder}: the run is finished ({reason}); nothing was trained or written. To train on, resume with "
            f"a larger {', '.join(limits[:-1])} or {limits[-1]}")


def train_networks(trainer: Trainer, records: Sequence, progress: bool = True) -> list[tuple[str, Any]]:
    """Train what the trainer's plan has left (scene network, then zoom network); returns the rows of the
    end-of-run table. Every process trains the scene network; rank 0 alone trains the zoom network."""
    step_before = trainer.step
    trainer.run()
    rows = trainer.summary()
    plan = trainer.plan
    if not trainer.dist.is_main or not plan.zoom:
        return rows
    if trainer.step == step_before and plan.zoom_done(trainer.zoom_entry, trainer.step):
        return rows + [("hand zoom", "trained before (inside last.pt and model.pt)")]
    budget = plan.zoom_budget(trainer.train_seconds, trainer.step)
    entry, summary = train_run_zoom(trainer.recipe, plan, records, trainer.out, budget, trainer.step,
                                    progress=progress, device=str(trainer.device))
    trainer.zoom_entry = entry
    trainer.save()
    return rows + [("hand zoom", f"{summary['steps']} steps on {summary['hand_crops']} hand crops, "
                                 f"{(summary['train_seconds'] + summary['bank_seconds']) / 60:.1f} min "
                                 f"(inside last.pt and model.pt)")]
