"""`RingSizeConfig`: every knob of the ring-finger width measurement (docs/ring_size.md explains each)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

COMBINERS = ("thesis", "median")
EDGE_METHODS = ("interval", "clean")
EDGE_FITS = ("parallel", "midpoint")
SIZE_RULES = ("nearest", "up")


@dataclass(frozen=True)
class RingSizeConfig:
    """Parameters of one frame's measurement and of combining frames.

    Lengths marked "x bone" are multiples of the ring finger's proximal bone (its base joint
    `ring1` to `ring2`, the MCP to the PIP joint), measured in 3D on each frame, so the region
    of interest scales with the hand.

    - `centre_fraction`: the centre of the region of interest lies this far from the base joint
      towards the next one (the ring's place on the proximal phalanx), on the skin the depth map sees.
    - `inner_radius`, `outer_radius` (x bone): the two concentric spheres around the centre: the
      inner one's points are the seed and give the reference spacing; the region grows within the outer one.
    - `spacing_multiple`: a point joins the region when it lies closer than this times the
      reference spacing (the mean nearest-neighbour distance within the inner sphere) to a point of
      the region (the thesis: 5).
    - `silhouette`: after growing, add the pixels next to the region in the image that lie no deeper
      than the finger's axis (grazing pixels at the silhouette, one long step in depth away); off: the thesis's region.
    - `points_per_side` (L): the width is the mean distance between L edge points on each side
      across the width axis, one per image scanline, the L scanlines nearest the centre.
    - `edge_correction`: add to each side the expected gap between its outermost sample and the
      true edge (the extreme of L samples of an edge seen through pixels, missing pixels and holes
      falls short of it); off gives the thesis's raw mean of the edge points.
    - `edge_method` (with `edge_correction`): 'interval' (default): on each scanline the edge lies midway
      between the last finger pixel and the first pixel of the background's surface, the mixed pixels
      and holes between them unknown, searched up to `edge_reach_px` pixels out (`edges.py`); 'clean':
      clean edge points plus half a pixel, else the outermost points' spread (`width.side_edge`).
    - `edge_fit` (with the 'interval' edge): 'parallel' (default): both sides' edges at once as two
      parallel lines on the finger's axis plane, each passing between every scanline's last finger pixel
      and its first background pixel (the posterior mean, `edges.parallel_edges`), over the
      `fit_scanlines` located scanlines per side nearest the centre; 'midpoint': a line through each
      side's L located scanlines' midpoints on its own (the rule before).
    - `min_axis_ratio`: a region whose second spread (across the finger) is less than this times its
      third (in depth) fails as 'too-noisy': the visible half of a cylinder spreads about 2.6 times as
      much across as in depth, and the ratio falls to 1.2 where the depth noise is about 0.4 radii; the
      width direction (the second eigenvector) is then undetermined.
    - `clean_jump_mm`, `clean_continuity_mm`: a clean silhouette edge point (preferred by the edge
      correction) has a next pixel outwards at least `clean_jump_mm` behind it and the pixel after
      that within `clean_continuity_mm` of the next (a background surface, not a mixed pixel); a side
      with at least `min_clean_points` of them uses those alone (else all its edge points, see `width.side_edge`).
    - `min_inner_points`, `min_region_points`, `min_scanlines`: fewer means "too few points".
    - `max_width_ratio` (x bone), `max_aspect`, `max_gap`: leak checks: a width beyond this
      fraction of the bone, a region wider than `max_aspect` times its length, an empty stretch on a
      scanline near the centre wider than the growth step or `max_gap` spacings (whichever is larger),
      an empty band across the whole region or edge points bulging out by more than `max_gap`
      spacings mean the region leaked into a neighbouring finger.
    - `max_axis_angle_deg`: the region's long axis more than this off the bone (from the keypoints)
      means it grew into the palm or another finger: a leak.
    - `occlusion_margin_mm`: an edge point whose outward pixels read nearer than its depth minus this
      is an occluding edge (a nearer finger hides the true edge); more than half of a side: failed.
    - `min_view_angle_deg`: a finger whose proximal bone lies within this angle of the viewing ray is
      seen edge-on (end-on) and not measured.
    - `combine`: 'thesis' (the mode of the average of a Gaussian-kernel density and a fitted
      skew-normal density of the frames' widths) or 'median' (with a bootstrap interval).
    - `bootstrap`, `interval`, `seed`: resamples, coverage and seed of the bootstrap interval.
    - `size_rule`: table lookup of the finger's circumference, 'nearest' size or the next size 'up'.
    """

    centre_fraction: float = 0.6
    inner_radius: float = 0.2
    outer_radius: float = 0.35
    spacing_multiple: float = 5.0
    silhouette: bool = True
    points_per_side: int = 10
    edge_correction: bool = True
    edge_method: str = "interval"
    edge_reach_px: int = 6
    min_axis_ratio: float = 1.2
    edge_fit: str = "parallel"
    fit_scanlines: int = 20
    clean_jump_mm: float = 30.0
    clean_continuity_mm: float = 15.0
    min_clean_points: int = 3
    min_inner_points: int = 10
    min_region_points: int = 40
    min_scanlines: int = 4
    max_width_ratio: float = 0.8
    max_aspect: float = 1.3
    max_axis_angle_deg: float = 25.0
    max_gap: float = 6.0
    occlusion_margin_mm: float = 10.0
    min_view_angle_deg: float = 30.0
    centre_window: float = 0.1
    combine: str = "thesis"
    bootstrap: int = 2000
    interval: float = 0.95
    seed: int = 0
    size_rule: str = "nearest"

    def __post_init__(self) -> None:
        if not 0.0 <= self.centre_fraction <= 1.0:
            raise ValueError(f"RingSizeConfig.centre_fraction must lie in [0, 1], got {self.centre_fraction}")
        if not (0.0 < self.inner_radius < self.outer_radius and math.isfinite(self.outer_radius)):
            raise ValueError("RingSizeConfig: need 0 < inner_radius < outer_radius")
        for name in ("spacing_multiple", "max_width_ratio", "max_aspect", "max_gap", "centre_window", "clean_jump_mm",
                     "min_axis_ratio", "clean_continuity_mm", "occlusion_margin_mm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"RingSizeConfig.{name} must be > 0, got {v}")
        for name in ("points_per_side", "min_clean_points", "min_inner_points",
                     "min_region_points", "min_scanlines", "bootstrap",
                     "edge_reach_px", "fit_scanlines"):
            if getattr(self, name) < 1:
                raise ValueError(f"RingSizeConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.min_scanlines > self.points_per_side:
            raise ValueError("RingSizeConfig: min_scanlines cannot exceed points_per_side")
        if not 0.0 < self.max_axis_angle_deg <= 90.0:
            raise ValueError(f"RingSizeConfig.max_axis_angle_deg must lie in (0, 90], got {self.max_axis_angle_deg}")
        if not 0.0 <= self.min_view_angle_deg < 90.0:
            raise ValueError(f"RingSizeConfig.min_view_angle_deg must lie in [0, 90), got {self.min_view_angle_deg}")
        if not 0.0 < self.interval < 1.0:
            raise ValueError(f"RingSizeConfig.interval must lie in (0, 1), got {self.interval}")
        if self.edge_method not in EDGE_METHODS:
            raise ValueError(f"RingSizeConfig.edge_method must be one of {', '.join(EDGE_METHODS)}, "
                             f"got {self.edge_method!r}")
        if self.edge_fit not in EDGE_FITS:
            raise ValueError(f"RingSizeConfig.edge_fit must be one of {', '.join(EDGE_FITS)}, got {self.edge_fit!r}")
        if self.combine not in COMBINERS:
            raise ValueError(f"RingSizeConfig.combine must be one of {', '.join(COMBINERS)}, got {self.combine!r}")
        if self.size_rule not in SIZE_RULES:
            raise ValueError(f"RingSizeConfig.size_rule must be one of {', '.join(SIZE_RULES)}, got {self.size_rule!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
