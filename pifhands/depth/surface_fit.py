"""A joint's depth from the shape of the surface around it: a sphere fitted on the joint's own ray.

The camera sees the skin, in front of the joint by about the limb's or finger's radius. A fixed
radius per keypoint (the model's `surface_offset_mm`) is off by however much this person's limb
differs from it: 20 % of a 110 mm torso is 22 mm. Around a joint the skin is close to a sphere
centred on the joint, and the joint lies on the ray through its 2D keypoint, so the depth pixels
within a disk around the keypoint fix both the radius and the centre's distance along that ray:

- pixels: valid depths within `fit_window` x the assumed radius (as seen at the depth read) of the
  keypoint, and within `fit_band` x the assumed radius of the depth read there (not the
  background, not a far occluder);
- the sensor's noise at that joint: the robust spread of the depth's second differences in the
  disk (a smooth surface has nearly none of its own);
- the fit: iteratively reweighted Gauss-Newton on (distance along the ray, radius), Tukey weights,
  a weak prior that the radius is the assumed one (`fit_prior`: its relative spread), so that a
  noisy or small disk leans on the model's radius instead of wandering;
- accepted when enough pixels agree (`fit_min_pixels`, `fit_inlier_share`), the radius lies within
  `fit_radius_range` of the assumed one and the residuals are as small as the noise allows
  (`fit_noise_gate`): a disk that shows another surface (the torso behind a shoulder, an arm in
  front) fits no sphere that well.

Fitted radii also correct the joints that cannot be fitted: `radius_scales` gives each part of an
instance (a hand, the body) the median ratio of fitted to assumed radius of its fitted joints.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from pifhands._util.arrays import row_nanmedian
from pifhands.depth.camera import Intrinsics, back_project
from pifhands.depth.config import LiftConfig

#: joints fitted per gather (memory: this x (2 fit_max_px + 1)^2 values per array)
_CHUNK = 64
#: Tukey's biweight constant (95 % efficiency under Gaussian noise)
_TUKEY = 4.685
_ITERATIONS = 10


@dataclass
class SphereFit:
    """Per joint (M,): the fitted centre's depth `z_mm`, `radius_mm`, the sensor noise `noise_mm`
    estimated around it, the pixels that agreed `inliers`, and `accepted` (NaN elsewhere when not)."""

    z_mm: np.ndarray
    radius_mm: np.ndarray
    noise_mm: np.ndarray
    inliers: np.ndarray
    accepted: np.ndarray


def local_noise(window: np.ndarray) -> np.ndarray:
    """(M,) robust noise (mm) of each (M, S, S) depth window (NaN outside the disk): the median
    absolute second difference along rows and columns, scaled to a Gaussian's sigma."""
    m = len(window)
    rows = (window[:, :, :-2] - 2.0 * window[:, :, 1:-1] + window[:, :, 2:]).reshape(m, -1)
    cols = (window[:, :-2, :] - 2.0 * window[:, 1:-1, :] + window[:, 2:, :]).reshape(m, -1)
    both = np.abs(np.concatenate([rows, cols], axis=1)) / np.sqrt(6.0)
    enough = np.isfinite(both).sum(axis=1) >= 5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        sigma = 1.4826 * np.nanmedian(both, axis=1)
    return np.where(enough, sigma, np.inf)


def fit_spheres(depth_mm: np.ndarray, intr: Intrinsics, xy: np.ndarray, surface_mm: np.ndarray,
                radius_mm: np.ndarray, config: LiftConfig = LiftConfig()) -> SphereFit:
    """Fit a sphere centred on each keypoint's ray to the depth around it (see the module doc).

    `xy` (M, 2) keypoints in px, `surface_mm` (M,) the depth read at each, `radius_mm` (M,) the
    radius assumed there (the model's surface offset). Joints without a finite reading or radius
    are not fitted.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    zs = np.asarray(surface_mm, dtype=np.float64).reshape(-1)
    r0 = np.asarray(radius_mm, dtype=np.float64).reshape(-1)
    m = len(xy)
    out = SphereFit(z_mm=np.full(m, np.nan), radius_mm=np.full(m, np.nan), noise_mm=np.full(m, np.nan),
                    inliers=np.zeros(m, np.int64), accepted=np.zeros(m, bool))
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = config.fit_window * r0 * intr.fx / zs
    todo = np.flatnonzero(np.isfinite(xy).all(axis=1) & np.isfinite(zs) & (zs > 0) & (r0 > 0) & (rho >= 1.0))
    todo = todo[np.argsort(rho[todo], kind="stable")]  # chunks of similar disks: each gathers only the window it needs
    for s in range(0, len(todo), _CHUNK):
        idx = todo[s:s + _CHUNK]
        _fit_chunk(depth_mm, intr, xy[idx], zs[idx], r0[idx], np.minimum(rho[idx], config.fit_max_px), config,
                   out, idx)
    return out


def _fit_chunk(depth_mm: np.ndarray, intr: Intrinsics, xy: np.ndarray, zs: np.ndarray, r0: np.ndarray,
               rho: np.ndarray, config: LiftConfig, out: SphereFit, idx: np.ndarray) -> None:
    n = len(xy)
    half = int(np.ceil(rho.max()))
    d, use, px, py = _gather(depth_mm, xy, zs, r0, rho, np.arange(-half, half + 1), config)
    sigma = local_noise(np.where(use, d, np.nan).reshape(n, 2 * half + 1, 2 * half + 1))
    # rays as back-projection takes them (through the undistorted pixels), z component 1
    grid = np.stack([px.reshape(-1), py.reshape(-1)], axis=1).astype(np.float64)
    rays = back_project(grid, np.ones(len(grid)), intr)[:, :2].reshape(n, -1, 2)  # (n, P, 2)
    u = back_project(xy, np.ones(n), intr)
    u /= np.linalg.norm(u, axis=1, keepdims=True)  # the joints' unit rays
    along = (rays * u[:, None, :2]).sum(axis=2) + u[:, None, 2]  # each pixel's ray . the joint's unit ray
    sq_len = (rays ** 2).sum(axis=2) + 1.0
    dist = zs / u[:, 2] + r0  # the centre's distance along the joint's ray: first guess from the assumed radius
    radius = r0.copy()
    floor = np.where(np.isfinite(sigma), np.maximum(sigma, 0.1), 0.5)
    prior = (np.minimum(np.where(np.isfinite(sigma), sigma, 0.0), 1e3) ** 2 / (config.fit_prior * r0) ** 2
             if config.fit_prior > 0 else np.zeros(n))
    for it in range(_ITERATIONS + 1):
        res, hit, root = _depth_residuals(d, use, dist, radius, along, sq_len)
        mad = 1.4826 * row_nanmedian(np.where(hit, np.abs(res), np.nan))
        if it == _ITERATIONS:
            break
        scale = _TUKEY * np.maximum(np.nan_to_num(mad, nan=0.0), floor)
        wt = np.where(hit & (np.abs(res) < scale[:, None]), (1.0 - (res / scale[:, None]) ** 2) ** 2, 0.0)
        # res = depth - t(dist, radius), t the first hit of the pixel's ray on the sphere
        j_d = -(along - (dist[:, None] * along ** 2 - sq_len * dist[:, None]) / root) / sq_len
        j_r = radius[:, None] / root
        a11 = (wt * j_d * j_d).sum(axis=1)
        a12 = (wt * j_d * j_r).sum(axis=1)
        a22 = (wt * j_r * j_r).sum(axis=1) + prior
        b1 = -(wt * j_d * res).sum(axis=1)
        b2 = -(wt * j_r * res).sum(axis=1) - prior * (radius - r0)
        det = a11 * a22 - a12 ** 2
        with np.errstate(invalid="ignore", divide="ignore"):
            step_d = (a22 * b1 - a12 * b2) / det
            step_r = (a11 * b2 - a12 * b1) / det
        good = np.isfinite(step_d) & np.isfinite(step_r) & (det > 0)
        dist = dist + np.where(good, np.clip(step_d, -0.5 * r0, 0.5 * r0), 0.0)
        radius = np.maximum(radius + np.where(good, np.clip(step_r, -0.5 * r0, 0.5 * r0), 0.0), 0.1 * r0)
    total = use.sum(axis=1)
    agree = (hit & (np.abs(res) <= 2.5 * np.maximum(np.nan_to_num(mad, nan=0.0), floor)[:, None])).sum(axis=1)
    lo, hi = config.fit_radius_range
    ok = ((agree >= config.fit_min_pixels) & (agree >= config.fit_inlier_share * np.maximum(total, 1))
          & (radius >= lo * r0) & (radius <= hi * r0) & np.isfinite(mad)
          & (mad <= config.fit_noise_gate * sigma + 0.02 * r0))
    out.z_mm[idx] = np.where(ok, dist * u[:, 2], np.nan)
    out.radius_mm[idx] = np.where(ok, radius, np.nan)
    out.noise_mm[idx] = sigma
    out.inliers[idx] = agree
    out.accepted[idx] = ok


def _gather(depth_mm: np.ndarray, xy: np.ndarray, zs: np.ndarray, r0: np.ndarray, rho: np.ndarray, off: np.ndarray,
            config: LiftConfig) -> tuple[np.ndarray, ...]:
    """Depths (n, P) on the grid `off` x `off` around each keypoint's nearest pixel, which of them are
    in its disk and band, and their pixel coordinates."""
    h, w = depth_mm.shape
    dy, dx = np.meshgrid(off, off, indexing="ij")
    c = np.round(xy).astype(np.int64)
    px = c[:, :1] + dx.reshape(1, -1)
    py = c[:, 1:] + dy.reshape(1, -1)
    inside = (px >= 0) & (px < w) & (py >= 0) & (py < h)
    d = np.where(inside, depth_mm[np.clip(py, 0, h - 1), np.clip(px, 0, w - 1)], np.nan)
    use = (inside & np.isfinite(d) & ((px - xy[:, :1]) ** 2 + (py - xy[:, 1:]) ** 2 <= rho[:, None] ** 2)
           & (np.abs(d - zs[:, None]) <= config.fit_band * r0[:, None]))
    return d, use, px, py


def _depth_residuals(d: np.ndarray, use: np.ndarray, dist: np.ndarray, radius: np.ndarray, along: np.ndarray,
                     sq_len: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured minus predicted depth per pixel for spheres at `dist` along each joint's ray, which
    pixels' rays hit the sphere, and the discriminant's root (ray-sphere intersection)."""
    b = dist[:, None] * along
    disc = b ** 2 - sq_len * (dist[:, None] ** 2 - radius[:, None] ** 2)
    hit = use & (disc > 1e-9)
    root = np.sqrt(np.where(hit, disc, 1.0))
    t = (b - root) / sq_len
    return np.where(hit, d - t, 0.0), hit, root


def radius_scales(fitted: np.ndarray, assumed: np.ndarray, accepted: np.ndarray, parts: list[np.ndarray],
                  min_joints: int = 1) -> np.ndarray:
    """(N, K) factor for each joint's assumed radius: per instance and part, the median ratio of
    fitted to assumed radius over its accepted fits (1 where fewer than `min_joints` fitted)."""
    n, k = accepted.shape
    scale = np.ones((n, k))
    ratio = np.where(accepted, fitted / np.where(assumed > 0, assumed, np.nan)[None], np.nan)
    for cols in parts:
        if len(cols) == 0:
            continue
        sub = ratio[:, cols]
        count = np.isfinite(sub).sum(axis=1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(sub, axis=1)
        scale[:, cols] = np.where(count >= min_joints, med, 1.0)[:, None]
    return scale
