"""`pifhands show-fields`: a checkpoint's CIF/CAF fields beside their targets for one training sample."""
from __future__ import annotations

import argparse
import json
import logging
from typing import Any

import numpy as np

from pifhands.cli.common import (add_data_root_argument, command_inputs, data_root_folder, data_root_records,
                                 device_name, nonnegative_int, positive_int, uses_data_root)
from pifhands._util.outputs_guard import check_folder, record_written
from pifhands.errors import UserError

LOG = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("show-fields", help="draw predicted fields beside their targets and masks (fields debugger)",
                       description="Augment one training sample as training does, encode its targets, run the "
                                   "checkpoint on the augmented image and draw, per keypoint type and bone, the "
                                   "target with its mask, the predicted confidence, the regression vectors and "
                                   "the scales (PNG panels).")
    p.add_argument("--checkpoint", required=True, help="pifhands checkpoint (.pt)")
    p.add_argument("--dataset", default=None, help="dataset (default: the checkpoint's training dataset)")
    p.add_argument("--preset", default=None, help="synthetic preset (default: the checkpoint's)")
    p.add_argument("--split", default="train", choices=("train", "val"), help="split (default: train)")
    p.add_argument("--index", type=nonnegative_int, default=0, help="sample index in the split (default 0)")
    p.add_argument("--annotations", help="ground-truth file or folder of a real dataset")
    add_data_root_argument(p)
    p.add_argument("--format", help="format of --annotations")
    g = p.add_argument_group("augmentation")
    g.add_argument("--aug-seed", type=int, default=None, help="seed of the augmentation draw (default: the index)")
    g.add_argument("--epoch", type=nonnegative_int, default=None,
                   help="use the draw that training made for this sample in this epoch (recipe seed and size)")
    g.add_argument("--no-augment", action="store_true", help="evaluation-mode rescale only (no random augmentation)")
    s = p.add_argument_group("panels")
    s.add_argument("--types", nargs="+", default=None, metavar="K",
                   help="keypoint types (names or indices) for detail panels, or 'all' (default: none; "
                        "the overviews show every type)")
    s.add_argument("--bones", nargs="+", default=None, metavar="B",
                   help="bones (indices or 'a-b' names) for detail panels, or 'all' (default: none)")
    s.add_argument("--no-overview", action="store_true", help="skip the overview panels")
    s.add_argument("--dpi", type=positive_int, default=80)
    p.add_argument("--no-ema", action="store_true", help="use the raw weights even when the checkpoint has EMA weights")
    p.add_argument("--device", type=device_name, default="cpu")
    p.add_argument("--threads", type=positive_int, help="torch CPU threads")
    p.add_argument("--out", default=None, help="output folder (default: fields-<model>-<index>)")
    p.set_defaults(func=run)


def _pick(values: list[str] | None, names: list[str], what: str) -> list[int] | None:
    """Indices of the named (or numbered) entries; [] when none are asked for, None for 'all'."""
    if values is None or [v.lower() for v in values] == ["none"]:
        return []
    if [v.lower() for v in values] == ["all"]:
        return None
    out = []
    for v in values:
        if v.isdigit() and int(v) < len(names):
            out.append(int(v))
        elif v in names:
            out.append(names.index(v))
        else:
            raise UserError(f"unknown {what} {v!r}; choose indices 0..{len(names) - 1} or names such as "
                            f"{', '.join(names[:4])}")
    return out


def load_training_sample(config: dict[str, Any], args: argparse.Namespace, model: str):
    """(image, sample, description) of sample `args.index` in the requested split."""
    index = int(args.index)
    if index < 0:
        raise UserError("--index must be >= 0")
    dataset = args.dataset or config.get("dataset", "synthetic")
    if args.annotations:
        from pifhands.datasets.registry import image_path, load_source
        from pifhands._util.image_io import read_image

        samples = load_source(dataset, args.annotations, model, fmt=args.format)
        if index >= len(samples):
            raise UserError(f"--index {index}: {args.annotations} holds {len(samples)} samples")
        s = samples[index]
        return read_image(image_path(s)), s, f"{dataset} #{index} ({s.file_name})"
    if getattr(args, "data_root", None) is None and not dataset.startswith("synthetic"):
        args.data_root = config.get("data", {}).get("root")  # where the checkpoint's run found it
    if uses_data_root(args, dataset):
        from pifhands._util.image_io import read_image

        records = data_root_records(args, model, dataset, labelled=False)
        if index >= len(records):
            raise UserError(f"--index {index}: {data_root_folder(args, dataset)} holds {len(records)} "
                            f"{args.split} samples")
        path, s = records[index]
        return read_image(path), s, f"{dataset} #{index} ({s.file_name})"
    from pifhands.synthetic import scene as synthetic
    from pifhands.training.records import complete_synthetic_cache

    preset = args.preset or config["data"].get("synthetic_preset", "bench")
    if preset not in synthetic.PRESETS:
        raise UserError(f"unknown synthetic preset {preset!r}; choose one of {', '.join(synthetic.PRESETS)}")
    n_train = int(config["data"].get("train_images") or 0)
    cache_cfg = json.loads(json.dumps(config))
    cache_cfg["data"]["synthetic_preset"] = preset
    folder = complete_synthetic_cache(cache_cfg, args.split, n_train) if args.split == "train" else None
    if folder is not None and index < n_train:
        # the very JPEG that training read
        from pifhands.annotations.sample import samples_from_coco
        from pifhands._util.image_io import read_image

        samples = samples_from_coco(json.loads((folder / "annotations" / f"{model}.json").read_text()), model=model)
        if index < len(samples):
            s = samples[index]
            return (read_image(folder / "images" / s.file_name), s,
                    f"synthetic/{preset}/{args.split} #{index} (training JPEG)")
    if config["data"].get("synthetic_seed") is not None:
        LOG.warning("the checkpoint was trained on synthetic seed %s; showing the preset's own images",
                    config["data"]["synthetic_seed"])
    image, s = next(synthetic.iter_samples(preset, args.split, 1, model, start=index))
    return image, s, f"synthetic/{preset}/{args.split} #{index}"


def augmentation_seed(config: dict[str, Any], args: argparse.Namespace) -> int:
    """The seed of the augmentation draw: --aug-seed, the training draw of --epoch, or the index."""
    if args.epoch is not None:
        from pifhands.training.datasets import EpochSampler

        n = int(config["data"].get("train_images") or 0)
        if not 0 <= args.index < n:
            raise UserError(f"--epoch needs an index below the recipe's training set size ({n})")
        perm, seeds = EpochSampler(n, int(config["train"].get("seed", 0)), int(args.epoch)).order()
        return int(seeds[int(np.flatnonzero(perm == args.index)[0])])
    return int(args.index if args.aug_seed is None else args.aug_seed)


def run(args: argparse.Namespace) -> int:
    from pifhands.cli.common import set_threads
    from pifhands.network.checkpoint import load_network, read_checkpoint
    from pifhands.training import recipe as cfg
    from pifhands.training.field_views import training_view
    from pifhands.viz.fields import render_all

    set_threads(args)
    data = read_checkpoint(args.checkpoint)
    config = cfg.deep_merge(cfg.default_config(), data["meta"].get("config") or {})
    net = load_network(data, use_ema=not args.no_ema).to(args.device).eval()
    model = net.keypoint_model
    config["model"] = model.name
    out = check_folder(args.out or f"fields-{model.name}-{args.index}", "--out", command_inputs(args),
                       patterns=["*.png"])
    try:
        augment_config = cfg.augment_config(config)
        field_config = cfg.field_config(config)
    except (TypeError, KeyError) as exc:
        raise UserError(f"the checkpoint's recipe has an unreadable augment/fields section: {exc}") from None
    if field_config.stride != net.stride:
        raise UserError(f"recipe field stride {field_config.stride} differs from the network's {net.stride}")
    image, sample, where = load_training_sample(config, args, model.name)
    seed = augmentation_seed(config, args)
    train = not args.no_augment
    desc = f"{where}, {'augmented (seed ' + str(seed) + ')' if train else 'evaluation rescale'}"
    try:
        view = training_view(net, image, sample, augment_config, field_config, seed=seed, train=train,
                             description=desc)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    bone_names = [f"{model.keypoints[a]}-{model.keypoints[b]}" for a, b in model.bones]
    types = _pick(args.types, list(model.keypoints), "keypoint type")
    bones = _pick(args.bones, bone_names, "bone")
    paths = record_written(out, render_all(view, out, types=types, bones=bones, overview=not args.no_overview,
                                           dpi=args.dpi))
    h, w = view.image.shape[:2]
    print(f"{desc}: input {w}x{h}, field grid {view.grid[1]}x{view.grid[0]}, "
          f"{sum(1 for a in view.sample.annotations if a.n_labelled)} labelled instances; {len(paths)} panels in {out}")
    return 0
