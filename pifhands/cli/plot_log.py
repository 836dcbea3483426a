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
from pathlib import Path

# the log's reading and series are pifhands.training.log's, the figure pifhands.viz.curves'
# (re-exported here under their old names)
from pifhands._util.outputs_guard import claim_outputs
from pifhands.training.log import X_AXES, loss_terms, plot_loss_curves, read_log_records
from pifhands.viz.curves import moving_average

__all__ = ["register", "run", "loss_terms", "moving_average", "plot_loss_curves", "read_log_records"]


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
    claim_outputs([("--out", out)], [("the log", log)])
    path = plot_loss_curves(records, out, x_axis=args.x_axis, terms=args.terms, smooth=args.smooth,
                            title=str(log), log_scale=not args.linear)
    n_train = sum(1 for r in records if r.get("type") == "train")
    n_val = sum(1 for r in records if r.get("type") == "val")
    skipped = f", {bad} unreadable lines skipped" if bad else ""
    print(f"{n_train} training and {n_val} validation records{skipped}; terms: {', '.join(loss_terms(records))}")
    print(f"wrote {path}")
    return 0
