"""What limits hand AP: the same val hands scored with the whole pipeline, with the zoom network on
ground-truth boxes, with the mean pose in those boxes, and with ground truth plus noise.

    python benchmarks/hand_ap_limits.py --checkpoint RUN/last.pt --preset sign [--images 200] [--json]

For a `hand` checkpoint that carries a zoom network (the learning benchmark's, or `pifhands
train`'s), on the first `--images` val images of the preset, OKS AP/AR (pycocotools, the `hand`
model's sigmas, each hand's OKS area from its keypoint box as `pifhands eval` does) of:

- `pipeline`: scene network, decoder and zoom stage, as `pifhands eval` runs them;
- `zoom_on_true_boxes`: the zoom network alone, one hand per ground-truth hand, boxed by the
  square of its labelled joints (what a perfect hand detector would hand it), scored by its mean
  joint confidence; `zoom_on_jittered_boxes`: the same boxes moved by up to 10 % of their side and
  rescaled by 0.85-1.2 (fixed seed), as `benchmarks/zoom_probe.py` does;
- `mean_pose_on_true_boxes`: no network, the zoom network's mean hand pose placed in each box;
- `truth_plus_noise_<s>px`: the ground truth with every labelled joint moved by a Gaussian of s px
  per axis (hidden joints included), score 1: the AP a network with that error would reach.

Each row has the mean joint error (EPE, px, labelled joints) where it applies, so the rows say
which step of the pipeline costs what: the detector (pipeline against true boxes), the zoom
network's precision (true boxes against truth plus noise), and how far the error must fall.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

NOISE_PX = (1.0, 2.0, 3.0, 5.0, 8.0)


def _row(samples, preds, model, errors=None) -> dict:
    from pifhands.evaluation.coco import evaluate_oks

    stats = evaluate_oks(samples, preds, model)
    row = {"AP": round(stats["AP"], 4), "AP50": round(stats.get("AP50", float("nan")), 4), "AR": round(stats["AR"], 4)}
    if errors is not None and len(errors):
        row["EPE_px"] = round(float(np.mean(errors)), 2)
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--preset", default="sign", choices=["bench", "sign"])
    p.add_argument("--images", type=int, default=200)
    p.add_argument("--zoom", help="a file holding the zoom network (a run's model.pt or last.pt, or a hand-zoom file) "
                                  "when the checkpoint holds none")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)

    import torch

    from pifhands.annotations.sample import Annotation
    from pifhands.evaluation.networks import predict_pairs, score_predicted
    from pifhands.handzoom import crops
    from pifhands.handzoom.stage import HandZoom
    from pifhands.inference import Predictor
    from pifhands.network.checkpoint import read_checkpoint
    from pifhands.synthetic.scene import iter_samples

    torch.set_num_threads(args.threads)
    data = read_checkpoint(args.checkpoint)
    zoom = HandZoom.from_file(args.zoom) if args.zoom else HandZoom.from_checkpoint(data)
    if zoom is None:
        p.error(f"{args.checkpoint} has no hand zoom network")
    model = "hand"
    pairs = list(iter_samples(args.preset, "val", args.images, model))
    samples = [s for _, s in pairs]
    t0 = time.perf_counter()
    out: dict = {"checkpoint": args.checkpoint, "preset": args.preset, "images": len(pairs),
                 "hands": sum(len(s.annotations) for s in samples)}

    predictor = Predictor(args.checkpoint, dataset="synthetic", hand_zoom=zoom)
    stats = score_predicted(predict_pairs(predictor, pairs), predictor.model, hands=True)
    by_side = stats.get("hands") or {}
    hands = by_side.get("hands") or next(iter(by_side.values()), {})
    out["pipeline"] = {"AP": round(stats["AP"], 4), "AP50": round(stats.get("AP50", float("nan")), 4),
                       "AR": round(stats["AR"], 4), "PCK0.2": hands.get("PCK@0.2"), "EPE_px": hands.get("EPE"),
                       "hands_paired": hands.get("n_paired")}

    rng = np.random.default_rng(5)
    mean_pose = zoom.net.mean_pose.detach().cpu().numpy().astype(np.float64)  # crop pixels
    kinds = {"zoom_on_true_boxes": {}, "zoom_on_jittered_boxes": {}, "mean_pose_on_true_boxes": {}}
    errs = {k: [] for k in kinds}
    for image, sample in pairs:
        good = [a for a in sample.annotations if (a.keypoints[:, 2] > 0).sum() >= 2]
        for k in kinds:
            kinds[k][sample.image_id] = []
        if not good:
            continue
        true_sq = np.array([crops.joint_square(a.keypoints[:, :2], a.keypoints[:, 2] > 0, zoom.config.min_box_side)
                            for a in good])
        jit = true_sq.copy()
        jit[:, :2] += rng.uniform(-0.1, 0.1, (len(jit), 2)) * jit[:, 2:3]
        jit[:, 2] *= np.exp(rng.uniform(np.log(0.85), np.log(1.2), len(jit)))
        for kind, sq in (("zoom_on_true_boxes", true_sq), ("zoom_on_jittered_boxes", jit)):
            xy, conf = zoom.estimate(image, sq)
            for a, j_xy, j_conf in zip(good, xy, conf):
                kp = np.concatenate([j_xy, np.maximum(j_conf, 1e-3)[:, None]], axis=1)
                kinds[kind][sample.image_id].append(Annotation(model, kp, score=float(j_conf.mean())))
                lab = a.keypoints[:, 2] > 0
                errs[kind].extend(np.linalg.norm(j_xy[lab] - a.keypoints[lab, :2], axis=1).tolist())
        m = crops.crop_matrices(true_sq, zoom.config.crop_size, zoom.config.box_fraction)
        xy = crops.apply(crops.invert(m), np.broadcast_to(mean_pose, (len(true_sq),) + mean_pose.shape).copy())
        for a, j_xy in zip(good, xy):
            kp = np.concatenate([j_xy, np.ones((len(j_xy), 1))], axis=1)
            kinds["mean_pose_on_true_boxes"][sample.image_id].append(Annotation(model, kp, score=1.0))
            lab = a.keypoints[:, 2] > 0
            errs["mean_pose_on_true_boxes"].extend(np.linalg.norm(j_xy[lab] - a.keypoints[lab, :2], axis=1).tolist())
    for kind, preds in kinds.items():
        out[kind] = _row(samples, preds, model, errs[kind])
    noise_rng = np.random.default_rng(11)
    for s in NOISE_PX:
        preds = {}
        for sample in samples:
            preds[sample.image_id] = []
            for a in sample.annotations:
                kp = a.keypoints.copy()
                lab = kp[:, 2] > 0
                kp[:, :2] += noise_rng.normal(0.0, s, kp[:, :2].shape)
                kp[:, 2] = np.where(lab, 1.0, 0.0)
                if lab.any():
                    preds[sample.image_id].append(Annotation(model, kp, score=float(noise_rng.uniform(0.5, 1.0))))
        out[f"truth_plus_noise_{s:g}px"] = _row(samples, preds, model)
        out[f"truth_plus_noise_{s:g}px"]["EPE_px"] = round(s * np.sqrt(np.pi / 2), 2)  # mean of a 2D Gaussian's radius
    out["seconds"] = round(time.perf_counter() - t0, 1)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"{'row':28s} {'AP':>7s} {'AP50':>7s} {'AR':>7s} {'EPE px':>7s}")
        for k, v in out.items():
            if isinstance(v, dict):
                print(f"{k:28s} {v['AP']:7.4f} {v['AP50']:7.4f} {v['AR']:7.4f} {v.get('EPE_px') or float('nan'):7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
