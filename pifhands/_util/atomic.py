"""Atomic file writes: a temporary file next to the target, renamed into place, so that a crash or
bad input never leaves a half-written output or clobbers a good one.

The temporary file is `.<name>.<pid>.<random>.tmp`; it gets the mode a plain `open()` would give
(0666 less the umask), not mkstemp's 0600. A write that fails removes its temporary file; the
temporary files of writers that were killed (their process is gone) are removed by the next
write of the same target (`remove_stale_temps`), never those of a writer still running.
"""
from __future__ import annotations

import errno
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np


def _umask() -> int:
    """The process umask: from /proc where there is one (no change of process state), else by setting it back."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists, owned by someone else
    return True


def remove_stale_temps(path: str | Path) -> int:
    """Remove the temporary files of killed writers of `path` (their pid is gone); the count."""
    path = Path(path)
    n = 0
    try:
        candidates = list(path.parent.glob(f".{glob_escape(path.name)}.*.tmp"))
    except OSError:
        return 0
    for tmp in candidates:
        middle = tmp.name[len(path.name) + 2:-len(".tmp")]
        pid_text = middle.split(".", 1)[0]
        if not pid_text.isdigit() or int(pid_text) == os.getpid() or _pid_alive(int(pid_text)):
            continue
        try:
            tmp.unlink()
            n += 1
        except OSError:
            pass
    return n


def glob_escape(name: str) -> str:
    """`name` with glob's special characters taken literally."""
    return "".join(f"[{c}]" if c in "*?[" else c for c in name)


def write_atomic(path: str | Path, write: Callable[[Any], None], mode: str = "w", sync: bool = False) -> Path:
    """Call `write(file)` on a temporary file in the target's folder, then rename it to `path`.

    `sync` flushes the data to disk before the rename (for checkpoints). Whatever `write`
    raises (a full disk: OSError errno 28), the target keeps its previous content and no
    temporary file is left.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, f"{path} is a folder, not a file", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, mode) as f:
            write(f)
            if sync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    return write_atomic(path, lambda f: f.write(text))


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    return write_atomic(path, lambda f: f.write(data), mode="wb")


def json_ready(value: Any) -> Any:
    """Plain JSON types for numpy values; non-finite floats become null."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return [json_ready(v) for v in value.tolist()]
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value


def write_json_atomic(path: str | Path, data: Any) -> Path:
    """Write `data` as indented JSON, atomically."""
    def dump(f) -> None:
        json.dump(json_ready(data), f, indent=1)
        f.write("\n")

    return write_atomic(path, dump)
