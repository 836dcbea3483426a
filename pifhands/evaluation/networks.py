"""Evaluation of a network: predict (image, Sample) pairs with a `Predictor` and score them.

    >>> stats = evaluate_checkpoint("runs/hand/last.pt", pairs, long_edge=321)   # doctest: +SKIP
    >>> stats["AP"], stats["AP_by_part"]                                        # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.evaluation.coco import evaluate_oks, evaluate_oks_parts
from pifhands.inference.predictor import Predictor

__all__ = ["PredictedSet", "Predictor", "evaluate_checkpoint", "evaluate_predictor", "predict_pairs", "score_predicted"]


@dataclass
class PredictedSet:
    """The samples predicted, their predictions by image id, per-image factors and summed timings."""

    samples: list[Sample] = field(default_factory=list)
    predictions: dict[int, list[Annotation]] = field(default_factory=dict)
    sizes: dict[int, tuple[int, int]] = field(default_factory=dict)   # image id -> original (width, height)
    network_seconds: float = 0.0
    decoder_seconds: float = 0.0
    zoom_seconds: float = 0.0

    def per_image(self, seconds: float) -> float:
        return seconds / max(1, len(self.samples))


def predict_pairs(predictor: Predictor, pairs: Iterable[tuple[np.ndarray, Sample]], max_images: int | None = None,
                  progress: Callable[[Iterable], Iterable] | None = None) -> PredictedSet:
    """Predict each (RGB image, Sample) pair, one image at a time (at most `max_images`)."""
    out = PredictedSet()
    for i, (image, sample) in enumerate(pairs if progress is None else progress(pairs)):
        if max_images is not None and i >= max_images:
            break
        pred = predictor.predict_arrays([image])[0]
        out.samples.append(sample)
        out.predictions[sample.image_id] = pred.annotations
        out.sizes[sample.image_id] = (pred.width, pred.height)
        out.network_seconds += pred.network_seconds
        out.decoder_seconds += pred.decoder_seconds
        out.zoom_seconds += pred.zoom_seconds
    return out


def _ap_by_hand_size(stats: Mapping[str, Any]) -> dict[str, float]:
    """The size bins of `evaluate_oks` under the names the reports use (-1: no ground truth there)."""
    return {"all": stats.get("AP", 0.0), "<32px": stats.get("AP_small", -1.0), ">=32px": stats.get("AP_large", -1.0)}


def _visible_joints(samples: list[Sample], predictions: Mapping[int, list[Annotation]], model) -> dict | None:
    """Beside COCO's rule: only the visible joints scored (occluded ones are in no image)."""
    try:
        vis = evaluate_oks(samples, predictions, model, visible_only=True)
    except ValueError:  # no visible joint in the whole ground truth
        return None
    return {"AP": vis["AP"], "AR": vis["AR"], "AP50": vis.get("AP50", 0.0), "AP_by_hand_size": _ap_by_hand_size(vis)}


def score_predicted(done: PredictedSet, model, hands: bool = False) -> dict[str, Any]:
    """OKS AP/AR (all, per size, per part), visible-joint AP and, with `hands`, hand PCK/EPE/AUC
    (`pifhands.evaluation.pck.hand_metrics`) of a predicted set, with its timings."""
    parts = evaluate_oks_parts(done.samples, done.predictions, model, whole_parts=True)
    stats: dict[str, Any] = dict(parts.pop("all"))
    stats["AP_by_part"] = {name: v["AP"] for name, v in parts.items()}
    stats["AP_by_hand_size"] = _ap_by_hand_size(stats)
    stats["visible_joints"] = _visible_joints(done.samples, done.predictions, model)
    if hands:
        from pifhands.evaluation.pck import hand_metrics
        stats["hands"] = hand_metrics(done.samples, done.predictions, model)
    stats["n_images"] = len(done.samples)
    stats["network_seconds_per_image"] = done.per_image(done.network_seconds)
    stats["decoder_seconds_per_image"] = done.per_image(done.decoder_seconds)
    stats["zoom_seconds_per_image"] = done.per_image(done.zoom_seconds)
    return stats


def evaluate_predictor(predictor: Predictor, samples_iter: Iterable[tuple[np.ndarray, Sample]],
                       max_images: int | None = None, hands: bool = False) -> dict[str, Any]:
    """OKS AP/AR (all, per size, per part) of a predictor over (image, Sample) pairs, with timings
    (and hand PCK/EPE/AUC with `hands`)."""
    done = predict_pairs(predictor, samples_iter, max_images)
    stats = score_predicted(done, predictor.model, hands=hands)
    stats["hand_zoom"] = predictor.hand_zoom is not None
    stats["decoder"] = predictor.decoder_config.to_dict()
    return stats


def evaluate_checkpoint(checkpoint_path: str | Path, samples_iter: Iterable[tuple[np.ndarray, Sample]],
                        decoder_config: Any = None, long_edge: int | None = None, scale: float | None = None,
                        device: str = "cpu", max_images: int | None = None, dataset: str | None = None,
                        **thresholds: Any) -> dict[str, Any]:
    """Evaluate a checkpoint on (RGB uint8 image, Sample) pairs.

    `decoder_config` None: the checkpoint's stored recipe for `dataset` (None: the dataset it was
    trained on; `pifhands.inference.thresholds.stored_decoder_config`), as every road decodes it.

    Returns AP, AP50, AP75, AR, ... (see `pifhands.evaluation.coco.evaluate_oks`), `AP_by_part`,
    `AP_by_hand_size`, `network_seconds_per_image` and `decoder_seconds_per_image`.
    """
    predictor = Predictor(checkpoint_path, decoder=decoder_config, long_edge=long_edge, scale=scale,
                          device=device, dataset=dataset, **thresholds)
    stats = evaluate_predictor(predictor, samples_iter, max_images)
    stats["checkpoint"] = str(checkpoint_path)
    return stats
