"""Zoom network probe: train the hand zoom network alone on ground-truth hand crops, score it on
val hands boxed from jittered ground truth (what the scene network's boxes look like).

    python benchmarks/zoom_probe.py --minutes 3 --train-images 400 [--preset bench] [--set crop_size=48 ...]

Prints the control first (the untrained network: the mean hand pose placed in each box), then
the trained network with one and two passes. PCK@0.2 here: a labelled joint within 0.2 x the
side of its hand's joint box (the square `pifhands.handzoom.crops.joint_square` boxes); EPE in
original pixels. Each val hand's box is the square of its labelled joints, moved by up to
+-10 % of its side and rescaled by 0.85-1.2 (fixed seed). Training time is wall clock.
With the "peak" decode (the default), `one_pass_soft` scores the same network by its heatmaps'
expectation. `--true-box-images N` adds `train_true_boxes` and `val_true_boxes`: the hands of
the first N train and val images boxed by their labelled joints, unjittered (is the network
underfitting its own training hands, or not generalising?).

    python benchmarks/zoom_probe.py --memorise 64 --minutes 2 --preset sign [--augment]

fits a fresh network to the first 64 crops of the bank (0: all), without augmentation unless
`--augment`, and prints their mean joint error in crop pixels (labelled joints, eval mode)
eight times over the budget: can the network fit a fixed set at all?
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def jittered_val_hands(preset: str, n_images: int, seed: int = 5) -> list:
    from pifhands.handzoom import crops
    from pifhands.synthetic.scene import iter_samples

    rng = np.random.default_rng(seed)
    jobs = []
    for image, sample in iter_samples(preset, "val", n_images, "hand"):
        for a in sample.annotations:
            kp = a.keypoints
            labelled = kp[:, 2] > 0
            if labelled.sum() < 6:
                continue
            square = crops.joint_square(kp[:, :2], labelled, 8.0)
            side = square[2]
            noisy = square.copy()
            noisy[:2] += rng.uniform(-0.1, 0.1, 2) * side
            noisy[2] *= np.exp(rng.uniform(np.log(0.85), np.log(1.2)))
            jobs.append((image, noisy, kp, side))
    return jobs


def true_box_hands(preset: str, split: str, n_images: int) -> list:
    """(image, square, keypoints, side) of the hands of a split's first images, boxed by their joints."""
    from pifhands.handzoom import crops
    from pifhands.synthetic.scene import iter_samples

    jobs = []
    for image, sample in iter_samples(preset, split, n_images, "hand"):
        for a in sample.annotations:
            labelled = a.keypoints[:, 2] > 0
            if labelled.sum() >= 6:
                square = crops.joint_square(a.keypoints[:, :2], labelled, 8.0)
                jobs.append((image, square, a.keypoints, square[2]))
    return jobs


def score(net, jobs: list, passes: int) -> dict:
    from pifhands.handzoom import crops
    from pifhands.handzoom.stage import HandZoom

    stage = HandZoom(net, passes=passes)
    errors, sides, vis = [], [], []
    for image, square, kp, side in jobs:
        sq = square[None]
        for _ in range(passes):
            xy, _ = stage.estimate(image, sq)
            sq = np.array([crops.joint_square(xy[0], np.ones(21, bool), stage.config.min_box_side)])
        errors.append(np.linalg.norm(xy[0] - kp[:, :2], axis=1))
        sides.append(np.full(21, side))
        vis.append(kp[:, 2])
    e, s, v = np.concatenate(errors), np.concatenate(sides), np.concatenate(vis)
    lab = v > 0
    return {"PCK0.2": round(float((e[lab] < 0.2 * s[lab]).mean()), 4),
            "PCK0.1": round(float((e[lab] < 0.1 * s[lab]).mean()), 4),
            "PCK0.05": round(float((e[lab] < 0.05 * s[lab]).mean()), 4),
            "EPE_px": round(float(e[lab].mean()), 2), "EPE_visible_px": round(float(e[v >= 2].mean()), 2)}


def memorise(bank, config, n: int, augment: bool, minutes: float) -> dict:
    """Train on the first n crops of the bank (0: all); their error in crop pixels over time."""
    import torch
    from pifhands.handzoom.bank import CropBank
    from pifhands.handzoom.train import draw_batch, train_zoom

    if n:
        bank = CropBank(bank.images[:n], bank.joints[:n], bank.bank_size, bank.sizes)
    if not augment:
        config = replace(config, rotate_degrees=0.0, scale_range=(1.0, 1.0), shift=0.0, flip_probability=0.0,
                         jitter=0.0)
    crops_, joints = draw_batch(bank, np.arange(min(len(bank), 256)), config, np.random.default_rng(0), augment=False)
    labelled = joints[:, :, 2] > 0
    curve = []

    def check(net, run) -> None:
        with torch.no_grad():
            error = (net(crops_)["xy"] - joints[:, :, :2]).norm(dim=-1)[labelled].mean()
        curve.append({"step": run.steps, "seconds": round(run.seconds), "error_crop_px": round(float(error), 3)})

    net, run = train_zoom(bank, config, minutes=minutes, on_evaluate=check, evaluate_every=minutes / 8)
    if not curve or curve[-1]["step"] != run.steps:
        check(net.eval(), run)
    return {"crops": len(bank), "augment": augment, "steps": run.steps, "curve": curve}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=3.0)
    p.add_argument("--train-images", type=int, default=400)
    p.add_argument("--val-images", type=int, default=100)
    p.add_argument("--preset", default="bench", choices=["bench", "sign"])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=JSON",
                   help="a ZoomConfig field, e.g. crop_size=48 or widths=[48,96,192]")
    p.add_argument("--save", help="write the trained zoom network's checkpoint entry here")
    p.add_argument("--memorise", type=int, default=None, metavar="N",
                   help="fit the first N bank crops (0: all) and print their error over time")
    p.add_argument("--augment", action="store_true", help="with --memorise: keep the augmentation")
    p.add_argument("--true-box-images", type=int, default=0,
                   help="also score the hands of this many train and val images on their true boxes")
    args = p.parse_args(argv)

    import torch
    from pifhands.handzoom.bank import build_bank
    from pifhands.handzoom.config import ZoomConfig
    from pifhands.handzoom.network import HandZoomNet
    from pifhands.handzoom.stage import save_zoom
    from pifhands.handzoom.train import train_zoom
    from pifhands.training import recipe as cfg
    from pifhands.training.records import synthetic_records

    torch.set_num_threads(args.threads)
    fields = {}
    for item in args.overrides:
        key, _, value = item.partition("=")
        fields[key] = json.loads(value)
    config = ZoomConfig.from_dict(fields)
    recipe = cfg.load_recipe("hand")
    recipe["dataset"] = "synthetic"
    recipe["data"]["synthetic_preset"] = args.preset
    t0 = time.perf_counter()
    bank = build_bank(synthetic_records(recipe, "train", args.train_images, progress=False), config)
    bank_seconds = time.perf_counter() - t0
    if args.memorise is not None:
        print(json.dumps(memorise(bank, config, args.memorise, args.augment, args.minutes)))
        return 0
    jobs = jittered_val_hands(args.preset, args.val_images)
    control = score(HandZoomNet(config, bank.mean_pose(config.crop_size)).eval(), jobs, 1)
    net, run = train_zoom(bank, config, minutes=args.minutes)
    result = {"config": fields, "bank_crops": len(bank), "bank_seconds": round(bank_seconds, 1),
              "val_hands": len(jobs), "steps": run.steps, "seconds_per_step": round(run.seconds / max(1, run.steps), 3),
              "control_mean_pose": control, "one_pass": score(net, jobs, 1), "two_passes": score(net, jobs, 2)}
    if args.true_box_images:
        for split in ("train", "val"):
            result[f"{split}_true_boxes"] = score(net, true_box_hands(args.preset, split, args.true_box_images), 1)
    if config.decode != "soft":
        net.config = replace(net.config, decode="soft")
        result["one_pass_soft"] = score(net, jobs, 1)
    if args.save:
        save_zoom(args.save, net)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
