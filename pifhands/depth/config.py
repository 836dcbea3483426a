"""`LiftConfig`: the knobs of depth lifting (docs/3d.md explains each)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

STATISTICS = ("median", "near")


@dataclass(frozen=True)
class LiftConfig:
    """How a keypoint's depth is read from a depth map and checked against its skeleton.

    - `window`: half-side of the square window read around a keypoint, as a multiple of the
      keypoint's scale (its OKS spread 2·sigma·sqrt(area) in px); clipped to
      [`min_window_px`, `max_window_px`].
    - `radius_cap`: with surface offsets in the model, the half-side is also kept within this
      fraction of the joint's radius as seen at the depth of a first, small-window read (a body
      joint's OKS spread is far wider than its limb); 0: no cap.
    - `statistic`: 'median' of the valid depths in the window, or 'near': the median of those
      within `near_band_mm` of the window's nearest decile (the surface in front, robust to
      background seen past a finger's edge).
    - `k`: nearest valid pixels averaged when a window holds no reading (seed 002's rule, k = 3).
    - `max_fill_px`: a fill whose nearest valid pixels lie farther than this is no reading at all.
    - `bone_tolerance`, `bone_margin_mm`: a bone is broken when its lifted 3D length exceeds
      its model length x (1 + tolerance) + margin; the joints that break most bones are rejected
      (in front of their neighbours: occluded) one at a time until none is broken; a connected
      group of joints whose bones (at least `min_scale_mm` of model length) add up to less than
      1 / (1 + tolerance) or more than 1 + tolerance times the model's is rejected as a whole.
    - `surface_jump_mm`: a joint with no bone to another joint with a reading (its neighbours missing
      in 2D or without depth) is judged by its own surface too: its reading is off the surface when
      it lies more than this + 2 x the joint's offset behind the front of its window (0: off).
    - `loose_fill_dropped`: a filled reading (no valid pixel in the window: the k nearest, up to
      `max_fill_px` away) of a joint with no bone to another joint with a reading is no reading at
      all (status no_depth): nothing checks it (on the benchmark, hands given only their tips and
      wrist: 8.5 mm mean error of the accepted depth-visible joints with it kept, 4.4 without).
    - `surface_correction`: add the keypoint model's `surface_offset_mm` to the measured depth
      (the camera sees the skin, in front of the joint); off: the raw surface depth.
    - `min_confidence`: keypoints whose 2D confidence is at most this have no 2D position.
    - `prior_front_mm`: with a prior shape (the learned lifter's), an accepted joint read more than
      this in front of where the prior, placed at the readings' median offset, puts it is occluded;
      `prior_min_joints`: accepted joints the placing needs; `prior_fill`: joints without an
      accepted reading take the placed prior's depth (else their neighbours').
    - `surface_fit`: replace the assumed radius by a sphere fitted around each measured joint on
      its own ray (`depth.surface_fit`): pixels within `fit_window` x the assumed radius (at most
      `fit_max_px`) and `fit_band` x the radius of the depth read; the radius's prior relative
      spread `fit_prior`; accepted with `fit_min_pixels` agreeing pixels, `fit_inlier_share` of
      the disk, a radius within `fit_radius_range` of the assumed one and residuals within
      `fit_noise_gate` x the local noise (+ 2 % of the radius).
    - `radius_scale`: joints without an accepted fit take their part's median fitted / assumed
      radius ratio (a person's limbs, a hand's fingers) times their assumed radius.
    """

    window: float = 0.5
    min_window_px: int = 1
    max_window_px: int = 15
    radius_cap: float = 0.7
    statistic: str = "median"
    near_band_mm: float = 15.0
    k: int = 3
    max_fill_px: float = 50.0
    bone_tolerance: float = 0.5
    bone_margin_mm: float = 15.0
    min_scale_mm: float = 60.0
    surface_jump_mm: float = 30.0
    loose_fill_dropped: bool = True
    surface_correction: bool = True
    min_confidence: float = 0.0
    prior_front_mm: float = 20.0
    prior_min_joints: int = 4
    prior_fill: bool = True
    surface_fit: bool = True
    fit_window: float = 0.75
    fit_band: float = 1.5
    fit_max_px: int = 25
    fit_prior: float = 0.25
    fit_min_pixels: int = 8
    fit_inlier_share: float = 0.6
    fit_noise_gate: float = 2.5
    fit_radius_range: tuple[float, float] = (0.6, 1.5)
    radius_scale: bool = True

    def __post_init__(self) -> None:
        if self.statistic not in STATISTICS:
            raise ValueError(f"LiftConfig.statistic must be one of {', '.join(STATISTICS)}, got {self.statistic!r}")
        if not (math.isfinite(self.window) and self.window >= 0):
            raise ValueError(f"LiftConfig.window must be >= 0, got {self.window}")
        if not (0 <= self.min_window_px <= self.max_window_px):
            raise ValueError("LiftConfig: need 0 <= min_window_px <= max_window_px")
        for name in ("k", "prior_min_joints"):
            if getattr(self, name) < 1:
                raise ValueError(f"LiftConfig.{name} must be >= 1, got {getattr(self, name)}")
        lo, hi = self.fit_radius_range
        if not (0 < lo <= 1 <= hi and math.isfinite(hi)):
            raise ValueError(f"LiftConfig.fit_radius_range must hold 0 < low <= 1 <= high, got {self.fit_radius_range}")
        object.__setattr__(self, "fit_radius_range", (float(lo), float(hi)))
        if not 0 <= self.fit_inlier_share <= 1:
            raise ValueError(f"LiftConfig.fit_inlier_share must lie in [0, 1], got {self.fit_inlier_share}")
        if self.fit_max_px < 1:
            raise ValueError(f"LiftConfig.fit_max_px must be >= 1, got {self.fit_max_px}")
        for name in ("fit_window", "fit_band", "fit_prior", "fit_min_pixels", "fit_noise_gate", "radius_cap",
                     "min_scale_mm", "surface_jump_mm", "near_band_mm", "max_fill_px",
                     "bone_tolerance", "bone_margin_mm", "prior_front_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"LiftConfig.{name} must be >= 0, got {v}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
