"""`pifhands predict`: annotations for image files, folders and globs; JSON and overlays per image."""
from __future__ import annotations

import argparse
import errno
import glob
import json
import logging
import os
import re
import sys
import time
from pathlib import Path
from typing import Iterable

from pifhands.errors import UserError
from pifhands.cli.common import (add_decoder_arguments, add_hand_zoom_argument, positive_float, positive_int,
                                 predictor_from_args, print_table)
from pifhands.cli.predict_video import add_video_arguments, is_video_request, run_video

LOG = logging.getLogger(__name__)

#: the suffix of the overlays this command writes; such files are never taken as input
OVERLAY_SUFFIX = ".overlay.jpg"
#: errors of a write that stop the run: the next writes would fail the same way
_FATAL_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("predict", help="predict poses in images",
                       description="Writes one JSON per image (COCO results style plus keypoint names and "
                                   "the model name). Unreadable files are reported and skipped; the exit "
                                   "status is 1 when anything was skipped.")
    p.add_argument("paths", nargs="*", help="image files, folders (searched recursively) or glob patterns; or one video")
    p.add_argument("--checkpoint", required=True, help="a pifhands checkpoint")
    p.add_argument("--json-output", "-o", default="predictions",
                   help="folder for the JSON files (default: ./predictions); its files are never read as input")
    p.add_argument("--image-output", nargs="?", const=True, default=None, metavar="DIR",
                   help="also write overlays (default folder: the JSON folder)")
    p.add_argument("--long-edge", type=positive_int, help="resize so that the longer side has this many pixels")
    p.add_argument("--scale", type=positive_float, help="resize factor (default: the recipe's training resolution)")
    p.add_argument("--batch-size", type=positive_int, default=1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--dataset", default=None,
                   help="use the recipe's decoder thresholds for this dataset (default: the dataset the checkpoint was trained on)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    from pifhands.cli.lift import add_lift_arguments
    add_lift_arguments(p, required=False)  # --depth DIR --intrinsics cam.json: 3D joints too (docs/3d.md)
    p.add_argument("--lifter", default=None, metavar="L",
                   help="a lifter file (pifhands train-lifter): each hand gains keypoints_3d, palm-centred mm at the "
                        "lifter's assumed hand length; with --depth, depth lifting writes keypoints_3d and the "
                        "lifter's shapes judge its readings (joints read in front of them: occluded; docs/3d.md)")
    p.add_argument("--lifter-side", choices=("right", "left"), default="right",
                   help="with --lifter: the side of hands whose model does not name it (the `hand` model); default right")
    p.add_argument("--hand-length-mm", type=positive_float, default=None,
                   help="with --lifter: the assumed hand length, wrist to middle fingertip (default: the lifter's, 185)")
    p.add_argument("--backend", default="torch", choices=("torch", "onnxruntime"),
                   help="what runs the network: PyTorch (default) or ONNX Runtime (the hand zoom stays in PyTorch)")
    p.add_argument("--onnx", metavar="FILE", help="with --backend onnxruntime: the model pifhands export wrote "
                                                  "(default: the checkpoint exported in memory)")
    add_decoder_arguments(p)
    add_hand_zoom_argument(p)
    add_video_arguments(p)
    p.set_defaults(func=run)


# ---- inputs -------------------------------------------------------------------------------------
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

    Overlays this command wrote (`*.overlay.jpg`) and, below a folder given as input, files in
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


def expand_paths(items: list[str]) -> list[Path]:
    """The image files `collect_inputs` finds (problems left out)."""
    return collect_inputs(items)[0]


# ---- output names -------------------------------------------------------------------------------
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def _safe_part(part: str) -> str:
    """A path component usable inside one file name: no separators, no leading dots ('..', hidden)."""
    return _UNSAFE.sub("_", part).lstrip(".") or "_"


def output_names(paths: list[Path]) -> dict[Path, str]:
    """A unique, safe output stem per input: the file stem; where stems collide, as many of the
    last folder names as make them unique, joined with '__' (never a path: no '/', no '..')."""
    groups: dict[str, list[Path]] = {}
    for p in paths:
        groups.setdefault(_safe_part(p.stem), []).append(p)
    out: dict[Path, str] = {}
    for stem, members in groups.items():
        if len(members) == 1:
            out[members[0]] = stem
            continue
        parts = {p: [_safe_part(x) for x in p.resolve().parent.parts[1:]] for p in members}
        depth = 1
        while True:
            names = {p: "__".join(parts[p][-depth:] + [stem]) if depth <= len(parts[p]) else None for p in members}
            if all(names.values()) and len(set(names.values())) == len(members):
                break
            if depth > max(len(v) for v in parts.values()):
                names = {p: "__".join(parts[p] + [stem]) for p in members}
                break
            depth += 1
        for p in members:
            out[p] = names[p]
    # the same folders and stem but another suffix (a.jpg, a.png), or names equal once made safe
    taken: dict[str, int] = {}
    for p in paths:
        name = out[p]
        if name in taken:
            base = f"{name}_{_safe_part(p.suffix[1:])}" if p.suffix else name
            name, k = base, 2
            while name in taken:
                name, k = f"{base}_{k}", k + 1
            out[p] = name
        taken[name] = 1
    return out


def _output_folders(args: argparse.Namespace) -> tuple[Path, Path | None]:
    """The JSON folder and the overlay folder (None: no overlays), created; a UserError if either is a file."""
    json_dir = Path(args.json_output)
    image_dir = None if not args.image_output else (json_dir if args.image_output is True else Path(args.image_output))
    for flag, d in (("-o/--json-output", json_dir), ("--image-output", image_dir)):
        if d is None:
            continue
        if d.exists() and not d.is_dir():
            raise UserError(f"{flag} {d} is a file, not a folder; name a folder for the outputs")
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create the output folder {d}: {exc.strerror or exc}; name another with {flag}") from None
    return json_dir, image_dir


def _target(folder: Path, name: str, suffix: str) -> Path:
    """folder/name+suffix, checked to lie directly in `folder`."""
    target = folder / f"{name}{suffix}"
    if target.resolve().parent != folder.resolve():
        raise UserError(f"refusing to write {target}: outside the output folder {folder}")
    return target


class _WriteStopped(Exception):
    """A write failed in a way that the next writes would repeat (disk full, read-only)."""

    def __init__(self, target: Path, exc: OSError) -> None:
        super().__init__(f"cannot write {target}: {exc.strerror or exc}")
        self.target, self.exc = target, exc


def _write_outputs(pred, model, names: dict[Path, str], json_dir: Path, image_dir: Path | None,
                   lift=None) -> None:
    """The JSON (and overlay) of one prediction; a failing overlay is reported, a full disk stops the run."""
    from pifhands._util.image_io import read_image
    from pifhands.inference.outputs import atomic_write_image, atomic_write_text, prediction_record
    from pifhands.viz.draw import draw_predictions

    path = Path(pred.source)
    if image_dir is not None:
        target = _target(image_dir, names[path], OVERLAY_SUFFIX)
        try:
            atomic_write_image(target, draw_predictions(read_image(path), pred.annotations, model))
        except OSError as exc:
            if exc.errno in _FATAL_WRITE_ERRNOS:
                raise _WriteStopped(target, exc) from None
            print(f"no overlay for {path}: {type(exc).__name__}: {exc}", file=sys.stderr)
        except Exception as exc:
            print(f"no overlay for {path}: {type(exc).__name__}: {exc}", file=sys.stderr)
    target = _target(json_dir, names[path], ".json")
    try:
        record = prediction_record(pred, model.name, model.keypoints)
        atomic_write_text(target, json.dumps(record if lift is None else lift(record)))
    except OSError as exc:
        raise _WriteStopped(target, exc) from None


def _depth_lifting(args: argparse.Namespace, paths: list[Path]):
    """With --depth and --intrinsics: the function that adds 3D joints to a record (every image's depth
    map found first), else None."""
    if getattr(args, "depth", None) is None and getattr(args, "intrinsics", None) is None:
        return None
    if args.depth is None or args.intrinsics is None:
        raise UserError("--depth and --intrinsics go together (depth maps and the camera that took them)")
    from pifhands.cli.lift import lift_config_from_args, lifter_prior
    from pifhands.depth.camera import read_intrinsics
    from pifhands.depth.results import depth_file_for, lift_predictions

    intr, config, depth = read_intrinsics(args.intrinsics), lift_config_from_args(args), Path(args.depth)
    for path in paths:
        depth_file_for({"file_name": path.name}, depth)
    prior = lifter_prior(getattr(args, "lifter", None), getattr(args, "hand_length_mm", None))
    return lambda record: lift_predictions(record, depth, intr, config, where=str(record.get("image")), prior=prior)


def _learned_lifting(args: argparse.Namespace, depth_lift):
    """With --lifter alone: the function that adds the learned lifter's keypoints_3d to a record; with --depth
    too, `depth_lift` (which then uses the lifter as its prior)."""
    if getattr(args, "lifter", None) is None or depth_lift is not None:
        return depth_lift
    from pifhands.lifter.checkpoint import load_lifter
    from pifhands.lifter.results import lift_record

    bundle = load_lifter(args.lifter)
    net = bundle.network()
    return lambda record: lift_record(record, bundle, args.lifter_side, args.hand_length_mm, net)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pifhands.network.checkpoint import resolve_device

    if is_video_request(args):
        return run_video(args)
    if not args.paths:
        raise UserError("name images, folders or a video to predict (or --camera N)")
    # everything the user can get wrong is checked before the network is loaded
    device = resolve_device(args.device)
    json_dir, image_dir = _output_folders(args)
    paths, problems = collect_inputs(args.paths, exclude=[d for d in (json_dir, image_dir) if d is not None])
    for path, reason in problems:
        print(f"skipped {path}: {reason}", file=sys.stderr)
    if not paths:
        raise UserError(f"no images found in {' '.join(args.paths)}")
    names = output_names(paths)
    lift = _learned_lifting(args, _depth_lifting(args, paths))
    predictor = predictor_from_args(args, str(device), args.batch_size)
    model = predictor.model
    done = skipped = instances = 0
    stopped: _WriteStopped | None = None
    start = time.perf_counter()
    bar = tqdm(total=len(paths), desc="predict", unit="img", disable=args.no_progress, dynamic_ncols=True)
    try:
        for pred in predictor.predict_paths(paths):
            bar.update(1)
            if pred.error:
                skipped += 1
                bar.write(f"skipped {pred.source}: {pred.error}", file=sys.stderr)
                continue
            _write_outputs(pred, model, names, json_dir, image_dir, lift)
            done += 1
            instances += len(pred.annotations)
            bar.set_postfix(instances=instances, refresh=False)
            LOG.debug("%s: %d instances", pred.source, len(pred.annotations))
    except _WriteStopped as exc:
        stopped = exc
    finally:
        bar.close()
    seconds = time.perf_counter() - start
    rows = [("images predicted", done), ("skipped (unreadable)", skipped + len(problems)),
            ("instances found", instances), ("JSON folder", str(json_dir))]
    if image_dir is not None:
        rows.append(("overlay folder", str(image_dir)))
    if stopped is not None:
        rows.append(("not predicted", len(paths) - done - skipped))
    rows.append(("seconds per image", seconds / max(1, done + skipped)))
    print_table(rows, title=f"predict: {_plural(done, 'image')} of {len(paths)}")
    if stopped is not None:
        print(f"pifhands predict: error: {stopped}; the {_plural(done, 'file')} written before are whole; "
              f"free disk space (or choose another -o) and run again", file=sys.stderr)
        return 1
    return 1 if skipped or problems else 0
