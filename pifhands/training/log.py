"""The training log (`log.jsonl`): writing it, the per-window loss means, reading it back, its figures.

One JSON object per line: first a `config` record (with the run's plan), then `train` records
(the mean of every named loss term over the steps since the previous record, under `loss`, with
the means of `lr` and `grad_norm` beside the terms; `lr` at the top level is the learning rate of
the record's last step), `val` records (`val_loss`, `val_losses` per term, AP/AR, ...) and, after
the scene network, the hand zoom network's `zoom` records (its own `step`, `train_seconds`, `lr`, `loss`). Lines that
are not JSON objects (a run killed mid-write) are skipped and counted when the log is read.
The figures are drawn by `pifhands.viz.curves`; this module picks their series from the records.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from pifhands.errors import UserError
from pifhands.viz import curves

#: entries of a train record's `loss` that are not loss terms
NOT_TERMS = ("lr", "grad_norm")
#: x axes of the loss panels: name -> (record key, axis label)
X_AXES = {"step": ("step", "step"), "images": ("images_seen", "images seen"),
          "minutes": ("train_seconds", "training minutes")}
#: validation metrics drawn in the run's ap.png, when the log has them
AP_METRICS = ("AP", "AR", "AP_large", "AP50")


def append_record(path: str | Path, record: Mapping[str, Any]) -> None:
    """Append one record as a JSON line."""
    with open(path, "a") as fh:
        fh.write(json.dumps(record) + "\n")


def drop_records_after(path: str | Path, step: int) -> bool:
    """Remove the `train` and `val` records past `step` (a resumed run does those steps again), and
    lines a killed write cut off; the log is rewritten atomically. Returns whether the log holds records."""
    from pifhands._util.atomic import write_text_atomic

    p = Path(path)
    if not p.is_file():
        return False
    records, bad = read_log_records(p)
    kept = [r for r in records if r.get("type") not in ("train", "val") or _step(r) <= step]
    if bad or len(kept) != len(records):
        write_text_atomic(p, "".join(json.dumps(r) + "\n" for r in kept))
    return bool(kept)


def drop_records_of_type(path: str | Path, kind: str) -> bool:
    """Remove the records of one type (e.g. `zoom`, when the zoom network trains again); the log is
    rewritten atomically when it held any. Returns whether it did."""
    from pifhands._util.atomic import write_text_atomic

    p = Path(path)
    if not p.is_file():
        return False
    records, bad = read_log_records(p)
    kept = [r for r in records if r.get("type") != kind]
    if len(kept) == len(records):
        return False
    write_text_atomic(p, "".join(json.dumps(r) + "\n" for r in kept))
    return True


def _step(record: Mapping[str, Any]) -> float:
    try:
        return float(record.get("step", 0))
    except (TypeError, ValueError):
        return math.inf


class LossWindow:
    """Sums of the named loss parts over the steps since the last `train` record."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.steps = 0

    def add(self, parts: Mapping[str, float]) -> None:
        for k, v in parts.items():
            self.sums[k] = self.sums.get(k, 0.0) + v
        self.steps += 1

    def __bool__(self) -> bool:
        return self.steps > 0

    def take_mean(self) -> dict[str, float]:
        """The mean of each part over the steps added since the last call; starts a new window."""
        mean = {k: v / self.steps for k, v in self.sums.items()}
        self.sums, self.steps = {}, 0
        return mean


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


def read_log(path: str | Path) -> list[dict[str, Any]]:
    """The JSON records of a log (unreadable lines skipped)."""
    return read_log_records(path)[0]


def train_records(records: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The `train` records that carry loss terms."""
    return [r for r in records if r.get("type") == "train" and isinstance(r.get("loss"), dict)]


def val_records(records: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in records if r.get("type") == "val"]


def loss_terms(records: Sequence[Mapping[str, Any]]) -> list[str]:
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


def x_values(records: Sequence[Mapping[str, Any]], axis: str) -> np.ndarray:
    """Each record's position on an x axis of `X_AXES` (NaN where the record lacks it; minutes from seconds)."""
    key = X_AXES[axis][0]
    out = np.array([math.nan if r.get(key) is None else float(r[key]) for r in records], dtype=np.float64)
    return out / 60.0 if axis == "minutes" else out


def _values(records: Sequence[Mapping[str, Any]], key: str, within: str | None = None) -> np.ndarray:
    """`record[key]` (or `record[within][key]`) per record as floats; NaN where absent or null."""
    rows = [(r.get(within) or {}) if within else r for r in records]
    return np.array([math.nan if row.get(key) is None else row[key] for row in rows], dtype=np.float64)


# ---- the figures of a run -------------------------------------------------
def write_plots(log_path: str | Path, out_dir: str | Path) -> list[Path]:
    """loss.png (train terms per step, val loss per epoch) and ap.png (AP/AR vs training minutes)."""
    records = read_log(log_path)
    train = [r for r in records if r.get("type") == "train"]
    val = val_records(records)
    out_dir = Path(out_dir)
    written = []
    if train:
        terms = {k: [r["loss"].get(k, np.nan) for r in train] for k in train[-1]["loss"] if k not in NOT_TERMS}
        has_val_loss = any("val_loss" in r for r in val)
        written.append(curves.plot_training_loss(
            [r["step"] for r in train], terms, out_dir / "loss.png", val_steps=[r["step"] for r in val],
            val_loss=_values(val, "val_loss") if has_val_loss else None))
    if val:
        metrics = {k: _values(val, k) for k in AP_METRICS if any(k in r for r in val)}
        written.append(curves.plot_validation_ap([r["train_seconds"] / 60 for r in val], metrics, out_dir / "ap.png"))
    return written


def plot_loss_curves(records: Sequence[Mapping[str, Any]], path: str | Path, x_axis: str = "step",
                     terms: Sequence[str] | None = None, smooth: int | None = None, title: str = "",
                     log_scale: bool = True) -> Path:
    """One panel per loss term with its validation values, then lr, gradient norm and AP/AR (one PNG)."""
    train = train_records(records)
    val = val_records(records)
    if not train:
        raise UserError("the log has no training records (lines with \"type\": \"train\")")
    names = list(terms) if terms else loss_terms(train)
    unknown = [t for t in names if not any(t in r["loss"] for r in train)]
    if unknown:
        raise UserError(f"no loss term {unknown[0]!r} in the log; terms: {', '.join(loss_terms(train))}")
    val_terms = {t: _values(val, t, within="val_losses") for t in names}
    if "total" in val_terms and not np.isfinite(val_terms["total"]).any():
        val_terms["total"] = _values(val, "val_loss")
    extras = {k: _values(train, k, within="loss") for k in NOT_TERMS if any(k in r["loss"] for r in train)}
    has_ap = any(r.get("AP") is not None for r in val)
    ap = {k: _values(val, k) for k, _ in curves.AP_PANEL_STYLES} if has_ap else None
    return curves.plot_loss_panels(
        x_values(train, x_axis), {t: _values(train, t, within="loss") for t in names}, path,
        xlabel=X_AXES[x_axis][1], val_x=x_values(val, x_axis), val_terms=val_terms, extras=extras, ap=ap,
        smooth=smooth, title=title, log_scale=log_scale)
