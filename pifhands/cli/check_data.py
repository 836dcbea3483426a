"""`pifhands check-data`: counts and problems of every dataset under a data root."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pifhands.cli.common import command_inputs, nonnegative_float, nonnegative_int
from pifhands._util.outputs_guard import check_folder, claim_outputs, record_written
from pifhands.errors import UserError

HELP = "count images, persons, hands and problems of the datasets under a data root"
DESCRIPTION = ("Reads every dataset found under the data root (tree: datasets/README.md) with the training adapters "
               "and prints a table. Exit status 1 when there is an error (missing image, keypoint outside the image, "
               "unreadable annotations) or, with --strict, a warning (duplicate files, joint-order suspicions).")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `check-data` subcommand."""
    p = sub.add_parser("check-data", help=HELP, description=DESCRIPTION)
    p.add_argument("--data-root", required=True, help="the folder holding mpii/, mpii-nzl/, panoptic/, ...")
    p.add_argument("--dataset", action="append", default=None,
                   help="check only this dataset (repeatable; default: all found)")
    p.add_argument("--no-hash", dest="hash_files", action="store_false",
                   help="skip the duplicate-file search (hashes every image that shares a size)")
    p.add_argument("--outside-tolerance", type=nonnegative_float, default=None, metavar="PX",
                   help="pixels a keypoint may lie outside the image (default: 2%% of the longer side + 1)")
    p.add_argument("--examples", type=nonnegative_int, default=5, help="problems listed per kind and source")
    p.add_argument("--json", dest="json_output", default=None, metavar="FILE", help="also write the report as JSON")
    p.add_argument("--overlays", default=None, metavar="DIR",
                   help="draw the first images of each source with their keypoints into DIR")
    p.add_argument("--overlay-count", type=nonnegative_int, default=2, help="overlays per source")
    p.add_argument("--strict", action="store_true", help="warnings count as errors for the exit status")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Check the datasets, print the table (and write the JSON report and overlays); the exit status."""
    from pifhands.datasets import checks

    root = Path(args.data_root)
    claim_outputs([("--json", args.json_output)], command_inputs(args))
    if args.overlays:
        check_folder(args.overlays, "--overlays", command_inputs(args), patterns=["*.jpg"])
    reports = checks.check_data_root(root, args.dataset, hash_files=args.hash_files,
                                     outside_tolerance=args.outside_tolerance)
    if not reports:
        raise UserError(f"no dataset folder found under {root}: expected folders named {checks.expected_folders()} "
                        f"(see datasets/README.md), or name a dataset with --dataset")
    print(checks.format_table(reports, root, args.examples))
    if args.json_output:
        from pifhands._util.atomic import write_text_atomic

        write_text_atomic(args.json_output, json.dumps(checks.summary(reports), indent=1, default=str))
    if args.overlays:
        written = record_written(args.overlays, checks.write_overlays(reports, Path(args.overlays), args.overlay_count))
        print(f"{len(written)} overlays in {args.overlays}", file=sys.stderr)
    failed = any(r.errors for r in reports) or (args.strict and any(r.warnings for r in reports))
    return 1 if failed else 0
