"""Decoder benchmark, like for like: our greedy decoder and OpenPifPaf's C++ CifCaf on the same fields.

    python benchmarks/decoder.py [--json] [--scenes 5] [--repeats 15] [--peer-python PATH]

For `hand` and `hand-body-nzl`, and bench-preset 641x641 scenes with 1, 6, 20 and 40 people, the
ground truth is encoded to fields (stride 8), a background level drawn from U(0.01, 0.05) is
added to every confidence channel, and both decoders decode those fields with the same
thresholds (the recipe's, see configs/). The peer runs in its own virtual environment
(`shared/peers/install_openpifpaf.sh`), fed through `benchmarks/peer_pifpaf_decode.py`;
The peer's python comes from `--peer-python`, else the environment
variable `PIFHANDS_PEER_PYTHON`; `peer_median_ms` is null when neither names one that runs. Both decoders' OKS AP on the
same fields is reported too, so that speed is never bought with accuracy.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pifhands.synthetic import scene as synthetic  # noqa: E402
from pifhands.annotations.sample import Annotation  # noqa: E402
from pifhands.decoder import CompositeFieldDecoder, DecoderConfig  # noqa: E402
from pifhands.evaluation.coco import evaluate_oks  # noqa: E402
from pifhands.fields.encoder import encode_sample  # noqa: E402
from pifhands.fields.oracle import targets_to_fields  # noqa: E402
from pifhands.training.recipe import decoder_config_for  # noqa: E402
from pifhands.skeletons import get_model  # noqa: E402

STRIDE = 8
#: the environment variable naming the peer's python when --peer-python is not given
PEER_ENV = "PIFHANDS_PEER_PYTHON"


def planted_fields(model: str, people: int, index: int):
    """Fields of one bench-preset scene with exactly `people` people, plus its ground truth."""
    cfg = dataclasses.replace(synthetic.PRESETS["bench"], people=(people, people))
    scene = synthetic.generate_scene(cfg, (cfg.val_seed, 7919, people, index))
    sample = synthetic.scene_to_sample(scene, model, image_id=index + 1, file_name=f"{index:06d}.jpg")
    cif, caf = targets_to_fields(encode_sample(sample), STRIDE)
    rng = np.random.default_rng([people, index])
    cif[:, 0] = np.maximum(cif[:, 0], rng.uniform(0.01, 0.05, size=cif[:, 0].shape).astype(np.float32))
    caf[:, 0] = np.maximum(caf[:, 0], rng.uniform(0.01, 0.05, size=caf[:, 0].shape).astype(np.float32))
    return cif, caf, sample


def to_peer_layout(cif: np.ndarray, caf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Our pixel-unit fields in OpenPifPaf 0.13's decoder layout (field units, confidence in channel 1)."""
    pc = np.zeros(cif.shape, dtype=np.float32)
    pc[:, 1] = cif[:, 0]
    pc[:, 2:4] = cif[:, 1:3] / STRIDE
    pc[:, 4] = cif[:, 4] / STRIDE
    pa = np.zeros((caf.shape[0], 8) + caf.shape[2:], dtype=np.float32)
    pa[:, 1] = caf[:, 0]
    pa[:, 2:6] = caf[:, 1:5] / STRIDE
    pa[:, 6:8] = caf[:, 7:9] / STRIDE
    return pc, pa


def find_peer(explicit: str | None) -> str | None:
    """The peer's python: `explicit` (--peer-python), else $PIFHANDS_PEER_PYTHON; None when that is no file."""
    candidate = explicit or os.environ.get(PEER_ENV, "")
    return candidate if candidate and Path(candidate).is_file() else None


def run_peer(peer: str, cases: list, model: str, config: DecoderConfig, repeats: int) -> list[dict] | None:
    km = get_model(model)
    arrays = {"n_cases": len(cases), "stride": STRIDE}
    for i, (cif, caf, _) in enumerate(cases):
        pc, pa = to_peer_layout(cif, caf)
        arrays.update({f"cif_{i}": pc, f"caf_{i}": pa,
                       f"skeleton_{i}": np.asarray(km.bones, dtype=np.int64) + 1,
                       f"keypoints_{i}": np.asarray(km.keypoints), f"sigmas_{i}": km.sigmas_array(),
                       f"pose_{i}": np.c_[np.asarray(km.pose), np.full(km.n_keypoints, 2.0)]})
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fields.npz"
        np.savez(path, **arrays)
        cmd = [peer, str(ROOT / "benchmarks" / "peer_pifpaf_decode.py"), str(path), "--repeats", str(repeats),
               "--seed-threshold", str(config.seed_threshold),
               "--instance-threshold", str(config.instance_threshold),
               "--keypoint-threshold", str(config.keypoint_threshold)]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        print(f"peer failed: {proc.stderr.strip()[-500:]}", file=sys.stderr)
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])["results"]


def time_ours(decoder: CompositeFieldDecoder, cases: list, repeats: int) -> tuple[list[float], dict]:
    times, preds = [], {}
    for cif, caf, sample in cases:
        decoder.decode(cif, caf)  # warm-up
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = decoder.decode(cif, caf)
            times.append((time.perf_counter() - t0) * 1e3)
        preds[sample.image_id] = out
    return times, preds


def bench(model: str, people: int, scenes: int, repeats: int, rounds: int, peer: str | None) -> dict:
    """One row; ours and the peer alternate `rounds` times so that machine noise hits both alike."""
    config = decoder_config_for(model, "synthetic")
    decoder = CompositeFieldDecoder(model, STRIDE, config)
    cases = [planted_fields(model, people, i) for i in range(scenes)]
    samples = [c[2] for c in cases]
    ours, peer_times, preds, peer_results = [], [], {}, None
    for _ in range(rounds):
        times, preds = time_ours(decoder, cases, repeats)
        ours.append(statistics.median(times))
        if peer:
            results = run_peer(peer, cases, model, config, repeats)
            if results is not None:
                peer_results = results
                peer_times.append(statistics.median([r["median_ms"] for r in results]))
    row = {"model": model, "people": people, "scenes": scenes, "repeats": repeats, "rounds": rounds,
           "median_ms": round(statistics.median(ours), 3),
           "AP": round(evaluate_oks(samples, preds, model)["AP"], 4),
           "peer_median_ms": round(statistics.median(peer_times), 3) if peer_times else None, "peer_AP": None,
           "thresholds": {k: getattr(config, k) for k in ("seed_threshold", "instance_threshold",
                                                           "keypoint_threshold")}}
    if peer_results is not None:
        peer_preds = {}
        for r, sample in zip(peer_results, samples):
            scores = r.get("scores", [1.0] * len(r["annotations"]))
            peer_preds[sample.image_id] = [Annotation(model, np.asarray(a), score=float(sc))
                                           for a, sc in zip(r["annotations"], scores)]
        row["peer_AP"] = round(evaluate_oks(samples, peer_preds, model)["AP"], 4)
        row["ratio"] = round(row["median_ms"] / row["peer_median_ms"], 3)
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object after the table")
    parser.add_argument("--scenes", type=int, default=5, help="scenes per row")
    parser.add_argument("--repeats", type=int, default=15, help="timed decodes per scene")
    parser.add_argument("--rounds", type=int, default=3, help="alternations of ours and the peer per row")
    parser.add_argument("--models", nargs="+", default=["hand", "hand-body-nzl"])
    parser.add_argument("--people", nargs="+", type=int, default=[1, 6, 20, 40])
    parser.add_argument("--peer-python", help=f"python of the OpenPifPaf venv (default: ${PEER_ENV}; "
                                              "neither: no peer row)")
    args = parser.parse_args()
    peer = find_peer(args.peer_python)
    if peer is None:
        print("OpenPifPaf peer not found: peer_median_ms will be null "
              "(install it with shared/peers/install_openpifpaf.sh)", file=sys.stderr)
    rows = [bench(m, n, args.scenes, args.repeats, args.rounds, peer) for m in args.models for n in args.people]
    print(f"{'model':<15}{'people':>7}{'ours ms':>10}{'peer ms':>10}{'ratio':>8}{'AP':>8}{'peer AP':>9}")
    for r in rows:
        peer_ms = "-" if r["peer_median_ms"] is None else f"{r['peer_median_ms']:.2f}"
        ratio = f"{r['ratio']:.2f}" if r.get("ratio") else "-"
        peer_ap = "-" if r["peer_AP"] is None else f"{r['peer_AP']:.3f}"
        print(f"{r['model']:<15}{r['people']:>7}{r['median_ms']:>10.2f}{peer_ms:>10}{ratio:>8}{r['AP']:>8.3f}{peer_ap:>9}")
    if args.json:
        print(json.dumps({"results": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
