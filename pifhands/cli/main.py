"""The `pifhands` command line: parses arguments, then calls the library functions."""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from pifhands import __version__
from pifhands.errors import UserError

#: one module per subcommand under pifhands/commands, each with register(subparsers)
COMMAND_MODULES = (
    "synth",
    "eval",
    "train",
    "predict",
    "check_data",
    "show_masks",
    "grid", "scan_scale", "show_fields", "plot_log",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pifhands",
        description="Bottom-up multi-person hand and body pose estimation with composite fields.")
    parser.add_argument("--version", action="version", version=f"pifhands {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"pifhands.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        result = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except UserError as exc:
        print(f"pifhands {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
