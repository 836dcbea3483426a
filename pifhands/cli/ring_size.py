"""`pifhands ring-size FRAMES... --depth DEPTH --intrinsics cam.json`: the ring-finger width and ring size
from RGB-D frames (docs/ring_size.md)."""
from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

from pifhands.cli.common import (add_decoder_arguments, add_hand_zoom_argument, command_inputs, fraction,
                                 positive_float, positive_int, print_table)
from pifhands._util.outputs_guard import claim_outputs
from pifhands.errors import UserError

HELP = "ring-finger width and ring size from RGB-D frames"
DESCRIPTION = ("For each frame (an image with its depth map: the file of the same name in DEPTH, 16-bit PNG in mm "
               "unless the intrinsics give depth_scale_mm), find the hand's ring finger (keypoints from a "
               "predictions file, or a checkpoint's 2D network lifted with the depth), measure the finger's width "
               "in the depth map's point cloud, combine the frames and give the ring size (ISO 8653, US, UK and "
               "the thesis's rule). Frames that cannot be measured are reported with the reason and left out. "
               "See docs/ring_size.md.")


def register(sub: argparse._SubParsersAction) -> None:
    from pifhands.ringsize.config import COMBINERS, EDGE_FITS, EDGE_METHODS, SIZE_RULES, RingSizeConfig

    d = RingSizeConfig()
    p = sub.add_parser("ring-size", help=HELP, description=DESCRIPTION)
    p.add_argument("frames", nargs="+", help="image files or folders of them (searched recursively)")
    p.add_argument("--depth", required=True, metavar="DEPTH",
                   help="folder of depth maps named like the images (matched by file stem), or one map for one frame")
    p.add_argument("--intrinsics", required=True, metavar="JSON",
                   help="camera intrinsics: fx, fy, cx, cy, optional distortion and depth_scale_mm")
    p.add_argument("--hand", choices=("left", "right"), default=None,
                   help="which hand (needed with a two-hand model; "
                        "with the `hand` model, from the lifted joints' handedness)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--predictions", metavar="P", help="keypoints: a predictions file or folder (`pifhands predict "
                                                        "-o P`, `pifhands lift`, or COCO results style), matched to "
                                                        "the frames by file stem; 3D joints are used only in the "
                                                        "camera frame (keypoints_3d_frame camera_mm), else lifted "
                                                        "from the depth map")
    src.add_argument("--checkpoint", help="keypoints: run this checkpoint's 2D network on the frames")
    p.add_argument("--model", help="keypoint model of entries that do not name one (default: hand)")
    p.add_argument("--json", metavar="OUT", help="write the per-frame and combined results here")
    g = p.add_argument_group("measurement (defaults: docs/ring_size.md)")
    g.add_argument("--centre-fraction", type=fraction, default=d.centre_fraction,
                   help=f"the ring's place from the finger's base joint to the next (default {d.centre_fraction})")
    g.add_argument("--inner-radius", type=positive_float, default=d.inner_radius,
                   help=f"inner sphere radius x the proximal bone (default {d.inner_radius})")
    g.add_argument("--outer-radius", type=positive_float, default=d.outer_radius,
                   help=f"outer sphere radius x the proximal bone (default {d.outer_radius})")
    g.add_argument("--spacing-multiple", type=positive_float, default=d.spacing_multiple,
                   help=f"growth step x the inner points' mean spacing (default {d.spacing_multiple}, the thesis's)")
    g.add_argument("--points-per-side", type=positive_int, default=d.points_per_side,
                   help=f"L, edge points per side (default {d.points_per_side})")
    g.add_argument("--min-view-angle", type=float, default=d.min_view_angle_deg,
                   help="degrees between finger and viewing ray "
                        f"below which a frame is edge-on (default {d.min_view_angle_deg:g})")
    g.add_argument("--no-edge-correction", action="store_true",
                   help="the thesis's raw mean of the edge points (no pixel-edge correction)")
    g.add_argument("--edge", choices=EDGE_METHODS, default=d.edge_method,
                   help="interval: the edge midway between the last finger and the first background pixel of each "
                        "scanline, mixed pixels and holes between them unknown (default); clean: clean edge points "
                        "plus half a pixel, the earlier rule")
    g.add_argument("--edge-fit", choices=EDGE_FITS, default=d.edge_fit,
                   help="with --edge interval: parallel: both edges as two parallel lines through every scanline's "
                        "interval (default); midpoint: a line through each side's interval midpoints, the rule before")
    g.add_argument("--fit-scanlines", type=positive_int, default=d.fit_scanlines,
                   help=f"scanlines per side the parallel edges pass through (default {d.fit_scanlines})")
    g.add_argument("--no-silhouette", action="store_true",
                   help="do not add the grazing silhouette pixels to the region")
    g.add_argument("--combine", choices=COMBINERS, default=d.combine,
                   help="thesis: mode of the averaged KDE and skew-normal densities (default); "
                        "median: with a bootstrap interval")
    g.add_argument("--size-rule", choices=SIZE_RULES, default=d.size_rule,
                   help="size table lookup: nearest size (default) or the next size up")
    n = p.add_argument_group("with --checkpoint")
    n.add_argument("--long-edge", type=positive_int, help="resize so that the longer side has this many pixels")
    n.add_argument("--scale", type=positive_float, help="resize factor (default: the recipe's training resolution)")
    n.add_argument("--device", default="cpu")
    n.add_argument("--dataset", default=None, help="the recipe's decoder thresholds for this dataset")
    add_decoder_arguments(p)
    add_hand_zoom_argument(p)
    p.set_defaults(func=run, backend="torch", onnx=None)


def config_from_args(args: argparse.Namespace):
    from pifhands.ringsize.config import RingSizeConfig

    try:
        return RingSizeConfig(centre_fraction=args.centre_fraction, inner_radius=args.inner_radius,
                              outer_radius=args.outer_radius, spacing_multiple=args.spacing_multiple,
                              points_per_side=args.points_per_side,
                              min_scanlines=min(RingSizeConfig.min_scanlines, args.points_per_side),
                              min_view_angle_deg=args.min_view_angle, edge_correction=not args.no_edge_correction,
                              edge_method=args.edge, edge_fit=args.edge_fit, fit_scanlines=args.fit_scanlines,
                              silhouette=not args.no_silhouette, combine=args.combine, size_rule=args.size_rule)
    except ValueError as e:
        raise UserError(str(e)) from None


def _entries_by_frame(path: str, frames: list[Path]) -> dict[Path, list[dict]]:
    """The predictions' detections per frame (a file or a folder, matched by `annotations.prediction.match_images`),
    as entries that name their model and their 3D frame; a note for 3D points that are not camera mm."""
    from pifhands.annotations.prediction import CAMERA_MM, match_images, read_prediction_files

    matched = match_images(frames, read_prediction_files(path))
    other = Counter(d.keypoints_3d_frame for dets in matched.values() for d in dets
                    if d.keypoints_3d is not None and d.keypoints_3d_frame != CAMERA_MM)
    for frame, n in other.items():
        print(f"note: {n} detection{'s' if n > 1 else ''} in {path} hold keypoints_3d in frame {frame}, not camera "
              "mm (pifhands predict --lifter writes each hand about its palm centre): their joints are lifted "
              "from the depth maps instead", file=sys.stderr)
    return {f: [d.to_json() for d in dets] for f, dets in matched.items()}


def _entries_from_checkpoint(args: argparse.Namespace, frames: list[Path]) -> dict[Path, list[dict]]:
    from pifhands.annotations.prediction import DetectionRecord
    from pifhands.cli.common import predictor_from_args
    from pifhands.network.checkpoint import resolve_device

    predictor = predictor_from_args(args, str(resolve_device(args.device)), 1)
    out: dict[Path, list[dict]] = {}
    for frame, pred in zip(frames, predictor.predict_paths(frames)):
        if pred.error:
            print(f"skipped {frame}: {pred.error}", file=sys.stderr)
        out[frame] = [] if pred.error else [DetectionRecord.from_annotation(a).to_json() for a in pred.annotations]
    return out


def run(args: argparse.Namespace) -> int:
    from pifhands._util.atomic import write_json_atomic
    from pifhands.depth.camera import read_intrinsics
    from pifhands.depth.depth_io import read_depth
    from pifhands.depth.results import depth_file_for
    from pifhands.inference.inputs import collect_inputs
    from pifhands.ringsize.measure import FrameResult, combine_frames, measure_frame

    config = config_from_args(args)
    claim_outputs([("--json", args.json)], command_inputs(args))
    intr = read_intrinsics(args.intrinsics)
    frames, problems = collect_inputs(args.frames)
    for path, reason in problems:
        print(f"skipped {path}: {reason}", file=sys.stderr)
    if not frames:
        raise UserError(f"no frames found in {' '.join(args.frames)}")
    depth = Path(args.depth)
    if depth.is_file() and len(frames) > 1:
        raise UserError(f"--depth {depth} is one depth map for {len(frames)} frames; give a folder of depth maps "
                        "named like the frames")
    depth_files = {f: depth_file_for(f.name, depth) for f in frames}  # every map found first
    entries = (_entries_by_frame(args.predictions, frames) if args.predictions
               else _entries_from_checkpoint(args, frames))
    results = []
    for frame in frames:
        depth_mm = read_depth(depth_files[frame], intr.depth_scale_mm)
        width, entry = measure_frame(depth_mm, intr, entries[frame], args.hand, config, args.model)
        results.append(FrameResult(name=str(frame), width=width, entry=entry, depth=str(depth_files[frame])))
    result = combine_frames(results, config)
    data = result.to_dict()
    for r in results:
        line = f"{r.width.width_mm:.2f} mm" if r.width.ok else f"failed, {r.width.reason}"
        print(f"  {Path(r.name).name}: {line}")
    rows = [("frames measured", f"{data['frames_ok']} of {data['frames_total']}")]
    rows += [(f"failed: {k}", v) for k, v in sorted(data["failures"].items())]
    if data["width_mm"] is not None:
        spread = data["spread"]
        lo, hi = spread["median_interval_mm"]
        rows += [(f"width ({data['method']})", f"{data['width_mm']:.2f} mm"),
                 ("spread of frames", f"std {spread['std_mm']:.2f} mm, MAD {spread['mad_mm']:.2f} mm"),
                 ("median", f"{data['median']['width_mm']:.2f} mm ({100 * config.interval:.0f} % bootstrap "
                            f"{lo:.2f} to {hi:.2f})"),
                 ("inner diameter / circumference",
                  f"{data['inner_diameter_mm']:.2f} / {data['inner_circumference_mm']:.1f} mm"),
                 ("ISO 8653 / US / UK", f"{data['iso_8653']} / {data['us']} / {data['uk']} ({config.size_rule})"),
                 ("thesis rule", f"{data['thesis_diameter_mm']} mm diameter (ISO {data['thesis_iso_8653']})")]
    print_table(rows, title="ring size")
    if args.json:
        try:
            write_json_atomic(args.json, data)
        except OSError as e:
            raise UserError(f"cannot write {args.json}: {e}") from None
        print(f"wrote {args.json}")
    if data["width_mm"] is None:
        print("pifhands ring-size: error: no frame could be measured (see the reasons above)", file=sys.stderr)
        return 1
    return 0
