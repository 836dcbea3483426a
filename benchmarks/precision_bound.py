"""What localisation the OKS metric demands: AP of perfect detections with Gaussian position noise.

    python benchmarks/precision_bound.py --model hand --images 100 --json

Every ground-truth instance of the `bench` validation images is predicted once, with score 1,
every labelled keypoint moved by independent Gaussian noise of standard deviation sigma pixels
(per coordinate, original image pixels). Detection and grouping are perfect, so the AP that
remains measures only how much position error the metric (the model's sigmas and the stated
OKS area rule, `pifhands.evaluation.coco`) tolerates. A trained network has to localise at least this
well to reach a given AP.

`--occluded-sigma S` gives the occluded keypoints (v = 1: hidden behind another person, a hand or
the own torso; 28 % of the bench world's labelled keypoints) their own noise, and
`--occluded-sigma none` leaves them unpredicted (`(0, 0, 0)`, the evaluator's unused joint): what
a network that sees only visible joints can reach at best.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


NOT_PREDICTED = float("inf")


def noisy_ap(samples, model: str, sigma: float, seed: int = 0, occluded_sigma: float | None = None) -> dict:
    """AP of the ground truth with N(0, sigma) per coordinate (`occluded_sigma` for v = 1 keypoints)."""
    from pifhands.evaluation.coco import evaluate_oks

    rng = np.random.default_rng(seed)
    predictions = {}
    for s in samples:
        out = []
        for a in s.annotations:
            b = a.copy()
            noise = rng.normal(0.0, 1.0, size=(len(b.keypoints), 2))
            per_point = np.full(len(b.keypoints), float(sigma))
            if occluded_sigma is not None:
                per_point[b.keypoints[:, 2] == 1] = occluded_sigma
            missing = ~np.isfinite(per_point)
            b.keypoints[:, :2] += noise * np.where(missing, 0.0, per_point)[:, None]
            b.keypoints[:, 2] = 1.0
            b.keypoints[missing] = 0.0  # (0, 0, 0): an unused joint, as the decoder leaves a joint it did not find
            b.score = 1.0
            out.append(b)
        predictions[int(s.image_id)] = out
    r = evaluate_oks(samples, predictions, model)
    v = evaluate_oks(samples, predictions, model, visible_only=True)
    occ = sigma if occluded_sigma is None else occluded_sigma
    return {"sigma_px": sigma, "occluded_sigma_px": None if occ == NOT_PREDICTED else occ,
            "AP": r["AP"], "AP_small": r["AP_small"], "AP_large": r["AP_large"], "AR": r["AR"],
            "AP_visible_joints": v["AP"], "AP_large_visible_joints": v["AP_large"]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default="hand-body-nzl")
    p.add_argument("--images", type=int, default=100)
    p.add_argument("--sigmas", type=float, nargs="+", default=[0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0])
    p.add_argument("--occluded-sigma", default=None,
                   help="noise (px) of occluded keypoints, or 'none' (not predicted); default: --sigmas")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    occ = args.occluded_sigma
    if occ is not None:
        occ = NOT_PREDICTED if occ.lower() == "none" else float(occ)
    from pifhands.synthetic import scene as synthetic

    samples = [s for _, s in synthetic.iter_samples("bench", "val", args.images, args.model)]
    rows = [noisy_ap(samples, args.model, s, occluded_sigma=occ) for s in args.sigmas]
    if args.json:
        print(json.dumps({"model": args.model, "images": args.images, "rows": rows}))
    else:
        print(f"{args.model}: AP of perfect detections with Gaussian keypoint noise ({args.images} bench val images)")
        if occ is not None:
            print("occluded keypoints: " + ("not predicted" if occ == NOT_PREDICTED else f"sigma {occ:g} px"))
        print(f"{'sigma px':>9} {'AP':>6} {'AP<32px':>8} {'AP>=32px':>9}")
        for r in rows:
            print(f"{r['sigma_px']:>9g} {r['AP']:>6.3f} {r['AP_small']:>8.3f} {r['AP_large']:>9.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
