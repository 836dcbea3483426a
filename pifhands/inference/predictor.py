"""Prediction from code: `Predictor` turns images (arrays or files) into `Annotation` lists.

Example::

    >>> from pifhands.inference.predictor import Predictor
    >>> predictor = Predictor("outputs/run/last.pt", long_edge=321)       # doctest: +SKIP
    >>> annotations = predictor.predict_image(rgb_uint8_array)          # doctest: +SKIP

Images are resized (by `long_edge`, else by `scale`, else by the training recipe's resolution),
padded at the bottom/right to k * stride + 1 pixels, run through the network in batches, decoded
with the greedy decoder and mapped back to the original pixel grid (pixel centres at integers).
The same code path serves `pifhands predict`, in-process evaluation and the benchmarks, so saved
predictions and in-process figures agree.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

import cv2
import numpy as np
import torch

from pifhands._util.atomic import write_bytes_atomic, write_text_atomic
from pifhands.annotations.sample import Annotation, Sample
from pifhands._util.image_io import PAD_VALUE
from pifhands._util.image_io import ImageReadError, read_image

MIN_SIDE = 33


@dataclass
class Prediction:
    """Result for one image: its annotations, or the reason it was skipped."""

    source: str
    annotations: list[Annotation] = field(default_factory=list)
    width: int = 0
    height: int = 0
    error: str | None = None
    network_seconds: float = 0.0
    decoder_seconds: float = 0.0


def _decoder_config(config: Any, overrides: dict[str, Any] | None):
    from pifhands.decoder.greedy import DecoderConfig

    base = config if isinstance(config, DecoderConfig) else DecoderConfig(**dict(config or {}))
    return base.updated(**(overrides or {}))


class Predictor:
    """Load a checkpoint (or take a network) and predict annotations for images.

    Args:
        checkpoint: path of a pifhands checkpoint, or a `PoseNetwork` (any module with `fields`,
            `keypoint_model` and `stride`).
        decoder: a `DecoderConfig` or a dict of its fields; None: the recipe's `decoder.default`.
        long_edge: resize so that the longer side has this many pixels (wins over `scale`).
        scale: resize factor; None: the recipe's training resolution (`augment.base_scale`).
        batch_size: images per forward pass.
        device: torch device string.
        use_ema: use the EMA weights when the checkpoint has them.
        **thresholds: decoder overrides, e.g. seed_threshold=0.05.
    """

    def __init__(self, checkpoint: Any, decoder: Any = None, long_edge: int | None = None,
                 scale: float | None = None, batch_size: int = 1, device: str = "cpu", use_ema: bool = True,
                 **thresholds: Any) -> None:
        from pifhands.network.checkpoint import load_network, read_checkpoint

        recipe: dict[str, Any] = {}
        if isinstance(checkpoint, torch.nn.Module):  # a PoseNetwork (or anything with .fields)
            self.net = checkpoint
        else:
            data = read_checkpoint(checkpoint)
            recipe = dict(data["meta"].get("config") or {})
            self.net = load_network(data, use_ema=use_ema)
        self.device = torch.device(device)
        self.net.to(self.device).eval()
        self.model = self.net.keypoint_model
        if decoder is None:
            decoder = (recipe.get("decoder") or {}).get("default", {})
        self.decoder_config = _decoder_config(decoder, thresholds)
        self.long_edge = long_edge
        self.scale = scale if scale is not None else float((recipe.get("augment") or {}).get("base_scale", 1.0))
        self.batch_size = max(1, int(batch_size))

    # ---- core ----------------------------------------------------------
    def _resize(self, image: np.ndarray) -> tuple[np.ndarray, float, float]:
        h, w = image.shape[:2]
        f = self.long_edge / max(h, w) if self.long_edge else self.scale
        rw, rh = max(1, round(w * f)), max(1, round(h * f))
        if (rw, rh) != (w, h):
            interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
            image = cv2.resize(image, (rw, rh), interpolation=interp)
        return image, rw / w, rh / h

    def predict_arrays(self, images: Sequence[np.ndarray]) -> list[Prediction]:
        """Annotations for RGB uint8 arrays (H, W, 3), in each image's own pixel coordinates."""
        out: list[Prediction] = []
        for start in range(0, len(images), self.batch_size):
            out.extend(self._predict_batch(images[start:start + self.batch_size]))
        return out

    def _predict_batch(self, images: Sequence[np.ndarray]) -> list[Prediction]:
        from pifhands.decoder.greedy import decode

        stride = self.net.stride
        resized = [self._resize(np.asarray(im)) for im in images]
        hmax = max(MIN_SIDE, max(r[0].shape[0] for r in resized))
        wmax = max(MIN_SIDE, max(r[0].shape[1] for r in resized))
        hp, wp = -(-(hmax - 1) // stride) * stride + 1, -(-(wmax - 1) // stride) * stride + 1
        batch = np.empty((len(images), hp, wp, 3), dtype=np.uint8)
        batch[:] = PAD_VALUE
        for i, (im, _, _) in enumerate(resized):
            batch[i, : im.shape[0], : im.shape[1]] = im
        t0 = time.perf_counter()
        with torch.no_grad():
            x = torch.from_numpy(batch).to(self.device).permute(0, 3, 1, 2).float().div_(255.0)
            fields = self.net.fields(x)
            cifs = fields["cif"].cpu().numpy()
            cafs = fields["caf"].cpu().numpy()
        t_net = (time.perf_counter() - t0) / len(images)
        results = []
        for i, (im, fx, fy) in enumerate(resized):
            t1 = time.perf_counter()
            cif = cifs[i][:, :, : -(-im.shape[0] // stride), : -(-im.shape[1] // stride)]
            caf = cafs[i][:, :, : cif.shape[2], : cif.shape[3]]
            if float(cif[:, 0].max(initial=0.0)) < max(self.decoder_config.cif_threshold, 1e-6):
                anns = []  # nothing votes: skip the decoder
            else:
                anns = decode(np.ascontiguousarray(cif), np.ascontiguousarray(caf), self.model,
                              self.decoder_config, stride=stride)
            for a in anns:
                kp = a.keypoints
                kp[:, 0] = (kp[:, 0] + 0.5) / fx - 0.5
                kp[:, 1] = (kp[:, 1] + 0.5) / fy - 0.5
                a.bbox = None
                a.area = None
            h, w = images[i].shape[:2]
            results.append(Prediction("", anns, w, h, None, t_net, time.perf_counter() - t1))
        return results

    def predict_image(self, image: np.ndarray) -> list[Annotation]:
        return self.predict_arrays([image])[0].annotations

    def predict_paths(self, paths: Iterable[str | Path]) -> Iterator[Prediction]:
        """Read and predict files in batches; unreadable files come back with `error` set."""
        pending: list[tuple[str, np.ndarray]] = []
        for path in paths:
            try:
                pending.append((str(path), read_image(path)))
            except ImageReadError as exc:
                yield Prediction(str(path), error=str(exc))
                continue
            if len(pending) >= self.batch_size:
                yield from self._flush(pending)
                pending = []
        if pending:
            yield from self._flush(pending)

    def _flush(self, pending: list[tuple[str, np.ndarray]]) -> Iterator[Prediction]:
        try:
            preds = self.predict_arrays([im for _, im in pending])
        except Exception as exc:  # a failure of one batch must not stop the others
            if len(pending) == 1:
                yield Prediction(pending[0][0], error=f"prediction failed: {type(exc).__name__}: {exc}")
                return
            for item in pending:
                yield from self._flush([item])
            return
        for (path, _), pred in zip(pending, preds):
            pred.source = path
            yield pred


# ---- results files ------------------------------------------------------

def image_id_of(path: str | Path) -> int | None:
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
    write_text_atomic(path, text)


def atomic_write_image(path: str | Path, rgb: np.ndarray) -> None:
    """Encode an RGB image by the file's suffix and write it atomically."""
    path = Path(path)
    ok, buf = cv2.imencode(path.suffix or ".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OSError(f"cannot encode {path}")
    write_bytes_atomic(path, buf.tobytes())


# ---- evaluation of a checkpoint -------------------------------------------

def _ap_by_hand_size(stats: Mapping[str, Any]) -> dict[str, float]:
    """The size bins of `evaluate_oks` under the names the reports use (-1: no ground truth there)."""
    return {"all": stats.get("AP", 0.0), "<32px": stats.get("AP_small", -1.0), ">=32px": stats.get("AP_large", -1.0)}


def evaluate_predictor(predictor: Predictor, samples_iter: Iterable[tuple[np.ndarray, Sample]],
                       max_images: int | None = None) -> dict[str, Any]:
    """OKS AP/AR (all, per size, per part) of a predictor over (image, Sample) pairs, with timings."""
    from pifhands.evaluation.coco import evaluate_oks

    samples: list[Sample] = []
    predictions: dict[int, list[Annotation]] = {}
    t_net = t_dec = 0.0
    for i, (image, sample) in enumerate(samples_iter):
        if max_images is not None and i >= max_images:
            break
        pred = predictor.predict_arrays([image])[0]
        samples.append(sample)
        predictions[sample.image_id] = pred.annotations
        t_net += pred.network_seconds
        t_dec += pred.decoder_seconds
    model = predictor.model
    stats: dict[str, Any] = dict(evaluate_oks(samples, predictions, model))
    parts = {}
    for part, idx in model.parts.items():
        try:
            parts[part] = evaluate_oks(samples, predictions, model, keypoints=list(idx))["AP"]
        except ValueError:
            continue
    stats["AP_by_part"] = parts
    stats["AP_by_hand_size"] = _ap_by_hand_size(stats)
    # beside COCO's rule: only the visible joints scored (occluded ones are in no image)
    try:
        vis = evaluate_oks(samples, predictions, model, visible_only=True)
        stats["visible_joints"] = {"AP": vis["AP"], "AR": vis["AR"], "AP50": vis.get("AP50", 0.0),
                                   "AP_by_hand_size": _ap_by_hand_size(vis)}
    except ValueError:  # no visible joint in the whole ground truth
        stats["visible_joints"] = None
    n = max(1, len(samples))
    stats["n_images"] = len(samples)
    stats["network_seconds_per_image"] = t_net / n
    stats["decoder_seconds_per_image"] = t_dec / n
    stats["decoder"] = predictor.decoder_config.to_dict()
    return stats


def evaluate_checkpoint(checkpoint_path: str | Path, samples_iter: Iterable[tuple[np.ndarray, Sample]],
                        decoder_config: Any = None, long_edge: int | None = None, scale: float | None = None,
                        device: str = "cpu", max_images: int | None = None, **thresholds: Any) -> dict[str, Any]:
    """Evaluate a checkpoint on (RGB uint8 image, Sample) pairs.

    Returns AP, AP50, AP75, AR, ... (see `pifhands.evaluation.coco.evaluate_oks`), `AP_by_part`,
    `AP_by_hand_size`, `network_seconds_per_image` and `decoder_seconds_per_image`.
    """
    predictor = Predictor(checkpoint_path, decoder=decoder_config, long_edge=long_edge, scale=scale,
                          device=device, **thresholds)
    stats = evaluate_predictor(predictor, samples_iter, max_images)
    stats["checkpoint"] = str(checkpoint_path)
    return stats


def write_results(path: str | Path, records: Sequence[dict[str, Any]]) -> None:
    atomic_write_text(path, json.dumps(records))
