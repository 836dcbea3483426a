"""The zoom stage's settings as one frozen record (the zoom network's part of the recipe section
`hand_zoom`; the run's part, its budget, is `pifhands.training.recipe.ZoomSettings`)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping


#: settings that earlier versions stored and this one no longer has (read and dropped)
RETIRED = frozenset({"nms_oks"})


@dataclass(frozen=True)
class ZoomConfig:
    """Crop geometry, network width, augmentation, optimisation and how results are merged.

    Geometry: a hand's square box (from its joints) fills `box_fraction` of a `crop_size` crop;
    with `unshuffle` 2 the network sees the crop's 2x2 pixel blocks as 12 channels of a half-size
    image (all of its detail, at about the cost of a crop half the size). The network predicts a
    heatmap per joint at `heatmap_stride` crop pixels; with `decode` "peak" the joint is the
    heatmap's maximum cell refined by a Newton step on its log-probabilities ("soft": the
    heatmap's soft-argmax, which lies between the modes of a heatmap with several; the loss
    takes the soft-argmax either way). Its logits start as a Gaussian around the mean hand pose
    of the training crops (`prior_sigma` crop pixels), so that an untrained network already
    places the mean pose.
    """

    crop_size: int = 32
    unshuffle: int = 1               # 2: the crop's 2x2 pixel blocks become channels (64-px crop, 32-px cost)
    box_fraction: float = 0.7
    min_box_side: float = 8.0
    heatmap_stride: int = 2
    widths: tuple[int, int, int] = (32, 64, 128)
    prior_sigma: float = 3.0
    head_gain: float = 10.0          # logits = gain x head output: Adam steps sharpen heatmaps faster
    decode: str = "peak"             # a joint is its heatmap's refined maximum (peak) or its expectation (soft)
    # training
    bank_context: float = 1.6        # training crops are cut once with this much more context
    min_labelled: int = 6            # a hand needs this many labelled joints to be a training crop
    rotate_degrees: float = 30.0
    scale_range: tuple[float, float] = (0.8, 1.25)
    shift: float = 0.12              # box centre jitter, in box sides
    flip_probability: float = 0.5
    jitter: float = 0.2              # brightness / contrast strength
    batch_size: int = 32
    lr: float = 0.002
    weight_decay: float = 1e-4
    warmup_steps: int = 30
    min_lr_ratio: float = 0.05
    occluded_weight: float = 0.5     # loss weight of labelled but occluded joints
    heatmap_weight: float = 1.0      # cross-entropy of each heatmap against a Gaussian at its joint
    target_sigma: float = 1.0        # that Gaussian's sigma in crop pixels
    variance_weight: float = 0.0     # pulls each heatmap's spread towards one cell
    visibility_weight: float = 0.2
    # prediction
    flip_test: bool = True           # average each crop's heatmaps with its mirror image's
    passes: int = 2                  # crops per hand, each boxed by the previous pass's joints
    min_scene_joints: int = 3        # scene joints (confidence > 0) needed for a box from joints
    score: str = "product"           # instance score after zoom: scene | zoom | product
    nms_iou: float = 0.5             # a zoomed hand whose box overlaps a stronger one's more is a duplicate

    def __post_init__(self) -> None:
        if self.crop_size % self.heatmap_stride or self.crop_size < 16:
            raise ValueError(f"hand_zoom.crop_size {self.crop_size} must be >= 16 and a multiple of "
                             f"heatmap_stride {self.heatmap_stride}")
        if self.unshuffle not in (1, 2):
            raise ValueError("hand_zoom.unshuffle must be 1 or 2")
        if self.heatmap_stride % self.unshuffle or self.heatmap_stride // self.unshuffle not in (1, 2, 4):
            raise ValueError(f"hand_zoom.heatmap_stride must be 1, 2 or 4 times unshuffle ({self.unshuffle})")
        if not 0.2 <= self.box_fraction <= 1.0:
            raise ValueError("hand_zoom.box_fraction must lie in 0.2..1")
        if self.score not in ("scene", "zoom", "product"):
            raise ValueError("hand_zoom.score must be scene, zoom or product")
        if self.decode not in ("peak", "soft"):
            raise ValueError("hand_zoom.decode must be peak or soft")
        if self.passes < 1:
            raise ValueError("hand_zoom.passes must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> "ZoomConfig":
        data = dict(data or {})
        known = {f.name for f in fields(cls)}
        for old in RETIRED & set(data):  # settings of older versions, stored in their checkpoints
            data.pop(old)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown hand_zoom settings {unknown}; known: {sorted(known)}")
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in known}
        return cls(**kw)
