"""Lifting saved predictions: COCO-results-style JSON in, the same entries with 3D fields out.

An entry is a JSON object with `keypoints` (x, y, score for each keypoint), `score`, and
`file_name` or `image_id`, optionally `model` (a `pifhands predict` record, an object with
`annotations`, `file_name` and `model`, works too). Its depth map is the file of the same name in
the depth folder, else the one with the same stem and a depth suffix (.png, .npy), else, for an
entry with only an `image_id`, the one whose stem is that number; or the depth path itself when it
is one file. Each entry gains `keypoints_3d` (x, y, z in mm per keypoint, camera frame; null where
unknown) and `keypoints_3d_status` (one of `lifting.STATUSES` per keypoint).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pifhands._util.atomic import write_json_atomic
from pifhands._util.json_file import read_json
from pifhands.annotations.sample import Annotation
from pifhands.depth.camera import Intrinsics
from pifhands.depth.config import LiftConfig
from pifhands.depth.depth_io import DEPTH_SUFFIXES, read_depth
from pifhands.depth.lifting import STATUSES, LiftResult, PriorFn, ValidPixels, lift_keypoints
from pifhands.errors import UserError
from pifhands.skeletons import KeypointModel, get_model, list_models


def model_for(entry: dict, model: str | None, n_values: int, where: str) -> KeypointModel:
    """The entry's keypoint model: its own `model`, else `model`, else the one built-in model with that many keypoints."""
    name = entry.get("model") or model
    if name:
        return get_model(name)
    fits = [m for m in list_models() if 3 * get_model(m).n_keypoints == n_values]
    if len(fits) != 1:
        raise UserError(f"{where}: cannot tell the keypoint model of an entry with {n_values // 3} keypoints "
                        f"({'several fit' if fits else 'no built-in model has that many'}); name it with --model")
    return get_model(fits[0])


def depth_file_for(entry: dict, depth: Path) -> Path:
    """The depth map of an entry (see the module doc); a UserError names what was looked for."""
    if depth.is_file():
        return depth
    if not depth.is_dir():
        raise UserError(f"depth {depth} is neither a depth map nor a folder of them")
    name = entry.get("file_name")
    tried = []
    if name:
        base = Path(str(name)).name
        tried = [depth / base] + [depth / (Path(base).stem + s) for s in DEPTH_SUFFIXES]
    elif entry.get("image_id") is not None:
        try:
            image_id = int(entry["image_id"])
        except (TypeError, ValueError):
            raise UserError(f"an entry's image_id is not a number: {entry['image_id']!r}") from None
        found = [p for p in sorted(depth.iterdir()) if p.suffix.lower() in DEPTH_SUFFIXES
                 and p.stem.isdigit() and int(p.stem) == image_id]
        if found:
            return found[0]
        raise UserError(f"no depth map for image_id {image_id} in {depth} (looked for a .png or .npy file "
                        "whose name is that number; give entries a file_name)")
    else:
        raise UserError("an entry has neither a file_name nor an image_id, so its depth map cannot be found")
    for p in tried:
        if p.is_file():
            return p
    raise UserError(f"no depth map for {name} in {depth} (looked for {', '.join(p.name for p in tried)})")


def _keypoints(entry: Any, where: str) -> np.ndarray:
    raw = entry.get("keypoints") if isinstance(entry, dict) else None
    if not isinstance(raw, list) or len(raw) % 3 or not raw:
        raise UserError(f"{where}: an entry needs 'keypoints', a list of x, y, score triples; got "
                        f"{type(raw).__name__ if not isinstance(raw, list) else f'{len(raw)} values'}")
    try:
        return np.array([np.nan if v is None else float(v) for v in raw], dtype=np.float64).reshape(-1, 3)
    except (TypeError, ValueError):
        raise UserError(f"{where}: an entry's keypoints hold a value that is not a number") from None


def result_fields(result: LiftResult, i: int, decimals: int = 2) -> dict[str, Any]:
    """The JSON fields of instance i of a lift: keypoints_3d (flat x, y, z; null unknown), keypoints_3d_status."""
    pts = np.round(result.points[i], decimals).reshape(-1)
    return {"keypoints_3d": [None if not np.isfinite(v) else float(v) for v in pts],
            "keypoints_3d_status": [STATUSES[s] for s in result.status[i]]}


def _bbox_areas(entries: Sequence[dict]) -> np.ndarray | None:
    areas = []
    for e in entries:
        box = e.get("bbox")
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


def lift_entries(entries: Sequence[dict], depth_mm: np.ndarray, intr: Intrinsics, model: KeypointModel,
                 config: LiftConfig = LiftConfig(), pixels: ValidPixels | None = None,
                 where: str = "predictions", prior: PriorFn | None = None, visibility: bool = False) -> list[dict]:
    """Entries of one image and one model, each a copy with the 3D fields added.

    `prior`: a shape source judging the readings (`lifting.PriorFn`, e.g. the learned lifter's
    `lifter.results.depth_prior`); `visibility`: the keypoints' third values are COCO visibility
    (0 none, 1 covered, 2 visible; ground truth), so covered joints are occluded, never read.
    """
    if not entries:
        return []
    kps = np.stack([_keypoints(e, where) for e in entries])
    if kps.shape[1] != model.n_keypoints:
        raise UserError(f"{where}: entries have {kps.shape[1]} keypoints but model {model.name} has "
                        f"{model.n_keypoints}")
    result = _lift(kps, depth_mm, intr, model, config, _bbox_areas(entries), pixels, prior, visibility)
    return [{**e, **result_fields(result, i)} for i, e in enumerate(entries)]


def lift_annotations(annotations: Sequence[Annotation], depth_mm: np.ndarray, intr: Intrinsics,
                     config: LiftConfig = LiftConfig(), prior: PriorFn | None = None,
                     visibility: bool = False) -> list[Annotation]:
    """Copies of one image's annotations with `extra['keypoints_3d']` ((K, 3) mm lists, None unknown) and
    `extra['keypoints_3d_status']`; instances of several models are lifted model by model (`prior` and
    `visibility` as in `lift_entries`)."""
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
            fields = result_fields(result, j)
            flat = fields["keypoints_3d"]
            extra = {**annotations[i].extra, "keypoints_3d": [flat[3 * k:3 * k + 3] for k in range(km.n_keypoints)],
                     "keypoints_3d_status": fields["keypoints_3d_status"]}
            out[i] = replace(annotations[i], extra=extra)
    return out


def is_predict_record(data: Any) -> bool:
    """Whether a loaded JSON value is one `pifhands predict` record (an object holding `annotations`)."""
    return isinstance(data, dict) and isinstance(data.get("annotations"), list)


def record_entries(record: dict) -> list[dict]:
    """A `pifhands predict` record's annotations as result entries: each keeps its own `file_name`, else
    takes the record's (its `file_name`, else the name of its `image`)."""
    name = record.get("file_name") or Path(str(record.get("image", ""))).name
    return [{**e, "file_name": e.get("file_name") or name} for e in record["annotations"]]


def lift_predictions(data: Any, depth: str | Path, intr: Intrinsics, config: LiftConfig = LiftConfig(),
                     model: str | None = None, where: str = "predictions", prior: PriorFn | None = None,
                     visibility: bool = False) -> Any:
    """A predictions list (or one `pifhands predict` record) with the 3D fields added to every entry
    (`prior` and `visibility` as in `lift_entries`).

    Each depth map is read once, and its size checked against the record's image where the record
    states one; any problem raises a UserError before anything is returned.
    """
    depth = Path(depth)
    if is_predict_record(data):
        record = data
        entries = record_entries(record)
        lifted = lift_predictions(entries, depth, intr, config, model or record.get("model"), where, prior,
                                  visibility)
        for e, orig in zip(lifted, record["annotations"]):
            if "file_name" not in orig:
                e.pop("file_name", None)
        size = (record.get("width"), record.get("height"))
        if all(isinstance(v, int) for v in size) and record["annotations"]:
            read_depth(depth_file_for(entries[0], depth), intr.depth_scale_mm, size=size)
        return {**record, "annotations": lifted}
    if not isinstance(data, list):
        raise UserError(f"{where}: expected a JSON list of results (or a pifhands predict record), "
                        f"got {type(data).__name__}")
    groups: dict[tuple[Path, str], list[int]] = {}
    models: dict[str, KeypointModel] = {}
    for i, e in enumerate(data):
        if not isinstance(e, dict):
            raise UserError(f"{where}: entry {i} is {type(e).__name__}, not a JSON object")
        km = model_for(e, model, len(_keypoints(e, f"{where}: entry {i}").reshape(-1)), where)
        models[km.name] = km
        groups.setdefault((depth_file_for(e, depth), km.name), []).append(i)
    out: list[Any] = list(data)
    maps: dict[Path, tuple[np.ndarray, ValidPixels]] = {}
    for (path, name), idx in groups.items():
        if path not in maps:
            d = read_depth(path, intr.depth_scale_mm)
            maps[path] = (d, ValidPixels(d))
        d, pixels = maps[path]
        for i, e in zip(idx, lift_entries([data[i] for i in idx], d, intr, models[name], config, pixels, where,
                                          prior, visibility)):
            out[i] = e
    return out


def status_counts(data: Any) -> Counter:
    """How many keypoints got each status in lifted predictions."""
    entries = data["annotations"] if isinstance(data, dict) else data
    return Counter(s for e in entries for s in e.get("keypoints_3d_status", []))


def lift_file(predictions: str | Path, depth: str | Path, intr: Intrinsics, out: str | Path,
              config: LiftConfig = LiftConfig(), model: str | None = None, prior: PriorFn | None = None,
              visibility: bool = False) -> Counter:
    """Read a predictions file, lift it, write the result atomically to `out` (never over the input)."""
    predictions, out = Path(predictions), Path(out)
    if out.resolve() == predictions.resolve():
        raise UserError(f"the output {out} is the predictions file itself; write the lifted results elsewhere")
    data = read_json(predictions, "predictions file")
    lifted = lift_predictions(data, depth, intr, config, model, str(predictions), prior, visibility)
    try:
        write_json_atomic(out, lifted)
    except OSError as e:
        raise UserError(f"cannot write {out}: {e}") from None
    return status_counts(lifted)
