"""`pifhands train`: train a network from a recipe (configs/<model>.json), overridable flag by flag.

The process-wide settings of a run are made here, not by the library: OpenMP's passive waiting
(`pifhands.cli.main` asks for it before any module imports torch, see `prefer_passive_openmp`),
then torch's thread count and the global seeds (`pifhands.training.trainer.prepare_process`).

Under `torchrun` each process runs this command: it joins the run's process group
(`pifhands.training.distributed.init_from_env`), rank 0 holds the run folder, logs, checkpoints,
plots and trains the hand zoom network after the scene network; the others log warnings only.

A run folder holds `last.pt` (to resume: both networks, optimiser, RNG, EMA), `model.pt` (to
predict: the weights alone), `log.jsonl`, `loss.png`, `ap.png`, `hand_zoom.json`, and `epoch<N>.pt`
only with `--keep-epochs N`. `--resume` of a finished run (its budget spent, its zoom network
trained) trains nothing, writes nothing and says what to pass to train on.

    torchrun --nproc-per-node 8 -m pifhands train --model hand-body-nzl --dataset mpii-nzl --out runs/nzl8
"""
from __future__ import annotations

import argparse
import contextlib
import json
import logging
from pathlib import Path
from typing import Any

from pifhands.cli.common import (add_progress_argument, device_name, fraction, nonnegative_float, nonnegative_int,
                                 positive_float, positive_int)
from pifhands.masking import STRATEGIES
from pifhands.errors import UserError

LOG = logging.getLogger(__name__)

#: the built-in keypoint model of a new run without --model
DEFAULT_MODEL = "hand-body-nzl"
#: flag name -> dotted recipe key
FLAG_KEYS = {
    "dataset": "dataset", "data_root": "data.root", "preset": "data.synthetic_preset",
    "train_images": "data.train_images", "val_images": "train.val_images",
    "backbone": "network.backbone", "pretrained": "network.pretrained",
    "epochs": "train.epochs", "max_minutes": "train.max_minutes", "max_steps": "train.max_steps",
    "batch_size": "train.batch_size",
    "workers": "train.workers", "seed": "train.seed", "device": "train.device", "threads": "train.threads",
    "checkpoint_every": "train.checkpoint_every", "keep_epochs": "train.keep_epochs",
    "lr": "optim.lr", "optimizer": "optim.optimizer", "schedule": "optim.schedule",
    "warmup_steps": "optim.warmup_steps", "ema": "optim.ema_decay", "clip_grad_norm": "optim.clip_grad_norm",
    "crop_size": "augment.crop_size", "base_scale": "augment.base_scale",
    "strategy": "data.strategy", "dataset_weights": "data.dataset_weights",
    "hand_zoom_enabled": "hand_zoom.enabled",
    "amp": "optim.amp", "channels_last": "train.channels_last", "pin_memory": "train.pin_memory",
    "sync_batchnorm": "train.sync_batchnorm", "dist_backend": "train.dist_backend",
}
#: --amp words -> optim.amp values
AMP_FLAG = {"off": False, "fp16": "fp16", "bf16": "bf16"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a network",
                       description="Train a composite-field network. The recipe configs/<model>.json gives "
                                   "every default; flags and --set KEY=VALUE override it.")
    p.add_argument("--model", default=None,
                   help="keypoint model (hand, hand-body-nzl, body-mpii, wholebody, or a JSON file; "
                        f"default {DEFAULT_MODEL}, "
                        "or the resumed run's)")
    p.add_argument("--recipe", help="recipe name in configs/ or JSON path (default: the model's)")
    p.add_argument("--out", required=True,
                   help="output folder: last.pt (to resume), model.pt (to predict), log.jsonl, loss.png, ap.png")
    p.add_argument("--resume", nargs="?", const=True, default=None, metavar="CHECKPOINT",
                   help="continue a run (default checkpoint: OUT/last.pt) with its saved recipe; flags given "
                        "again override it, each change named in a warning. A finished run is left as it is "
                        "unless a larger --epochs, --max-minutes or --max-steps is given")
    p.add_argument("--force", action="store_true",
                   help="delete the checkpoints, log and plots of a previous run in --out and start afresh")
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
    p.add_argument("--max-minutes", type=positive_float,
                   help="stop cleanly (with a checkpoint) after this much training")
    p.add_argument("--max-steps", type=positive_int, help="stop cleanly (with a checkpoint) after this many steps")
    p.add_argument("--batch-size", type=positive_int,
                   help="images per step over all processes (under torchrun each loads its share)")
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
    p.add_argument("--keep-epochs", type=nonnegative_int, metavar="N",
                   help="also keep a checkpoint of each epoch, the newest N (epoch<N>.pt; default 0: none)")
    p.add_argument("--amp", choices=tuple(AMP_FLAG),
                   help="mixed precision: fp16 (GPUs, with gradient scaling), bf16 (GPUs and CPUs) or off "
                        "(default: the recipe's optim.amp, fp16 on GPUs only)")
    p.add_argument("--channels-last", action="store_const", const=True, default=None,
                   help="channels-last (NHWC) weights and inputs; faster convolutions on recent GPUs")
    p.add_argument("--no-pin-memory", dest="pin_memory", action="store_const", const=False, default=None,
                   help="load batches into ordinary memory (default on CUDA: page-locked memory)")
    p.add_argument("--sync-batchnorm", action="store_const", const=True, default=None,
                   help="under torchrun on GPUs: BatchNorm statistics over the global batch (SyncBatchNorm)")
    p.add_argument("--dist-backend", choices=("auto", "nccl", "gloo"),
                   help="under torchrun: the process group's backend (auto: nccl on GPUs, gloo on CPUs)")
    p.add_argument("--no-hand-zoom", dest="hand_zoom_enabled", action="store_const", const=False, default=None,
                   help="train no hand zoom network: the whole budget to the scene network (the hand and "
                        "hand-body-nzl recipes give it 35 %% of --max-minutes)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override any recipe value, e.g. --set loss.focal_gamma=2 (repeatable)")
    add_progress_argument(p)
    p.set_defaults(func=run)


def flag_values(args: argparse.Namespace) -> dict[str, object]:
    """Recipe key -> value of every flag given on the command line (the model included)."""
    given = {key: getattr(args, flag) for flag, key in FLAG_KEYS.items() if getattr(args, flag, None) is not None}
    if "optim.amp" in given:
        given["optim.amp"] = AMP_FLAG[given["optim.amp"]]
    if args.model is not None:
        given["model"] = args.model
    return given


def build_config(args: argparse.Namespace) -> dict:
    """A new run's recipe: the model's recipe file (or --recipe), then the flags, then --set."""
    from pifhands.training import recipe as cfg

    config = cfg.load_recipe(args.recipe or args.model or DEFAULT_MODEL)
    config["model"] = args.model or DEFAULT_MODEL
    for key, value in flag_values(args).items():
        cfg.set_path(config, key, value)
    return cfg.apply_overrides(config, args.overrides)


def resume_checkpoint(args: argparse.Namespace) -> Path:
    """The checkpoint --resume continues: the one named, else OUT/last.pt."""
    path = Path(args.out) / "last.pt" if args.resume is True else Path(args.resume)
    if not path.is_file():
        raise UserError(f"--resume: {path} does not exist; train without --resume to start a run there")
    return path


def run_config(args: argparse.Namespace) -> dict:
    """The recipe of this run: a new one, or (--resume) the saved run's with the flags given again."""
    if not args.resume:
        return build_config(args)
    from pifhands.network.checkpoint import read_checkpoint
    from pifhands.training import recipe as cfg

    path = resume_checkpoint(args)
    saved = read_checkpoint(path)["meta"].get("config")
    if not isinstance(saved, dict) or "train" not in saved:
        raise UserError(f"--resume: {path} stores no training recipe; start a new run")
    if args.recipe:
        raise UserError("--resume restores the run's own recipe; change single values with flags or --set, "
                        "or start a new --out with --recipe")
    config, changed = cfg.resumed_config(saved, flag_values(args), args.overrides)
    for key, (old, new) in changed.items():
        LOG.warning("--resume: %s changed from %s to %s (given again on the command line)",
                    key, json.dumps(old), json.dumps(new))
    return config


def run(args: argparse.Namespace) -> int:
    from pifhands.training.distributed import init_from_env, shutdown

    from pifhands.training.recipe import Recipe

    claim_run_folder(args, Path(args.out))
    config = run_config(args)
    t = Recipe.from_config(config).train
    # under torchrun: this process's rank and device (a single process otherwise, as always)
    ctx = init_from_env(str(t.device), str(t.dist_backend))
    if not ctx.is_main:
        logging.getLogger().setLevel(logging.WARNING)  # one process speaks
    try:
        return train_run(args, config, ctx)
    finally:
        shutdown(ctx)


def claim_run_folder(args: argparse.Namespace, out: Path) -> None:
    """The run folder and its files checked against the run's inputs before anything runs (`_util.outputs_guard`):
    never the data root, the recipe or a checkpoint it starts from; resuming reads its own last.pt, but --force
    would delete a checkpoint given to --resume from the folder. Files of another run: `RunFolder`'s rules."""
    from pifhands._util.outputs_guard import check_outputs
    from pifhands.cli.common import command_inputs
    from pifhands.training.run_folder import RUN_FILES

    inputs = command_inputs(args)
    if isinstance(args.resume, str) and args.force:
        inputs.append(("--resume", args.resume))
    check_outputs([("--out", out), *(("--out", out / name) for name in RUN_FILES)], inputs)


def train_run(args: argparse.Namespace, config: dict, ctx: Any) -> int:
    """The run of one process: rank 0 holds the folder and trains the zoom network; every process trains.
    Resuming a finished run trains nothing and writes nothing (`pifhands.training.run.finished_run`)."""
    from pifhands.cli.common import print_table
    from pifhands.training.distributed import barrier, in_turn
    from pifhands.training.records import dataset_records
    from pifhands.training.run import finished_message, finished_run, train_networks
    from pifhands.training.recipe import Recipe
    from pifhands.training.run_folder import RunFolder
    from pifhands.training.trainer import Trainer, TrainingDiverged, prepare_process

    out = Path(args.out)
    progress = not args.no_progress and ctx.is_main
    folder = RunFolder(out, resume=bool(args.resume), force=args.force) if ctx.is_main else contextlib.nullcontext()
    with folder as held:
        if held is not None and held.removed:
            LOG.info("removed %d files of a previous run or of killed writes in %s", len(held.removed), out)
        barrier(ctx)  # the folder is checked (and --force has cleared it) before any process goes on
        recipe = Recipe.from_config(config)  # made and checked once, handed to every step below
        finished = finished_run(recipe, resume_checkpoint(args)) if args.resume else None
        if finished is not None:
            if ctx.is_main:
                print(finished_message(recipe, out, finished))
            return 0

        def load() -> tuple[list, list]:
            try:
                train = dataset_records(config, "train", int(recipe.data["train_images"]), progress=progress)
                val = (dataset_records(config, "val", int(recipe.train.val_images), progress=progress)
                       if recipe.train.val_images and ctx.is_main else [])
            except UserError as exc:
                raise UserError(f"{exc} (data.root is --data-root, the dataset --dataset)") from None
            return train, val
        train, val = in_turn(ctx, load)  # one process renders a synthetic cache, the others read it
        prepare_process(recipe)  # threads and global seeds, as the recipe says
        trainer = Trainer(recipe, out, train, val, resume=args.resume and resume_checkpoint(args), progress=progress,
                          dist=ctx)
        try:
            rows = train_networks(trainer, train, progress)
        except TrainingDiverged:
            trainer.write_plots()
            raise
    if ctx.is_main:
        print_table(rows, title=f"finished {out}")
    return 0
