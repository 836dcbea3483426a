"""The `pifhands` command line: parses arguments, then calls the library functions."""
from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from pifhands import __version__
from pifhands.errors import RunFailure, UserError

#: one module per subcommand under pifhands/cli, each with register(subparsers)
COMMAND_MODULES = (
    "synth",
    "eval",
    "train",
    "predict",
    "check_data",
    "show_masks",
    "grid", "scan_scale", "show_fields", "plot_log",
    "export",
    "lift",
    "train_lifter",
    "ring_size",
)


#: subcommands whose process asks OpenMP to wait passively (see `prefer_passive_openmp`)
PASSIVE_OPENMP_COMMANDS = ("train",)


def prefer_passive_openmp() -> bool:
    """Ask OpenMP to wait passively (unless OMP_WAIT_POLICY is set); False if torch is already imported.

    OpenMP threads that spin while waiting starve each other on a busy 2-core machine (training
    steps ran 10-30x slower). The OpenMP runtime reads the variable once, when torch loads it, and
    the subcommand modules may import torch as the parser is built: `main` therefore calls this
    for the training command before it builds the parser, and for no other command.
    """
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    return "torch" not in sys.modules


def requested_command(argv: list[str]) -> str | None:
    """The subcommand named on a command line before it is parsed (its first word that is not an option)."""
    return next((a for a in argv if not a.startswith("-")), None)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line naming the help to read (exit status 2)."""

    def error(self, message: str):  # noqa: D102 (argparse's hook)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="pifhands",
        description="Bottom-up multi-person hand and body pose estimation with composite fields.")
    parser.add_argument("--version", action="version", version=f"pifhands {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--debug", action="store_true",
                        help="show the full traceback of an error (default: one line naming the fix)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(f"pifhands.cli.{name}").register(sub)
    return parser


def describe_error(exc: BaseException) -> tuple[str, int]:
    """The one-line message of an error and the exit status: 2 for a usage error, 1 for a failure."""
    from pifhands.skeletons.model import KeypointModelError

    if isinstance(exc, RunFailure):
        return str(exc), 1
    if isinstance(exc, (UserError, KeypointModelError)):
        return str(exc), 2
    if isinstance(exc, OSError) and exc.strerror:
        where = f" {exc.filename}" if exc.filename else ""
        return f"{exc.strerror}{where} (check the path, its permissions and the free disk space)", 1
    text = " ".join(str(exc).split()) or "no message"
    return f"{type(exc).__name__}: {text[:300]} (this looks like a bug; rerun with --debug for the traceback)", 1


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if requested_command(argv) in PASSIVE_OPENMP_COMMANDS:
        prefer_passive_openmp()  # before any module imports torch (building the parser may)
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
    except Exception as exc:  # every error is one line; --debug shows the traceback
        if args.debug:
            raise
        message, status = describe_error(exc)
        message = next((line.strip() for line in message.splitlines() if line.strip()), message)[:500]
        print(f"pifhands {args.command}: error: {message}", file=sys.stderr)
        return status
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
