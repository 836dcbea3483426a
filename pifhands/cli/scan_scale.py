"""`pifhands scan-scale`: AP of a checkpoint against input size and against hand size in pixels."""
from __future__ import annotations

import argparse
from pathlib import Path

from pifhands._util.outputs_guard import claim_outputs
from pifhands.errors import UserError
from pifhands.cli.common import (add_data_arguments, command_inputs, add_decoder_arguments, add_hand_zoom_argument,
                                 add_progress_argument, checkpoint_meta, decoder_config_from_args, device_name,
                                 hand_zoom_setting, pair_source, positive_float, positive_int, set_threads)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scan-scale", help="evaluate a checkpoint at several input sizes (rescaling sensitivity)",
                       description="Evaluate a checkpoint with the images resized to each --long-edge (default: "
                                   "the training resolution, the recipe's augment.base_scale, as predict uses); "
                                   "plot OKS AP against the input size and against the hand size at the network "
                                   "input. The decoder thresholds are the checkpoint's stored recipe's for --dataset.")
    p.add_argument("--checkpoint", required=True, help="pifhands checkpoint (.pt)")
    p.add_argument("--long-edge", type=positive_int, nargs="+", default=None, metavar="PX",
                   help="input long edges to evaluate, e.g. 161 241 321 481 641 (default: the training "
                        "resolution only, the images resized by the stored recipe's augment.base_scale)")
    p.add_argument("--bins", type=positive_float, nargs="+", default=None, metavar="PX",
                   help="inner edges of the hand size bins in input pixels (default: 24 32 48 96)")
    p.add_argument("--device", type=device_name, default="cpu", help="torch device (default: cpu)")
    p.add_argument("--threads", type=positive_int, help="torch CPU threads")
    add_data_arguments(p, images=50)
    add_decoder_arguments(p)
    add_hand_zoom_argument(p)
    p.add_argument("--out", default=None, help="output folder for scale.json and scale.png (default: scale-<model>)")
    add_progress_argument(p)
    p.set_defaults(func=run)


def _check_sizes(args: argparse.Namespace) -> tuple[float, ...]:
    """The hand size bin edges (--bins, else the default), after checking them and --long-edge."""
    from pifhands.evaluation.scale_scan import HAND_SIZE_EDGES

    edges = tuple(sorted(args.bins)) if args.bins else HAND_SIZE_EDGES
    if any(e <= 0 for e in edges):
        raise UserError("--bins must be positive sizes in pixels")
    if any(v < 16 for v in args.long_edge or ()):
        raise UserError("--long-edge values must be at least 16 px")
    return edges


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pifhands.evaluation.report import write_stats
    from pifhands.evaluation.scale_scan import format_scan, scan_scale
    from pifhands.viz.scale_scan import plot_scan

    set_threads(args)
    edges = _check_sizes(args)
    meta = checkpoint_meta(args.checkpoint)
    model = meta["keypoint_model"]
    out = Path(args.out or f"scale-{model}")
    claim_outputs([("--out", out / "scale.json"), ("--out", out / "scale.png")], command_inputs(args))
    # thresholds: the command line, then the checkpoint's stored recipe for --dataset (as every road)
    decoder = decoder_config_from_args(args, dict(meta.get("config") or {}), args.dataset)
    pairs = pair_source(args, model)
    long_edges = sorted(set(args.long_edge)) if args.long_edge else [None]  # None: the training resolution

    def progress(it, desc):
        return tqdm(it, desc=desc, unit="img", total=args.images, disable=args.no_progress, leave=False)

    try:
        result = scan_scale(args.checkpoint, pairs, long_edges, decoder=decoder, device=args.device, edges=edges,
                            progress=progress, hand_zoom=hand_zoom_setting(args))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    first = result["results"][0]
    train_long_edge = None
    if result.get("train_scale"):
        train_long_edge = result["train_scale"] * first["long_edge"] / first["mean_factor"]
    result.update({"checkpoint": args.checkpoint, "dataset": args.dataset, "data": pairs.description,
                   "train_long_edge": train_long_edge})
    print(f"{model} on {pairs.description}, {first['n_images']} images; decoder seed {decoder.seed_threshold:g} "
          f"instance {decoder.instance_threshold:g} keypoint {decoder.keypoint_threshold:g}; hand zoom "
          f"{'on' if result.get('hand_zoom') else 'off'}")
    print(format_scan(result))
    if train_long_edge:
        print(f"training resolution: long edge about {train_long_edge:.0f} px "
              f"(recipe base_scale {result['train_scale']:g})")
    print(f"wrote {write_stats(out / 'scale.json', result)}")
    title = f"{model}: {Path(args.checkpoint).name} on {pairs.description}"
    print(f"wrote {plot_scan(result, out / 'scale.png', title=title, train_long_edge=train_long_edge)}")
    return 0
