"""End-to-end prediction speed: ours on PyTorch and on ONNX Runtime beside OpenPifPaf, same images, one run.

    python benchmarks/predict_speed.py --checkpoint runs/x/last.pt [--json] [--images 6] [--repeats 3]
                                       [--long-edges 321 481 641] [--ap-images 30] [--peer-python PATH]

Per image and long edge: reading the JPEG file, resizing, the network and the decoder (the hand
zoom stage is left out: OpenPifPaf has none), median over `--images` bench val images (641 x 641,
written as JPEG files) times `--repeats` after one untimed pass, on the wall clock and in CPU
time of the process (which a loaded machine disturbs less; both sides run one thread). Our network runs in PyTorch and
in ONNX Runtime (exported once, in memory), with the same thread count. OpenPifPaf 0.13.11's
shufflenetv2k16 runs on the same files in its own environment (`benchmarks/peer_pifpaf_predict.py`,
the peer's python from `--peer-python` or $PIFHANDS_PEER_PYTHON; peer columns null without one).
Beside each of our rows: OKS AP on `--ap-images` bench val images at that long edge (same
configuration as timed). The machine may be loaded: compare only rows of one run.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pifhands._util.image_io import read_image  # noqa: E402
from pifhands.evaluation.networks import evaluate_predictor  # noqa: E402
from pifhands.inference.export import export_onnx, onnx_metadata  # noqa: E402
from pifhands.inference.predictor import Predictor  # noqa: E402
from pifhands.synthetic.scene import iter_samples  # noqa: E402

PEER_ENV = "PIFHANDS_PEER_PYTHON"


def time_ours(predictor: Predictor, paths: list[Path], repeats: int) -> dict[str, float]:
    total, cpu, net, dec = [], [], [], []
    for rep in range(repeats + 1):
        for p in paths:
            t0, c0 = time.perf_counter(), time.process_time()
            pred = predictor.predict_arrays([read_image(p)])[0]
            if rep:
                total.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
                net.append(pred.network_seconds)
                dec.append(pred.decoder_seconds)
    return {"median_ms": 1e3 * statistics.median(total), "cpu_ms": 1e3 * statistics.median(cpu),
            "network_ms": 1e3 * statistics.median(net),
            "decoder_ms": 1e3 * statistics.median(dec), "n": len(total)}


def run_peer(python: str | None, paths: list[Path], edges: list[int], repeats: int) -> dict | None:
    if not python or not Path(python).is_file():
        return None
    cmd = [python, str(ROOT / "benchmarks" / "peer_pifpaf_predict.py"), *map(str, paths),
           "--long-edges", *map(str, edges), "--repeats", str(repeats), "--threads", str(torch.get_num_threads())]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode:
        print(f"peer failed: {done.stderr.strip().splitlines()[-1:] }", file=sys.stderr)
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--images", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--long-edges", type=int, nargs="+", default=[321, 481, 641])
    ap.add_argument("--ap-images", type=int, default=30)
    ap.add_argument("--peer-python", default=os.environ.get(PEER_ENV))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    base = Predictor(args.checkpoint, hand_zoom=False)
    model = base.model.name
    onnx_bytes = export_onnx(base.net, metadata=onnx_metadata(base.net, base.recipe))
    result: dict = {"checkpoint": args.checkpoint, "model": model, "backbone": base.net.config.backbone,
                    "torch_threads": torch.get_num_threads(), "images": args.images, "repeats": args.repeats,
                    "hand_zoom": False, "rows": []}
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for i, (image, _) in enumerate(iter_samples("bench", "val", args.images, model)):
            paths.append(Path(tmp) / f"{i:06d}.jpg")
            cv2.imwrite(str(paths[-1]), cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 92])
        for edge in args.long_edges:
            row: dict = {"long_edge": edge}
            for backend in ("torch", "onnxruntime"):
                predictor = Predictor(args.checkpoint, long_edge=edge, hand_zoom=False, backend=backend,
                                      onnx_model=onnx_bytes if backend == "onnxruntime" else None)
                row[backend] = time_ours(predictor, paths, args.repeats)
                if args.ap_images:
                    stats = evaluate_predictor(predictor, iter_samples("bench", "val", args.ap_images, model))
                    row[backend]["AP"] = stats["AP"]
                print(f"{edge} {backend}: {row[backend]}", file=sys.stderr, flush=True)
            result["rows"].append(row)
        peer = run_peer(args.peer_python, paths, args.long_edges, args.repeats)
    result["peer"] = peer["peer"] if peer else None
    for row, prow in zip(result["rows"], peer["rows"] if peer else [None] * len(result["rows"])):
        row["openpifpaf"] = prow
        if prow:
            for backend in ("torch", "onnxruntime"):
                row[backend]["ratio_to_openpifpaf"] = row[backend]["median_ms"] / prow["median_ms"]
                row[backend]["cpu_ratio_to_openpifpaf"] = row[backend]["cpu_ms"] / prow["cpu_ms"]
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(f"{'long edge':>9} {'clock':>5} {'torch ms':>9} {'ORT ms':>8} {'OpenPifPaf ms':>13} {'ORT/peer':>8} "
              f"{'AP torch':>8} {'AP ORT':>7}")
        for row in result["rows"]:
            for clock, key in (("wall", "median_ms"), ("cpu", "cpu_ms")):
                peer_ms = row["openpifpaf"][key] if row["openpifpaf"] else float("nan")
                print(f"{row['long_edge']:>9} {clock:>5} {row['torch'][key]:>9.1f} {row['onnxruntime'][key]:>8.1f} "
                      f"{peer_ms:>13.1f} {row['onnxruntime'][key] / peer_ms:>8.2f} "
                      f"{row['torch'].get('AP', float('nan')):>8.3f} "
                      f"{row['onnxruntime'].get('AP', float('nan')):>7.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
