"""The inputs of `pifhands predict` and `pifhands ring-size`: the image files that paths, folders and glob
patterns name, with the reason for each one that cannot be an input.

    >>> paths, problems = collect_inputs(["images/", "extra/*.png"], exclude=["predictions"])  # doctest: +SKIP
"""
from __future__ import annotations

import glob
import os
from pathlib import Path
from typing import Iterable

#: the suffix of the overlays `pifhands predict` writes; such files are never taken as input
OVERLAY_SUFFIX = ".overlay.jpg"


def _inside(path: Path, folders: Iterable[Path]) -> bool:
    return any(path == f or path.is_relative_to(f) for f in folders)


def _walk(root: Path, problems: list[tuple[Path, str]]) -> list[Path]:
    """Image files below `root`, following symlinked folders once each (a symlink loop is reported)."""
    from pifhands._util.image_io import IMAGE_SUFFIXES

    found: list[Path] = []
    seen: set[tuple[int, int]] = set()

    def visit(folder: Path) -> None:
        try:
            st = folder.stat()
        except OSError as exc:
            problems.append((folder, f"cannot read folder: {exc.strerror or exc}"))
            return
        if (st.st_dev, st.st_ino) in seen:
            problems.append((folder, "symlink loop or repeated folder, not searched again"))
            return
        seen.add((st.st_dev, st.st_ino))
        try:
            entries = sorted(os.scandir(folder), key=lambda e: e.name)
        except OSError as exc:
            problems.append((folder, f"cannot read folder: {exc.strerror or exc}"))
            return
        for e in entries:
            p = Path(e.path)
            try:
                is_dir = e.is_dir()
                is_file = e.is_file()
            except OSError:
                is_dir = is_file = False
            if is_dir:
                visit(p)
            elif p.suffix.lower() in IMAGE_SUFFIXES:
                if is_file:
                    found.append(p)
                elif e.is_symlink() and not p.exists():
                    problems.append((p, "broken symlink"))
                else:
                    problems.append((p, "not a regular file (a FIFO, socket or device?)"))

    visit(root)
    return found


def collect_inputs(items: list[str], exclude: Iterable[Path] = ()) -> tuple[list[Path], list[tuple[Path, str]]]:
    """The image files named by `items` (files, folders searched recursively, glob patterns), and
    the (path, reason) of everything named that cannot be an input.

    Overlays `pifhands predict` wrote (`*.overlay.jpg`) and, below a folder given as input, files in
    the `exclude` folders (the outputs) are left out, so that a second run does not predict its
    own outputs. Each file is listed once.
    """
    exclude = [Path(e).resolve() for e in exclude]
    paths: list[Path] = []
    problems: list[tuple[Path, str]] = []
    seen: set[Path] = set()
    for item in items:
        p = Path(item)
        if p.is_dir():
            root = p.resolve()
            skip = [e for e in exclude if e != root and _inside(e, [root])]
            found = [q for q in _walk(p, problems) if not _inside(q.resolve().parent, skip)]
        elif p.exists() or p.is_symlink():
            if not p.is_file():
                problems.append((p, "not a regular file (a FIFO, socket, device or broken link?)"))
                continue
            found = [p]
        else:
            found = sorted(Path(q) for q in glob.glob(item, recursive=True) if Path(q).is_file())
            if not found:
                problems.append((p, "no such file"))
                continue
        for q in found:
            key = q.resolve()
            if q.name.lower().endswith(OVERLAY_SUFFIX) or key in seen:
                continue
            seen.add(key)
            paths.append(q)
    return paths, problems
