"""`pifhands eval`: score the oracle, a checkpoint or saved predictions against ground truth."""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from pifhands._util.outputs_guard import check_folder, claim_outputs, record_written
from pifhands.errors import UserError
from pifhands.evaluation.oracle import DEFAULT_NOISE
from pifhands.evaluation.report import eval_stats, official_summary
from pifhands.fields.meta import FieldConfig
from pifhands.cli.common import (add_data_root_argument, add_decoder_arguments, add_hand_zoom_argument, command_inputs,
                                 add_progress_argument, checkpoint_meta, data_root_folder, data_root_records,
                                 decoder_config_from_args, device_name, hand_zoom_setting, labelled_samples,
                                 nonnegative_float, positive_int, synthetic_world, uses_data_root,
                                 write_json_atomic)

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
    add_data_root_argument(p)
    p.add_argument("--format", help="format of --annotations (detected when omitted)")
    p.add_argument("--oracle", action="store_true", help="encode the ground truth to fields and decode them")
    p.add_argument("--checkpoint", help="evaluate this trained checkpoint (runs the network on the images)")
    p.add_argument("--predictions", metavar="FILE_OR_DIR",
                   help="score saved predictions: a COCO results file, or `pifhands predict` JSON files; only "
                        "the ground-truth images they name are scored (the count left out is printed)")
    p.add_argument("--all-images", action="store_true",
                   help="with --predictions: score every ground-truth image, those without a prediction record "
                        "as misses")
    p.add_argument("--long-edge", type=positive_int, default=None,
                   help="with --checkpoint: resize images to this long edge")
    p.add_argument("--device", type=device_name, default="cpu", help="with --checkpoint: torch device")
    p.add_argument("--backend", default="torch", choices=("torch", "onnxruntime"),
                   help="with --checkpoint: what runs the network (the hand zoom stays in PyTorch)")
    p.add_argument("--onnx", metavar="FILE", help="with --backend onnxruntime: the exported model "
                                                  "(default: the checkpoint exported in memory)")
    p.add_argument("--oracle-noise", type=nonnegative_float, nargs="?", default=0.0, const=DEFAULT_NOISE, metavar="S",
                   help=f"add noise of strength S to the oracle fields (S defaults to {DEFAULT_NOISE}): "
                        "confidence speckle, offset jitter and a low background level")
    p.add_argument("--stride", type=positive_int, default=8, help="field stride for the oracle")
    p.add_argument("--output", help="write the statistics as JSON to this file")
    p.add_argument("--plots", metavar="DIR", help="write PCK curves and per-joint bars (PNG) to this folder")
    p.add_argument("--protocol", choices=("coco-wholebody", "coco", "mpii-pckh", "hand-pck", "oks-handbox"),
                   help="evaluation protocol (docs/evaluation.md; default: the one the dataset's authors publish with)")
    _add_3d_arguments(p)
    add_decoder_arguments(p)
    add_hand_zoom_argument(p)
    add_progress_argument(p)
    p.set_defaults(func=run)


def _add_3d_arguments(p: argparse.ArgumentParser) -> None:
    """3D scores (docs/3d.md): the RGB-D synthetic world, or depth maps of a dataset's images."""
    from pifhands.cli.lift import add_lift_arguments

    p.add_argument("--rgbd", action="store_true",
                   help="the synthetic world with depth maps and 3D ground truth: predictions are lifted with the "
                        "depth and scored in 3D too (MPJPE, PCK-3D, AUC)")
    add_lift_arguments(p, required=False)
    p.add_argument("--lifter", metavar="L", help="a lifter file (pifhands train-lifter): its hand shapes judge the "
                                                 "depth readings of the lifted predictions (docs/3d.md)")


def _depth_source(args: argparse.Namespace):
    """A function giving (depth map mm, intrinsics) for a sample, or None: the RGB-D world's maps or --depth."""
    maps = getattr(args, "rgbd_depth", None)
    if maps is not None:
        return lambda s: maps[s.image_id]
    if getattr(args, "depth", None) is None and getattr(args, "intrinsics", None) is None:
        return None
    if args.depth is None or args.intrinsics is None:
        raise UserError("--depth and --intrinsics go together (depth maps and the camera that took them)")
    from pifhands.depth.camera import read_intrinsics
    from pifhands.depth.depth_io import read_depth
    from pifhands.depth.results import depth_file_for

    intr, folder = read_intrinsics(args.intrinsics), Path(args.depth)
    return lambda s: (read_depth(depth_file_for(Path(s.file_name).name, folder), intr.depth_scale_mm,
                                 size=(s.width, s.height) if s.width and s.height else None), intr)


def add_3d_scores(args: argparse.Namespace, stats: dict, samples, predictions: dict, model: str) -> None:
    """With 3D ground truth: lift the predictions (unless they carry 3D already) and score them in 3D."""
    from pifhands.evaluation.depth3d import format_3d, has_3d_ground_truth, has_3d_predictions, score_3d

    source = _depth_source(args)
    if not has_3d_ground_truth(samples):
        if source is not None:
            LOG.warning("the ground truth has no 3D joints (keypoints_3d): no 3D scores")
        return
    if not has_3d_predictions(predictions):
        if source is None:
            LOG.warning("3D ground truth but predictions without 3D: give --depth and --intrinsics to lift them")
            return
        from pifhands.cli.lift import lift_config_from_args, lifter_prior
        from pifhands.depth.results import lift_annotations

        config = lift_config_from_args(args)
        prior = lifter_prior(getattr(args, "lifter", None))
        by_id = {s.image_id: s for s in samples}
        for image_id, anns in list(predictions.items()):
            if image_id in by_id and anns:
                depth, intr = source(by_id[image_id])
                predictions[image_id] = lift_annotations(anns, depth, intr, config, prior=prior)
    report = score_3d(samples, predictions, model)
    print(format_3d(report))
    stats["metrics_3d"] = report


def _rgbd_pairs(args: argparse.Namespace):
    """(image loader, sample) pairs of the RGB-D world; its depth maps kept in `args.rgbd_depth` by image id."""
    from pifhands.synthetic.config import get_preset
    from pifhands.synthetic.depth import generate_rgbd_scene, rgbd_to_sample

    cfg = get_preset(args.preset)
    base = cfg.split_seed(args.split)
    pairs, args.rgbd_depth = [], {}
    for i in range(args.images):
        rgbd = generate_rgbd_scene(cfg, (base, i))
        sample = rgbd_to_sample(rgbd, args.model, image_id=i + 1, file_name=f"{i:06d}.jpg")
        args.rgbd_depth[sample.image_id] = (rgbd.depth_mm.astype(np.float32), rgbd.intrinsics)
        pairs.append(((lambda im=rgbd.scene.image: im), sample))
    return pairs


def load_eval_samples(args: argparse.Namespace, with_images: bool = False):
    """Ground truth: a real dataset's annotations (--annotations) or the synthetic world.

    Returns samples, or (image loader, sample) pairs with `with_images` (images are read lazily).
    """
    root = uses_data_root(args)
    if getattr(args, "rgbd", False):
        if args.annotations or getattr(args, "data_root", None) or args.dataset != "synthetic":
            raise UserError("--rgbd is the synthetic RGB-D world; "
                            "for a dataset's depth maps give --depth and --intrinsics")
        pairs = _rgbd_pairs(args)
        return pairs if with_images else [s for _, s in pairs]
    if args.annotations:
        from pifhands._util.image_io import read_image
        from pifhands.datasets.registry import image_path

        samples = labelled_samples(args, args.model, what=f"{args.model} ")
        if with_images:
            return [((lambda s=s: read_image(image_path(s))), s) for s in samples]
        return samples
    if root:
        from pifhands._util.image_io import read_image

        records = data_root_records(args, args.model)
        return [((lambda p=p: read_image(p)), s) for p, s in records] if with_images else [s for _, s in records]
    synthetic = synthetic_world(args)
    pairs = [((lambda im=im: im), s)
             for im, s in synthetic.iter_samples(args.preset, args.split, args.images, args.model)]
    return pairs if with_images else [s for _, s in pairs]


def _annotation_file(args: argparse.Namespace) -> str | None:
    """The ground-truth file of an official results file: --annotations, else the one of --dataset's --split in
    the data root (None where there is not exactly one)."""
    if args.annotations:
        return args.annotations
    if not uses_data_root(args):
        return None
    from pifhands.datasets.registry import split_annotations

    try:
        found = split_annotations(args.dataset, data_root_folder(args), args.split)
    except (FileNotFoundError, UserError):
        return None
    return str(found[0][0]) if len(found) == 1 else None


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pifhands.evaluation.oracle import run_oracle
    from pifhands.skeletons import get_model

    modes = [m for m in ("oracle", "checkpoint", "predictions") if getattr(args, m)]
    if len(modes) != 1:
        raise UserError("say what to evaluate, one of: --oracle, --checkpoint C, --predictions FILE_OR_DIR")
    claim_eval_outputs(args)
    if args.checkpoint:
        return run_checkpoint(args)
    model = get_model(args.model).name if not args.model.endswith(".json") else args.model
    if args.predictions and Path(args.predictions).is_file() and args.protocol in (None, "coco-wholebody", "coco"):
        from pifhands.evaluation.protocols.wholebody import is_official_results

        annotations = _annotation_file(args)
        if annotations and is_official_results(args.predictions, args.protocol):
            return run_official_results(args, annotations)
    if args.predictions:
        return run_predictions(args, model)
    samples = load_eval_samples(args)
    # thresholds: the decoder's defaults, then the command line. The recipes' per-dataset
    # thresholds describe trained networks' fields, not the oracle's (whose confidences are 1)
    decoder_config = decoder_config_from_args(args)
    predictions: dict = {}
    summary = run_oracle(samples, model, FieldConfig(stride=args.stride), decoder_config, noise=args.oracle_noise,
                         progress=lambda it: tqdm(it, desc="oracle", unit="img", disable=args.no_progress),
                         predictions_out=predictions)
    print(f"oracle {model} on {args.dataset}/{args.preset} ({len(samples)} images, noise {args.oracle_noise})")
    metrics = report_metrics(args, samples, predictions, model,
                             {"network_ms_per_image": 0.0, "decoder_ms_per_image": summary["decoder_ms_mean"],
                              "decoder_ms_median": summary["decoder_ms_median"]})
    stats = eval_stats(summary, metrics, dataset=args.dataset, preset=args.preset, split=args.split,
                       decoder_config=decoder_config.to_dict())
    add_3d_scores(args, stats, samples, predictions, model)
    _write(args, stats)
    return 0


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
                          hand_zoom=hand_zoom_setting(args), backend=args.backend, onnx_model=args.onnx)
    model = predictor.model.name
    pairs = load_eval_samples(args, with_images=True)
    done = predict_pairs(predictor, ((load(), sample) for load, sample in tqdm(pairs, desc="eval", unit="img",
                                                                               disable=args.no_progress)))
    samples, predictions = done.samples, done.predictions
    n = max(1, len(samples))
    stats = dict(evaluate_oks(samples, predictions, model))
    context = {"checkpoint": str(args.checkpoint), "backend": args.backend, "model": model, "dataset": args.dataset,
               "images": len(samples)}
    stats.update({
                  "network_ms_per_image": 1e3 * done.network_seconds / n,
                  "decoder_ms_per_image": 1e3 * done.decoder_seconds / n,
                  "hand_zoom": predictor.hand_zoom is not None,
                  "zoom_ms_per_image": 1e3 * done.zoom_seconds / n,
                  "decoder_config": predictor.decoder_config.to_dict()})
    print(f"{args.checkpoint} on {args.dataset} ({len(samples)} images)")
    timings = {k: stats[k] for k in ("network_ms_per_image", "decoder_ms_per_image")}
    if predictor.hand_zoom is not None:
        timings["zoom_ms_per_image"] = stats["zoom_ms_per_image"]
    metrics = report_metrics(args, samples, predictions, model, timings)
    stats = eval_stats(stats, metrics, **context)
    add_3d_scores(args, stats, samples, predictions, model)
    _write(args, stats)
    return 0


def run_predictions(args: argparse.Namespace, model: str) -> int:
    """Re-score saved predictions (a file or a folder of them, `annotations.prediction`) against the ground truth."""
    from pifhands.annotations.prediction import read_annotations
    from pifhands.evaluation.coco import evaluate_oks

    samples = load_eval_samples(args)
    predictions = read_annotations(args.predictions, model, samples)
    ids = {s.image_id for s in samples}
    unknown = sorted(set(predictions) - ids)
    if unknown:
        LOG.warning("%d predicted image ids are not in the ground truth (first: %s); they are ignored",
                    len(unknown), unknown[0])
    predictions = {k: v for k, v in predictions.items() if k in ids}
    samples, unmatched = _matched_samples(args, samples, predictions)
    summary = evaluate_oks(samples, predictions, model)
    print(f"{args.predictions} against {args.dataset} ({len(samples)} images)")
    stats = eval_stats(summary, report_metrics(args, samples, predictions, model),
                       **_predictions_context(args, model, len(samples), len(predictions), unmatched))
    add_3d_scores(args, stats, samples, predictions, model)
    _write(args, stats)
    return 0


def _matched_samples(args: argparse.Namespace, samples: list, predictions: dict) -> tuple[list, int]:
    """The ground-truth images the predictions name (by `annotations.prediction`'s rule: the file name's
    stem, else the image_id), and how many others were left out; with --all-images, all of them (those
    without a prediction count as misses)."""
    named = [s for s in samples if s.image_id in predictions]
    left = len(samples) - len(named)
    if getattr(args, "all_images", False):
        if left:
            print(f"{left} of {len(samples)} ground-truth images have no prediction record: scored as misses "
                  f"(--all-images)")
        return samples, left
    if not named:
        raise UserError(f"the predictions in {args.predictions} name none of the {len(samples)} ground-truth images "
                        "(an image is matched by its file name's stem, else by the image_id the stem spells)")
    if left:
        print(f"scoring the {len(named)} ground-truth images the predictions name; {left} of {len(samples)} have no "
              f"prediction record and are left out (--all-images scores them as misses)")
    return named, left


def _predictions_context(args: argparse.Namespace, model: str | None, images: int | None,
                         with_predictions: int | None, without_predictions: int | None = None) -> dict:
    """What saved predictions were scored against (the same keys on both roads of `eval --predictions`;
    `images_without_predictions`: the ground-truth images no prediction record names)."""
    return {"predictions": str(args.predictions), "annotations": _annotation_file(args), "model": model,
            "dataset": args.dataset, "images": images, "images_with_predictions": with_predictions,
            "images_without_predictions": without_predictions}


def run_official_results(args: argparse.Namespace, annotations: str) -> int:
    """An official results file (COCO-WholeBody's or COCO's format) scored by its protocol; the stats file in
    the layout of every other road (`evaluation.report.eval_stats`)."""
    from pifhands.evaluation.protocols import format_protocol, score_results_file

    protocol = score_results_file(annotations, args.predictions, args.protocol)
    print(f"{args.predictions} against {args.dataset}")
    print(format_protocol(protocol))
    summary = official_summary(protocol)
    # image counts: null, the official evaluation does not give them (reading the ground truth again would)
    stats = eval_stats(summary, {"protocol": protocol}, **_predictions_context(args, None, None, None))
    _write(args, stats)
    return 0


def claim_eval_outputs(args: argparse.Namespace) -> None:
    """--output and --plots checked by the outputs rule (`_util.outputs_guard`) before anything is evaluated:
    neither an input nor a file pifhands did not write; not inside a predictions folder (read back as one)."""
    inputs = command_inputs(args)
    folder = args.predictions if args.predictions and Path(args.predictions).is_dir() else None
    claim_outputs([("--output", args.output)], inputs, inside=[("--predictions", folder)])
    if getattr(args, "plots", None):
        check_folder(args.plots, "--plots", inputs, patterns=["*.png"])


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
    protocol = metrics["protocol"]
    if protocol["protocol"] == "oks-handbox" and "results" in protocol and "error" not in metrics.get("oks", {}):
        # the same scoring as the OKS table above: not printed twice
        print(f"protocol oks-handbox ({protocol['chosen']}): the OKS table above (the stats file holds its "
              "figures under metrics.protocol)")
    else:
        print(format_protocol(protocol))
    if getattr(args, "plots", None):
        for path in record_written(args.plots, save_plots(metrics, args.plots)):
            print(f"wrote {path}")
    return metrics
