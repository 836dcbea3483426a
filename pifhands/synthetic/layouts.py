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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import cv2
import numpy as np

from pifhands.synthetic.scene import (GENERATOR_VERSION, PRESETS, Person, Scene, draw_scene, encode_jpeg, generate_scene, get_preset, overlap_stats)
from pifhands.synthetic.config import DEFAULT_UNANNOTATED_SHARE, LAYOUTS, SceneConfig

__all__ = ["LAYOUTS", "LAYOUT_DATASETS", "DEFAULT_UNANNOTATED_SHARE", "SELECTION_SALT", "CMU_SPLITS",
           "MPII_SPLITS", "PANOPTIC_FILE", "LayoutScene", "iter_layout_scenes", "write_layout",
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


def iter_layout_scenes(preset: str | SceneConfig, split: str, n_images: int, seed: int | None = None,
                       unannotated_share: float = DEFAULT_UNANNOTATED_SHARE) -> Iterator[LayoutScene]:
    """Scenes 0 .. n_images - 1 of a split with the people the MPII+NZL-like set leaves out (module doc)."""
    if not 0.0 <= unannotated_share <= 1.0:
        raise ValueError(f"unannotated_share must lie in [0, 1], got {unannotated_share}")
    cfg = get_preset(preset)
    base = cfg.split_seed(split) if seed is None else int(seed)
    eligible_total = chosen_total = 0
    for i in range(n_images):
        scene = generate_scene(cfg, (base, i))
        eligible = [p for p, person in enumerate(scene.people) if has_labelled_hand(person)]
        eligible_total += len(eligible)
        target = int(math.floor(unannotated_share * eligible_total + 0.5))
        k = min(max(target - chosen_total, 0), len(eligible))
        chosen_total += k
        rng = np.random.default_rng([base, i, SELECTION_SALT])
        pick = sorted(eligible[j] for j in rng.permutation(len(eligible))[:k]) if k else []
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


def write_layout(out_dir: str | Path, layout: str, n_images: int, seed: int | None = None,
                 preset: str | SceneConfig = "default", split: str = "val", *,
                 unannotated_share: float = DEFAULT_UNANNOTATED_SHARE, draw: int = 0,
                 progress: bool = False) -> dict[str, Any]:
    """Write a synthetic set in a real layout ('mpii-nzl', 'mpii', 'panoptic') to `out_dir`; its summary.

    `out_dir` is the dataset's folder under a data root (e.g. `datasets/synthetic-mpii-nzl`);
    `scene_info.json` there records the preset, seeds, the unannotated people (mpii-nzl: per
    image file name, person indices in drawing order, which is also `mpii_annorect_idx`) and
    what was written. `draw` K > 0 also writes `overlays/%06d.png` (all people) for the first K.
    """
    from pifhands.datasets.layouts import LayoutImage, write_cmu_hands, write_mpii_json, write_panoptic_hands

    if layout not in LAYOUT_DATASETS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUT_DATASETS)}, got {layout!r}")
    cfg = get_preset(preset)
    base = cfg.split_seed(split) if seed is None else int(seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _remove_stale(out, layout, split)
    staging = out / ".staging"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir()
    if draw:
        (out / "overlays").mkdir(exist_ok=True)
    share = unannotated_share if layout == "mpii-nzl" else 0.0
    images: list[LayoutImage] = []
    selection: dict[str, list[int]] = {}
    people_lists: list[list[Person]] = []
    n_visible = n_eligible = 0
    scenes: Iterator[LayoutScene] = iter_layout_scenes(cfg, split, n_images, base, share)
    if progress:
        from tqdm import tqdm
        scenes = tqdm(scenes, total=n_images, desc=f"synth {layout}", unit="img")
    for ls in scenes:
        staged = staging / ls.file_name
        staged.write_bytes(encode_jpeg(ls.scene.image, cfg.jpeg_quality))
        h, w = ls.scene.image.shape[:2]
        images.append(LayoutImage(ls.file_name, w, h, list(ls.scene.people), staged))
        selection[ls.file_name] = ls.unannotated
        people_lists.append(ls.scene.people)
        n_visible += sum(has_labelled_keypoint(p) for p in ls.scene.people)
        n_eligible += len(ls.eligible)
        if ls.index < draw:
            cv2.imwrite(str(out / "overlays" / f"{ls.index:06d}.png"),
                        cv2.cvtColor(draw_scene(ls.scene), cv2.COLOR_RGB2BGR))
    written: dict[str, Any] = {}
    try:
        if layout == "mpii-nzl":
            sel = [set(selection[im.file_name]) for im in images]
            folder = write_cmu_hands(images, out, split=CMU_SPLITS[split],
                                     annotated=lambda i, j: j not in sel[i], link="hardlink")
            files = sorted(folder.glob("*.json"))
            written = {"annotations": str(folder.relative_to(out)), "hand_files": len(files),
                       "images": len({f.stem.rsplit("_", 2)[0] for f in files}),
                       "persons": len({f.stem.rsplit("_", 1)[0] for f in files})}
        elif layout == "mpii":
            path = write_mpii_json(images, out, split=MPII_SPLITS[split], link="hardlink")
            mat = path.parent / f"gt_{MPII_SPLITS[split]}.mat"
            if mat.is_file():
                _deterministic_mat_header(mat)
            rows = json.loads(path.read_text())
            written = {"annotations": str(path.relative_to(out)), "persons": len(rows),
                       "images": len({r["image"] for r in rows})}
        else:
            path = write_panoptic_hands(images, out, link="hardlink", name=PANOPTIC_FILE, validation=split == "val",
                                        number_from=PANOPTIC_VAL_FIRST if split == "val" else 1)
            entries = [e for e in json.loads(path.read_text())["root"] if bool(e["isValidation"]) == (split == "val")]
            written = {"annotations": str(path.relative_to(out)), "hands": len(entries),
                       "images": len({e["img_paths"] for e in entries})}
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    preset_name = preset if isinstance(preset, str) else next(
        (k for k, v in PRESETS.items() if v == cfg), "custom")
    n_unannotated = sum(len(v) for v in selection.values())
    info: dict[str, Any] = {
        "generator_version": GENERATOR_VERSION,
        "layout": layout,
        "dataset": LAYOUT_DATASETS[layout],
        "preset": preset_name,
        "config": cfg.to_dict(),
        "split": split,
        "seed": base,
        "images": n_images,
        "file_names": ("image i is %06d.jpg % i (panoptic: imgs/%08d.jpg % (i + 1), val from "
                       f"{PANOPTIC_VAL_FIRST}); seed (seed, i)"),
        "written": written,
        "visible_people": n_visible,
        "stats": overlap_stats(people_lists),
    }
    if layout == "mpii-nzl":
        info.update({
            "unannotated_share": unannotated_share,
            "eligible_people": n_eligible,
            "unannotated_people": n_unannotated,
            "unannotated_share_realised": round(n_unannotated / max(n_eligible, 1), 4),
            "selection_seed": [base, "image index", SELECTION_SALT],
            "unannotated": {k: v for k, v in selection.items() if v},
        })
    text = json.dumps(info, indent=1, sort_keys=True)
    (out / "scene_info.json").write_text(text)  # the split written last
    (out / f"scene_info_{split}.json").write_text(text)
    return info

