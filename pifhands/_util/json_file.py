"""Reading a user's JSON file, with one-line errors that name the file and what it was for."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pifhands.errors import UserError


def read_json(path: str | Path, what: str, error: type[Exception] = UserError) -> Any:
    """The parsed content of `path`; a missing, unreadable or malformed file raises `error`.

    `what` names the file in the message ("intrinsics file", "predictions file", ...).
    """
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{what} {path} does not exist") from None
    except IsADirectoryError:
        raise error(f"cannot read {what} {path}: it is a folder, not a file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"cannot read {what} {path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise error(f"{what} {path} is not valid JSON: {exc.msg} (line {exc.lineno})") from None
