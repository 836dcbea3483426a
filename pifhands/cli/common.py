"""Argument groups and helpers shared by several subcommands."""
from __future__ import annotations

import argparse
from typing import Any

from pifhands._util.atomic import write_json_atomic  # noqa: F401  (re-exported for the commands)
from pifhands.decoder import DecoderConfig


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


def decoder_config_from_args(args: argparse.Namespace, base: DecoderConfig | None = None) -> DecoderConfig:
    base = base or DecoderConfig()
    return base.updated(seed_threshold=args.seed_threshold, instance_threshold=args.instance_threshold,
                        keypoint_threshold=args.keypoint_threshold, cif_threshold=args.cif_threshold,
                        caf_threshold=args.caf_threshold, force_complete=args.force_complete,
                        reverse_match=args.reverse_match, nms=args.nms,
                        merge_fragments=getattr(args, "merge_fragments", None))


def print_table(rows: list[tuple[str, Any]], title: str = "") -> None:
    """A two-column summary table."""
    if title:
        print(title)
    width = max((len(k) for k, _ in rows), default=0)
    for key, value in rows:
        if isinstance(value, float):
            value = f"{value:.4f}"
        print(f"  {key:<{width}}  {value}")
