"""A training run's output folder: one writer at a time (a lock file with its pid), no silent reuse
of another run's folder, the temporary files of killed writes removed, and a log without the
records a resumed run repeats.

    >>> with RunFolder("runs/hand", resume=False, force=False):   # doctest: +SKIP
    ...     Trainer(config, "runs/hand", records).run()
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from pifhands.errors import RunFailure, UserError

LOCK_NAME = ".pifhands-train.lock"
#: the files a run writes into its folder (what --force removes)
RUN_FILES = ("last.pt", "model.pt", "log.jsonl", "loss.png", "ap.png", "hand_zoom.json", "hand_zoom.pt")
RUN_PATTERNS = ("epoch*.pt",)


def _pid_alive(pid: int) -> bool:
    """Whether a process with this id exists (one owned by another user counts)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def run_files(folder: Path) -> list[Path]:
    """The files of a previous run in `folder` (checkpoints, log, plots)."""
    found = [folder / n for n in RUN_FILES if (folder / n).is_file()]
    for pattern in RUN_PATTERNS:
        found += sorted(folder.glob(pattern))
    return found


def remove_dead_temps(folder: Path) -> list[Path]:
    """Remove `.<name>.<pid>.<random>.tmp` files (atomic writes) whose writer process is gone."""
    removed = []
    for tmp in folder.glob(".*.tmp"):
        parts = tmp.name[1:-len(".tmp")].split(".")
        pid = next((int(p) for p in reversed(parts[:-1]) if p.isdigit()), None)
        if pid is None or pid == os.getpid() or _pid_alive(pid):
            continue
        try:
            tmp.unlink()
            removed.append(tmp)
        except OSError:
            pass
    return removed


class RunFolder:
    """Hold a run folder for one training process (a context manager).

    On entry: takes the lock (a second process gets a `RunFailure` naming the first one's pid; a
    lock left by a killed process is taken over), refuses a folder that holds another run unless
    `resume` (continue it) or `force` (its run files are removed first), and removes the
    temporary files of killed writes. On exit the lock is released.
    """

    def __init__(self, folder: str | Path, resume: bool = False, force: bool = False) -> None:
        self.folder = Path(folder)
        self.resume = bool(resume)
        self.force = bool(force)
        self.lock = self.folder / LOCK_NAME
        self.removed: list[Path] = []
        self._held = False

    def __enter__(self) -> "RunFolder":
        if self.folder.exists() and not self.folder.is_dir():
            raise UserError(f"--out {self.folder} is a file; name a folder")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create --out {self.folder}: {exc.strerror or exc}") from None
        self._take_lock()
        try:
            self._check_previous_run()
            self.removed += remove_dead_temps(self.folder)
        except BaseException:
            self.release()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()

    def _take_lock(self) -> None:
        for _ in range(2):
            try:
                fd = os.open(self.lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = self._owner()
                if owner is None and self._young():
                    owner = -1  # just created, its pid not written yet
                if owner == -1 or (owner is not None and _pid_alive(owner) and owner != os.getpid()):
                    who = "another training process" if owner == -1 else f"training process {owner}"
                    raise RunFailure(f"{self.folder} is in use by {who}; wait for it to "
                                     f"finish, stop it, or choose another --out") from None
                self.lock.unlink(missing_ok=True)  # left by a process that is gone
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(json.dumps({"pid": os.getpid()}) + "\n")
            self._held = True
            return
        raise RunFailure(f"cannot lock {self.folder}: another process keeps taking {self.lock.name}")

    def _young(self, seconds: float = 5.0) -> bool:
        import time

        try:
            return time.time() - self.lock.stat().st_mtime < seconds
        except OSError:
            return False

    def _owner(self) -> int | None:
        try:
            return int(json.loads(self.lock.read_text())["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def _check_previous_run(self) -> None:
        previous = run_files(self.folder)
        if not previous or self.resume:
            return
        if not self.force:
            names = ", ".join(p.name for p in previous[:4]) + (" ..." if len(previous) > 4 else "")
            raise UserError(f"{self.folder} already holds a run ({names}); continue it with --resume, choose a new "
                            f"--out, or add --force to delete that run's files")
        for p in previous:
            p.unlink(missing_ok=True)
            self.removed.append(p)

    def release(self) -> None:
        """Remove the lock file (when this process holds it)."""
        if self._held and self._owner() in (os.getpid(), None):
            self.lock.unlink(missing_ok=True)
        self._held = False
