"""Configuration of the synthetic world: `SceneConfig` and the named presets.

Kept free of heavy imports (no OpenCV) so that the command line can list presets cheaply.
The public names are re-exported by `pifhands.synthetic` (and `pifhands.synthetic.scene`).

Hand size, everywhere in this module: the longer side (px) of the axis-aligned box around the
hand's 21 keypoints.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

#: bumped whenever the generator's output for a given config and seed changes on purpose
GENERATOR_VERSION = 2

BACKGROUND_KINDS = ("gradient", "noise", "stripes", "tiles")

#: on-disk layouts of `pifhands synth --layout` (see `pifhands.synthetic.layouts`)
LAYOUTS = ("coco", "mpii-nzl", "mpii", "panoptic")
#: share of the people with a labelled hand that the MPII+NZL-like layout leaves unannotated
DEFAULT_UNANNOTATED_SHARE = 0.4


def _pair(value: Any, name: str, lo: float = 0.0) -> None:
    if len(value) != 2 or not (lo <= value[0] <= value[1]):
        raise ValueError(f"SceneConfig.{name} must be a (min, max) pair with {lo} <= min <= max, got {value}")


def _share(value: float, name: str) -> None:
    if not (0.0 <= value <= 1.0):
        raise ValueError(f"SceneConfig.{name} must lie in [0, 1], got {value}")


@dataclass(frozen=True)
class SceneConfig:
    """Everything that shapes a synthetic scene; change fields with `dataclasses.replace`.

    Sizes and positions are in pixels. Ranges are (min, max) pairs, inclusive.

    - `people`: number of people per image, drawn uniformly from the range
      (fix it with e.g. `replace(PRESETS["bench"], people=(6, 6))`).
    - `upper_body_share`: probability that a person is framed upper-body only (sign-language
      style: large, hips and legs below the image border) instead of as a full body.
    - `hand_size_full`, `hand_size_upper`: range of a person's *nominal hand size* (longer side
      of the hand keypoint box; the person's two hands average to it) for full-body and
      upper-body people; drawn log-uniformly. The realised size of each hand spreads around
      the nominal one with its pose, and hands cut by the border are smaller still.
    - `crowd_exponent`, `crowd_reference`: with n people in an image, the upper-body range's
      maximum shrinks by `min(1, crowd_reference / n) ** crowd_exponent` (never below 1.25 x
      its minimum), so that crowds of big people do not bury each other.
    - `overlap_share`: probability that a person (other than the first placed) is put next to
      an already placed person so that their bodies overlap.
    - `hands_together_share`: probability that a person holds both hands together (two-handed
      signs, clapping, holding).
    - `hand_reach_share`: probability that a person reaches one hand to another person's hand.
    - `hands_in_front_share`: probability that a person's hands are drawn in front of every
      other person (reaching past them towards the camera).
    - `back_facing_share`: probability that a person shows the camera their back.
    - `background_kinds`: base textures to choose from (see `BACKGROUND_KINDS`);
      `background_shapes`: range of the number of random shapes drawn on top;
      `distractor_share`: probability of skin-coloured blobs and sticks (hard negatives).
    - `lighting`: strength range of a smooth multiplicative light field (0 = flat);
      `brightness`: global gain range; `tint`: per-channel colour gain range.
    - `blur_share`, `blur_sigma`: probability and sigma range of a Gaussian blur;
      `noise_sigma`: range of the sensor noise standard deviation (grey levels).
    - `jpeg_quality`: quality of the JPEG files written by `write_synthetic`.
    - `val_seed`, `train_seed`: base seeds of the two splits; image i of a split uses the
      seed `(base_seed, i)`.
    """

    width: int = 641
    height: int = 641
    people: tuple[int, int] = (1, 6)
    upper_body_share: float = 0.5
    hand_size_full: tuple[float, float] = (20.0, 56.0)
    hand_size_upper: tuple[float, float] = (32.0, 213.0)
    crowd_exponent: float = 0.5
    crowd_reference: int = 2
    overlap_share: float = 0.5
    hands_together_share: float = 0.3
    hand_reach_share: float = 0.3
    hands_in_front_share: float = 0.15
    back_facing_share: float = 0.1
    background_kinds: tuple[str, ...] = BACKGROUND_KINDS
    background_shapes: tuple[int, int] = (0, 20)
    distractor_share: float = 0.3
    lighting: tuple[float, float] = (0.0, 0.45)
    brightness: tuple[float, float] = (0.7, 1.2)
    tint: tuple[float, float] = (0.9, 1.1)
    blur_share: float = 0.3
    blur_sigma: tuple[float, float] = (0.5, 1.5)
    noise_sigma: tuple[float, float] = (1.0, 7.0)
    jpeg_quality: int = 92
    val_seed: int = 1001
    train_seed: int = 1

    def __post_init__(self) -> None:
        if self.width < 32 or self.height < 32:
            raise ValueError(f"SceneConfig: image must be at least 32 x 32 px, got {self.width} x {self.height}")
        _pair(self.people, "people")
        _pair(self.hand_size_full, "hand_size_full", lo=1.0)
        _pair(self.hand_size_upper, "hand_size_upper", lo=1.0)
        _pair(self.background_shapes, "background_shapes")
        for name in ("lighting", "brightness", "tint", "blur_sigma", "noise_sigma"):
            _pair(getattr(self, name), name)
        for name in ("upper_body_share", "overlap_share", "hands_together_share", "hand_reach_share",
                     "hands_in_front_share", "back_facing_share", "distractor_share", "blur_share"):
            _share(getattr(self, name), name)
        if self.crowd_exponent < 0 or self.crowd_reference < 1:
            raise ValueError("SceneConfig: crowd_exponent must be >= 0 and crowd_reference >= 1")
        if not self.background_kinds or any(k not in BACKGROUND_KINDS for k in self.background_kinds):
            raise ValueError(f"SceneConfig.background_kinds must be a non-empty subset of {BACKGROUND_KINDS}")
        if not (1 <= self.jpeg_quality <= 100):
            raise ValueError(f"SceneConfig.jpeg_quality must lie in [1, 100], got {self.jpeg_quality}")

    @property
    def hand_size(self) -> tuple[float, float]:
        """Overall (min, max) nominal hand size in px, both framings together."""
        return (min(self.hand_size_full[0], self.hand_size_upper[0]),
                max(self.hand_size_full[1], self.hand_size_upper[1]))

    def upper_size_range(self, n_people: int) -> tuple[float, float]:
        """The upper-body hand size range for an image with `n_people` people (crowd shrink applied)."""
        lo, hi = self.hand_size_upper
        factor = min(1.0, self.crowd_reference / max(1, n_people)) ** self.crowd_exponent
        return lo, max(min(hi, 1.25 * lo), hi * factor)

    def split_seed(self, split: str) -> int:
        """The base seed of a split ('train' or 'val')."""
        if split == "val":
            return self.val_seed
        if split == "train":
            return self.train_seed
        raise ValueError(f"split must be 'train' or 'val', got {split!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


#: the frozen benchmark world: the defaults above as of GENERATOR_VERSION 2, with its own seeds.
#: tests/test_synthetic.py asserts every value (change = new benchmark): when a default changes,
#: write the old value here.
BENCH = SceneConfig(val_seed=641, train_seed=642)

#: named worlds; `bench` is frozen, the others may evolve
PRESETS: dict[str, SceneConfig] = {
    "default": SceneConfig(),
    "bench": BENCH,
    # one signer per image, as in sign-language video
    "sign": SceneConfig(people=(1, 1), upper_body_share=1.0, hand_size_upper=(48.0, 213.0),
                        overlap_share=0.0, hand_reach_share=0.0, hands_together_share=0.4,
                        val_seed=2001, train_seed=2),
    # crowds of small full-body people
    "crowd": SceneConfig(people=(8, 20), upper_body_share=0.2, hand_size_full=(20.0, 48.0),
                         hand_size_upper=(32.0, 120.0), val_seed=3001, train_seed=3),
}


def get_preset(preset: str | SceneConfig) -> SceneConfig:
    """A preset by name (or a SceneConfig, returned as is)."""
    if isinstance(preset, SceneConfig):
        return preset
    try:
        return PRESETS[preset]
    except KeyError:
        raise ValueError(f"unknown synthetic preset {preset!r}: choose one of {', '.join(sorted(PRESETS))}") from None


def log_uniform(rng: Any, lo: float, hi: float) -> float:
    """A log-uniform draw from [lo, hi]."""
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi)))) if hi > lo else float(lo)
