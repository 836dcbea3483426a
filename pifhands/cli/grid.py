"""`pifhands grid`: tune the decoder thresholds of a checkpoint on a dataset (the network runs once).

Also home of the helpers that `scan-scale` and `show-fields` share: the (image, sample) source
and the checkpoint / data arguments.
"""
from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from pifhands.errors import UserError

LOG = logging.getLogger(__name__)


# ---- shared helpers ---------------------------------------------------------------------------------
class PairSource:
    """Re-iterable (RGB image, Sample) pairs that counts the seconds spent producing them
    (image generation or reading), so that timings can leave them out."""

    def __init__(self, factory: Callable[[], Iterator[tuple[np.ndarray, Any]]], description: str = "") -> None:
        self.factory = factory
        self.description = description
        self.load_seconds = 0.0

    def __iter__(self):
        it = iter(self.factory())
        while True:
            t0 = time.perf_counter()
            try:
                item = next(it)
            except StopIteration:
                self.load_seconds += time.perf_counter() - t0
                return
            self.load_seconds += time.perf_counter() - t0
            yield item


def add_data_arguments(p: argparse.ArgumentParser, images: int = 50, split: str = "val") -> None:
    g = p.add_argument_group("data")
    g.add_argument("--dataset", default="synthetic",
                   help="dataset name (default: the synthetic world); also selects decoder.<dataset> of the recipe")
    g.add_argument("--preset", default="bench", help="synthetic preset (default: bench)")
    g.add_argument("--split", default=split, choices=("train", "val"), help=f"synthetic split (default: {split})")
    g.add_argument("--images", type=int, default=images, help=f"number of images (default: {images})")
    g.add_argument("--annotations", help="ground-truth file or folder of a real dataset (see datasets/README.md)")
    g.add_argument("--format", help="format of --annotations (detected when omitted)")


def pair_source(args: argparse.Namespace, model) -> PairSource:
    """(image, sample) pairs of --annotations, or of the synthetic world, for keypoint model `model`."""
    n = max(1, int(args.images))
    if getattr(args, "annotations", None):
        from pifhands.datasets.registry import image_path, load_source
        from pifhands._util.image_io import read_image

        samples = load_source(args.dataset, args.annotations, model, fmt=args.format)
        samples = [s for s in samples if any(a.n_labelled for a in s.annotations)][:n]
        if not samples:
            raise UserError(f"{args.annotations} holds no labelled instance for dataset {args.dataset}")

        def real():
            for s in samples:
                yield read_image(image_path(s)), s

        return PairSource(real, f"{args.dataset} ({args.annotations})")
    if not args.dataset.startswith("synthetic"):
        raise UserError(f"name the ground truth of dataset {args.dataset!r} with --annotations FILE_OR_DIR, "
                        f"or use --dataset synthetic")
    from pifhands.synthetic import scene as synthetic

    if args.preset not in synthetic.PRESETS:
        raise UserError(f"unknown synthetic preset {args.preset!r}; choose one of {', '.join(synthetic.PRESETS)}")
    return PairSource(lambda: synthetic.iter_samples(args.preset, args.split, n, model),
                      f"synthetic/{args.preset}/{args.split}")


def checkpoint_recipe(path: str) -> dict[str, Any]:
    from pifhands.network.checkpoint import read_checkpoint

    return dict(read_checkpoint(path)["meta"].get("config") or {})


def base_decoder_config(model: str, dataset: str, checkpoint_config: dict[str, Any] | None = None):
    """The recipe's decoder settings for this model and dataset (configs/<model>.json, else the
    checkpoint's stored recipe): `decoder.default` updated by `decoder.<dataset>`."""
    from pifhands.decoder import DecoderConfig
    from pifhands.training.recipe_files import decoder_settings, read_recipe, recipe_file

    recipe = read_recipe(model) if recipe_file(model).is_file() else dict(checkpoint_config or {})
    settings = decoder_settings(recipe, dataset)
    known = set(DecoderConfig.__dataclass_fields__)
    return DecoderConfig().updated(**{k: v for k, v in settings.items() if k in known})


def add_checkpoint_arguments(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument("--checkpoint", required=required, help="pifhands checkpoint (.pt)")
    p.add_argument("--long-edge", type=int, help="resize images so that the longer side has this many pixels")
    p.add_argument("--scale", type=float, help="resize factor (default: the recipe's augment.base_scale)")
    p.add_argument("--device", default="cpu", help="torch device (default: cpu)")
    p.add_argument("--threads", type=int, help="torch CPU threads")


def set_threads(args: argparse.Namespace) -> None:
    if getattr(args, "threads", None):
        import torch

        torch.set_num_threads(int(args.threads))


# ---- the command ----------------------------------------------------------------------------------
def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("grid", help="grid search of the decoder thresholds (the network runs once per image)",
                       description="Decode cached network fields with every combination of seed, instance and "
                                   "keypoint thresholds; write a CSV/JSON table (AP, AR, duplicate and miss "
                                   "rates), heatmaps, and the recommended combination.")
    add_checkpoint_arguments(p, required=False)
    p.add_argument("--oracle", type=float, nargs="?", const=1.0, default=None, metavar="NOISE",
                   help="tune on the oracle's fields (ground truth encoded, with noise NOISE, default 1.0) "
                        "instead of a checkpoint's")
    p.add_argument("--oracle-jitter", type=float, default=0.0, metavar="PX",
                   help="with --oracle: move every regressed position by Gaussian noise of PX pixels")
    p.add_argument("--oracle-dim", type=float, default=1.0, metavar="LOW",
                   help="with --oracle: scale each image's confidences by a factor drawn log-uniformly from [LOW, 1]")
    p.add_argument("--model", help="keypoint model for --oracle (default: hand)")
    add_data_arguments(p)
    g = p.add_argument_group("grid")
    g.add_argument("--seed-threshold", type=float, nargs="+", metavar="T", help="seed thresholds to try")
    g.add_argument("--instance-threshold", type=float, nargs="+", metavar="T", help="instance thresholds to try")
    g.add_argument("--keypoint-threshold", type=float, nargs="+", metavar="T",
                   help="keypoint thresholds to try (default: the recipe's one value)")
    g.add_argument("--cif-threshold", type=float, help="fixed CIF vote threshold (default: the recipe's)")
    g.add_argument("--caf-threshold", type=float, help="fixed CAF threshold (default: the recipe's)")
    g.add_argument("--exact", action="store_true",
                   help="decode every combination directly (slower; the default shares one decoding per "
                        "seed threshold between instance and keypoint thresholds, with the same result)")
    g.add_argument("--parts", action="store_true", help="also AP per part of the keypoint model")
    g.add_argument("--tie-tolerance", type=float, default=None, metavar="AP",
                   help="AP difference that counts as a tie for the recommendation (default 0.001)")
    g.add_argument("--no-baseline", action="store_true",
                   help="do not time one plain evaluation for comparison")
    g.add_argument("--write-config", action="store_true",
                   help="store the recommended thresholds in the recipe under decoder.<dataset>")
    g.add_argument("--recipe-file", help="recipe to write with --write-config (default: configs/<model>.json)")
    c = p.add_argument_group("field cache")
    c.add_argument("--cache-dir", help="keep the fields in this folder and reuse them on the next run")
    c.add_argument("--cache-precision", choices=("float16", "float32"), default="float16")
    c.add_argument("--memory-limit-mb", type=float, default=512.0,
                   help="fields kept in memory before they go to a temporary folder (default 512)")
    p.add_argument("--out", help="output folder (default: grid-<model>-<dataset>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def _progress(args, desc: str, unit: str):
    from tqdm import tqdm

    return lambda total: tqdm(total=total, desc=desc, unit=unit, disable=args.no_progress, dynamic_ncols=True)


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pifhands.evaluation import grid as G
    from pifhands.evaluation.fieldcache import FieldCache, fill_from_oracle, fill_from_predictor, fingerprint_for
    from pifhands.skeletons import get_model

    if (args.checkpoint is None) == (args.oracle is None):
        raise UserError("give either --checkpoint CHECKPOINT or --oracle [NOISE]")
    set_threads(args)
    ckpt_config: dict[str, Any] = {}
    if args.checkpoint:
        ckpt_config = checkpoint_recipe(args.checkpoint)
        from pifhands.network.checkpoint import read_checkpoint

        model_name = read_checkpoint(args.checkpoint)["meta"]["keypoint_model"]
    else:
        model_name = get_model(args.model or "hand").name
    base = base_decoder_config(model_name, args.dataset, ckpt_config)
    base = base.updated(cif_threshold=args.cif_threshold, caf_threshold=args.caf_threshold)
    spec = G.GridSpec(tuple(args.seed_threshold or (base.seed_threshold,)),
                      tuple(args.instance_threshold or (base.instance_threshold,)),
                      tuple(args.keypoint_threshold or (base.keypoint_threshold,)))
    out = Path(args.out or f"grid-{model_name}-{args.dataset}")
    pairs = pair_source(args, model_name)
    tolerance = G.TIE_TOLERANCE if args.tie_tolerance is None else float(args.tie_tolerance)

    # one plain evaluation, for the cost comparison
    baseline: dict[str, Any] | None = None
    if not args.no_baseline:
        baseline = _plain_evaluation(args, pairs, base, model_name)
        print(f"one plain evaluation ({baseline['images']} images, recipe thresholds seed {base.seed_threshold:g} "
              f"instance {base.instance_threshold:g} keypoint {base.keypoint_threshold:g}): AP {baseline['AP']:.3f}, "
              f"{baseline['seconds']:.2f} s")

    # the grid: fields once, decoding per combination
    t_start = time.perf_counter()
    load0 = pairs.load_seconds
    if args.checkpoint:
        from pifhands.inference.predictor import Predictor

        predictor = Predictor(args.checkpoint, long_edge=args.long_edge, scale=args.scale, device=args.device)
        fingerprint = fingerprint_for(args.checkpoint, args.long_edge, predictor.scale)
        stride = predictor.net.stride
    else:
        predictor = None
        fingerprint = {"oracle_noise": args.oracle, "jitter": args.oracle_jitter, "dim": args.oracle_dim}
        stride = 8
    if args.cache_dir:
        fingerprint["data"] = {"source": pairs.description, "images": args.images}
    cache = FieldCache(model_name, stride, directory=args.cache_dir, dtype=np.dtype(args.cache_precision),
                       memory_limit=int(args.memory_limit_mb * 2 ** 20), fingerprint=fingerprint)
    try:
        t0 = time.perf_counter()
        if predictor is not None:
            samples = fill_from_predictor(cache, predictor, pairs,
                                          progress=lambda it: tqdm(it, desc="network", unit="img",
                                                                   total=args.images, disable=args.no_progress))
        else:
            samples = fill_from_oracle(cache, [s for _, s in pairs], noise=float(args.oracle),
                                       jitter=args.oracle_jitter, dim=args.oracle_dim)
        t_fields = time.perf_counter() - t0 - (pairs.load_seconds - load0)
        if not samples:
            raise UserError("no images to evaluate")
        try:
            result = G.run_grid(cache, samples, spec, base, exact=args.exact, parts=args.parts,
                                progress=_progress(args, "grid", "combination"))
        except ValueError as exc:
            raise UserError(str(exc)) from None
        fields_info = {"entries": len(cache), "reused": cache.reused, "on_disk": cache.disk_entries,
                       "memory_bytes": cache.memory_bytes, "precision": cache.dtype.name,
                       "folder": str(cache.directory) if args.cache_dir else None}
    finally:
        cache.close()
    t_grid = time.perf_counter() - t_start - (pairs.load_seconds - load0)

    recommended = G.recommend(result["rows"], tolerance=tolerance)
    result.update({
        "model": model_name, "dataset": args.dataset, "data": pairs.description, "checkpoint": args.checkpoint,
        "oracle": None if args.oracle is None else {"noise": args.oracle, "jitter": args.oracle_jitter,
                                                    "dim": args.oracle_dim},
        "long_edge": args.long_edge,
        "scale": predictor.scale if predictor is not None else None,
        "spec": {"seed_threshold": list(spec.seed_thresholds), "instance_threshold": list(spec.instance_thresholds),
                 "keypoint_threshold": list(spec.keypoint_thresholds)},
        "recommended": recommended, "rule": G.recommendation_rule(tolerance),
        "tradeoff": G.tradeoff_summary(result["rows"]), "field_cache": fields_info,
    })
    result["timing"].update({"fields_seconds": t_fields, "grid_seconds": t_grid,
                             "data_loading_seconds_excluded": pairs.load_seconds})
    if baseline is not None:
        result["baseline"] = baseline
        result["timing"]["plain_evaluation_seconds"] = baseline["seconds"]
        result["timing"]["grid_over_evaluation"] = t_grid / max(baseline["seconds"], 1e-9)

    print(G.format_grid(result["rows"], recommended))
    print(f"recommended: seed {recommended['seed_threshold']:g}, instance {recommended['instance_threshold']:g}, "
          f"keypoint {recommended['keypoint_threshold']:g} (AP {recommended['AP']:.3f}); rule: {result['rule']}")
    tr = result["tradeoff"]
    print(f"duplicates {100 * tr['lowest']['duplicate_rate']:.1f}% at the lowest thresholds, "
          f"{100 * tr['highest']['duplicate_rate']:.1f}% at the highest; misses "
          f"{100 * tr['lowest']['miss_rate']:.1f}% -> {100 * tr['highest']['miss_rate']:.1f}%")
    tm = result["timing"]
    line = (f"grid of {len(spec)} combinations on {result['images']} images: {t_grid:.2f} s (fields {t_fields:.2f} s, "
            f"{result['decodings']} decodings {tm['decode_seconds']:.2f} s, metrics {tm['metric_seconds']:.2f} s)")
    if baseline is not None:
        line += f"; one plain evaluation {baseline['seconds']:.2f} s; ratio {tm['grid_over_evaluation']:.2f}x"
    print(line)
    for path in G.write_outputs(result, out):
        print(f"wrote {path}")
    if args.write_config:
        from pifhands.training.recipe_files import recipe_file

        target = Path(args.recipe_file) if args.recipe_file else recipe_file(model_name)
        settings = {k: recommended[k] for k in G.THRESHOLD_KEYS}
        try:
            G.write_recipe_decoder(target, args.dataset, settings)
        except (ValueError, RuntimeError, OSError) as exc:
            raise UserError(f"cannot update {target}: {exc}") from None
        print(f"wrote decoder.{args.dataset} = {settings} to {target}")
    return 0


def _plain_evaluation(args, pairs: PairSource, base, model_name: str) -> dict[str, Any]:
    """Time one ordinary evaluation: checkpoint loading, network, decoding and OKS AP/AR
    (overall and per part, as `evaluate_predictor` computes them), without data loading."""
    load0 = pairs.load_seconds
    t0 = time.perf_counter()
    if args.checkpoint:
        from pifhands.inference.predictor import Predictor, evaluate_predictor

        predictor = Predictor(args.checkpoint, decoder=base, long_edge=args.long_edge, scale=args.scale,
                              device=args.device)
        try:
            stats = evaluate_predictor(predictor, pairs)
        except ValueError as exc:
            raise UserError(str(exc)) from None
        info = {"network_seconds_per_image": stats["network_seconds_per_image"],
                "decoder_seconds_per_image": stats["decoder_seconds_per_image"]}
    else:
        from pifhands.decoder import CompositeFieldDecoder
        from pifhands.evaluation.coco import evaluate_oks
        from pifhands.evaluation.fieldcache import FieldCache, decode_entry, fill_from_oracle
        from pifhands.skeletons import get_model

        with FieldCache(model_name, 8) as cache:
            samples = fill_from_oracle(cache, [s for _, s in pairs], noise=float(args.oracle),
                                       jitter=args.oracle_jitter, dim=args.oracle_dim)
            decoder = CompositeFieldDecoder(model_name, 8, base)
            t1 = time.perf_counter()
            predictions = {int(s.image_id): decode_entry(cache, s.image_id, decoder) for s in samples}
            t_dec = time.perf_counter() - t1
        try:
            stats = evaluate_oks(samples, predictions, model_name)
        except ValueError as exc:
            raise UserError(str(exc)) from None
        for idx in get_model(model_name).parts.values():  # as evaluate_predictor does
            try:
                evaluate_oks(samples, predictions, model_name, keypoints=list(idx))
            except ValueError:
                pass
        stats["n_images"] = len(samples)
        info = {"decoder_seconds_per_image": t_dec / max(1, len(samples))}
    seconds = time.perf_counter() - t0 - (pairs.load_seconds - load0)
    return {"seconds": seconds, "AP": stats["AP"], "AR": stats["AR"], "images": stats["n_images"],
            "decoder": base.to_dict(), **info}
