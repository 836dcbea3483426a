"""`pifhands eval`: score the oracle, a checkpoint or saved predictions against ground truth."""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

from pifhands.errors import UserError
from pifhands.evaluation.oracle import DEFAULT_NOISE
from pifhands.fields.meta import FieldConfig
from pifhands.cli.common import (add_decoder_arguments, add_hand_zoom_argument, add_progress_argument, checkpoint_meta,
                                 decoder_config_from_args, device_name, labelled_samples, nonnegative_float,
                                 positive_int, print_table, synthetic_world, write_json_atomic)

LOG = logging.getLogger(__name__)

#: synthetic images scored when --images is not given
DEFAULT_IMAGES = 50


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate the oracle, a checkpoint or saved predictions",
                       description="Keypoint AP/AR (pycocotools COCOeval with the model's OKS sigmas).")
    p.add_argument("--model", default="hand-body-nzl", help="keypoint model name or JSON file")
    p.add_argument("--dataset", default="synthetic", help="dataset name (default: the synthetic world)")
    p.add_argument("--preset", default="bench", help="synthetic preset (default: bench)")
    p.add_argument("--split", default="val", choices=("train", "val"), help="synthetic split")
    p.add_argument("--images", type=positive_int, default=DEFAULT_IMAGES,
                   help=f"number of synthetic images (default {DEFAULT_IMAGES}; the network takes about a second "
                        f"per image on a CPU)")
    p.add_argument("--annotations", help="ground-truth file or folder of a real dataset (see datasets/README.md)")
    p.add_argument("--format", help="format of --annotations (detected when omitted)")
    p.add_argument("--oracle", action="store_true", help="encode the ground truth to fields and decode them")
    p.add_argument("--checkpoint", help="evaluate this trained checkpoint (runs the network on the images)")
    p.add_argument("--predictions", metavar="FILE_OR_DIR",
                   help="score saved predictions: a COCO results file, or `pifhands predict` JSON files")
    p.add_argument("--long-edge", type=positive_int, default=None,
                   help="with --checkpoint: resize images to this long edge")
    p.add_argument("--device", type=device_name, default="cpu", help="with --checkpoint: torch device")
    p.add_argument("--oracle-noise", type=nonnegative_float, nargs="?", default=0.0, const=DEFAULT_NOISE, metavar="S",
                   help=f"add noise of strength S to the oracle fields (S defaults to {DEFAULT_NOISE}): "
                        "confidence speckle, offset jitter and a low background level")
    p.add_argument("--stride", type=positive_int, default=8, help="field stride for the oracle")
    p.add_argument("--output", help="write the statistics as JSON to this file")
    p.add_argument("--plots", metavar="DIR", help="write PCK curves and per-joint bars (PNG) to this folder")
    p.add_argument("--protocol", choices=("coco-wholebody", "coco", "mpii-pckh", "hand-pck", "oks-handbox"),
                   help="evaluation protocol (docs/evaluation.md; default: the one the dataset's authors publish with)")
    add_decoder_arguments(p)
    add_hand_zoom_argument(p)
    add_progress_argument(p)
    p.set_defaults(func=run)


def load_eval_samples(args: argparse.Namespace, with_images: bool = False):
    """Ground truth: a real dataset's annotations (--annotations) or the synthetic world.

    Returns samples, or (image loader, sample) pairs with `with_images` (images are read lazily).
    """
    if args.annotations:
        from pifhands._util.image_io import read_image
        from pifhands.datasets.registry import image_path

        samples = labelled_samples(args, args.model, what=f"{args.model} ")
        if with_images:
            return [((lambda s=s: read_image(image_path(s))), s) for s in samples]
        return samples
    synthetic = synthetic_world(args)
    pairs = [((lambda im=im: im), s) for im, s in synthetic.iter_samples(args.preset, args.split, args.images, args.model)]
    return pairs if with_images else [s for _, s in pairs]


def read_predictions(path: str, model: str, ids_by_name: dict[str, int] | None = None) -> dict[int, list]:
    """Predictions per image id from a COCO results file or a folder/file of `pifhands predict` JSON.

    A `pifhands predict` record names its image (`file_name`); where that name is in
    `ids_by_name` (the ground truth's image file names, without folders), the record belongs to
    that image whatever number its file name holds (MPII, say, numbers images by order, not by
    name). COCO results entries, and records of unknown names, go by their `image_id`.
    """
    import json

    from pifhands.inference.outputs import detection_annotations

    root = Path(path)
    if not root.exists():
        raise UserError(f"predictions {path} do not exist")
    files = sorted(root.rglob("*.json")) if root.is_dir() else [root]
    out: dict[int, list] = {}
    for f in files:
        try:
            data = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise UserError(f"cannot read predictions {f}: {exc}") from None
        records = data if isinstance(data, list) else [data]
        for rec in records:
            detections = rec.get("annotations") if isinstance(rec, dict) and "annotations" in rec else [rec]
            named = None
            if isinstance(rec, dict) and "annotations" in rec and ids_by_name and rec.get("file_name") in ids_by_name:
                named = ids_by_name[rec["file_name"]]
            for d in detections:
                if not isinstance(d, dict) or "keypoints" not in d or (d.get("image_id") is None and named is None):
                    raise UserError(f"{f}: not a COCO results entry (needs image_id, keypoints, score): {str(d)[:80]}")
                out.setdefault(named if named is not None else int(d["image_id"]), []).extend(
                    detection_annotations(d, model, source=str(f)))  # NaN/inf and wrong lengths checked
            if named is not None:
                out.setdefault(named, [])
            elif isinstance(rec, dict) and "annotations" in rec and rec.get("image_id") is not None:
                out.setdefault(int(rec["image_id"]), [])
    return out


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pifhands.evaluation.oracle import run_oracle
    from pifhands.skeletons import get_model

    modes = [m for m in ("oracle", "checkpoint", "predictions") if getattr(args, m)]
    if len(modes) != 1:
        raise UserError("say what to evaluate, one of: --oracle, --checkpoint C, --predictions FILE_OR_DIR")
    if args.checkpoint:
        return run_checkpoint(args)
    model = get_model(args.model).name if not args.model.endswith(".json") else args.model
    if args.predictions and args.annotations and args.protocol in (None, "coco-wholebody", "coco"):
        from pifhands.evaluation.protocols import format_protocol, score_results_file
        from pifhands.evaluation.protocols.wholebody import is_official_results
        if is_official_results(args.predictions, args.protocol):
            stats = score_results_file(args.annotations, args.predictions, args.protocol)  # official format
            print(format_protocol(stats))
            _write(args, stats)
            return 0
    if args.predictions:
        return run_predictions(args, model)
    samples = load_eval_samples(args)
    # thresholds: the decoder's defaults, then the command line. The recipes' per-dataset
    # thresholds describe trained networks' fields, not the oracle's (whose confidences are 1)
    decoder_config = decoder_config_from_args(args)
    predictions: dict = {}
    stats = run_oracle(samples, model, FieldConfig(stride=args.stride), decoder_config, noise=args.oracle_noise,
                       progress=lambda it: tqdm(it, desc="oracle", unit="img", disable=args.no_progress), predictions_out=predictions)
    stats.update({"dataset": args.dataset, "preset": args.preset, "split": args.split,
                  "decoder_config": decoder_config.to_dict()})
    print_table([(k, stats.get(k, "-")) for k in SUMMARY_KEYS + ("decoder_ms_median",)],
                title=f"oracle {model} on {args.dataset}/{args.preset} ({len(samples)} images, noise {args.oracle_noise})")
    stats["metrics"] = report_metrics(args, samples, predictions, model,
                                      {"network_ms_per_image": 0.0, "decoder_ms_per_image": stats["decoder_ms_mean"],
                                       "decoder_ms_median": stats["decoder_ms_median"]})
    _write(args, stats)
    return 0


SUMMARY_KEYS = ("AP", "AP50", "AP75", "AR", "AP_small", "AP_large", "n_gt", "n_predictions")


def run_checkpoint(args: argparse.Namespace) -> int:
    """Run a checkpoint's network on the evaluation images, decode, score."""
    from tqdm import tqdm

    from pifhands.evaluation.coco import evaluate_oks
    from pifhands.evaluation.networks import predict_pairs
    from pifhands.inference.predictor import Predictor

    meta = checkpoint_meta(args.checkpoint)
    if args.model != meta["keypoint_model"]:
        LOG.info("evaluating the checkpoint's keypoint model %s", meta["keypoint_model"])
        args.model = meta["keypoint_model"]
    # thresholds: the command line, then the checkpoint's recipe for this dataset
    decoder = decoder_config_from_args(args, meta.get("config") or {}, args.dataset)
    predictor = Predictor(args.checkpoint, decoder=decoder, long_edge=args.long_edge, device=args.device,
                          hand_zoom=args.hand_zoom)
    model = predictor.model.name
    pairs = load_eval_samples(args, with_images=True)
    done = predict_pairs(predictor, ((load(), sample) for load, sample in tqdm(pairs, desc="eval", unit="img", disable=args.no_progress)))
    samples, predictions = done.samples, done.predictions
    n = max(1, len(samples))
    stats = dict(evaluate_oks(samples, predictions, model))
    stats.update({"checkpoint": str(args.checkpoint), "model": model, "dataset": args.dataset, "images": len(samples),
                  "network_ms_per_image": 1e3 * done.network_seconds / n,
                  "decoder_ms_per_image": 1e3 * done.decoder_seconds / n,
                  "hand_zoom": predictor.hand_zoom is not None,
                  "zoom_ms_per_image": 1e3 * done.zoom_seconds / n,
                  "decoder_config": predictor.decoder_config.to_dict()})
    shown = SUMMARY_KEYS + ("network_ms_per_image", "decoder_ms_per_image") + (
        ("zoom_ms_per_image",) if predictor.hand_zoom is not None else ())
    print_table([(k, stats.get(k, "-")) for k in shown],
                title=f"{args.checkpoint} on {args.dataset} ({len(samples)} images)")
    stats["metrics"] = report_metrics(args, samples, predictions, model,
                                      {"network_ms_per_image": stats["network_ms_per_image"],
                                       "decoder_ms_per_image": stats["decoder_ms_per_image"]})
    _write(args, stats)
    return 0


def run_predictions(args: argparse.Namespace, model: str) -> int:
    """Re-score saved predictions against the ground truth."""
    from pifhands.evaluation.coco import evaluate_oks

    samples = load_eval_samples(args)
    names: dict[str, list[int]] = {}
    for s in samples:
        if s.file_name:
            names.setdefault(Path(s.file_name).name, []).append(int(s.image_id))
    predictions = read_predictions(args.predictions, model, {k: v[0] for k, v in names.items() if len(v) == 1})
    ids = {s.image_id for s in samples}
    unknown = sorted(set(predictions) - ids)
    if unknown:
        LOG.warning("%d predicted image ids are not in the ground truth (first: %s); they are ignored",
                    len(unknown), unknown[0])
    predictions = {k: v for k, v in predictions.items() if k in ids}
    stats = dict(evaluate_oks(samples, predictions, model))
    stats.update({"predictions": str(args.predictions), "model": model, "dataset": args.dataset,
                  "images": len(samples), "images_with_predictions": len(predictions)})
    print_table([(k, stats.get(k, "-")) for k in SUMMARY_KEYS], title=f"{args.predictions} against {args.dataset}")
    stats["metrics"] = report_metrics(args, samples, predictions, model)
    _write(args, stats)
    return 0


def _write(args: argparse.Namespace, stats: dict) -> None:
    """The statistics as JSON to --output, when given."""
    if args.output:
        write_json_atomic(args.output, stats)
        print(f"wrote {args.output}")


def report_metrics(args: argparse.Namespace, samples, predictions, model, timings=None) -> dict:
    """The per-dataset metric set (pifhands.evaluation.report) of predictions: printed, plotted with --plots."""
    from pifhands.evaluation.protocols import evaluate_protocol, format_protocol
    from pifhands.evaluation.report import format_report, save_plots, score_predictions

    metrics = score_predictions(samples, predictions, model, args.dataset, timings=timings)
    print(format_report(metrics))
    metrics["protocol"] = evaluate_protocol(getattr(args, "protocol", None), samples, predictions, model, args.dataset)
    print(format_protocol(metrics["protocol"]))
    if getattr(args, "plots", None):
        for path in save_plots(metrics, args.plots):
            print(f"wrote {path}")
    return metrics
