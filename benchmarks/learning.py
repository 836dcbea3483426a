"""Learning benchmark: train on a frozen synthetic world for N minutes, score 200 val images.

    python benchmarks/learning.py --model hand-body-nzl --minutes 20 --json [--preset bench|sign]

The budget counts every network trained, split by the run's plan (`pifhands.training.plan.
RunPlan`, as in `pifhands train --max-minutes`): with the recipe's hand zoom stage on
(`hand_zoom.enabled`, or `--zoom-share S`), the scene network trains for (1 - S) of the minutes
and the zoom network (crop cutting included) for the rest; `--no-hand-zoom` gives all of them to
the scene network. A time budget runs both learning-rate schedules on the training clock. Fixed
seeds; the training images are rendered once into a cache (rendering time is reported, not
counted); evaluation runs outside the budget.

The JSON holds, for the final networks (with the zoom stage and, when one was trained, the same
scene network without it): AP, AR, AP_by_part, AP_visible (visible joints only), AP_by_hand_size,
hand PCK0.2 (of the hand box's longer side), AUC_0_30px, EPE_px and the hands paired; and a curve
of these against training minutes, scored on `--curve-images` val images at scene epochs and
during the zoom training, and the final figures on all val images (phase `final`); drawn as
learning.png in --out.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

# OpenMP threads that spin while waiting starve each other on a busy 2-core machine (steps ran
# 10-30x slower); passive waiting must be chosen before torch starts its thread pool.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pifhands.training import recipe as cfg  # noqa: E402


def summarise(stats: dict[str, Any]) -> dict[str, Any]:
    """The benchmark's figures from `score_predicted` stats."""
    hands = stats.get("hands") or {}
    pooled = hands.get("hands") or next(iter(hands.values()), {})
    vis = stats.get("visible_joints") or {}
    return {"AP": stats["AP"], "AP50": stats.get("AP50"), "AP75": stats.get("AP75"), "AR": stats["AR"],
            "AP_by_part": stats.get("AP_by_part", {}), "AP_visible": vis.get("AP"),
            "AP_by_hand_size": stats["AP_by_hand_size"],
            "PCK0.2": pooled.get("PCK@0.2"), "AUC_0_30px": pooled.get("AUC"), "EPE_px": pooled.get("EPE"),
            "hands": pooled.get("n_hands"), "hands_paired": pooled.get("n_paired"),
            "hands_by_side": {k: {"PCK0.2": v.get("PCK@0.2"), "EPE_px": v.get("EPE"), "paired": v.get("n_paired")}
                              for k, v in hands.items() if k != "hands"},
            "network_ms_per_image": round(stats["network_seconds_per_image"] * 1e3, 1),
            "decoder_ms_per_image": round(stats["decoder_seconds_per_image"] * 1e3, 1),
            "zoom_ms_per_image": round(stats.get("zoom_seconds_per_image", 0.0) * 1e3, 1)}


def score(predictor, pairs) -> dict[str, Any]:
    from pifhands.evaluation.networks import predict_pairs, score_predicted
    return summarise(score_predicted(predict_pairs(predictor, pairs), predictor.model, hands=True))


def curve_point(minutes: float, phase: str, figures: dict[str, Any]) -> dict[str, Any]:
    keep = ("AP", "AR", "AP_visible", "PCK0.2", "AUC_0_30px", "EPE_px", "hands_paired")
    point = {"minutes": round(minutes, 2), "phase": phase, **{k: figures.get(k) for k in keep}}
    for part, ap in figures.get("AP_by_part", {}).items():
        point[f"AP_{part}"] = ap
    return point


def plot_curve(curve: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("AP", "OKS AP"), ("PCK0.2", "hand PCK@0.2"), ("AUC_0_30px", "hand AUC 0-30 px"),
              ("EPE_px", "hand EPE (px)")]
    panels = [(k, t) for k, t in panels if k == "AP" or any(p.get(k) is not None for p in curve)]  # no hands: AP only
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2), squeeze=False)
    axes = axes[0]
    for ax, (key, label) in zip(axes, panels):
        for phase, marker in (("scene", "o-"), ("zoom", "s-"), ("final", "*")):
            pts = [(p["minutes"], p[key]) for p in curve if p["phase"] == phase and p.get(key) is not None]
            if pts:
                ax.plot(*zip(*pts), marker, label=phase if phase != "final" else "final (all val images)",
                        markersize=4 if phase != "final" else 10)
        if key == "AP":
            for part in sorted({k for p in curve for k in p if k.startswith("AP_") and k != "AP_visible"}):
                pts = [(p["minutes"], p[part]) for p in curve if p.get(part) is not None]
                if pts:
                    ax.plot(*zip(*pts), ":", label=part[3:], linewidth=1)
        ax.set_xlabel("training minutes (all networks)")
        ax.set_title(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: the image scale per world: the sign world's hands (55-165 px, median ~90) do not fit the recipes'
#: 129-px training crops at scale 1. Measured 2026-12-20, hand on sign, 20 min (loaded machine):
#: scale 1.0 paired 153/289 val hands, scene-only hand PCK@0.2 0.078 (0.201 with zoom);
#: scale 0.5 paired 256/289, 0.172 (0.317 with zoom).
PRESET_SCALE = {"sign": 0.5}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default="hand-body-nzl")
    p.add_argument("--minutes", type=float, default=20.0, help="training budget of all networks together")
    p.add_argument("--preset", default="bench", choices=["bench", "sign"])
    p.add_argument("--device", default="cpu", help="cpu or cuda (mixed precision where the recipe allows)")
    p.add_argument("--json", action="store_true", help="print only the JSON result")
    p.add_argument("--out", default=None, help="run folder (default /tmp/pifhands-learning-<model>-<preset>)")
    p.add_argument("--train-images", type=int, default=None)
    p.add_argument("--val-images", type=int, default=200)
    p.add_argument("--curve-images", type=int, default=50, help="val images scored at each curve point")
    p.add_argument("--curve-points", type=int, default=4, help="scene epochs scored for the curve (evenly spread)")
    zoom = p.add_mutually_exclusive_group()
    zoom.add_argument("--zoom-share", type=float, default=None, help="train a hand zoom network for this share")
    zoom.add_argument("--no-hand-zoom", action="store_true", help="no zoom network: all minutes to the scene network")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)
    if args.minutes <= 0:
        p.error("--minutes must be positive")

    import torch
    from pifhands.synthetic import scene as synthetic
    from pifhands.training.records import synthetic_records
    from pifhands.training.trainer import Trainer, epoch_files, prepare_process
    from pifhands.training.zoom import train_run_zoom
    from pifhands.inference.predictor import Predictor
    from pifhands.handzoom.stage import HandZoom

    config = cfg.load_recipe(args.model)
    config["dataset"] = "synthetic"
    config["data"]["synthetic_preset"] = args.preset
    if args.train_images:
        config["data"]["train_images"] = args.train_images
    if args.zoom_share is not None:
        config["hand_zoom"].update(enabled=True, share=args.zoom_share)
    if args.no_hand_zoom:
        config["hand_zoom"]["enabled"] = False
    config["augment"]["base_scale"] = PRESET_SCALE.get(args.preset, config["augment"]["base_scale"])
    cfg.apply_overrides(config, args.overrides)  # --set augment.base_scale=... still wins
    # the trainer's plan gives the scene network its share of max_minutes and runs its schedule over it;
    # every epoch is kept for the curve
    config["train"].update(max_minutes=args.minutes, epochs=10_000, seed=0, val_images=0, val_every=10**6,
                           device=args.device, keep_epochs=10_000)
    out = Path(args.out or f"/tmp/pifhands-learning-{args.model}-{args.preset}")
    out.mkdir(parents=True, exist_ok=True)
    for f in out.glob("*"):
        if f.is_file():
            f.unlink()
    t0 = time.perf_counter()
    train = synthetic_records(config, "train", int(config["data"]["train_images"]), progress=not args.json)
    val = list(synthetic.iter_samples(args.preset, "val", args.val_images, args.model))
    t_gen = time.perf_counter() - t0
    prepare_process(config)  # threads and global seeds, as pifhands train sets them
    trainer = Trainer(config, out, train, val[: args.curve_images], progress=not args.json)
    trainer.run()
    plan = trainer.plan
    decoder = cfg.decoder_settings(config, "synthetic")
    scale = float(config["augment"]["base_scale"])
    curve_pairs = val[: args.curve_images]

    # the curve over the scene network's epochs (scored after training, outside the budget)
    curve: list[dict[str, Any]] = []
    epochs = epoch_files(out)
    if epochs:
        n = min(args.curve_points, len(epochs))
        picks = sorted({epochs[round(i * (len(epochs) - 1) / max(1, n - 1))] for i in range(n)})
        for ck in picks:
            data = torch.load(ck, map_location="cpu", weights_only=True)
            seconds = float((data.get("train_state") or {}).get("train_seconds", float("nan")))
            figures = score(Predictor(str(ck), decoder=decoder, scale=scale, hand_zoom=False, device=args.device),
                            curve_pairs)
            curve.append(curve_point(seconds / 60, "scene", figures))

    net = trainer.eval_network().eval()
    scene_train_minutes = trainer.train_seconds / 60
    zoom_summary = None
    if plan.zoom:
        def on_evaluate(znet, run) -> None:
            hz = HandZoom(znet, device=args.device)
            figures = score(Predictor(net, decoder=decoder, scale=scale, hand_zoom=hz, device=args.device), curve_pairs)
            curve.append(curve_point(scene_train_minutes + (zoom_bank_seconds + run.seconds) / 60, "zoom", figures))
        budget = plan.zoom_budget(trainer.train_seconds, trainer.step)
        zoom_bank_seconds = 0.0
        zoom_entry, zoom_summary = train_run_zoom(trainer.recipe, plan, train, out, budget, trainer.step,
                                                  progress=not args.json, device=args.device, on_evaluate=on_evaluate,
                                                  evaluate_every=budget.minutes / 4)
        trainer.zoom_entry = zoom_entry
        trainer.save()  # last.pt and model.pt hold both networks, as pifhands train leaves them
        zoom_bank_seconds = zoom_summary["bank_seconds"]
        for point in curve:  # the bank's seconds were not known while the zoom trained
            if point["phase"] == "zoom":
                point["minutes"] = round(point["minutes"] + zoom_bank_seconds / 60, 2)

    t1 = time.perf_counter()
    result: dict[str, Any] = {
        "model": args.model, "preset": args.preset, "minutes": args.minutes, "device": args.device,
        "base_scale": scale, "overrides": list(args.overrides),
        "scene_train_minutes": round(scene_train_minutes, 2), "images_seen": trainer.images_seen,
        "steps": trainer.step, "epochs": trainer.epoch, "n_val_images": len(val),
        "generation_seconds": round(t_gen, 1), "backbone": config["network"]["backbone"], "out": str(out),
    }
    scene_only = score(Predictor(net, decoder=decoder, scale=scale, hand_zoom=False, device=args.device), val)
    if zoom_summary is not None:
        hz = HandZoom.from_state(zoom_entry, device=args.device)
        with_zoom = score(Predictor(net, decoder=decoder, scale=scale, hand_zoom=hz, device=args.device), val)
        result.update(with_zoom)
        result["hand_zoom"] = {k: v for k, v in zoom_summary.items() if k != "history"}
        zoom_seconds = zoom_summary["train_seconds"] + zoom_summary["bank_seconds"]
        result["hand_zoom"]["train_minutes"] = round(zoom_seconds / 60, 2)
        result["scene_only"] = scene_only
        final_minutes = scene_train_minutes + result["hand_zoom"]["train_minutes"]
        curve.append(curve_point(final_minutes, "final", with_zoom))
    else:
        result.update(scene_only)
        result["hand_zoom"] = None
        curve.append(curve_point(scene_train_minutes, "final", scene_only))
    from pifhands.training.log import read_log
    logged = read_log(out / "log.jsonl")
    result["final_lr"] = {kind: next((r["lr"] for r in reversed(logged) if r.get("type") == kind and "lr" in r), None)
                          for kind in ("train", "zoom")}  # each schedule's end: lr x min_lr_ratio
    result["eval_seconds"] = round(time.perf_counter() - t1, 1)
    result["curve"] = sorted(curve, key=lambda p: p["minutes"])
    plot_curve(result["curve"], out / "learning.png",
               f"{args.model} on {args.preset}, {args.minutes:g} min ({'zoom' if zoom_summary else 'scene only'})")
    (out / "result.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=None if args.json else 1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
