"""The one rule for what a command may write, checked before it does any work.

1. **No output is an input.** Every output path is compared with every input of the command: by
   path once symlinks are followed (`os.path.realpath`) and by file identity (device and inode, as
   `os.path.samefile` compares them: a hard link is the same file). An output that is, or links
   to, an input is refused with a `UserError` naming both; so is an output inside an input folder
   where the command says that matters (`inside`).
2. **Files pifhands did not write are never replaced.** In every folder it writes, pifhands keeps
   a small list of the files it wrote there, `.pifhands-outputs` (a folder's list may name
   files in its sub-folders, as `synth --out` does). An existing file is replaced only when such a
   list names it; any other existing file is refused (replaced with `--force` where a command has
   one). Delete the file, or choose another output, to write there.
3. **Writes are atomic** (`pifhands._util.atomic`): a failing write (a full disk included) leaves
   the previous file and no temporary file; the list is updated before the outputs are written,
   so that a run stopped half-way can be run again.

    >>> claim_outputs([("--output", "stats.json")], inputs=[("--predictions", "pred.json")])  # doctest: +SKIP
    >>> with claim_folder("synth", "--out", force=False) as folder:                           # doctest: +SKIP
    ...     write_synthetic(folder, 8)
"""
from __future__ import annotations

import fnmatch
import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Iterator, Sequence, Union

from pifhands.errors import UserError

#: the list of files pifhands wrote in a folder
MANIFEST = ".pifhands-outputs"
MANIFEST_FORMAT = "pifhands-outputs"

Named = Union[str, os.PathLike, tuple]  # a path, or (what names it, path)


def _named(items: Iterable[Named] | None) -> list[tuple[str, Path]]:
    out = []
    for item in items or ():
        if item is None:
            continue
        label, path = item if isinstance(item, tuple) else (None, item)
        if path is None or path == "":
            continue
        path = Path(path)
        out.append((f"{label} {path}" if label else str(path), path))
    return out


def _inside(path: Path, folder: Path) -> bool:
    return Path(os.path.realpath(path)).is_relative_to(os.path.realpath(folder))


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


def check_outputs(outputs: Iterable[Named], inputs: Iterable[Named], inside: Iterable[Named] = ()) -> None:
    """A UserError naming both when an output is (or links to) an input, or lies in one of the folders
    `inside` (inputs nothing may be written into). Linear in the number of paths: each is resolved once."""
    ins, folders = _named(inputs), _named(inside)
    by_path: dict[str, str] = {}
    by_file: dict[tuple[int, int], str] = {}
    for in_label, src in ins + folders:
        by_path.setdefault(os.path.realpath(src), in_label)
        ident = _identity(src)
        if ident is not None:
            by_file.setdefault(ident, in_label)
    for out_label, out in _named(outputs):
        ident = _identity(out)
        in_label = by_path.get(os.path.realpath(out)) or (by_file.get(ident) if ident is not None else None)
        if in_label is not None:
            raise UserError(f"the output {out_label} is the input {in_label}; writing it would destroy the "
                            "input: name another output")
        for in_label, folder in folders:
            if _inside(out, folder):
                raise UserError(f"the output {out_label} lies in the input {in_label}; name an output outside it")


class _Manifests:
    """The lists of written files of the folders a claim looks at, each read once."""

    def __init__(self) -> None:
        self.lists: dict[Path, set[str]] = {}

    def names(self, folder: Path) -> set[str]:
        folder = Path(os.path.realpath(folder))
        if folder not in self.lists:
            names: set[str] = set()
            try:
                data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
                if isinstance(data, dict) and data.get("format") == MANIFEST_FORMAT:
                    names = {str(n) for n in data.get("files", []) if isinstance(n, str)}
            except (OSError, ValueError):
                pass
            self.lists[folder] = names
        return self.lists[folder]

    def written_by_pifhands(self, path: Path) -> bool:
        real = Path(os.path.realpath(path.parent)) / path.name
        for folder in real.parents:
            if real.relative_to(folder).as_posix() in self.names(folder):
                return True
        return False


def is_pifhands_output(path: str | Path) -> bool:
    """Whether a list of written files (`MANIFEST`) in the file's folder or above it names the file."""
    return _Manifests().written_by_pifhands(Path(path))


def record_outputs(folder: str | Path, names: Iterable[str]) -> None:
    """Add `names` (relative to `folder`) to the folder's list of files pifhands wrote (atomically)."""
    from pifhands._util.atomic import write_text_atomic

    folder = Path(folder)
    names = set(names)
    if not names:
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with _folder_lock(folder):  # two writers of one folder: neither loses the other's names
            known = _Manifests().names(folder)
            if names <= known:
                return
            data = {"format": MANIFEST_FORMAT, "files": sorted(known | names)}
            write_text_atomic(folder / MANIFEST, json.dumps(data, indent=0) + "\n")
    except OSError as exc:
        raise UserError(f"cannot write in {folder}: {exc.strerror or exc}") from None


@contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """An exclusive lock on the folder itself (flock on its descriptor) where the system has one."""
    try:
        import fcntl
        fd = os.open(folder, os.O_RDONLY)
    except (ImportError, OSError):
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def record_written(folder: str | Path, paths: Iterable[str | Path]) -> list[Path]:
    """Record files a command has just written in `folder` (`record_outputs`); their paths, for a loop."""
    paths = [Path(p) for p in paths]
    record_outputs(folder, [p.name for p in paths])
    return paths


def _refuse_foreign(what: str, force_flag: str | None) -> None:
    how = f"pass {force_flag} to replace it, " if force_flag else ""
    raise UserError(f"{what} not written by pifhands (no {MANIFEST} names it) and is never replaced; {how}"
                    "delete it or name another output")


def claim_outputs(outputs: Iterable[Named], inputs: Iterable[Named] = (), inside: Iterable[Named] = (),
                  force: bool = False, force_flag: str | None = None, record: bool = True) -> list[Path]:
    """Check outputs by the module's rule before any work and record them as pifhands's; their paths.

    Refused (a UserError): an output that is an input (`check_outputs`), one that is a folder, and an
    existing file no list of written files names (unless `force`; `force_flag` is the command's flag
    for it, named in the message). `record` False checks only, writing nothing: a command that reads
    and computes everything before its first write calls `record_outputs` then, so that a refused
    input leaves no folder behind."""
    outputs = list(outputs)
    outs = _named(outputs)
    check_outputs(outputs, inputs, inside)
    lists = _Manifests()
    for label, path in outs:
        if path.is_dir():
            raise UserError(f"{label} is a folder; name the file to write")
        if (path.exists() or path.is_symlink()) and not force and not lists.written_by_pifhands(path):
            _refuse_foreign(f"{label} exists, a file", force_flag)
    if record:
        record_all([p for _, p in outs])
    return [p for _, p in outs]


def record_all(paths: Iterable[str | Path]) -> None:
    """`record_outputs` for files in any folders, one update per folder."""
    by_folder: dict[Path, set[str]] = {}
    for path in map(Path, paths):
        by_folder.setdefault(path.parent, set()).add(path.name)
    for folder, names in by_folder.items():
        record_outputs(folder, names)


def _files_below(folder: Path, patterns: Sequence[str] | None = None) -> list[str]:
    """The files below `folder` (relative names), or with `patterns` its own files whose names match one."""
    if patterns is not None:
        try:
            return sorted(e.name for e in os.scandir(folder) if not e.is_dir() and e.name != MANIFEST
                          and any(fnmatch.fnmatchcase(e.name, pat) for pat in patterns))
        except OSError:
            return []
    found = []
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        for name in sorted(files):
            rel = (Path(root) / name).relative_to(folder).as_posix()
            if name != MANIFEST and not (name.startswith(".") and name.endswith(".tmp")):
                found.append(rel)
    return found


def check_folder(folder: str | Path, label: str, inputs: Iterable[Named] = (), force: bool = False,
                 force_flag: str | None = None, patterns: Sequence[str] | None = None) -> Path:
    """Check an output folder whose files a command names as it goes (`synth --out`; `eval --plots` with
    `patterns` ["*.png"]: the kinds of file it writes there): not an input, not a file, and holding no file
    (matching `patterns`, when given) pifhands did not write, unless `force`; a UserError otherwise."""
    folder = Path(folder)
    check_outputs([(label, folder)], inputs)
    if folder.exists() and not folder.is_dir():
        raise UserError(f"{label} {folder} is a file; name a folder")
    if folder.is_dir() and not force:
        lists = _Manifests()
        for rel in _files_below(folder, patterns):
            if not lists.written_by_pifhands(folder / rel):
                _refuse_foreign(f"{label} {folder} holds {rel}, a file", force_flag)
    return folder


@contextmanager
def claim_folder(folder: str | Path, label: str, inputs: Iterable[Named] = (), force: bool = False,
                 force_flag: str | None = None, patterns: Sequence[str] | None = None) -> Iterator[Path]:
    """`check_folder`, then the block writes; afterwards (also when it fails) every file below the folder
    is recorded as pifhands's, so that the next run may replace them."""
    folder = check_folder(folder, label, inputs, force, force_flag, patterns)
    try:
        yield folder
    finally:
        if folder.is_dir():
            try:
                record_outputs(folder, _files_below(folder, patterns))
            except UserError:
                pass  # a full disk: the outputs' own error is the one to report
