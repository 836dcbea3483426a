"""Masking ablation: does privileged masking recover recall, does fusion add right-hand accuracy?

    python benchmarks/ablation.py --minutes 5 --json
    python benchmarks/ablation.py --model hand --minutes 5 --json

Trains `hand-body-nzl` (or `hand`) on the synthetic MPII+NZL-like set (bench preset, 40 % of the people
left unannotated, `pifhands.synthetic.layouts`) and on the Panoptic-like set (every
person's right hand and nothing else; drawn from other scenes than the MPII+NZL-like set), one
row per strategy, two seeds each, equal training steps for every run, and scores each run on
fully annotated bench validation images. In `hand-body-nzl` the Panoptic-like set's unannotated
types (left hand, arms) are ignored with every strategy, so inverse masking can only remove true
negatives there; in `hand` (one hand type, no sides) its left hands are unannotated hands, the
case inverse masking is for:

| row | training data | strategy |
|---|---|---|
| `default` | MPII+NZL-like | as the annotations come |
| `privileged` | MPII+NZL-like | ignore boxes over the people the complete (MPII-like) annotation lists and MPII+NZL leaves out |
| `privileged-random` (control) | MPII+NZL-like | the same boxes, each moved to a random place |
| `fusion` | MPII+NZL-like + Panoptic-like | privileged + inverse masking on the Panoptic-like set |
| `fusion-no-inverse` (control) | MPII+NZL-like + Panoptic-like | privileged, the Panoptic-like set as it comes |

The step count: `--steps`, or `--minutes` per run converted with the measured seconds per step
of a short timing run of the `default` row (the strategies cost the same per step). Columns
(mean and spread = half the range over the seeds): OKS AP and AR over the whole skeleton, over
the hands (the mean of the left- and right-hand parts) and over the right hand; hand PCK at 0.2
of the hand box and the pixel AUC (0-30 px) for both hands and for the right hand
(`pifhands.evaluation.pck`: hands paired one to one by OKS, an unpaired hand missed at every
threshold); and the mean CIF confidence at the field cell of every ground-truth hand, right-hand
and arm joint, before decoding (what the network learnt a hand looks like). Each run's result is
kept in OUT/runs/ and reused on the next call with the same settings, so an interrupted table
continues where it stopped; `--rescore` recomputes the metrics from the runs' checkpoints.
`--zoom-steps N` also trains each run's hand zoom network (`pifhands.handzoom`) for N steps on
the crops of the hands that run's strategy labels, and scores the run with the zoom stage on.
"""  # noqa: E501
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# OpenMP threads that spin while waiting starve each other on a busy 2-core machine; passive
# waiting must be chosen before torch starts its thread pool.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

#: row -> (datasets joined by '+', strategy, is a control)
ROWS = {
    "default": ("synthetic-mpii-nzl", "default", False),
    "privileged": ("synthetic-mpii-nzl", "privileged", False),
    "privileged-random": ("synthetic-mpii-nzl", "privileged-random", True),
    "fusion": ("synthetic-mpii-nzl+synthetic-panoptic", "fusion", False),
    "fusion-no-inverse": ("synthetic-mpii-nzl+synthetic-panoptic", "privileged", True),
}
#: the Panoptic-like set is drawn from other scenes than the MPII+NZL-like one
PANOPTIC_SEED_OFFSET = 7919
#: the metric columns, in table order
METRICS = ("AP", "AR", "AP_hands", "AR_hands", "AP_right", "AR_right", "PCK0.2_hands", "AUC_hands",
           "PCK0.2_right", "AUC_right", "conf_hands", "conf_right", "conf_arms")


def write_layouts(root: Path, preset: str, n_nzl: int, n_panoptic: int) -> dict:
    """The three synthetic layouts under `root` (kept when already there with the same settings)."""
    from pifhands.synthetic.scene import get_preset
    from pifhands.synthetic.layouts import write_layout

    base = get_preset(preset).split_seed("train")
    plan = {"synthetic-mpii-nzl": ("mpii-nzl", n_nzl, base), "synthetic-mpii": ("mpii", n_nzl, base),
            "synthetic-panoptic": ("panoptic", n_panoptic, base + PANOPTIC_SEED_OFFSET)}
    summary = {}
    for name, (layout, n, seed) in plan.items():
        folder = root / name
        stamp = folder / "ablation_stamp.json"
        want = {"layout": layout, "n": n, "seed": seed, "preset": preset}
        if stamp.is_file() and json.loads(stamp.read_text()) == want:
            summary[name] = want
            continue
        t0 = time.perf_counter()
        info = write_layout(folder, layout, n, seed=seed, preset=preset, split="train")
        stamp.write_text(json.dumps(want))
        summary[name] = dict(want, seconds=round(time.perf_counter() - t0, 1),
                             unannotated_share=info.get("unannotated_share_realised"))
    return summary


def run_config(args, row: str, seed: int, steps: int) -> dict:
    from pifhands.training import recipe as cfg

    dataset, strategy, _ = ROWS[row]
    c = cfg.load_recipe(args.model)
    c["dataset"] = dataset
    c["data"].update(root=str(args.data_root), strategy=strategy,
                     dataset_weights=args.dataset_weights if "+" in dataset else None)
    c["train"].update(epochs=10_000, max_minutes=None, max_steps=int(steps), seed=int(seed), val_images=0)
    c["masking"]["random_seed"] = int(seed)
    # the hand zoom network: trained on the same strategy's records for --zoom-steps (0: none)
    c["hand_zoom"].update(enabled=args.zoom_steps > 0, steps=max(1, int(args.zoom_steps)))
    cfg.apply_overrides(c, args.overrides)
    return c


def train_once(config: dict, out: Path, progress: bool):
    """The scene network of a run and, when the run's recipe enables it, its hand zoom network
    (trained on the same records after the same strategy, stored in last.pt); returns the trainer
    and the zoom summary (None without a zoom network)."""
    from pifhands.training.records import dataset_records
    from pifhands.training.run import train_networks
    from pifhands.training.trainer import Trainer, prepare_process

    train = dataset_records(config, "train")
    prepare_process(config)  # threads and global seeds, as pifhands train sets them
    trainer = Trainer(config, out, train, [], progress=progress)
    train_networks(trainer, train, progress)  # the scene network, then the zoom network, one last.pt
    zoom = json.loads((out / "hand_zoom.json").read_text()) if trainer.zoom_entry else None
    return trainer, zoom


def field_confidence(predictor, image: np.ndarray, sample) -> np.ndarray:
    """(N, K) CIF confidence at the field cell nearest to each ground-truth keypoint (nan: not labelled).

    What the network says at the joints before any decoding: the most direct measure of whether
    it learnt that a hand is a hand (default training on partly annotated people teaches it that
    some are background).
    """
    from pifhands.evaluation.fieldcache import network_fields

    fields, _ = network_fields(predictor, image)
    cif, fx, fy = fields.cif, fields.fx, fields.fy
    stride = predictor.net.stride
    gh, gw = cif.shape[2:]
    out = np.full((len(sample.annotations), cif.shape[0]), np.nan)
    for n, a in enumerate(sample.annotations):
        kp = a.keypoints
        lab = kp[:, 2] > 0
        j = np.clip(np.round(((kp[:, 0] + 0.5) * fx - 0.5) / stride).astype(int), 0, gw - 1)
        i = np.clip(np.round(((kp[:, 1] + 0.5) * fy - 0.5) / stride).astype(int), 0, gh - 1)
        k = np.arange(cif.shape[0])
        out[n, lab] = cif[k[lab], 0, i[lab], j[lab]]
    return out


def _is_right(annotation) -> bool:
    return annotation.extra.get("side") == "right"


def _right_hands_only(sample):
    """The sample with its left hands marked crowd (`hand` model): detections on them are neither hits nor misses."""
    from dataclasses import replace

    anns = [a if _is_right(a) else replace(a, iscrowd=True) for a in sample.annotations]
    return replace(sample, annotations=anns)


def score(network, config: dict, val: list, hand_zoom=True) -> dict:
    """The metric columns of one trained run (a network or a checkpoint path) on the validation pairs.

    `hand-body-nzl`: whole skeleton, hands (mean of the two hand parts), right-hand part.
    `hand` (one instance per hand, no sides): the whole-skeleton and hands columns are the same
    (every hand), the right-hand columns score the right hands with the left ones marked crowd
    (AP: detections on a left hand are ignored) or select the right-hand rows of PCK (hands paired among all hands).
    """
    from pifhands.evaluation.coco import evaluate_oks
    from pifhands.evaluation.pck import collect_errors, hand_metrics, hand_summary
    from pifhands.inference.predictor import Predictor
    from pifhands.skeletons import get_model
    from pifhands.training import recipe as cfg

    km = get_model(config["model"])
    predictor = Predictor(network, decoder=cfg.decoder_settings(config, "synthetic"),
                          scale=float(config["augment"]["base_scale"]), hand_zoom=hand_zoom)
    samples, predictions, conf, right_rows = [], {}, [], []
    for image, sample in val:
        samples.append(sample)
        predictions[sample.image_id] = predictor.predict_arrays([image])[0].annotations
        conf.append(field_confidence(predictor, image, sample))
        right_rows.extend(_is_right(a) for a in sample.annotations)
    conf = np.concatenate(conf) if conf else np.zeros((0, km.n_keypoints))
    whole = evaluate_oks(samples, predictions, km)
    if "right_hand" in km.parts:
        left_idx, right_idx = list(km.parts["left_hand"]), list(km.parts["right_hand"])
        arm_idx = [k for k in range(km.n_keypoints) if k not in set(left_idx) | set(right_idx)]
        left = evaluate_oks(samples, predictions, km, keypoints=left_idx)
        right = evaluate_oks(samples, predictions, km, keypoints=right_idx)
        hands_ap, hands_ar = (left["AP"] + right["AP"]) / 2, (left["AR"] + right["AR"]) / 2
        pck = hand_metrics(samples, predictions, km, normaliser="box")
        pck_hands, pck_right = pck["hands"], pck["right_hand"]
        conf_hands, conf_right = conf[:, left_idx + right_idx], conf[:, right_idx]
    else:  # one instance per hand; sides from the synthetic ground truth
        arm_idx = []
        right = evaluate_oks([_right_hands_only(s) for s in samples], predictions, km)
        hands_ap, hands_ar = whole["AP"], whole["AR"]
        pck_hands = hand_summary(collect_errors(samples, predictions, km, normaliser="box"), "box")
        pck_right = hand_summary(collect_errors(samples, predictions, km, normaliser="box", report=_is_right), "box")
        conf_hands, conf_right = conf, conf[np.asarray(right_rows, dtype=bool)]
    return {"AP": whole["AP"], "AR": whole["AR"], "AP_hands": hands_ap, "AR_hands": hands_ar,
            "AP_right": right["AP"], "AR_right": right["AR"],
            "PCK0.2_hands": pck_hands["PCK@0.2"], "AUC_hands": pck_hands["AUC"],
            "PCK0.2_right": pck_right["PCK@0.2"], "AUC_right": pck_right["AUC"],
            "EPE_hands": pck_hands["EPE"], "hands_paired": pck_hands["n_paired"],
            "hands": pck_hands["n_hands"],
            "conf_hands": float(np.nanmean(conf_hands)),
            "conf_right": float(np.nanmean(conf_right)),
            "conf_arms": float(np.nanmean(conf[:, arm_idx])) if arm_idx else None}


def seconds_per_step(args, n_steps: int = 30) -> float:
    """Measured training seconds per step of the `default` row (after a few warm-up steps)."""
    import tempfile

    config = run_config(args, "default", 0, n_steps)
    config["hand_zoom"]["enabled"] = False
    with tempfile.TemporaryDirectory() as tmp:
        trainer, _ = train_once(config, Path(tmp), progress=False)
        return trainer.train_seconds / max(trainer.step, 1)


def summarise(row: str, runs: list[dict], steps: int) -> dict:
    dataset, strategy, control = ROWS[row]
    out = {"row": row, "dataset": dataset, "strategy": strategy, "control": control, "steps": steps,
           "seeds": [r["seed"] for r in runs]}
    for m in METRICS + ("EPE_hands",):
        vals = [r["metrics"][m] for r in runs if r["metrics"].get(m) is not None]
        if vals:
            out[m] = {"mean": float(np.mean(vals)), "spread": float((max(vals) - min(vals)) / 2),
                      "values": [float(v) for v in vals]}
    out["train_minutes"] = round(float(np.mean([r["train_seconds"] for r in runs])) / 60, 2)
    return out


def table(rows: list[dict]) -> str:
    head = ["row"] + list(METRICS)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["row"] + (" (control)" if r["control"] else "")]
        for m in METRICS:
            v = r.get(m)
            cells.append("–" if v is None else f"{v['mean']:.3f} ± {v['spread']:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=5.0, help="training minutes per run (sets the step count)")
    p.add_argument("--steps", type=int, help="training steps per run (instead of --minutes)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--zoom-steps", type=int, default=0,
                   help="train each run's hand zoom network for this many steps and score with it (0: no zoom)")
    p.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    p.add_argument("--model", default="hand-body-nzl", choices=("hand-body-nzl", "hand"),
                   help="'hand-body-nzl' (both hands and arms: whole-skeleton, hands and right-hand columns) or "
                        "'hand' (one instance per hand: left hands are unannotated hands in the Panoptic-like set, "
                        "the case inverse masking is for)")
    p.add_argument("--train-images", type=int, default=2000, help="MPII+NZL-like training images")
    p.add_argument("--panoptic-images", type=int, default=1000, help="Panoptic-like training images")
    p.add_argument("--dataset-weights", default="0.7,0.3", help="MPII+NZL-like, Panoptic-like shares (fusion rows)")
    p.add_argument("--val-images", type=int, default=100, help="fully annotated bench validation images")
    p.add_argument("--data-root", type=Path, default=Path("/tmp/pifhands-ablation/datasets"))
    p.add_argument("--out", type=Path, default=None,
                   help="runs and table (default /tmp/pifhands-ablation/out, out-hand for --model hand)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", action="store_true", help="print only the JSON rows, one per line")
    p.add_argument("--rescore", action="store_true",
                   help="recompute the metrics of finished runs from their OUT/<row>-seed<k>/last.pt (no training)")
    args = p.parse_args(argv)
    if args.out is None:
        args.out = Path("/tmp/pifhands-ablation") / ("out" if args.model == "hand-body-nzl" else f"out-{args.model}")

    from pifhands.synthetic import scene as synthetic

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    t_start = time.perf_counter()
    layouts = write_layouts(args.data_root, "bench", args.train_images, args.panoptic_images)
    say(f"layouts: {json.dumps(layouts)}")
    steps = args.steps
    rate = None
    if not steps:
        rate = seconds_per_step(args)
        steps = max(1, int(args.minutes * 60 / rate))
        say(f"{rate:.3f} s per step measured: {args.minutes:g} minutes = {steps} steps per run")
    val = list(synthetic.iter_samples("bench", "val", args.val_images, args.model))
    runs_dir = args.out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, list[dict]] = {}
    for row in args.rows:
        for seed in args.seeds:
            config = run_config(args, row, seed, steps)
            key = {"row": row, "seed": seed, "steps": steps, "model": args.model, "val_images": args.val_images,
                   "layouts": {k: {kk: v[kk] for kk in ("n", "seed")} for k, v in layouts.items()},
                   "weights": config["data"]["dataset_weights"], "overrides": args.overrides,
                   "zoom_steps": args.zoom_steps}
            cached = runs_dir / f"{row}-seed{seed}.json"
            if cached.is_file():
                old = json.loads(cached.read_text())
                if old.get("key") == key:
                    last = args.out / f"{row}-seed{seed}" / "last.pt"
                    if args.rescore and last.is_file():
                        old["metrics"] = score(str(last), config, val)
                        cached.write_text(json.dumps(old, indent=1))
                        say(f"{row} seed {seed}: rescored from {last}")
                    else:
                        say(f"{row} seed {seed}: reused {cached}")
                    results.setdefault(row, []).append(old)
                    continue
            t0 = time.perf_counter()
            run_dir = args.out / f"{row}-seed{seed}"
            trainer, zoom = train_once(config, run_dir, progress=not args.json)
            hand_zoom = True
            if zoom is not None:
                from pifhands.handzoom.stage import HandZoom
                hand_zoom = HandZoom.from_state(trainer.zoom_entry)
            metrics = score(trainer.eval_network().eval(), config, val, hand_zoom=hand_zoom)
            zoom_seconds = 0.0 if zoom is None else zoom["train_seconds"] + zoom["bank_seconds"]
            run = {"key": key, "seed": seed, "steps": trainer.step,
                   "train_seconds": trainer.train_seconds + zoom_seconds,
                   "zoom": None if zoom is None else {k: v for k, v in zoom.items() if k != "history"},
                   "wall_seconds": round(time.perf_counter() - t0, 1), "metrics": metrics}
            cached.write_text(json.dumps(run, indent=1))
            results.setdefault(row, []).append(run)
            say(f"{row} seed {seed}: " + ", ".join(f"{m} {metrics[m]:.3f}" for m in METRICS
                                                   if metrics.get(m) is not None))
    rows = [summarise(row, results[row], steps) for row in args.rows]
    (args.out / "ablation.json").write_text(json.dumps({"rows": rows, "layouts": layouts,
                                                       "seconds_per_step": rate, "steps": steps}, indent=1))
    (args.out / "ablation.md").write_text(table(rows) + "\n")
    for r in rows:
        print(json.dumps(r))
    if not args.json:
        print(table(rows))
    say(f"total {(time.perf_counter() - t_start) / 60:.1f} min; table in {args.out / 'ablation.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
