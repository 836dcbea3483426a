"""`pifhands lift PREDICTIONS --depth DEPTH --intrinsics cam.json -o OUT`: 3D joints from saved 2D predictions
(a file to a file, a folder to a folder)."""
from __future__ import annotations

import argparse

from pifhands.depth.config import STATISTICS, LiftConfig
from pifhands.errors import UserError

HELP = "lift saved 2D predictions to 3D with depth maps"
DESCRIPTION = ("Read predictions (a `pifhands predict` folder or record, or a COCO-results-style list of entries "
               "with keypoints, score and file_name or image_id), find each image's depth map (in a DEPTH folder: "
               "the file with the image's name, else the one with its stem and .png or .npy; or DEPTH itself when "
               "it is one file and the predictions hold one image; 16-bit PNG in mm unless the intrinsics give "
               "depth_scale_mm; 0 = no reading) and write the same records with keypoints_3d (x, y, z in mm, "
               "keypoints_3d_frame camera_mm) and keypoints_3d_status (measured, filled; occluded, breaks_bone, "
               "off_surface, no_depth: the reading dropped and why; missing: no 2D position). A predictions folder "
               "is written to the folder -o under the same file names; nothing is "
               "written when any input is bad, and no output replaces an input. See docs/3d.md.")


def add_lift_arguments(p: argparse.ArgumentParser, required: bool) -> None:
    """--depth, --intrinsics and the lifting knobs (shared with `pifhands predict`)."""
    p.add_argument("--depth", required=required, metavar="DEPTH",
                   help="folder of depth maps named like the images (matched by file stem), or one depth map "
                        "(predictions of one image)")
    p.add_argument("--intrinsics", required=required, metavar="JSON",
                   help="camera intrinsics: a JSON object with fx, fy, cx, cy, optional distortion (OpenCV order) "
                        "and depth_scale_mm")
    p.add_argument("--depth-statistic", choices=STATISTICS, default=LiftConfig.statistic,
                   help=f"robust depth in each keypoint's window (default {LiftConfig.statistic})")
    p.add_argument("--depth-window", type=float, default=LiftConfig.window, metavar="F",
                   help=f"window half-side as a multiple of the keypoint scale (default {LiftConfig.window})")
    p.add_argument("--no-surface-correction", action="store_true",
                   help="report the depth surface itself, without the model's surface-to-joint offsets")
    p.add_argument("--surface-fit", choices=("sphere", "offsets"), default="sphere",
                   help="surface-to-joint distance: 'sphere' fits each joint's radius to the depth around it where "
                        "it can (the model's offsets, scaled by the fitted radii, elsewhere); 'offsets' uses the "
                        "model's offsets as they are (default sphere)")
    p.add_argument("--prior-front-mm", type=float, default=LiftConfig.prior_front_mm, metavar="MM",
                   help="with --lifter: a joint read more than this in front of the lifter's shape is occluded "
                        f"(default {LiftConfig.prior_front_mm:g})")


def lifter_prior(path: str | None, hand_length_mm: float | None = None):
    """The lifter file at `path` as depth lifting's prior shape (`lifter.results.depth_prior`), None without one."""
    if not path:
        return None
    from pifhands.lifter.checkpoint import load_lifter
    from pifhands.lifter.results import depth_prior

    return depth_prior(load_lifter(path), hand_length_mm)


def lift_config_from_args(args: argparse.Namespace) -> LiftConfig:
    try:
        return LiftConfig(window=args.depth_window, statistic=args.depth_statistic,
                          surface_correction=not args.no_surface_correction, prior_front_mm=args.prior_front_mm,
                          surface_fit=args.surface_fit == "sphere",
                          radius_scale=args.surface_fit == "sphere")
    except ValueError as e:
        raise UserError(str(e)) from None


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("lift", help=HELP, description=DESCRIPTION)
    p.add_argument("predictions", help="predictions: a JSON file, or a folder of them (pifhands predict -o)")
    p.add_argument("-o", "--out", required=True,
                   help="output JSON file, or folder for a predictions folder (never one of the inputs)")
    p.add_argument("--model", help="keypoint model of entries that do not name one (default: by keypoint count)")
    add_lift_arguments(p, required=True)
    p.add_argument("--lifter", metavar="L",
                   help="a lifter file (pifhands train-lifter): its hand shapes judge the depth readings (a joint read "
                        "in front of its place in the shape is occluded) and place the joints without a reading")
    p.add_argument("--hand-length-mm", type=float, default=None,
                   help="with --lifter: the assumed hand length (default: the lifter's)")
    p.add_argument("--visibility", action="store_true",
                   help="the keypoints' third values are COCO visibility (ground truth: 0 none, 1 covered, "
                        "2 visible), not scores: covered joints are occluded and not read")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pifhands.depth.camera import read_intrinsics
    from pifhands.depth.results import DROP_REASONS, dropped_by_reason, lift_file

    intr = read_intrinsics(args.intrinsics)
    config = lift_config_from_args(args)
    prior = lifter_prior(args.lifter, args.hand_length_mm)
    counts = lift_file(args.predictions, args.depth, intr, args.out, config, args.model, prior, args.visibility,
                       other_inputs=[args.intrinsics])
    total = sum(counts.values())
    parts = ", ".join(f"{k} {v} ({100 * v / max(total, 1):.1f} %)" for k, v in counts.most_common())
    print(f"lifted {total} keypoints: {parts or 'none'}")
    dropped = dropped_by_reason(counts)
    if dropped:
        print(f"dropped {sum(n for _, n in dropped)} readings: "
              + ", ".join(f"{name} {n} ({DROP_REASONS[name]})" for name, n in dropped))
    print(f"wrote {args.out}")
    return 0
