"""Seconds per training step (forward + loss + backward + optimiser step) at batch 8, 385x385 crops.

    python benchmarks/train_step.py [--backbones compact shufflenetv2] [--batch 8] [--edge 385] [--json]

Targets come from the real encoder on one planted person per crop; images are random. The
median of `--steps` timed steps after one warm-up step is reported per backbone.
"""
from __future__ import annotations

import argparse
import os
import json
import statistics
import sys
import time
from pathlib import Path

# OpenMP threads that spin while waiting starve each other on a busy 2-core machine (steps ran
# 10-30x slower); passive waiting must be chosen before torch starts its thread pool.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def measure(backbone: str, model: str, batch: int, edge: int, steps: int) -> dict:
    import numpy as np
    import torch

    from pifhands.annotations.sample import Annotation
    from pifhands.fields.encoder import encode_annotations
    from pifhands.network.losses import composite_loss
    from pifhands.network.model import create_network
    from pifhands.skeletons import get_model

    torch.manual_seed(0)
    km = get_model(model)
    pose = np.asarray(km.pose, dtype=np.float64)
    pose = (pose - pose.mean(0)) / np.ptp(pose, axis=0).max() * edge * 0.6 + edge / 2
    ann = Annotation(model, np.c_[pose, np.full(km.n_keypoints, 2.0)])
    t = encode_annotations([ann], model, edge, edge).to_dict()
    targets = {k: torch.from_numpy(np.repeat(v[None], batch, 0)) for k, v in t.items()}
    net = create_network(model, backbone=backbone).train()
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)
    images = torch.rand(batch, 3, edge, edge)
    times = []
    for i in range(steps + 1):
        t0 = time.perf_counter()
        raw = net(images)
        loss, _ = composite_loss(raw, targets, net.config.head)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t0)
    return {"backbone": backbone, "model": model, "batch": batch, "edge": edge,
            "seconds_per_step": round(statistics.median(times), 3),
            "ms_per_image": round(statistics.median(times) / batch * 1e3, 1),
            "parameters_M": round(sum(p.numel() for p in net.parameters()) / 1e6, 2)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--backbones", nargs="+", default=["compact", "shufflenetv2"])
    p.add_argument("--model", default="hand-body-nzl")
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--edge", type=int, default=385)
    p.add_argument("--steps", type=int, default=5)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    import torch
    if args.threads:
        torch.set_num_threads(args.threads)
    results = [measure(b, args.model, args.batch, args.edge, args.steps) for b in args.backbones]
    if args.json:
        print(json.dumps({"threads": torch.get_num_threads(), "results": results}))
    else:
        for r in results:
            print(f"{r['backbone']:>14}  {r['model']}  batch {r['batch']}  {r['edge']}x{r['edge']}: "
                  f"{r['seconds_per_step']:.3f} s/step ({r['ms_per_image']} ms/img, {r['parameters_M']} M params)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
