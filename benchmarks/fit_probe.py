"""Is the network failing to fit, or failing to generalise? Two probes of the composite fields.

    python benchmarks/fit_probe.py memorise --model hand-body-nzl --crops 4 --steps 300
    python benchmarks/fit_probe.py fields --checkpoint runs/hbn/last.pt --split val --images 8

`memorise`: a fresh network of the recipe learns a fixed batch of recipe-augmented `bench`
training crops (the same crops every step, no new augmentation), with the recipe's loss and
optimiser at its base learning rate. Every `--every` steps it prints, in eval mode, the median
CIF confidence and position error (crop pixels) at the positive cells. A healthy engine drives
the error well below a pixel within a few hundred steps.

`fields`: a checkpoint's median CIF confidence and position error (original pixels) at the
positive cells of whole `bench` images of a split, at the recipe's resolution. Run it on
`--split train` and `--split val`: equal figures mean the network underfits (it has not learnt
even the images it trained on); much better training figures mean it does not generalise. The
figures are given for all positive cells and split into those of visible and of occluded (v = 1)
keypoints: nothing of the latter is in the image.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def memorise(args) -> int:
    import torch

    from pifhands.synthetic import scene as synthetic
    from pifhands.training.augment import augment
    from pifhands.training.datasets import to_float
    from pifhands.fields.encoder import encode_sample
    from pifhands.network.losses import cif_positive_fit, composite_loss
    from pifhands.network.model import NetworkConfig, PoseNetwork
    from pifhands.training import recipe as cfg
    from pifhands.training.trainer import build_optimizer

    torch.manual_seed(args.seed)
    c = cfg.apply_overrides(cfg.load_recipe(args.model), args.overrides)
    fc, ac = cfg.field_config(c), cfg.augment_config(c)
    scenes = list(synthetic.iter_samples("bench", "train", max(args.crops, 8), args.model))
    rng = np.random.default_rng(args.seed)
    crops, tries = [], 0
    while len(crops) < args.crops:
        image, sample = scenes[tries % len(scenes)]
        tries += 1
        if tries > 100 * args.crops:
            raise SystemExit("could not draw crops with enough positive cells; lower --min-positive")
        crop, s = augment(image, sample, ac, rng, train=True)
        t = encode_sample(s, crop.shape[1], crop.shape[0], fc).to_dict()
        if (t["cif_conf"] == 1).sum() >= args.min_positive:
            crops.append((crop, t))
    x = to_float(torch.stack([torch.from_numpy(o).permute(2, 0, 1) for o, _ in crops]))
    targets = {k: torch.stack([torch.from_numpy(t[k]) for _, t in crops]) for k in crops[0][1]}
    net = PoseNetwork(args.model, NetworkConfig.from_dict(c["network"]))
    opt = build_optimizer(net, c["optim"])
    for g in opt.param_groups:
        g["lr"] = float(c["optim"]["lr"])
    loss_cfg, clip = cfg.loss_config(c), float(c["optim"].get("clip_grad_norm") or 0)
    t0 = time.perf_counter()
    for step in range(args.steps + 1):
        if step % args.every == 0 or step == args.steps:
            net.eval()
            with torch.no_grad():
                conf, err = cif_positive_fit(net(x)["cif"], targets, net.config.head)
            print(json.dumps({"step": step, "seconds": round(time.perf_counter() - t0, 1),
                              "positive_conf": round(float(conf.median()), 3),
                              "error_px": round(float(err.median()), 2), "positive_cells": int(conf.numel())}),
                  flush=True)
            net.train()
        if step == args.steps:
            break
        total, _ = composite_loss(net(x), targets, net.config.head, loss_cfg)
        opt.zero_grad(set_to_none=True)
        total.backward()
        if clip > 0:
            torch.nn.utils.clip_grad_norm_(net.parameters(), clip)
        opt.step()
    return 0


def fields(args) -> int:
    import torch

    from pifhands.synthetic import scene as synthetic
    from pifhands.training.augment import AugmentConfig, augment
    from pifhands.training.datasets import to_float
    from pifhands.fields.encoder import encode_sample
    from pifhands.fields.meta import FieldConfig
    from pifhands.network.checkpoint import load_network, read_checkpoint
    from pifhands.network.losses import cif_positive_fit

    data = read_checkpoint(args.checkpoint)
    net = load_network(data).eval()
    c = data["meta"]["config"]
    scale = float(c["augment"]["base_scale"])
    # the positive cells of the default encoder (occluded keypoints included), whatever the run used
    fc = replace(FieldConfig(**c["fields"]), occluded="positive")
    groups: dict[str, tuple[list, list]] = {"all": ([], []), "visible": ([], []), "occluded": ([], [])}
    for image, sample in synthetic.iter_samples("bench", args.split, args.images, c["model"]):
        out, s = augment(image, sample, AugmentConfig(base_scale=scale), np.random.default_rng(0), train=False)
        t = {k: torch.from_numpy(v)[None]
             for k, v in encode_sample(s, out.shape[1], out.shape[0], fc).to_dict().items()}
        with torch.no_grad():
            raw = net(to_float(torch.from_numpy(out).permute(2, 0, 1)[None]))
        conf, err = cif_positive_fit(raw["cif"], t, net.config.head)
        # which of those cells belong to a visible keypoint: the positives left when occluded ones are ignored
        shown = encode_sample(s, out.shape[1], out.shape[0], replace(fc, occluded="ignore")).cif_conf
        m = (t["cif_conf"][0] == 1.0) & torch.isfinite(t["cif_xy"][0]).all(dim=1)
        visible = torch.from_numpy(shown == 1.0)[m].numpy()
        c_np, e_np = conf.numpy(), err.numpy() / scale
        for name, sel in (("all", slice(None)), ("visible", visible), ("occluded", ~visible)):
            groups[name][0].append(c_np[sel])
            groups[name][1].append(e_np[sel])
    result = {"checkpoint": str(args.checkpoint), "split": args.split, "images": args.images}
    for name, (cs, es) in groups.items():
        conf, err = np.concatenate(cs), np.concatenate(es)
        key = "" if name == "all" else f"{name}_"
        result.update({f"{key}positive_cells": int(conf.size),
                       f"{key}error_px_median": round(float(np.median(err)), 2) if err.size else None,
                       f"{key}positive_conf_median": round(float(np.median(conf)), 3) if conf.size else None})
        if name == "all":
            result["positive_conf_p90"] = round(float(np.quantile(conf, 0.9)), 3)
    print(json.dumps(result))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="probe", required=True)
    m = sub.add_parser("memorise", help="fit a fixed batch of crops; confidence and error every few steps")
    m.add_argument("--model", default="hand-body-nzl")
    m.add_argument("--crops", type=int, default=4)
    m.add_argument("--steps", type=int, default=300)
    m.add_argument("--every", type=int, default=50)
    m.add_argument("--min-positive", type=int, default=20, help="positive CIF cells a crop must hold")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    f = sub.add_parser("fields", help="a checkpoint's field quality at the positive cells of bench images")
    f.add_argument("--checkpoint", type=Path, required=True)
    f.add_argument("--split", default="val", choices=("train", "val"))
    f.add_argument("--images", type=int, default=8)
    args = p.parse_args(argv)
    return memorise(args) if args.probe == "memorise" else fields(args)


if __name__ == "__main__":
    sys.exit(main())
