"""Training crops for the zoom network, cut once from (image, Sample) records.

Every hand with at least `min_labelled` labelled joints becomes one crop with extra context
(`bank_context`), so that rotation, rescaling and box jitter can be drawn later on whole
batches without reading images again. Hands that a masking strategy leaves unlabelled or
ignores are never crops: the strategy decides the positives, as for the scene network.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np

from pifhands.annotations.sample import Sample
from pifhands.handzoom import crops
from pifhands.handzoom.config import ZoomConfig
from pifhands.skeletons import get_model


@dataclass
class CropBank:
    """`images` (N, B, B, 3) uint8 and `joints` (N, 21, 3): x, y in bank pixels and visibility;
    `sizes`: how a hand's box side relates to what a scene network predicts (`size_ratios`)."""

    images: np.ndarray
    joints: np.ndarray
    bank_size: int
    sizes: dict[str, float] | None = None

    def __len__(self) -> int:
        return len(self.images)

    def mean_pose(self, crop_size: int) -> np.ndarray:
        """Mean position of each joint (labelled crops only) in the centred `crop_size` crop."""
        offset = (self.bank_size - crop_size) / 2
        xy = self.joints[:, :, :2] - offset
        w = (self.joints[:, :, 2] > 0).astype(np.float64)
        return (xy * w[..., None]).sum(0) / np.maximum(w.sum(0), 1)[:, None]


def bank_size(config: ZoomConfig) -> int:
    return int(round(config.crop_size * config.bank_context / 2)) * 2


def hand_crops_of_sample(image: np.ndarray, sample: Sample, config: ZoomConfig) -> tuple[np.ndarray, np.ndarray]:
    """Bank crops (n, B, B, 3) and joints (n, 21, 3) of the labelled hands of one sample."""
    model = get_model(sample.model) if isinstance(sample.model, str) else sample.model
    groups = model.hands()
    size = bank_size(config)
    squares, joints = [], []
    for ann in sample.annotations:
        if ann.iscrowd:
            continue
        for g in groups:
            kp = ann.keypoints[g.index]
            labelled = (kp[:, 2] > 0) & ann.known[g.index] & np.isfinite(kp[:, :2]).all(axis=1)
            if labelled.sum() < config.min_labelled:
                continue
            sq = crops.joint_square(kp[:, :2], labelled, config.min_box_side)
            if sq is None:
                continue
            squares.append(sq)
            j = kp.copy()
            j[~labelled] = 0.0
            joints.append(j)
    if not squares:
        return np.zeros((0, size, size, 3), np.uint8), np.zeros((0, 21, 3))
    m = crops.crop_matrices(np.array(squares), size, config.box_fraction * config.crop_size / size)
    xy = crops.apply(m, np.array(joints)[:, :, :2])
    out = np.array(joints)
    out[:, :, :2] = np.where(out[:, :, 2:] > 0, xy, 0.0)
    return crops.cut(image, m, size), out


def size_ratios(samples: Iterable[Sample], min_joints: int = 15) -> dict[str, float]:
    """Medians over well-labelled hands (at least `min_joints` joints) of the training records:
    `side_per_scale`, the hand's joint-box side over its instance's scale (the square root of the
    instance's area, which the scene network's CIF scales estimate), and `side_per_forearm`, that
    side over the wrist-elbow distance (models with an elbow). The zoom stage sizes its boxes
    with them when a scene instance has found too few of a hand's joints to span it."""
    per_scale, per_forearm = [], []
    for sample in samples:
        model = get_model(sample.model) if isinstance(sample.model, str) else sample.model
        groups = model.hands()
        for ann in sample.annotations:
            if ann.iscrowd:
                continue
            for g in groups:
                kp = ann.keypoints[g.index]
                labelled = (kp[:, 2] > 0) & ann.known[g.index]
                if labelled.sum() < min_joints:
                    continue
                side = crops.joint_square(kp[:, :2], labelled, 1.0)[2]
                scale = ann.scale()
                if scale > 0:
                    per_scale.append(side / scale)
                if g.elbow is not None and labelled[0] and ann.keypoints[g.elbow, 2] > 0:
                    forearm = float(np.linalg.norm(kp[0, :2] - ann.keypoints[g.elbow, :2]))
                    if forearm > 0:
                        per_forearm.append(side / forearm)
    out = {}
    if per_scale:
        out["side_per_scale"] = round(float(np.median(per_scale)), 4)
    if per_forearm:
        out["side_per_forearm"] = round(float(np.median(per_forearm)), 4)
    return out


def build_bank(records: Sequence[tuple[Any, Sample]], config: ZoomConfig,
               progress: Any = None) -> CropBank:
    """The crop bank of all labelled hands of the records (`progress`: a tqdm-like wrapper)."""
    from pifhands._util.image_io import read_image

    images, joints = [], []
    items: Iterable = records if progress is None else progress(records)
    for ref, sample in items:
        image = ref if isinstance(ref, np.ndarray) else read_image(ref)
        im, jt = hand_crops_of_sample(image, sample, config)
        if len(im):
            images.append(im)
            joints.append(jt)
    size = bank_size(config)
    if not images:
        raise ValueError("no hand with enough labelled joints in the training records: the zoom network "
                         f"needs hands with at least {config.min_labelled} labelled joints")
    return CropBank(np.concatenate(images), np.concatenate(joints), size, size_ratios(s for _, s in records))
