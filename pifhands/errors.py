"""Exceptions shared across the package.

The command line prints both kinds as one line, without a traceback (unless `--debug`):
a `UserError` (a mistake in the arguments or the input: exit status 2) and a `RunFailure`
(a run that could not finish: diverged training, a full disk, a busy output folder: exit status 1).
"""


class UserError(Exception):
    """An error caused by the user's input or environment; the CLI prints it without a traceback."""


class RunFailure(UserError):
    """A run that could not finish for a reason the user can act on; the CLI exits with status 1."""
