"""A grid's rows as text: the CSV table, the printed table, and the output folder."""
from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, Mapping, Sequence

from pifhands._util.atomic import write_text_atomic
from pifhands.evaluation.grid.spec import THRESHOLD_KEYS
from pifhands.evaluation.report import write_stats
from pifhands.viz.heatmaps import plot_heatmaps

#: columns of the CSV table, in order
CSV_COLUMNS = THRESHOLD_KEYS + ("AP", "AP50", "AP75", "AR", "duplicate_rate", "miss_rate", "false_positive_rate",
                                "n_predictions", "n_duplicates", "n_gt", "n_missed", "predictions_per_image",
                                "decode_seconds", "metric_seconds")


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def grid_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """The table as CSV text (CSV_COLUMNS, then any per-part AP columns)."""
    extra = sorted({k for r in rows for k in r if k.startswith("AP_") and k not in ("AP_small", "AP_large")})
    columns = list(CSV_COLUMNS) + ["AP_small", "AP_large"] + extra
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in columns])
    return buf.getvalue()


def format_grid(rows: Sequence[Mapping[str, Any]], recommended: Mapping[str, Any] | None = None) -> str:
    """A printable table: thresholds, AP, AR, duplicate and miss rates, predictions per image."""
    header = ("seed", "instance", "keypoint", "AP", "AR", "dup%", "miss%", "pred/img")
    lines = ["  ".join(f"{h:>8}" for h in header)]
    for r in rows:
        mark = ""
        if recommended is not None and all(r[k] == recommended[k] for k in THRESHOLD_KEYS):
            mark = "  <- recommended"
        cells = (f"{r['seed_threshold']:g}", f"{r['instance_threshold']:g}", f"{r['keypoint_threshold']:g}",
                 f"{r['AP']:.3f}", f"{r['AR']:.3f}", f"{100 * r['duplicate_rate']:.1f}",
                 f"{100 * r['miss_rate']:.1f}", f"{r['predictions_per_image']:.1f}")
        lines.append("  ".join(f"{c:>8}" for c in cells) + mark)
    return "\n".join(lines)


def write_outputs(result: Mapping[str, Any], folder: str | Path, prefix: str = "grid") -> list[Path]:
    """<prefix>.csv, <prefix>.json and one heatmap PNG per metric in `folder`."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = [write_text_atomic(folder / f"{prefix}.csv", grid_csv(result["rows"]))]
    out.append(write_stats(folder / f"{prefix}.json", result))
    out.extend(plot_heatmaps(result["rows"], folder, prefix=prefix, recommended=result.get("recommended")))
    return out
