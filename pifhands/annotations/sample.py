"""The annotation types every source adapter produces and every consumer reads.

An `Annotation` is one instance (a hand, or a person's hands and arms) in a keypoint model's space.
A `Sample` is one image with all its instances, its ignore regions and the keypoint types its
source annotates at all.

Visibility follows COCO: 0 not labelled, 1 labelled but occluded, 2 labelled and visible.
`known[k]` says whether the source annotates keypoint type k at all; a type that is not known is
neither positive nor negative anywhere: the encoders mark it ignored.
`outside[k]` marks a joint that is not labelled (v = 0) because it lies outside the image, at
the stored coordinates (only sources that know this set it, e.g. the synthetic world). Such a
joint is never a keypoint target, but bones to it keep their association targets inside the
image, so that a hand whose wrist is out of frame is still one instance.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from pifhands.skeletons import KeypointModel, get_model


@dataclass
class Annotation:
    """One instance: keypoints (K, 3) as x, y, visibility (or confidence for predictions)."""

    model: str
    keypoints: np.ndarray
    known: np.ndarray | None = None
    score: float = 1.0
    bbox: np.ndarray | None = None  # x, y, w, h; None: derived from the keypoints
    area: float | None = None
    iscrowd: bool = False
    extra: dict[str, Any] = field(default_factory=dict)
    outside: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.keypoints = np.asarray(self.keypoints, dtype=np.float64).reshape(-1, 3)
        if self.outside is not None:
            self.outside = np.asarray(self.outside, dtype=bool).reshape(-1)
            if len(self.outside) != len(self.keypoints):
                raise ValueError(f"outside has {len(self.outside)} entries for {len(self.keypoints)} keypoints")
        if self.known is None:
            self.known = np.ones(len(self.keypoints), dtype=bool)
        self.known = np.asarray(self.known, dtype=bool).reshape(-1)
        if len(self.known) != len(self.keypoints):
            raise ValueError(f"known has {len(self.known)} entries for {len(self.keypoints)} keypoints")
        if self.bbox is not None:
            self.bbox = np.asarray(self.bbox, dtype=np.float64).reshape(4)

    @property
    def visible(self) -> np.ndarray:
        """Mask of labelled keypoints (v > 0) of known types."""
        return (self.keypoints[:, 2] > 0) & self.known

    @property
    def bone_ends(self) -> np.ndarray:
        """Mask of joints that can end a bone target: labelled ones and known out-of-frame ones."""
        ends = self.visible
        if self.outside is not None:
            ends = ends | (self.outside & self.known & np.isfinite(self.keypoints[:, :2]).all(axis=1))
        return ends

    @property
    def n_labelled(self) -> int:
        return int(self.visible.sum())

    def keypoint_box(self) -> np.ndarray:
        """Tight x, y, w, h box around the labelled keypoints (zeros if there are none)."""
        vis = self.visible
        if not vis.any():
            return np.zeros(4)
        xy = self.keypoints[vis, :2]
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        return np.array([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]])

    def box(self) -> np.ndarray:
        return self.bbox if self.bbox is not None else self.keypoint_box()

    def instance_area(self, min_side: float = 1.0) -> float:
        """Area used for OKS and target scales: the stated area, else the box area (sides >= min_side)."""
        if self.area is not None and self.area > 0:
            return float(self.area)
        _, _, w, h = self.box()
        return float(max(w, min_side) * max(h, min_side))

    def scale(self) -> float:
        """Instance size: square root of its area."""
        return float(np.sqrt(self.instance_area()))

    def copy(self) -> "Annotation":
        return Annotation(self.model, self.keypoints.copy(), self.known.copy(), self.score,
                          None if self.bbox is None else self.bbox.copy(), self.area, self.iscrowd,
                          dict(self.extra), None if self.outside is None else self.outside.copy())

    # ---- COCO-style JSON --------------------------------------------
    def to_coco(self, image_id: int, ann_id: int | None = None, category_id: int = 1) -> dict[str, Any]:
        box = self.box()
        out: dict[str, Any] = {
            "image_id": int(image_id),
            "category_id": int(category_id),
            "keypoints": [round(float(v), 3) for v in self.keypoints.reshape(-1)],
            "num_keypoints": self.n_labelled,
            "bbox": [round(float(v), 3) for v in box],
            "area": round(self.instance_area(), 3),
            "iscrowd": int(self.iscrowd),
            "score": float(self.score),
            "pifhands_model": self.model,
        }
        if not self.known.all():
            out["pifhands_known"] = [int(v) for v in self.known]
        if self.outside is not None and self.outside.any():
            out["pifhands_outside"] = [int(v) for v in self.outside]
        if ann_id is not None:
            out["id"] = int(ann_id)
        if self.extra:
            out["pifhands_extra"] = self.extra
        return out

    @classmethod
    def from_coco(cls, data: Mapping[str, Any], model: str | None = None) -> "Annotation":
        model_name = model or data.get("pifhands_model")
        if model_name is None:
            raise ValueError("COCO annotation has no 'pifhands_model' field; name the keypoint model")
        known = data.get("pifhands_known")
        outside = data.get("pifhands_outside")
        return cls(
            model=model_name,
            keypoints=np.asarray(data["keypoints"], dtype=np.float64).reshape(-1, 3),
            known=None if known is None else np.asarray(known, dtype=bool),
            score=float(data.get("score", 1.0)),
            bbox=data.get("bbox"),
            area=data.get("area"),
            iscrowd=bool(data.get("iscrowd", 0)),
            extra=dict(data.get("pifhands_extra", {})),
            outside=None if outside is None else np.asarray(outside, dtype=bool),
        )


@dataclass
class Sample:
    """One image: its instances, ignore regions and per-type 'annotated by the source' flags."""

    image_id: int
    file_name: str
    width: int
    height: int
    model: str
    annotations: list[Annotation] = field(default_factory=list)
    ignore_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # x, y, w, h
    ignore_mask: np.ndarray | None = None  # (height, width) bool, True = no loss
    known_types: np.ndarray | None = None  # (K,) bool; None: any annotation's known flag
    source: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    #: x, y, w, h of things the source saw but did not annotate (COCO-WholeBody's invalid hands):
    #: no loss in training, like ignore boxes, but not crowd regions in evaluation
    unlabelled_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    def __post_init__(self) -> None:
        self.ignore_boxes = np.asarray(self.ignore_boxes, dtype=np.float64).reshape(-1, 4)
        self.unlabelled_boxes = np.asarray(self.unlabelled_boxes, dtype=np.float64).reshape(-1, 4)

    def keypoint_model(self) -> KeypointModel:
        return get_model(self.model)

    def types_known(self) -> np.ndarray:
        """(K,) bool: the keypoint types this sample's source annotates."""
        if self.known_types is not None:
            return np.asarray(self.known_types, dtype=bool)
        k = self.keypoint_model().n_keypoints
        known = np.zeros(k, dtype=bool)
        for ann in self.annotations:
            known |= ann.known
        if not self.annotations:
            known[:] = True  # an image with no instances is a fully negative example
        return known

    def to_coco_image(self) -> dict[str, Any]:
        out: dict[str, Any] = {"id": int(self.image_id), "file_name": self.file_name,
                               "width": int(self.width), "height": int(self.height)}
        if len(self.ignore_boxes):
            out["pifhands_ignore_boxes"] = [[round(float(v), 3) for v in b] for b in self.ignore_boxes]
        if len(self.unlabelled_boxes):
            out["pifhands_unlabelled_boxes"] = [[round(float(v), 3) for v in b] for b in self.unlabelled_boxes]
        if self.known_types is not None:
            out["pifhands_known_types"] = [int(v) for v in self.known_types]
        if self.source:
            out["pifhands_source"] = self.source
        if self.extra:
            out["pifhands_extra"] = self.extra
        return out


def samples_to_coco(samples: Iterable[Sample], model: KeypointModel | str) -> dict[str, Any]:
    """A COCO keypoint ground-truth dict (images, annotations, categories) for these samples."""
    km = get_model(model)
    images, annotations = [], []
    for s in samples:
        if s.ignore_mask is not None:
            raise ValueError("ignore masks do not round-trip through COCO JSON; convert them to boxes first")
        images.append(s.to_coco_image())
        for a in s.annotations:
            annotations.append(a.to_coco(s.image_id, ann_id=len(annotations) + 1))
            annotations[-1].pop("score", None)
    return {
        "info": {"description": f"pifhands ground truth, keypoint model {km.name}"},
        "images": images,
        "annotations": annotations,
        "categories": [{"id": 1, "name": km.name, "supercategory": km.name,
                        "keypoints": list(km.keypoints),
                        "skeleton": [[a + 1, b + 1] for a, b in km.bones]}],
    }


def samples_from_coco(data: Mapping[str, Any], model: str | None = None) -> list[Sample]:
    """Inverse of samples_to_coco (also reads plain COCO keypoint files when `model` is given)."""
    if model is None:
        cats = data.get("categories") or [{}]
        model = cats[0].get("name")
    if model is None:
        raise ValueError("cannot tell the keypoint model of this COCO file; name it")
    by_image: dict[int, list[Annotation]] = {}
    for a in data.get("annotations", []):
        by_image.setdefault(int(a["image_id"]), []).append(Annotation.from_coco(a,
                                                                                model=a.get("pifhands_model", model)))
    samples = []
    for img in data.get("images", []):
        known = img.get("pifhands_known_types")
        samples.append(Sample(
            image_id=int(img["id"]), file_name=img.get("file_name", ""),
            width=int(img.get("width", 0)), height=int(img.get("height", 0)), model=model,
            annotations=by_image.get(int(img["id"]), []),
            ignore_boxes=np.asarray(img.get("pifhands_ignore_boxes", np.zeros((0, 4))), dtype=np.float64),
            known_types=None if known is None else np.asarray(known, dtype=bool),
            source=img.get("pifhands_source", ""), extra=dict(img.get("pifhands_extra", {})),
            unlabelled_boxes=np.asarray(img.get("pifhands_unlabelled_boxes", np.zeros((0, 4))), dtype=np.float64)))
    return samples
