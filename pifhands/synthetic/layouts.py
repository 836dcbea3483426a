"""The synthetic world in the real datasets' on-disk layouts, with their partial annotation.

`write_layout(out_dir, layout, n_images, ...)` writes the same scenes as `write_synthetic`
(same preset, split and seed give the same people and the same JPEG bytes) through the writers
of `pifhands.datasets.layouts`, so that the adapters of `pifhands.datasets.registry` read them back
exactly as they read the real data:

- `mpii-nzl` ("MPII+NZL-like", dataset name `synthetic-mpii-nzl`): CMU `hand_labels/<split>/`
  per-hand JSON files (`manual_train` for the train split, `manual_test` for val) with both
  hands and the MPII body of every *annotated* person. A fixed share of the people (default
  `DEFAULT_UNANNOTATED_SHARE` = 40 %) carries no annotation, as MPII+NZL leaves some people of
  MPII frames unannotated; `scene_info.json` lists them.
- `mpii` ("MPII-like" twin, `synthetic-mpii`): the HRNet/mmpose JSON conversion
  `annot/train.json` or `annot/valid.json` (+ `annot/gt_<split>.mat` head boxes), images in
  `images/`: every person's body, nobody's hands.
- `panoptic` ("Panoptic-like", `synthetic-panoptic`): `hand143_panopticdb/hands_v143_14817.json`
  with images `imgs/%08d.jpg` (image i is `imgs/%08d.jpg` % (i + 1)): every person's right hand
  and nothing else.

The unannotated people. Eligible are the people with at least one labelled hand keypoint
(only they could carry a hand_labels file). Over the images 0, 1, ..., i the number of
unannotated people is `floor(share * E_i + 0.5)`, E_i the eligible people of those images, so
the share holds to half a person on every prefix of the set; which people of image i they are
is drawn from `numpy.random.default_rng([seed, i, SELECTION_SALT])`. The choice therefore
depends only on (preset, split, seed, share) and image index, never on `n_images`.
"""
from __future__ import annotations

import json
import math
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from pifhands._util.atomic import write_bytes_atomic, write_text_atomic
from pifhands.synthetic.config import DEFAULT_UNANNOTATED_SHARE, GENERATOR_VERSION, LAYOUTS, SceneConfig, get_preset
from pifhands.synthetic.parallel import render_map
from pifhands.synthetic.scene import Person, Scene, generate_scene, overlap_stats
from pifhands.synthetic.writer import draw_scene, encode_jpeg, encode_png, preset_name

__all__ = ["LAYOUTS", "LAYOUT_DATASETS", "DEFAULT_UNANNOTATED_SHARE", "SELECTION_SALT", "CMU_SPLITS",
           "MPII_SPLITS", "PANOPTIC_FILE", "LayoutScene", "UnannotatedPicker", "iter_layout_scenes", "write_layout",
           "has_labelled_hand", "has_labelled_keypoint"]

#: the dataset name each real layout is read under (`pifhands.datasets.registry.SYNTHETIC_NAMES`)
LAYOUT_DATASETS = {"mpii-nzl": "synthetic-mpii-nzl", "mpii": "synthetic-mpii", "panoptic": "synthetic-panoptic"}
#: third seed word of the per-image choice of unannotated people
SELECTION_SALT = 0x4E5A4C  # "NZL"
#: the CMU split folder of each synthetic split
CMU_SPLITS = {"train": "manual_train", "val": "manual_test"}
#: the MPII JSON file stem of each synthetic split (HRNet names the validation file 'valid')
MPII_SPLITS = {"train": "train", "val": "valid"}
PANOPTIC_FILE = "hands_v143_14817.json"
#: Panoptic-like images of the val split are numbered from here (train from 1): both splits
#: share one hands_v143 file and one imgs/ folder, told apart by each entry's isValidation
PANOPTIC_VAL_FIRST = 10_000_001


@dataclass
class LayoutScene:
    """One scene of a layout set: its index, file name, the scene and who is left unannotated."""

    index: int
    file_name: str
    scene: Scene
    unannotated: list[int]  # person indices (scene.people order) without any annotation
    eligible: list[int]  # person indices with a labelled hand keypoint

    def annotated(self, person: int) -> bool:
        return person not in self.unannotated


def has_labelled_hand(person: Person) -> bool:
    """Whether a person has at least one labelled hand keypoint (wrists included)."""
    return bool((person.left_hand[:, 2] > 0).any() or (person.right_hand[:, 2] > 0).any())


def has_labelled_keypoint(person: Person) -> bool:
    """Whether a person is visible at all: a labelled body or hand keypoint."""
    return bool((person.body[:, 2] > 0).any() or has_labelled_hand(person))


class UnannotatedPicker:
    """Chooses, image after image, the people the MPII+NZL-like set leaves unannotated (module doc)."""

    def __init__(self, base_seed: int, unannotated_share: float) -> None:
        if not 0.0 <= unannotated_share <= 1.0:
            raise ValueError(f"unannotated_share must lie in [0, 1], got {unannotated_share}")
        self.base_seed, self.share = base_seed, unannotated_share
        self.eligible_total = self.chosen_total = 0

    def pick(self, index: int, people: list[Person]) -> tuple[list[int], list[int]]:
        """(unannotated, eligible) person indices of image `index`; call for images 0, 1, ... in order."""
        eligible = [p for p, person in enumerate(people) if has_labelled_hand(person)]
        self.eligible_total += len(eligible)
        target = int(math.floor(self.share * self.eligible_total + 0.5))
        k = min(max(target - self.chosen_total, 0), len(eligible))
        self.chosen_total += k
        rng = np.random.default_rng([self.base_seed, index, SELECTION_SALT])
        return (sorted(eligible[j] for j in rng.permutation(len(eligible))[:k]) if k else []), eligible


def iter_layout_scenes(preset: str | SceneConfig, split: str, n_images: int, seed: int | None = None,
                       unannotated_share: float = DEFAULT_UNANNOTATED_SHARE) -> Iterator[LayoutScene]:
    """Scenes 0 .. n_images - 1 of a split with the people the MPII+NZL-like set leaves out (module doc)."""
    cfg = get_preset(preset)
    base = cfg.split_seed(split) if seed is None else int(seed)
    picker = UnannotatedPicker(base, unannotated_share)
    for i in range(n_images):
        scene = generate_scene(cfg, (base, i))
        pick, eligible = picker.pick(i, scene.people)
        yield LayoutScene(index=i, file_name=f"{i:06d}.jpg", scene=scene, unannotated=pick, eligible=eligible)


#: files an earlier run of the same layout may have left (removed before writing, so that a
#: smaller set does not keep the larger one's images and hand files)
_STALE = {
    "mpii-nzl": lambda split: (f"hand_labels/{CMU_SPLITS[split]}", re.compile(r"^\d{6}_\d{2}_[lr]\.(json|jpg)$")),
    "mpii": lambda split: ("images", re.compile(r"^\d{6}\.jpg$")),
    "panoptic": lambda split: ("hand143_panopticdb/imgs",
                               re.compile(r"^1\d{7}\.jpg$" if split == "val" else r"^0\d{7}\.jpg$")),
}


def _remove_stale(out: Path, layout: str, split: str) -> None:
    folder, pattern = _STALE[layout](split)
    if (out / folder).is_dir():
        for f in (out / folder).iterdir():
            if f.is_file() and pattern.match(f.name):
                f.unlink()


def _deterministic_mat_header(path: Path) -> None:
    """Replace the creation time scipy writes into a MAT-file header by a fixed text (same bytes per run)."""
    with open(path, "r+b") as fh:
        head = fh.read(116)
        if head.startswith(b"MATLAB 5.0 MAT-file"):
            fh.seek(0)
            fh.write(b"MATLAB 5.0 MAT-file, written by pifhands synth".ljust(116, b" "))


@dataclass(frozen=True)
class _StagedTask:
    """One image of a layout set, as handed to a render worker."""

    config: SceneConfig
    base_seed: int
    index: int
    staging: str
    overlay_dir: str | None  # where to draw the image's overlay, None: no overlay


def _render_staged(task: _StagedTask) -> tuple[list[Person], int, int]:
    """Render image `task.index`, stage its JPEG (and write its overlay); its people, width and height."""
    scene = generate_scene(task.config, (task.base_seed, task.index))
    write_bytes_atomic(Path(task.staging) / f"{task.index:06d}.jpg", encode_jpeg(scene.image, task.config.jpeg_quality))
    if task.overlay_dir is not None:
        write_bytes_atomic(Path(task.overlay_dir) / f"{task.index:06d}.png", encode_png(draw_scene(scene)))
    h, w = scene.image.shape[:2]
    return scene.people, w, h


@dataclass
class _StagedSet:
    """The rendered images of a layout set, staged for the writers, and who is left unannotated."""

    images: list[Any] = field(default_factory=list)  # LayoutImage
    selection: dict[str, list[int]] = field(default_factory=dict)  # file name -> unannotated people
    people: list[list[Person]] = field(default_factory=list)
    n_visible: int = 0
    n_eligible: int = 0


def _prepare_layout_folder(out: Path, layout: str, split: str, draw: int) -> Path:
    """Create `out`, remove an earlier run's files of this split and return an empty staging folder."""
    out.mkdir(parents=True, exist_ok=True)
    _remove_stale(out, layout, split)
    staging = out / ".staging"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir()
    if draw:
        (out / "overlays").mkdir(exist_ok=True)
    return staging


def _stage_images(cfg: SceneConfig, base: int, n_images: int, share: float, out: Path, staging: Path, *,
                  draw: int, workers: int | None, progress: bool, desc: str) -> _StagedSet:
    """Render the images into `staging` (in worker processes) and choose the unannotated people."""
    from pifhands.datasets.layouts import LayoutImage

    tasks = [_StagedTask(cfg, base, i, str(staging), str(out / "overlays") if i < draw else None)
             for i in range(n_images)]
    picker, staged = UnannotatedPicker(base, share), _StagedSet()
    # a list, as the other writers take it: a generator left at its last item never completes its progress bar
    rendered = list(render_map(_render_staged, tasks, workers, progress=progress, desc=desc))
    for task, (people, w, h) in zip(tasks, rendered):
        name = f"{task.index:06d}.jpg"
        unannotated, eligible = picker.pick(task.index, people)
        staged.images.append(LayoutImage(name, w, h, list(people), staging / name))
        staged.selection[name] = unannotated
        staged.people.append(people)
        staged.n_visible += sum(has_labelled_keypoint(p) for p in people)
        staged.n_eligible += len(eligible)
    return staged


def _write_mpii_nzl(staged: _StagedSet, out: Path, split: str) -> dict[str, Any]:
    from pifhands.datasets.layouts import write_cmu_hands

    sel = [set(staged.selection[im.file_name]) for im in staged.images]
    folder = write_cmu_hands(staged.images, out, split=CMU_SPLITS[split],
                             annotated=lambda i, j: j not in sel[i], link="hardlink")
    files = sorted(folder.glob("*.json"))
    return {"annotations": str(folder.relative_to(out)), "hand_files": len(files),
            "images": len({f.stem.rsplit("_", 2)[0] for f in files}),
            "persons": len({f.stem.rsplit("_", 1)[0] for f in files})}


def _write_mpii(staged: _StagedSet, out: Path, split: str) -> dict[str, Any]:
    from pifhands.datasets.layouts import write_mpii_json

    path = write_mpii_json(staged.images, out, split=MPII_SPLITS[split], link="hardlink")
    mat = path.parent / f"gt_{MPII_SPLITS[split]}.mat"
    if mat.is_file():
        _deterministic_mat_header(mat)
    rows = json.loads(path.read_text())
    return {"annotations": str(path.relative_to(out)), "persons": len(rows), "images": len({r["image"] for r in rows})}


def _write_panoptic(staged: _StagedSet, out: Path, split: str) -> dict[str, Any]:
    from pifhands.datasets.layouts import write_panoptic_hands

    path = write_panoptic_hands(staged.images, out, link="hardlink", name=PANOPTIC_FILE, validation=split == "val",
                                number_from=PANOPTIC_VAL_FIRST if split == "val" else 1)
    entries = [e for e in json.loads(path.read_text())["root"] if bool(e["isValidation"]) == (split == "val")]
    return {"annotations": str(path.relative_to(out)), "hands": len(entries),
            "images": len({e["img_paths"] for e in entries})}


#: the writer of each layout: (staged set, out folder, split) -> what was written
_WRITERS = {"mpii-nzl": _write_mpii_nzl, "mpii": _write_mpii, "panoptic": _write_panoptic}


def _layout_info(layout: str, preset: str | SceneConfig, cfg: SceneConfig, split: str, base: int, n_images: int,
                 share: float, staged: _StagedSet, written: dict[str, Any]) -> dict[str, Any]:
    """The summary of a written layout set (`scene_info.json`)."""
    info: dict[str, Any] = {
        "generator_version": GENERATOR_VERSION,
        "layout": layout,
        "dataset": LAYOUT_DATASETS[layout],
        "preset": preset_name(preset, cfg),
        "config": cfg.to_dict(),
        "split": split,
        "seed": base,
        "images": n_images,
        "file_names": ("image i is %06d.jpg % i (panoptic: imgs/%08d.jpg % (i + 1), val from "
                       f"{PANOPTIC_VAL_FIRST}); seed (seed, i)"),
        "written": written,
        "visible_people": staged.n_visible,
        "stats": overlap_stats(staged.people),
    }
    if layout == "mpii-nzl":
        n_unannotated = sum(len(v) for v in staged.selection.values())
        info.update({
            "unannotated_share": share,
            "eligible_people": staged.n_eligible,
            "unannotated_people": n_unannotated,
            "unannotated_share_realised": round(n_unannotated / max(staged.n_eligible, 1), 4),
            "selection_seed": [base, "image index", SELECTION_SALT],
            "unannotated": {k: v for k, v in staged.selection.items() if v},
        })
    return info


def write_layout(out_dir: str | Path, layout: str, n_images: int, seed: int | None = None,
                 preset: str | SceneConfig = "default", split: str = "val", *,
                 unannotated_share: float = DEFAULT_UNANNOTATED_SHARE, draw: int = 0,
                 progress: bool = False, workers: int | None = None) -> dict[str, Any]:
    """Write a synthetic set in a real layout ('mpii-nzl', 'mpii', 'panoptic') to `out_dir`; its summary.

    `out_dir` is the dataset's folder under a data root (e.g. `datasets/synthetic-mpii-nzl`);
    `scene_info.json` there records the preset, seeds, the unannotated people (mpii-nzl: per
    image file name, person indices in drawing order, which is also `mpii_annorect_idx`) and
    what was written. `draw` K > 0 also writes `overlays/%06d.png` (all people) for the first K.
    `workers` render processes (None: one per CPU; 1: in this process); the files do not depend on it.
    """
    if layout not in LAYOUT_DATASETS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUT_DATASETS)}, got {layout!r}")
    share = unannotated_share if layout == "mpii-nzl" else 0.0
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"unannotated_share must lie in [0, 1], got {unannotated_share}")
    cfg = get_preset(preset)
    base = cfg.split_seed(split) if seed is None else int(seed)
    out = Path(out_dir)
    staging = _prepare_layout_folder(out, layout, split, draw)
    try:
        staged = _stage_images(cfg, base, n_images, share, out, staging, draw=draw, workers=workers,
                               progress=progress, desc=f"synth {layout}")
        written = _WRITERS[layout](staged, out, split)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    info = _layout_info(layout, preset, cfg, split, base, n_images, share, staged, written)
    text = json.dumps(info, indent=1, sort_keys=True)
    write_text_atomic(out / "scene_info.json", text)  # the split written last
    write_text_atomic(out / f"scene_info_{split}.json", text)
    return info
