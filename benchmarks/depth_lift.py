"""Depth lifting on the RGB-D synthetic world: ground-truth 2D first, then a trained 2D network end to end.

    python benchmarks/depth_lift.py --images 20 --json [out.json] [--checkpoint last.pt] [--figures docs/images]

The scenes are the bench world's val images with depth (`pifhands.synthetic.depth`): every body
part's capsule radii exactly 20 % above or below the surface offsets the lifter assumes
(`radius_mode='extreme'`), 20 % of the pixels without a reading (holes), noise 1 mm: flat
(`noise_growth` 0), and, second, 1 mm at 1 m growing with the square of the distance (the world's
default). Ground-truth 2D: each labelled joint (v > 0) at its exact position, confidence 1.

Per keypoint model (hand, body-mpii) it reports: the share of labelled keypoints that got a
finite 3D position or an explicit status; the statuses; the mean / median 3D error of the joints
the depth map shows (ground truth `keypoints_3d_occluded` 0) that were accepted (measured or
filled), with the surface correction and without it (the raw surface read back-projected; its
mean z error is the uncorrected surface bias); the
error of every depth-visible joint whatever its status; the occluded joints: how many, the share
flagged (any status of `lifting.DROPPED`: occluded, breaks_bone, off_surface, no_depth), the share of
flags that are right; error by joint and a PCK-3D curve (0-50 mm). Partial 2D (`--conditions`): the
flat-noise scenes again with joints taken away before lifting (`removed_joints`: 10, 30, 60 % at random,
the DIP and MCP joints of the four fingers, one finger, all but the tips and the wrist; seeds fixed),
per condition the share of the given depth-visible joints measured and their mean 3D error; the same
on scenes with a realistic sensor (`REALISTIC`), with and without its depth-to-colour misregistration.
With --checkpoint, the same scenes end to end: the network's 2D
predictions lifted, paired with the ground truth by OKS, scored with `evaluation.metrics3d`.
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

MODELS = ("hand", "body-mpii")
RADIUS_ERROR = 0.2
#: what the 2D side gives the lifting besides positions: nothing, the ground truth's COCO visibility
#: (covered by another part in the image), the learned lifter's hand shapes (--lifter), both
SIGNALS = {"depth": (False, False), "visibility": (True, False),
           "lifter": (False, True), "visibility+lifter": (True, True)}
OCCLUSION_KEYS = ("visible_accepted_mean_error_mm", "visible_accepted_median_error_mm", "visible_flagged", "occluded",
                  "occluded_flagged_share", "flags_correct_share", "occluded_flagged_mean_error_mm",
                  "occluded_flagged_median_error_mm", "occluded_unflagged_mean_error_mm", "statuses")


def scenes(n: int, config) -> list:
    from pifhands.synthetic.config import PRESETS
    from pifhands.synthetic.depth import generate_rgbd_scene

    cfg = PRESETS["bench"]
    return [generate_rgbd_scene(cfg, (cfg.val_seed, i), config) for i in range(n)]


#: the realistic sensor's effects on top of the flat-noise world (`synthetic.depth.sensor`): disparity-like
#: quantisation (2.5 mm steps at 1 m, x (z / 1 m)^2), no depth within 1 px of silhouette edges, dark or glossy
#: parts (30 % of them) losing 60 % of their pixels, the depth map 1-2 px off the colour image (and a second
#: variant with all of them but the misregistration)
REALISTIC = {"quant_mm_at_1m": 2.5, "edge_dropout_px": 1, "dark_share": 0.3, "dark_dropout": 0.6,
             "misregistration_px": 2.0}
#: partial 2D input: the same scenes with joints taken away before lifting (seeded per image)
CONDITIONS = ("complete", "random_10", "random_30", "random_60", "dip_mcp", "one_finger", "tips_wrist")
#: conditions that name hand joints (the others apply to any model)
HAND_CONDITIONS = ("dip_mcp", "one_finger", "tips_wrist")
CONDITION_SEED = 20261225
FINGERS = ("thumb", "index", "middle", "ring", "little")


def removed_joints(condition: str, model, labelled: np.ndarray, seed) -> np.ndarray:
    """(N, K) bool: the labelled joints a partial-2D condition takes away.

    `random_P`: P % of each instance's labelled joints, drawn without replacement; `dip_mcp`: the DIP
    and MCP joints of the four fingers (3 and 1); `one_finger`: all joints of one finger, drawn per
    instance; `tips_wrist`: everything but the five tips and the wrist."""
    n, k = labelled.shape
    rng = np.random.default_rng(seed)
    out = np.zeros((n, k), bool)
    if condition == "complete":
        return out
    if condition.startswith("random_"):
        share = int(condition.split("_")[1]) / 100.0
        for i in range(n):
            idx = np.flatnonzero(labelled[i])
            out[i, rng.choice(idx, int(round(share * len(idx))), replace=False)] = True
        return out
    names = list(model.keypoints)
    if condition == "dip_mcp":
        cols = [names.index(f"{f}{j}") for f in FINGERS[1:] for j in (1, 3)]
        out[:, cols] = True
    elif condition == "one_finger":
        finger = rng.integers(0, len(FINGERS), n)
        for i in range(n):
            out[i, [names.index(f"{FINGERS[finger[i]]}{j}") for j in range(1, 5)]] = True
    elif condition == "tips_wrist":
        keep = [names.index("wrist")] + [names.index(f"{f}4") for f in FINGERS]
        out[:, np.setdiff1d(np.arange(k), keep)] = True
    else:
        raise ValueError(f"unknown condition {condition!r}")
    return out & labelled


def gt_lift(rgbds: list, model: str, prior=None, visibility: bool = False, condition: str = "complete") -> dict:
    """Arrays over all labelled keypoints of all instances: error, z error, status, occluded, depth, joint index,
    and the error and z error of the raw surface read (no surface correction). `prior`: a
    `depth.lifting.PriorFn` (the learned lifter's shapes judge the readings); `visibility`: the ground
    truth's COCO visibility goes in (v = 1, covered in the image by another part: occluded, not read);
    `condition`: the partial-2D condition (`removed_joints`) whose joints are given with confidence 0
    (`given` says which labelled joints went in)."""
    from pifhands.depth.results import covered_by_visibility
    from pifhands.depth.camera import back_project
    from pifhands.depth.config import LiftConfig
    from pifhands.depth.lifting import lift_keypoints
    from pifhands.skeletons import get_model
    from pifhands.synthetic.depth import rgbd_to_sample

    km = get_model(model)
    cols = {k: [] for k in ("err", "dz", "raw_err", "raw_dz", "status", "occluded", "z", "joint", "finite", "pred",
                            "gt", "given")}
    for i, r in enumerate(rgbds):
        s = rgbd_to_sample(r, model, i + 1, f"{i:06d}.jpg")
        if not s.annotations:
            continue
        kps = np.stack([a.keypoints for a in s.annotations])
        gt = np.stack([np.asarray(a.extra["keypoints_3d"]) for a in s.annotations])
        occ = np.stack([np.asarray(a.extra["keypoints_3d_occluded"]) for a in s.annotations]).astype(bool)
        inp = kps.copy()
        inp[..., 2] = (kps[..., 2] > 0).astype(float)
        gone = removed_joints(condition, km, kps[..., 2] > 0, (CONDITION_SEED, i))
        inp[gone] = 0.0
        res = lift_keypoints(inp, r.depth_mm, r.intrinsics, km, LiftConfig(),
                             hidden=covered_by_visibility(kps) if visibility else None,
                             prior=prior(km, inp) if prior is not None else None)
        lab = kps[..., 2] > 0
        raw = back_project(kps[lab][:, :2], res.surface_mm[lab], r.intrinsics)
        cols["raw_err"].append(np.linalg.norm(raw - gt[lab], axis=1))
        cols["raw_dz"].append(res.surface_mm[lab] - gt[..., 2][lab])
        cols["err"].append(np.linalg.norm(res.points - gt, axis=2)[lab])
        cols["dz"].append((res.points[..., 2] - gt[..., 2])[lab])
        cols["status"].append(res.status[lab])
        cols["occluded"].append(occ[lab])
        cols["z"].append(gt[..., 2][lab])
        cols["joint"].append(np.broadcast_to(np.arange(km.n_keypoints), lab.shape)[lab])
        cols["finite"].append(np.isfinite(res.points).all(axis=2)[lab])
        cols["given"].append(~gone[lab])
        cols["pred"].append(res.points)
        cols["gt"].append(np.where(lab[..., None], gt, np.nan))
    out = {k: np.concatenate(v) for k, v in cols.items() if k not in ("pred", "gt")}
    out["pred"], out["gt"] = cols["pred"], cols["gt"]
    return out


def summarise(a: dict, model: str) -> dict:
    """The figures of one model."""
    from pifhands.depth.lifting import ACCEPTED, DROPPED, STATUSES
    from pifhands.evaluation.metrics3d import pck_curves
    from pifhands.skeletons import get_model

    km = get_model(model)
    st, occ = a["status"], a["occluded"]
    visible = ~occ
    accepted = np.isin(st, ACCEPTED)
    flagged = np.isin(st, DROPPED)
    va = visible & accepted
    thresholds = np.linspace(0.0, 50.0, 20)
    errors = np.full((int(va.sum()), km.n_keypoints), np.nan)
    errors[np.arange(int(va.sum())), a["joint"][va]] = a["err"][va]
    _, curve, auc = pck_curves(errors, thresholds)
    per_joint = {km.keypoints[j]: round(float(a["err"][va & (a["joint"] == j)].mean()), 2)
                 for j in range(km.n_keypoints) if (va & (a["joint"] == j)).any()}
    bins = {}
    for lo, hi in ((0, 1000), (1000, 2000), (2000, 3000), (3000, 20000)):
        m = va & (a["z"] >= lo) & (a["z"] < hi)
        if m.any():
            bins[f"{lo}-{hi} mm"] = {"n": int(m.sum()), "mean_error_mm": round(float(a["err"][m].mean()), 2)}
    n = len(st)
    return {
        "labelled_keypoints": n,
        "finite_or_status_share": float(np.mean(a["finite"] | np.isin(st, range(len(STATUSES))))),
        "finite_share": round(float(a["finite"].mean()), 4),
        "statuses": {STATUSES[k]: int((st == k).sum()) for k in range(len(STATUSES))},
        "depth_visible": int(visible.sum()),
        "visible_accepted": int(va.sum()),
        "visible_accepted_mean_error_mm": round(float(a["err"][va].mean()), 2),
        "visible_accepted_median_error_mm": round(float(np.median(a["err"][va])), 2),
        "visible_accepted_mean_error_uncorrected_mm": round(float(a["raw_err"][va].mean()), 2),
        "uncorrected_surface_bias_z_mm": round(float(a["raw_dz"][va].mean()), 2),
        "corrected_bias_z_mm": round(float(a["dz"][va].mean()), 2),
        "visible_all_mean_error_mm": round(float(np.nanmean(a["err"][visible])), 2),
        "visible_all_median_error_mm": round(float(np.nanmedian(a["err"][visible])), 2),
        "visible_flagged": int((visible & flagged).sum()),
        "occluded": int(occ.sum()),
        "occluded_flagged_share": round(float(flagged[occ].mean()), 4) if occ.any() else None,
        "flags_correct_share": round(float(occ[flagged].mean()), 4) if flagged.any() else None,
        "occluded_unflagged_mean_error_mm": round(float(np.nanmean(a["err"][occ & ~flagged])), 2)
        if (occ & ~flagged).any() else None,
        "occluded_flagged_mean_error_mm": round(float(np.nanmean(a["err"][occ & flagged])), 2)
        if (occ & flagged).any() else None,
        "occluded_flagged_median_error_mm": round(float(np.nanmedian(a["err"][occ & flagged])), 2)
        if (occ & flagged).any() else None,
        # the surface offsets are off by exactly radius_error of each joint's radius in these scenes: the
        # mean error that mismatch alone leaves on the joints above, with everything else exact
        "offset_mismatch_floor_mm": round(float(np.mean(RADIUS_ERROR *
                                                        np.asarray(km.surface_offset_mm)[a["joint"][va]])),
                                          2) if km.surface_offset_mm else None,
        "error_by_depth": bins,
        "error_by_joint_mm": per_joint,
        "pck3d_0_50": {"thresholds_mm": thresholds.round(2).tolist(), "pck": np.round(curve, 4).tolist(),
                       "auc": round(float(auc), 4)},
    }


def summarise_partial(a: dict) -> dict:
    """The figures of one partial-2D condition: of the given, depth-visible joints, the share measured
    (status measured or filled) and their 3D error; the statuses of the given joints."""
    from pifhands.depth.lifting import ACCEPTED, STATUSES

    given_visible = a["given"] & ~a["occluded"]
    accepted = np.isin(a["status"], ACCEPTED)
    ok = given_visible & accepted
    st = a["status"][a["given"]]
    return {"given": int(a["given"].sum()), "given_depth_visible": int(given_visible.sum()),
            "measured_share": round(float(ok.sum() / max(given_visible.sum(), 1)), 4),
            "mean_error_mm": round(float(a["err"][ok].mean()), 2) if ok.any() else None,
            "median_error_mm": round(float(np.median(a["err"][ok])), 2) if ok.any() else None,
            "occluded_given": int((a["given"] & a["occluded"]).sum()),
            "occluded_flagged_share": round(float((~accepted)[a["given"] & a["occluded"]].mean()), 4)
            if (a["given"] & a["occluded"]).any() else None,
            "statuses": {name: int((st == code).sum()) for code, name in enumerate(STATUSES) if (st == code).any()}}


def partial_2d(rgbds: list, conditions, prior=None) -> dict:
    """Per model and condition (hand conditions for the hand model only) the `summarise_partial` figures,
    with the error ratio to the complete hands'."""
    out = {}
    for model in MODELS:
        rows = {}
        for cond in ("complete",) + tuple(c for c in conditions if c != "complete"):
            if cond in HAND_CONDITIONS and model != "hand":
                continue
            rows[cond] = summarise_partial(gt_lift(rgbds, model, prior, condition=cond))
            if prior is not None:
                rows[cond]["with_lifter"] = True
        base = rows["complete"]["mean_error_mm"]
        for r in rows.values():
            r["error_ratio_to_complete"] = round(r["mean_error_mm"] / base, 3) if r["mean_error_mm"] and base else None
        out[model] = rows
    return out


def end_to_end(rgbds: list, checkpoint: str, model_hint: str | None, prior=None) -> dict:
    from pifhands.depth.results import lift_annotations
    from pifhands.evaluation.coco import evaluate_oks
    from pifhands.evaluation.depth3d import score_3d
    from pifhands.inference.predictor import Predictor
    from pifhands.synthetic.depth import rgbd_to_sample

    predictor = Predictor(checkpoint, device="cpu")
    model = predictor.model.name
    samples, preds = [], {}
    t0 = time.perf_counter()
    for i, r in enumerate(rgbds):
        s = rgbd_to_sample(r, model, i + 1, f"{i:06d}.jpg")
        p = predictor.predict_arrays([r.scene.image])[0]
        samples.append(s)
        preds[s.image_id] = lift_annotations(p.annotations, r.depth_mm, r.intrinsics, prior=prior)
    seconds = time.perf_counter() - t0
    report = score_3d(samples, preds, model)
    ap = evaluate_oks(samples, preds, model)

    def brief(m: dict) -> dict:
        return {v: {"mpjpe_mm": round(m[v]["mpjpe"], 2), "median_mm": round(m[v]["median"], 2),
                    "auc_0_50": round(m[v]["auc"]["0_50"], 4), "auc_20_50": round(m[v]["auc"]["20_50"], 4),
                    "n_joints": m[v]["n_joints"], "n_missed": m[v]["n_missed"]} for v in m if isinstance(m[v], dict)
                and "mpjpe" in m[v]}

    return {"checkpoint": checkpoint, "model": model, "AP_2d": round(float(ap["AP"]), 4),
            "seconds_per_image": round(seconds / max(len(rgbds), 1), 2),
            "statuses": report["statuses_of_labelled_joints"],
            "parts": {k: brief(v) for k, v in report["parts"].items()},
            "parts_depth_visible": {k: brief(v) for k, v in report.get("parts_depth_visible", {}).items()}}


def figures(result: dict, hand_run: dict, out: Path, example=None) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pifhands.skeletons import get_model
    from pifhands.viz.figure import save_figure

    out.mkdir(parents=True, exist_ok=True)
    written = []
    if example is not None:  # the first scene: image and depth map side by side
        fig, axes = plt.subplots(1, 2, figsize=(9, 4.6), dpi=72)
        axes[0].imshow(example.scene.image)
        shown = axes[1].imshow(example.depth_mm / 1000.0, cmap="turbo_r")
        fig.colorbar(shown, ax=axes[1], fraction=0.046, label="depth (m); white: no reading")
        for a, title in zip(axes, ("bench val image 0", "its depth map (radii +-20 %, 20 % holes, 1 mm noise)")):
            a.set_title(title, fontsize=9)
            a.axis("off")
        written.append(save_figure(fig, out / "depth_rgbd_bench_0.png", tight_layout=True))
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.4))
    for ax, model in zip(axes, ("hand", "body-mpii")):
        h = result["variants"]["flat_1mm"][model]
        g = result["variants"]["growing_1mm_at_1m"][model]
        names = list(h["error_by_joint_mm"])
        x = np.arange(len(names))
        ax.bar(x - 0.2, [h["error_by_joint_mm"][n] for n in names], 0.4, label="noise 1 mm flat")
        ax.bar(x + 0.2, [g["error_by_joint_mm"].get(n, np.nan) for n in names], 0.4, label="1 mm at 1 m, x (z/1 m)^2")
        ax.set_xticks(x, names, rotation=60, fontsize=8)
        ax.set_ylabel("mean 3D error (mm)")
        ax.set_title(f"Depth lifting, ground-truth 2D: depth-visible accepted {model} joints, by joint", fontsize=10)
        ax.legend(fontsize=8)
    written.append(save_figure(fig, out / "depth_lift_error_by_joint.png", tight_layout=True))
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for key, label in (("flat_1mm", "noise 1 mm flat"), ("growing_1mm_at_1m", "1 mm at 1 m, x (z/1 m)^2")):
        for model, style in (("hand", "-"), ("body-mpii", "--")):
            c = result["variants"][key][model]["pck3d_0_50"]
            ax.plot(c["thresholds_mm"], c["pck"], style, label=f"{model}, {label} (AUC {c['auc']:.2f})")
    ax.set_xlabel("threshold (mm)")
    ax.set_ylabel("PCK-3D")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("PCK-3D, depth-visible accepted joints")
    written.append(save_figure(fig, out / "depth_lift_pck3d.png"))
    # a lifted hand beside its ground truth: the instance with the most accepted joints nearest the camera
    km = get_model("hand")
    best, best_key = None, None
    for pred, gt in zip(hand_run["pred"], hand_run["gt"]):
        for p, t in zip(pred, gt):
            ok = np.isfinite(t).all(axis=1) & np.isfinite(p).all(axis=1)
            if ok.sum() >= 18:
                key = (float(np.nanmedian(t[:, 2])), -int(ok.sum()))
                if best_key is None or key < best_key:
                    best, best_key = (p, t), key
    if best is not None:
        p, t = best
        fig = plt.figure(figsize=(5.5, 5))
        ax = fig.add_subplot(projection="3d")
        for pts, truth in ((t, True), (p, False)):
            view = np.stack([pts[:, 0], pts[:, 2], -pts[:, 1]], axis=1)  # x right, depth away, up
            for i, (a, b) in enumerate(km.bones):
                if np.isfinite(view[[a, b]]).all():
                    ax.plot(*view[[a, b]].T, color="black" if truth else km.bone_colors[i], lw=1 if truth else 2.5,
                            alpha=0.8 if truth else 1.0,
                            label=("ground truth" if truth else "lifted (GT 2D)") if i == 0 else None)
            ax.scatter(*view.T, color="black" if truth else "tab:red", s=6)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("depth z (mm)")
        ax.set_zlabel("-y (mm)")
        ax.view_init(elev=20, azim=-65)
        ax.set_box_aspect((np.ptp(t[:, 0][np.isfinite(t[:, 0])]) + 1, max(np.ptp(t[:, 2][np.isfinite(t[:, 2])]), 40.0),
                           np.ptp(t[:, 1][np.isfinite(t[:, 1])]) + 1))
        ax.set_title(f"A lifted hand {best_key[0]:.0f} mm from the camera")
        ax.legend(fontsize=8, loc="upper left")
        written.append(save_figure(fig, out / "depth_lift_hand_3d.png"))
    return written


def main() -> int:
    from pifhands.synthetic.depth import DepthWorldConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--images", type=int, default=20)
    ap.add_argument("--checkpoint", help="a trained 2D checkpoint for the end-to-end part")
    ap.add_argument("--json", dest="json_out", nargs="?", const="-", metavar="FILE",
                    help="the results as JSON: to FILE, or to standard output without one")
    ap.add_argument("--figures", help="folder for the PNG figures")
    ap.add_argument("--lifter", help="a lifter file (pifhands train-lifter): also lift with its hand shapes as the "
                                     "prior that flags occluded joints, and end to end with it")
    ap.add_argument("--conditions", nargs="*", default=list(CONDITIONS), choices=CONDITIONS, metavar="C",
                    help="partial-2D conditions on the flat-noise scenes (and the realistic sensor's): "
                         f"{', '.join(CONDITIONS)} (default all; none: skip)")
    ap.add_argument("--no-realistic", action="store_true",
                    help="skip the partial-2D conditions on the scenes with the realistic sensor (REALISTIC: "
                         "quantisation, edge and dark-surface dropout, misregistration)")
    args = ap.parse_args()
    prior = None
    if args.lifter:
        from pifhands.lifter.checkpoint import load_lifter
        from pifhands.lifter.results import depth_prior
        prior = depth_prior(load_lifter(args.lifter))
    result = {"images": args.images, "world": {}, "variants": {}, "occlusion_signals": {}, "lifter": args.lifter,
              "partial_2d": {}, "partial_2d_lifter": {}}
    hand_run = example = None
    t0 = time.perf_counter()
    for key, growth in (("flat_1mm", 0.0), ("growing_1mm_at_1m", 2.0)):
        config = DepthWorldConfig(radius_mode="extreme", radius_error=RADIUS_ERROR, hole_share=0.2, noise_mm_at_1m=1.0,
                                  noise_growth=growth)
        result["world"][key] = config.to_dict()
        rgbds = scenes(args.images, config)
        result["variants"][key] = {}
        result["occlusion_signals"][key] = {}
        for model in MODELS:
            a = gt_lift(rgbds, model)
            result["variants"][key][model] = summarise(a, model)
            if key == "flat_1mm" and model == "hand":
                hand_run, example = a, rgbds[0]
            signals = {}
            for name, (visibility, use_prior) in SIGNALS.items():
                if use_prior and prior is None:
                    continue
                full = summarise(gt_lift(rgbds, model, prior if use_prior else None, visibility), model)
                signals[name] = {k: full[k] for k in OCCLUSION_KEYS}
            result["occlusion_signals"][key][model] = signals
        if args.conditions and key == "flat_1mm":
            result["partial_2d"][key] = partial_2d(rgbds, args.conditions)
            if prior is not None:
                result["partial_2d_lifter"][key] = partial_2d(rgbds, args.conditions, prior)
        if args.checkpoint and key == "flat_1mm":
            result["end_to_end"] = end_to_end(rgbds, args.checkpoint, None)
            if prior is not None:
                result["end_to_end_lifter"] = end_to_end(rgbds, args.checkpoint, None, prior)
    for key, effects in (("realistic_sensor", REALISTIC),
                         ("realistic_registered", {**REALISTIC, "misregistration_px": 0.0})):
        if not args.conditions or args.no_realistic:
            break
        config = DepthWorldConfig(radius_mode="extreme", radius_error=RADIUS_ERROR, hole_share=0.2, noise_mm_at_1m=1.0,
                                  noise_growth=0.0, **effects)
        result["world"][key] = config.to_dict()
        rgbds = scenes(args.images, config)
        result["partial_2d"][key] = partial_2d(rgbds, args.conditions)
        if prior is not None:
            result["partial_2d_lifter"][key] = partial_2d(rgbds, args.conditions, prior)
    result["seconds"] = round(time.perf_counter() - t0, 1)
    if args.figures:
        result["figures"] = [str(p) for p in figures(result, hand_run, Path(args.figures), example)]
    text = json.dumps(result, indent=1)
    if args.json_out == "-":
        print(text)
        return 0
    if args.json_out:
        from pifhands._util.atomic import write_text_atomic
        write_text_atomic(args.json_out, text)
    for key, per_model in result["variants"].items():
        for model, r in per_model.items():
            print(f"{key:18s} {model:10s} visible accepted {r['visible_accepted_mean_error_mm']:6.2f} mm "
                  f"(median {r['visible_accepted_median_error_mm']:.2f}; uncorrected "
                  f"{r['visible_accepted_mean_error_uncorrected_mm']:.2f}, "
                  f"z bias {r['uncorrected_surface_bias_z_mm']:+.2f})"
                  f"  status coverage {100 * r['finite_or_status_share']:.0f} %  occluded {r['occluded']} flagged "
                  f"{r['occluded_flagged_share']}  flags right {r['flags_correct_share']}")
    for key, per_model in result["occlusion_signals"].items():
        for model, signals in per_model.items():
            for name, r in signals.items():
                print(f"{key:18s} {model:10s} {name:18s} occluded flagged {r['occluded_flagged_share']}  flags right "
                      f"{r['flags_correct_share']}  visible accepted {r['visible_accepted_mean_error_mm']} mm")
    for table, label in (("partial_2d", ""), ("partial_2d_lifter", " +lifter")):
        for key, per_model in result[table].items():
            for model, rows in per_model.items():
                for cond, r in rows.items():
                    print(f"{key:18s} {model:10s} {cond + label:20s} given depth-visible {r['given_depth_visible']:5d}"
                          f"  measured {100 * r['measured_share']:5.1f} %  mean error {r['mean_error_mm']} mm "
                          f"(x{r['error_ratio_to_complete']} of complete)  occluded flagged "
                          f"{r['occluded_flagged_share']}")
    if "end_to_end" in result:
        print("end to end:", json.dumps(result["end_to_end"]["parts"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
