"""The protocols by name (`PROTOCOLS`, `DATASET_DEFAULTS`), predictions scored under one
(`evaluate_protocol`), an official results file scored (`score_results_file`) and the printed table
(`format_protocol`)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from pifhands.annotations.sample import Annotation, Sample
from pifhands.errors import UserError
from pifhands.evaluation.report import NO_BIN_NOTE, fmt_bin, is_empty_bin
from pifhands.skeletons import KeypointModel, get_model

@dataclass(frozen=True)
class Protocol:
    """What a protocol measures and which published evaluation it reproduces."""

    name: str
    measures: str
    reproduces: str
    defaults: str


PROTOCOLS: dict[str, Protocol] = {p.name: p for p in (
    Protocol("coco-wholebody", "OKS AP/AR per part: body, foot, face, left hand, right hand, wholebody",
             "COCO-WholeBody's official evaluation (Jin et al., ECCV 2020; pycocotools COCOeval per part)",
             "official sigmas, the person's area for every part, 20 detections per image, all/medium/large"),
    Protocol("coco", "OKS AP/AR of COCO's 17 body keypoints",
             "COCO keypoint challenge (pycocotools COCOeval, iouType keypoints)",
             "COCO sigmas, the file's area and num_keypoints, 20 detections per image, all/medium/large"),
    Protocol("mpii-pckh", "PCKh per joint (MPII's table) and its curve",
             "MPII Human Pose's evaluation (Andriluka et al., CVPR 2014)",
             "head size = 0.6 x head-box diagonal, thresholds 0.5 and 0.1, pelvis and thorax out of the mean"),
    Protocol("hand-pck", "hand PCK at a fraction of the hand box, EPE, AUC over 0-30 px",
             "the top-down hand benchmarks as mmpose reports them (OneHand10K, FreiHAND, RHD, CMU Panoptic)",
             "PCK@0.2 of the hand box's longer side (head size on MPII+NZL), error < threshold, "
             "AUC at 20 thresholds 0..28.5 px, joint-averaged"),
    Protocol("oks-handbox", "OKS AP/AR over all keypoints and per part, hands scaled by their own box",
             "none: our departure from COCO-WholeBody, which scales hands by the person's area",
             "model sigmas, hand box (else keypoint box x 1.25) for hands, 100 detections per image, small/large"),
)}

#: the protocol each dataset's authors publish with (other datasets, the synthetic world: oks-handbox)
DATASET_DEFAULTS = {"coco-wholebody": "coco-wholebody", "coco": "coco", "mpii": "mpii-pckh", "mpii-nzl": "hand-pck",
                    "panoptic": "hand-pck", "freihand": "hand-pck", "onehand10k": "hand-pck", "rhd": "hand-pck"}
#: datasets whose hand PCK its authors normalise by the head size
HEAD_NORMALISED = ("mpii-nzl", "synthetic-mpii-nzl")


def default_protocol(dataset: str | None) -> str:
    """The protocol a dataset's authors publish with; `oks-handbox` for the others."""
    return DATASET_DEFAULTS.get(str(dataset), "oks-handbox")


def _check(name: str) -> Protocol:
    if name not in PROTOCOLS:
        raise UserError(f"unknown protocol {name!r}: choose one of {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


def _results(name: str, samples: list[Sample], predictions: Mapping[int, Sequence[Annotation]], km: KeypointModel,
             dataset: str | None) -> Any:
    if name == "coco-wholebody":
        from pifhands.evaluation.protocols.wholebody import coco_wholebody
        return coco_wholebody(samples, predictions, km)
    if name == "coco":
        from pifhands.evaluation.protocols.wholebody import coco_keypoints
        return coco_keypoints(samples, predictions, km)
    if name == "mpii-pckh":
        from pifhands.evaluation.pck import mpii_pckh
        try:
            return mpii_pckh(samples, predictions, km)
        except ValueError as exc:
            raise UserError(f"protocol mpii-pckh: {exc}") from None
    if name == "hand-pck":
        from pifhands.evaluation.protocols.handpck import hand_pck
        out = hand_pck(samples, predictions, km, normaliser="head" if dataset in HEAD_NORMALISED else "box")
        if not out:
            raise UserError(f"protocol hand-pck: model {km.name!r} has no hand scored on this ground truth")
        return out
    from pifhands.evaluation.coco import evaluate_oks_parts
    try:
        return evaluate_oks_parts(samples, predictions, km)
    except ValueError as exc:
        raise UserError(f"protocol oks-handbox: {exc}") from None


def evaluate_protocol(name: str | None, samples: Sequence[Sample], predictions: Mapping[int, Sequence[Annotation]],
                      model: KeypointModel | str, dataset: str | None = None) -> dict[str, Any]:
    """Score predictions (image id -> instances of `model`) under a protocol (None: the dataset's default).

    Returns {"protocol", "reproduces", "defaults", "results"}; where the dataset's default does not
    apply to the model (PCKh of a hand model, say), "error" says why instead of "results".
    """
    chosen = default_protocol(dataset) if name is None else name
    spec = _check(chosen)
    km = get_model(model)
    out: dict[str, Any] = {"protocol": chosen, "reproduces": spec.reproduces, "defaults": spec.defaults,
                           "chosen": "default for the dataset" if name is None else "asked for"}
    try:
        out["results"] = _results(chosen, list(samples), {int(k): list(v) for k, v in predictions.items()}, km, dataset)
    except UserError as exc:
        if name is not None:
            raise
        out["error"] = str(exc)
    return out


def score_results_file(annotations: str | Path, results: str | Path, name: str | None = None) -> dict[str, Any]:
    """An official results file (COCO-WholeBody's or COCO's format) scored per part against a
    COCO-WholeBody (or COCO keypoints) file: protocol coco-wholebody (default) or coco."""
    from pifhands.evaluation.protocols.wholebody import (evaluate_part, evaluate_wholebody, read_ground_truth,
                                                         read_results)

    chosen = name or "coco-wholebody"
    spec = _check(chosen)
    if chosen not in ("coco-wholebody", "coco"):
        raise UserError(f"a COCO results file is scored with --protocol coco-wholebody or coco, not {chosen}")
    images, anns = read_ground_truth(annotations)
    entries = read_results(results)
    if chosen == "coco":
        scored: Any = {"body": evaluate_part(images, anns, entries, "body", official=False)}
    else:
        scored = evaluate_wholebody(images, anns, entries)
    known = {int(im["id"]) for im in images}
    return {"protocol": chosen, "reproduces": spec.reproduces, "defaults": spec.defaults, "chosen": "asked for"
            if name else "default for a results file", "annotations": str(annotations), "predictions": str(results),
            "n_results": len(entries),
            "n_results_unknown_image": sum(1 for e in entries if int(e["image_id"]) not in known),
            "results": scored}


def format_protocol(stats: Mapping[str, Any]) -> str:
    """The protocol's figures as a printable table."""
    lines = [f"protocol {stats['protocol']} ({stats.get('chosen', '')}): {stats['reproduces']}"]
    if "error" in stats:
        return "\n".join(lines + [f"  not applicable: {stats['error']}"])
    results = stats.get("results") or {}
    rows = {k: v for k, v in results.items() if isinstance(v, dict)} if stats["protocol"] != "mpii-pckh" else {}
    if stats["protocol"] == "mpii-pckh":
        for key in ("PCKh@0.5", "PCKh@0.1"):
            table = results.get(key) or {}
            lines.append(f"  {key}: " + "  ".join(f"{c} {fmt_bin('', v)}" for c, v in table.items()))
        return "\n".join(lines)
    cols: list[str] = []
    for r in rows.values():
        cols += [c for c in r if c not in cols and c not in ("per_joint", "curve", "pixel_curve", "normaliser")]
    width = max([len(k) for k in rows] + [4])
    lines.append("  " + "part".ljust(width) + "  " + "  ".join(f"{c:>8}" for c in cols))
    for part, r in rows.items():
        lines.append("  " + part.ljust(width) + "  " + "  ".join(f"{fmt_bin(c, r.get(c)):>8}" for c in cols))
    if any(is_empty_bin(c, r.get(c)) for r in rows.values() for c in cols):
        lines.append("  " + NO_BIN_NOTE)
    return "\n".join(lines)
