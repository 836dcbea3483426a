"""One frame's ring-finger width from a depth map (thesis section 4.5), with the reason when it fails.

Steps (`measure_width`):

1. the ring finger's proximal bone: its base joint (`ring1`, the MCP knuckle) and next joint
   (`ring2`, the PIP) in 2D and 3D; a bone within `min_view_angle_deg` of the viewing ray is
   edge-on (the camera looks along the finger) and is not measured;
2. the centre of the region of interest: the pixel `centre_fraction` of the way from the base to
   the next joint (the ring's place, between the palm and the PIP joint), at the depth the map
   reads there (the median of a small window): a point on the finger's skin;
3. two concentric spheres around it, of `inner_radius` and `outer_radius` x the bone length; the
   frame's depth is back-projected within the outer one (`cloud.depth_to_cloud`);
4. the reference spacing: the mean nearest-neighbour distance of the points in the inner sphere;
5. region growing: the inner points, then every point of the outer sphere joined to them through a
   chain of points closer than `spacing_multiple` x the spacing (a k-d tree's pairs and the connected
   components of that graph, no loop over points); with `silhouette`, the pixels next to the region
   in the image no deeper than the finger's axis join it too (at the silhouette the surface turns
   away and one pixel across is a long step in depth, longer than the growth step on a wide, near finger);
6. the region's principal axes: the largest spread is the finger's length, the second its width;
7. the width: image scanlines (rows, or columns when the finger lies across the image) cross the
   finger; each gives one edge point per side (its outermost point along the width axis), and each
   side takes the `points_per_side` edge points nearest the centre's cross-section (inside the
   outer sphere); each side is a straight line along the length (fitted); the
   thesis's width is the distance between the two sides' mean edge points. With `edge_correction`
   and `edge_method` 'interval' (the default, `interval_width`, `edges.py`): per scanline the
   silhouette edge midway between its last finger pixel and its first background pixel (mixed pixels
   and holes between them unknown), on the rays' crossing of the finger's axis plane; with `edge_fit`
   'parallel' (default) both sides at once, two parallel lines passing between every scanline's last
   finger pixel and first background pixel (`edges.parallel_edges`, over the `fit_scanlines` located
   scanlines per side nearest the centre), the width between them; with 'midpoint' each side's L
   located scanlines nearest the centre, a line through their midpoints. With 'clean' (`side_edge`): each side takes its
   L clean silhouette edge points nearest the centre (the next pixel outwards is a background surface that continues
   beyond, `clean_edges`: not a mixed or flying pixel or a hole, which hide where the edge lies; with fewer than
   `min_clean_points` of them, all its edge points, those more than a pixel step inside the outermost left out), the
   edge points are slid along their rays to the plane of
   the finger's axis (half the width behind the centre: the silhouette is where pixel rays stop
   meeting the finger, and rays fan out with depth), and half a pixel step is added per side (the
   last ray that meets the finger passes on average half a step inside its edge).

Failures (`FrameWidth.reason`): too few points (inner sphere, region or scanlines), leaks into a
neighbouring finger or the palm (the region's long axis off the bone, a scanline near the centre crossing an empty
stretch wider than the growth step, a width beyond `max_width_ratio` x the bone, a region wider than long, an empty band
across it, edge points bulging outwards), an edge occluded by something nearer (the pixels just beyond it read
nearer), edge-on views, no depth at the ring's place, depth noise that leaves the region's width
direction undetermined (its spread across the finger within `min_axis_ratio` of its spread in depth).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pifhands.depth.camera import Intrinsics, back_project, project
from pifhands.ringsize.cloud import depth_to_cloud
from pifhands.ringsize.config import RingSizeConfig
from pifhands.ringsize.edges import (finger_tolerance, interval_edges, outward_samples, parallel_edges, plane_offsets,
                                    surface_noise)

#: failure kinds, the first word of every `FrameWidth.reason`
FAILURES = ("no-finger", "edge-on", "no-depth", "too-few-points", "too-noisy", "leak", "occluded")


@dataclass
class FrameWidth:
    """One frame's measurement: `width_mm` when `ok`, else `reason` (its first word in `FAILURES`).

    `raw_width_mm` is the width without the edge correction (the thesis's mean of the edge points);
    `steps` holds the arrays the per-step figure draws (cloud, masks, axes, edge points)."""

    ok: bool
    reason: str = ""
    width_mm: float = float("nan")
    raw_width_mm: float = float("nan")
    bone_mm: float = float("nan")
    spacing_mm: float = float("nan")
    pixel_step_mm: float = float("nan")
    view_angle_deg: float = float("nan")
    region_points: int = 0
    scanlines: int = 0
    steps: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def kind(self) -> str:
        return "ok" if self.ok else self.reason.split(":")[0]

    def to_dict(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            return None if not np.isfinite(v) else round(float(v), 4)
        return {"status": "ok" if self.ok else "failed", "reason": self.reason or None,
                "width_mm": num(self.width_mm), "raw_width_mm": num(self.raw_width_mm),
                "bone_mm": num(self.bone_mm), "spacing_mm": num(self.spacing_mm),
                "pixel_step_mm": num(self.pixel_step_mm),
                "view_angle_deg": num(self.view_angle_deg), "region_points": self.region_points,
                "scanlines": self.scanlines}


def _fail(kind: str, detail: str, **values: Any) -> FrameWidth:
    return FrameWidth(ok=False, reason=f"{kind}: {detail}", **values)


def surface_centre(depth_mm: np.ndarray, intr: Intrinsics, uv: np.ndarray, radius_px: float) -> np.ndarray | None:
    """The skin point at pixel `uv`: the median valid depth within `radius_px`, back-projected (None: no depth)."""
    h, w = depth_mm.shape
    r = max(int(np.ceil(radius_px)), 1)
    x, y = int(round(uv[0])), int(round(uv[1]))
    if not (0 <= x < w and 0 <= y < h):
        return None
    win = depth_mm[max(y - r, 0):y + r + 1, max(x - r, 0):x + r + 1]
    z = win[np.isfinite(win) & (win > 0)]
    if len(z) == 0:
        return None
    return back_project(np.asarray(uv, np.float64)[None], np.array([np.median(z)]), intr)[0]


def grow_region(points: np.ndarray, seed: np.ndarray, threshold: float) -> np.ndarray:
    """Mask of the points joined to any `seed` point through steps shorter than `threshold` (seeds included)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    pairs = cKDTree(points).query_pairs(threshold, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    return np.isin(labels, np.unique(labels[seed])) | seed


def silhouette_points(pixels: np.ndarray, z: np.ndarray, region: np.ndarray, max_z: float) -> np.ndarray:
    """Points next to the region in the image (4-neighbours of a region pixel), not in it, and no farther
    than `max_z`: the grazing pixels at a finger's silhouette, whose 3D step from their inner neighbour
    (one pixel across, but steeply deeper) exceeds the growth step."""
    lo = pixels.min(axis=0) - 1
    grid = np.zeros(tuple(pixels.max(axis=0) - lo + 2)[::-1], bool)
    q = pixels - lo
    grid[q[region, 1], q[region, 0]] = True
    near = (grid[q[:, 1] - 1, q[:, 0]] | grid[q[:, 1] + 1, q[:, 0]]
            | grid[q[:, 1], q[:, 0] - 1] | grid[q[:, 1], q[:, 0] + 1])
    return near & ~region & (z <= max_z)


def onto_plane(points: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Each point slid along its camera ray (through the camera centre) onto the plane through `origin`
    with `normal`."""
    t = float(origin @ normal) / (points @ normal)
    return points * t[:, None]


def principal_axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean (3,), axes (3, 3) as rows by decreasing spread, and their standard deviations (3,)."""
    mean = points.mean(axis=0)
    values, vectors = np.linalg.eigh(np.cov((points - mean).T))
    order = np.argsort(values)[::-1]
    return mean, vectors[:, order].T, np.sqrt(np.maximum(values[order], 0.0))


def scanline_edges(scan: np.ndarray, w: np.ndarray, l_coord: np.ndarray, min_count: int = 3
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per scanline id (vectorised): its mean l, the index of its lowest and highest w, and the widest
    empty stretch between its points along w; scanlines with fewer than `min_count` points are left out.
    Returns (l_mean, i_min, i_max, max_gap, counts)."""
    order = np.lexsort((w, scan))
    ids, starts, counts = np.unique(scan[order], return_index=True, return_counts=True)
    inverse = np.repeat(np.arange(len(ids)), counts)
    l_mean = np.bincount(inverse, weights=l_coord[order], minlength=len(ids)) / counts
    i_min, i_max = order[starts], order[starts + counts - 1]
    steps = np.diff(w[order], prepend=w[order][0])
    steps[starts] = 0.0  # no step across two scanlines
    max_gap = np.maximum.reduceat(steps, starts)
    keep = counts >= min_count
    return l_mean[keep], i_min[keep], i_max[keep], max_gap[keep], counts[keep]


def occluded_edges(depth_mm: np.ndarray, pixels: np.ndarray, outward: np.ndarray, z: np.ndarray,
                   margin_mm: float, reach: int = 2) -> np.ndarray:
    """Per edge point: does a pixel just beyond it (1..`reach` px along `outward`, (N, 2) unit steps)
    read nearer than its own depth minus `margin_mm` (the edge is where something in front begins)?"""
    d = outward_samples(depth_mm, pixels, outward, reach)
    return (np.nan_to_num(d, nan=np.inf) < (z - margin_mm)[:, None]).any(axis=1)


def clean_edges(depth_mm: np.ndarray, pixels: np.ndarray, outward: np.ndarray, z: np.ndarray,
                jump_mm: float, continuity_mm: float) -> np.ndarray:
    """Per edge point: is it a clean silhouette edge: the next pixel outwards reads at least `jump_mm`
    behind it, and the one after reads within `continuity_mm` of that (a background surface begins
    there, not a mixed or flying pixel, nor a hole, that hides where the edge lies)?"""
    d1, d2 = outward_samples(depth_mm, pixels, outward, 2).T
    with np.errstate(invalid="ignore"):
        return np.isfinite(d1) & np.isfinite(d2) & (d1 > z + jump_mm) & (np.abs(d2 - d1) < continuity_mm)


def scanline_step(scan: np.ndarray, w: np.ndarray, chosen: np.ndarray) -> float:
    """The median step along w between neighbouring points of the `chosen` scanlines (one pixel across,
    seen along the width axis)."""
    sel = np.isin(scan, chosen)
    order = np.lexsort((w[sel], scan[sel]))
    ws, ss = w[sel][order], scan[sel][order]
    steps = np.diff(ws)[ss[1:] == ss[:-1]]
    steps = steps[steps > 0]
    return float(np.median(steps)) if len(steps) else float("nan")


def side_edge(values: np.ndarray, l_coord: np.ndarray, spacing: float, step: float, mode: str = "raw"
              ) -> tuple[float, np.ndarray, float]:
    """One side's edge at l = 0 from its edge points (outwards positive, one per scanline).

    A line is fitted along l to the points within 2 spacings of the median residual (holes inside,
    bulges outside left out); 'raw': its value at l = 0, the thesis's mean of the edge points.
    'clean' (clean silhouette edge points): plus half a pixel `step`, since the last ray that meets
    the finger passes on average half a step inside its edge (the edge falls anywhere between two
    pixels). 'top' (edge points that may have lost their edge pixel): the points within one step of
    the outermost are the edge's own pixels, the outermost lies on average (step - their spread) / 2
    inside the edge.
    Returns (edge, kept mask, bulge: how far the outermost point lies beyond the kept ones)."""
    keep = np.ones(len(values), bool)
    for _ in range(2):
        slope, intercept = np.polyfit(l_coord[keep], values[keep], 1)
        resid = values - (intercept + slope * l_coord)
        centre = np.median(resid[keep])
        new = np.abs(resid - centre) <= 2.0 * spacing
        if new.sum() < 3:
            break
        keep = new
    slope, intercept = np.polyfit(l_coord[keep], values[keep], 1)
    resid = values - (intercept + slope * l_coord)
    top = float(resid[keep].max())
    bulge = float(resid.max()) - top
    if mode == "raw" or not np.isfinite(step):
        return float(intercept), keep, bulge
    if mode == "clean":
        return float(intercept + 0.5 * step), keep, bulge
    own = keep & (resid > top - step)
    spread = top - float(resid[own].min())
    return float(intercept + top + 0.5 * (step - spread)), keep, bulge


def facing_camera(normal: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The plane normal `normal` turned to point from `centre` (camera frame) towards the camera."""
    return normal if normal @ centre < 0 else -normal


def interval_width(depth_mm: np.ndarray, intr: Intrinsics, pix: np.ndarray, pts: np.ndarray, scan: np.ndarray,
                   l_coord: np.ndarray, i_max: np.ndarray, i_min: np.ndarray, along: int, centre: np.ndarray,
                   axes: np.ndarray, half_width: float, spacing: float, config: RingSizeConfig
                   ) -> tuple[tuple[float, np.ndarray, float, np.ndarray], ...] | None:
    """Both sides' edges at the centre's cross-section by the 'interval' edge (`edges.interval_edges`):
    per scanline the edge between its last finger pixel and its first background pixel, on the rays'
    crossing of the plane through the finger's axis facing the camera (the axis lies r / sin(theta)
    behind the centre's skin point along its ray, theta the angle between ray and finger; r half the
    width, placed again once with the width found); with `edge_fit` 'midpoint' a line along the finger
    through each side's L located edges nearest the centre, with 'parallel' two parallel lines through
    both sides' `fit_scanlines` located intervals (`edges.parallel_edges`; its side offsets perpendicular
    to the lines, so their sum is the width across the finger even where the region's axis is off).
    Per side (edge, kept mask, bulge, region indices of its edge pixels); None: too few located edges."""
    e_l, e_w = axes[0], axes[1]
    normal = facing_camera(axes[2], centre)
    noise = surface_noise(pix, pts[:, 2])
    step = scanline_step(scan, pts @ e_w, scan[np.union1d(i_max, i_min)])
    tol = finger_tolerance(noise if np.isfinite(noise) else 0.0, half_width, step if np.isfinite(step) else 1.0)
    sides = []
    n_fit = config.fit_scanlines if config.edge_fit == "parallel" else config.points_per_side
    # the L scanlines nearest the centre's cross-section among those where the region reaches the finger's
    # edge: no finger pixel beyond its edge point (there the outer sphere cut the region, or the growth left
    # grazing pixels out; beyond the sphere the finger may meet the palm); choosing by each edge point's
    # distance from the centre instead would favour the edge points that lost their last pixel
    for ends, sign in ((i_max, 1), (i_min, -1)):
        outward = np.zeros((len(ends), 2), np.int64)
        outward[:, along] = sign * np.sign(pix[i_max, along] - pix[i_min, along])
        offset, ok, beyond, _ = interval_edges(depth_mm, pix[ends], outward, pts[ends, 2], *tol,
                                               config.clean_continuity_mm,
                                               config.occlusion_margin_mm, config.edge_reach_px)
        ok &= beyond == 0
        good = np.flatnonzero(ok)[np.argsort(np.abs(l_coord[ends[ok]]))][:n_fit]
        if len(good) < config.min_scanlines:
            return None
        sides.append((ends[good], outward[good], offset[good], sign))
    ray = centre / np.linalg.norm(centre)
    sin_theta = max(float(np.linalg.norm(np.cross(ray, e_l))), 0.5)
    for _ in range(2):
        origin = centre + half_width / sin_theta * ray
        out = []
        ends = []
        for idx, outward, offset, sign in sides:
            rel = plane_offsets(pix[idx], outward, offset, intr, origin, normal) - centre
            edge, keep, bulge = side_edge(sign * (rel @ e_w), rel @ e_l, spacing, np.nan)
            out.append((edge, keep, bulge, idx))
            if config.edge_fit == "parallel":
                inner = plane_offsets(pix[idx], outward, np.zeros(len(idx)), intr, origin, normal) - centre
                outer = plane_offsets(pix[idx], outward, 2.0 * offset, intr, origin, normal) - centre
                ends.append((sign * (inner @ e_l), sign * (inner @ e_w), sign * (outer @ e_l), sign * (outer @ e_w)))
        if config.edge_fit == "parallel":
            # both edges as two parallel lines through the scanlines' intervals (edges.parallel_edges)
            l_in, w_in, l_out, w_out = (np.concatenate([e[j] for e in ends]) for j in range(4))
            side_id = np.repeat([0, 1], [len(ends[0][0]), len(ends[1][0])])
            step = float(np.median(np.hypot(l_out - l_in, w_out - w_in) / np.maximum(
                2.0 * np.concatenate([sides[0][2], sides[1][2]]), 1e-9)))
            _, _, c_hi, c_lo = parallel_edges(l_in, w_in, l_out, w_out, side_id, step)
            out = [(c_hi,) + out[0][1:], (c_lo,) + out[1][1:]]
        half_width = 0.5 * (out[0][0] + out[1][0])
    return tuple(out)


def measure_width(depth_mm: np.ndarray, intr: Intrinsics, base_uv: np.ndarray, next_uv: np.ndarray,
                  base_xyz: np.ndarray, next_xyz: np.ndarray, config: RingSizeConfig = RingSizeConfig(),
                  keep_steps: bool = False) -> FrameWidth:
    """The ring finger's width in one frame (module doc); `base`/`next` are the ring finger's first two
    joints (MCP, PIP) in pixels and in camera-frame mm; `keep_steps` keeps the arrays for drawing."""
    base_uv, next_uv = np.asarray(base_uv, np.float64)[:2], np.asarray(next_uv, np.float64)[:2]
    base_xyz, next_xyz = np.asarray(base_xyz, np.float64), np.asarray(next_xyz, np.float64)
    if not (np.isfinite(base_uv).all() and np.isfinite(next_uv).all() and np.isfinite(base_xyz).all()
            and np.isfinite(next_xyz).all()):
        return _fail("no-finger", "the ring finger's base or middle joint has no position")
    bone_vec = next_xyz - base_xyz
    bone = float(np.linalg.norm(bone_vec))
    if bone < 5.0:
        return _fail("no-finger", f"the ring finger's proximal bone is {bone:.1f} mm long", bone_mm=bone)
    axis = bone_vec / bone
    middle = base_xyz + config.centre_fraction * bone_vec
    ray = middle / max(float(np.linalg.norm(middle)), 1e-9)
    view = float(np.degrees(np.arccos(min(abs(float(axis @ ray)), 1.0))))
    if view < config.min_view_angle_deg:
        return _fail("edge-on", f"the finger lies {view:.0f} deg from the viewing ray "
                                f"(< {config.min_view_angle_deg:g})",
                     bone_mm=bone, view_angle_deg=view)
    centre_uv = base_uv + config.centre_fraction * (next_uv - base_uv)
    bone_px = float(np.linalg.norm(next_uv - base_uv))
    centre = surface_centre(depth_mm, intr, centre_uv, max(2.0, config.centre_window * bone_px))
    values = dict(bone_mm=bone, view_angle_deg=view)
    if centre is None:
        return _fail("no-depth", "no depth reading at the ring's place", **values)
    t = np.clip((centre - base_xyz) @ axis, 0.0, bone)
    off_axis = float(np.linalg.norm(centre - (base_xyz + t * axis)))
    if off_axis > config.outer_radius * bone:
        return _fail("no-depth", f"the depth at the ring's place lies {off_axis:.0f} mm from the finger "
                     "(something in front of it, or the keypoints are off)", **values)
    r_in, r_out = config.inner_radius * bone, config.outer_radius * bone
    r_px = r_out * max(intr.fx, intr.fy) / max(float(centre[2]) - r_out, 1.0) + 2.0
    cu, cv = project(centre[None], intr)[0]
    cloud = depth_to_cloud(depth_mm, intr, (int(cu - r_px), int(cv - r_px), int(cu + r_px) + 1, int(cv + r_px) + 1))
    dist = np.linalg.norm(cloud.points - centre, axis=1)
    outer = cloud.subset(dist <= r_out)
    inner = dist[dist <= r_out] <= r_in
    steps: dict[str, Any] = {"centre": centre, "centre_uv": centre_uv, "r_inner": r_in, "r_outer": r_out,
                             "outer": outer, "inner": inner} if keep_steps else {}
    if inner.sum() < config.min_inner_points:
        return _fail("too-few-points", f"{int(inner.sum())} points in the inner sphere (< {config.min_inner_points})",
                     steps=steps, **values)
    from scipy.spatial import cKDTree
    nn, _ = cKDTree(outer.points[inner]).query(outer.points[inner], k=2)
    spacing = float(nn[:, 1].mean())
    values["spacing_mm"] = spacing
    region = grow_region(outer.points, inner, config.spacing_multiple * spacing)
    if config.silhouette:
        # the finger's silhouette lies at about the depth of its axis: no farther than the centre plus its radius
        radius = 0.5 * float(np.ptp(outer.points[region] @ np.cross(axis, ray / np.linalg.norm(ray))))
        region |= silhouette_points(outer.pixels, outer.points[:, 2], region, float(centre[2]) + 1.2 * radius)
    steps["region"] = region
    n_region = int(region.sum())
    values["region_points"] = n_region
    if n_region < config.min_region_points:
        return _fail("too-few-points", f"{n_region} points in the grown region (< {config.min_region_points})",
                     steps=steps, **values)
    pts = outer.points[region]
    mean, axes, spread = principal_axes(pts)
    e_l, e_w = axes[0], axes[1]
    rel = pts - centre
    l_coord, w = rel @ e_l, rel @ e_w
    steps.update(mean=mean, axes=axes, spread=spread)
    off = float(np.degrees(np.arccos(min(abs(float(e_l @ axis)), 1.0))))
    if off > config.max_axis_angle_deg:
        return _fail("leak", f"the region's long axis lies {off:.0f} deg off the finger's bone (grown into the palm "
                     "or a neighbouring finger)", steps=steps, **values)
    extent_l, extent_w = float(np.ptp(l_coord)), float(np.ptp(w))
    if extent_w > config.max_aspect * extent_l:
        return _fail("leak", f"the region is {extent_w:.0f} mm wide for {extent_l:.0f} mm of length "
                     "(grown into a neighbouring finger?)", steps=steps, **values)
    ws = np.sort(w)
    gap = float(np.diff(ws).max()) if len(ws) > 1 else 0.0
    if gap > config.max_gap * spacing:
        return _fail("leak", f"an empty band {gap:.1f} mm wide across the region (two objects side by side)",
                     steps=steps, **values)
    if spread[1] < config.min_axis_ratio * spread[2]:
        return _fail("too-noisy", f"the region's spread across the finger ({spread[1]:.1f} mm) is within "
                     f"{config.min_axis_ratio:g} x its spread in depth ({spread[2]:.1f} mm): depth noise as large as "
                     "about 0.4 finger radii leaves the width direction undetermined", steps=steps, **values)
    du, dv = np.abs(next_uv - base_uv)
    pix = outer.pixels[region]
    scan = pix[:, 1] if dv >= du else pix[:, 0]  # rows cross a finger that runs up or down the image
    l_mean, i_min, i_max, scan_gap, _ = scanline_edges(scan, w, l_coord)
    # each side's L edge points: the scanlines whose edge point on that side lies nearest the centre's
    # cross-section, inside the outer sphere (an oblique scanline's edges lie far along the finger)
    dist_region = np.linalg.norm(rel, axis=1)
    inside = lambda i: dist_region[i] <= r_out - 2.0 * spacing  # noqa: E731
    pick_hi = np.flatnonzero(inside(i_max))[np.argsort(np.abs(l_coord[i_max][inside(i_max)]))][:config.points_per_side]
    pick_lo = np.flatnonzero(inside(i_min))[np.argsort(np.abs(l_coord[i_min][inside(i_min)]))][:config.points_per_side]
    values["scanlines"] = int(min(len(pick_hi), len(pick_lo)))
    if min(len(pick_hi), len(pick_lo)) < config.min_scanlines and len(l_mean) >= config.min_scanlines:
        return _fail("leak", f"only {values['scanlines']} of {len(l_mean)} scanlines end inside the outer sphere: "
                     "the region runs across the finger to its border (into a neighbouring finger)",
                     steps=steps, **values)
    if min(len(pick_hi), len(pick_lo)) < config.min_scanlines:
        return _fail("too-few-points", f"{values['scanlines']} scanlines reach the finger's edge inside the region "
                     f"(< {config.min_scanlines})", steps=steps, **values)
    chosen = np.union1d(pick_hi, pick_lo)
    widest = float(scan_gap[chosen].max())
    if widest > max(config.spacing_multiple, config.max_gap) * spacing:
        return _fail("leak", f"a scanline crosses an empty stretch of {widest:.1f} mm inside the region "
                     "(it reaches a neighbouring finger)", steps=steps, **values)
    along = 0 if dv >= du else 1  # the pixel coordinate that runs along a scanline
    for name, pick, ends, sign in (("one", pick_hi, i_max, 1), ("other", pick_lo, i_min, -1)):
        outward = np.zeros((len(pick), 2), np.int64)
        outward[:, along] = sign * np.sign(pix[i_max[pick], along] - pix[i_min[pick], along])
        hidden = occluded_edges(depth_mm, pix[ends[pick]], outward, pts[ends[pick], 2], config.occlusion_margin_mm)
        if hidden.mean() > 0.5:
            return _fail("occluded", f"the finger's edge on the {name} side is where something nearer begins "
                         f"({int(hidden.sum())} of {len(pick)} edge points)", steps=steps, **values)
    i_hi, i_lo = i_max[pick_hi], i_min[pick_lo]
    raw_hi = side_edge(w[i_hi], l_coord[i_hi], spacing, np.nan)[0]
    raw_lo = side_edge(-w[i_lo], l_coord[i_lo], spacing, np.nan)[0]
    modes = {"hi": "raw", "lo": "raw"}
    wp, lp = w, l_coord
    if config.edge_correction and config.edge_method == "clean":
        # the silhouette is where pixel rays stop meeting the finger: measure rays where they pass the
        # finger's axis (a plane half the width behind the centre, facing the camera), not where they hit
        normal = facing_camera(axes[2], centre)
        plane = onto_plane(pts, centre - 0.5 * (raw_hi + raw_lo) * normal, normal) - centre
        wp, lp = plane @ e_w, plane @ e_l
        # prefer clean silhouette edge points (a background surface just beyond): mixed and flying
        # pixels at an edge, and holes, hide which pixel the edge crossed
        for side, ends, sign in (("hi", i_max, 1), ("lo", i_min, -1)):
            cand = np.flatnonzero(inside(ends))
            outward = np.zeros((len(cand), 2), np.int64)
            outward[:, along] = sign * np.sign(pix[i_max[cand], along] - pix[i_min[cand], along])
            clean = clean_edges(depth_mm, pix[ends[cand]], outward, pts[ends[cand], 2], config.clean_jump_mm,
                                config.clean_continuity_mm)
            good = cand[clean][np.argsort(np.abs(l_coord[ends[cand[clean]]]))][:config.points_per_side]
            if len(good) >= config.min_clean_points:
                modes[side] = "clean"
                if side == "hi":
                    i_hi = i_max[good]
                else:
                    i_lo = i_min[good]
            else:
                modes[side] = "top"
    pixel_step = scanline_step(scan, wp, scan[np.union1d(i_hi, i_lo)])
    values["pixel_step_mm"] = pixel_step
    if config.edge_correction and config.edge_method == "interval":
        located = interval_width(depth_mm, intr, pix, pts, scan, l_coord, i_max, i_min, along, centre, axes,
                                 0.5 * (raw_hi + raw_lo), spacing, config)
        if located is None:
            return _fail("too-few-points", f"fewer than {config.min_scanlines} scanlines per side with a located "
                         "silhouette edge (holes or mixed pixels at the edge)", steps=steps, **values)
        (hi, keep_hi, bulge_hi, i_hi), (lo, keep_lo, bulge_lo, i_lo) = located
        modes = {"hi": "interval", "lo": "interval"}
    else:
        hi, keep_hi, bulge_hi = side_edge(wp[i_hi], lp[i_hi], spacing, pixel_step, modes["hi"])
        lo, keep_lo, bulge_lo = side_edge(-wp[i_lo], lp[i_lo], spacing, pixel_step, modes["lo"])
    steps["edge_modes"] = modes
    width, raw = hi + lo, raw_hi + raw_lo
    region_idx = np.flatnonzero(region)
    steps.update(edge_hi=region_idx[i_hi], edge_lo=region_idx[i_lo], keep_hi=keep_hi, keep_lo=keep_lo)
    values.update(width_mm=width, raw_width_mm=raw)
    for name, bulge in (("one", bulge_hi), ("other", bulge_lo)):
        if bulge > config.max_gap * spacing:
            return _fail("leak", f"edge points on the {name} side bulge {bulge:.1f} mm beyond the finger's "
                         "edge (a neighbouring finger touching?)", steps=steps, **values)
    if width > config.max_width_ratio * bone:
        return _fail("leak", f"a width of {width:.1f} mm is beyond {config.max_width_ratio:g} x the "
                     f"{bone:.0f} mm bone", steps=steps, **values)
    return FrameWidth(ok=True, steps=steps, **values)
