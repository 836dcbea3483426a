"""The learned lifter against the MLP control and the flat-at-root-depth baseline.

    nice -n 19 env OMP_NUM_THREADS=1 python benchmarks/lifter.py --minutes 10 --variants graph_jw,mlp,graph_plain \
        --json benchmarks/results/lifter_2026-12-20_10min.json

Trains the graph lifter (by default `graph_jw`, a weight matrix per joint) and the MLP control (same data, same budget:
`--minutes` of CPU time each, one thread, run side by side in two processes), then scores both with
`pifhands.evaluation.metrics3d`:

- seed-disjoint synthetic hands (`--test-hands`, articulations and cameras from a seed no training
  run uses): root-relative MPJPE at the ground-truth scale (the prediction, in reference-bone units,
  times the true wrist -> middle MCP length), AUC 20-50 and 0-50 mm, the ratio to the
  flat-at-root-depth baseline (the noisy 2D back-projected at the true palm-centre depth with the
  true camera: right in x and y up to the noise, every joint at the root's depth);
- the 9 fixture hands (3 RHD, 6 InterHand2.6M; `--fixtures`): their 3D projected with their own
  cameras as the 2D input; Procrustes-aligned MPJPE (scale, rotation, translation fitted per hand)
  and the ground-truth-scale root-relative figures beside it; RHD also from its own 2D labels.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TEST_SEED = 7_000_001


#: benchmark variants: name -> LifterConfig settings besides the size
VARIANTS = {"graph": {"kind": "graph", "per_joint": True, "learn_adjacency": True},
            "mlp": {"kind": "mlp", "per_joint": False, "learn_adjacency": False},
            "graph_plain": {"kind": "graph", "per_joint": False, "learn_adjacency": False},
            # a weight matrix per joint (no sharing) with the adjacency offset
            "graph_jw": {"kind": "graph", "learn_adjacency": True, "joint_weights": True},
            # the graph network with a final fully connected correction from all joints' features
            "graph_refine": {"kind": "graph", "per_joint": True, "learn_adjacency": True, "refine": True}}


def _train(name: str, minutes: float, seed: int, out_dir: str, hidden: int, blocks: int,
           lr: float, batch_size: int) -> dict:
    import signal

    import torch
    torch.set_num_threads(1)
    from pifhands.lifter.checkpoint import save_lifter

    stop = []  # SIGUSR1 ends the training early: the network so far is scored (its CPU minutes are reported)
    signal.signal(signal.SIGUSR1, lambda *_: stop.append(True))
    from pifhands.lifter.network import LifterConfig
    from pifhands.lifter.train import TrainConfig, train_lifter

    cfg = LifterConfig(hidden=hidden, blocks=blocks, **VARIANTS[name.partition("@")[0]])
    res = train_lifter(cfg,
                       TrainConfig(minutes=minutes, seed=seed, eval_every=250, lr=lr, batch_size=batch_size),
                       should_stop=lambda: bool(stop))
    path = Path(out_dir) / f"lifter_{name.replace('@', '_')}.pt"
    save_lifter(res.bundle, path)
    return {"kind": name, "per_joint": cfg.per_joint, "learn_adjacency": cfg.learn_adjacency,
            "joint_weights": cfg.joint_weights, "refine": cfg.refine,
            "parameters": sum(v.numel() for v in res.bundle.network().parameters()),
            "stopped_early": bool(stop), "hidden": hidden, "blocks": blocks, "lr": lr, "batch_size": batch_size,
            "path": str(path), "steps": res.steps,
            "cpu_min": res.cpu_s / 60, "wall_min": res.wall_s / 60, "val_mpjpe_mm": res.val_mpjpe_gt_scale_mm,
            "curve": res.history}


def _metrics(pred, gt, valid):
    from pifhands.evaluation.metrics3d import palm_centre_fn, pose3d_metrics
    m = pose3d_metrics(pred, gt, valid, root_fn=palm_centre_fn("hand"))
    return {"root_relative_mpjpe_mm": m["root_relative"]["mpjpe"],
            "root_relative_auc_20_50": m["root_relative"]["auc"]["20_50"],
            "root_relative_auc_0_50": m["root_relative"]["auc"]["0_50"],
            "procrustes_mpjpe_mm": m["procrustes"]["mpjpe"],
            "procrustes_auc_20_50": m["procrustes"]["auc"]["20_50"],
            "per_joint_root_relative_mm": m["root_relative"]["per_joint"]}


def _at_gt_scale(rel_units, gt):
    """Reference-bone units -> mm with each hand's true reference bone, placed at its true root."""
    from pifhands.lifter.features import HandIndex, reference_bone
    from pifhands.skeletons import get_model
    idx = HandIndex.of(get_model("hand"))
    root = 0.5 * (gt[:, idx.wrist] + gt[:, idx.middle1])
    return rel_units * reference_bone(gt, idx)[:, None, None] + root[:, None]


def _flat_baseline(uv, gt, intr):
    """Every joint back-projected at the true palm-centre depth, with the true camera."""
    z = 0.5 * (gt[:, 0, 2] + gt[:, 9, 2])
    fx, fy, cx, cy = (intr[:, i][:, None] for i in range(4))
    x = (uv[..., 0] - cx) * z[:, None] / fx
    y = (uv[..., 1] - cy) * z[:, None] / fy
    return np.stack([x, y, np.broadcast_to(z[:, None], x.shape)], axis=-1)


def _score(paths: dict, test_hands: int, fixtures: Path | None) -> dict:
    import torch
    torch.set_num_threads(1)
    from pifhands.depth.camera import Intrinsics, project
    from pifhands.lifter.checkpoint import lift_normalised, load_lifter, REFERENCE_BONE_RATIO
    from pifhands.lifter.features import HandIndex
    from pifhands.lifter.synth import sample_hands
    from pifhands.skeletons import get_model

    idx = HandIndex.of(get_model("hand"))
    hands = sample_hands(test_hands, TEST_SEED)
    gt, uv, valid = hands["joints_mm"], hands["uv"], np.ones(hands["joints_mm"].shape[:2], bool)
    out: dict = {"synthetic": {"n_hands": test_hands, "seed": TEST_SEED}, "fixtures": {}}
    flat = _metrics(_flat_baseline(uv, gt, hands["intrinsics"]), gt, valid)
    out["synthetic"]["flat_at_root_depth"] = flat
    fixture_hands = []
    if fixtures is not None and (fixtures / "rhd").is_dir() and (fixtures / "interhand2.6m").is_dir():
        from pifhands.lifter.fixtures3d import read_fixture_hands
        fixture_hands = read_fixture_hands(fixtures)
    if fixture_hands:
        fgt = np.stack([h.joints_mm for h in fixture_hands])
        fvalid = np.stack([h.valid for h in fixture_hands])
        fside = np.array([1.0 if h.side == "right" else -1.0 for h in fixture_hands])
        fintr = np.array([[h.intrinsics[k] for k in ("fx", "fy", "cx", "cy")] for h in fixture_hands])
        fuv = np.stack([project(h.joints_mm, Intrinsics(**h.intrinsics)) for h in fixture_hands])
        out["fixtures"] = {"hands": [f"{h.dataset}/{h.file_name}/{h.side}" for h in fixture_hands],
                           "flat_at_root_depth": _metrics(_flat_baseline(fuv, fgt, fintr), fgt, fvalid)}
        rhd = [i for i, h in enumerate(fixture_hands) if h.keypoints_2d is not None]
    for kind, path in paths.items():
        bundle = load_lifter(path)
        net = bundle.network()
        rel = lift_normalised(net, uv, hands["present"], hands["side"], idx)
        m = _metrics(_at_gt_scale(rel, gt), gt, valid)
        m["ratio_to_flat"] = m["root_relative_mpjpe_mm"] / flat["root_relative_mpjpe_mm"]
        # at the assumed hand length instead of the true one
        assumed = rel * REFERENCE_BONE_RATIO * bundle.hand_length_mm
        root = 0.5 * (gt[:, 0] + gt[:, 9])
        m["root_relative_mpjpe_mm_at_assumed_size"] = _metrics(assumed + root[:, None],
                                                               gt, valid)["root_relative_mpjpe_mm"]
        out["synthetic"][kind] = m
        if fixture_hands:
            frel = lift_normalised(net, fuv, fvalid, fside, idx)
            fm = _metrics(_at_gt_scale(frel, fgt), fgt, fvalid)
            per_hand = np.linalg.norm(_at_gt_scale(frel, fgt) - fgt, axis=-1).mean(axis=1)
            fm["per_hand_root_relative_mm"] = per_hand.tolist()
            lab = np.stack([fixture_hands[i].keypoints_2d for i in rhd])
            lrel = lift_normalised(net, lab, fvalid[rhd], fside[rhd], idx)
            fm["rhd_from_own_2d_labels_procrustes_mpjpe_mm"] = _metrics(_at_gt_scale(lrel, fgt[rhd]), fgt[rhd],
                                                                      fvalid[rhd])["procrustes_mpjpe_mm"]
            out["fixtures"][kind] = fm
    return out


def main() -> int:
    from pifhands.lifter.train import TrainConfig
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=15.0, help="CPU minutes of training per network")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--test-hands", type=int, default=5000)
    p.add_argument("--graph-hidden", type=int, default=64)
    p.add_argument("--graph-blocks", type=int, default=3)
    p.add_argument("--mlp-hidden", type=int, default=64)
    p.add_argument("--mlp-blocks", type=int, default=4)
    p.add_argument("--lr", type=float, default=TrainConfig.lr, help="peak learning rate (cosine to 0 over the budget)")
    p.add_argument("--batch-size", type=int, default=TrainConfig.batch_size)
    p.add_argument("--fixtures", type=Path, default=ROOT.parent / "shared" / "fixtures" / "mmpose_samples")
    p.add_argument("--out-dir", type=Path, default=Path("outputs/lifter_bench"))
    p.add_argument("--sequential", action="store_true", help="train one network after the other")
    p.add_argument("--variants", default="graph_jw,mlp",
                   help="networks to train, comma-separated: graph, mlp, graph_plain (a plain shared-weight "
                        "graph convolution, no per-joint modulation or adjacency offset), graph_jw (a weight matrix "
                        "per joint), graph_refine (a final fully connected correction); NAME@HxB for another "
                        "size (hidden x blocks)")
    p.add_argument("--json", dest="json_out", type=Path, help="write the results here")
    args = p.parse_args()
    args.out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    jobs = []
    for n in names:  # "graph@128x4": a variant at another size
        base, _, size = n.partition("@")
        if base not in VARIANTS:
            p.error(f"unknown variant {base!r}; known: {', '.join(VARIANTS)}")
        hidden, blocks = (args.mlp_hidden, args.mlp_blocks) if base == "mlp" else (args.graph_hidden, args.graph_blocks)
        if size:
            hidden, blocks = (int(v) for v in size.split("x"))
        jobs.append((n, hidden, blocks))
    if args.sequential:
        runs = [_train(k, args.minutes, args.seed, str(args.out_dir), h, b, args.lr, args.batch_size)
                for k, h, b in jobs]
    else:
        with ProcessPoolExecutor(len(jobs)) as pool:
            futures = [pool.submit(_train, k, args.minutes, args.seed, str(args.out_dir), h, b,
                                   args.lr, args.batch_size) for k, h, b in jobs]
            runs = [f.result() for f in futures]
    scores = _score({r["kind"]: r["path"] for r in runs}, args.test_hands, args.fixtures)
    result = {"benchmark": "lifter", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "machine": f"{platform.node()} ({os.cpu_count()} cores, shared and loaded; nice 19, one torch thread "
                         f"per network)", "minutes_cpu_budget": args.minutes,
              "wall_minutes_total": (time.perf_counter() - start) / 60, "training": runs, **scores}
    syn, fix = result["synthetic"], result["fixtures"]
    print(f"{'':24s}{'RR-MPJPE':>10s}{'AUC20-50':>10s}{'x flat':>8s}{'PA-MPJPE':>10s}   fixtures PA / RR (mm)")
    for kind in names + ["flat_at_root_depth"]:
        s = syn[kind]
        f = fix.get(kind, {})
        print(f"{kind:24s}{s['root_relative_mpjpe_mm']:10.2f}{s['root_relative_auc_20_50']:10.3f}"
              f"{s.get('ratio_to_flat', 1.0):8.2f}{s['procrustes_mpjpe_mm']:10.2f}   "
              f"{f.get('procrustes_mpjpe_mm', float('nan')):.2f} / {f.get('root_relative_mpjpe_mm', float('nan')):.2f}")
    for r in runs:
        print(f"{r['kind']}: {r['steps']} steps, {r['cpu_min']:.1f} CPU min, {r['wall_min']:.1f} wall min")
    if args.json_out:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        args.json_out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
