"""The input-rescaling scan drawn (`pifhands.evaluation.scale_scan.scan_scale`'s result): AP and
hand PCK against the input long edge, and against the hand size at the network input."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from pifhands.viz.figure import new_figure, save_figure


def _against_input_size(ax, rows: Sequence[Mapping[str, Any]], pck_threshold: float,
                        train_long_edge: float | None) -> None:
    """AP (all keypoints and per part) and hand PCK against the input long edge."""
    xs = [r["long_edge"] for r in rows]
    ax.plot(xs, [r["AP"] for r in rows], "o-", color="black", linewidth=2, label="all keypoints")
    for part in (rows[0].get("AP_by_part") or {}):
        ax.plot(xs, [r["AP_by_part"].get(part) for r in rows], "o--", linewidth=1.2, label=part)
    pck = [r.get("hand_PCK") for r in rows]
    if any(v is not None for v in pck):
        ax.plot(xs, [np.nan if v is None else v for v in pck], "s:", color="#808080", linewidth=1.5,
                label=f"hand PCK@{pck_threshold:g} (box)")
    if train_long_edge:
        ax.axvline(train_long_edge, color="#c04040", linestyle=":", linewidth=1.2,
                   label=f"training resolution ({train_long_edge:g})")
    ax.set_xlabel("input long edge (px)")
    ax.set_ylabel("OKS AP (PCK dotted)")
    ax.set_ylim(0, max(0.05, 1.05 * max([r["AP"] or 0.0 for r in rows] + [v or 0.0 for v in pck])))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("AP and hand PCK against input size", fontsize=9)


def _pooled_ap(parts: Mapping[str, Mapping[str, Any]], labels: Sequence[str]) -> list[float]:
    """AP per bin, averaged over a model's hand parts (nan where no part has one)."""
    vals = []
    for label in labels:
        v = [p[label]["AP"] for p in parts.values() if p[label]["AP"] is not None]
        vals.append(float(np.mean(v)) if v else np.nan)
    return vals


def _against_hand_size(ax, rows: Sequence[Mapping[str, Any]], labels: Sequence[str], pck_threshold: float) -> None:
    """AP (solid) and hand PCK (dotted) per hand size bin, one colour per long edge."""
    import matplotlib

    xb = np.arange(len(labels))
    cmap = matplotlib.colormaps["viridis"]
    top = 0.05
    for n, r in enumerate(rows):
        parts = r["by_size"]
        vals = _pooled_ap(parts, labels)
        top = max([top] + [v for v in vals if np.isfinite(v)])
        color = cmap(n / max(1, len(rows) - 1))
        ax.plot(xb, vals, "o-", color=color, label=f"long edge {r['long_edge']}: AP")
        by = r.get("hand_PCK_by_size")
        if by:
            pv = [np.nan if by.get(label) is None else by[label] for label in labels]
            top = max([top] + [v for v in pv if np.isfinite(v)])
            ax.plot(xb, pv, "s:", color=color, linewidth=1.0, alpha=0.8,
                    label=f"long edge {r['long_edge']}: PCK@{pck_threshold:g}")
        if n == len(rows) - 1:
            counts = [sum(p[label]["n_gt"] for p in parts.values()) for label in labels]
            for x, c in zip(xb, counts):
                ax.annotate(f"n={c}", (x, 0), textcoords="offset points", xytext=(0, 3), ha="center",
                            fontsize=7, color="#333333")
    ax.set_xticks(xb)
    ax.set_xticklabels([f"{lab} px" for lab in labels], fontsize=8)
    ax.set_xlabel("hand size at the network input (sqrt of the OKS area, px)")
    ax.set_ylabel("OKS AP (solid), hand PCK (dotted)")
    ax.set_ylim(0, 1.05 * top)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    ax.set_title("AP against hand size (n = hands in the bin at the largest input)", fontsize=9)


def plot_scan(result: Mapping[str, Any], path: str | Path, title: str = "",
              train_long_edge: float | None = None) -> Path:
    """Two panels: AP against the input long edge, and AP against hand size (one line per long edge)."""
    rows = result["results"]
    pck_threshold = result.get("pck_threshold", 0.2)  # results written before the key existed used 0.2
    fig = new_figure(11.0, 4.3)
    ax1, ax2 = fig.subplots(1, 2)
    _against_input_size(ax1, rows, pck_threshold, train_long_edge)
    _against_hand_size(ax2, rows, result["bins"], pck_threshold)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, tight_layout=True)
