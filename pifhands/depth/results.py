"""Lifting saved predictions: prediction records (`annotations.prediction`) in, the same records with
camera-frame 3D joints out.

A detection's depth map is, in a folder of depth maps, the file with the image's name, else the one
with the image's stem (`annotations.prediction.image_key`) and a depth suffix (.png, .npy), else,
for a detection with only an `image_id`, the one whose stem is that number; or the depth path
itself when it is one file (then the predictions may hold one image only). Each detection gains
`keypoints_3d` (x, y, z in mm per keypoint; null where unknown) in the frame `camera_mm` and
`keypoints_3d_status` (one of `lifting.STATUSES` per keypoint; a dropped reading says why:
`DROP_REASONS`). `lift_file` lifts a predictions
file, or a folder of them into another folder, and never writes over an input.
"""
from __future__ import annotations

import json
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pifhands._util.atomic import write_text_atomic
from pifhands.annotations.prediction import (CAMERA_MM, DetectionRecord, ImageRecord, PredictionFile, image_key,
                                             parse_predictions, prediction_paths, read_prediction_file)
from pifhands.annotations.sample import Annotation
from pifhands.depth.camera import Intrinsics
from pifhands.depth.config import LiftConfig
from pifhands.depth.depth_io import DEPTH_SUFFIXES, read_depth
from pifhands.depth.lifting import STATUSES, LiftResult, PriorFn, ValidPixels, lift_keypoints
from pifhands.errors import UserError
from pifhands.skeletons import KeypointModel, get_model, list_models


def model_for(name: str | None, model: str | None, n_keypoints: int, where: str) -> KeypointModel:
    """A detection's keypoint model: its own `name`, else `model`, else the one built-in model with that many
    keypoints."""
    name = name or model
    if name:
        return get_model(name)
    fits = [m for m in list_models() if get_model(m).n_keypoints == n_keypoints]
    if len(fits) != 1:
        raise UserError(f"{where}: cannot tell the keypoint model of an entry with {n_keypoints} keypoints "
                        f"({'several fit' if fits else 'no built-in model has that many'}); name it with --model")
    return get_model(fits[0])


def depth_file_for(name: str | None, depth: Path, image_id: int | None = None) -> Path:
    """The depth map of the image `name` (else of image `image_id`), see the module doc; a UserError names what
    was looked for."""
    depth = Path(depth)
    if depth.is_file():
        return depth
    if not depth.is_dir():
        raise UserError(f"depth {depth} is neither a depth map nor a folder of them")
    if name:
        base = Path(str(name)).name
        tried = [depth / base] + [depth / (image_key(base) + s) for s in DEPTH_SUFFIXES]
        for p in tried:
            if p.is_file():
                return p
        raise UserError(f"no depth map for {name} in {depth} (looked for {', '.join(p.name for p in tried)})")
    if image_id is not None:
        found = [p for p in sorted(depth.iterdir()) if p.suffix.lower() in DEPTH_SUFFIXES
                 and p.stem.isdigit() and int(p.stem) == int(image_id)]
        if found:
            return found[0]
        raise UserError(f"no depth map for image_id {image_id} in {depth} (looked for a .png or .npy file "
                        "whose name is that number; give entries a file_name)")
    raise UserError("an entry has neither a file_name nor an image_id, so its depth map cannot be found")


def _bbox_areas(dets: Sequence[DetectionRecord]) -> np.ndarray | None:
    areas = []
    for d in dets:
        box = d.bbox
        if not (isinstance(box, list) and len(box) == 4 and all(isinstance(v, (int, float)) for v in box)):
            return None
        areas.append(max(float(box[2]) * float(box[3]), 1.0))
    return np.asarray(areas)


def covered_by_visibility(keypoints: np.ndarray) -> np.ndarray:
    """(N, K) bool: keypoints whose third value is COCO visibility 1 (labelled, not visible)."""
    return np.abs(np.nan_to_num(np.asarray(keypoints, dtype=np.float64)[..., 2], nan=0.0) - 1.0) < 1e-6


def _lift(kps: np.ndarray, depth_mm: np.ndarray, intr: Intrinsics, model: KeypointModel, config: LiftConfig,
          areas: np.ndarray | None, pixels: ValidPixels | None, prior: PriorFn | None, visibility: bool) -> LiftResult:
    """`lifting.lift_keypoints` with the covered joints (COCO visibility) and the prior shape where asked."""
    return lift_keypoints(kps, depth_mm, intr, model, config, areas=areas, pixels=pixels,
                          hidden=covered_by_visibility(kps) if visibility else None,
                          prior=prior(model, kps) if prior is not None else None)


def lift_detections(dets: Sequence[DetectionRecord], depth_mm: np.ndarray, intr: Intrinsics, model: KeypointModel,
                    config: LiftConfig = LiftConfig(), pixels: ValidPixels | None = None,
                    where: str = "predictions", prior: PriorFn | None = None,
                    visibility: bool = False) -> list[DetectionRecord]:
    """Detections of one image and one model, each a copy with camera-frame 3D joints and their statuses.

    `prior`: a shape source judging the readings (`lifting.PriorFn`, e.g. the learned lifter's
    `lifter.results.depth_prior`); `visibility`: the keypoints' third values are COCO visibility
    (0 none, 1 covered, 2 visible; ground truth), so covered joints are occluded, never read.
    """
    if not dets:
        return []
    if any(d.n_keypoints != model.n_keypoints for d in dets):
        raise UserError(f"{where}: entries have {dets[0].n_keypoints} keypoints but model {model.name} has "
                        f"{model.n_keypoints}")
    kps = np.stack([d.keypoints for d in dets])
    result = _lift(kps, depth_mm, intr, model, config, _bbox_areas(dets), pixels, prior, visibility)
    return [d.with_3d(result.points[i], CAMERA_MM, "depth", [STATUSES[s] for s in result.status[i]])
            for i, d in enumerate(dets)]


def lift_annotations(annotations: Sequence[Annotation], depth_mm: np.ndarray, intr: Intrinsics,
                     config: LiftConfig = LiftConfig(), prior: PriorFn | None = None,
                     visibility: bool = False) -> list[Annotation]:
    """Copies of one image's annotations with `extra['keypoints_3d']` ((K, 3) mm lists, None unknown) and
    `extra['keypoints_3d_status']` (camera frame: `extra['keypoints_3d_frame']`); instances of several models are
    lifted model by model (`prior` and `visibility` as in `lift_detections`)."""
    out = list(annotations)
    pixels = ValidPixels(depth_mm)
    by_model: dict[str, list[int]] = {}
    for i, a in enumerate(annotations):
        by_model.setdefault(a.model, []).append(i)
    for name, idx in by_model.items():
        km = get_model(name)
        kps = np.stack([annotations[i].keypoints for i in idx])
        areas = np.array([annotations[i].instance_area() for i in idx])
        result = _lift(kps, depth_mm, intr, km, config, areas, pixels, prior, visibility)
        for j, i in enumerate(idx):
            pts = np.round(result.points[j], 2)
            extra = {**annotations[i].extra,
                     "keypoints_3d": [[float(v) if np.isfinite(v) else None for v in p] for p in pts],
                     "keypoints_3d_status": [STATUSES[st] for st in result.status[j]],
                     "keypoints_3d_frame": CAMERA_MM, "keypoints_3d_source": "depth"}
            out[i] = replace(annotations[i], extra=extra)
    return out


def lift_image_record(record: ImageRecord, depth: str | Path, intr: Intrinsics, config: LiftConfig = LiftConfig(),
                      model: str | None = None, where: str = "predictions", prior: PriorFn | None = None,
                      visibility: bool = False) -> ImageRecord:
    """A copy of an image record (or of a COCO results list's records) with every detection lifted.

    Each depth map is read once, and its size checked against the record's image where the record
    states one; any problem raises a UserError before anything is returned.
    """
    depth = Path(depth)
    groups: dict[tuple[Path, str], list[int]] = {}
    models: dict[str, KeypointModel] = {}
    for i, d in enumerate(record.detections):
        name, image_id = record.image_of(d)
        km = model_for(d.model or record.model, model, d.n_keypoints, where)
        models[km.name] = km
        groups.setdefault((depth_file_for(name, depth, image_id), km.name), []).append(i)
    size = (record.width, record.height)
    size = size if all(isinstance(v, int) for v in size) else None
    out = list(record.detections)
    maps: dict[Path, tuple[np.ndarray, ValidPixels]] = {}
    for (path, name), idx in groups.items():
        if path not in maps:
            d = read_depth(path, intr.depth_scale_mm, size=size)
            maps[path] = (d, ValidPixels(d))
        d, pixels = maps[path]
        for i, lifted in zip(idx, lift_detections([record.detections[i] for i in idx], d, intr, models[name],
                                                   config, pixels, where, prior, visibility)):
            out[i] = lifted
    return replace(record, detections=out)


def lift_predictions(data: Any, depth: str | Path, intr: Intrinsics, config: LiftConfig = LiftConfig(),
                     model: str | None = None, where: str = "predictions", prior: PriorFn | None = None,
                     visibility: bool = False) -> Any:
    """Loaded predictions JSON (a `pifhands predict` record, a list of them, or a COCO results list) with the 3D
    fields added to every entry, in the same layout (`prior` and `visibility` as in `lift_detections`)."""
    pf = parse_predictions(data, where)
    lifted = _lift_file(pf, Path(depth), intr, config, model, where, prior, visibility)
    return json.loads(lifted.to_text())


def _lift_file(pf: PredictionFile, depth: Path, intr: Intrinsics, config: LiftConfig, model: str | None, where: str,
               prior: PriorFn | None, visibility: bool) -> PredictionFile:
    return replace(pf, records=[lift_image_record(r, depth, intr, config, model, where, prior, visibility)
                                for r in pf.records])


def status_counts(files: Sequence[PredictionFile]) -> Counter:
    """How many keypoints got each status in lifted predictions."""
    return Counter(s for pf in files for _, d in pf.detections() for s in (d.keypoints_3d_status or []))


#: why a keypoint with a 2D position has no accepted depth reading, by status (`rejected`: files written
#: before the reasons were told apart)
DROP_REASONS = {"occluded": "something covers it", "breaks_bone": "breaks a bone to a trusted joint",
                "off_surface": "read off its own surface", "no_depth": "no depth reading",
                "rejected": "rejected (no reason recorded)"}


def dropped_by_reason(counts: Counter) -> list[tuple[str, int]]:
    """The dropped keypoints of `status_counts` by reason, in `DROP_REASONS` order (reasons with none left out)."""
    return [(name, int(counts[name])) for name in DROP_REASONS if counts.get(name)]


def _images_named(files: Sequence[PredictionFile]) -> set:
    return {(image_key(n) if n else None, i) for pf in files for r, d in pf.detections() for n, i in [r.image_of(d)]}


def lift_targets(predictions: str | Path, out: str | Path,
                 other_inputs: Sequence[str | Path] = ()) -> list[tuple[Path, Path]]:
    """(input file, output file) pairs of `lift_file`: a file to `out` (or into `out` when it is a folder), a
    folder's predictions files (`prediction_paths`) to the same relative names below the folder `out`.
    A UserError, before anything is read, where an output would replace an input: a predictions file, or
    one of `other_inputs` (the depth maps, the intrinsics: files, or folders nothing may be written into)."""
    predictions, out = Path(predictions), Path(out)
    if predictions.is_dir():
        if out.exists() and not out.is_dir():
            raise UserError(f"the predictions {predictions} are a folder, so -o must name a folder, not the file {out}")
        if out.resolve() == predictions.resolve():
            raise UserError(f"the output folder {out} is the predictions folder itself; write the lifted results "
                            "to another folder")
        if out.resolve().is_relative_to(predictions.resolve()):
            raise UserError(f"the output folder {out} lies inside the predictions folder {predictions}, which is read "
                            "recursively: the lifted files would be read as predictions again; choose a folder "
                            "outside it")
        if out.suffix.lower() in (".json", ".jsonl") and not out.exists():
            raise UserError(f"the predictions {predictions} are a folder, so -o names the folder for the lifted "
                            f"files, not a file like {out}")
        inputs = prediction_paths(predictions)
        pairs = [(p, out / p.relative_to(predictions)) for p in inputs]
    else:
        inputs = prediction_paths(predictions)
        pairs = [(predictions, out / predictions.name if out.is_dir() else out)]
    # the outputs rule (`_util.outputs_guard`): no output is (or links to) a predictions file or lies in an input,
    # and no existing file pifhands did not write is replaced
    from pifhands._util.outputs_guard import claim_outputs

    claim_outputs([("-o", target) for _, target in pairs], [("predictions", p) for p in inputs],
                  inside=[("(depth maps or intrinsics)", p) for p in other_inputs], record=False)
    return pairs


def lift_file(predictions: str | Path, depth: str | Path, intr: Intrinsics, out: str | Path,
              config: LiftConfig = LiftConfig(), model: str | None = None, prior: PriorFn | None = None,
              visibility: bool = False, other_inputs: Sequence[str | Path] = ()) -> Counter:
    """Lift a predictions file, or a folder of them, and write the results (`lift_targets`) atomically;
    `other_inputs`: more files (the intrinsics) that no output may replace.

    `depth` is one depth map or a folder of them matched by image (module doc); one depth map serves
    predictions of one image only. Everything is read and lifted before the first file is written,
    so a bad input leaves nothing written; no output replaces an input.
    """
    depth = Path(depth)
    pairs = lift_targets(predictions, out, [depth, *other_inputs])
    files = [read_prediction_file(src) for src, _ in pairs]
    images = _images_named(files)
    if depth.is_file() and len(images) > 1:
        raise UserError(f"depth {depth} is one depth map but the predictions hold {len(images)} "
                        "images; give a folder of depth maps named like the images")
    lifted = [_lift_file(pf, depth, intr, config, model, str(src), prior, visibility)
              for pf, (src, _) in zip(files, pairs)]
    from pifhands._util.outputs_guard import record_all

    record_all(target for _, target in pairs)  # every input read and lifted: the outputs become pifhands's
    for pf, (_, target) in zip(lifted, pairs):
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(target, pf.to_text())
        except OSError as e:
            raise UserError(f"cannot write {target}: {e.strerror or e}") from None
    return status_counts(lifted)
