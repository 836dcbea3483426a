"""Argument groups and helpers shared by several subcommands: decoder flags, checkpoint and data
arguments, the (image, sample) source, threads, a summary table."""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from pifhands._util.atomic import write_json_atomic  # noqa: F401  (re-exported for the commands)
from pifhands.decoder import DecoderConfig
from pifhands.errors import UserError
from pifhands.inference.thresholds import stored_decoder_config

#: the decoder flags of `add_decoder_arguments`, by DecoderConfig field
DECODER_FLAGS = ("seed_threshold", "instance_threshold", "keypoint_threshold", "cif_threshold", "caf_threshold",
                 "force_complete", "reverse_match", "nms", "merge_fragments")


# ---- argument types -------------------------------------------------------------------------------
def _number(kind: type, text: str) -> float:
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if kind is int else 'a number'}") from None
    if kind is float and value != value:
        raise argparse.ArgumentTypeError("NaN is not a value here")
    return value


def positive_int(text: str) -> int:
    """An integer above 0 (argparse type)."""
    value = _number(int, text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text} must be a positive integer")
    return value


def nonnegative_int(text: str) -> int:
    """An integer of 0 or more (argparse type)."""
    value = _number(int, text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text} must be 0 or more")
    return value


def positive_float(text: str) -> float:
    """A finite number above 0 (argparse type)."""
    value = _number(float, text)
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"{text} must be a positive number")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number of 0 or more (argparse type)."""
    value = _number(float, text)
    if not 0 <= value < float("inf"):
        raise argparse.ArgumentTypeError(f"{text} must be 0 or more")
    return value


def fraction(text: str) -> float:
    """A number from 0 to 1 (argparse type): confidences and thresholds."""
    value = _number(float, text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{text} must lie between 0 and 1")
    return value


def device_name(text: str) -> str:
    """A torch device this machine has (argparse type): cpu, auto, cuda, cuda:N, mps."""
    name = text.strip().lower()
    if name in ("cpu", "auto"):
        return name
    import torch

    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise argparse.ArgumentTypeError(f"{text!r} is not a torch device; use cpu, auto or cuda[:N]") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise argparse.ArgumentTypeError(f"{text}: no CUDA GPU is available on this machine; use --device cpu")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise argparse.ArgumentTypeError(f"{text}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    elif device.type == "mps" and not (hasattr(torch.backends, "mps") and torch.backends.mps.is_available()):
        raise argparse.ArgumentTypeError(f"{text}: MPS is not available on this machine; use --device cpu")
    return name


def add_progress_argument(p: argparse.ArgumentParser) -> None:
    """--no-progress, the same flag on every command with a long step."""
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


# ---- decoder --------------------------------------------------------------------------------------
def add_decoder_arguments(parser: argparse.ArgumentParser) -> None:
    """The decoder knobs a user tunes; unset flags keep the recipe's (or the default) values."""
    g = parser.add_argument_group("decoder")
    g.add_argument("--seed-threshold", type=fraction, default=None,
                   help="minimum CIF evidence for a keypoint to start a new instance")
    g.add_argument("--instance-threshold", type=fraction, default=None,
                   help="minimum instance score (weighted mean keypoint confidence) to keep an instance")
    g.add_argument("--keypoint-threshold", type=fraction, default=None,
                   help="keypoint confidences below this are set to 0 (coordinates are kept)")
    g.add_argument("--cif-threshold", type=fraction, default=None, help="CIF cells below this do not vote")
    g.add_argument("--caf-threshold", type=fraction, default=None,
                   help="CAF cells below this are not used for association")
    g.add_argument("--force-complete", action="store_true", default=None,
                   help="place joints that were not found from the fitted reference pose (confidence 0)")
    g.add_argument("--no-reverse-match", dest="reverse_match", action="store_false", default=None,
                   help="accept associations without checking the reverse direction")
    g.add_argument("--no-keypoint-nms", dest="nms", action="store_false", default=None,
                   help="keep keypoints that sit on a stronger instance's keypoint")
    g.add_argument("--no-merge-fragments", dest="merge_fragments", action="store_false", default=None,
                   help="keep instances that joints missing from both split apart as separate instances")


def add_hand_zoom_argument(parser: argparse.ArgumentParser) -> None:
    """`--no-hand-zoom`: the scene network's hands as decoded, without the checkpoint's zoom stage;
    `--zoom-passes N`: crops per hand, each boxed by the previous pass's joints."""
    parser.add_argument("--no-hand-zoom", dest="hand_zoom", action="store_false", default=True,
                        help="do not re-estimate found hands with the checkpoint's hand zoom network "
                             "(used by default when the checkpoint has one)")
    parser.add_argument("--zoom-passes", type=positive_int, default=None, metavar="N",
                        help="zoom each hand N times, each crop boxed by the previous pass's joints "
                             "(default: the setting stored in the checkpoint; the recipes store 2)")
    parser.add_argument("--no-zoom-flip", dest="zoom_flip", action="store_false", default=None,
                        help="zoom each crop once, without averaging its heatmaps with its mirror image's "
                             "(half the zoom time)")


def hand_zoom_setting(args: argparse.Namespace) -> bool | dict[str, Any]:
    """What `Predictor(hand_zoom=...)` takes from `--no-hand-zoom`, `--zoom-passes` and `--no-zoom-flip`."""
    if not args.hand_zoom:
        return False
    settings: dict[str, Any] = {}
    if getattr(args, "zoom_passes", None):
        settings["passes"] = int(args.zoom_passes)
    if getattr(args, "zoom_flip", None) is False:
        settings["flip_test"] = False
    return settings or True


def decoder_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The decoder settings given on the command line (None: not given)."""
    return {k: getattr(args, k, None) for k in DECODER_FLAGS}


def decoder_config_from_args(args: argparse.Namespace, recipe: dict[str, Any] | None = None,
                             dataset: str | None = None) -> DecoderConfig:
    """The decoder settings in force: command line > recipe `decoder.<dataset>` > `decoder.default` > built-in.

    Without a dataset, a checkpoint's recipe gives the thresholds of the dataset it was trained on
    (its recipe's `dataset`): they were chosen for networks trained on that data, whose confidences
    (e.g. a short synthetic run's) may all lie below the generic defaults. This is
    `pifhands.inference.thresholds.stored_decoder_config`, the rule every road applies.
    """
    try:
        return stored_decoder_config(recipe, dataset, decoder_overrides(args))
    except ValueError as exc:
        raise UserError(str(exc)) from None


# ---- checkpoint -----------------------------------------------------------------------------------
def add_checkpoint_arguments(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--checkpoint", required=required, help="pifhands checkpoint (.pt)")
    p.add_argument("--long-edge", type=positive_int,
                   help="resize images so that the longer side has this many pixels")
    p.add_argument("--scale", type=positive_float, help="resize factor (default: the recipe's augment.base_scale)")
    p.add_argument("--device", type=device_name, default="cpu", help="torch device (default: cpu)")
    p.add_argument("--threads", type=positive_int, help="torch CPU threads")


def read_checkpoint_file(path: str) -> dict[str, Any]:
    """A checkpoint's contents (`network.checkpoint.read_checkpoint`); a missing file is a one-line error."""
    from pathlib import Path

    from pifhands.network.checkpoint import read_checkpoint

    if not Path(path).is_file():
        raise UserError(f"checkpoint {path} does not exist")
    return read_checkpoint(path)


def checkpoint_meta(path: str) -> dict[str, Any]:
    """The `meta` of a checkpoint (keypoint model, stored recipe under `config`, ...)."""
    return dict(read_checkpoint_file(path)["meta"])


def predictor_from_args(args: argparse.Namespace, device: str, batch_size: int):
    """The Predictor of `predict` (images or video): the checkpoint, its thresholds, size, backend, zoom."""
    from pifhands.inference.predictor import Predictor

    data = read_checkpoint_file(args.checkpoint)  # read once: its recipe gives the thresholds, then the network
    decoder = decoder_config_from_args(args, dict(data["meta"].get("config") or {}), args.dataset)
    return Predictor(data, decoder=decoder, long_edge=args.long_edge, scale=args.scale,
                     batch_size=batch_size, device=device, hand_zoom=hand_zoom_setting(args),
                     backend=args.backend, onnx_model=args.onnx)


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
    g.add_argument("--images", type=positive_int, default=images, help=f"number of images (default: {images})")
    g.add_argument("--annotations", help="ground-truth file or folder of a real dataset (see datasets/README.md)")
    add_data_root_argument(g)
    g.add_argument("--format", help="format of --annotations (detected when omitted)")


def add_data_root_argument(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """`--data-root DIR`: a real dataset found as `pifhands train` finds it, DIR/<dataset>."""
    p.add_argument("--data-root", metavar="DIR",
                   help="folder holding the datasets, as `pifhands train --data-root` takes it: the ground truth of "
                        "--dataset is found in DIR/<dataset> (its --split annotations); default datasets/ for a "
                        "dataset that is not synthetic when --annotations is not given")


def uses_data_root(args: argparse.Namespace, dataset: str | None = None) -> bool:
    """Whether the ground truth comes from a data root: --data-root given, or a real dataset named
    without --annotations."""
    dataset = dataset or args.dataset
    if getattr(args, "annotations", None):
        if getattr(args, "data_root", None):
            data_root_folder(args, dataset)  # the one error for both given
        return False
    return bool(getattr(args, "data_root", None)) or not str(dataset).startswith("synthetic")


def data_root_folder(args: argparse.Namespace, dataset: str | None = None) -> Path:
    """<data root>/<dataset>: where `pifhands train` finds the dataset (`training.records.dataset_records`)."""
    dataset = dataset or args.dataset
    if getattr(args, "annotations", None) and getattr(args, "data_root", None):
        raise UserError("give the ground truth either as --annotations FILE_OR_DIR or as --data-root DIR with "
                        "--dataset NAME, not both")
    if dataset == "synthetic" or "+" in dataset:
        raise UserError(f"--data-root names a real dataset's folder; {dataset!r} is "
                        f"{'a mix of sources' if '+' in dataset else 'the generated world'}: name one "
                        "dataset at a time, or leave --data-root out for the synthetic world")
    return Path(getattr(args, "data_root", None) or "datasets") / dataset


def data_root_records(args: argparse.Namespace, model: str, dataset: str | None = None,
                      labelled: bool = True) -> list:
    """(image path, sample) of the dataset's --split in the data root (those with a labelled instance)."""
    from pifhands.datasets.registry import load_records

    dataset = dataset or args.dataset
    folder = data_root_folder(args, dataset)
    hint = ("give --data-root DIR (the folder that holds it, as `pifhands train --data-root` takes it) or "
            "--annotations FILE_OR_DIR, or use --dataset synthetic")
    try:
        records = load_records(dataset, folder, model, args.split)
    except (FileNotFoundError, UserError) as exc:
        raise UserError(f"{str(exc).rstrip('.')}; {hint}") from None
    if labelled:
        records = [(p, s) for p, s in records if any(a.n_labelled for a in s.annotations)]
    if not records:
        raise UserError(f"no {'labelled ' if labelled else ''}{args.split} images of dataset {dataset!r} in "
                        f"{folder} (see datasets/README.md): {hint}")
    return records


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
    from_root = uses_data_root(args)  # refuses --annotations and --data-root given together
    if getattr(args, "annotations", None):
        from pifhands._util.image_io import read_image
        from pifhands.datasets.registry import image_path

        samples = labelled_samples(args, model)[:n]

        def real():
            for s in samples:
                yield read_image(image_path(s)), s

        return PairSource(real, f"{args.dataset} ({args.annotations})")
    if from_root:
        from pifhands._util.image_io import read_image

        records = data_root_records(args, model)[:n]

        def from_root():
            for path, s in records:
                yield read_image(path), s

        return PairSource(from_root, f"{args.dataset} ({data_root_folder(args)}, {args.split})")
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


#: the arguments that name files or folders a command reads (outputs must not be any of them: `_util.outputs_guard`)
INPUT_ARGUMENTS = ("checkpoint", "predictions", "annotations", "data_root", "onnx", "depth", "intrinsics", "lifter",
                   "recipe", "init", "frames")


def command_inputs(args: argparse.Namespace, *extra: str) -> list[tuple[str, str]]:
    """(flag, path) of every input argument the command was given (`INPUT_ARGUMENTS` and `extra`), a keypoint
    model file (`--model x.json`) included."""
    found = []
    for dest in (*INPUT_ARGUMENTS, *extra):
        values = getattr(args, dest, None)
        for value in values if isinstance(values, (list, tuple)) else [values]:
            if isinstance(value, (str, Path)) and str(value):
                found.append((f"--{dest.replace('_', '-')}", str(value)))
    model = getattr(args, "model", None)
    if isinstance(model, str) and model.endswith(".json"):
        found.append(("--model", model))
    return found
