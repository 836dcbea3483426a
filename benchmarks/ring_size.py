"""Ring-finger width on the synthetic RGB-D hand: accuracy against depth noise, and the ring size.

    nice -n 19 env OMP_NUM_THREADS=1 python benchmarks/ring_size.py --json benchmarks/results/ring_size_2026-12-20_interval.json

For each depth-noise level (sigma at 50 cm, growing with the square of the distance as in the RGB-D
world) `--hands` hands of true ring-finger widths spread evenly over 14-22 mm (a random offset
within each 0.8 mm step), each seen in `--frames` frames from random viewpoints at 40-60 cm
(pifhands.ringsize.synth: holes 5 %, flying pixels on half the depth edges). The keypoints given
are the synthetic hand's ground truth (2D pixels and 3D joints): this isolates the width
measurement (the 2D network does not localise hands yet). One extra row per level feeds
the ground-truth 2D keypoints through the 3D stage's depth lifting instead of the true 3D joints.

Per hand: the frames measured and the reasons of those that failed; the combined width by the
thesis's density mode and by the median, for the default measurement and for the thesis's raw
edge-point mean (no edge correction, no silhouette pixels), for the 'interval' edge with each side's
line through its scanlines' midpoints (RingSizeConfig(edge_fit="midpoint"), the default before the
parallel-edge fit) and for the earlier 'clean' edge (RingSizeConfig(edge_method="clean"), the default
before the 'interval' edge); whether the ring size (ISO 8653, US and
UK half sizes, the thesis's rule) from the combined width equals the one from the true width.
Writes the JSON (--json), the error-against-noise figure (--figure) and the per-step figure of one
frame (--steps-figure); a check run with none of them overwrites nothing.
"""  # noqa: E501
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

VARIANTS = ("default", "midpoint", "clean", "raw", "lifted")


def _widths(width_lo: float, width_hi: float, n: int, rng: np.random.Generator) -> np.ndarray:
    step = (width_hi - width_lo) / n
    return width_lo + step * (np.arange(n) + rng.uniform(0.0, 1.0, n))


def run_hand(task: tuple[float, float, int, bool, int]) -> dict:
    from pifhands.ringsize import RingSizeConfig, measure_frame, measure_width, median_estimate, thesis_estimate
    from pifhands.ringsize.sizes import ISO_8653, UK, US, size_for, thesis_size
    from pifhands.ringsize.synth import RingHandConfig, frame_entry, render_frames

    width, noise, seed, left, n_frames = task
    frames = render_frames(RingHandConfig(ring_width_mm=width, noise_mm_at_50cm=noise, left=left), n_frames, seed)
    configs = {"default": RingSizeConfig(), "midpoint": RingSizeConfig(edge_fit="midpoint"),
               "clean": RingSizeConfig(edge_method="clean"),
               "raw": RingSizeConfig(edge_correction=False, silhouette=False)}
    per: dict[str, list] = {v: [] for v in VARIANTS}
    t0 = time.process_time()
    for f in frames:
        for name, cfg in configs.items():
            r = measure_width(f.depth_mm, f.intrinsics, f.joints_2d[13], f.joints_2d[14], f.joints_3d[13],
                              f.joints_3d[14], cfg)
            per[name].append(r)
        r, _ = measure_frame(f.depth_mm, f.intrinsics, [frame_entry(f, "", with_3d=False)],
                             "left" if left else "right", configs["default"])
        per["lifted"].append(r)
    out = {"true_width_mm": round(float(width), 4), "noise_mm_at_50cm": noise, "seed": seed,
           "side": "left" if left else "right", "frames": n_frames, "variants": {},
           "measure_cpu_s_per_frame": round((time.process_time() - t0) / n_frames / len(VARIANTS), 4)}
    truth = {"iso": size_for(width, ISO_8653), "us": size_for(width, US), "uk": size_for(width, UK),
             "thesis": thesis_size(width)}
    for name, rs in per.items():
        w = np.array([r.width_mm for r in rs if r.ok])
        v = {"ok": int(len(w)), "failures": dict(Counter(r.kind for r in rs if not r.ok)),
             "frame_widths": [round(float(x), 3) for x in w], "frame_index": [i for i, r in enumerate(rs) if r.ok]}
        if len(w):
            th, md = thesis_estimate(w), median_estimate(w, 1000)
            v.update(thesis_mm=round(th.width_mm, 4), median_mm=round(md.width_mm, 4), std_mm=round(th.std_mm, 4),
                     median_interval_mm=[round(md.low_mm, 4), round(md.high_mm, 4)])
            for est in ("thesis", "median"):
                e = v[f"{est}_mm"]
                v[f"{est}_sizes_right"] = {"iso": size_for(e, ISO_8653) == truth["iso"],
                                           "us": size_for(e, US) == truth["us"], "uk": size_for(e, UK) == truth["uk"],
                                           "thesis_rule": thesis_size(e) == truth["thesis"]}
        out["variants"][name] = v
    out["true_sizes"] = truth
    return out


def summarise(hands: list[dict]) -> dict:
    out = {}
    for name in VARIANTS:
        rows = [h for h in hands if h["variants"][name]["ok"]]
        s = {"hands_measured": len(rows), "frames_ok": sum(h["variants"][name]["ok"] for h in hands),
             "frames": sum(h["frames"] for h in hands),
             "failures": dict(sum((Counter(h["variants"][name]["failures"]) for h in hands), Counter()))}
        for est in ("thesis", "median"):
            err = np.array([h["variants"][name][f"{est}_mm"] - h["true_width_mm"] for h in rows])
            if len(err):
                s[est] = {"bias_mm": round(float(err.mean()), 4), "mae_mm": round(float(np.abs(err).mean()), 4),
                          "max_abs_mm": round(float(np.abs(err).max()), 4),
                          "within_0p5": int((np.abs(err) <= 0.5).sum()),
                          "sizes_right": {k: int(sum(h["variants"][name][f"{est}_sizes_right"][k] for h in rows))
                                          for k in ("iso", "us", "uk", "thesis_rule")}}
        out[name] = s
    return out


def size_steps_mm() -> dict[str, float]:
    """Each scale's step of inner diameter (mm): ISO 8653 1 mm of circumference, US and UK half sizes."""
    from pifhands.ringsize.sizes import US_STEP_DIAMETER_MM
    return {"ISO": 1.0 / np.pi, "US half": 0.5 * US_STEP_DIAMETER_MM, "UK half": 0.25 * US_STEP_DIAMETER_MM}


def figure_from_report(report: dict, path: str | Path) -> None:
    """The error-against-noise figure from a written report (its levels)."""
    from pifhands.viz.ringsize import ring_error_figure
    levels = report["levels"]
    noise = [lv["noise_mm_at_50cm"] for lv in levels]
    variants = [v for v in ("default", "midpoint", "clean", "raw") if v in levels[0]["summary"]]
    series = {f"{v} / {est}": {"bias": [lv["summary"][v][est]["bias_mm"] for lv in levels],
                               "mae": [lv["summary"][v][est]["mae_mm"] for lv in levels]}
              for v in variants for est in ("thesis", "median")}
    mid = min(levels, key=lambda lv: abs(lv["noise_mm_at_50cm"] - 1.5))
    ring_error_figure(path, noise, series, [h["true_width_mm"] for h in mid["hands"]],
                      {f"{v} / thesis": [h["variants"][v].get("thesis_mm", np.nan) for h in mid["hands"]]
                       for v in variants + ["lifted"]}, mid["noise_mm_at_50cm"], size_steps_mm())


def steps_figure(path: Path, noise: float, seed: int) -> dict:
    from pifhands.depth.camera import project
    from pifhands.ringsize import measure_width
    from pifhands.ringsize.synth import RingHandConfig, render_frames
    from pifhands.skeletons import get_model
    from pifhands.viz.ringsize import ring_steps_figure

    chosen = None
    for f in render_frames(RingHandConfig(ring_width_mm=18.0, noise_mm_at_50cm=noise), 20, seed):
        r = measure_width(f.depth_mm, f.intrinsics, f.joints_2d[13], f.joints_2d[14], f.joints_3d[13], f.joints_3d[14],
                          keep_steps=True)
        if r.ok and chosen is None:
            chosen = (f, r)
        if r.ok and (~r.steps["region"]).sum() >= 30:  # a frame where the growth leaves something out
            chosen = (f, r)
            break
    f, r = chosen
    s = r.steps
    outer = s["outer"]
    c3 = s["centre"]
    uv = project(np.stack([c3, c3 + 10 * s["axes"][0], c3 + 10 * s["axes"][1]]), f.intrinsics)
    dirs = (uv[1:] - uv[0]) / np.linalg.norm(uv[1:] - uv[0], axis=1, keepdims=True)
    scale = np.linalg.norm(uv[1] - uv[0]) / 10.0  # px per mm near the centre
    ring_steps_figure(path, f.depth_mm, f.joints_2d, get_model("hand").bones,
                      {"outer_px": outer.pixels, "inner": s["inner"], "region": s["region"],
                       "centre_uv": s["centre_uv"],
                       "edge_hi_px": outer.pixels[s["edge_hi"]], "edge_lo_px": outer.pixels[s["edge_lo"]],
                       "axes_uv": dirs, "axis_len_px": [s["r_outer"] * scale, 0.5 * r.width_mm * scale]},
                      title=f"true width 18.0 mm, measured {r.width_mm:.2f} mm "
                            f"(thesis's raw mean {r.raw_width_mm:.2f} mm), "
                            f"noise sigma {noise:g} mm at 50 cm")
    return {"width_mm": round(r.width_mm, 3), "raw_width_mm": round(r.raw_width_mm, 3)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--hands", type=int, default=10)
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.5, 1.0, 1.5, 2.0, 3.0])
    p.add_argument("--width-range", type=float, nargs=2, default=[14.0, 22.0])
    p.add_argument("--seed", type=int, default=19)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None)
    p.add_argument("--figure", help="write the error-against-noise figure here "
                                    "(docs/images/ring_size_error_vs_noise.png "
                                    "for the docs); none without it")
    p.add_argument("--steps-figure", help="write the per-step figure of one frame here "
                                          "(docs/images/ring_size_steps.png)")
    p.add_argument("--figure-from", metavar="JSON", help="only redraw --figure from this written report")
    args = p.parse_args()
    if args.figure_from and not args.figure:
        p.error("--figure-from needs --figure (where to draw it)")
    if args.figure_from:
        figure_from_report(json.loads(Path(args.figure_from).read_text()), args.figure)
        return 0
    rng = np.random.default_rng(args.seed)
    widths = _widths(*args.width_range, args.hands, rng)
    tasks = [(float(w), float(nz), int(args.seed * 1000 + i), bool(i % 2), args.frames)
             for nz in args.noise for i, w in enumerate(widths)]
    start = time.time()
    with ProcessPoolExecutor(args.workers) as pool:
        hands = list(pool.map(run_hand, tasks))
    levels = []
    for nz in args.noise:
        rows = [h for h in hands if h["noise_mm_at_50cm"] == nz]
        levels.append({"noise_mm_at_50cm": nz, "summary": summarise(rows), "hands": rows})
        s = levels[-1]["summary"]
        print(f"sigma {nz:g} mm at 50 cm: " + "; ".join(
            f"{v} thesis bias {s[v]['thesis']['bias_mm']:+.3f} MAE {s[v]['thesis']['mae_mm']:.3f} "
            f"within 0.5: {s[v]['thesis']['within_0p5']}/{s[v]['hands_measured']} "
            f"sizes {s[v]['thesis']['sizes_right']} "
            f"| median bias {s[v]['median']['bias_mm']:+.3f} MAE {s[v]['median']['mae_mm']:.3f} "
            f"frames ok {s[v]['frames_ok']}/{s[v]['frames']}" for v in VARIANTS if "thesis" in s[v]), flush=True)
    if args.figure:
        figure_from_report({"levels": levels}, args.figure)
    step = steps_figure(Path(args.steps_figure), 1.5, args.seed) if args.steps_figure else None
    report = {"benchmark": "ring_size", "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load": os.getloadavg(),
                          "note": "shared 2-core machine, nice 19, one thread per worker"},
              "args": vars(args), "wall_s": round(time.time() - start, 1),
              "keypoints": "ground truth of the synthetic hand (2D and 3D); "
                           "'lifted': ground-truth 2D through depth lifting",
              "steps_figure_frame": step, "levels": levels}
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
