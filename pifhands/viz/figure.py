"""Matplotlib figures on an Agg canvas, saved as PNG, without touching global matplotlib state."""
from __future__ import annotations

from pathlib import Path
from typing import Any


def new_figure(width: float, height: float, dpi: int = 100, **options: Any):
    """A `matplotlib.figure.Figure` (inches, dpi) with its own Agg canvas; no pyplot, no backend switch."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi, **options)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: str | Path, tight_layout: bool = False) -> Path:
    """Write the figure as PNG (creating the folder) atomically: a reader never sees half a file."""
    from pifhands._util.atomic import write_atomic

    if tight_layout:
        fig.tight_layout()
    return write_atomic(path, lambda f: fig.savefig(f, format="png"), mode="wb")
