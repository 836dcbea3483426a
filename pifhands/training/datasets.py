"""Torch Dataset wrapper: image + Sample -> augmented image tensor and encoded field targets.

Augmentation and target encoding run in DataLoader worker processes. Every item's randomness
comes from (seed, epoch, index), drawn by `EpochSampler`, so a run resumed mid-epoch sees
exactly the batches that an uninterrupted run would have seen.
"""
from __future__ import annotations

from typing import Iterator, Sequence, Union

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from pifhands.fields.encoder import encode_sample
from pifhands.fields.meta import FieldConfig
from pifhands.annotations.sample import Sample
from pifhands.training.augment import AugmentConfig, augment

ImageRef = Union[str, np.ndarray]


def load_rgb(ref: ImageRef) -> np.ndarray:
    """The RGB uint8 image of a record: the array itself, or the file read."""
    if isinstance(ref, np.ndarray):
        return ref
    from pifhands._util.image_io import read_image
    return read_image(ref)


class PoseDataset(Dataset):
    """Items are (image uint8 tensor (3, H, W), targets dict of float32 tensors, image_id)."""

    def __init__(self, records: Sequence[tuple[ImageRef, Sample]], augment_config: AugmentConfig,
                 field_config: FieldConfig = FieldConfig(), train: bool = True) -> None:
        self.records = list(records)
        self.augment_config = augment_config
        self.field_config = field_config
        self.train = train

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, key: int | tuple[int, int]) -> tuple[torch.Tensor, dict[str, torch.Tensor], int]:
        index, item_seed = key if isinstance(key, tuple) else (key, key)
        ref, sample = self.records[index]
        rng = np.random.default_rng(item_seed)
        image, aug = augment(load_rgb(ref), sample, self.augment_config, rng, train=self.train)
        h, w = image.shape[:2]
        targets = encode_sample(aug, w, h, self.field_config).to_dict()
        return (torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))),
                {k: torch.from_numpy(v) for k, v in targets.items()}, sample.image_id)


class EpochSampler(Sampler):
    """A seeded permutation per epoch; yields (index, item_seed); can start part-way into an epoch."""

    def __init__(self, n: int, seed: int, epoch: int, start: int = 0) -> None:
        self.n, self.seed, self.epoch, self.start = n, seed, epoch, start

    def order(self) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng([self.seed, self.epoch])
        perm = rng.permutation(self.n)
        seeds = rng.integers(0, 2**62, size=self.n)
        return perm, seeds

    def __iter__(self) -> Iterator[tuple[int, int]]:
        perm, seeds = self.order()
        for i in range(self.start, self.n):
            yield int(perm[i]), int(seeds[i])

    def __len__(self) -> int:
        return max(0, self.n - self.start)


def collate(batch: Sequence[tuple[torch.Tensor, dict[str, torch.Tensor], int]]
            ) -> tuple[torch.Tensor, dict[str, torch.Tensor], list[int]]:
    """Stack the items' images and targets into a batch; the image ids as a list."""
    images = torch.stack([b[0] for b in batch])
    targets = {k: torch.stack([b[1][k] for b in batch]) for k in batch[0][1]}
    return images, targets, [b[2] for b in batch]


def to_float(images: torch.Tensor) -> torch.Tensor:
    """uint8 (N, 3, H, W) -> float in 0..1."""
    return images.float().div_(255.0)
