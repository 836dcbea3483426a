"""Dataset source adapters: read real datasets exactly as their authors ship them.

    >>> from pifhands.datasets.registry import load_source
    >>> samples = load_source("mpii-nzl", "data/hand_labels", "hand-body-nzl")  # doctest: +SKIP

`load_source(name, path, model, fmt=None, **options)` reads a file or folder of dataset `name`
(see `DATASET_NAMES`) in format `fmt` (see `FORMATS`; detected from the file when None) into
`Sample`s of keypoint model `model` (`hand`, `hand-body-nzl`, `body-mpii`, `wholebody`), with `known` flags
off for every type the source does not annotate.

Image paths: `sample.file_name` is relative to `sample.extra['image_root']` (an absolute folder);
`image_path(sample)` joins them. Each format's rule for the root is in its module docstring and
in docs/datasets.md; `image_root=` overrides it.
"""
from __future__ import annotations

import inspect
import logging
from pathlib import Path
from typing import Any

import scipy.io as sio
from scipy.io.matlab import MatReadError

from pifhands.errors import UserError
from pifhands.skeletons import KeypointModel
from pifhands.annotations.sample import Sample
from pifhands.datasets.formats import FORMATS, FormatSpec, register_format  # noqa: F401  (re-exported)
from pifhands.datasets import readers  # noqa: F401  (importing the readers registers their formats)
from pifhands.datasets.readers import cmu_hands
from pifhands.datasets.mapping import to_samples
from pifhands.datasets.records import (Coverage, RawHand, RawImage, RawPerson, hip_ankle_swapped, read_json_file,
                                       sanitize_images)

LOG = logging.getLogger(__name__)

__all__ = ["DATASET_NAMES", "SYNTHETIC_NAMES", "FORMATS", "DATA_ROOT_DIRS", "FormatSpec", "detect_format",
           "load_raw", "load_source", "load_records", "split_annotations",
           "image_path", "find_annotations", "register_format", "base_dataset",
           "RawImage", "RawPerson", "RawHand", "Coverage", "to_samples", "hip_ankle_swapped"]

DATASET_NAMES = ("mpii", "mpii-nzl", "panoptic", "coco-wholebody", "freihand", "onehand10k", "rhd")

#: synthetic sets written in a real layout by `pifhands synth --layout`, read like their real twin
SYNTHETIC_NAMES = {"synthetic-mpii": "mpii", "synthetic-mpii-nzl": "mpii-nzl", "synthetic-panoptic": "panoptic"}

#: folder names searched under a data root for each dataset (first match wins)
DATA_ROOT_DIRS = {
    "mpii": ("mpii",),
    "mpii-nzl": ("hand_labels", "mpii-nzl"),
    "panoptic": ("hand143_panopticdb", "panoptic"),
    "coco-wholebody": ("coco-wholebody", "coco"),
    "freihand": ("freihand",),
    "onehand10k": ("onehand10k",),
    "rhd": ("rhd",),
    **{name: (name,) for name in SYNTHETIC_NAMES},
}


#: options a dataset name implies (overridable)
_DATASET_DEFAULTS: dict[str, dict[str, Any]] = {"rhd": {"finger_order": "tip-first"}}


def base_dataset(name: str) -> str:
    """The real dataset a (possibly synthetic) dataset name reads like."""
    if name in DATASET_NAMES:
        return name
    if name in SYNTHETIC_NAMES:
        return SYNTHETIC_NAMES[name]
    raise UserError(f"unknown dataset {name!r}: choose one of {', '.join(DATASET_NAMES + tuple(SYNTHETIC_NAMES))}")


# ---- format detection ---------------------------------------------------------------------------
class JsonDocument:
    """One JSON file, parsed at most once and only when asked: detection and loading share it.

    A load call makes its own and drops it when done; nothing is kept between calls.
    """

    _UNREAD = object()

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._data: Any = self._UNREAD

    def data(self) -> Any:
        if self._data is self._UNREAD:
            self._data = read_json_file(self.path)
        return self._data


def _json_format(doc: JsonDocument) -> str:
    """The format of a JSON file: from its first 64 KiB where they tell, else from its parsed content."""
    path = doc.path
    try:
        with open(path, "rb") as fh:
            head = fh.read(1 << 16).decode("utf-8", errors="ignore").lstrip()
    except OSError as exc:
        raise UserError(f"cannot read {path}: {exc.strerror or exc}") from None
    if head.startswith("["):
        if '"joints_vis"' in head or '"joints"' in head:
            return "mpii-json"
    elif '"hand_pts"' in head and '"images"' not in head:
        return "cmu-hands"
    elif head.startswith("{") and '"root"' in head and ('"joint_self"' in head or '"img_paths"' in head):
        return "panoptic-v143"
    data = doc.data()
    if isinstance(data, list) and data and isinstance(data[0], dict) and "joints" in data[0]:
        return "mpii-json"
    if isinstance(data, dict):
        if "hand_pts" in data:
            return "cmu-hands"
        if isinstance(data.get("root"), list):
            return "panoptic-v143"
        anns = data.get("annotations")
        if isinstance(anns, list) and anns:
            a = anns[0] if isinstance(anns[0], dict) else {}
            kps = a.get("keypoints")
            n_values = len(kps) if isinstance(kps, list) else 0
            if "lefthand_kpts" in a or "righthand_kpts" in a:
                return "coco-wholebody"
            if "head_size" in a or a.get("dataset") in ("mpii", "nzsl"):
                return "cmu-hands-coco"
            if n_values in (21, 63):
                return "coco-hand"
            raise UserError(f"{path}: a COCO keypoint file with {n_values // 3} keypoints (first annotation) "
                            "per annotation; the adapters read COCO-WholeBody and 21-keypoint hand files")
    raise UserError(f"cannot tell the format of {path}; name the format: {', '.join(FORMATS)}")


def detect_format(path: str | Path) -> str:
    """The format name of an annotation file or folder (see `FORMATS`)."""
    return _detect(Path(path), None)


def _detect(path: Path, doc: JsonDocument | None) -> str:
    """`detect_format`, reading a JSON file through `doc` when given (so that loading parses it once)."""
    if not path.exists():
        raise UserError(f"{path} does not exist")
    if path.is_dir():
        if any((path / s).is_dir() for s in cmu_hands.SPLITS):
            return "cmu-hands"
        jsons = sorted(path.glob("*.json"))
        if jsons and _json_format(JsonDocument(jsons[0])) == "cmu-hands":
            return "cmu-hands"
        raise UserError(f"{path} is a folder but not a CMU hand_labels tree; give the annotation file")
    if path.suffix.lower() == ".mat":
        try:
            names = {w[0] for w in sio.whosmat(str(path))}
        except (ValueError, OSError, NotImplementedError, MatReadError, TypeError, IndexError) as exc:
            raise UserError(f"cannot read {path} as a MATLAB file: {exc or type(exc).__name__}") from None
        if "RELEASE" in names:
            return "mpii-mat"
        if "pos_gt_src" in names:
            return "mpii-mat-gtvalid"
        if "annolist" in names:
            return "mpii-mat-val"
        raise UserError(f"{path}: a .mat file without RELEASE, annolist or pos_gt_src")
    if path.suffix.lower() == ".json":
        return _json_format(doc if doc is not None else JsonDocument(path))
    raise UserError(f"cannot tell the format of {path} (expected .mat, .json or a hand_labels folder)")


# ---- loading ------------------------------------------------------------------------------------
def load_raw(name: str, path: str | Path, fmt: str | None = None, **options: Any) -> list[RawImage]:
    """Read dataset `name` at `path` into source-neutral records (see `records.RawImage`)."""
    base = base_dataset(name)
    path = Path(path)
    doc = JsonDocument(path)  # parsed at most once, for this call only (COCO-WholeBody train: gigabytes)
    fmt = fmt or _detect(path, doc)
    if fmt not in FORMATS:
        raise UserError(f"unknown format {fmt!r}: choose one of {', '.join(FORMATS)}")
    spec = FORMATS[fmt]
    if base not in spec.datasets:
        hint = ""
        if fmt == "cmu-hands-coco" and base == "panoptic":
            hint = (" (mmpose's 'panoptic' hand files hold CMU's MPII+NZSL hand_labels, not the Panoptic "
                    "studio hands: read them as dataset mpii-nzl)")
        raise UserError(f"format {fmt} holds {'/'.join(spec.datasets)} data, not {name}{hint}")
    opts = dict(_DATASET_DEFAULTS.get(base, {}))
    opts.update({k: v for k, v in options.items() if v is not None})
    accepted = inspect.signature(spec.reader).parameters
    unknown = [k for k in opts if k not in accepted or k in ("path", "data")]
    if unknown:
        raise UserError(f"format {fmt} takes no option {', '.join(unknown)}")
    if "data" in accepted and path.suffix == ".json":
        opts["data"] = doc.data()
    try:
        images = spec.reader(path, **opts)
    except UserError:
        raise
    except KeyError as exc:
        raise UserError(f"{path}: malformed {fmt} file: an entry lacks the field {exc.args[0]!r}") from None
    except (TypeError, ValueError, IndexError, AttributeError) as exc:
        detail = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise UserError(f"{path}: malformed {fmt} file (wrong lengths, null or text where numbers belong?): "
                        f"{detail}") from None
    images, report = sanitize_images(images, [path if path.is_dir() else path.parent])
    for message in report.messages(str(path)):
        LOG.warning(message)
    for im in images:
        im.extra.setdefault("format", fmt)
    return images


def load_source(name: str, path: str | Path, model: str | KeypointModel, fmt: str | None = None,
                **options: Any) -> list[Sample]:
    """Samples of dataset `name` at `path` in `model`'s keypoint space.

    Options go to the format's reader: `image_root` (all), `split` (mpii-mat: train|test|all;
    cmu-hands: manual_train|manual_test; panoptic-v143: train|val), `fix_order` (MPII-order
    bodies: repair a swapped left hip/ankle; default on for mpii-nzl, off for mpii), `release`
    (mpii-mat-val/gtvalid: a RELEASE .mat for image names), `head_boxes` (mpii-json: a validation
    .mat to join head boxes from), `finger_order` (coco-hand: base-first|tip-first; tip-first for rhd).
    """
    return to_samples(load_raw(name, path, fmt, **options), model, source=name)


def image_path(sample: Sample) -> Path:
    """Absolute path of a sample's image (its file_name under extra['image_root'])."""
    return Path(sample.extra.get("image_root", ".")) / sample.file_name


def find_annotations(name: str, folder: str | Path) -> list[tuple[Path, str]]:
    """Annotation files/folders of dataset `name` inside its data-root folder, with their formats.

    Looks at the folder itself (a hand_labels tree), its split folders, and *.json / *.mat files
    in it and in its `annotations/`, `annot/` and other direct subfolders.
    """
    base = base_dataset(name)
    folder = Path(folder)
    found: list[tuple[Path, str]] = []
    dirs = [folder] + sorted(d for d in folder.iterdir() if d.is_dir()) if folder.is_dir() else []
    for d in dirs:
        if any((d / s).is_dir() for s in cmu_hands.SPLITS):
            if "mpii-nzl" == base:
                found.extend((d / s, "cmu-hands") for s in cmu_hands.SPLITS if (d / s).is_dir())
            continue
        if d.name in cmu_hands.SPLITS:
            continue
        for f in sorted(list(d.glob("*.json")) + list(d.glob("*.mat"))):
            try:
                fmt = detect_format(f)
            except UserError:
                continue
            if base in FORMATS[fmt].datasets and fmt != "cmu-hands":
                found.append((f, fmt))
    return found


_SPLIT_WORDS = {"train": ("train",), "val": ("val", "test"), "test": ("test",)}


def split_annotations(name: str, folder: str | Path, split: str | None = None) -> list[tuple[Path, str]]:
    """`find_annotations`, keeping the files/folders whose name holds the split word when any does."""
    found = find_annotations(name, folder)
    if not found:
        raise UserError(f"no {name} annotations found in {folder} (see datasets/README.md)")
    if split is not None:
        words = _SPLIT_WORDS.get(split, (split,))
        chosen = [(p, f) for p, f in found if any(w in p.name.lower() for w in words)]
        found = chosen or found
    return found


def load_records(name: str, folder: str | Path, model: str | KeypointModel, split: str | None = None,
                 **options: Any) -> list[tuple[str, Sample]]:
    """(image path, Sample) for every named image of dataset `name` in its data-root folder.

    `folder` is `<data root>/<name>` (or one of `DATA_ROOT_DIRS[name]` beside it). With `split`,
    only annotation files/folders whose name contains the split word are read ('train'; 'val'
    also matches 'valid' and 'test', e.g. hand_labels/manual_test); when none does, all are.
    """
    folder = Path(folder)
    if not folder.exists():
        for alt in DATA_ROOT_DIRS.get(name, ()):
            if (folder.parent / alt).exists():
                folder = folder.parent / alt
                break
    found = split_annotations(name, folder, split)
    records = []
    for path, fmt in found:
        opts = dict(options)
        if fmt == "panoptic-v143" and split is not None:
            opts.setdefault("split", split)  # one file for both splits: entries carry isValidation
        for s in load_source(name, path, model, fmt, **opts):
            if s.file_name:
                records.append((str(image_path(s)), s))
    return records
