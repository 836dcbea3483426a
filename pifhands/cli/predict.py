"""`pifhands predict`: annotations for image files, folders and globs; JSON and overlays per image."""
from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from pifhands._util.outputs_guard import claim_outputs
from pifhands.errors import UserError
from pifhands.inference.inputs import OVERLAY_SUFFIX, collect_inputs
from pifhands.inference.outputs import (WriteStopped as _WriteStopped, image_record, output_folders, output_names,
                                        write_outputs)
from pifhands.cli.common import (add_decoder_arguments, add_hand_zoom_argument, command_inputs, positive_float,
                                 positive_int, predictor_from_args, print_table)
from pifhands.cli.predict_video import add_video_arguments, is_video_request, refuse_video_flags, run_video

LOG = logging.getLogger(__name__)

def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("predict", help="predict poses in images",
                       description="Writes one JSON per image (COCO results style plus keypoint names and "
                                   "the model name). Unreadable files are reported and skipped; the exit "
                                   "status is 1 when anything was skipped.")
    p.add_argument("paths", nargs="*", help="image files, folders (searched recursively) "
                                            "or glob patterns; or one video")
    p.add_argument("--checkpoint", required=True, help="a pifhands checkpoint")
    p.add_argument("--json-output", "-o", default="predictions",
                   help="folder for the JSON files (default: ./predictions); its files are never read as input")
    p.add_argument("--image-output", nargs="?", const=True, default=None, metavar="DIR",
                   help="also write overlays (default folder: the JSON folder)")
    p.add_argument("--long-edge", type=positive_int, help="resize so that the longer side has this many pixels")
    p.add_argument("--scale", type=positive_float, help="resize factor (default: the recipe's training resolution)")
    p.add_argument("--batch-size", type=positive_int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--dataset", default=None,
                   help="use the recipe's decoder thresholds for this dataset "
                        "(default: the dataset the checkpoint was trained on)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from pifhands.cli.lift import add_lift_arguments
    add_lift_arguments(p, required=False)  # --depth DIR --intrinsics cam.json: 3D joints too (docs/3d.md)
    p.add_argument("--lifter", default=None, metavar="L",
                   help="a lifter file (pifhands train-lifter): each hand gains keypoints_3d, palm-centred mm "
                        "(keypoints_3d_frame root_relative_mm, not camera coordinates) at the lifter's assumed hand "
                        "length; with --depth, depth lifting writes keypoints_3d and the "
                        "lifter's shapes judge its readings (joints read in front of them: occluded; docs/3d.md)")
    p.add_argument("--lifter-side", choices=("right", "left"), default="right",
                   help="with --lifter: the side of hands whose model does not name it "
                        "(the `hand` model); default right")
    p.add_argument("--hand-length-mm", type=positive_float, default=None,
                   help="with --lifter: the assumed hand length, wrist to middle fingertip "
                        "(default: the lifter's, 185)")
    p.add_argument("--backend", default="torch", choices=("torch", "onnxruntime"),
                   help="what runs the network: PyTorch (default) or ONNX Runtime (the hand zoom stays in PyTorch)")
    p.add_argument("--onnx", metavar="FILE", help="with --backend onnxruntime: the model pifhands export wrote "
                                                  "(default: the checkpoint exported in memory)")
    add_decoder_arguments(p)
    add_hand_zoom_argument(p)
    add_video_arguments(p)
    p.set_defaults(func=run)


def _write_outputs(pred, model, names: dict[Path, str], json_dir: Path, image_dir: Path | None,
                   lift=None) -> None:
    """The JSON (and overlay) of one prediction; a failing overlay is reported, a full disk stops the run."""
    from pifhands._util.image_io import read_image
    from pifhands.viz.draw import draw_predictions

    path = Path(pred.source)
    record = image_record(pred, model.name, model.keypoints)
    problem = write_outputs(record if lift is None else lift(record), names[path], json_dir, image_dir,
                            lambda: draw_predictions(read_image(path), pred.annotations, model))
    if problem:
        print(f"no overlay for {path}: {problem}", file=sys.stderr)


def _depth_lifting(args: argparse.Namespace, paths: list[Path]):
    """With --depth and --intrinsics: the function that adds 3D joints to a record (every image's depth
    map found first), else None."""
    if getattr(args, "depth", None) is None and getattr(args, "intrinsics", None) is None:
        return None
    if args.depth is None or args.intrinsics is None:
        raise UserError("--depth and --intrinsics go together (depth maps and the camera that took them)")
    from pifhands.cli.lift import lift_config_from_args, lifter_prior
    from pifhands.depth.camera import read_intrinsics
    from pifhands.depth.results import depth_file_for, lift_image_record

    intr, config, depth = read_intrinsics(args.intrinsics), lift_config_from_args(args), Path(args.depth)
    for path in paths:
        depth_file_for(path.name, depth)
    prior = lifter_prior(getattr(args, "lifter", None), getattr(args, "hand_length_mm", None))
    return lambda record: lift_image_record(record, depth, intr, config, where=str(record.image), prior=prior)


def _learned_lifting(args: argparse.Namespace, depth_lift):
    """With --lifter alone: the function that adds the learned lifter's keypoints_3d to a record; with --depth
    too, `depth_lift` (which then uses the lifter as its prior)."""
    if getattr(args, "lifter", None) is None or depth_lift is not None:
        return depth_lift
    from pifhands.lifter.checkpoint import load_lifter
    from pifhands.lifter.results import lift_record

    bundle = load_lifter(args.lifter)
    net = bundle.network()
    return lambda record: lift_record(record, bundle, args.lifter_side, args.hand_length_mm, net)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pifhands.network.checkpoint import resolve_device

    if is_video_request(args):
        return run_video(args)
    refuse_video_flags(args)
    if not args.paths:
        raise UserError("name images, folders or a video to predict (or --camera N)")
    # everything the user can get wrong is checked before the network is loaded
    device = resolve_device(args.device)
    json_dir, image_dir = output_folders(args.json_output, args.image_output)
    paths, problems = collect_inputs(args.paths, exclude=[d for d in (json_dir, image_dir) if d is not None])
    for path, reason in problems:
        print(f"skipped {path}: {reason}", file=sys.stderr)
    if not paths:
        raise UserError(f"no images found in {' '.join(args.paths)}")
    names = output_names(paths)
    claim_outputs([("-o", json_dir / f"{n}.json") for n in names.values()]
                  + ([("--image-output", image_dir / f"{n}{OVERLAY_SUFFIX}") for n in names.values()]
                     if image_dir is not None else []),
                  inputs=[*paths, *command_inputs(args)])
    lift = _learned_lifting(args, _depth_lifting(args, paths))
    predictor = predictor_from_args(args, str(device), args.batch_size)
    model = predictor.model
    done = skipped = instances = 0
    stopped: _WriteStopped | None = None
    start = time.perf_counter()
    bar = tqdm(total=len(paths), desc="predict", unit="img", disable=args.no_progress, dynamic_ncols=True)
    try:
        for pred in predictor.predict_paths(paths):
            bar.update(1)
            if pred.error:
                skipped += 1
                bar.write(f"skipped {pred.source}: {pred.error}", file=sys.stderr)
                continue
            _write_outputs(pred, model, names, json_dir, image_dir, lift)
            done += 1
            instances += len(pred.annotations)
            bar.set_postfix(instances=instances, refresh=False)
            LOG.debug("%s: %d instances", pred.source, len(pred.annotations))
    except _WriteStopped as exc:
        stopped = exc
    finally:
        bar.close()
    seconds = time.perf_counter() - start
    rows = [("images predicted", done), ("skipped (unreadable)", skipped + len(problems)),
            ("instances found", instances), ("JSON folder", str(json_dir))]
    if image_dir is not None:
        rows.append(("overlay folder", str(image_dir)))
    if stopped is not None:
        rows.append(("not predicted", len(paths) - done - skipped))
    rows.append(("seconds per image", seconds / max(1, done + skipped)))
    print_table(rows, title=f"predict: {_plural(done, 'image')} of {len(paths)}")
    if stopped is not None:
        print(f"pifhands predict: error: {stopped}; the {_plural(done, 'file')} written before are whole; "
              f"free disk space (or choose another -o) and run again", file=sys.stderr)
        return 1
    return 1 if skipped or problems else 0
