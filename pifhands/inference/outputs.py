"""What `pifhands predict` writes per image: the prediction record (`annotations.prediction`) as an atomic
JSON file and an overlay, under output names that are safe and unique (`output_names`) in folders
checked before anything runs (`output_folders`).

    >>> record = image_record(prediction, model.name, model.keypoints)              # doctest: +SKIP
    >>> write_outputs(record, names[path], json_dir, None)                          # doctest: +SKIP
"""
from __future__ import annotations

import errno
import logging
import re
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

import cv2
import numpy as np

from pifhands._util.atomic import write_bytes_atomic, write_text_atomic
from pifhands.annotations.prediction import ImageRecord, PredictionFile, image_id_of
from pifhands.errors import UserError
from pifhands.inference.inputs import OVERLAY_SUFFIX

if TYPE_CHECKING:  # the predictor loads torch; writing a record does not need it
    from pifhands.inference.predictor import Prediction

LOG = logging.getLogger(__name__)

__all__ = ["image_id_of", "image_record", "prediction_record", "output_names", "output_folders", "output_target",
           "write_outputs", "WriteStopped", "atomic_write_text", "atomic_write_image", "OVERLAY_SUFFIX"]

#: errors of a write that stop the run: the next writes would fail the same way
FATAL_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS}


def image_record(pred: "Prediction", model_name: str, keypoint_names: Sequence[str]) -> ImageRecord:
    """One image's prediction record: its detections (COCO results, the decoder's and the zoom stage's
    extras kept), the image's name, size and id, the keypoint names and the model name."""
    return ImageRecord.from_annotations(pred.annotations, pred.source, pred.width, pred.height, model_name,
                                        keypoint_names)


def prediction_record(pred: "Prediction", model_name: str, keypoint_names: Sequence[str]) -> dict:
    """`image_record` as the JSON object `pifhands predict` writes."""
    return image_record(pred, model_name, keypoint_names).to_json()


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write text atomically (see `pifhands._util.atomic`)."""
    write_text_atomic(path, text)


def atomic_write_image(path: str | Path, rgb: np.ndarray) -> None:
    """Encode an RGB image by the file's suffix and write it atomically."""
    path = Path(path)
    ok, buf = cv2.imencode(path.suffix or ".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"cannot encode {path}")
    write_bytes_atomic(path, buf.tobytes())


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


def output_folders(json_output: str | Path, image_output: str | Path | bool | None) -> tuple[Path, Path | None]:
    """The JSON folder and the overlay folder (None: no overlays; True: the JSON folder), created; a
    UserError if either is a file or cannot be made."""
    json_dir = Path(json_output)
    image_dir = None if not image_output else (json_dir if image_output is True else Path(image_output))
    for flag, d in (("-o/--json-output", json_dir), ("--image-output", image_dir)):
        if d is None:
            continue
        if d.exists() and not d.is_dir():
            raise UserError(f"{flag} {d} is a file, not a folder; name a folder for the outputs")
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create the output folder {d}: {exc.strerror or exc}; "
                            f"name another with {flag}") from None
    return json_dir, image_dir


def output_target(folder: Path, name: str, suffix: str) -> Path:
    """folder/name+suffix, checked to lie directly in `folder`."""
    target = folder / f"{name}{suffix}"
    if target.resolve().parent != folder.resolve():
        raise UserError(f"refusing to write {target}: outside the output folder {folder}")
    return target


class WriteStopped(Exception):
    """A write failed in a way that the next writes would repeat (disk full, read-only)."""

    def __init__(self, target: Path, exc: OSError) -> None:
        super().__init__(f"cannot write {target}: {exc.strerror or exc}")
        self.target, self.exc = target, exc


def write_outputs(record: ImageRecord, name: str, json_dir: Path, image_dir: Path | None = None,
                  draw: Callable[[], np.ndarray] | None = None) -> str | None:
    """Write one image's JSON (`json_dir/name.json`) and, with `image_dir` and `draw` (the overlay's RGB
    pixels, drawn on demand), its overlay. Returns why the overlay could not be written (None: written or
    not asked for); a write that the next ones would repeat (full disk, read-only) raises WriteStopped."""
    problem = None
    if image_dir is not None and draw is not None:
        target = output_target(image_dir, name, OVERLAY_SUFFIX)
        try:
            atomic_write_image(target, draw())
        except OSError as exc:
            if exc.errno in FATAL_WRITE_ERRNOS:
                raise WriteStopped(target, exc) from None
            problem = f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # an overlay that cannot be drawn must not lose the JSON
            problem = f"{type(exc).__name__}: {exc}"
    target = output_target(json_dir, name, ".json")
    try:
        atomic_write_text(target, PredictionFile([record], "record").to_text())
    except OSError as exc:
        raise WriteStopped(target, exc) from None
    return problem
