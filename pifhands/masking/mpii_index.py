"""MPII's complete annotation, by image: the privileged information privileged masking matches against.

`mpii_index` turns `body-mpii` samples of an MPII source into an `MpiiIndex` (image file name ->
`MpiiPerson`s, people without joints included); `load_mpii_index` reads one from a data-root
folder, `companion_index` from the MPII folder that belongs to an MPII+NZL-like dataset.

    >>> index = companion_index(["synthetic-mpii-nzl"], "datasets", "train")    # doctest: +SKIP
    >>> index["000001.jpg"][0].wrist("left")                                    # doctest: +SKIP
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Sample
from pifhands.errors import UserError
from pifhands.masking.joints import joints_of

LOG = logging.getLogger(__name__)

__all__ = ["MPII_MODEL", "MpiiPerson", "MpiiIndex", "image_key", "mpii_index", "COMPANIONS", "companion_mpii",
           "load_mpii_index", "read_mpii_annotation", "companion_index"]

#: the keypoint model of MPII's complete annotation (every MPII joint, MPII's order)
MPII_MODEL = "body-mpii"
#: the MPII set holding the complete body annotation of each MPII+NZL-like set's frames
COMPANIONS = {"mpii-nzl": "mpii", "synthetic-mpii-nzl": "synthetic-mpii"}


@dataclass
class MpiiPerson:
    """One person of MPII's complete annotation of an image (0-based pixels, MPII joint order)."""

    body: np.ndarray  # (16, 3); zeros where not labelled (all zeros for a person without joints)
    annorect_idx: int | None = None
    head_box: np.ndarray | None = None  # x1, y1, x2, y2
    head_size: float | None = None  # 0.6 x head-box diagonal (PCKh)
    objpos: np.ndarray | None = None  # x, y
    scale: float | None = None  # person height / 200 px

    def __post_init__(self) -> None:
        self.body = np.asarray(self.body, dtype=np.float64).reshape(joints_of(MPII_MODEL).n_keypoints, 3)
        if self.head_box is not None:
            self.head_box = np.asarray(self.head_box, dtype=np.float64).reshape(4)
            if self.head_size is None:
                x1, y1, x2, y2 = self.head_box
                self.head_size = float(0.6 * np.hypot(x2 - x1, y2 - y1))
        if self.objpos is not None:
            self.objpos = np.asarray(self.objpos, dtype=np.float64).reshape(2)

    @property
    def labelled(self) -> np.ndarray:
        return (self.body[:, 2] > 0) & np.isfinite(self.body[:, :2]).all(axis=1)

    @property
    def has_joints(self) -> bool:
        return bool(self.labelled.any())

    def joint(self, side: str, joint: str) -> np.ndarray | None:
        """The (x, y) of one side's 'wrist' or 'elbow' (a copy), None where not labelled."""
        j = joints_of(MPII_MODEL).arm(side, joint)
        return self.body[j, :2].copy() if self.labelled[j] else None

    def wrist(self, side: str) -> np.ndarray | None:
        return self.joint(side, "wrist")

    def has_forearm(self, side: str) -> bool:
        """Whether wrist and elbow of this side are labelled and apart (the forearm rule applies)."""
        wrist, elbow = self.joint(side, "wrist"), self.joint(side, "elbow")
        return bool(wrist is not None and elbow is not None and np.linalg.norm(wrist - elbow) > 0)

    @classmethod
    def from_extra(cls, body: np.ndarray | None, extra: Mapping[str, Any]) -> "MpiiPerson":
        """From an adapter's per-person bookkeeping (mpii_annorect_idx, head_box, head_size, objpos, scale)."""
        idx, hs, scale = extra.get("mpii_annorect_idx"), extra.get("head_size"), extra.get("scale")
        return cls(body=np.zeros((joints_of(MPII_MODEL).n_keypoints, 3)) if body is None else body,
                   annorect_idx=None if idx is None else int(idx), head_box=extra.get("head_box"),
                   head_size=None if hs is None else float(hs), objpos=extra.get("objpos"),
                   scale=None if scale is None else float(scale))


#: image key (the MPII file name without folders) -> the people of MPII's annotation of that image
MpiiIndex = dict[str, list[MpiiPerson]]


def image_key(name: str | None) -> str:
    """The key both annotations of an MPII image share: its file name without folders."""
    return Path(str(name or "")).name


def mpii_index(samples: Iterable[Sample], include_jointless: bool = True) -> MpiiIndex:
    """Index `body-mpii` samples of the MPII source (any layout) by image name.

    Each annotation becomes an `MpiiPerson` (its extra gives annorect index, head box, head size,
    objpos, scale); with `include_jointless`, also the annorects without joints that the
    adapters keep in `sample.extra['unannotated_people']`. Samples of one image found in several
    files are merged.
    """
    index: MpiiIndex = {}
    for s in samples:
        if s.model != MPII_MODEL:
            raise ValueError(f"mpii_index needs body-mpii samples (every MPII joint), got {s.model!r}")
        key = image_key(s.extra.get("mpii_image") or s.file_name)
        if not key:
            continue
        people = index.setdefault(key, [])
        for a in s.annotations:
            people.append(MpiiPerson.from_extra(a.keypoints, a.extra))
        if include_jointless:
            for extra in s.extra.get("unannotated_people", []) or []:
                people.append(MpiiPerson.from_extra(None, extra))
    return index


# ---- reading it from disk -------------------------------------------------------------------------
def companion_mpii(name: str) -> str | None:
    """The MPII dataset whose complete annotation covers `name`'s frames ('mpii-nzl' -> 'mpii'), or None."""
    return COMPANIONS.get(name)


def load_mpii_index(folder: str | Path, dataset: str = "mpii", split: str | None = None) -> MpiiIndex:
    """MPII's complete body annotation in `folder` (a data-root folder of `mpii` or `synthetic-mpii`).

    Reads every annotation file there (only those whose name holds the split word when some
    do: the synthetic twins reuse file names across splits), the RELEASE .mat with all its
    images (`split='all'`), as `body-mpii`, with the annorects that have no joints.
    """
    from pifhands.datasets.registry import load_source, split_annotations

    folder = Path(folder)
    if not folder.exists():
        raise UserError(f"privileged masking needs MPII's complete annotation: {folder} does not exist "
                        f"(put {dataset} there, see datasets/README.md)")
    samples: list[Sample] = []
    for path, fmt in split_annotations(dataset, folder, split):
        options = {"split": "all"} if fmt == "mpii-mat" else {}
        samples.extend(load_source(dataset, path, MPII_MODEL, fmt, **options))
    return mpii_index(samples)


def read_mpii_annotation(path: str | Path, dataset: str = "mpii", split: str | None = None) -> MpiiIndex:
    """MPII's complete annotation from a data-root folder (`load_mpii_index`) or one annotation file."""
    from pifhands.datasets.registry import load_source

    path = Path(path)
    if not path.is_file():
        return load_mpii_index(path, dataset, split)
    return mpii_index(load_source(dataset, path, MPII_MODEL))


def companion_index(names: Sequence[str], data_root: str | Path, split: str | None = None,
                    mpii_path: str | Path | None = None, missing_ok: bool = False) -> MpiiIndex:
    """MPII's complete annotation for the MPII+NZL-like datasets among `names`, merged into one index.

    Read from `mpii_path` (a folder or file) when given, else from each one's companion folder
    `<data_root>/<companion>` (`COMPANIONS`). Datasets without a companion add nothing. A missing
    folder raises `UserError`, or with `missing_ok` is skipped with a warning.
    """
    index: MpiiIndex = {}
    for name in names:
        comp = companion_mpii(name)
        if comp is None:
            continue
        where = Path(mpii_path) if mpii_path is not None else Path(data_root) / comp
        if missing_ok and not where.exists():
            LOG.warning("no MPII annotation at %s: privileged masking has nothing to match against", where)
            continue
        index.update(read_mpii_annotation(where, comp, split))
    return index
