"""The decoder threshold grid: every (seed, instance, keypoint) threshold combination on cached fields.

    >>> spec = GridSpec((0.001, 0.01, 0.1, 0.2), (0.001, 0.01, 0.1, 0.2), (0.15,))
    >>> result = run_grid(cache, samples, spec, base_config)                  # doctest: +SKIP
    >>> best = recommend(result["rows"])                                      # doctest: +SKIP

The network runs once per image (`pifhands.evaluation.fieldcache`); only decoding repeats, and less
often than there are combinations. Seeds are visited from the strongest down, so a higher seed
threshold grows a prefix of the instances grown at the lowest one (`pifhands.decoder.Grown`): one
growth per image serves every seed threshold. Instance and keypoint thresholds act only on the
decoder's last step (keypoints below `keypoint_threshold` lose their confidence, the instance
score is recomputed, instances below `instance_threshold` are dropped), so finishing that growth
once per seed threshold with both at 0 and without the final cut to `max_instances`
(`finish(..., keep_all=True)`) gives every (instance, keypoint) combination by filtering and
cutting (`derive`). Where the seeds were not visited in score order (unequal score weights), each
seed threshold is decoded at thresholds 0 instead; where that decoding hit `max_instances`, the
cap may have cut off instances that a higher threshold would let in; they all score at most the
lowest score kept (thresholds only lower scores), so the filter stays exact for instance
thresholds above that score, and the image is decoded directly for the others.
`exact=True` decodes every combination directly; the
tests check that both give the same instances.

Metrics per combination:

- `AP`, `AP50`, `AP75`, `AR`: pycocotools OKS AP/AR over all keypoints (`pifhands.evaluation.coco`).
- `duplicate_rate`: predictions (best first, up to 100 per image) that reach OKS >= 0.5 with a
  ground truth only when counting ground truths already matched by a higher-scoring
  prediction, divided by all predictions. Matching is COCO's greedy one: each prediction takes
  the unmatched ground truth with the highest OKS >= 0.5.
- `miss_rate`: ground-truth instances (not crowd, with a labelled keypoint) that no prediction
  reaches with OKS >= 0.5, divided by all ground-truth instances.
- `false_positive_rate`: predictions with OKS < 0.5 to every ground truth, per prediction.

OKS is the COCO similarity with the stated area rule (`pifhands.evaluation.coco.oks_area`); a
predicted joint counts when it states a position or a confidence, as in the AP computation.

Recommendation (`recommend`): the highest AP; combinations within `tolerance` (default 0.001) of
it tie, and among ties the highest seed threshold wins, then the highest instance threshold, then
the highest keypoint threshold (higher thresholds decode faster and keep fewer duplicates).
"""
from __future__ import annotations

import csv
import io
import itertools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.skeletons import KeypointModel, get_model

#: metrics drawn as heatmaps, with their colour direction (True: higher is better)
HEATMAP_METRICS = {"AP": True, "AR": True, "duplicate_rate": False, "miss_rate": False}
#: the thresholds a combination varies
THRESHOLD_KEYS = ("seed_threshold", "instance_threshold", "keypoint_threshold")
#: columns of the CSV table, in order
CSV_COLUMNS = THRESHOLD_KEYS + ("AP", "AP50", "AP75", "AR", "duplicate_rate", "miss_rate", "false_positive_rate",
                                "n_predictions", "n_duplicates", "n_gt", "n_missed", "predictions_per_image",
                                "decode_seconds", "metric_seconds")
MATCH_OKS = 0.5
TIE_TOLERANCE = 1e-3


def recommendation_rule(tolerance: float = TIE_TOLERANCE) -> str:
    return (f"highest AP; combinations within {tolerance:g} AP of the best tie, and the tie with the highest "
            "seed threshold wins, then the highest instance threshold, then the highest keypoint threshold")


@dataclass(frozen=True)
class GridSpec:
    """Threshold values to combine (each sorted ascending)."""

    seed_thresholds: tuple[float, ...]
    instance_thresholds: tuple[float, ...]
    keypoint_thresholds: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("seed_thresholds", "instance_thresholds", "keypoint_thresholds"):
            values = tuple(sorted({float(v) for v in getattr(self, name)}))
            if not values:
                raise ValueError(f"GridSpec.{name} is empty")
            if any(v < 0 or not math.isfinite(v) for v in values):
                raise ValueError(f"GridSpec.{name} must hold finite values >= 0, got {values}")
            object.__setattr__(self, name, values)

    def combinations(self) -> list[tuple[float, float, float]]:
        return list(itertools.product(self.seed_thresholds, self.instance_thresholds, self.keypoint_thresholds))

    def __len__(self) -> int:
        return len(self.seed_thresholds) * len(self.instance_thresholds) * len(self.keypoint_thresholds)


# ---- duplicates and misses -----------------------------------------------------------------------
def match_counts(samples: Iterable[Sample], predictions: Mapping[int, Sequence[Annotation]],
                 model: KeypointModel | str, oks_threshold: float = MATCH_OKS,
                 max_detections: int = 100) -> dict[str, Any]:
    """Counts of true positives, duplicates, false positives and missed ground truth (module docstring)."""
    from pifhands.evaluation.coco import oks_area
    from pifhands.evaluation.matching import oks_matrix, predicted_used

    km = get_model(model)
    sigmas = km.sigmas_array()
    n_pred = n_dup = n_tp = n_fp = n_gt = n_missed = 0
    n_images = 0
    for s in samples:
        n_images += 1
        gts = [a for a in s.annotations if not a.iscrowd and a.n_labelled > 0]
        known = s.types_known()
        preds = sorted(predictions.get(int(s.image_id), ()), key=lambda a: -a.score)[:max_detections]
        n_gt += len(gts)
        n_pred += len(preds)
        if not gts:
            n_fp += len(preds)
            continue
        if not preds:
            n_missed += len(gts)
            continue
        gt_xy = np.stack([a.keypoints[:, :2] for a in gts])
        gt_lab = np.stack([a.visible & known for a in gts])
        gt_area = np.array([oks_area(a, km) for a in gts])
        pred_xy = np.stack([a.keypoints[:, :2] for a in preds])
        pred_used = np.stack([predicted_used(a.keypoints) for a in preds])
        oks = oks_matrix(gt_xy, gt_lab, gt_area, pred_xy, pred_used, sigmas)  # (P, G), best prediction first
        reach = oks >= oks_threshold
        matched = np.zeros(len(gts), dtype=bool)
        for p in range(len(preds)):
            free = reach[p] & ~matched
            if free.any():
                g = int(np.argmax(np.where(free, oks[p], -np.inf)))
                matched[g] = True
                n_tp += 1
            elif reach[p].any():
                n_dup += 1
            else:
                n_fp += 1
        n_missed += int((~reach.any(axis=0)).sum())
    return {"n_images": n_images, "n_predictions": n_pred, "n_true_positives": n_tp, "n_duplicates": n_dup,
            "n_false_positives": n_fp, "n_gt": n_gt, "n_missed": n_missed,
            "duplicate_rate": n_dup / n_pred if n_pred else 0.0,
            "false_positive_rate": n_fp / n_pred if n_pred else 0.0,
            "miss_rate": n_missed / n_gt if n_gt else 0.0,
            "predictions_per_image": n_pred / n_images if n_images else 0.0}


# ---- sharing one decoding between instance and keypoint thresholds --------------------------------
def derive(annotations: Sequence[Annotation], instance_threshold: float, keypoint_threshold: float,
           model: KeypointModel | str, max_instances: int = 100) -> list[Annotation]:
    """The instances a decoding with these two thresholds returns, from the decoding of the same
    fields with both thresholds at 0 (see the module docstring); new Annotation objects."""
    km = get_model(model)
    w = np.asarray(km.score_weights, dtype=np.float64)
    scored = []
    for a in annotations:
        conf = a.keypoints[:, 2]
        total = float((conf * w).sum())
        if total <= 0.0:
            continue
        kept = conf >= keypoint_threshold
        score = a.score * float((conf * kept * w).sum()) / total
        if score < max(instance_threshold, 1e-12):
            continue
        scored.append((score, a, kept))
    order = sorted(range(len(scored)), key=lambda n: -scored[n][0])[:max_instances]
    out = []
    for n in order:
        score, a, kept = scored[n]
        b = a.copy()
        b.keypoints[~kept, 2] = 0.0
        b.score = score
        out.append(b)
    return out


# ---- the grid --------------------------------------------------------------------------------------
def _score(samples: Sequence[Sample], predictions: dict[int, list[Annotation]], km: KeypointModel,
           parts: bool, max_detections: int) -> dict[str, Any]:
    from pifhands.evaluation.coco import evaluate_oks

    oks = evaluate_oks(samples, predictions, km, max_detections=max_detections)
    row = {k: oks.get(k) for k in ("AP", "AP50", "AP75", "AR", "AP_small", "AP_large")}
    if parts:
        for name, idx in km.parts.items():
            if len(idx) == km.n_keypoints:
                continue
            try:
                row[f"AP_{name}"] = evaluate_oks(samples, predictions, km, keypoints=list(idx),
                                                 max_detections=max_detections)["AP"]
            except ValueError:
                row[f"AP_{name}"] = None
    counts = match_counts(samples, predictions, km, max_detections=max_detections)
    row.update({k: counts[k] for k in ("duplicate_rate", "miss_rate", "false_positive_rate", "n_predictions",
                                       "n_duplicates", "n_gt", "n_missed", "predictions_per_image")})
    return row


def run_grid(cache, samples: Sequence[Sample], spec: GridSpec, base_config=None, exact: bool = False,
             parts: bool = False, max_detections: int = 100,
             progress: Callable[[int], Any] | None = None) -> dict[str, Any]:
    """Decode and score every combination of `spec` on the cached fields of `samples`.

    Args:
        cache: a filled `FieldCache` (keys = the samples' image ids).
        base_config: `DecoderConfig` for every knob the grid does not vary.
        exact: decode every combination directly instead of sharing decodings.
        parts: also compute AP per part of the keypoint model (`AP_<part>` columns).
        progress: called as progress(total) -> a tqdm-like object with update(n) and close().

    Returns {"rows": [one dict per combination], "timing": {...}, "decodings": n} where each row
    holds the three thresholds and the metrics of the module docstring.
    """
    from pifhands.decoder import CompositeFieldDecoder, DecoderConfig
    from pifhands.evaluation.fieldcache import decode_entry, finish_entry, grow_entry

    base = base_config or DecoderConfig()
    km = cache.model
    samples = list(samples)
    keys = [int(s.image_id) for s in samples]
    missing = [k for k in keys if k not in cache]
    if missing:
        raise KeyError(f"{len(missing)} images are not in the field cache (first: {missing[0]})")
    bar = progress(len(spec)) if progress else None
    rows: list[dict[str, Any]] = []
    t_decode = t_metrics = 0.0
    n_decodings = 0

    def decoder_for(s: float, i: float, k: float):
        return CompositeFieldDecoder(km, cache.stride, base.updated(seed_threshold=s, instance_threshold=i,
                                                                    keypoint_threshold=k))

    # one growth per image serves every seed threshold when the decoder visits seeds in score
    # order (see `Grown`); otherwise each seed threshold decodes again
    grown: dict[int, Any] = {}
    if not exact:
        t0 = time.perf_counter()
        dec_low = decoder_for(spec.seed_thresholds[0], 0.0, 0.0)
        for key in keys:
            grown[key] = grow_entry(cache, key, dec_low)
            n_decodings += 1
        if not all(g is None or g.monotone for g in grown.values()):
            grown = {}
        t_decode += time.perf_counter() - t0
    try:
        for s in spec.seed_thresholds:
            shared: dict[int, list[Annotation]] = {}
            capped: dict[int, float] = {}  # image -> lowest score kept where the cap was reached
            t0 = time.perf_counter()
            if grown:
                # from a shared growth, finishing keeps every instance: `derive` applies the cap
                # per combination, after its thresholds, as a direct decoding would
                # (fragment merging still takes part among the `max_instances` strongest, as it does
                # in a direct decoding)
                at_zero = CompositeFieldDecoder(km, cache.stride, base.updated(
                    seed_threshold=s, instance_threshold=0.0, keypoint_threshold=0.0))
                shared = {key: finish_entry(cache, key, at_zero, grown[key], s, keep_all=True) for key in keys}
            elif not exact:
                dec0 = decoder_for(s, 0.0, 0.0)
                for key in keys:
                    shared[key] = decode_entry(cache, key, dec0)
                    n_decodings += 1
                    if len(shared[key]) >= base.max_instances:
                        capped[key] = min(a.score for a in shared[key])
            t_shared = time.perf_counter() - t0
            t_decode += t_shared
            first = True
            for i in spec.instance_thresholds:
                for k in spec.keypoint_thresholds:
                    t0 = time.perf_counter()
                    direct = set(keys) if exact else {key for key, low in capped.items() if i <= low}
                    dec = decoder_for(s, i, k) if direct else None
                    predictions: dict[int, list[Annotation]] = {}
                    for key in keys:
                        if key in direct:
                            predictions[key] = decode_entry(cache, key, dec)
                            n_decodings += 1
                        else:
                            predictions[key] = derive(shared[key], i, k, km, base.max_instances)
                    t1 = time.perf_counter()
                    row = {"seed_threshold": s, "instance_threshold": i, "keypoint_threshold": k}
                    row.update(_score(samples, predictions, km, parts, max_detections))
                    t2 = time.perf_counter()
                    row["decode_seconds"] = (t1 - t0) + (t_shared if first else 0.0)
                    row["metric_seconds"] = t2 - t1
                    first = False
                    t_decode += t1 - t0
                    t_metrics += t2 - t1
                    rows.append(row)
                    if bar is not None:
                        bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return {"rows": rows, "decodings": n_decodings, "images": len(keys), "combinations": len(spec),
            "exact": bool(exact), "base_decoder": base.to_dict(),
            "timing": {"decode_seconds": t_decode, "metric_seconds": t_metrics}}


# ---- choosing -------------------------------------------------------------------------------------
def recommend(rows: Sequence[Mapping[str, Any]], metric: str = "AP", tolerance: float = TIE_TOLERANCE) -> dict[str, Any]:
    """The recommended row by the stated rule (`recommendation_rule`)."""
    valid = [r for r in rows if r.get(metric) is not None and math.isfinite(float(r[metric]))]
    if not valid:
        raise ValueError(f"no combination has a {metric}")
    best = max(float(r[metric]) for r in valid)
    ties = [r for r in valid if float(r[metric]) >= best - tolerance]
    return dict(max(ties, key=lambda r: tuple(float(r[k]) for k in THRESHOLD_KEYS)))


def tradeoff_summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Duplicate and miss rates at the lowest and at the highest combination of thresholds."""
    lo = min(rows, key=lambda r: tuple(float(r[k]) for k in THRESHOLD_KEYS))
    hi = max(rows, key=lambda r: tuple(float(r[k]) for k in THRESHOLD_KEYS))
    pick = lambda r: {k: r[k] for k in THRESHOLD_KEYS + ("AP", "duplicate_rate", "miss_rate")}  # noqa: E731
    return {"lowest": pick(lo), "highest": pick(hi),
            "duplicates_fall_with_thresholds": lo["duplicate_rate"] >= hi["duplicate_rate"],
            "misses_rise_with_thresholds": hi["miss_rate"] >= lo["miss_rate"]}


# ---- output ---------------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def grid_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """The table as CSV text (CSV_COLUMNS, then any per-part AP columns)."""
    extra = sorted({k for r in rows for k in r if k.startswith("AP_") and k not in ("AP_small", "AP_large")})
    columns = list(CSV_COLUMNS) + ["AP_small", "AP_large"] + extra
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in columns])
    return buf.getvalue()


def format_grid(rows: Sequence[Mapping[str, Any]], recommended: Mapping[str, Any] | None = None) -> str:
    """A printable table: thresholds, AP, AR, duplicate and miss rates, predictions per image."""
    header = ("seed", "instance", "keypoint", "AP", "AR", "dup%", "miss%", "pred/img")
    lines = ["  ".join(f"{h:>8}" for h in header)]
    for r in rows:
        mark = ""
        if recommended is not None and all(r[k] == recommended[k] for k in THRESHOLD_KEYS):
            mark = "  <- recommended"
        cells = (f"{r['seed_threshold']:g}", f"{r['instance_threshold']:g}", f"{r['keypoint_threshold']:g}",
                 f"{r['AP']:.3f}", f"{r['AR']:.3f}", f"{100 * r['duplicate_rate']:.1f}",
                 f"{100 * r['miss_rate']:.1f}", f"{r['predictions_per_image']:.1f}")
        lines.append("  ".join(f"{c:>8}" for c in cells) + mark)
    return "\n".join(lines)


def write_outputs(result: Mapping[str, Any], folder: str | Path, prefix: str = "grid") -> list[Path]:
    """<prefix>.csv, <prefix>.json and one heatmap PNG per metric in `folder`."""
    from pifhands.inference.predictor import atomic_write_text
    from pifhands.evaluation.report import write_stats

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    p = folder / f"{prefix}.csv"
    atomic_write_text(p, grid_csv(result["rows"]))
    out.append(p)
    out.append(write_stats(folder / f"{prefix}.json", result))
    out.extend(plot_heatmaps(result["rows"], folder, prefix=prefix, recommended=result.get("recommended")))
    return out


def _PercentOr(percent: bool):
    """A colour bar formatter: percent for rates, three decimals otherwise (never an offset)."""
    from matplotlib.ticker import FuncFormatter

    return FuncFormatter((lambda v, _: f"{100 * v:.0f}") if percent else (lambda v, _: f"{v:.2f}"))


def plot_heatmaps(rows: Sequence[Mapping[str, Any]], folder: str | Path, prefix: str = "grid",
                  metrics: Mapping[str, bool] = HEATMAP_METRICS, recommended: Mapping[str, Any] | None = None,
                  title: str = "") -> list[Path]:
    """One PNG per metric: seed (rows) x instance (columns) threshold, one panel per keypoint threshold."""
    from matplotlib.patches import Rectangle

    from pifhands.viz.figure import new_figure, save_figure

    seeds = sorted({float(r["seed_threshold"]) for r in rows})
    insts = sorted({float(r["instance_threshold"]) for r in rows})
    kps = sorted({float(r["keypoint_threshold"]) for r in rows})
    index = {(float(r["seed_threshold"]), float(r["instance_threshold"]), float(r["keypoint_threshold"])): r
             for r in rows}
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for metric, higher_better in metrics.items():
        fig = new_figure(1.6 + (0.62 * len(insts) + 0.5) * len(kps), 1.6 + 0.42 * len(seeds),
                         layout="constrained")
        axes = fig.subplots(1, len(kps), squeeze=False)[0]
        values = [index[(s, i, k)].get(metric) for s in seeds for i in insts for k in kps]
        finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
        lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
        pad = max(0.05 * (hi - lo), 0.01)
        vmin, vmax = max(0.0, lo - pad), min(1.0, hi + pad)
        if vmax <= vmin:
            vmin, vmax = 0.0, 1.0
        cmap = "viridis" if higher_better else "magma_r"
        image = None
        for ax, k in zip(axes, kps):
            grid = np.array([[np.nan if index[(s, i, k)].get(metric) is None else float(index[(s, i, k)][metric])
                              for i in insts] for s in seeds])
            image = ax.imshow(grid, cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto", origin="lower")
            for a, s in enumerate(seeds):
                for b, i in enumerate(insts):
                    v = grid[a, b]
                    if np.isfinite(v):
                        frac = (v - vmin) / (vmax - vmin)
                        light = frac < 0.55 if higher_better else frac > 0.45
                        txt = f"{100 * v:.1f}" if metric.endswith("rate") else f"{v:.3f}"
                        ax.text(b, a, txt, ha="center", va="center", fontsize=7,
                                color="white" if light else "black")
            if recommended is not None and float(recommended["keypoint_threshold"]) == k:
                a = seeds.index(float(recommended["seed_threshold"]))
                b = insts.index(float(recommended["instance_threshold"]))
                ax.add_patch(Rectangle((b - 0.5, a - 0.5), 1, 1, fill=False, edgecolor="red", linewidth=2))
            ax.set_xticks(range(len(insts)))
            ax.set_xticklabels([f"{v:g}" for v in insts], fontsize=7)
            ax.set_yticks(range(len(seeds)))
            ax.set_yticklabels([f"{v:g}" for v in seeds], fontsize=7)
            ax.set_xlabel("instance threshold", fontsize=8)
            ax.set_title(f"keypoint threshold {k:g}", fontsize=8)
        axes[0].set_ylabel("seed threshold", fontsize=8)
        label = f"{metric} (%)" if metric.endswith("rate") else metric
        bar = fig.colorbar(image, ax=list(axes), shrink=0.9)
        bar.formatter = _PercentOr(metric.endswith("rate"))
        bar.update_ticks()
        bar.set_label(label, fontsize=8)
        bar.ax.tick_params(labelsize=7)
        fig.suptitle(f"{title + ': ' if title else ''}{label}", fontsize=9)
        paths.append(save_figure(fig, folder / f"{prefix}_{metric}.png"))
    return paths


# ---- writing the recommendation into a recipe -------------------------------------------------------
def _members(text: str, start: int) -> tuple[list[tuple[str, int, int, int]], int]:
    """Members of the JSON object whose '{' is at `start`: (key, key start, value start, value end),
    and the index of its closing '}'."""
    decoder = json.JSONDecoder()
    ws = " \t\r\n"
    if text[start] != "{":
        raise ValueError(f"no JSON object at offset {start}")
    i = start + 1
    out = []
    while True:
        while text[i] in ws:
            i += 1
        if text[i] == "}":
            return out, i
        if text[i] == ",":
            i += 1
            continue
        key_start = i
        key, i = decoder.raw_decode(text, i)
        while text[i] in ws:
            i += 1
        if text[i] != ":":
            raise ValueError(f"expected ':' at offset {i}")
        i += 1
        while text[i] in ws:
            i += 1
        value_start = i
        _, i = decoder.raw_decode(text, i)
        out.append((key, key_start, value_start, i))


def _indent_of(text: str, pos: int) -> str:
    line_start = text.rfind("\n", 0, pos) + 1
    head = text[line_start:pos]
    return head if head.strip() == "" else ""


def _insert_member(text: str, obj_start: int, key: str, value: Any) -> str:
    members, close = _members(text, obj_start)
    entry = f"{json.dumps(key)}: {json.dumps(value)}"
    if members:
        _, key_start, _, value_end = members[-1]
        indent = _indent_of(text, key_start)
        sep = f",\n{indent}" if indent else ", "
        return text[:value_end] + sep + entry + text[value_end:]
    indent = _indent_of(text, obj_start) + "  "
    return text[:obj_start + 1] + f"\n{indent}{entry}\n{_indent_of(text, obj_start)}" + text[close:]


def set_recipe_decoder(text: str, dataset: str, settings: Mapping[str, Any]) -> str:
    """Recipe JSON text with `decoder.<dataset>` updated by `settings`; every other byte unchanged.

    An existing `decoder.<dataset>` entry keeps its other keys; a missing one (or a missing
    `decoder` section) is added after the last entry of its object.
    """
    before = json.loads(text)
    start = text.index("{")
    top, _ = _members(text, start)
    dec = next((m for m in top if m[0] == "decoder"), None)
    if dec is None:
        new = _insert_member(text, start, "decoder", {dataset: dict(settings)})
    else:
        inner, _ = _members(text, dec[2])
        entry = next((m for m in inner if m[0] == dataset), None)
        if entry is None:
            new = _insert_member(text, dec[2], dataset, dict(settings))
        else:
            value = dict(json.loads(text[entry[2]:entry[3]]))
            value.update(settings)
            new = text[:entry[2]] + json.dumps(value) + text[entry[3]:]
    expected = json.loads(json.dumps(before))
    expected.setdefault("decoder", {}).setdefault(dataset, {}).update(json.loads(json.dumps(dict(settings))))
    if json.loads(new) != expected:  # never write a recipe that says something else
        raise RuntimeError("recipe edit went wrong; the recipe was not changed")
    return new


def write_recipe_decoder(path: str | Path, dataset: str, settings: Mapping[str, Any]) -> Path:
    """Update `decoder.<dataset>` of the recipe file at `path` atomically (see `set_recipe_decoder`)."""
    from pifhands.inference.predictor import atomic_write_text

    path = Path(path)
    text = path.read_text() if path.is_file() else "{}\n"
    atomic_write_text(path, set_recipe_decoder(text, dataset, settings))
    return path
