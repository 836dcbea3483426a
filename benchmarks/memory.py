"""Long runs without memory growth: resident memory over 5,000 predicted images and a 10,000-frame video.

    python benchmarks/memory.py --checkpoint runs/x/last.pt [--images 5000] [--frames 10000] [--json]

Images: a few bench images (generated, written as JPEG files) are predicted over and over through
`Predictor.predict_paths`, and each prediction's JSON record is written as `pifhands predict`
writes it. Video: a short synthetic clip (`pifhands.synthetic.clip`) at small resolution is
written to an MP4 file, repeated until it holds `--frames` frames, and run through
`pifhands.video.run.predict_video` (tracking, one JSON line per frame). Resident memory (VmRSS
from /proc/self/status) is sampled at fixed counts; the figure of merit is the growth from the
500th to the 5,000th item (target: within 10 %).
"""
from __future__ import annotations

import argparse
import gc
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pifhands.inference.outputs import prediction_record  # noqa: E402
from pifhands.inference.predictor import Predictor  # noqa: E402
from pifhands.synthetic.clip import generate_clip  # noqa: E402
from pifhands.synthetic.config import BENCH  # noqa: E402
from pifhands.synthetic.scene import iter_samples  # noqa: E402
from pifhands.video.frames import FrameSource  # noqa: E402
from pifhands.video.run import predict_video  # noqa: E402


def rss_mib() -> float:
    """This process's resident memory (MiB)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status")


def marks(total: int) -> list[int]:
    return sorted({m for m in (100, 500, 1000, 2000, 5000, 10000, total) if m <= total})


def run_images(predictor: Predictor, folder: Path, n: int, distinct: int) -> dict[int, float]:
    paths = []
    for i, (image, _) in enumerate(iter_samples("bench", "val", distinct, predictor.model.name)):
        p = folder / f"{i:06d}.jpg"
        cv2.imwrite(str(p), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        paths.append(p)
    want = set(marks(n))
    out: dict[int, float] = {}
    done = 0
    for pred in predictor.predict_paths(paths[i % distinct] for i in range(n)):
        (folder / "out.json").write_text(json.dumps(prediction_record(pred, predictor.model.name,
                                                                      predictor.model.keypoints)))
        done += 1
        if done in want:
            gc.collect()
            out[done] = rss_mib()
            print(f"images {done}: {out[done]:.1f} MiB", file=sys.stderr, flush=True)
    return out


def write_video(path: Path, frames: int, clip_frames: int, size: tuple[int, int], fps: float = 25.0) -> None:
    config = replace(BENCH, width=size[0], height=size[1], people=(2, 3))
    clip = [cv2.cvtColor(s.image, cv2.COLOR_RGB2BGR) for s in generate_clip(config, 11, clip_frames)]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    for i in range(frames):
        # forwards then backwards, so that the repeated clip has no jump
        k = i % (2 * clip_frames - 2)
        writer.write(clip[k if k < clip_frames else 2 * clip_frames - 2 - k])
    writer.release()


def run_video(predictor: Predictor, folder: Path, n: int, size: tuple[int, int]) -> dict[int, float]:
    video = folder / "clip.mp4"
    write_video(video, n, 48, size)
    want = set(marks(n))
    out: dict[int, float] = {}

    def sample(summary) -> None:
        if summary.frames in want:
            gc.collect()
            out[summary.frames] = rss_mib()
            print(f"frames {summary.frames}: {out[summary.frames]:.1f} MiB ({summary.fps:.1f} fps)", file=sys.stderr,
                  flush=True)

    summary = predict_video(predictor, FrameSource(video), folder / "clip.jsonl", on_frame=sample)
    lines = sum(1 for _ in open(folder / "clip.jsonl"))
    if lines != summary.frames or summary.frames != n:
        raise RuntimeError(f"{summary.frames} frames predicted, {lines} JSON lines, {n} frames written")
    return out


def growth(series: dict[int, float], a: int = 500, b: int = 5000) -> float | None:
    return (series[b] - series[a]) / series[a] if a in series and b in series else None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--images", type=int, default=5000)
    ap.add_argument("--distinct", type=int, default=8, help="distinct images, repeated")
    ap.add_argument("--frames", type=int, default=10000)
    ap.add_argument("--long-edge", type=int, default=161, help="network input long edge (small: a long run)")
    ap.add_argument("--video-size", type=int, nargs=2, default=(240, 180), metavar=("W", "H"))
    ap.add_argument("--backend", default="torch", choices=("torch", "onnxruntime"))
    ap.add_argument("--json", action="store_true", help="print the result as JSON")
    args = ap.parse_args()
    predictor = Predictor(args.checkpoint, long_edge=args.long_edge, backend=args.backend)
    result = {"checkpoint": args.checkpoint, "backend": args.backend, "long_edge": args.long_edge,
              "hand_zoom": predictor.hand_zoom is not None, "start_mib": rss_mib()}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        if args.images:
            result["images_mib"] = run_images(predictor, Path(tmp), args.images, args.distinct)
            result["images_growth_500_to_5000"] = growth(result["images_mib"])
            result["images_seconds"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        if args.frames:
            result["video_mib"] = run_video(predictor, Path(tmp), args.frames, tuple(args.video_size))
            result["video_growth_500_to_5000"] = growth(result["video_mib"])
            result["video_growth_500_to_10000"] = growth(result["video_mib"], 500, 10000)
            result["video_seconds"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
