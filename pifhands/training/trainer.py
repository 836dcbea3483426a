"""The training loop: optimiser, schedule, EMA, mixed precision, validation, checkpoints and logs.

A run's state is fully in its checkpoint (weights, EMA, optimiser, step counters, RNG), and the
data order and augmentation depend only on (seed, epoch, index), so `resume` continues exactly:
a run interrupted at any point and resumed from its last checkpoint ends with the same weights
as one that never stopped.

Constructing a `Trainer` changes no process-wide state. Its network's initial weights are drawn
from `train.seed` (on a fork of torch's generator, which is left as it was); torch's thread count
and the global generators are the caller's to set, once per process, with `prepare_process(config)`
(or `set_threads` and `seed_everything`). A resumed run restores the global generators' states of
its checkpoint when `run` starts.

Several processes (`torchrun`, `pifhands.training.distributed`): each process gets the
`DistContext` of its rank; the network is wrapped in DistributedDataParallel, each process loads
its slice of every global batch (`train.batch_size` is the global batch), the logged losses are
means over the processes, and rank 0 alone logs, validates, checkpoints and plots. The clock of
the time budget is the slowest process's, so every process stops at the same step.

The recipe in force is the typed `Recipe` (`pifhands.training.recipe`), made once from the dict
the trainer is given; the run's budget, its split with the hand zoom network and the schedule's
clock are its `RunPlan` (`pifhands.training.plan`). A save writes `last.pt` (everything a resumed
run needs, the zoom network's entry included when there is one) and `model.pt` (the weights that
prediction needs); `epoch<N>.pt` files only when `train.keep_epochs` asks for them.
"""
from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader

from pifhands.training.datasets import EpochSampler, PoseDataset, collate, load_rgb, to_float
from pifhands.errors import RunFailure, UserError
from pifhands.network.checkpoint import read_checkpoint, rng_state, save_checkpoint, save_weights, set_rng_state
from pifhands.network.losses import composite_loss
from pifhands.network.model import PoseNetwork
from pifhands.training.plan import RunPlan
from pifhands.training.recipe import OptimSettings, Recipe
from pifhands.training.distributed import SINGLE, DistContext, ShardSampler, all_max, all_mean, barrier, \
    per_process_batch, wrap_model
from pifhands.training.ema import WeightEMA
from pifhands.training.log import LossWindow, append_record, drop_records_after, write_plots
from pifhands.training.schedule import lr_factor

LOG = logging.getLogger(__name__)


class TrainingDiverged(RunFailure):
    """The loss, the gradients or the weights became NaN or infinite."""


def seed_everything(seed: int) -> None:
    """Seed torch's and NumPy's global generators."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)


def set_threads(n: int | None) -> None:
    """Set torch's CPU thread count (None or 0: leave torch's default)."""
    if n:
        torch.set_num_threads(int(n))


def prepare_process(config: Mapping[str, Any] | Recipe) -> None:
    """The process-wide settings a recipe asks for: `train.threads`, then the global seeds from `train.seed`.

    Call it once before constructing the `Trainer` (as `pifhands train` does).
    """
    t = Recipe.from_config(config).train
    set_threads(t.threads)
    seed_everything(int(t.seed))


def pick_device(name: str) -> torch.device:
    """`auto`: CUDA when available, else the CPU; any other name as torch reads it."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


#: `optim.amp` names of the mixed-precision types
AMP_DTYPES = {"fp16": torch.float16, "float16": torch.float16, "bf16": torch.bfloat16, "bfloat16": torch.bfloat16}


def autocast_dtype(amp: bool | str | None, device: torch.device) -> torch.dtype | None:
    """The autocast type `optim.amp` asks for on a device (None: full precision).

    `true` is float16 on CUDA and nothing on the CPU (the default recipe's setting);
    `"fp16"` / `"bf16"` name the type (bf16 also runs on the CPU; fp16 there is refused with a
    warning); `false` / `"off"`: full precision.
    """
    if amp is None or amp is False or str(amp).lower() in ("off", "none", "false", ""):
        return None
    if amp is True or str(amp).lower() == "true":
        return torch.float16 if device.type == "cuda" else None
    key = str(amp).lower()
    if key not in AMP_DTYPES:
        raise UserError(f"optim.amp {amp!r}: choose true, false, fp16 or bf16")
    dtype = AMP_DTYPES[key]
    if device.type == "cuda":
        if dtype == torch.bfloat16 and not torch.cuda.is_bf16_supported():
            raise UserError(f"optim.amp bf16: {torch.cuda.get_device_name(device)} has no bfloat16; use fp16")
        return dtype
    if device.type == "cpu" and dtype == torch.bfloat16:
        return dtype
    LOG.warning("optim.amp %s is not used on %s: training in float32 (bf16 runs on CPUs and GPUs, fp16 on GPUs)",
                key, device.type)
    return None


def build_optimizer(net: torch.nn.Module, optim: OptimSettings) -> torch.optim.Optimizer:
    """SGD (Nesterov) or AdamW from the recipe's `optim` section; no weight decay on biases and norms."""
    decay, no_decay = [], []
    for name, p in net.named_parameters():
        (no_decay if p.ndim <= 1 else decay).append(p)
    groups = [{"params": decay, "weight_decay": float(optim.weight_decay)},
              {"params": no_decay, "weight_decay": 0.0}]
    kind = optim.optimizer.lower()
    if kind == "sgd":
        return torch.optim.SGD(groups, lr=float(optim.lr), momentum=float(optim.momentum),
                               nesterov=bool(optim.nesterov))
    if kind == "adamw":
        return torch.optim.AdamW(groups, lr=float(optim.lr))
    raise UserError(f"unknown optimizer {optim.optimizer!r} (sgd, adamw)")


def epoch_files(folder: Path) -> list[Path]:
    """The `epoch<N>.pt` checkpoints in a run folder, oldest epoch first."""
    found = [p for p in folder.glob("epoch*.pt") if p.stem[5:].isdigit()]
    return sorted(found, key=lambda p: int(p.stem[5:]))


class Trainer:
    """Train a PoseNetwork on records of (image ref, Sample).

    Args:
        config: a recipe (a dict over `pifhands.training.recipe.default_config`, or a `Recipe`).
        out_dir: checkpoints (`last.pt`, `model.pt`, `epoch<N>.pt` when kept), `log.jsonl`, `loss.png`, `ap.png`.
        train_records / val_records: lists of (path or RGB array, Sample).
        resume: checkpoint path to continue from (True: `out_dir/last.pt`).
        validate_fn: optional override `f(net) -> dict` for per-epoch validation.
        dist: this process's place among several (`pifhands.training.distributed.init_from_env`);
            default: a single process.
        clock: the seconds of the training clock (the time budget counts its differences over the steps).
    """

    def __init__(self, config: Mapping[str, Any] | Recipe, out_dir: str | Path, train_records: Sequence,
                 val_records: Sequence = (), resume: str | Path | bool | None = None,
                 validate_fn: Callable[[PoseNetwork], Mapping[str, Any]] | None = None,
                 progress: bool = True, dist: DistContext = SINGLE,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.recipe = Recipe.from_config(config)
        self.config = json.loads(json.dumps(self.recipe.config))  # the merged recipe, as logs and checkpoints store it
        self.dist = dist
        self.clock = clock
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        self.log_path = self.out / "log.jsonl"
        # several sources mixed with weights (`pifhands.masking.mixing.FusedRecords`) bring their sampler
        self._weighted_sampler = getattr(train_records, "sampler", None)
        self.train_records = list(train_records)
        self.val_records = list(val_records)
        self.validate_fn = validate_fn
        self.progress = progress and dist.is_main
        t = self.recipe.train
        self.device = dist.device if dist.device is not None else pick_device(t.device)
        self.seed = int(t.seed)
        self._build_model()
        self.batch_size = int(t.batch_size)  # the global batch, over all processes
        self.process_batch = per_process_batch(self.batch_size, dist)
        if len(self.train_records) < self.batch_size:
            # full batches only (drop_last): an epoch would hold no step, and training would loop
            raise UserError(f"the training set holds {len(self.train_records)} images, fewer than one batch "
                            f"of {self.batch_size}; use more images or a smaller batch size (train.batch_size)")
        self.steps_per_epoch = max(1, len(self.train_records) // self.batch_size)
        self.plan = RunPlan.from_recipe(self.recipe, self.steps_per_epoch)
        self.total_steps = int(self.plan.total_steps)
        self.epoch = 0
        self.epoch_step = 0
        self.step = 0
        self.images_seen = 0
        self.train_seconds = 0.0
        self.history: list[dict[str, Any]] = []
        self._rng_to_restore: Mapping[str, Any] | None = None
        #: the zoom network's checkpoint entry (`pifhands.handzoom.stage.zoom_state`), saved with the scene network
        self.zoom_entry: Mapping[str, Any] | None = None
        self.dataset = PoseDataset(self.train_records, self.recipe.augment, self.recipe.fields)
        self._probe: tuple[torch.Tensor, dict[str, torch.Tensor]] | None = None  # the last batch, for checks
        self.saved_step: int | None = None  # the step of the newest checkpoint this run wrote or resumed from
        record = {"type": "config", "config": self.config, "resumed_from": str(resume) if resume else None,
                  "n_train": len(self.train_records), "n_val": len(self.val_records),
                  "steps_per_epoch": self.steps_per_epoch, "plan": self.plan.to_dict(), "device": str(self.device)}
        if dist.is_distributed:
            record.update(processes=dist.world_size, backend=dist.backend)
        if resume:
            self._resume(self.out / "last.pt" if resume is True else Path(resume))
            # records written after the checkpoint belong to steps this run does again
            if dist.is_main and drop_records_after(self.log_path, self.step):
                record["type"] = "resume"  # the log's first line stays the run's config
                record["step"] = self.step
        self._log(record)

    def _build_model(self) -> None:
        """The network (initial weights drawn from `train.seed`), its optimiser, EMA and AMP scaler.

        `self.net` is the network itself (checkpoints, EMA, validation); `self.model` the module a
        training step calls: `self.net`, or DistributedDataParallel around it for several processes.
        """
        network, t = self.recipe.network, self.recipe.train
        with torch.random.fork_rng(devices=[]):  # torch's CPU generator is restored on exit
            torch.default_generator.manual_seed(self.seed)  # the weights are initialised on the CPU
            net = PoseNetwork(self.recipe.model, network.network_config, pretrained=network.pretrained)
        self.channels_last = bool(t.channels_last)
        net = net.to(self.device)
        if self.channels_last:
            net = net.to(memory_format=torch.channels_last)
        self.net, self.model = wrap_model(net, self.dist, sync_batchnorm=bool(t.sync_batchnorm))
        self.optim_cfg = self.recipe.optim
        self.optimizer = build_optimizer(self.net, self.optim_cfg)
        self.ema = WeightEMA(self.net, float(self.optim_cfg.ema_decay)) if self.optim_cfg.ema_decay else None
        self.amp_dtype = autocast_dtype(self.optim_cfg.amp, self.device)
        self.use_amp = self.amp_dtype is not None
        # fp16 needs its gradients scaled (bf16 has float32's range)
        fp16_cuda = self.amp_dtype == torch.float16 and self.device.type == "cuda"
        self.scaler = torch.amp.GradScaler("cuda", enabled=fp16_cuda)

    # ---- state -----------------------------------------------------------
    def train_state(self) -> dict[str, Any]:
        """Everything a resumed run restores, with the plan it ran under and whether the scene network is done."""
        return {"epoch": self.epoch, "epoch_step": self.epoch_step, "step": self.step,
                "images_seen": self.images_seen, "train_seconds": self.train_seconds,
                "optimizer": self.optimizer.state_dict(),
                "scheduler": {"kind": self.optim_cfg.schedule, "step": self.step, "clock": self.plan.clock,
                              "total_steps": self.total_steps, "train_seconds": self.train_seconds},
                "plan": self.plan.to_dict(), "finished": self.ended_by is not None,
                "scaler": self.scaler.state_dict() if self.scaler.is_enabled() else {},
                "rng": rng_state(), "history": self.history}

    @property
    def ended_by(self) -> str | None:
        """What ended the scene network's training (None: its budget is not spent)."""
        return self.plan.ended_by(self.epoch, self.step, self.train_seconds)

    def save(self, path: Path | None = None) -> None:
        """Checkpoint the run: `last.pt` (or `path`) to resume from, holding the zoom network's entry when
        there is one, and `model.pt` beside it, the weights prediction needs. Refuses (TrainingDiverged)
        weights that are not finite or give non-finite fields, so that both always hold the last good
        state. Rank 0 alone writes; the others return."""
        if not self.dist.is_main:
            return
        self._check_healthy()
        path = self.out / "last.pt" if path is None else Path(path)
        ema = self.ema.state if self.ema else None
        save_checkpoint(path, self.net, self.config, ema_state=ema, train_state=self.train_state(),
                        hand_zoom=self.zoom_entry, epoch=self.epoch, step=self.step)
        if path.name == "last.pt":
            save_weights(path.with_name("model.pt"), self.net, self.config, ema_state=ema, hand_zoom=self.zoom_entry,
                         epoch=self.epoch, step=self.step)
        self.saved_step = self.step

    def _diverged(self, what: str) -> TrainingDiverged:
        last = self.out / "last.pt"
        if self.saved_step is not None and last.is_file():
            kept = (f"the last good checkpoint {last} (step {self.saved_step}) is untouched; resume from it with "
                    f"a lower optim.lr (--lr) or check the data")
        else:
            kept = "no checkpoint was written; lower optim.lr (--lr) or check the data"
        return TrainingDiverged(f"{what} at epoch {self.epoch + 1} step {self.step}; stopping. {kept}")

    def _check_healthy(self) -> None:
        """Raise TrainingDiverged unless every weight, buffer and EMA weight is finite and the last
        batch, run in evaluation mode, gives a finite loss."""
        tensors = list(self.net.state_dict().items()) + list((self.ema.state if self.ema else {}).items())
        for name, v in tensors:
            if v.is_floating_point() and not bool(torch.isfinite(v).all()):
                raise self._diverged(f"weight {name} is not finite")
        if self._probe is None:
            return
        x, tg = self._probe
        was_training = self.net.training
        self.net.eval()
        try:
            with torch.no_grad():
                _, parts = composite_loss(self.net(x), tg, self.net.config.head, self.recipe.loss)
        finally:
            self.net.train(was_training)
        if not math.isfinite(parts["total"]):
            raise self._diverged(f"the weights give a loss of {parts['total']}")

    def _resume(self, path: Path) -> None:
        data = read_checkpoint(path)
        ts = data.get("train_state")
        if not ts:
            raise UserError(f"{path} holds no training state to resume from")
        self.net.load_state_dict(data["state_dict"])
        if self.ema is not None and data.get("ema_state_dict"):
            self.ema.load(data["ema_state_dict"])
        self.optimizer.load_state_dict(ts["optimizer"])
        if self.scaler.is_enabled() and ts.get("scaler"):
            self.scaler.load_state_dict(ts["scaler"])
        self.epoch, self.epoch_step, self.step = int(ts["epoch"]), int(ts["epoch_step"]), int(ts["step"])
        self.images_seen = int(ts["images_seen"])
        self.train_seconds = float(ts["train_seconds"])
        self.history = list(ts.get("history", []))
        self._rng_to_restore = ts["rng"]  # global generators: set when the run continues, not here
        self.zoom_entry = data.get("hand_zoom")
        self.saved_step = self.step
        LOG.info("resumed from %s at epoch %d step %d", path, self.epoch_number, self.step)

    def _log(self, record: dict[str, Any]) -> None:
        if self.dist.is_main:
            append_record(self.log_path, record)

    @property
    def epoch_number(self) -> int:
        """The epoch as logs and bars count it, from 1: the one in progress, else the last one finished."""
        return self.epoch + (1 if self.epoch_step else 0)

    def _log_train(self, loss: Mapping[str, float], lr: float) -> None:
        """A `train` record: the mean loss parts of the steps since the previous one, and `lr`, the
        learning rate of its last step."""
        self._log({"type": "train", "epoch": self.epoch_number, "step": self.step, "images_seen": self.images_seen,
                   "train_seconds": round(self.train_seconds, 2), "lr": lr, "loss": dict(loss)})

    # ---- loop ------------------------------------------------------------
    def _set_lr(self) -> float:
        """The learning rate of the next step: the schedule where the step ends (`RunPlan.progress` after one
        more step, and the mean step's seconds so far), so that the last step of the budget runs at the floor."""
        step_seconds = self.train_seconds / self.step if self.step else 0.0
        progress = self.plan.progress(self.step + 1, self.train_seconds + step_seconds)
        lr = float(self.optim_cfg.lr) * lr_factor(self.step, progress, self.optim_cfg)
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        return lr

    def _loader(self) -> DataLoader:
        t = self.recipe.train
        start = self.epoch_step * self.batch_size
        fused = self._weighted_sampler
        sampler = (fused(self.seed, self.epoch, start) if fused is not None
                   else EpochSampler(len(self.train_records), self.seed, self.epoch, start))
        if self.dist.is_distributed:  # every process draws the same order and takes its slice of each batch
            sampler = ShardSampler(sampler, self.dist.rank, self.dist.world_size, self.process_batch)
        workers = int(t.workers)
        pin = bool(t.pin_memory) and self.device.type == "cuda"
        return DataLoader(self.dataset, batch_size=self.process_batch, sampler=sampler, num_workers=workers,
                          collate_fn=collate, drop_last=True, persistent_workers=False,
                          prefetch_factor=4 if workers else None, pin_memory=pin)

    def _out_of_budget(self) -> bool:
        return self.plan.out_of_budget(self.step, self.train_seconds)

    def train_step(self, images: torch.Tensor, targets: Mapping[str, torch.Tensor]) -> dict[str, float]:
        """One optimiser step on a batch; returns the named loss parts, `lr` and (when clipping) `grad_norm`."""
        self.model.train()
        lr = self._set_lr()
        x = to_float(images.to(self.device, non_blocking=True))
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        tg = {k: v.to(self.device, non_blocking=True) for k, v in targets.items()}
        with torch.autocast(self.device.type, dtype=self.amp_dtype, enabled=self.use_amp):
            raw = self.model(x)
        total, parts = composite_loss(raw, tg, self.net.config.head, self.recipe.loss)
        if self.dist.is_distributed:  # the global batch's loss parts, the same on every process
            parts = dict(zip(parts, all_mean(self.dist, list(parts.values()))))
        if not math.isfinite(parts["total"]):
            raise self._diverged(f"loss became {parts['total']}")
        self._probe = (x, tg)
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(total).backward()
        self._clip_gradients(parts)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        if self.ema is not None:
            self.ema.update(self.net)
        parts["lr"] = lr
        return parts

    def _clip_gradients(self, parts: dict[str, float]) -> None:
        """Clip the gradient norm to `optim.clip_grad_norm` (if set), recording the norm before clipping."""
        clip = float(self.optim_cfg.clip_grad_norm or 0)
        if clip <= 0:
            return
        self.scaler.unscale_(self.optimizer)
        norm = torch.nn.utils.clip_grad_norm_(self.net.parameters(), clip)
        parts["grad_norm"] = float(norm)
        if not math.isfinite(parts["grad_norm"]) and not self.scaler.is_enabled():
            raise self._diverged(f"gradient norm became {parts['grad_norm']}")

    def run(self) -> dict[str, Any]:
        """Train until `train.epochs`, `train.max_minutes` or `train.max_steps` (the plan's budget); returns
        the last validation. A run whose budget is spent (a resumed finished run) does nothing and writes nothing."""
        if self.ended_by is not None:
            return {}
        if self._rng_to_restore is not None:  # a resumed run continues the process state it saved
            set_rng_state(self._rng_to_restore)
            self._rng_to_restore = None
        epochs = int(self.recipe.train.epochs)
        last_val: dict[str, Any] = {}
        stopped = False
        while self.epoch < epochs and not stopped:
            stopped = self._train_epoch()
            self._close_epoch(stopped)
            if self._validation_due(stopped) and self.dist.is_main:
                last_val = self.validate()
                self.save()
            barrier(self.dist)  # the next epoch's clock starts on every process after rank 0's validation
        self.write_plots()
        barrier(self.dist)  # rank 0's last checkpoint is written when every process returns
        return last_val

    def _train_epoch(self) -> bool:
        """The steps of the current epoch from `epoch_step` on, logged and checkpointed; True if the budget ran out."""
        from tqdm import tqdm

        t = self.recipe.train
        log_every = max(1, int(t.log_every))
        ckpt_every = int(t.checkpoint_every or 0)
        epochs = int(t.epochs)
        bar = tqdm(total=self.steps_per_epoch, initial=self.epoch_step, desc=f"epoch {self.epoch + 1}/{epochs}",
                   unit="step", disable=not self.progress, leave=False, dynamic_ncols=True)
        steps_before, seconds_before = self.step, self.train_seconds
        window = LossWindow()
        stopped = False
        t_last = self.clock()
        for images, targets, _ in self._loader():
            parts = self.train_step(images, targets)
            now = self.clock()
            self.train_seconds += all_max(self.dist, now - t_last)  # one clock for all processes
            t_last = now
            self.step += 1
            self.epoch_step += 1
            self.images_seen += len(images) * self.dist.world_size
            window.add(parts)
            bar.update(1)
            bar.set_postfix_str(f"loss {parts['total']:.3f}, lr {parts['lr']:.2g}, "
                                f"{self.eta_text(self.step - steps_before, self.train_seconds - seconds_before)}",
                                refresh=False)
            if self.step % log_every == 0:
                self._log_train(window.take_mean(), parts["lr"])
            if ckpt_every and self.step % ckpt_every == 0:
                self.save()
                barrier(self.dist)
                t_last = self.clock()  # checkpoint writing is not training time
            if self._out_of_budget():
                stopped = True
                break
        bar.close()
        if window:  # the tail of the epoch that did not fill a logging window
            self._log_train(window.take_mean(), parts["lr"])
        return stopped

    def eta_text(self, steps: int, seconds: float) -> str:
        """The run's remaining time at the pace of `steps` in `seconds`, bounded by the scene network's time budget."""
        left_steps = self.total_steps - self.step
        left = max(0, left_steps) * seconds / max(1, steps)
        text = ""
        if self.plan.scene_minutes:
            budget = 60.0 * self.plan.scene_minutes
            left = min(left, max(0.0, budget - self.train_seconds))
            text = f" (budget {self.train_seconds / 60:.1f}/{budget / 60:.1f} min)"
        return f"run ends in {int(left // 60)}:{int(left % 60):02d}{text}"

    def summary(self) -> list[tuple[str, Any]]:
        """Rows of the end-of-run table: length, stop reason, best and last validation."""
        reason = self.ended_by or "stopped"
        rows: list[tuple[str, Any]] = [
            ("epochs", f"{self.epoch_number}/{self.plan.epochs}"), ("steps", self.step),
            ("images seen", self.images_seen),
            ("training minutes", f"{self.train_seconds / 60.0:.2f}"), ("ended by", reason)]
        scored = [h for h in self.history if isinstance(h.get("AP"), (int, float))]
        if scored:
            best = max(scored, key=lambda h: h["AP"])
            if best["AP"] > 0:
                rows.append(("best AP", f"{best['AP']:.3f} (epoch {best.get('epoch')}, step {best.get('step')})"))
            else:
                rows.append(("best AP", f"none above 0 yet ({len(scored)} validation{'s' * (len(scored) != 1)})"))
            rows.append(("last AP / AR", f"{scored[-1]['AP']:.3f} / {scored[-1].get('AR', float('nan')):.3f}"))
        losses = [h["val_loss"] for h in self.history if isinstance(h.get("val_loss"), (int, float))]
        if losses:
            rows.append(("last val loss", round(losses[-1], 4)))
        rows.append(("checkpoint", f"{self.out / 'last.pt'} (to resume), {self.out / 'model.pt'} (to predict)"))
        return rows

    def _close_epoch(self, stopped: bool) -> None:
        """Count a finished epoch and checkpoint (`last.pt`, `model.pt`; with `train.keep_epochs` N, also
        `epoch<N>.pt` unless the budget stopped the epoch, keeping the newest N)."""
        if not stopped or self.epoch_step >= self.steps_per_epoch:
            self.epoch += 1
            self.epoch_step = 0
        self.save()
        keep = int(self.recipe.train.keep_epochs or 0)
        if not stopped and keep > 0 and self.dist.is_main:
            self.save(self.out / f"epoch{self.epoch:03d}.pt")
            for old in epoch_files(self.out)[:-keep]:
                old.unlink(missing_ok=True)

    def _validation_due(self, stopped: bool) -> bool:
        """Validate every `train.val_every` epochs, after the last one and when the budget stops the run."""
        if not (self.val_records or self.validate_fn):
            return False
        t = self.recipe.train
        every = max(1, int(t.val_every))
        return stopped or self.epoch % every == 0 or self.epoch >= int(t.epochs)

    # ---- validation ------------------------------------------------------
    def eval_network(self) -> PoseNetwork:
        """The network to evaluate: a copy with the EMA weights when EMA is on."""
        if self.ema is None:
            return self.net
        net = PoseNetwork(self.net.keypoint_model, self.net.config).to(self.device)
        net.load_state_dict(self.ema.state)
        return net

    def validate(self) -> dict[str, Any]:
        t0 = time.perf_counter()
        net = self.eval_network()
        net.eval()
        if self.validate_fn is not None:
            stats = dict(self.validate_fn(net))
        else:
            stats = self._default_validation(net)
        stats.update({"type": "val", "epoch": self.epoch_number, "step": self.step, "images_seen": self.images_seen,
                      "train_seconds": round(self.train_seconds, 2),
                      "val_seconds": round(time.perf_counter() - t0, 2)})
        self.history.append({k: v for k, v in stats.items() if isinstance(v, (int, float, str))})
        self._log(stats)
        LOG.info("epoch %d step %d: AP %.3f AR %.3f val loss %.3f", self.epoch_number, self.step,
                 stats.get("AP", float("nan")), stats.get("AR", float("nan")), stats.get("val_loss", float("nan")))
        return stats

    def _default_validation(self, net: PoseNetwork) -> dict[str, Any]:
        """Loss terms and OKS AP/AR of `net` on the first `train.val_images` validation records."""
        from pifhands.evaluation.networks import Predictor, evaluate_predictor

        n = int(self.recipe.train.val_images or len(self.val_records))
        recs = self.val_records[:n]
        losses = self._validation_losses(net, recs)
        stats: dict[str, Any] = {"val_loss": losses.get("total", float("nan")), "val_losses": losses}
        predictor = Predictor(net, recipe=self.recipe,  # thresholds as for the run's checkpoint
                              scale=float(self.recipe.augment.base_scale), device=str(self.device))
        try:
            stats.update(evaluate_predictor(predictor, ((load_rgb(r), s) for r, s in recs)))
        except ValueError as exc:  # no ground truth to score against
            stats["AP_error"] = str(exc)
        return stats

    def _validation_losses(self, net: PoseNetwork, records: Sequence) -> dict[str, float]:
        """Mean loss parts over the records, each at the evaluation scale (no augmentation)."""
        ds = PoseDataset(records, self.recipe.augment, self.recipe.fields, train=False)
        losses: dict[str, float] = {}
        with torch.no_grad():
            for i in range(len(ds)):
                img, tg, _ = ds[i]
                raw = net(to_float(img[None].to(self.device)))
                _, parts = composite_loss(raw, {k: v[None].to(self.device) for k, v in tg.items()},
                                          net.config.head, self.recipe.loss)
                for k, v in parts.items():
                    losses[k] = losses.get(k, 0.0) + v / len(ds)
        return losses

    # ---- plots -----------------------------------------------------------
    def write_plots(self) -> None:
        """loss.png and ap.png of the run so far (see `pifhands.training.log.write_plots`); rank 0 only."""
        if not self.dist.is_main:
            return
        try:
            write_plots(self.log_path, self.out)
        except Exception as exc:  # plotting must never fail a finished run
            LOG.warning("could not write plots: %s", exc)
