"""Argument groups and helpers shared by several subcommands: decoder flags, checkpoint and data
arguments, the (image, sample) source, threads, a summary table."""
from __future__ import annotations

import argparse
import time
from typing import Any, Callable, Iterator

import numpy as np

from pifhands._util.atomic import write_json_atomic  # noqa: F401  (re-exported for the commands)
from pifhands.decoder import DecoderConfig
from pifhands.errors import UserError
from pifhands.inference.thresholds import resolve_decoder_config

#: the decoder flags of `add_decoder_arguments`, by DecoderConfig field
DECODER_FLAGS = ("seed_threshold", "instance_threshold", "keypoint_threshold", "cif_threshold", "caf_threshold",
                 "force_complete", "reverse_match", "nms", "merge_fragments")


# ---- decoder --------------------------------------------------------------------------------------
def add_decoder_arguments(parser: argparse.ArgumentParser) -> None:
    """The decoder knobs a user tunes; unset flags keep the recipe's (or the default) values."""
    g = parser.add_argument_group("decoder")
    g.add_argument("--seed-threshold", type=float, default=None,
                   help="minimum CIF evidence for a keypoint to start a new instance")
    g.add_argument("--instance-threshold", type=float, default=None,
                   help="minimum instance score (weighted mean keypoint confidence) to keep an instance")
    g.add_argument("--keypoint-threshold", type=float, default=None,
                   help="keypoint confidences below this are set to 0 (coordinates are kept)")
    g.add_argument("--cif-threshold", type=float, default=None, help="CIF cells below this do not vote")
    g.add_argument("--caf-threshold", type=float, default=None,
                   help="CAF cells below this are not used for association")
    g.add_argument("--force-complete", action="store_true", default=None,
                   help="place joints that were not found from the fitted reference pose (confidence 0)")
    g.add_argument("--no-reverse-match", dest="reverse_match", action="store_false", default=None,
                   help="accept associations without checking the reverse direction")
    g.add_argument("--no-keypoint-nms", dest="nms", action="store_false", default=None,
                   help="keep keypoints that sit on a stronger instance's keypoint")
    g.add_argument("--no-merge-fragments", dest="merge_fragments", action="store_false", default=None,
                   help="keep instances that joints missing from both split apart as separate instances")


def decoder_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The decoder settings given on the command line (None: not given)."""
    return {k: getattr(args, k, None) for k in DECODER_FLAGS}


def decoder_config_from_args(args: argparse.Namespace, recipe: dict[str, Any] | None = None,
                             dataset: str | None = None) -> DecoderConfig:
    """The decoder settings in force: command line > recipe `decoder.<dataset>` > `decoder.default` > built-in."""
    try:
        return resolve_decoder_config(recipe, dataset, decoder_overrides(args))
    except ValueError as exc:
        raise UserError(str(exc)) from None


# ---- checkpoint -----------------------------------------------------------------------------------
def add_checkpoint_arguments(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--checkpoint", required=required, help="pifhands checkpoint (.pt)")
    p.add_argument("--long-edge", type=int, help="resize images so that the longer side has this many pixels")
    p.add_argument("--scale", type=float, help="resize factor (default: the recipe's augment.base_scale)")
    p.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    p.add_argument("--threads", type=int, help="torch CPU threads")


def checkpoint_meta(path: str) -> dict[str, Any]:
    """The `meta` of a checkpoint (keypoint model, stored recipe under `config`, ...)."""
    from pathlib import Path

    from pifhands.network.checkpoint import read_checkpoint

    if not Path(path).is_file():
        raise UserError(f"checkpoint {path} does not exist")
    return dict(read_checkpoint(path)["meta"])


def checkpoint_recipe(path: str) -> dict[str, Any]:
    """The recipe a checkpoint stores ({} when none)."""
    return dict(checkpoint_meta(path).get("config") or {})


def set_threads(args: argparse.Namespace) -> None:
    if getattr(args, "threads", None):
        import torch

        torch.set_num_threads(int(args.threads))


# ---- data -----------------------------------------------------------------------------------------
class PairSource:
    """Re-iterable (RGB image, Sample) pairs that counts the seconds spent producing them
    (image generation or reading), so that timings can leave them out."""

    def __init__(self, factory: Callable[[], Iterator[tuple[np.ndarray, Any]]], description: str = "") -> None:
        self.factory = factory
        self.description = description
        self.load_seconds = 0.0

    def __iter__(self):
        it = iter(self.factory())
        while True:
            t0 = time.perf_counter()
            try:
                item = next(it)
            except StopIteration:
                self.load_seconds += time.perf_counter() - t0
                return
            self.load_seconds += time.perf_counter() - t0
            yield item


def add_data_arguments(p: argparse.ArgumentParser, images: int = 50, split: str = "val") -> None:
    g = p.add_argument_group("data")
    g.add_argument("--dataset", default="synthetic",
                   help="dataset name (default: the synthetic world); also selects decoder.<dataset> of the recipe")
    g.add_argument("--preset", default="bench", help="synthetic preset (default: bench)")
    g.add_argument("--split", default=split, choices=("train", "val"), help=f"synthetic split (default: {split})")
    g.add_argument("--images", type=int, default=images, help=f"number of images (default: {images})")
    g.add_argument("--annotations", help="ground-truth file or folder of a real dataset (see datasets/README.md)")
    g.add_argument("--format", help="format of --annotations (detected when omitted)")


def labelled_samples(args: argparse.Namespace, model: str, what: str = "") -> list:
    """The samples of --annotations (dataset --dataset) that hold a labelled instance."""
    from pifhands.datasets.registry import load_source

    samples = load_source(args.dataset, args.annotations, model, fmt=args.format)
    samples = [s for s in samples if any(a.n_labelled for a in s.annotations)]
    if not samples:
        raise UserError(f"{args.annotations} holds no labelled {what}instance for dataset {args.dataset}")
    return samples


def synthetic_world(args: argparse.Namespace):
    """The synthetic scene module, after checking --dataset names the synthetic world and --preset exists."""
    if not args.dataset.startswith("synthetic"):
        raise UserError(f"name the ground truth of dataset {args.dataset!r} with --annotations FILE_OR_DIR, "
                        f"or use --dataset synthetic")
    from pifhands.synthetic import scene as synthetic

    if args.preset not in synthetic.PRESETS:
        raise UserError(f"unknown synthetic preset {args.preset!r}; choose one of {', '.join(synthetic.PRESETS)}")
    return synthetic


def pair_source(args: argparse.Namespace, model) -> PairSource:
    """(image, sample) pairs of --annotations, or of the synthetic world, for keypoint model `model`."""
    n = max(1, int(args.images))
    if getattr(args, "annotations", None):
        from pifhands._util.image_io import read_image
        from pifhands.datasets.registry import image_path

        samples = labelled_samples(args, model)[:n]

        def real():
            for s in samples:
                yield read_image(image_path(s)), s

        return PairSource(real, f"{args.dataset} ({args.annotations})")
    synthetic = synthetic_world(args)
    return PairSource(lambda: synthetic.iter_samples(args.preset, args.split, n, model),
                      f"synthetic/{args.preset}/{args.split}")


# ---- output ---------------------------------------------------------------------------------------
def print_table(rows: list[tuple[str, Any]], title: str = "") -> None:
    """A two-column summary table."""
    if title:
        print(title)
    width = max((len(k) for k, _ in rows), default=0)
    for key, value in rows:
        if isinstance(value, float):
            value = f"{value:.4f}"
        print(f"  {key:<{width}}  {value}")
