"""`pifhands train`: train a network from a recipe (configs/<model>.json), overridable flag by flag.

The process-wide settings of a run are made here, not by the library: OpenMP's passive waiting
(`pifhands.cli.main` asks for it before any module imports torch, see `prefer_passive_openmp`),
then torch's thread count and the global seeds (`pifhands.training.trainer.prepare_process`).
"""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

from pifhands.cli.common import (add_progress_argument, device_name, fraction, nonnegative_float, nonnegative_int,
                                 positive_float, positive_int)
from pifhands.masking import STRATEGIES
from pifhands.errors import UserError

LOG = logging.getLogger(__name__)

#: flag name -> dotted recipe key
FLAG_KEYS = {
    "dataset": "dataset", "data_root": "data.root", "preset": "data.synthetic_preset",
    "train_images": "data.train_images", "val_images": "train.val_images",
    "backbone": "network.backbone", "pretrained": "network.pretrained",
    "epochs": "train.epochs", "max_minutes": "train.max_minutes", "batch_size": "train.batch_size",
    "workers": "train.workers", "seed": "train.seed", "device": "train.device", "threads": "train.threads",
    "checkpoint_every": "train.checkpoint_every",
    "lr": "optim.lr", "optimizer": "optim.optimizer", "schedule": "optim.schedule",
    "warmup_steps": "optim.warmup_steps", "ema": "optim.ema_decay", "clip_grad_norm": "optim.clip_grad_norm",
    "crop_size": "augment.crop_size", "base_scale": "augment.base_scale",
    "strategy": "data.strategy", "dataset_weights": "data.dataset_weights",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a network",
                       description="Train a composite-field network. The recipe configs/<model>.json gives "
                                   "every default; flags and --set KEY=VALUE override it.")
    p.add_argument("--model", default="hand-body-nzl", help="keypoint model (hand, hand-body-nzl, body-mpii)")
    p.add_argument("--recipe", help="recipe name in configs/ or JSON path (default: the model's)")
    p.add_argument("--out", required=True, help="output folder: checkpoints, log.jsonl, loss.png, ap.png")
    p.add_argument("--resume", nargs="?", const=True, default=None, metavar="CHECKPOINT",
                   help="continue a run (default checkpoint: OUT/last.pt)")
    p.add_argument("--dataset", help="dataset name; 'synthetic' trains on the generated world")
    p.add_argument("--data-root", help="folder holding the datasets (default datasets/)")
    p.add_argument("--strategy", choices=STRATEGIES,
                   help="masking strategy for partially annotated sources (docs/masking.md; "
                        "privileged-random is the ablation's control)")
    p.add_argument("--dataset-weights", help="shares of the '+'-joined --dataset sources, e.g. 0.7,0.3")
    p.add_argument("--preset", help="synthetic world preset (default bench)")
    p.add_argument("--train-images", type=positive_int, help="synthetic training images to generate")
    p.add_argument("--val-images", type=nonnegative_int, help="validation images scored each epoch")
    p.add_argument("--backbone", help="backbone name (compact, resnet18, resnet50, shufflenetv2, mobilenetv3)")
    p.add_argument("--pretrained", nargs="?", const=True, default=None, metavar="WEIGHTS",
                   help="ImageNet weights from torchvision (needs internet), or a local weights file")
    p.add_argument("--epochs", type=positive_int)
    p.add_argument("--max-minutes", type=positive_float, help="stop cleanly (with a checkpoint) after this much training")
    p.add_argument("--batch-size", type=positive_int)
    p.add_argument("--lr", type=positive_float)
    p.add_argument("--optimizer", choices=("sgd", "adamw"))
    p.add_argument("--schedule", choices=("cosine", "step", "constant"))
    p.add_argument("--warmup-steps", type=nonnegative_int)
    p.add_argument("--ema", type=fraction, metavar="DECAY", help="keep an EMA of the weights (e.g. 0.999)")
    p.add_argument("--clip-grad-norm", type=nonnegative_float)
    p.add_argument("--crop-size", type=positive_int)
    p.add_argument("--base-scale", type=positive_float, help="train (and evaluate) at this fraction of the image size")
    p.add_argument("--workers", type=nonnegative_int, help="data loading worker processes")
    p.add_argument("--threads", type=positive_int, help="torch CPU threads")
    p.add_argument("--seed", type=int)
    p.add_argument("--device", type=device_name, help="auto, cpu, cuda, cuda:1 ...")
    p.add_argument("--checkpoint-every", type=nonnegative_int, metavar="STEPS", help="also checkpoint every N steps")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any recipe value, e.g. --set loss.focal_gamma=2 (repeatable)")
    add_progress_argument(p)
    p.set_defaults(func=run)


def build_config(args: argparse.Namespace) -> dict:
    from pifhands.training import recipe as cfg

    config = cfg.load_recipe(args.recipe or args.model)
    config["model"] = args.model
    for flag, key in FLAG_KEYS.items():
        value = getattr(args, flag, None)
        if value is not None:
            cfg.set_path(config, key, value)
    return cfg.apply_overrides(config, args.overrides)


def run(args: argparse.Namespace) -> int:
    from pifhands.training.records import dataset_records
    from pifhands.training.trainer import Trainer, TrainingDiverged, prepare_process

    config = build_config(args)
    out = Path(args.out)
    if args.resume is True and not (out / "last.pt").is_file():
        raise UserError(f"--resume: {out / 'last.pt'} does not exist")
    progress = not args.no_progress
    try:
        train = dataset_records(config, "train", int(config["data"]["train_images"]), progress=progress)
        val = (dataset_records(config, "val", int(config["train"]["val_images"]), progress=progress)
               if config["train"]["val_images"] else [])
    except UserError as exc:
        raise UserError(f"{exc} (data.root is --data-root, the dataset --dataset)") from None
    prepare_process(config)  # threads and global seeds, as the recipe says
    trainer = Trainer(config, out, train, val, resume=args.resume, progress=progress)
    try:
        stats = trainer.run()
    except TrainingDiverged as exc:
        trainer.write_plots()
        raise UserError(f"{exc} (--resume)") from None
    if stats:
        print(f"finished: epoch {trainer.epoch}, {trainer.images_seen} images, "
              f"AP {stats.get('AP', float('nan')):.3f}, AR {stats.get('AR', float('nan')):.3f}; "
              f"checkpoint {out / 'last.pt'}")
    else:
        print(f"finished: epoch {trainer.epoch}, {trainer.images_seen} images; checkpoint {out / 'last.pt'}")
    return 0
