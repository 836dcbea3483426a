"""What `pifhands predict` writes per image: a JSON record (COCO results plus names) and an overlay."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from pifhands._util.atomic import write_bytes_atomic, write_text_atomic
from pifhands.inference.predictor import Prediction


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
