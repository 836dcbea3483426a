"""The training loop: optimiser, schedule, EMA, AMP (GPU only), validation, checkpoints and logs.

A run's state is fully in its checkpoint (weights, EMA, optimiser, step counters, RNG), and the
data order and augmentation depend only on (seed, epoch, index), so `resume` continues exactly:
a run interrupted at any point and resumed from its last checkpoint ends with the same weights
as one that never stopped.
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

from pifhands.training.datasets import EpochSampler, PoseDataset, collate, to_float
from pifhands.errors import UserError
from pifhands.network.checkpoint import read_checkpoint, rng_state, save_checkpoint, set_rng_state
from pifhands.network.losses import composite_loss
from pifhands.network.model import NetworkConfig, PoseNetwork
from pifhands.training import recipe as cfg
from pifhands.training.ema import WeightEMA
from pifhands.training.schedule import lr_factor

LOG = logging.getLogger(__name__)


class TrainingDiverged(UserError):
    """The loss became NaN or infinite."""


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def build_optimizer(net: torch.nn.Module, optim: Mapping[str, Any]) -> torch.optim.Optimizer:
    decay, no_decay = [], []
    for name, p in net.named_parameters():
        (no_decay if p.ndim <= 1 else decay).append(p)
    groups = [{"params": decay, "weight_decay": float(optim["weight_decay"])},
              {"params": no_decay, "weight_decay": 0.0}]
    kind = optim["optimizer"].lower()
    if kind == "sgd":
        return torch.optim.SGD(groups, lr=float(optim["lr"]), momentum=float(optim["momentum"]),
                               nesterov=bool(optim.get("nesterov", True)))
    if kind == "adamw":
        return torch.optim.AdamW(groups, lr=float(optim["lr"]))
    raise UserError(f"unknown optimizer {optim['optimizer']!r} (sgd, adamw)")


class Trainer:
    """Train a PoseNetwork on records of (image ref, Sample).

    Args:
        config: the merged recipe (see `pifhands.training.recipe.default_config`).
        out_dir: checkpoints (`last.pt`, `epoch<N>.pt`), `log.jsonl`, `loss.png`, `ap.png`.
        train_records / val_records: lists of (path or RGB array, Sample).
        resume: checkpoint path to continue from (True: `out_dir/last.pt`).
        validate_fn: optional override `f(net) -> dict` for per-epoch validation.
    """

    def __init__(self, config: Mapping[str, Any], out_dir: str | Path, train_records: Sequence,
                 val_records: Sequence = (), resume: str | Path | bool | None = None,
                 validate_fn: Callable[[PoseNetwork], Mapping[str, Any]] | None = None,
                 progress: bool = True) -> None:
        self.config = json.loads(json.dumps(config))  # a private, JSON-clean copy
        self.out = Path(out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        # several sources mixed with weights (`pifhands.masking.mixing.FusedRecords`) bring their sampler
        self._weighted_sampler = getattr(train_records, "sampler", None)
        self.train_records = list(train_records)
        self.val_records = list(val_records)
        self.validate_fn = validate_fn
        self.progress = progress
        t = self.config["train"]
        if t.get("threads"):
            torch.set_num_threads(int(t["threads"]))
        self.device = pick_device(t.get("device", "auto"))
        self.seed = int(t["seed"])
        torch.manual_seed(self.seed)
        np.random.seed(self.seed % 2**32)
        netcfg = NetworkConfig.from_dict(self.config["network"])
        self.net = PoseNetwork(self.config["model"], netcfg, pretrained=self.config["network"].get("pretrained")).to(self.device)
        self.optim_cfg = self.config["optim"]
        self.optimizer = build_optimizer(self.net, self.optim_cfg)
        self.ema = WeightEMA(self.net, float(self.optim_cfg["ema_decay"])) if self.optim_cfg.get("ema_decay") else None
        self.use_amp = bool(self.optim_cfg.get("amp")) and self.device.type == "cuda"
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.use_amp)
        self.batch_size = int(t["batch_size"])
        if len(self.train_records) < self.batch_size:
            # full batches only (drop_last): an epoch would hold no step, and training would loop
            raise UserError(f"the training set holds {len(self.train_records)} images, fewer than one batch "
                            f"of {self.batch_size}; use more images or a smaller --batch-size")
        self.steps_per_epoch = max(1, len(self.train_records) // self.batch_size)
        self.total_steps = self.steps_per_epoch * int(t["epochs"])
        self.epoch = 0
        self.epoch_step = 0
        self.step = 0
        self.images_seen = 0
        self.train_seconds = 0.0
        self.history: list[dict[str, Any]] = []
        self.dataset = PoseDataset(self.train_records, cfg.augment_config(self.config), cfg.field_config(self.config))
        if resume:
            self._resume(self.out / "last.pt" if resume is True else Path(resume))
        self.log_path = self.out / "log.jsonl"
        self._log({"type": "config", "config": self.config, "resumed_from": str(resume) if resume else None,
                   "n_train": len(self.train_records), "n_val": len(self.val_records),
                   "steps_per_epoch": self.steps_per_epoch, "device": str(self.device)})

    # ---- state -----------------------------------------------------------
    def train_state(self) -> dict[str, Any]:
        return {"epoch": self.epoch, "epoch_step": self.epoch_step, "step": self.step,
                "images_seen": self.images_seen, "train_seconds": self.train_seconds,
                "optimizer": self.optimizer.state_dict(),
                "scheduler": {"kind": self.optim_cfg.get("schedule"), "step": self.step,
                              "total_steps": self.total_steps, "train_seconds": self.train_seconds},
                "scaler": self.scaler.state_dict() if self.use_amp else {},
                "rng": rng_state(), "history": self.history}

    def save(self, path: Path) -> None:
        save_checkpoint(path, self.net, self.config, ema_state=self.ema.state if self.ema else None,
                        train_state=self.train_state(), epoch=self.epoch, step=self.step)

    def _resume(self, path: Path) -> None:
        data = read_checkpoint(path)
        ts = data.get("train_state")
        if not ts:
            raise UserError(f"{path} holds no training state to resume from")
        self.net.load_state_dict(data["state_dict"])
        if self.ema is not None and data.get("ema_state_dict"):
            self.ema.load(data["ema_state_dict"])
        self.optimizer.load_state_dict(ts["optimizer"])
        if self.use_amp and ts.get("scaler"):
            self.scaler.load_state_dict(ts["scaler"])
        self.epoch, self.epoch_step, self.step = int(ts["epoch"]), int(ts["epoch_step"]), int(ts["step"])
        self.images_seen = int(ts["images_seen"])
        self.train_seconds = float(ts["train_seconds"])
        self.history = list(ts.get("history", []))
        set_rng_state(ts["rng"])
        LOG.info("resumed from %s at epoch %d step %d", path, self.epoch, self.step)

    def _log(self, record: dict[str, Any]) -> None:
        with open(self.out / "log.jsonl", "a") as fh:
            fh.write(json.dumps(record) + "\n")

    # ---- loop ------------------------------------------------------------
    def _progress(self) -> float:
        p = self.step / max(1, self.total_steps)
        mm = self.config["train"].get("max_minutes")
        if self.optim_cfg.get("schedule_clock") == "time" and mm:
            p = max(p, self.train_seconds / (60.0 * float(mm)))
        return p

    def _set_lr(self) -> float:
        lr = float(self.optim_cfg["lr"]) * lr_factor(self.step, self._progress(), self.optim_cfg)
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        return lr

    def _loader(self) -> DataLoader:
        t = self.config["train"]
        start = self.epoch_step * self.batch_size
        fused = self._weighted_sampler
        sampler = (fused(self.seed, self.epoch, start) if fused is not None
                   else EpochSampler(len(self.train_records), self.seed, self.epoch, start))
        workers = int(t.get("workers", 0))
        return DataLoader(self.dataset, batch_size=self.batch_size, sampler=sampler, num_workers=workers,
                          collate_fn=collate, drop_last=True, persistent_workers=False,
                          prefetch_factor=4 if workers else None)

    def _out_of_budget(self) -> bool:
        t = self.config["train"]
        if t.get("max_minutes") and self.train_seconds >= 60.0 * float(t["max_minutes"]):
            return True
        return bool(t.get("max_steps")) and self.step >= int(t["max_steps"])

    def train_step(self, images: torch.Tensor, targets: Mapping[str, torch.Tensor]) -> dict[str, float]:
        self.net.train()
        lr = self._set_lr()
        x = to_float(images.to(self.device, non_blocking=True))
        tg = {k: v.to(self.device, non_blocking=True) for k, v in targets.items()}
        with torch.autocast("cuda", enabled=self.use_amp):
            raw = self.net(x)
        total, parts = composite_loss(raw, tg, self.net.config.head, cfg.loss_config(self.config))
        if not math.isfinite(parts["total"]):
            raise TrainingDiverged(
                f"loss became {parts['total']} at epoch {self.epoch} step {self.step} ({parts}); stopping. "
                f"The last good checkpoint {self.out / 'last.pt'} is untouched; lower optim.lr or "
                f"check the data, then --resume")
        self.optimizer.zero_grad(set_to_none=True)
        self.scaler.scale(total).backward()
        clip = float(self.optim_cfg.get("clip_grad_norm") or 0)
        if clip > 0:
            self.scaler.unscale_(self.optimizer)
            norm = torch.nn.utils.clip_grad_norm_(self.net.parameters(), clip)
            parts["grad_norm"] = float(norm)
            if not math.isfinite(parts["grad_norm"]) and not self.use_amp:
                raise TrainingDiverged(f"gradient norm became {parts['grad_norm']} at step {self.step}; stopping. "
                                       f"The last good checkpoint {self.out / 'last.pt'} is untouched")
        self.scaler.step(self.optimizer)
        self.scaler.update()
        if self.ema is not None:
            self.ema.update(self.net)
        parts["lr"] = lr
        return parts

    def run(self) -> dict[str, Any]:
        """Train until `train.epochs`, `train.max_minutes` or `train.max_steps`; returns the last validation."""
        from tqdm import tqdm

        t = self.config["train"]
        epochs = int(t["epochs"])
        log_every = max(1, int(t.get("log_every", 10)))
        ckpt_every = int(t.get("checkpoint_every", 0) or 0)
        last_val: dict[str, Any] = {}
        stopped = False
        while self.epoch < epochs and not stopped:
            bar = tqdm(total=self.steps_per_epoch, initial=self.epoch_step, desc=f"epoch {self.epoch}",
                       disable=not self.progress, leave=False, dynamic_ncols=True)
            running: dict[str, float] = {}
            t_last = time.perf_counter()
            for images, targets, _ in self._loader():
                parts = self.train_step(images, targets)
                now = time.perf_counter()
                self.train_seconds += now - t_last
                t_last = now
                self.step += 1
                self.epoch_step += 1
                self.images_seen += len(images)
                for k, v in parts.items():
                    running[k] = running.get(k, 0.0) + v
                bar.update(1)
                bar.set_postfix(loss=f"{parts['total']:.3f}", lr=f"{parts['lr']:.2g}")
                if self.step % log_every == 0:
                    n = log_every
                    mean = {k: v / n for k, v in running.items()}
                    running = {}
                    self._log({"type": "train", "epoch": self.epoch, "step": self.step,
                               "images_seen": self.images_seen, "train_seconds": round(self.train_seconds, 2),
                               "loss": mean})
                if ckpt_every and self.step % ckpt_every == 0:
                    self.save(self.out / "last.pt")
                    t_last = time.perf_counter()
                if self._out_of_budget():
                    stopped = True
                    break
            bar.close()
            if running:  # the tail of the epoch that did not fill a logging window
                n = self.step % log_every or log_every
                self._log({"type": "train", "epoch": self.epoch, "step": self.step, "images_seen": self.images_seen,
                           "train_seconds": round(self.train_seconds, 2), "loss": {k: v / n for k, v in running.items()}})
            if not stopped or self.epoch_step >= self.steps_per_epoch:
                self.epoch += 1
                self.epoch_step = 0
            self.save(self.out / "last.pt")
            if not stopped:
                self.save(self.out / f"epoch{self.epoch:03d}.pt")
            if self.val_records or self.validate_fn:
                every = max(1, int(t.get("val_every", 1)))
                if stopped or self.epoch % every == 0 or self.epoch >= epochs:
                    last_val = self.validate()
                    self.save(self.out / "last.pt")
        self.write_plots()
        return last_val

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
        stats.update({"type": "val", "epoch": self.epoch, "step": self.step, "images_seen": self.images_seen,
                      "train_seconds": round(self.train_seconds, 2),
                      "val_seconds": round(time.perf_counter() - t0, 2)})
        self.history.append({k: v for k, v in stats.items() if isinstance(v, (int, float, str))})
        self._log(stats)
        LOG.info("epoch %d step %d: AP %.3f AR %.3f val loss %.3f", self.epoch, self.step,
                 stats.get("AP", float("nan")), stats.get("AR", float("nan")), stats.get("val_loss", float("nan")))
        return stats

    def _default_validation(self, net: PoseNetwork) -> dict[str, Any]:
        from pifhands.training.datasets import load_rgb
        from pifhands.inference.predictor import Predictor, evaluate_predictor

        n = int(self.config["train"].get("val_images", 50) or len(self.val_records))
        recs = self.val_records[:n]
        stats: dict[str, Any] = {}
        ds = PoseDataset(recs, cfg.augment_config(self.config), cfg.field_config(self.config), train=False)
        losses: dict[str, float] = {}
        with torch.no_grad():
            for i in range(len(ds)):
                img, tg, _ = ds[i]
                raw = net(to_float(img[None].to(self.device)))
                _, parts = composite_loss(raw, {k: v[None].to(self.device) for k, v in tg.items()},
                                          net.config.head, cfg.loss_config(self.config))
                for k, v in parts.items():
                    losses[k] = losses.get(k, 0.0) + v / len(ds)
        stats["val_loss"] = losses.get("total", float("nan"))
        stats["val_losses"] = losses
        predictor = Predictor(net, decoder=cfg.decoder_settings(self.config),
                              scale=float(self.config["augment"]["base_scale"]), device=str(self.device))
        try:
            stats.update(evaluate_predictor(predictor, ((load_rgb(r), s) for r, s in recs)))
        except ValueError as exc:  # no ground truth to score against
            stats["AP_error"] = str(exc)
        return stats

    # ---- plots -----------------------------------------------------------
    def write_plots(self) -> None:
        try:
            write_plots(self.out / "log.jsonl", self.out)
        except Exception as exc:  # plotting must never fail a finished run
            LOG.warning("could not write plots: %s", exc)


def read_log(path: str | Path) -> list[dict[str, Any]]:
    out = []
    for line in Path(path).read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def write_plots(log_path: str | Path, out_dir: str | Path) -> list[Path]:
    """loss.png (train terms per step, val loss per epoch) and ap.png (AP/AR vs training minutes)."""
    from pifhands.viz.figure import new_figure, save_figure

    records = read_log(log_path)
    train = [r for r in records if r.get("type") == "train"]
    val = [r for r in records if r.get("type") == "val"]
    out_dir = Path(out_dir)
    written = []
    if train:
        fig = new_figure(8, 5)
        ax = fig.subplots()
        steps = [r["step"] for r in train]
        keys = [k for k in train[-1]["loss"] if k not in ("lr", "grad_norm")]
        for k in keys:
            ax.plot(steps, [r["loss"].get(k, np.nan) for r in train], label=k, lw=2 if k == "total" else 1)
        if val and any("val_loss" in r for r in val):
            ax.plot([r["step"] for r in val], [r.get("val_loss", np.nan) for r in val], "ko-", label="val total")
        ax.set_yscale("symlog")
        ax.set_xlabel("step")
        ax.set_ylabel("loss (per image)")
        ax.legend(fontsize=7, ncol=2)
        ax.grid(alpha=0.3)
        written.append(save_figure(fig, out_dir / "loss.png", tight_layout=True))
    if val:
        fig = new_figure(6, 4)
        ax = fig.subplots()
        minutes = [r["train_seconds"] / 60 for r in val]
        for k in ("AP", "AR", "AP_large", "AP50"):
            if any(k in r for r in val):
                ax.plot(minutes, [r.get(k, np.nan) for r in val], "o-", label=k)
        ax.set_xlabel("training minutes")
        ax.set_ylabel("OKS")
        ax.set_ylim(0, 1)
        ax.legend()
        ax.grid(alpha=0.3)
        written.append(save_figure(fig, out_dir / "ap.png", tight_layout=True))
    return written
