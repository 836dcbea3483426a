"""`pifhands grid`: tune the decoder thresholds of a checkpoint on a dataset (the network runs once)."""
from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from pifhands.cli.common import (PairSource, add_checkpoint_arguments, add_data_arguments, add_progress_argument,
                                 checkpoint_meta, fraction, nonnegative_float, pair_source, positive_float,
                                 set_threads)
from pifhands._util.outputs_guard import check_folder, check_outputs, record_written
from pifhands.cli.common import command_inputs
from pifhands.errors import RunFailure, UserError

LOG = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("grid", help="grid search of the decoder thresholds (the network runs once per image)",
                       description="Decode cached network fields with every combination of seed, instance and "
                                   "keypoint thresholds; write a CSV/JSON table (AP, AR, duplicate and miss "
                                   "rates), heatmaps, and the recommended combination. The grid scores the "
                                   "scene network's decoding, which these thresholds steer: a checkpoint's hand "
                                   "zoom network is not applied (pifhands eval scores the whole pipeline).")
    add_checkpoint_arguments(p, required=False)
    p.add_argument("--oracle", type=nonnegative_float, nargs="?", const=1.0, default=None, metavar="NOISE",
                   help="tune on the oracle's fields (ground truth encoded, with noise NOISE, default 1.0) "
                        "instead of a checkpoint's")
    p.add_argument("--oracle-jitter", type=nonnegative_float, default=0.0, metavar="PX",
                   help="with --oracle: move every regressed position by Gaussian noise of PX pixels")
    p.add_argument("--oracle-dim", type=fraction, default=1.0, metavar="LOW",
                   help="with --oracle: scale each image's confidences by a factor drawn log-uniformly from [LOW, 1]")
    p.add_argument("--model", help="keypoint model for --oracle (default: hand)")
    add_data_arguments(p)
    g = p.add_argument_group("grid")
    g.add_argument("--seed-threshold", type=fraction, nargs="+", metavar="T", help="seed thresholds to try")
    g.add_argument("--instance-threshold", type=fraction, nargs="+", metavar="T", help="instance thresholds to try")
    g.add_argument("--keypoint-threshold", type=fraction, nargs="+", metavar="T",
                   help="keypoint thresholds to try (default: the recipe's one value)")
    g.add_argument("--cif-threshold", type=fraction, help="fixed CIF vote threshold (default: the recipe's)")
    g.add_argument("--caf-threshold", type=fraction, help="fixed CAF threshold (default: the recipe's)")
    g.add_argument("--exact", action="store_true",
                   help="decode every combination directly (slower; the default shares one decoding per "
                        "seed threshold between instance and keypoint thresholds, with the same result)")
    g.add_argument("--parts", action="store_true", help="also AP per part of the keypoint model")
    g.add_argument("--tie-tolerance", type=nonnegative_float, default=None, metavar="AP",
                   help="AP difference that counts as a tie for the recommendation (default 0.001)")
    g.add_argument("--no-baseline", action="store_true",
                   help="do not time one plain evaluation for comparison")
    g.add_argument("--write-config", action="store_true",
                   help="store the recommended thresholds in the recipe under decoder.<dataset>")
    g.add_argument("--recipe-file", help="recipe to write with --write-config (default: configs/<model>.json)")
    c = p.add_argument_group("field cache")
    c.add_argument("--cache-dir", help="keep the fields in this folder and reuse them on the next run")
    c.add_argument("--cache-precision", choices=("float16", "float32"), default="float16")
    c.add_argument("--memory-limit-mb", type=positive_float, default=512.0,
                   help="fields kept in memory before they go to a temporary folder (default 512)")
    p.add_argument("--out", help="output folder (default: grid-<model>-<dataset>)")
    add_progress_argument(p)
    p.set_defaults(func=run)


def _progress(args, desc: str, unit: str):
    from tqdm import tqdm

    return lambda total: tqdm(total=total, desc=desc, unit=unit, disable=args.no_progress, dynamic_ncols=True)


def _model_and_base(args: argparse.Namespace) -> tuple[str, Any]:
    """The keypoint model, and the decoder settings the grid does not vary: the grid's own
    --cif/--caf-threshold > the checkpoint's stored recipe for --dataset (`stored_decoder_config`,
    as every road that decodes the checkpoint) > built-in. The oracle has no checkpoint: it takes
    the model's recipe file."""
    from pifhands.inference.thresholds import stored_decoder_config
    from pifhands.skeletons import get_model
    from pifhands.training.recipe import read_recipe

    if args.checkpoint:
        meta = checkpoint_meta(args.checkpoint)
        model_name, recipe = meta["keypoint_model"], dict(meta.get("config") or {})
    else:
        model_name = get_model(args.model or "hand").name
        recipe = read_recipe(model_name)
    overrides = {"cif_threshold": args.cif_threshold, "caf_threshold": args.caf_threshold}
    try:
        return model_name, stored_decoder_config(recipe, args.dataset, overrides)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def _grid_spec(args: argparse.Namespace, base):
    """The thresholds to combine; a list not given takes the recipe's one value."""
    from pifhands.evaluation.grid import GridSpec

    return GridSpec(tuple(args.seed_threshold or (base.seed_threshold,)),
                    tuple(args.instance_threshold or (base.instance_threshold,)),
                    tuple(args.keypoint_threshold or (base.keypoint_threshold,)))


def _open_cache(args: argparse.Namespace, pairs: PairSource, model_name: str):
    """The predictor (None for the oracle) and an empty or reusable field cache for its fields."""
    from pifhands.evaluation.fieldcache import FieldCache, fingerprint_for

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
    return predictor, cache


def _fill_cache(args: argparse.Namespace, cache, predictor, pairs: PairSource) -> list:
    """Fields of every image into the cache (the network's, or the oracle's); returns the samples."""
    from tqdm import tqdm

    from pifhands.evaluation.fieldcache import fill_from_oracle, fill_from_predictor

    if predictor is not None:
        return fill_from_predictor(cache, predictor, pairs,
                                   progress=lambda it: tqdm(it, desc="network", unit="img", total=args.images,
                                                            disable=args.no_progress))
    return fill_from_oracle(cache, [s for _, s in pairs], noise=float(args.oracle), jitter=args.oracle_jitter,
                            dim=args.oracle_dim)


def _cached_grid(args: argparse.Namespace, pairs: PairSource, model_name: str, spec, base):
    """Fields once, decoding per combination: (grid result, predictor, fields seconds, grid seconds)."""
    from pifhands.evaluation.grid import run_grid

    t_start = time.perf_counter()
    load0 = pairs.load_seconds
    predictor, cache = _open_cache(args, pairs, model_name)
    try:
        t0 = time.perf_counter()
        samples = _fill_cache(args, cache, predictor, pairs)
        t_fields = time.perf_counter() - t0 - (pairs.load_seconds - load0)
        if not samples:
            raise UserError("no images to evaluate")
        try:
            result = run_grid(cache, samples, spec, base, exact=args.exact, parts=args.parts,
                              progress=_progress(args, "grid", "combination"))
        except ValueError as exc:
            raise UserError(str(exc)) from None
        result["field_cache"] = {"entries": len(cache), "reused": cache.reused, "on_disk": cache.disk_entries,
                                 "memory_bytes": cache.memory_bytes, "precision": cache.dtype.name,
                                 "folder": str(cache.directory) if args.cache_dir else None}
    finally:
        cache.close()
    t_grid = time.perf_counter() - t_start - (pairs.load_seconds - load0)
    return result, predictor, t_fields, t_grid


def _describe(result: dict[str, Any], args: argparse.Namespace, model_name: str, pairs: PairSource, spec,
              predictor, tolerance: float) -> None:
    """Add the run's description, the recommendation and the trade-off to the grid result."""
    from pifhands.evaluation.grid import recommend, recommendation_rule, tradeoff_summary

    field_cache = result.pop("field_cache")
    result.update({
        "model": model_name, "dataset": args.dataset, "data": pairs.description, "checkpoint": args.checkpoint,
        "oracle": None if args.oracle is None else {"noise": args.oracle, "jitter": args.oracle_jitter,
                                                    "dim": args.oracle_dim},
        "long_edge": args.long_edge,
        "scale": predictor.scale if predictor is not None else None,
        "spec": {"seed_threshold": list(spec.seed_thresholds), "instance_threshold": list(spec.instance_thresholds),
                 "keypoint_threshold": list(spec.keypoint_thresholds)},
        "recommended": recommend(result["rows"], tolerance=tolerance), "rule": recommendation_rule(tolerance),
        "tradeoff": tradeoff_summary(result["rows"]), "field_cache": field_cache,
    })


def _add_timing(result: dict[str, Any], t_fields: float, t_grid: float, pairs: PairSource,
                baseline: dict[str, Any] | None) -> None:
    result["timing"].update({"fields_seconds": t_fields, "grid_seconds": t_grid,
                             "data_loading_seconds_excluded": pairs.load_seconds})
    if baseline is not None:
        result["baseline"] = baseline
        result["timing"]["plain_evaluation_seconds"] = baseline["seconds"]
        result["timing"]["grid_over_evaluation"] = t_grid / max(baseline["seconds"], 1e-9)


def _print_summary(result: dict[str, Any], baseline: dict[str, Any] | None) -> None:
    from pifhands.evaluation.grid import format_grid

    recommended = result["recommended"]
    print(format_grid(result["rows"], recommended))
    if recommended is None:
        print(nothing_found(result["rows"]))
    else:
        print(f"recommended: seed {recommended['seed_threshold']:g}, instance {recommended['instance_threshold']:g}, "
              f"keypoint {recommended['keypoint_threshold']:g} (AP {recommended['AP']:.3f}); rule: {result['rule']}")
    tr = result["tradeoff"]
    print(f"duplicates {100 * tr['lowest']['duplicate_rate']:.1f}% at the lowest thresholds, "
          f"{100 * tr['highest']['duplicate_rate']:.1f}% at the highest; misses "
          f"{100 * tr['lowest']['miss_rate']:.1f}% -> {100 * tr['highest']['miss_rate']:.1f}%")
    tm = result["timing"]
    line = (f"grid of {result['combinations']} combinations on {result['images']} images: {tm['grid_seconds']:.2f} s "
            f"(fields {tm['fields_seconds']:.2f} s, "
            f"{result['decodings']} decodings {tm['decode_seconds']:.2f} s, metrics {tm['metric_seconds']:.2f} s)")
    if baseline is not None:
        line += f"; one plain evaluation {baseline['seconds']:.2f} s; ratio {tm['grid_over_evaluation']:.2f}x"
    print(line)


def nothing_found(rows: list[dict[str, Any]]) -> str:
    """Why nothing is recommended, true to the table: no instance found at all, or instances found
    that never reach AP > 0 (none matches a ground truth at OKS 0.5 or above)."""
    most = max((float(r.get("predictions_per_image") or 0.0) for r in rows), default=0.0)
    if most <= 0.0:
        return ("nothing recommended: every combination scored AP 0 (the network finds no instance at any of these "
                "thresholds); train longer, or try lower --seed-threshold values")
    return (f"nothing recommended: no combination reaches AP > 0, though instances are found (up to "
            f"{most:.1f} per image): none of them matches a ground truth at OKS 0.5 or above; train longer")


def _write_config(args: argparse.Namespace, model_name: str, result: dict[str, Any]) -> None:
    """Store the recommended thresholds in the recipe under decoder.<dataset> (--write-config)."""
    recommended = result["recommended"]
    if recommended is None:
        raise RunFailure(f"--write-config: {nothing_found(result['rows'])}; the recipe was not changed")
    from pifhands.evaluation.grid import THRESHOLD_KEYS
    from pifhands.training.recipe import recipe_file
    from pifhands.training.recipe_writer import write_recipe_decoder

    target = Path(args.recipe_file) if args.recipe_file else recipe_file(model_name)
    settings = {k: recommended[k] for k in THRESHOLD_KEYS}
    try:
        write_recipe_decoder(target, args.dataset, settings)
    except (ValueError, RuntimeError, OSError) as exc:
        raise UserError(f"cannot update {target}: {exc}") from None
    print(f"wrote decoder.{args.dataset} = {settings} to {target}")


def _claim_grid_outputs(args: argparse.Namespace, model_name: str) -> Path:
    """The output folder and, with --write-config, the recipe checked before the grid runs (`_util.outputs_guard`:
    no input, no file pifhands did not write; the recipe must be one, `recipe_writer.check_recipe_file`)."""
    from pifhands.training.recipe import recipe_file
    from pifhands.training.recipe_writer import check_recipe_file

    out = Path(args.out or f"grid-{model_name}-{args.dataset}")
    inputs = command_inputs(args)
    check_folder(out, "--out", inputs, patterns=["grid.csv", "grid.json", "grid_*.png"])
    if args.write_config:  # the recipe is edited in place: it may be an input of its own, no other
        target = Path(args.recipe_file) if args.recipe_file else recipe_file(model_name)
        check_outputs([("--recipe-file", target)], inputs)
        check_recipe_file(target)
    return out


def run(args: argparse.Namespace) -> int:
    from pifhands.evaluation.grid import TIE_TOLERANCE, write_outputs

    if (args.checkpoint is None) == (args.oracle is None):
        raise UserError("give either --checkpoint CHECKPOINT or --oracle [NOISE]")
    set_threads(args)
    model_name, base = _model_and_base(args)
    out = _claim_grid_outputs(args, model_name)
    spec = _grid_spec(args, base)
    pairs = pair_source(args, model_name)
    tolerance = TIE_TOLERANCE if args.tie_tolerance is None else float(args.tie_tolerance)
    baseline = None if args.no_baseline else _plain_evaluation(args, pairs, base, model_name)
    if baseline is not None:
        print(f"one plain evaluation ({baseline['images']} images, recipe thresholds seed {base.seed_threshold:g} "
              f"instance {base.instance_threshold:g} keypoint {base.keypoint_threshold:g}): AP {baseline['AP']:.3f}, "
              f"{baseline['seconds']:.2f} s")
    result, predictor, t_fields, t_grid = _cached_grid(args, pairs, model_name, spec, base)
    _describe(result, args, model_name, pairs, spec, predictor, tolerance)
    _add_timing(result, t_fields, t_grid, pairs, baseline)
    _print_summary(result, baseline)
    if predictor is not None and predictor.hand_zoom is not None:
        print("the checkpoint's hand zoom network was not applied: the grid scores the scene network's decoding "
              "(pifhands eval scores the whole pipeline)")
    for path in record_written(out, write_outputs(result, out)):
        print(f"wrote {path}")
    if args.write_config:
        _write_config(args, model_name, result)
    return 0


def _plain_evaluation(args, pairs: PairSource, base, model_name: str) -> dict[str, Any]:
    """Time one ordinary evaluation: checkpoint loading, network, decoding and OKS AP/AR
    (overall and per part, as `evaluate_predictor` computes them), without data loading."""
    load0 = pairs.load_seconds
    t0 = time.perf_counter()
    try:
        if args.checkpoint:
            stats, info = _plain_network_evaluation(args, pairs, base)
        else:
            stats, info = _plain_oracle_evaluation(args, pairs, base, model_name)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    seconds = time.perf_counter() - t0 - (pairs.load_seconds - load0)
    return {"seconds": seconds, "AP": stats["AP"], "AR": stats["AR"], "images": stats["n_images"],
            "decoder": base.to_dict(), **info}


def _plain_network_evaluation(args, pairs: PairSource, base) -> tuple[dict[str, Any], dict[str, float]]:
    from pifhands.evaluation.networks import evaluate_predictor
    from pifhands.inference.predictor import Predictor

    # the grid decodes the scene network's fields: its plain evaluation scores the same decoding, zoom off
    predictor = Predictor(args.checkpoint, decoder=base, long_edge=args.long_edge, scale=args.scale,
                          device=args.device, hand_zoom=False)
    stats = evaluate_predictor(predictor, pairs)
    return stats, {"network_seconds_per_image": stats["network_seconds_per_image"],
                   "decoder_seconds_per_image": stats["decoder_seconds_per_image"]}


def _plain_oracle_evaluation(args, pairs: PairSource, base, model_name: str) -> tuple[dict[str, Any], dict[str, float]]:
    from pifhands.decoder import CompositeFieldDecoder
    from pifhands.evaluation.coco import evaluate_oks_parts
    from pifhands.evaluation.fieldcache import FieldCache, decode_entry, fill_from_oracle

    with FieldCache(model_name, 8) as cache:
        samples = fill_from_oracle(cache, [s for _, s in pairs], noise=float(args.oracle),
                                   jitter=args.oracle_jitter, dim=args.oracle_dim)
        decoder = CompositeFieldDecoder(model_name, 8, base)
        t1 = time.perf_counter()
        predictions = {int(s.image_id): decode_entry(cache, s.image_id, decoder) for s in samples}
        t_dec = time.perf_counter() - t1
    stats = dict(evaluate_oks_parts(samples, predictions, model_name, whole_parts=True)["all"])  # as evaluate_predictor
    stats["n_images"] = len(samples)
    return stats, {"decoder_seconds_per_image": t_dec / max(1, len(samples))}
