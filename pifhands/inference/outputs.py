"""What `pifhands predict` writes per image (a JSON record: COCO results plus names; an overlay), and
the check of a detection read back from such files (`detection_annotations`)."""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from pifhands._util.atomic import write_bytes_atomic, write_text_atomic
from pifhands.annotations.sample import Annotation
from pifhands.errors import UserError
from pifhands.inference.predictor import Prediction
from pifhands.skeletons import get_model

LOG = logging.getLogger(__name__)


def image_id_of(path: str | Path) -> int | None:
    """The image id a file name states (its stem, when all digits), else None."""
    stem = Path(path).stem
    return int(stem) if stem.isdigit() else None


def prediction_record(pred: Prediction, model_name: str, keypoint_names: Sequence[str]) -> dict[str, Any]:
    """One image's results: COCO-results detections plus the keypoint names and the model name."""
    image_id = image_id_of(pred.source)
    detections = []
    for a in pred.annotations:
        d = a.to_coco(image_id if image_id is not None else 0)
        detections.append({"image_id": d["image_id"], "category_id": 1, "keypoints": d["keypoints"],
                           "score": d["score"], "bbox": d["bbox"]})
    return {"image": str(pred.source), "file_name": Path(pred.source).name, "image_id": image_id,
            "width": pred.width, "height": pred.height, "model": model_name,
            "keypoint_names": list(keypoint_names), "annotations": detections}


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


def detection_annotations(entry: Any, model: str, n_keypoints: int | None = None, source: str = "") -> list[Annotation]:
    """The annotation of one COCO-results detection read back (a list of one, or empty when it is
    unusable); what `eval --predictions` scores.

    Keypoints with NaN/inf values become (0, 0, 0): a miss, never a match. A detection without
    any finite keypoint, or with a score that is not a finite number, is dropped (logged). A
    wrong number of keypoint values, or values that are not numbers, raise a UserError naming
    `source`.
    """
    where = f"{source}: " if source else ""
    n_keypoints = get_model(model).n_keypoints if n_keypoints is None else n_keypoints
    raw = entry.get("keypoints") if isinstance(entry, dict) else None
    if not isinstance(raw, (list, tuple)) or len(raw) != 3 * n_keypoints:
        got = f"{len(raw)} values" if isinstance(raw, (list, tuple)) else type(raw).__name__
        raise UserError(f"{where}a detection's keypoints must be {3 * n_keypoints} numbers (x, y, score for each "
                        f"of the {n_keypoints} keypoints of {model}), got {got}")
    try:
        kps = np.array([np.nan if v is None else float(v) for v in raw], dtype=np.float64).reshape(-1, 3)
        score = float(entry.get("score", 1.0))
    except (TypeError, ValueError):
        raise UserError(f"{where}a detection holds a value that is not a number: {str(entry)[:80]}") from None
    bad = ~np.isfinite(kps).all(axis=1)
    if bad.all() or not np.isfinite(score):
        LOG.warning("%sa detection of image %s dropped: %s", where, entry.get("image_id"),
                    "no finite keypoint" if bad.all() else f"score {score}")
        return []
    if bad.any():
        LOG.warning("%s%d non-finite keypoints of a detection of image %s count as misses", where, int(bad.sum()),
                    entry.get("image_id"))
        kps[bad] = 0.0
    return [Annotation(model, kps, score=score)]
