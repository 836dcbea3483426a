"""`pifhands synth`: write a synthetic multi-person hand and body data set."""
from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from pifhands.synthetic.config import DEFAULT_UNANNOTATED_SHARE, LAYOUTS, PRESETS
from pifhands.cli.common import add_progress_argument
from pifhands._util.outputs_guard import claim_folder
from pifhands.errors import UserError

HELP = "write synthetic multi-person images with hand and body ground truth"
DESCRIPTION = ("Render synthetic scenes (articulated people, two hands each) and write images/%06d.jpg, "
               "annotations/{hand,hand-body-nzl,body-mpii}.json (COCO style) and scene_info.json, or (--layout) "
               "the same scenes in the on-disk layout of MPII+NZL, MPII or Panoptic. Same arguments give "
               "byte-identical files, whatever the number of workers. --video CLIP.mp4 writes a moving scene as a "
               "video with its ground truth per frame; --ring-size DIR writes RGB-D frames of a hand of known "
               "ring-finger width (a capture for pifhands ring-size).")
#: frames of a --video clip and of a --ring-size capture when --frames is not given
DEFAULT_FRAMES = {"video": 60, "ring_size": 10}


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `synth` subcommand."""
    p = sub.add_parser("synth", help=HELP, description=DESCRIPTION)
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--out", type=Path, help="output folder of a set of images")
    what.add_argument("--video", type=Path, metavar="CLIP",
                      help="write a moving scene as this video (.mp4 or .avi) and its ground truth per frame as "
                           "CLIP's stem + .<model>.jsonl for hand, hand-body-nzl and body-mpii beside it")
    what.add_argument("--ring-size", type=Path, metavar="DIR",
                      help="write RGB-D frames of one hand of known ring-finger width to DIR: images/, depth/ "
                           "(16-bit mm), intrinsics.json, the ground truth as predictions.json, truth.json")
    p.add_argument("--images", type=int, default=100, help="number of images (default 100)")
    p.add_argument("--seed", type=int, default=None,
                   help="base seed; image i uses (seed, i) (default: the preset's seed of --split)")
    p.add_argument("--preset", default="bench", choices=sorted(PRESETS),
                   help="scene preset (default 'bench', the world eval, grid and train use; frozen for benchmarks)")
    p.add_argument("--split", default="val", choices=("val", "train"), help="which seed the default is (default val)")
    p.add_argument("--draw", type=int, default=0, metavar="K",
                   help="also write overlays/%%06d.png with skeletons drawn for the first K images")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="render processes (default: one per CPU for sets of 16 images or more a worker; "
                        "1: render in this process)")
    _add_layout_arguments(p)
    _add_depth_arguments(p)
    _add_frames_arguments(p)
    add_progress_argument(p)
    p.set_defaults(func=run)


def _add_frames_arguments(p: argparse.ArgumentParser) -> None:
    """--video and --ring-size: how many frames, and what they show."""
    from pifhands.ringsize.synth import RingHandConfig

    r = RingHandConfig()
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help=f"--video, --ring-size: number of frames (default {DEFAULT_FRAMES['video']} for a clip, "
                        f"{DEFAULT_FRAMES['ring_size']} for a ring-size capture)")
    p.add_argument("--fps", type=float, default=15.0, help="--video: frames per second (default 15)")
    p.add_argument("--ring-width", type=float, default=r.ring_width_mm, metavar="MM",
                   help=f"--ring-size: the ring finger's true width (default {r.ring_width_mm})")
    p.add_argument("--ring-noise", type=float, default=r.noise_mm_at_50cm, metavar="MM",
                   help=f"--ring-size: depth noise standard deviation at 50 cm (default {r.noise_mm_at_50cm})")
    p.add_argument("--hand", choices=("right", "left"), default="right", help="--ring-size: which hand (default right)")


def _add_layout_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--layout", default="coco", choices=LAYOUTS,
                   help="on-disk layout: 'coco' (default: pifhands COCO-style files for all three models), or "
                        "a real dataset's layout read by its adapter: 'mpii-nzl' (CMU hand_labels per-hand JSON, "
                        "some people unannotated; dataset synthetic-mpii-nzl), 'mpii' (MPII JSON, every "
                        "body; synthetic-mpii), 'panoptic' (hands_v143 JSON, every right hand; synthetic-panoptic)")
    p.add_argument("--unannotated-share", type=float, default=None, metavar="S",
                   help="--layout mpii-nzl: share of the people with a labelled hand that get no annotation "
                        f"(default {DEFAULT_UNANNOTATED_SHARE}); chosen from the seed, listed in scene_info.json")


def _add_depth_arguments(p: argparse.ArgumentParser) -> None:
    from pifhands.synthetic.depth import DepthWorldConfig

    d = DepthWorldConfig()
    p.add_argument("--depth", action="store_true",
                   help="the RGB-D world: also depth/%%06d.png (16-bit, mm), intrinsics.json and 3D ground truth "
                        "(keypoints_3d in each annotation's pifhands_extra); docs/3d.md")
    p.add_argument("--depth-noise", type=float, default=d.noise_mm_at_1m, metavar="MM",
                   help=f"--depth: noise standard deviation at 1 m, growing with the square of the distance "
                        f"(default {d.noise_mm_at_1m})")
    p.add_argument("--depth-holes", type=float, default=d.hole_share, metavar="S",
                   help=f"--depth: share of pixels without a reading (default {d.hole_share})")
    p.add_argument("--radius-error", type=float, default=d.radius_error, metavar="F",
                   help=f"--depth: capsule radii differ from the models' surface offsets by up to this "
                        f"fraction (default {d.radius_error})")


def _depth_config(args: argparse.Namespace):
    from pifhands.synthetic.depth import DepthWorldConfig

    try:
        return DepthWorldConfig(noise_mm_at_1m=args.depth_noise, hole_share=args.depth_holes,
                                radius_error=args.radius_error)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _checked_share(args: argparse.Namespace, layout: str) -> float:
    """The arguments checked; the share of unannotated people to use."""
    for flag, value in (("--images", args.images), ("--draw", args.draw), ("--seed", args.seed)):
        if value is not None and value < 0:
            raise UserError(f"{flag} must be >= 0, got {value}")
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    share = getattr(args, "unannotated_share", None)
    if share is not None and layout != "mpii-nzl":
        raise UserError("--unannotated-share applies to --layout mpii-nzl only")
    share = DEFAULT_UNANNOTATED_SHARE if share is None else share
    if not 0.0 <= share <= 1.0:
        raise UserError(f"--unannotated-share must lie in [0, 1], got {share}")
    return share


def _write(args: argparse.Namespace, layout: str, share: float) -> dict[str, Any]:
    common = dict(seed=args.seed, preset=args.preset, split=args.split, draw=min(args.draw, args.images),
                  progress=not getattr(args, "no_progress", False), workers=getattr(args, "workers", None))
    try:
        if getattr(args, "depth", False):
            from pifhands.synthetic.depth import write_rgbd

            if layout != "coco":
                raise UserError("--depth writes the pifhands COCO-style layout only (leave out --layout)")
            common.pop("draw")
            return write_rgbd(args.out, args.images, config=_depth_config(args), **common)
        if layout == "coco":
            from pifhands.synthetic.writer import write_synthetic

            return write_synthetic(args.out, args.images, **common)
        from pifhands.synthetic.layouts import write_layout

        return write_layout(args.out, layout, args.images, unannotated_share=share, **common)
    except OSError as exc:
        raise UserError(f"cannot write to {args.out}: {exc}") from None


def _print_summary(info: dict[str, Any], out: Path, layout: str, share: float, elapsed: float) -> None:
    st = info["stats"]
    print(f"wrote {info['images']} images to {out} (preset {info['preset']}, split {info['split']}, "
          f"seed {info['seed']}, layout {layout}) in {elapsed:.1f} s")
    if layout == "coco":
        print("instances: " + ", ".join(f"{m} {n}" for m, n in info["instances"].items()))
    else:
        w = info["written"]
        print(f"{info['dataset']}: {w['annotations']}: " + ", ".join(f"{k} {v}" for k, v in w.items()
                                                                    if k != "annotations"))
        if layout == "mpii-nzl":
            print(f"unannotated people: {info['unannotated_people']} of {info['eligible_people']} with a labelled "
                  f"hand ({100 * info['unannotated_share_realised']:.1f} %, asked {100 * share:.1f} %), "
                  "listed in scene_info.json")
    print(f"people {st['people']}, overlapping another person's box: {100 * st['people_overlap_share']:.1f} %")
    print(f"hands {st['hands']}, touching another hand: {100 * st['hands_touching_share']:.1f} %, "
          f">= 32 px: {100 * st['hands_ge32_share']:.1f} %, median size {st['hand_size_median']:.1f} px")
    print(f"occluded keypoints: {100 * st['occluded_keypoint_share']:.1f} %")
    if "depth_config" in info:
        d = info["depth_config"]
        print(f"depth: {out / 'depth'} (16-bit PNG, mm; holes {100 * d['hole_share']:.0f} %, noise "
              f"{d['noise_mm_at_1m']} mm at 1 m), camera {out / 'intrinsics.json'}, 3D ground truth in the annotations")


def _frames(args: argparse.Namespace, kind: str) -> int:
    n = DEFAULT_FRAMES[kind] if args.frames is None else args.frames
    if n < 1:
        raise UserError(f"--frames must be >= 1, got {n}")
    return n


def run_video(args: argparse.Namespace) -> int:
    """--video: a moving scene as a video file and its ground truth per frame (`synthetic.clip_writer`)."""
    from pifhands._util.outputs_guard import claim_outputs
    from pifhands.synthetic.clip_writer import CLIP_MODELS, ground_truth_path, write_clip

    # never over files pifhands did not write (`_util.outputs_guard`): the clip and its ground truth files
    claim_outputs([("--video", args.video)] + [(f"the {m} ground truth", ground_truth_path(args.video, m))
                                               for m in CLIP_MODELS])
    t0 = time.perf_counter()
    try:
        info = write_clip(args.video, _frames(args, "video"), preset=args.preset, split=args.split, seed=args.seed,
                          fps=args.fps, progress=not getattr(args, "no_progress", False))
    except OSError as exc:
        raise UserError(f"cannot write {args.video}: {exc}") from None
    print(f"wrote {info['frames']} frames ({info['width']} x {info['height']}, {info['fps']:g} fps) to {info['video']} "
          f"(preset {info['preset']}, seed {info['seed']}, {info['people']} people) in "
          f"{time.perf_counter() - t0:.1f} s")
    for model, path in info["ground_truth"].items():
        print(f"ground truth {model}: {path} ({info['instances'][model]} instances)")
    if info["crossing"] is not None:
        (a, sa), (b, sb) = info["crossing"]
        sides = ("left", "right")
        print(f"crossing hands: person {a}'s {sides[sa]} and person {b}'s {sides[sb]} swap places over the clip")
    return 0


def run_ring_size(args: argparse.Namespace) -> int:
    """--ring-size: RGB-D frames of a synthetic hand of known ring-finger width (`ringsize.synth`)."""
    from pifhands.ringsize.synth import RingHandConfig, write_capture

    n = _frames(args, "ring_size")
    try:
        config = RingHandConfig(ring_width_mm=args.ring_width, noise_mm_at_50cm=args.ring_noise,
                                left=args.hand == "left")
        if not config.ring_width_mm > 0 or config.noise_mm_at_50cm < 0:
            raise ValueError("--ring-width must be > 0 and --ring-noise >= 0")
    except ValueError as exc:
        raise UserError(str(exc)) from None
    seed = 0 if args.seed is None else args.seed
    t0 = time.perf_counter()
    out = args.ring_size
    try:
        with claim_folder(out, "--ring-size"):  # never over files pifhands did not write
            paths, _ = write_capture(out, config, n, seed, args.hand)
    except OSError as exc:
        raise UserError(f"cannot write to {out}: {exc}") from None
    print(f"wrote {n} RGB-D frames of a {args.hand} hand (ring finger {config.ring_width_mm:g} mm, depth noise "
          f"{config.noise_mm_at_50cm:g} mm at 50 cm, seed {seed}) to {out} in {time.perf_counter() - t0:.1f} s")
    for key in ("images", "depth", "intrinsics", "predictions", "truth"):
        print(f"  {key}: {paths[key]}")
    print(f"measure it: pifhands ring-size {paths['images']} --depth {paths['depth']} --intrinsics "
          f"{paths['intrinsics']} --predictions {paths['predictions']} --hand {args.hand}")
    return 0


def run(args: argparse.Namespace) -> int:
    """Write the data set (or the clip, or the ring-size capture) and print a summary."""
    if getattr(args, "video", None) is not None or getattr(args, "ring_size", None) is not None:
        flag = "--video" if getattr(args, "video", None) is not None else "--ring-size"
        given = [f for f, on in (("--layout", getattr(args, "layout", "coco") != "coco"),
                                 ("--depth", getattr(args, "depth", False)), ("--draw", bool(args.draw))) if on]
        if given:
            raise UserError(f"{flag} does not take {', '.join(given)} (those shape a set of images: --out)")
    if getattr(args, "video", None) is not None:
        return run_video(args)
    if getattr(args, "ring_size", None) is not None:
        return run_ring_size(args)
    if getattr(args, "frames", None) is not None:
        raise UserError("--frames applies to --video and --ring-size; a set of images takes --images")
    layout = getattr(args, "layout", "coco")
    share = _checked_share(args, layout)
    t0 = time.perf_counter()
    with claim_folder(args.out, "--out"):  # never over files pifhands did not write (`_util.outputs_guard`)
        info = _write(args, layout, share)
    _print_summary(info, args.out, layout, share, time.perf_counter() - t0)
    return 0
