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
"""
from __future__ import annotations

import argparse
import logging
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pifhands.errors import UserError

LOG = logging.getLogger(__name__)

MODELS = ("hand", "hand-body-nzl")
COLUMNS = ("MPII (complete)", "default", "privileged", "fusion")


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
    p.add_argument("--preset", default="default", help="--synthetic: scene preset (default 'default')")
    p.add_argument("--synthetic-images", type=int, default=8, help="--synthetic: images written per layout")
    p.add_argument("--hold-out", action="store_true",
                   help="treat the annotated MPII+NZL people as unannotated (stand-ins from their own wrists, "
                        "elbows, head size) and show inverse masking on their right hands")
    p.add_argument("--crop", action="store_true", help="show only the region of the annotations and ignore regions")
    p.add_argument("--palette", type=int, default=0, metavar="N",
                   help="write PNGs with an N-colour palette (smaller files, e.g. 128 for docs; default full colour)")
    p.add_argument("--panel", type=int, default=280, help="longer side of each panel in pixels (default 280)")
    p.set_defaults(func=run)


# ---- loading ------------------------------------------------------------------------------------
def _synthetic_root(tmp: Path, preset: str, split: str, n: int) -> Path:
    from pifhands.synthetic.layouts import LAYOUT_DATASETS, write_layout

    for layout, name in LAYOUT_DATASETS.items():
        write_layout(tmp / name, layout, n, preset=preset, split=split)
    return tmp


def _load(args: argparse.Namespace, model: str, root: Path | None) -> list[tuple[str, list[tuple[Any, Any]], dict]]:
    """Per source: (name, records, MPII index); `root` is the data root (None with --annotations)."""
    from pifhands.datasets.registry import base_dataset, image_path, load_records, load_source
    from pifhands.masking.mixing import split_dataset_name
    from pifhands.masking.mpii_index import companion_index

    if root is None:
        name = args.dataset or "mpii-nzl"
        if "+" in name:
            raise UserError("--annotations reads one dataset; name it with --dataset")
        records = [(str(image_path(s)), s) for s in load_source(name, args.annotations, model)]
        index = {} if args.mpii is None else companion_index([base_dataset(name)], ".", args.split, args.mpii)
        return [(name, records, index)]
    dataset = args.dataset or ("synthetic-mpii-nzl+synthetic-panoptic" if args.synthetic else "mpii-nzl+panoptic")
    out = []
    for name in split_dataset_name(dataset):
        records = list(load_records(name, root / name, model, args.split))
        index = {} if args.hold_out else companion_index([name], root, args.split, args.mpii, missing_ok=True)
        out.append((name, records, index))
    return out


# ---- views --------------------------------------------------------------------------------------
def _as_panoptic(sample: Any) -> Any:
    """The sample as Panoptic would annotate it: right hands only."""
    from pifhands.masking.joints import joints_of

    joints = joints_of(sample.model)
    if not joints.sided:  # one hand per instance: keep the right ones
        anns = [a for a in sample.annotations if a.extra.get("is_left") is False]
        known = np.ones(joints.n_keypoints, dtype=bool)
    else:
        known = joints.group_mask("right hand")
        anns = []
        for a in sample.annotations:
            b = a.copy()
            b.known = b.known & known
            anns.append(b)
    return replace(sample, annotations=anns, known_types=known, source="panoptic")


def _held_out_views(sample: Any) -> tuple[dict[str, Any], Any]:
    """--hold-out: the sample's own people as MPII stand-ins, and its right hands as Panoptic's."""
    from pifhands.masking.inspection import stand_in_people
    from pifhands.masking.inverse import inverse_mask_sample
    from pifhands.masking.mpii_index import image_key
    from pifhands.masking.privileged import privileged_sample

    key = image_key(sample.extra.get("mpii_image") or sample.file_name)
    stand_ins = stand_in_people(sample)
    hidden = privileged_sample(
        replace(sample, annotations=[], extra={**sample.extra, "is_mpii": True, "mpii_image": key}),
        {key: stand_ins})
    views = {"privileged": replace(hidden, annotations=list(sample.annotations)),
             "fusion": inverse_mask_sample(_as_panoptic(sample)),
             "_titles": {"privileged": "privileged (held out)", "fusion": "inverse (as Panoptic)",
                         "MPII (complete)": "stand-ins"}}
    return views, (stand_ins, [None] * len(stand_ins))


def strategy_views(sample: Any, index: dict, hold_out: bool = False) -> dict[str, Any]:
    """{column: sample or None} for one sample; the 'MPII (complete)' entry is (people, match) or None."""
    from pifhands.masking import strategies as st
    from pifhands.masking.matching import annotated_people, match_people
    from pifhands.masking.mpii_index import image_key
    from pifhands.masking.privileged import is_mpii_frame, masking_source

    views: dict[str, Any] = {"default": st.default([sample])[0]}
    source = masking_source(sample)
    people = None
    if hold_out and source == "mpii-nzl":
        held, people = _held_out_views(sample)
        views.update(held)
    else:
        views["privileged"] = st.apply_strategy("privileged", [sample], index)[0]
        views["fusion"] = st.apply_strategy("fusion", [sample], index)[0]
        if source == "mpii-nzl" and is_mpii_frame(sample):
            key = image_key(sample.extra.get("mpii_image") or sample.file_name)
            if key in index:
                match, _ = match_people(annotated_people(sample), index[key])
                people = (index[key], match)
    views["MPII (complete)"] = people
    return views


# ---- drawing ------------------------------------------------------------------------------------
def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.42, color=(255, 255, 255)) -> None:
    import cv2

    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 2, y - th - 3), (x + tw + 2, y + base), (0, 0, 0), -1)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


def _scaled(sample: Any, win: "Window") -> list:
    anns = []
    for a in sample.annotations:
        b = a.copy()
        b.keypoints[:, :2] = (b.keypoints[:, :2] - win.origin) * win.f
        anns.append(b)
    return anns


class Window:
    """The part of the image a panel shows (x0, y0, x1, y1 in pixels) and its zoom f."""

    def __init__(self, box: Sequence[float], f: float) -> None:
        self.x0, self.y0, self.x1, self.y1 = (int(v) for v in box)
        self.f = float(f)
        self.origin = np.array([self.x0, self.y0], dtype=np.float64)

    @property
    def size(self) -> tuple[int, int]:
        return max(1, round((self.x1 - self.x0) * self.f)), max(1, round((self.y1 - self.y0) * self.f))

    def crop(self, image: np.ndarray) -> np.ndarray:
        import cv2

        part = image[self.y0:self.y1, self.x0:self.x1]
        interp = cv2.INTER_AREA if self.f < 1 else cv2.INTER_LINEAR
        if part.dtype == bool:
            return cv2.resize(part.astype(np.uint8), self.size, interpolation=cv2.INTER_NEAREST).astype(bool)
        return cv2.resize(part, self.size, interpolation=interp)

    def rect(self, img: np.ndarray, box: Sequence[float], color: tuple[int, int, int], thickness: int = 1) -> None:
        import cv2

        x, y, w, h = box
        p0 = (int(round((x - self.x0) * self.f)), int(round((y - self.y0) * self.f)))
        p1 = (int(round((x + w - self.x0) * self.f)), int(round((y + h - self.y0) * self.f)))
        cv2.rectangle(img, p0, p1, color, thickness, cv2.LINE_AA)


def window_for(image: np.ndarray, rows: Sequence[tuple[str, dict[str, Any]]], panel: int, crop: bool) -> Window:
    """The whole image, or (crop) the region of every annotation and ignore region, padded by a quarter."""
    h, w = image.shape[:2]
    box = [0, 0, w, h]
    if crop:
        pts = []
        for _, views in rows:
            for col in COLUMNS[1:]:
                s = views[col]
                for a in s.annotations:
                    pts.extend(a.keypoints[a.visible, :2])
                for x, y, bw, bh in s.ignore_boxes:
                    pts.extend([(x, y), (x + bw, y + bh)])
                for x, y, bw, bh in getattr(s.ignore_mask, "boxes", []):
                    pts.extend([(x, y), (x + bw, y + bh)])
        if pts:
            pts = np.asarray(pts, dtype=np.float64)
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            pad = 0.25 * float((hi - lo).max()) + 8
            lo, hi = np.maximum(lo - pad, 0), np.minimum(hi + pad, [w, h])
            box = [int(lo[0]), int(lo[1]), int(np.ceil(hi[0])), int(np.ceil(hi[1]))]
    f = panel / max(box[2] - box[0], box[3] - box[1])
    return Window(box, min(f, 4.0))


def _unknown_note(sample: Any) -> str:
    """'ignored types: ...' for the types the sample's source does not annotate ('' if it annotates all).

    Regions of a person (`masking.joints.GROUP_NAMES`) when they cover the model, else keypoint names.
    """
    from pifhands.masking.joints import joints_of
    from pifhands.skeletons import get_model

    known = sample.types_known()
    if known.all():
        return ""
    groups = joints_of(sample.model).groups
    if groups and sum(len(g) for g in groups.values()) == len(known):
        off = [g for g, r in groups.items() if not known[r].any()]
        part = [g for g, r in groups.items() if known[r].any() and not known[r].all()]
        text = ", ".join(off + [f"part of {g}" for g in part])
    else:
        text = ", ".join(n for n, k in zip(get_model(sample.model).keypoints, known) if not k)
    return f"ignored types: {text}"


def draw_view(image: np.ndarray, sample: Any, win: Window, title: str) -> np.ndarray:
    """One panel: ignored pixels darkened, ignore boxes outlined (white), supervised boxes (green), annotations."""
    from pifhands.masking.inspection import ignored_pixels
    from pifhands.viz.draw import draw_annotations

    h, w = image.shape[:2]
    out = win.crop(image).copy()
    ign = win.crop(ignored_pixels(replace(sample, width=w, height=h)))
    out[ign] = (0.3 * out[ign]).astype(np.uint8)
    for box in sample.ignore_boxes:
        win.rect(out, box, (255, 255, 255))
    for box in getattr(sample.ignore_mask, "boxes", []):
        win.rect(out, box, (80, 255, 80))
    out = draw_annotations(out, _scaled(sample, win), sample.model, mark_occluded=True)
    _text(out, title, (4, 14))
    note = _unknown_note(sample)
    if note:
        _text(out, note, (4, out.shape[0] - 6), 0.36)
    _text(out, f"no loss: {100 * ign.mean():.0f}% of this view", (4, 30), 0.36)
    return out


def _people(n: int) -> str:
    return f"{n} person" if n == 1 else f"{n} people"


def draw_mpii(image: np.ndarray, people: Any, win: Window, title: str = "MPII") -> np.ndarray:
    """The MPII panel: every person's body, unannotated ones boxed red, matched ones green."""
    from pifhands.annotations.sample import Annotation
    from pifhands.masking.boxes import body_box
    from pifhands.viz.draw import draw_annotations

    out = win.crop(image)
    if people is None:
        out = (0.5 * out).astype(np.uint8)
        _text(out, "no MPII annotation", (4, 14))
        return out
    persons, match = people
    matched = {j for j in match if j is not None}
    anns = []
    for j, p in enumerate(persons):
        if p.has_joints:
            kps = p.body.copy()
            kps[:, :2] = (kps[:, :2] - win.origin) * win.f
            anns.append(Annotation("body-mpii", kps))
        box = body_box(p)
        if box is not None:
            win.rect(out, box, (60, 220, 60) if j in matched else (255, 60, 60), 2)
    out = draw_annotations(out, anns, "body-mpii")
    _text(out, f"{title}: {_people(len(persons))}, {len(persons) - len(matched)} not in MPII+NZL", (4, 14))
    return out


def render(image: np.ndarray, rows: Sequence[tuple[str, dict[str, Any]]], panel: int = 280,
           crop: bool = False) -> np.ndarray:
    """The figure: one row per (model, views), columns `COLUMNS`, panels of longer side `panel`."""
    win = window_for(image, rows, panel, crop)
    grid = []
    for model, views in rows:
        titles = views.get("_titles", {})
        cells = [draw_mpii(image, views["MPII (complete)"], win, titles.get("MPII (complete)", "MPII"))]
        for col in COLUMNS[1:]:
            cells.append(draw_view(image, views[col], win, f"{model}: {titles.get(col, col)}"))
        gap = np.full((cells[0].shape[0], 3, 3), 255, np.uint8)
        row = cells[0]
        for c in cells[1:]:
            row = np.concatenate([row, gap, c], axis=1)
        grid.append(row)
    out = grid[0]
    for r in grid[1:]:
        out = np.concatenate([out, np.full((3, out.shape[1], 3), 255, np.uint8), r], axis=0)
    return out


def _pick(records: list, index: dict, n: int, hold_out: bool) -> list:
    """Prefer MPII+NZL samples where privileged masking has something to do."""
    from pifhands.masking.strategies import privileged

    if hold_out or not index:
        return records[:n]
    scored = []
    for k, (ref, s) in enumerate(records):
        m = privileged([s], index)[0].extra.get("masking", {})
        scored.append((-int(m.get("unannotated_people", 0) > 0), k))
    return [records[k] for _, k in sorted(scored)[:n]]


def write_png(path: Path, rgb: np.ndarray, palette: int = 0) -> None:
    """Write an RGB figure as PNG, with an adaptive `palette`-colour palette when palette > 0."""
    from PIL import Image

    im = Image.fromarray(np.ascontiguousarray(rgb))
    if palette > 0:
        im = im.quantize(colors=min(int(palette), 256), method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    im.save(path, optimize=True)


def run(args: argparse.Namespace) -> int:
    from pifhands.training.datasets import load_rgb

    if args.images < 1:
        raise UserError("--images must be >= 1")
    if sum(bool(x) for x in (args.synthetic, args.data_root, args.annotations)) != 1:
        raise UserError("give exactly one of --synthetic, --data-root, --annotations")
    models = args.model or list(MODELS)
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pifhands-masks-") as tmpdir:
        root = args.data_root
        if args.synthetic:
            root = _synthetic_root(Path(tmpdir), args.preset, args.split, args.synthetic_images)
        per_model = {m: _load(args, m, root) for m in models}
        written = []
        first = per_model[models[0]]
        for si, (name, records, index) in enumerate(first):
            chosen = _pick(records, index, args.images, args.hold_out)
            for ref, sample in chosen:
                rows = []
                for m in models:
                    _, recs_m, index_m = per_model[m][si]
                    match = next((s for _, s in recs_m if s.file_name == sample.file_name), None)
                    if match is not None:
                        rows.append((m, strategy_views(match, index_m, args.hold_out)))
                image = load_rgb(ref)
                fig = render(image, rows, args.panel, args.crop)
                stem = Path(sample.file_name).stem
                path = args.out / f"masks_{name}_{stem}.png"
                write_png(path, fig, args.palette)
                written.append(path)
    for p in written:
        print(p)
    return 0
