"""`pifhands synth`: write a synthetic multi-person hand and body data set."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from pifhands.synthetic.config import DEFAULT_UNANNOTATED_SHARE, LAYOUTS, PRESETS
from pifhands.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `synth` subcommand."""
    p = sub.add_parser(
        "synth", help="write synthetic multi-person images with hand and body ground truth",
        description="Render synthetic scenes (articulated people, two hands each) and write "
                    "images/%%06d.jpg, annotations/{hand,hand-body-nzl,body-mpii}.json (COCO style) "
                    "and scene_info.json, or (--layout) the same scenes in the on-disk layout of "
                    "MPII+NZL, MPII or Panoptic. Same arguments give byte-identical files.")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--images", type=int, default=100, help="number of images (default 100)")
    p.add_argument("--seed", type=int, default=None,
                   help="base seed; image i uses (seed, i) (default: the preset's seed of --split)")
    p.add_argument("--preset", default="default", choices=sorted(PRESETS),
                   help="scene preset (default 'default'; 'bench' is frozen for benchmarks)")
    p.add_argument("--split", default="val", choices=("val", "train"), help="which seed the default is (default val)")
    p.add_argument("--draw", type=int, default=0, metavar="K",
                   help="also write overlays/%%06d.png with skeletons drawn for the first K images")
    p.add_argument("--layout", default="coco", choices=LAYOUTS,
                   help="on-disk layout: 'coco' (default: pifhands COCO-style files for all three models), or "
                        "a real dataset's layout read by its adapter: 'mpii-nzl' (CMU hand_labels per-hand JSON, "
                        "some people unannotated; dataset synthetic-mpii-nzl), 'mpii' (MPII JSON, every "
                        "body; synthetic-mpii), 'panoptic' (hands_v143 JSON, every right hand; synthetic-panoptic)")
    p.add_argument("--unannotated-share", type=float, default=None, metavar="S",
                   help="--layout mpii-nzl: share of the people with a labelled hand that get no annotation "
                        f"(default {DEFAULT_UNANNOTATED_SHARE}); chosen from the seed, listed in scene_info.json")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the data set and print a summary."""
    if args.images < 0:
        raise UserError(f"--images must be >= 0, got {args.images}")
    if args.draw < 0:
        raise UserError(f"--draw must be >= 0, got {args.draw}")
    if args.seed is not None and args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    layout = getattr(args, "layout", "coco")
    share = getattr(args, "unannotated_share", None)
    if share is not None and layout != "mpii-nzl":
        raise UserError("--unannotated-share applies to --layout mpii-nzl only")
    share = DEFAULT_UNANNOTATED_SHARE if share is None else share
    if not 0.0 <= share <= 1.0:
        raise UserError(f"--unannotated-share must lie in [0, 1], got {share}")
    from pifhands.synthetic.scene import write_synthetic

    t0 = time.perf_counter()
    try:
        if layout == "coco":
            info = write_synthetic(args.out, args.images, seed=args.seed, preset=args.preset, split=args.split,
                                   draw=min(args.draw, args.images), progress=True)
        else:
            from pifhands.synthetic.layouts import write_layout

            info = write_layout(args.out, layout, args.images, seed=args.seed, preset=args.preset,
                                split=args.split, unannotated_share=share, draw=min(args.draw, args.images),
                                progress=True)
    except OSError as exc:
        raise UserError(f"cannot write to {args.out}: {exc}") from None
    elapsed = time.perf_counter() - t0
    st = info["stats"]
    print(f"wrote {info['images']} images to {args.out} (preset {info['preset']}, split {info['split']}, "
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
    return 0
