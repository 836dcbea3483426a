"""Input-rescaling sensitivity: one checkpoint evaluated at several input sizes.

    >>> result = scan_scale("runs/hand/last.pt", pairs, long_edges=(161, 241, 321, 481, 641))  # doctest: +SKIP
    >>> plot_scan(result, "scale.png")    # pifhands.viz.scale_scan                            # doctest: +SKIP

For each long edge (images resized so that their longer side has that many pixels, as
`pifhands predict --long-edge` does) the checkpoint predicts every image once and the result is
scored with OKS AP/AR over all keypoints and per part, and with AP per *hand size bin*. A long
edge of None stands for the training resolution: the images resized by the stored recipe's
`augment.base_scale`, as `pifhands predict` does by default; without long edges the scan
evaluates that one size. The decoder settings default to those every road takes from the
checkpoint (`pifhands.inference.thresholds.stored_decoder_config`).

Hand size is measured where the network sees it: the square root of the hand's OKS area
(`pifhands.evaluation.coco.oks_area`: the hand box, else the keypoint box enlarged by 1.25 per side)
times the image's resize factor, in network-input pixels. AP per bin is COCO's own area-range
evaluation (pycocotools `areaRng`) after mapping ground truth and predictions to input pixels
(OKS does not change under a common scaling): a ground truth outside the bin is ignored, and so
is an unmatched prediction whose box area lies outside it. Models with several hands
(`hand-body-nzl`) are scored per hand part, with that part's keypoints and sigmas.
"""
from __future__ import annotations

import contextlib
import io
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.evaluation.coco import evaluate_oks_parts
from pifhands.evaluation.networks import PredictedSet, predict_pairs
from pifhands.inference.predictor import Predictor
from pifhands.inference.thresholds import StoredRecipe
from pifhands.skeletons import KeypointModel, get_model

#: default hand size bin edges in network-input pixels: <24, 24-32, 32-48, 48-96, >=96
HAND_SIZE_EDGES = (24.0, 32.0, 48.0, 96.0)


def bin_labels(edges: Sequence[float]) -> list[str]:
    """Labels of the bins that the inner `edges` make: '<a', 'a-b', ..., '>=z'."""
    e = [float(v) for v in edges]
    labels = [f"<{e[0]:g}"]
    labels += [f"{a:g}-{b:g}" for a, b in zip(e[:-1], e[1:])]
    labels.append(f">={e[-1]:g}")
    return labels


def bin_ranges(edges: Sequence[float]) -> list[tuple[float, float]]:
    """(low, high) sizes of each bin (0 and inf at the ends)."""
    e = [0.0] + [float(v) for v in edges] + [math.inf]
    return list(zip(e[:-1], e[1:]))


def _scaled_annotation(a: Annotation, f: float) -> Annotation:
    b = a.copy()
    b.keypoints[:, :2] *= f
    if b.bbox is not None:
        b.bbox = b.bbox * f
    if b.area is not None:
        b.area = b.area * f * f
    boxes = b.extra.get("hand_boxes")
    if boxes:
        b.extra["hand_boxes"] = {k: (None if v is None else (np.asarray(v, dtype=np.float64) * f).tolist())
                                 for k, v in boxes.items()}
    return b


def _scaled_sample(s: Sample, f: float) -> Sample:
    return Sample(s.image_id, s.file_name, int(round(s.width * f)), int(round(s.height * f)), s.model,
                  [_scaled_annotation(a, f) for a in s.annotations], s.ignore_boxes * f, None,
                  s.known_types, s.source, dict(s.extra))


def ap_by_size(samples: Sequence[Sample], predictions: Mapping[int, Sequence[Annotation]],
               model: KeypointModel | str, factors: Mapping[int, float] | None = None,
               edges: Sequence[float] = HAND_SIZE_EDGES, keypoints: Sequence[int] | None = None,
               max_detections: int = 100) -> dict[str, dict[str, Any]]:
    """AP, AR and the number of ground-truth instances per size bin (see the module docstring).

    `factors` maps image id to the factor from original to network-input pixels (default 1);
    `keypoints` selects a part (e.g. one hand of `hand-body-nzl`). Returns {label: {"AP", "AR",
    "n_gt", "range"}}, plus "all" over every size.
    """
    from pycocotools.coco import COCO

    from pifhands.evaluation import coco as C

    km = get_model(model)
    factors = factors or {}
    sel = None if keypoints is None else np.asarray(keypoints, dtype=np.int64)
    samples = [s for s in samples if C.part_known(s, sel)]
    ids = {int(s.image_id) for s in samples}
    scaled = [_scaled_sample(s, float(factors.get(int(s.image_id), 1.0))) for s in samples]
    preds = {int(k): [_scaled_annotation(a, float(factors.get(int(k), 1.0))) for a in v]
             for k, v in predictions.items() if int(k) in ids}
    gt = COCO()
    gt.dataset = C._gt_dict(scaled, km, sel)
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
    labels = ["all"] + bin_labels(edges)
    ranges = [(0.0, math.inf)] + bin_ranges(edges)
    areas = [a["area"] for a in gt.dataset["annotations"] if a["num_keypoints"] > 0 and not a["iscrowd"]]
    out: dict[str, dict[str, Any]] = {}
    for label, (lo, hi) in zip(labels, ranges):
        n = sum(1 for a in areas if lo * lo <= a < hi * hi)
        out[label] = {"AP": None, "AR": None, "n_gt": n, "range": [lo, None if math.isinf(hi) else hi]}
    if not areas:
        raise ValueError("the ground truth has no labelled keypoints to evaluate against")
    dts = C._dt_list(preds, sel)
    if not dts:
        for label in labels:
            if out[label]["n_gt"]:
                out[label].update(AP=0.0, AR=0.0)
        return out
    with contextlib.redirect_stdout(io.StringIO()):
        dt = gt.loadRes(dts)
        C._fix_detection_boxes(dt)
        ev = C._evaluator_class()(gt, dt, "keypoints")
        ev.params.kpt_oks_sigmas = km.sigmas_array()
        ev.params.imgIds = [int(s.image_id) for s in samples]
        ev.params.maxDets = [max_detections]
        # pycocotools keeps a ground truth when lo <= area <= hi: make the upper bound exclusive
        ev.params.areaRng = [[lo * lo, (hi * hi - 1e-6) if math.isfinite(hi) else 1e12] for lo, hi in ranges]
        ev.params.areaRngLbl = labels
        ev.evaluate()
        ev.accumulate()
    summary = C._summaries(ev)
    for label in labels:
        suffix = "" if label == "all" else f"_{label}"
        if out[label]["n_gt"]:
            out[label]["AP"] = summary.get(f"AP{suffix}")
            out[label]["AR"] = summary.get(f"AR{suffix}")
    return out


#: the hand PCK threshold reported beside AP (fraction of the hand box's longer side)
PCK_THRESHOLD = 0.2


def _pck_value(hands: Mapping[str, Any]) -> float | None:
    key = f"PCK@{PCK_THRESHOLD:g}"
    pooled = hands.get("hands") or (next(iter(hands.values())) if hands else None)
    return None if pooled is None else pooled.get(key)


def hand_pck(samples: Sequence[Sample], predictions: Mapping[int, Sequence[Annotation]],
             model: KeypointModel | str) -> float | None:
    """Hand PCK at PCK_THRESHOLD of the hand box (`pifhands.evaluation.pck.hand_metrics`, pooled over
    the model's hands); None for a model without hands."""
    from pifhands.evaluation.pck import hand_metrics, hand_parts

    if not hand_parts(model):
        return None
    return _pck_value(hand_metrics(samples, predictions, model, normaliser="box"))


def pck_by_size(samples: Sequence[Sample], predictions: Mapping[int, Sequence[Annotation]],
                model: KeypointModel | str, factors: Mapping[int, float] | None = None,
                edges: Sequence[float] = HAND_SIZE_EDGES) -> dict[str, float | None] | None:
    """Hand PCK per size bin for models whose instances are hands (`hand`); None otherwise.

    The ground truth of a bin is its hands only (the others are left out), every prediction
    stays, and pairing is the metric's own (docs/evaluation.md).
    """
    from pifhands.evaluation import coco as C

    km = get_model(model)
    if not C.is_hand_part(km, None):  # hands are parts of larger instances: no per-hand ground truth subset
        return None
    factors = factors or {}
    out: dict[str, float | None] = {}
    for label, (lo, hi) in zip(bin_labels(edges), bin_ranges(edges)):
        subset = []
        for s in samples:
            f = float(factors.get(int(s.image_id), 1.0))
            keep = [a for a in s.annotations if not a.iscrowd and lo <= math.sqrt(C.oks_area(a, km)) * f < hi]
            if keep:
                subset.append(Sample(s.image_id, s.file_name, s.width, s.height, s.model, keep, s.ignore_boxes,
                                     s.ignore_mask, s.known_types, s.source, dict(s.extra)))
        out[label] = hand_pck(subset, predictions, km) if subset else None
    return out


def hand_selections(model: KeypointModel | str) -> dict[str, Sequence[int] | None]:
    """The model's hands for size binning: part name -> keypoints (None: the whole instance)."""
    from pifhands.evaluation.pck import hand_parts

    km = get_model(model)
    hands = hand_parts(km)
    if hands:
        return hands
    return {"all": None}  # a model without hands: bin whole instances by size


def _train_scale_and_network(checkpoint: Any, decoder: Any, dataset: str | None = None, hand_zoom: Any = True,
                             device: str = "cpu") -> tuple[Any, float | None, Any, Any]:
    """A checkpoint path loaded once (network, training scale, the stored recipe's decoder settings
    for `dataset` when `decoder` is None, the zoom stage as `Predictor(hand_zoom=...)` takes it:
    the checkpoint's zoom network unless `hand_zoom` is False); a network passes through."""
    if not isinstance(checkpoint, (str, Path)):
        return checkpoint, None, decoder, hand_zoom
    from pifhands.handzoom.stage import HandZoom
    from pifhands.network.checkpoint import load_network, read_checkpoint

    data = read_checkpoint(checkpoint)
    stored = StoredRecipe.of_checkpoint(data)
    if hand_zoom is True:
        zoom = HandZoom.from_checkpoint(data, device) or False
    elif isinstance(hand_zoom, Mapping):
        zoom = HandZoom.from_checkpoint(data, device, **hand_zoom) or False
    else:
        zoom = hand_zoom
    return (load_network(data), stored.base_scale,
            stored.decoder_config(dataset) if decoder is None else decoder, zoom)


def _scan_row(long_edge: int | None, done: PredictedSet, model: KeypointModel, edges: Sequence[float],
              scale: float | None = None) -> dict[str, Any]:
    """AP, AR, per part and per hand size bin, hand PCK and timings at one input long edge (None:
    every image resized by `scale`; the row's `long_edge` is then the mean resized long side)."""
    samples, predictions = done.samples, done.predictions
    if not samples:
        raise ValueError("no images to evaluate")
    if long_edge is None:
        factors = {int(k): float(scale) for k in done.sizes}
        long_edge = round(float(np.mean([max(w, h) for w, h in done.sizes.values()])) * float(scale))
    else:
        factors = {int(k): float(long_edge) / max(w, h) for k, (w, h) in done.sizes.items()}
    parts = evaluate_oks_parts(samples, predictions, model)
    by_size = {name: ap_by_size(samples, predictions, model, factors, edges, keypoints=idx)
               for name, idx in hand_selections(model).items()}
    return {"long_edge": int(long_edge), "scale": scale, "AP": parts["all"]["AP"], "AR": parts["all"]["AR"],
            "AP50": parts["all"].get("AP50"), "hand_PCK": hand_pck(samples, predictions, model),
            "hand_PCK_by_size": pck_by_size(samples, predictions, model, factors, edges),
            "AP_by_part": {k: v["AP"] for k, v in parts.items() if k != "all"},
            "by_size": by_size, "n_images": len(samples), "mean_factor": float(np.mean(list(factors.values()))),
            "network_seconds_per_image": done.per_image(done.network_seconds),
            "decoder_seconds_per_image": done.per_image(done.decoder_seconds)}


def scan_scale(checkpoint: Any, pairs: Iterable[tuple[np.ndarray, Sample]],
               long_edges: Sequence[int | None] | None = None, decoder: Any = None, device: str = "cpu",
               edges: Sequence[float] = HAND_SIZE_EDGES, progress=None, dataset: str | None = None,
               scale: float | None = None, hand_zoom: Any = True) -> dict[str, Any]:
    """Evaluate `checkpoint` (path or network) at each long edge; `pairs` may be iterated once per size.

    `long_edges`: input long edges; None in it (or `long_edges` None or empty): the training
    resolution, every image resized by `scale` (None: the checkpoint's `augment.base_scale`).
    `decoder`: a `DecoderConfig` or a dict of its fields; None: the checkpoint's stored recipe
    for `dataset` (None: the dataset it was trained on), as every road decodes it.
    `hand_zoom`: as `Predictor` takes it; a checkpoint path's zoom network re-estimates the hands
    it finds, as `predict` and `eval` do (False: the scene network alone).
    Returns {"long_edges": [...], "results": [{"long_edge", "scale", "AP", "AR", "AP_by_part", "by_size":
    {hand part: {bin: {...}}}, "network_seconds_per_image", "decoder_seconds_per_image", "n_images"}, ...],
    "bins": labels, "edges": edges}.
    """
    network, train_scale, decoder, zoom = _train_scale_and_network(checkpoint, decoder, dataset, hand_zoom, device)
    sizes = list(long_edges or [None])
    at_scale = scale if scale is not None else (train_scale if train_scale is not None else 1.0)
    results = []
    predictor = None
    for L in sizes:
        predictor = Predictor(network, decoder=decoder, long_edge=None if L is None else int(L),
                              scale=at_scale, device=device, hand_zoom=zoom)
        label = f"scale {at_scale:g}" if L is None else f"long edge {L}"
        done = predict_pairs(predictor, pairs, progress=None if progress is None else
                             (lambda it, label=label: progress(it, label)))
        results.append(_scan_row(None if L is None else int(L), done, predictor.model, edges,
                                 scale=at_scale if L is None else None))
    return {"long_edges": [r["long_edge"] for r in results], "results": results, "bins": bin_labels(edges),
            "pck_threshold": PCK_THRESHOLD,
            "edges": [float(e) for e in edges], "model": None if predictor is None else predictor.model.name,
            "train_scale": train_scale, "decoder": None if predictor is None else predictor.decoder_config.to_dict(),
            "hand_zoom": predictor is not None and predictor.hand_zoom is not None}


def format_scan(result: Mapping[str, Any]) -> str:
    """A printable table: AP per long edge, then AP per hand size bin (averaged over hand parts)."""
    labels = result["bins"]
    head = ["long edge", "AP", "AR", "PCK"] + [f"AP {lab}" for lab in labels] + ["net ms", "dec ms"]
    lines = ["  ".join(f"{h:>9}" for h in head)]
    for r in result["results"]:
        cells = [str(r["long_edge"]), f"{r['AP']:.3f}", f"{r['AR']:.3f}",
                 "-" if r.get("hand_PCK") is None else f"{r['hand_PCK']:.3f}"]
        for label in labels:
            v = [p[label]["AP"] for p in r["by_size"].values() if p[label]["AP"] is not None]
            cells.append(f"{np.mean(v):.3f}" if v else "-")
        cells += [f"{1e3 * r['network_seconds_per_image']:.0f}", f"{1e3 * r['decoder_seconds_per_image']:.0f}"]
        lines.append("  ".join(f"{c:>9}" for c in cells))
    return "\n".join(lines)

