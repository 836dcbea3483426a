"""The prediction record: what every command writes and reads for one detection and one image.

One module writes and reads it: `pifhands predict` (`inference.outputs`), `predict VIDEO`
(`video.run`), `lift` (`depth.results`), the learned lifter (`lifter.results`), `ring-size` and
`eval --predictions` all go through `DetectionRecord` and `ImageRecord`.

A detection, as JSON (optional fields are left out when they are unset)::

    {"image_id": 3, "category_id": 1, "keypoints": [x, y, score, ...], "score": 0.71,
     "bbox": [x, y, w, h],
     "model": "hand",                                # else the image record's model
     "file_name": "a.jpg",                           # COCO results lists: the detection's image
     "track_id": 7, "hands": {"left_hand": 2},       # video: the instance's and its hands' track ids
     "pifhands_extra": {"scales": [...], "hand_zoom": true},   # what the decoder (per-joint scales)
                                                     # and the hand zoom stage (its flag) add
     "keypoints_3d": [x, y, z, ...],                 # mm, null where unknown
     "keypoints_3d_frame": "camera_mm",              # or "root_relative_mm"
     "keypoints_3d_status": ["measured", ...],       # depth lifting: one status per keypoint
     "keypoints_3d_source": "depth",                 # or "lifter"
     "keypoints_3d_hand_length_mm": 185.0}           # the lifter's assumed hand length

An image::

    {"image": "/data/a.jpg", "file_name": "a.jpg", "image_id": 12, "width": 640, "height": 480,
     "model": "hand", "keypoint_names": [...], "annotations": [detection, ...]}

video frames add `frame` and `timestamp` (and `error` where the prediction failed).

3D frames (`FRAMES`): `camera_mm` is the camera frame in millimetres (depth lifting: `pifhands
lift`, `predict --depth`); `root_relative_mm` is each hand relative to its own root, the palm
centre (the learned lifter: `predict --lifter`), which no stage may take for camera coordinates.
Files written before the frame was named keep loading (`frame_of`): `keypoints_3d_source:
"lifter"`, a hand length or the lifter's old `"palm-centred"` name mean root-relative; depth
lifting's per-keypoint statuses mean camera mm; 3D points with neither are taken for camera mm
with a warning (every writer but the lifter wrote camera mm).

Files (`read_prediction_file`): one image record (`predict`), a JSON list of image records, a
JSON list of detections (COCO results: each names its image by `file_name` or `image_id`), or
JSON lines of image records (`predict VIDEO`). A folder is its `*.json` and `*.jsonl` files,
searched recursively (`read_prediction_files`).

Images are matched to predictions by one rule (`image_key`, `match_images`): the stem of the
image's file name; a detection without a file name goes by its `image_id`, the number an image's
stem spells.
"""
from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from pifhands._util.atomic import json_ready
from pifhands.annotations.sample import Annotation
from pifhands.errors import UserError

LOG = logging.getLogger(__name__)

#: 3D points in the camera frame, millimetres (depth lifting)
CAMERA_MM = "camera_mm"
#: 3D points per hand relative to its root (the palm centre), millimetres (the learned lifter)
ROOT_RELATIVE_MM = "root_relative_mm"
FRAMES = (CAMERA_MM, ROOT_RELATIVE_MM)
#: frame names older files hold
_OLD_FRAMES = {"palm-centred": ROOT_RELATIVE_MM, "palm-centered": ROOT_RELATIVE_MM, "camera": CAMERA_MM}
#: the keys of `Annotation.extra` that are the record's 3D fields, not extras
_EXTRA_3D = ("keypoints_3d", "keypoints_3d_status", "keypoints_3d_frame", "keypoints_3d_source",
             "keypoints_3d_hand_length_mm")
#: the detection keys this module reads; any other key is kept as it is (`DetectionRecord.other`)
_DETECTION_KEYS = ("image_id", "category_id", "keypoints", "score", "bbox", "model", "pifhands_model", "file_name",
                   "track_id", "hands", "pifhands_extra") + _EXTRA_3D
_IMAGE_KEYS = ("image", "file_name", "image_id", "width", "height", "model", "keypoint_names", "frame", "timestamp",
               "error", "annotations", "instances")
#: layouts of a predictions file
LAYOUTS = ("record", "records", "results", "lines")
NOT_AN_ENTRY = "not a COCO results entry (needs image_id, keypoints, score)"


def image_id_of(path: str | Path) -> int | None:
    """The image id a file name states (its stem, when all digits), else None."""
    stem = Path(str(path)).stem
    return int(stem) if stem.isdigit() else None


def image_key(name: str | Path) -> str:
    """The key that matches an image to its predictions, its depth map and its ground truth: the
    stem of its file name (folders and suffix left out)."""
    return Path(str(name)).stem


def _numbers(raw: Any, where: str, what: str) -> np.ndarray:
    try:
        return np.array([np.nan if v is None else float(v) for v in raw], dtype=np.float64)
    except (TypeError, ValueError):
        raise UserError(f"{where}a detection's {what} hold a value that is not a number: {str(raw)[:80]}") from None


def _json_numbers(values: np.ndarray) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, dtype=np.float64).reshape(-1)]


def _category(value: Any, where: str) -> int:
    try:
        return 1 if value is None else int(value)
    except (TypeError, ValueError):
        raise UserError(f"{where}a detection's category_id is not a number: {value!r}") from None


def frame_of(entry: Mapping[str, Any], where: str = "") -> tuple[str | None, bool]:
    """The frame of a detection entry's `keypoints_3d` and whether it was guessed (module doc); (None, False)
    without 3D points. An unknown frame name raises a UserError."""
    if entry.get("keypoints_3d") is None:
        return None, False
    named = entry.get("keypoints_3d_frame")
    if named is not None:
        if named in FRAMES:
            return named, False
        if named in _OLD_FRAMES:
            return _OLD_FRAMES[named], False
        raise UserError(f"{where}keypoints_3d_frame {named!r} is none of {', '.join(FRAMES)}")
    if entry.get("keypoints_3d_source") == "lifter" or entry.get("keypoints_3d_hand_length_mm") is not None:
        return ROOT_RELATIVE_MM, False
    if isinstance(entry.get("keypoints_3d_status"), list):
        return CAMERA_MM, False  # depth lifting's statuses: it writes the camera frame
    return CAMERA_MM, True


@dataclass
class DetectionRecord:
    """One detection: 2D keypoints (K, 3) x, y, score; its score, model and image; the decoder's and the
    zoom stage's extras; video track ids; 3D points with their frame (see the module doc)."""

    keypoints: np.ndarray
    score: float = 1.0
    model: str | None = None
    image_id: int | None = None
    file_name: str | None = None
    category_id: int = 1
    bbox: list[float] | None = None
    track_id: int | None = None
    hands: dict[str, int] | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    keypoints_3d: np.ndarray | None = None
    keypoints_3d_frame: str | None = None
    keypoints_3d_status: list[str] | None = None
    keypoints_3d_source: str | None = None
    hand_length_mm: float | None = None
    #: the frame was not named in the file and taken for camera mm (`frame_of`)
    frame_guessed: bool = False
    #: keys this module does not read, kept as they are
    other: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.keypoints = np.asarray(self.keypoints, dtype=np.float64).reshape(-1, 3)
        if self.keypoints_3d is not None:
            self.keypoints_3d = np.asarray(self.keypoints_3d, dtype=np.float64).reshape(-1, 3)
            if self.keypoints_3d_frame not in FRAMES:
                raise ValueError(f"3D points need their frame, one of {FRAMES}, not {self.keypoints_3d_frame!r}")

    @property
    def n_keypoints(self) -> int:
        return len(self.keypoints)

    def camera_points(self) -> np.ndarray | None:
        """(K, 3) camera-frame mm (NaN unknown) when the 3D points are in the camera frame, else None."""
        return self.keypoints_3d if self.keypoints_3d is not None and self.keypoints_3d_frame == CAMERA_MM else None

    def with_3d(self, points: np.ndarray, frame: str, source: str, status: Sequence[str] | None = None,
                hand_length_mm: float | None = None, decimals: int | None = 2) -> "DetectionRecord":
        """A copy with these 3D points (K, 3), their frame and where they come from."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if decimals is not None:
            pts = np.round(pts, decimals)
        return replace(self, keypoints_3d=pts, keypoints_3d_frame=frame, keypoints_3d_source=source,
                       keypoints_3d_status=None if status is None else list(status), hand_length_mm=hand_length_mm,
                       frame_guessed=False)

    # ---- JSON ---------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = dict(self.other)
        if self.image_id is not None:
            out["image_id"] = int(self.image_id)
        if self.file_name is not None:
            out["file_name"] = self.file_name
        out["category_id"] = int(self.category_id)
        out["keypoints"] = _json_numbers(self.keypoints)
        out["score"] = float(self.score) if math.isfinite(self.score) else None
        if self.bbox is not None:
            out["bbox"] = [float(v) for v in self.bbox]
        if self.model is not None:
            out["model"] = self.model
        if self.track_id is not None:
            out["track_id"] = int(self.track_id)
        if self.hands is not None:
            out["hands"] = {str(k): int(v) for k, v in self.hands.items()}
        if self.extra:
            out["pifhands_extra"] = json_ready(self.extra)
        if self.keypoints_3d is not None:
            out["keypoints_3d"] = _json_numbers(self.keypoints_3d)
            out["keypoints_3d_frame"] = self.keypoints_3d_frame
            if self.keypoints_3d_status is not None:
                out["keypoints_3d_status"] = list(self.keypoints_3d_status)
            if self.keypoints_3d_source is not None:
                out["keypoints_3d_source"] = self.keypoints_3d_source
            if self.hand_length_mm is not None:
                out["keypoints_3d_hand_length_mm"] = float(self.hand_length_mm)
        return out

    @classmethod
    def from_json(cls, data: Any, where: str = "") -> "DetectionRecord":
        """A detection read from a file; `where` (the file) starts every error message. Keypoints must be
        x, y, score triples of numbers (null: not found); 3D points keep only a frame `frame_of` can tell."""
        where = f"{where}: " if where and not where.endswith(": ") else where
        if not isinstance(data, dict) or not isinstance(data.get("keypoints"), (list, tuple)):
            raise UserError(f"{where}{NOT_AN_ENTRY}: {str(data)[:80]}")
        raw = data["keypoints"]
        if not raw or len(raw) % 3:
            raise UserError(f"{where}a detection's keypoints must be x, y, score triples, got {len(raw)} values")
        kps = _numbers(raw, where, "keypoints").reshape(-1, 3)
        try:
            score = 1.0 if "score" not in data else (math.nan if data["score"] is None else float(data["score"]))
        except (TypeError, ValueError):
            raise UserError(f"{where}a detection's score is not a number: {data.get('score')!r}") from None
        pts, frame, guessed, status = None, None, False, data.get("keypoints_3d_status")
        if data.get("keypoints_3d") is not None:
            raw3 = data["keypoints_3d"]
            if not isinstance(raw3, (list, tuple)) or len(raw3) != kps.size:
                raise UserError(f"{where}a detection's keypoints_3d must be {kps.size} values (x, y, z per keypoint)")
            pts = _numbers(raw3, where, "keypoints_3d").reshape(-1, 3)
            frame, guessed = frame_of(data, where)
        if status is not None and (not isinstance(status, list) or len(status) != len(kps)):
            raise UserError(f"{where}a detection's keypoints_3d_status must be {len(kps)} statuses")
        image_id = data.get("image_id")
        if image_id is not None:
            try:
                image_id = int(image_id)
            except (TypeError, ValueError):
                raise UserError(f"{where}a detection's image_id is not a number: {image_id!r}") from None
        extra = data.get("pifhands_extra")
        length = data.get("keypoints_3d_hand_length_mm")
        return cls(keypoints=kps, score=score, model=data.get("model") or data.get("pifhands_model"),
                   image_id=image_id, file_name=None if data.get("file_name") is None else str(data["file_name"]),
                   category_id=_category(data.get("category_id"), where), bbox=data.get("bbox"),
                   track_id=data.get("track_id"), hands=data.get("hands"),
                   extra=dict(extra) if isinstance(extra, dict) else {},
                   keypoints_3d=pts, keypoints_3d_frame=frame, keypoints_3d_status=status if pts is not None else None,
                   keypoints_3d_source=data.get("keypoints_3d_source") if pts is not None else None,
                   hand_length_mm=None if pts is None or length is None else float(length),
                   frame_guessed=guessed,
                   other={k: v for k, v in data.items() if k not in _DETECTION_KEYS})

    # ---- Annotations --------------------------------------------------------------------------
    @classmethod
    def from_annotation(cls, a: Annotation, image_id: int | None = None, decimals: int = 3,
                        track_id: int | None = None, hands: Mapping[str, int] | None = None) -> "DetectionRecord":
        """The record of a predicted instance: keypoints rounded to `decimals` px, non-finite ones (0, 0, 0)
        (a miss), the box of the found keypoints, `extra` kept whole; 3D points that `extra` holds
        (`depth.results.lift_annotations`) become the record's, in the frame `extra` names (camera mm where
        it names none: depth lifting's)."""
        kps = np.asarray(a.keypoints, dtype=np.float64).copy()
        kps[~np.isfinite(kps).all(axis=1)] = 0.0
        seen = kps[:, 2] > 0
        if seen.any():
            lo, hi = kps[seen, :2].min(axis=0), kps[seen, :2].max(axis=0)
            bbox = [round(float(v), decimals) for v in (lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1])]
        else:
            bbox = [0.0, 0.0, 0.0, 0.0]
        score = float(a.score) if math.isfinite(float(a.score)) else 0.0
        extra = {k: v for k, v in a.extra.items() if k not in _EXTRA_3D}
        rec = cls(keypoints=np.round(kps, decimals), score=score, model=a.model, image_id=image_id, bbox=bbox,
                  track_id=track_id, hands=None if hands is None else dict(hands), extra=json_ready(extra))
        if a.extra.get("keypoints_3d") is not None:
            pts = np.array([[np.nan if v is None else v for v in p] for p in a.extra["keypoints_3d"]], np.float64)
            length = a.extra.get("keypoints_3d_hand_length_mm")
            rec = rec.with_3d(pts, a.extra.get("keypoints_3d_frame") or CAMERA_MM,
                              a.extra.get("keypoints_3d_source") or "depth", a.extra.get("keypoints_3d_status"),
                              None if length is None else float(length), decimals=None)
        return rec

    def to_annotations(self, model: str, n_keypoints: int, where: str = "") -> list[Annotation]:
        """The annotation of this detection (a list of one, or empty when it is unusable); what `eval
        --predictions` scores.

        Keypoints with NaN/inf values become (0, 0, 0): a miss, never a match. A detection without
        any finite keypoint, or whose score is not a finite number, is dropped (logged). A wrong
        number of keypoints raises a UserError naming `where`. 3D points come along (in `extra`)
        only when they are in the camera frame.
        """
        where = f"{where}: " if where else ""
        if self.n_keypoints != n_keypoints:
            raise UserError(f"{where}a detection's keypoints must be {3 * n_keypoints} numbers (x, y, score for "
                            f"each of the {n_keypoints} keypoints of {model}), got {3 * self.n_keypoints} values")
        kps = self.keypoints.copy()
        bad = ~np.isfinite(kps).all(axis=1)
        if bad.all() or not math.isfinite(self.score):
            LOG.warning("%sa detection of image %s dropped: %s", where, self.image_id,
                        "no finite keypoint" if bad.all() else f"score {self.score}")
            return []
        if bad.any():
            LOG.warning("%s%d non-finite keypoints of a detection of image %s count as misses", where,
                        int(bad.sum()), self.image_id)
            kps[bad] = 0.0
        extra = dict(self.extra)
        camera = self.camera_points()
        if camera is not None:
            extra["keypoints_3d"] = [[None if not math.isfinite(v) else float(v) for v in p] for p in camera]
            extra["keypoints_3d_status"] = self.keypoints_3d_status
            extra["keypoints_3d_frame"] = CAMERA_MM
        elif self.keypoints_3d is not None:
            LOG.info("%s3D points in frame %s are not camera-frame mm: left out", where, self.keypoints_3d_frame)
        return [Annotation(model, kps, score=float(self.score), extra=extra)]


@dataclass
class ImageRecord:
    """One image's (or video frame's) detections with what the writer knew of the image (module doc)."""

    detections: list[DetectionRecord] = field(default_factory=list)
    image: str | None = None
    file_name: str | None = None
    image_id: int | None = None
    width: int | None = None
    height: int | None = None
    model: str | None = None
    keypoint_names: list[str] | None = None
    frame: int | None = None
    timestamp: float | None = None
    error: str | None = None
    other: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str | None:
        """The image's file name (no folders): `file_name`, else the name of `image`."""
        if self.file_name:
            return Path(str(self.file_name)).name
        return Path(str(self.image)).name if self.image else None

    def image_of(self, det: DetectionRecord) -> tuple[str | None, int | None]:
        """The file name and image id of a detection: its own, else this record's."""
        name = Path(det.file_name).name if det.file_name else self.name
        return name, det.image_id if det.image_id is not None else self.image_id

    def resolved(self) -> list[DetectionRecord]:
        """The detections, each with its model and file name filled in from this record where it names none."""
        out = []
        for d in self.detections:
            name, _ = self.image_of(d)
            out.append(replace(d, model=d.model or self.model, file_name=d.file_name or name))
        return out

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key in ("image", "file_name", "image_id", "width", "height", "model", "keypoint_names", "frame",
                    "timestamp", "error"):
            value = getattr(self, key)
            if value is not None:
                out[key] = value
        out.update(self.other)
        out["annotations"] = [d.to_json() for d in self.detections]
        return out

    @classmethod
    def from_json(cls, data: Any, where: str = "") -> "ImageRecord":
        """An image record read from a file (`annotations`; `instances` in video lines written before)."""
        if not isinstance(data, dict):
            raise UserError(f"{where}: expected an image record (an object with 'annotations'), got "
                            f"{type(data).__name__}")
        dets = data.get("annotations", data.get("instances"))
        if not isinstance(dets, list):
            raise UserError(f"{where}: an image record needs 'annotations', a list of detections")
        image_id = data.get("image_id")
        try:
            image_id = None if image_id is None else int(image_id)
        except (TypeError, ValueError):
            raise UserError(f"{where}: the record's image_id is not a number: {image_id!r}") from None
        return cls(detections=[DetectionRecord.from_json(d, where) for d in dets],
                   image=None if data.get("image") is None else str(data["image"]),
                   file_name=None if data.get("file_name") is None else str(data["file_name"]),
                   image_id=image_id, width=data.get("width"), height=data.get("height"), model=data.get("model"),
                   keypoint_names=data.get("keypoint_names"), frame=data.get("frame"),
                   timestamp=data.get("timestamp"), error=data.get("error"),
                   other={k: v for k, v in data.items() if k not in _IMAGE_KEYS})

    @classmethod
    def from_annotations(cls, annotations: Sequence[Annotation], source: str | Path | None, width: int, height: int,
                         model: str, keypoint_names: Sequence[str], **fields: Any) -> "ImageRecord":
        """The record of one predicted image (`pifhands predict`): its id from its file name (0 in the detections
        where the name spells none, as COCO results need one)."""
        image_id = image_id_of(source) if source is not None else None
        dets = [DetectionRecord.from_annotation(a, image_id if image_id is not None else 0) for a in annotations]
        return cls(detections=dets, image=None if source is None else str(source),
                   file_name=None if source is None else Path(str(source)).name, image_id=image_id,
                   width=int(width), height=int(height), model=model, keypoint_names=list(keypoint_names), **fields)


@dataclass
class PredictionFile:
    """The records of one predictions file and its layout (`LAYOUTS`), to be written back the same way."""

    records: list[ImageRecord]
    layout: str = "record"
    path: Path | None = None

    def to_text(self) -> str:
        """The file's text in its layout (valid JSON: no NaN)."""
        if self.layout == "lines":
            return "".join(json.dumps(json_ready(r.to_json()), allow_nan=False) + "\n" for r in self.records)
        if self.layout == "results":
            data: Any = [d.to_json() for r in self.records for d in r.detections]
        elif self.layout == "records":
            data = [r.to_json() for r in self.records]
        else:
            if len(self.records) != 1:
                raise ValueError(f"a 'record' file holds one image record, not {len(self.records)}")
            data = self.records[0].to_json()
        return json.dumps(json_ready(data), allow_nan=False)

    def detections(self) -> Iterable[tuple[ImageRecord, DetectionRecord]]:
        for r in self.records:
            for d in r.detections:
                yield r, d


def parse_predictions(data: Any, where: str = "predictions") -> PredictionFile:
    """A loaded JSON value as a predictions file: an image record, a list of them, or a list of detections."""
    if isinstance(data, dict) and ("annotations" in data or "instances" in data):
        return PredictionFile([ImageRecord.from_json(data, where)], "record")
    if isinstance(data, list):
        if data and all(isinstance(e, dict) and ("annotations" in e or "instances" in e) for e in data):
            return PredictionFile([ImageRecord.from_json(e, where) for e in data], "records")
        return PredictionFile([ImageRecord(detections=[DetectionRecord.from_json(e, where) for e in data])], "results")
    raise UserError(f"{where}: expected a pifhands predict record or a JSON list of COCO results entries, "
                    f"got {type(data).__name__}")


def read_prediction_file(path: str | Path) -> PredictionFile:
    """One predictions file (`.jsonl`: one image record per line; else JSON, see `parse_predictions`)."""
    from pifhands._util.json_file import read_json

    path = Path(path)
    if path.suffix.lower() == ".jsonl":
        try:
            lines = path.read_text().splitlines()
        except OSError as exc:
            raise UserError(f"cannot read predictions {path}: {exc.strerror or exc}") from None
        records = []
        for i, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                value = json.loads(line)
            except json.JSONDecodeError as exc:
                raise UserError(f"{path} line {i} is not valid JSON: {exc.msg}") from None
            records.append(ImageRecord.from_json(value, f"{path} line {i}"))
        pf = PredictionFile(records, "lines", path)
    else:
        pf = parse_predictions(read_json(path, "predictions file"), str(path))
        pf.path = path
    guessed = sum(1 for _, d in pf.detections() if d.frame_guessed)
    if guessed:
        LOG.warning("%s: %d detections hold keypoints_3d without keypoints_3d_frame or depth statuses: taken for "
                    "camera-frame mm (write keypoints_3d_frame to say which frame they are in)", path, guessed)
    return pf


def prediction_paths(path: str | Path, exclude: Iterable[str | Path] = ()) -> list[Path]:
    """The predictions files a path names: itself, or a folder's `*.json` and `*.jsonl` files (recursively,
    sorted), leaving out those below the `exclude` folders. A UserError when there are none."""
    root = Path(path)
    if not root.exists():
        raise UserError(f"predictions {path} do not exist")
    if not root.is_dir():
        return [root]
    skip = [Path(e).resolve() for e in exclude]
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in (".json", ".jsonl") and p.is_file()
                   and not any(p.resolve().is_relative_to(s) for s in skip))
    if not files:
        raise UserError(f"no predictions files (*.json, *.jsonl) in the folder {path}")
    return files


def read_prediction_files(path: str | Path, exclude: Iterable[str | Path] = ()) -> list[PredictionFile]:
    """Every predictions file a path names (`prediction_paths`), read."""
    return [read_prediction_file(p) for p in prediction_paths(path, exclude)]


def match_images(images: Sequence[str | Path], files: Sequence[PredictionFile]) -> dict[Path, list[DetectionRecord]]:
    """Each image's detections (model and file name filled in, `ImageRecord.resolved`), by one rule: a
    detection belongs to the image whose stem (`image_key`) is its file name's; a detection that names no
    file belongs to the image whose stem spells its image_id. Two predicted names with one stem (a.jpg,
    a.png) go by the full name; where none is the image's, a UserError says which."""
    by_key: dict[str, dict[str, list[DetectionRecord]]] = {}
    by_id: dict[int, list[DetectionRecord]] = {}
    for pf in files:
        for r in pf.records:
            for d in r.resolved():
                if d.file_name:
                    name = Path(d.file_name).name
                    by_key.setdefault(image_key(name), {}).setdefault(name, []).append(d)
                elif d.image_id is not None:
                    by_id.setdefault(int(d.image_id), []).append(d)
    out: dict[Path, list[DetectionRecord]] = {}
    for image in images:
        p = Path(image)
        names = by_key.get(image_key(p.name), {})
        if len(names) > 1:
            if p.name not in names:
                raise UserError(f"predictions of {', '.join(sorted(names))} all match {p} by its stem; rename "
                                "the images so that their stems differ")
            out[p] = list(names[p.name])
        elif names:
            out[p] = list(next(iter(names.values())))
        else:
            image_id = image_id_of(p)
            out[p] = list(by_id.get(image_id, [])) if image_id is not None else []
    return out


def annotations_by_image(files: Sequence[PredictionFile], model: str, n_keypoints: int,
                         ids_by_key: Mapping[str, int] | None = None) -> dict[int, list[Annotation]]:
    """Predictions per image id, as `eval --predictions` scores them (`DetectionRecord.to_annotations`).

    A detection whose image name's key (`image_key`) is in `ids_by_key` (the ground truth's image
    names) belongs to that image whatever id it states (MPII, say, numbers images by order, not by
    name); the others go by their `image_id`. Images with a record but no detection are listed, empty.
    """
    ids_by_key = ids_by_key or {}
    out: dict[int, list[Annotation]] = {}
    for pf in files:
        where = str(pf.path) if pf.path is not None else "predictions"
        for r in pf.records:
            if r.name and image_key(r.name) in ids_by_key:
                out.setdefault(ids_by_key[image_key(r.name)], [])
            elif r.image_id is not None:
                out.setdefault(int(r.image_id), [])
            for d in r.detections:
                name, image_id = r.image_of(d)
                key = image_key(name) if name else None
                if key in ids_by_key:
                    image_id = ids_by_key[key]
                if image_id is None:
                    raise UserError(f"{where}: {NOT_AN_ENTRY}; a detection names neither a known image nor an "
                                    f"image_id")
                out.setdefault(int(image_id), []).extend(d.to_annotations(model, n_keypoints, where))
    return out


def read_annotations(path: str | Path, model: str, samples: Sequence[Any] = ()) -> dict[int, list[Annotation]]:
    """Saved predictions (a file or a folder, `read_prediction_files`) per image id of `samples` (the ground
    truth: their file names' keys, where unique, give the ids, `annotations_by_image`), as `model`'s
    annotations."""
    from pifhands.skeletons import get_model

    ids: dict[str, list[int]] = {}
    for s in samples:
        if getattr(s, "file_name", None):
            ids.setdefault(image_key(Path(s.file_name).name), []).append(int(s.image_id))
    return annotations_by_image(read_prediction_files(path), model, get_model(model).n_keypoints,
                                {k: v[0] for k, v in ids.items() if len(v) == 1})


def camera_points(entry: Mapping[str, Any], n_keypoints: int) -> np.ndarray | None:
    """An entry's (K, 3) `keypoints_3d` in camera-frame mm (NaN unknown), or None where it holds none or holds
    them in another frame (`frame_of`): no stage takes 3D points for camera mm unless their frame says so."""
    frame, guessed = frame_of(entry)
    raw = entry.get("keypoints_3d")
    if frame != CAMERA_MM or not isinstance(raw, (list, tuple)) or len(raw) != 3 * n_keypoints:
        return None
    if guessed:
        LOG.warning("keypoints_3d without keypoints_3d_frame or depth statuses: taken for camera-frame mm")
    return _numbers(raw, "", "keypoints_3d").reshape(n_keypoints, 3)
