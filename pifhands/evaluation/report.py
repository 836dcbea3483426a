"""The metric set per dataset and keypoint model, its table, its JSON and its plots.

    >>> stats = score_predictions(samples, predictions, "hand-body-nzl", "mpii-nzl")  # doctest: +SKIP
    >>> print(format_report(stats)); write_stats("stats.json", stats); save_plots(stats, "plots/")  # doctest: +SKIP

Which metrics (`metric_plan`):

- always: OKS AP/AR through pycocotools with the model's sigmas, over all keypoints and per part
  of the model (COCO-WholeBody style, `pifhands.evaluation.coco.evaluate_oks_parts`);
- `pckh`: MPII's PCKh table and curve, for models with the MPII body joints (`body-mpii`) on
  ground truth that carries head sizes (the MPII adapters, and `mpii_body_pts` of MPII+NZL);
- `hands`: hand PCK, EPE and AUC for models with hands (`hand`, `hand-body-nzl`), normalised by
  head size on MPII+NZL (`mpii-nzl`, `synthetic-mpii-nzl`) and by the hand box on every other set
  (Panoptic, COCO-WholeBody, FreiHAND, OneHand10K, RHD, the synthetic world).

Timings (network and decoder time per image) are passed through unchanged under `timing`.

Every `eval` stats file has one layout (`eval_stats`): context and summary figures at the top
level, the metric sets under `metrics`, the protocol's figures under `metrics.protocol`.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from pifhands._util.atomic import json_ready, write_json_atomic
from pifhands.annotations.sample import Annotation, Sample
from pifhands.skeletons import KeypointModel, get_model
from pifhands.evaluation.coco import evaluate_oks_parts
from pifhands.evaluation.pck import MPII_TABLE, hand_metrics, hand_parts, mpii_pckh

#: datasets whose hands are normalised by the head size (the others: by the hand box)
HEAD_NORMALISED = ("mpii-nzl", "synthetic-mpii-nzl")


def _base(dataset: str) -> str:
    from pifhands.datasets.registry import DATASET_NAMES, SYNTHETIC_NAMES

    if dataset in DATASET_NAMES:
        return dataset
    return SYNTHETIC_NAMES.get(dataset, dataset)


def metric_plan(dataset: str, model: KeypointModel | str, samples: Sequence[Sample] | None = None) -> dict[str, Any]:
    """Which metrics `score_predictions` computes for this dataset and model (see the module docstring)."""
    km = get_model(model)
    has_mpii = all(n in km.keypoints for _, group in MPII_TABLE for n in group)
    head_sizes = samples is None or any(a.extra.get("head_size") for s in samples for a in s.annotations)
    hands = hand_parts(km)
    normaliser = "head" if (dataset in HEAD_NORMALISED or _base(dataset) == "mpii-nzl") else "box"
    return {"oks": True, "oks_parts": [p for p, idx in km.parts.items() if len(idx) < km.n_keypoints],
            "pckh": bool(has_mpii and head_sizes), "hands": sorted(hands) if hands else [],
            "hand_normaliser": normaliser if hands else None}


def score_predictions(samples: Iterable[Sample], predictions: Mapping[int, Sequence[Annotation]],
                      model: KeypointModel | str, dataset: str, timings: Mapping[str, Any] | None = None,
                      pairing: str = "oks", max_detections: int = 100) -> dict[str, Any]:
    """The per-dataset metric set of `predictions` (image id -> instances) against `samples`.

    Returns a JSON-ready dict: `oks` (part -> AP/AR/...), `pckh` and/or `hands` where the plan
    has them, `timing` (the given timings, unchanged), counts and the plan itself.
    """
    km = get_model(model)
    samples = list(samples)
    predictions = {int(k): list(v) for k, v in predictions.items()}
    plan = metric_plan(dataset, km, samples)
    t0 = time.perf_counter()
    out: dict[str, Any] = {"dataset": dataset, "model": km.name, "n_images": len(samples),
                           "n_predictions": sum(len(predictions.get(int(s.image_id), ())) for s in samples),
                           "n_gt_instances": sum(1 for s in samples for a in s.annotations if not a.iscrowd),
                           "plan": plan, "pairing": pairing}
    try:
        out["oks"] = evaluate_oks_parts(samples, predictions, km, max_detections=max_detections)
    except ValueError as exc:  # no labelled ground truth at all
        out["oks"] = {"error": str(exc)}
    if plan["pckh"]:
        out["pckh"] = mpii_pckh(samples, predictions, km, pairing=pairing)
    if plan["hands"]:
        hands = hand_metrics(samples, predictions, km, normaliser=plan["hand_normaliser"], pairing=pairing)
        if hands:
            out["hands"] = hands
    out["timing"] = dict(timings or {})
    out["metrics_seconds"] = round(time.perf_counter() - t0, 4)
    return json_ready(out)


#: the summary figures at the top level of every `eval` stats file (null where a road has none)
SUMMARY_KEYS = ("AP", "AP50", "AP75", "AR", "AR50", "AR75", "AP_small", "AR_small", "AP_large", "AR_large", "n_gt",
                "n_predictions")
#: an official results file's part figures under the summary names (COCO's medium bin is no pifhands bin)
_OFFICIAL_NAMES = {"AP": "AP", "AP50": "AP50", "AP75": "AP75", "AR": "AR", "AR50": "AR50", "AR75": "AR75",
                   "AP_large": "APl", "AR_large": "ARl", "n_gt": "n_gt", "n_predictions": "n_detections"}


def eval_stats(summary: Mapping[str, Any], metrics: Mapping[str, Any], **context: Any) -> dict[str, Any]:
    """The one layout of an `eval` stats file, whatever was scored:

    - at the top level, `context` (what was scored against what: dataset, model, predictions or
      checkpoint, image counts, timings) and the summary figures (`SUMMARY_KEYS`, null where
      the road has none; other figures of `summary` too);
    - under `metrics`, every metric set, and always `metrics.protocol` (the protocol's figures,
      `pifhands.evaluation.protocols.evaluate_protocol` or `score_results_file`);
    - `metrics_3d` (3D scores) is added at the top level where there are any.
    """
    if not isinstance(metrics.get("protocol"), Mapping) or "protocol" not in metrics["protocol"]:
        raise ValueError("a stats file's metrics hold its protocol's figures under 'protocol'")
    out: dict[str, Any] = dict(context)
    out.update({k: summary.get(k) for k in SUMMARY_KEYS})
    out.update({k: v for k, v in summary.items() if k not in out})
    out["metrics"] = dict(metrics)
    return json_ready(out)


def official_summary(protocol_stats: Mapping[str, Any]) -> dict[str, Any]:
    """The summary figures of an official results file's scores (`score_results_file`): those of its whole
    skeleton (`wholebody` for coco-wholebody, `body` for coco)."""
    results = protocol_stats.get("results") or {}
    part = results.get("wholebody") if protocol_stats.get("protocol") == "coco-wholebody" else results.get("body")
    if not isinstance(part, Mapping) or part.get("predicted") is False:
        part = next((v for v in results.values() if isinstance(v, Mapping) and "AP" in v), {})
    return {k: part.get(v) for k, v in _OFFICIAL_NAMES.items()}


def stats_protocol(stats: Mapping[str, Any]) -> dict[str, Any]:
    """The protocol's figures of a stats file (`eval_stats`'s layout); a ValueError for another layout."""
    protocol = (stats.get("metrics") or {}).get("protocol") if isinstance(stats, Mapping) else None
    if not isinstance(protocol, Mapping):
        raise ValueError("not a pifhands eval stats file: no metrics.protocol")
    return dict(protocol)


def write_stats(path: str | Path, stats: Mapping[str, Any]) -> Path:
    """Write the statistics as JSON (atomically: a temporary file renamed into place)."""
    return write_json_atomic(path, stats)


#: what pycocotools' -1 (no ground truth in a size bin) is printed as, and the note that explains it
NO_BIN = "n/a"
NO_BIN_NOTE = "n/a: no ground truth in that size bin (pycocotools gives -1 there)"


def _fmt(v: Any, percent: bool = False, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if percent:
            return f"{100.0 * v:.1f}"
        return f"{v:.{digits}f}"
    return str(v)


def is_empty_bin(column: str, v: Any) -> bool:
    """A size bin's figure that pycocotools reports as -1: the bin holds no ground truth."""
    binned = column.endswith(("_small", "_medium", "_large")) or column in _COCO_BINS
    return binned and isinstance(v, (int, float)) and not isinstance(v, bool) and v < 0


#: COCO's own names of its size bins' figures
_COCO_BINS = ("APs", "APm", "APl", "ARs", "ARm", "ARl")


def fmt_bin(column: str, v: Any) -> str:
    """A printed figure of a table column: `NO_BIN` for a size bin without ground truth, else 3 decimals."""
    return NO_BIN if is_empty_bin(column, v) else _fmt(v)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], indent: str = "  ") -> list[str]:
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) if rows else len(str(h)) for i, h in enumerate(header)]

    def fmt(cells):
        return indent + "  ".join(f"{c:>{w}}" if i else f"{c:<{w}}" for i, (c, w) in enumerate(zip(cells, widths)))

    return [fmt(header)] + [fmt(r) for r in rows]


def format_report(stats: Mapping[str, Any]) -> str:
    """The statistics of `score_predictions` as a printable table."""
    lines = [f"{stats.get('model')} on {stats.get('dataset')}: {stats.get('n_images')} images, "
             f"{stats.get('n_gt_instances')} ground-truth instances, {stats.get('n_predictions')} predictions"]
    oks = stats.get("oks") or {}
    if "error" in oks:
        lines.append(f"OKS: {oks['error']}")
    elif oks:
        lines.append("OKS keypoint AP/AR (pycocotools COCOeval, model sigmas, up to 100 detections per image)")
        cols = ("AP", "AP50", "AP75", "AR", "AP_small", "AP_large", "n_gt")
        lines += _table(("part",) + cols, [[part] + [fmt_bin(c, r.get(c)) for c in cols] for part, r in oks.items()])
        if any(is_empty_bin(c, r.get(c)) for r in oks.values() for c in cols):
            lines.append(f"  {NO_BIN_NOTE}; small: area < 32^2 px, large: the rest")
    pckh = stats.get("pckh")
    if pckh:
        lines.append(f"PCKh in % (MPII; {pckh['normaliser']}; {pckh['n_persons']} persons, {pckh['n_paired']} paired)")
        cols = [c for c, _ in MPII_TABLE] + ["Mean"]
        rows = [[key] + [_fmt(pckh[key].get(c), percent=True) for c in cols] for key in pckh if key.startswith("PCKh@")]
        lines += _table(["threshold"] + cols, rows)
    hands = stats.get("hands")
    if hands:
        first = next(iter(hands.values()))
        pck_cols = [k for k in first if k.startswith("PCK@")]
        lines.append(f"Hands (PCK and AUC in %; PCK normalised by {first['normaliser']}; EPE in px over paired "
                     "keypoints; AUC of the PCK curve over 0..30 px)")
        rows = [[part] + [_fmt(h.get(c), percent=True) for c in pck_cols]
                + [_fmt(h.get("EPE"), digits=2), _fmt(h.get("AUC"), percent=True), str(h["n_hands"]),
                   str(h["n_paired"])]
                for part, h in hands.items()]
        lines += _table(["part"] + pck_cols + ["EPE", "AUC", "hands", "paired"], rows)
    timing = stats.get("timing") or {}
    if timing:
        lines.append("Timing per image: " + ", ".join(f"{k} {_fmt(v, digits=2)}" for k, v in timing.items()))
    return "\n".join(lines)


def save_plots(stats: Mapping[str, Any], folder: str | Path, prefix: str = "") -> list[Path]:
    """PCK curves and per-joint bars of these statistics as PNG files in `folder`."""
    from pifhands.viz.plots import plot_pck_curves, plot_per_joint

    folder = Path(folder)
    out: list[Path] = []
    title = f"{stats.get('model')} on {stats.get('dataset')}"
    pckh = stats.get("pckh")
    if pckh:
        curve = pckh["curve"]
        x = curve["thresholds"]
        curves = {c: (x, curve[c]) for c in curve if c != "thresholds"}
        out.append(plot_pck_curves(curves, folder / f"{prefix}pckh_curve.png", xlabel="normalised distance (head size)",
                                   ylabel="PCKh", title=f"PCKh, {title}"))
        out.append(plot_per_joint(pckh["per_joint@0.5"], folder / f"{prefix}pckh_per_joint.png", ylabel="PCKh@0.5",
                                  title=f"PCKh@0.5 per joint, {title}", reference=pckh["PCKh@0.5"]["Mean"]))
    hands = stats.get("hands")
    if hands:
        norm = next(iter(hands.values()))["normaliser"]
        curves = {part: (h["curve"]["thresholds"], h["curve"]["PCK"]) for part, h in hands.items()}
        out.append(plot_pck_curves(curves, folder / f"{prefix}hand_pck_curve.png",
                                   xlabel=f"normalised distance ({norm})", title=f"hand PCK, {title}"))
        px = {part: (h["pixel_curve"]["thresholds"], h["pixel_curve"]["PCK"]) for part, h in hands.items()}
        out.append(plot_pck_curves(px, folder / f"{prefix}hand_pck_pixels.png", xlabel="distance (px)",
                                   title=f"hand PCK in pixels (AUC range), {title}"))
        for part, h in hands.items():
            t = h["per_joint_threshold"]
            out.append(plot_per_joint(h["per_joint"], folder / f"{prefix}hand_per_joint_{part}.png",
                                      ylabel=f"PCK@{t:g}", title=f"{part} PCK@{t:g} ({norm}) per joint, {title}",
                                      reference=h.get(f"PCK@{t:g}")))
    return out
