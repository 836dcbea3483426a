"""The plan of a training run: its budget, the scene and zoom networks' shares of it, the schedule's clock.

    >>> plan = RunPlan.from_recipe(load_recipe("hand-body-nzl"), steps_per_epoch=6)       # doctest: +SKIP
    >>> plan.scene_minutes, plan.total_steps                                            # doctest: +SKIP
    (None, 180)

A run trains the scene network, then (when the recipe enables it and the keypoint model has
hands) the hand zoom network. Its budget is the recipe's `train` section: `epochs`, and
optionally `max_steps` and `max_minutes`; the first budget spent ends the scene network's training.

- Time: with `train.max_minutes` M the scene network trains for M x (1 - `hand_zoom.share`)
  minutes (all M without a zoom network), the zoom network for what is left of M after it
  (its crop cutting included).
- Steps: without a time limit, or with `train.max_steps` (a step budget bounds every stage, however
  many minutes are given), the zoom network trains `hand_zoom.steps` steps, or (None)
  `hand_zoom.step_ratio` zoom steps per scene step in the same share; with minutes too, whichever
  budget ends first ends it.
- The schedule's clock: the learning rate's progress (0 at the start, 1 at the end, see
  `pifhands.training.schedule.lr_factor`) is the largest spent fraction of the scene network's
  budgets: its steps (epochs x steps per epoch, or `max_steps` when fewer) and, with a time
  limit, its minutes. A time budget therefore runs the schedule on the training clock, a step
  budget on the step count, and the learning rate reaches its floor (`optim.min_lr_ratio`)
  when the run ends, whichever budget ends it (each step takes the rate of the progress where it
  ends, so the last step runs at the floor). The zoom network's schedule runs over its own
  budget the same way (`pifhands.handzoom.train.train_zoom`).

A run is finished when the scene network's budget is spent and, when the plan trains a zoom
network, the checkpoint holds one trained with the budget this plan gives it (`zoom_key`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping

from pifhands.handzoom.groups import hand_groups
from pifhands.skeletons import get_model
from pifhands.training.recipe import Recipe


@dataclass(frozen=True)
class ZoomBudget:
    """The zoom network's budget: minutes (crop cutting included), steps, or both (whichever ends first)."""

    minutes: float | None
    steps: int | None


@dataclass(frozen=True)
class RunPlan:
    """A run's budget and its split between the scene and the zoom network (see the module's docstring)."""

    epochs: int
    max_steps: int | None
    max_minutes: float | None
    zoom: bool
    zoom_share: float
    zoom_steps: int | None
    zoom_step_ratio: float
    zoom_config: Mapping[str, Any]
    steps_per_epoch: int | None = None

    @classmethod
    def from_recipe(cls, recipe: Recipe | Mapping[str, Any], steps_per_epoch: int | None = None) -> "RunPlan":
        """The plan of a recipe; `steps_per_epoch` (None: not known yet) sets the step budget of the epochs."""
        r = Recipe.from_config(recipe)
        t, z = r.train, r.hand_zoom
        zoom = bool(z.enabled) and bool(hand_groups(get_model(r.model)))
        return cls(epochs=int(t.epochs), max_steps=None if not t.max_steps else int(t.max_steps),
                   max_minutes=None if not t.max_minutes else float(t.max_minutes), zoom=zoom,
                   zoom_share=float(z.share), zoom_steps=None if z.steps is None else int(z.steps),
                   zoom_step_ratio=float(z.step_ratio), zoom_config=z.config.to_dict(),
                   steps_per_epoch=steps_per_epoch)

    # ---- the scene network ---------------------------------------------------------------------
    @property
    def total_steps(self) -> int | None:
        """The scene network's step budget: the epochs' steps, or `max_steps` when fewer (None: not known yet)."""
        if self.steps_per_epoch is None:
            return self.max_steps
        steps = self.epochs * max(1, int(self.steps_per_epoch))
        return min(steps, self.max_steps) if self.max_steps else steps

    @property
    def scene_minutes(self) -> float | None:
        """The scene network's time budget (None: no time limit)."""
        if self.max_minutes is None:
            return None
        return self.max_minutes * (1.0 - self.zoom_share) if self.zoom else self.max_minutes

    @property
    def clock(self) -> str:
        """`time` when a time budget can end the run, else `steps` (what `progress` counts)."""
        return "time" if self.scene_minutes else "steps"

    def progress(self, step: int, seconds: float) -> float:
        """The schedule's progress in 0..1: the largest spent fraction of the scene network's budgets."""
        total = self.total_steps
        p = step / max(1, total) if total else 0.0
        if self.scene_minutes:
            p = max(p, seconds / (60.0 * self.scene_minutes))
        return min(1.0, max(0.0, p))

    def ended_by(self, epoch: int, step: int, seconds: float) -> str | None:
        """What ended the scene network's training (None: its budget is not spent)."""
        if epoch >= self.epochs:
            return f"all {self.epochs} epochs"
        if self.max_steps and step >= self.max_steps:
            return f"step budget ({self.max_steps} steps)"
        if self.scene_minutes and seconds >= 60.0 * self.scene_minutes:
            return f"time budget ({self.scene_minutes:g} min)"
        return None

    def out_of_budget(self, step: int, seconds: float) -> bool:
        """Whether a step or time budget is spent (the epochs are counted by the loop)."""
        return bool(self.max_steps and step >= self.max_steps) or \
            bool(self.scene_minutes and seconds >= 60.0 * self.scene_minutes)

    # ---- the zoom network ----------------------------------------------------------------------
    def _zoom_steps(self, scene_steps: int) -> int:
        """The zoom network's steps by the step rule: `hand_zoom.steps`, else the step ratio in its share."""
        if self.zoom_steps is not None:
            return int(self.zoom_steps)
        share = self.zoom_share
        return max(1, round(scene_steps * self.zoom_step_ratio * share / (1.0 - share)))

    def zoom_budget(self, scene_seconds: float, scene_steps: int) -> ZoomBudget:
        """The zoom network's budget after a scene network that trained `scene_seconds` and `scene_steps`:
        what is left of `max_minutes`, and steps by the step rule without a time limit or with `max_steps`
        (a step budget bounds both networks, whatever the minutes: whichever ends first)."""
        minutes = None if self.max_minutes is None else max(0.0, self.max_minutes - scene_seconds / 60.0)
        steps = self._zoom_steps(scene_steps) if self.max_minutes is None or self.max_steps else None
        return ZoomBudget(minutes, steps)

    def zoom_key(self, scene_steps: int) -> dict[str, Any]:
        """What a trained zoom network must have been planned with to count as this plan's (stored in its entry)."""
        key: dict[str, Any] = {"max_minutes": self.max_minutes, "config": dict(self.zoom_config)}
        steps = self.zoom_budget(0.0, scene_steps).steps
        if steps is not None:
            key["steps"] = steps
        if self.max_minutes is not None:
            key["share"] = self.zoom_share
        return key

    def zoom_done(self, entry: Mapping[str, Any] | None, scene_steps: int) -> bool:
        """Whether a checkpoint's zoom entry is the one this plan trains (True when the plan trains none)."""
        if not self.zoom:
            return True
        meta = (entry or {}).get("meta") if isinstance(entry, Mapping) else None
        return isinstance(meta, Mapping) and meta.get("plan") == self.zoom_key(scene_steps)

    def finished(self, train_state: Mapping[str, Any] | None, zoom_entry: Mapping[str, Any] | None) -> str | None:
        """What finished a run whose checkpoint holds `train_state` and `zoom_entry` (None: not finished)."""
        ts = train_state or {}
        try:
            epoch, step, seconds = int(ts["epoch"]), int(ts["step"]), float(ts["train_seconds"])
        except (KeyError, TypeError, ValueError):
            return None
        reason = self.ended_by(epoch, step, seconds)
        if reason is None or not self.zoom_done(zoom_entry, step):
            return None
        return reason

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "zoom_config": dict(self.zoom_config), "scene_minutes": self.scene_minutes,
                "total_steps": self.total_steps, "clock": self.clock}
