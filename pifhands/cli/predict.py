"""`pifhands predict`: annotations for image files, folders and globs; JSON and overlays per image."""
from __future__ import annotations

import argparse
import glob
import json
import logging
import sys
from pathlib import Path
from typing import Iterator

from pifhands.errors import UserError
from pifhands.cli.common import add_decoder_arguments, checkpoint_recipe, decoder_config_from_args

LOG = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("predict", help="predict poses in images",
                       description="Writes one JSON per image (COCO results style plus keypoint names and "
                                   "the model name). Unreadable files are reported and skipped; the exit "
                                   "status is 1 when anything was skipped.")
    p.add_argument("paths", nargs="+", help="image files, folders (searched recursively) or glob patterns")
    p.add_argument("--checkpoint", required=True, help="a pifhands checkpoint")
    p.add_argument("--json-output", "-o", default="predictions", help="folder for the JSON files")
    p.add_argument("--image-output", nargs="?", const=True, default=None, metavar="DIR",
                   help="also write overlays (default folder: the JSON folder)")
    p.add_argument("--long-edge", type=int, help="resize so that the longer side has this many pixels")
    p.add_argument("--scale", type=float, help="resize factor (default: the recipe's training resolution)")
    p.add_argument("--batch-size", type=int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--dataset", default=None, help="use the recipe's decoder thresholds for this dataset")
    add_decoder_arguments(p)
    p.set_defaults(func=run)


def expand_paths(items: list[str]) -> Iterator[Path]:
    from pifhands._util.image_io import IMAGE_SUFFIXES

    seen: set[Path] = set()
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = sorted(q for q in p.rglob("*") if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
        elif p.exists():
            found = [p]
        else:
            found = sorted(Path(q) for q in glob.glob(item, recursive=True) if Path(q).is_file())
            if not found:
                found = [p]  # reported as missing
        for q in found:
            if q not in seen:
                seen.add(q)
                yield q


def output_names(paths: list[Path]) -> dict[Path, str]:
    """Unique output stems: the file stem, or its path with '/' -> '__' when stems collide."""
    stems: dict[str, int] = {}
    for p in paths:
        stems[p.stem] = stems.get(p.stem, 0) + 1
    out = {}
    for p in paths:
        if stems[p.stem] == 1:
            out[p] = p.stem
        else:
            out[p] = "__".join(p.with_suffix("").parts[-4:]).replace(" ", "_")
    return out


def _output_folders(args: argparse.Namespace) -> tuple[Path, Path | None]:
    """The JSON folder and the overlay folder (None: no overlays)."""
    json_dir = Path(args.json_output)
    if not args.image_output:
        return json_dir, None
    return json_dir, json_dir if args.image_output is True else Path(args.image_output)


def _write_overlay(path: Path, pred, model, target: Path) -> None:
    """The annotations drawn over the image; a failure is reported, not raised."""
    from pifhands._util.image_io import read_image
    from pifhands.inference.outputs import atomic_write_image
    from pifhands.viz.draw import draw_annotations

    try:
        atomic_write_image(target, draw_annotations(read_image(path), pred.annotations, model))
    except Exception as exc:
        print(f"no overlay for {path}: {type(exc).__name__}: {exc}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from pifhands.inference.outputs import atomic_write_text, prediction_record
    from pifhands.inference.predictor import Predictor

    # thresholds: the command line, then the checkpoint's recipe for --dataset
    decoder = decoder_config_from_args(args, checkpoint_recipe(args.checkpoint), args.dataset)
    predictor = Predictor(args.checkpoint, decoder=decoder, long_edge=args.long_edge, scale=args.scale,
                          batch_size=args.batch_size, device=args.device)
    paths = list(expand_paths(args.paths))
    if not paths:
        raise UserError("no images found")
    names = output_names(paths)
    json_dir, image_dir = _output_folders(args)
    model = predictor.model
    done = skipped = 0
    for pred in predictor.predict_paths(paths):
        path = Path(pred.source)
        if pred.error:
            skipped += 1
            print(f"skipped {path}: {pred.error}", file=sys.stderr)
            continue
        if image_dir is not None:
            _write_overlay(path, pred, model, image_dir / f"{names[path]}.overlay.jpg")
        atomic_write_text(json_dir / f"{names[path]}.json", json.dumps(prediction_record(pred, model.name, model.keypoints)))
        done += 1
        LOG.info("%s: %d instances", path, len(pred.annotations))
    print(f"predicted {done} images, skipped {skipped}; JSON in {json_dir}")
    return 1 if skipped else 0
