"""`pifhands show-masks`: the ignore regions each training strategy produces, drawn on training samples.

One PNG per sample (`masks_<dataset>_<image>.png`), one row per keypoint model, one column per
view, as in the thesis's figure 5.1:

1. `MPII (complete)`: MPII's body annotation of the same image, the people MPII+NZL leaves
   unannotated boxed in red, the matched ones in green (MPII+NZL frames from MPII only);
2. `default`, `privileged`, `fusion`: the sample's annotations after each strategy, ignored
   pixels darkened (no loss there), ignore boxes outlined; the types a sample's source does
   not annotate are listed under the panel.

Sources: `--synthetic` (the MPII+NZL-like, MPII-like and Panoptic-like synthetic layouts,
written to a temporary folder and read back through the dataset adapters), `--data-root` with
`--dataset` (as `pifhands train` reads them), or one annotation file (`--annotations`, with an
optional `--mpii` file or folder). `--hold-out` treats the annotated people of MPII+NZL frames
as if MPII+NZL had left them out (their wrists, elbows and head size stand in for MPII's
annotation) and shows the inverse mask as if the frame came from Panoptic (right hands only):
a check of the box rules on real hands, e.g. on the CMU fixture frame.

A source without samples in the chosen split is named on stderr; when no source has any, the
command fails. The views are `pifhands.masking.inspection`'s, the drawing `pifhands.viz.masks`'s.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from pifhands._util.outputs_guard import check_folder, record_outputs
from pifhands.cli.common import command_inputs
from pifhands.errors import UserError


def __getattr__(name: str):
    if name == "_as_panoptic":  # the library's function, under the name this module once defined
        from pifhands.masking.inspection import as_panoptic

        return as_panoptic
    raise AttributeError(name)

MODELS = ("hand", "hand-body-nzl")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "show-masks", help="draw the ignore regions of the masking strategies on training samples",
        description="For a few training samples, draw the image with its annotations and the ignore regions "
                    "that the strategies default, privileged and fusion produce (one PNG per sample, one row per "
                    "keypoint model). See docs/masking.md.")
    p.add_argument("--out", type=Path, required=True, help="output folder for masks_<dataset>_<image>.png")
    src = p.add_argument_group("samples (one of)")
    src.add_argument("--synthetic", action="store_true",
                     help="the synthetic MPII+NZL-like, MPII-like and Panoptic-like layouts (written to a temp folder)")
    src.add_argument("--data-root", type=Path, help="data root holding the datasets (as pifhands train)")
    src.add_argument("--annotations", type=Path, help="one annotation file or hand_labels folder of --dataset")
    p.add_argument("--dataset", default=None,
                   help="dataset name, '+'-joined for several (default mpii-nzl+panoptic; with --synthetic "
                        "synthetic-mpii-nzl+synthetic-panoptic)")
    p.add_argument("--mpii", type=Path, default=None,
                   help="MPII's complete annotation (file or data-root folder) for privileged masking "
                        "(default: the companion folder beside the MPII+NZL data)")
    p.add_argument("--model", action="append", choices=MODELS, default=None,
                   help="keypoint model (repeatable; default both)")
    p.add_argument("--split", default="train", choices=("train", "val"), help="which split to read (default train)")
    p.add_argument("--images", type=int, default=2, help="samples drawn per source (default 2)")
    p.add_argument("--preset", default="bench", help="--synthetic: scene preset (default 'bench', as every command)")
    p.add_argument("--synthetic-images", type=int, default=8, help="--synthetic: images written per layout")
    p.add_argument("--hold-out", action="store_true",
                   help="treat the annotated MPII+NZL people as unannotated (stand-ins from their own wrists, "
                        "elbows, head size) and show inverse masking on their right hands")
    p.add_argument("--crop", action="store_true", help="show only the region of the annotations and ignore regions")
    p.add_argument("--palette", type=int, default=0, metavar="N",
                   help="write PNGs with an N-colour palette (smaller files, e.g. 128 for docs; default full colour)")
    p.add_argument("--panel", type=int, default=280, help="longer side of each panel in pixels (default 280)")
    p.set_defaults(func=run)


def _synthetic_root(tmp: Path, preset: str, split: str, n: int) -> Path:
    from pifhands.synthetic.layouts import LAYOUT_DATASETS, write_layout

    for layout, name in LAYOUT_DATASETS.items():
        write_layout(tmp / name, layout, n, preset=preset, split=split)
    return tmp


def _sources(args: argparse.Namespace, model: str, root: Path | None) -> list:
    from pifhands.masking.inspection import figure_sources

    if root is None:
        dataset = args.dataset or "mpii-nzl"
    else:
        dataset = args.dataset or ("synthetic-mpii-nzl+synthetic-panoptic" if args.synthetic else "mpii-nzl+panoptic")
    return figure_sources(dataset, root, model, args.split, annotations=args.annotations, mpii=args.mpii,
                          hold_out=args.hold_out)


def _draw(args: argparse.Namespace, models: list, root: Path | None) -> tuple[list[Path], list[str]]:
    """The figures written, and the sources that had no samples to draw."""
    from pifhands.masking.inspection import pick_samples, strategy_views
    from pifhands.training.datasets import load_rgb
    from pifhands.viz.masks import render, write_png

    per_model = {m: _sources(args, m, root) for m in models}
    written, empty = [], []
    for si, (name, records, index) in enumerate(per_model[models[0]]):
        if not records:
            empty.append(name)
            continue
        for ref, sample in pick_samples(records, index, args.images, args.hold_out):
            image = load_rgb(ref)
            size = (image.shape[1], image.shape[0])
            rows = []
            for m in models:
                _, recs_m, index_m = per_model[m][si]
                match = next((s for _, s in recs_m if s.file_name == sample.file_name), None)
                if match is not None:
                    rows.append((m, strategy_views(match, index_m, args.hold_out, size=size)))
            path = args.out / f"masks_{name}_{Path(sample.file_name).stem}.png"
            record_outputs(args.out, [path.name])  # before the write: a run stopped half-way may be run again
            write_png(path, render(image, rows, args.panel, args.crop), args.palette)
            written.append(path)
    return written, empty


def run(args: argparse.Namespace) -> int:
    if args.images < 1:
        raise UserError("--images must be >= 1")
    if sum(bool(x) for x in (args.synthetic, args.data_root, args.annotations)) != 1:
        raise UserError("give exactly one of --synthetic, --data-root, --annotations")
    models = args.model or list(MODELS)
    check_folder(args.out, "--out", command_inputs(args), patterns=["masks_*.png"])
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pifhands-masks-") as tmpdir:
        root = args.data_root
        if args.synthetic:
            root = _synthetic_root(Path(tmpdir), args.preset, args.split, args.synthetic_images)
        written, empty = _draw(args, models, root)
    where = f"under {root}" if root is not None and not args.synthetic else "in the synthetic layouts"
    if args.annotations is not None:
        where = f"in {args.annotations}"
    for name in empty:
        print(f"show-masks: {name} has no samples in split '{args.split}' {where}: no figure drawn for it",
              file=sys.stderr)
    if not written:
        raise UserError(f"no figure drawn: no samples in split '{args.split}' {where} "
                        f"({', '.join(empty) or 'no source'}); try the other --split or check the data root "
                        "with pifhands check-data")
    for p in written:
        print(p)
    return 0
