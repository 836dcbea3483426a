"""Figures of the ring-finger width measurement (docs/ring_size.md), from plain arrays."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pifhands.viz.figure import new_figure, save_figure


def ring_steps_figure(path: str | Path, depth_mm: np.ndarray, joints_2d: np.ndarray, bones: Sequence[tuple[int, int]],
                      steps: dict[str, Any], title: str = "") -> Path:
    """Four panels of one frame: the depth map with the keypoints; the region of interest (inner and
    outer sphere points); the grown region; the principal axes and the edge points of each side.

    `steps` holds pixel arrays: `outer_px` (N, 2), `inner` (N,) and `region` (N,) masks, `centre_uv`,
    `edge_hi_px` / `edge_lo_px` (L, 2), `axes_uv` (2, 2) unit image directions of the length and width axes,
    `axis_len_px` (2,) their half lengths to draw."""
    px = steps["outer_px"]
    c = np.asarray(steps["centre_uv"], float)
    span = max(float(np.abs(px - c).max()) + 6.0, 20.0) if len(px) else 40.0
    fig = new_figure(16, 4.4, dpi=90)
    axes = fig.subplots(1, 4)
    valid = depth_mm[np.isfinite(depth_mm)]
    near = float(np.percentile(valid, 1)) if len(valid) else 0.0
    axes[0].imshow(depth_mm, cmap="viridis", vmin=near, vmax=near + 150.0)
    for a, b in bones:
        axes[0].plot(*joints_2d[[a, b]].T, "-", color="w", lw=1)
    axes[0].plot(*joints_2d.T, ".", color="r", ms=4)
    hand = joints_2d[np.isfinite(joints_2d).all(1)]
    lo, hi = hand.min(0) - 30, hand.max(0) + 30
    axes[0].set_xlim(lo[0], hi[0]), axes[0].set_ylim(hi[1], lo[1])
    axes[0].set_title("depth map and keypoints")
    for ax in axes[1:]:
        ax.set_xlim(c[0] - span, c[0] + span), ax.set_ylim(c[1] + span, c[1] - span)
        ax.set_aspect("equal"), ax.set_facecolor("#202020")
    inner, region = steps["inner"], steps["region"]
    axes[1].scatter(*px[~inner].T, s=3, c="#7fb0ff", label="outer sphere")
    axes[1].scatter(*px[inner].T, s=3, c="#ffd040", label="inner sphere")
    axes[1].set_title("region of interest")
    axes[2].scatter(*px[~region].T, s=3, c="#40c040", label="not joined")
    axes[2].scatter(*px[region].T, s=3, c="#ff4040", label="grown region")
    axes[2].set_title("grown region")
    axes[3].scatter(*px[region].T, s=3, c="#909090")
    for d, n, col in zip(steps["axes_uv"], steps["axis_len_px"], ("#ff8080", "#80c0ff")):
        axes[3].plot([c[0] - n * d[0], c[0] + n * d[0]], [c[1] - n * d[1], c[1] + n * d[1]], "-", color=col, lw=2)
    axes[3].scatter(*np.asarray(steps["edge_hi_px"]).T, s=22, c="#40ff40", label="edge points, one side")
    axes[3].scatter(*np.asarray(steps["edge_lo_px"]).T, s=22, c="#ffff40", label="edge points, other side")
    axes[3].set_title("principal axes and width points")
    for ax in axes[1:]:
        ax.legend(loc="lower left", fontsize=7, markerscale=2)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path, tight_layout=True)


def ring_error_figure(path: str | Path, noise: Sequence[float], series: dict[str, dict[str, Sequence[float]]],
                      true_w: Sequence[float], measured: dict[str, Sequence[float]], scatter_noise: float,
                      steps_mm: dict[str, float] | None = None) -> Path:
    """Left: combined-width error (mean signed and mean absolute, mm) against the depth noise for each
    series; middle: the mean absolute error of the series within 0.5 mm, zoomed, beside half of each
    size step in `steps_mm` (name -> step of diameter, mm); right: combined width against true width at
    `scatter_noise`."""
    fig = new_figure(17, 4.6, dpi=90)
    a, z, b = fig.subplots(1, 3)
    colours = ("C0", "C1", "C2", "C3", "C4", "C5", "C6", "C7")
    for (name, s), col in zip(series.items(), colours):
        a.plot(noise, s["bias"], "o-", color=col, label=f"{name}: mean error")
        a.plot(noise, s["mae"], "s--", color=col, alpha=0.7, label=f"{name}: mean |error|")
        if max(s["mae"]) <= 0.5:
            z.plot(noise, s["mae"], "s-", color=col, label=name)
    a.axhline(0.0, color="k", lw=0.8)
    a.axhspan(-0.5, 0.5, color="g", alpha=0.08, label="+-0.5 mm")
    a.set_xlabel("depth noise sigma at 50 cm (mm)"), a.set_ylabel("combined width - true width (mm)")
    a.set_title("error against depth noise (10 hands x 30 frames per point)")
    a.legend(fontsize=7)
    for (name, step), style in zip((steps_mm or {}).items(), (":", "-.", "--", (0, (1, 3)))):
        z.axhline(0.5 * step, color="k", lw=0.8, ls=style, label=f"half a {name} step ({0.5 * step:.2f} mm)")
    z.set_ylim(0.0, None)
    z.set_xlabel("depth noise sigma at 50 cm (mm)"), z.set_ylabel("mean |combined width - true width| (mm)")
    z.set_title("mean absolute error, zoomed")
    z.legend(fontsize=7)
    t = np.asarray(true_w)
    b.plot([t.min() - 0.5, t.max() + 0.5], [t.min() - 0.5, t.max() + 0.5], "k-", lw=0.8)
    for (name, m), col in zip(measured.items(), colours):
        b.plot(t, m, "o", color=col, label=name)
    b.set_xlabel("true ring-finger width (mm)"), b.set_ylabel("combined width (mm)")
    b.set_title(f"measured against true width (sigma {scatter_noise:g} mm at 50 cm)")
    b.legend(fontsize=8)
    return save_figure(fig, path, tight_layout=True)
