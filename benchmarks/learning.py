"""Learning benchmark: train on the frozen `bench` synthetic world for N minutes, score the 200 val images.

    python benchmarks/learning.py --model hand-body-nzl --minutes 20 --json

Fixed seeds; the training images are generated once into a cache (generation time is reported,
not counted), validation runs outside the training budget. Prints a JSON object with AP, AR,
AP_by_hand_size, AP_by_part, the number of training images seen and an AP-versus-minutes curve
(also written as ap.png in --out).
"""
from __future__ import annotations

import argparse
import os
import json
import sys
import time
from pathlib import Path

# OpenMP threads that spin while waiting starve each other on a busy 2-core machine (steps ran
# 10-30x slower); passive waiting must be chosen before torch starts its thread pool.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pifhands.training import recipe as cfg  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default="hand-body-nzl")
    p.add_argument("--minutes", type=float, default=20.0)
    p.add_argument("--json", action="store_true", help="print only the JSON result")
    p.add_argument("--out", default=None, help="run folder (default /tmp/pifhands-learning-<model>)")
    p.add_argument("--train-images", type=int, default=None)
    p.add_argument("--val-images", type=int, default=200)
    p.add_argument("--curve-images", type=int, default=50, help="val images scored after each epoch (curve)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args(argv)

    from pifhands.synthetic import scene as synthetic
    from pifhands.training.records import synthetic_records
    from pifhands.training.trainer import Trainer, prepare_process

    config = cfg.load_recipe(args.model)
    config["dataset"] = "synthetic"
    config["data"]["synthetic_preset"] = "bench"
    if args.train_images:
        config["data"]["train_images"] = args.train_images
    config["train"].update(max_minutes=args.minutes, epochs=10_000, seed=0, val_images=args.curve_images)
    config["optim"]["schedule_clock"] = "time"
    cfg.apply_overrides(config, args.overrides)
    out = Path(args.out or f"/tmp/pifhands-learning-{args.model}")
    if out.exists():
        for f in out.glob("*"):
            if f.is_file():
                f.unlink()
    t0 = time.perf_counter()
    train = synthetic_records(config, "train", int(config["data"]["train_images"]))
    val = list(synthetic.iter_samples("bench", "val", args.val_images, args.model))
    t_gen = time.perf_counter() - t0
    prepare_process(config)  # threads and global seeds, as pifhands train sets them
    trainer = Trainer(config, out, train, val, progress=not args.json)
    trainer.run()
    # final score on all val images, outside the budget
    from pifhands.evaluation.networks import Predictor, evaluate_predictor
    net = trainer.eval_network().eval()
    predictor = Predictor(net, decoder=cfg.decoder_settings(config, "synthetic"),
                          scale=float(config["augment"]["base_scale"]))
    t1 = time.perf_counter()
    stats = evaluate_predictor(predictor, val)
    result = {
        "model": args.model, "minutes": args.minutes, "train_minutes": round(trainer.train_seconds / 60, 2),
        "images_seen": trainer.images_seen, "steps": trainer.step, "epochs": trainer.epoch,
        "AP": stats["AP"], "AP50": stats.get("AP50"), "AP75": stats.get("AP75"), "AR": stats["AR"],
        "AP_by_hand_size": stats["AP_by_hand_size"], "AP_by_part": stats.get("AP_by_part", {}),
        "visible_joints": stats.get("visible_joints"),
        "n_val_images": stats["n_images"], "eval_seconds": round(time.perf_counter() - t1, 1),
        "generation_seconds": round(t_gen, 1),
        "network_ms_per_image": round(stats["network_seconds_per_image"] * 1e3, 1),
        "decoder_ms_per_image": round(stats["decoder_seconds_per_image"] * 1e3, 1),
        "curve": [{"minutes": round(h["train_seconds"] / 60, 2), "AP": h.get("AP"), "AR": h.get("AR")}
                  for h in trainer.history],
        "backbone": config["network"]["backbone"], "out": str(out),
    }
    (out / "result.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=None if args.json else 1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
