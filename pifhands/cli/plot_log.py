"""`pifhands plot-log LOG`: loss curves per named loss term from a training JSON-lines log.

The log is the `log.jsonl` of `pifhands train`: `train` records carry the mean of every named
loss term (`cif.conf`, `cif.reg`, ..., `total`) over the last `log_every` steps, plus `lr` and
`grad_norm`; `val` records carry `val_losses` (the same terms on the validation images) and AP/AR.
One panel per term: the logged values (thin), their moving average (thick) and the validation
values (black dots); then panels for the learning rate and gradient norm, and for AP/AR when
the log has them. Lines that are not JSON (a run killed mid-write) are skipped and counted.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pifhands.errors import UserError

#: loss entries that are not loss terms
NOT_TERMS = ("lr", "grad_norm")
X_AXES = {"step": ("step", "step"), "images": ("images_seen", "images seen"),
          "minutes": ("train_seconds", "training minutes")}


def read_log_records(path: str | Path) -> tuple[list[dict[str, Any]], int]:
    """The JSON records of a log and the number of lines that could not be read."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"training log {p} does not exist")
    records, bad = [], 0
    with open(p, errors="replace") as fh:
        for line in fh:
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                bad += 1
                continue
            if isinstance(rec, dict):
                records.append(rec)
            else:
                bad += 1
    return records, bad


def loss_terms(records: Sequence[dict[str, Any]]) -> list[str]:
    """Loss term names in order of first appearance, `total` last."""
    names: list[str] = []
    for r in records:
        if r.get("type") == "train":
            for k in (r.get("loss") or {}):
                if k not in NOT_TERMS and k not in names:
                    names.append(k)
    if "total" in names:
        names.remove("total")
        names.append("total")
    return names


def _x(record: dict[str, Any], axis: str) -> float:
    key = X_AXES[axis][0]
    v = record.get(key)
    if v is None:
        return math.nan
    return float(v) / 60.0 if axis == "minutes" else float(v)


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average that ignores NaN (same length as `values`)."""
    if window <= 1 or len(values) == 0:
        return values
    ok = np.isfinite(values)
    v = np.where(ok, values, 0.0)
    kernel = np.ones(window)
    num = np.convolve(v, kernel, mode="same")
    den = np.convolve(ok.astype(np.float64), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


def plot_loss_curves(records: Sequence[dict[str, Any]], path: str | Path, x_axis: str = "step",
                     terms: Sequence[str] | None = None, smooth: int | None = None, title: str = "",
                     log_scale: bool = True) -> Path:
    """Draw the panels of the module docstring into one PNG; returns its path."""
    from pifhands.viz.figure import new_figure, save_figure

    train = [r for r in records if r.get("type") == "train" and isinstance(r.get("loss"), dict)]
    val = [r for r in records if r.get("type") == "val"]
    if not train:
        raise UserError("the log has no training records (lines with \"type\": \"train\")")
    names = list(terms) if terms else loss_terms(train)
    unknown = [t for t in names if not any(t in r["loss"] for r in train)]
    if unknown:
        raise UserError(f"no loss term {unknown[0]!r} in the log; terms: {', '.join(loss_terms(train))}")
    extra = [k for k in NOT_TERMS if any(k in r["loss"] for r in train)]
    has_ap = any(r.get("AP") is not None for r in val)
    n_panels = len(names) + len(extra) + (1 if has_ap else 0)
    cols = min(3, n_panels)
    rows = math.ceil(n_panels / cols)
    fig = new_figure(4.6 * cols, 3.2 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).reshape(-1)
    for ax in axes[n_panels:]:
        ax.set_axis_off()
    x = np.array([_x(r, x_axis) for r in train])
    xv = np.array([_x(r, x_axis) for r in val])
    window = smooth if smooth is not None else max(1, len(train) // 30)
    xlabel = X_AXES[x_axis][1]
    for ax, term in zip(axes, names):
        y = np.array([r["loss"].get(term, np.nan) for r in train], dtype=np.float64)
        ax.plot(x, y, color="#7aa6d6", linewidth=0.7, label="train")
        if window > 1:
            ax.plot(x, moving_average(y, window), color="#1f4e8c", linewidth=1.8, label=f"train, mean of {window}")
        yv = np.array([(r.get("val_losses") or {}).get(term, np.nan) for r in val], dtype=np.float64)
        if term == "total" and not np.isfinite(yv).any():
            yv = np.array([r.get("val_loss", np.nan) for r in val], dtype=np.float64)
        if np.isfinite(yv).any():
            ax.plot(xv, yv, "ko", markersize=4, label="validation")
        finite = y[np.isfinite(y)]
        if log_scale and len(finite) and finite.min() > 0:
            ax.set_yscale("log")
        ax.set_title(term, fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6)
    k = len(names)
    for name in extra:
        ax = axes[k]
        k += 1
        y = np.array([r["loss"].get(name, np.nan) for r in train], dtype=np.float64)
        ax.plot(x, y, color="#666666", linewidth=1.0)
        finite = y[np.isfinite(y)]
        if name == "grad_norm" and len(finite) and finite.min() > 0:
            ax.set_yscale("log")
        ax.set_title({"lr": "learning rate", "grad_norm": "gradient norm (before clipping)"}[name], fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
    if has_ap:
        ax = axes[k]
        for key, style in (("AP", "o-"), ("AR", "s--"), ("AP50", "^:")):
            yv = np.array([np.nan if r.get(key) is None else r.get(key) for r in val], dtype=np.float64)
            if np.isfinite(yv).any():
                ax.plot(xv, yv, style, label=key)
        ax.set_ylim(0, 1)
        ax.set_title("validation OKS AP / AR", fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, tight_layout=True)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot-log", help="loss curves per loss term from a training log",
                       description="Plot every named loss term of a pifhands training log (log.jsonl) against "
                                   "steps, images or minutes, with validation values and AP/AR.")
    p.add_argument("log", help="log.jsonl of a training run (or its run folder)")
    p.add_argument("--out", help="PNG to write (default: loss_terms.png beside the log)")
    p.add_argument("--x", dest="x_axis", choices=tuple(X_AXES), default="step", help="x axis (default step)")
    p.add_argument("--terms", nargs="+", help="loss terms to draw (default: all)")
    p.add_argument("--smooth", type=int, default=None, metavar="N",
                   help="moving average over N log records (default: about 1/30 of the log; 1 = off)")
    p.add_argument("--linear", action="store_true", help="linear instead of logarithmic loss axes")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    log = Path(args.log)
    if log.is_dir():
        log = log / "log.jsonl"
    records, bad = read_log_records(log)
    out = Path(args.out) if args.out else log.with_name("loss_terms.png")
    path = plot_loss_curves(records, out, x_axis=args.x_axis, terms=args.terms, smooth=args.smooth,
                            title=str(log), log_scale=not args.linear)
    n_train = sum(1 for r in records if r.get("type") == "train")
    n_val = sum(1 for r in records if r.get("type") == "val")
    skipped = f", {bad} unreadable lines skipped" if bad else ""
    print(f"{n_train} training and {n_val} validation records{skipped}; terms: {', '.join(loss_terms(records))}")
    print(f"wrote {path}")
    return 0
