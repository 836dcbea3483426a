"""The finger's silhouette edge on each image scanline, located between pixels (the 'interval' edge).

Along a scanline, outwards from the grown region's outermost pixel, each pixel reads as

- *finger*: no more than `finger_noise_mm` + `finger_drop_mm` x sqrt(pixel steps) behind the last finger
  pixel before it, with no deeper pixel between (grazing pixels the growth left out, the finger beyond
  holes or the outer sphere; the caller gives the finger's own noise and how far its surface drops over
  its last pixel step, `finger_tolerance`: over n steps a cylinder's surface drops at most sqrt(n) times that);
- *background*: deeper than that **and** on the background's surface: within `tolerance` of the
  next valid reading beyond it and of the median of the next three. A mixed (flying) pixel lies
  between the finger's and the background's depths, far from both, and fails this (two mixed pixels
  side by side rarely agree, and then not with the third); so does a short run of background between
  two fingers (the scanline is then left out). `tolerance` is `continuity_mm` or 4 x the background's own pixel-to-pixel
  noise measured in the frame (the robust spread of neighbouring background readings, `background_noise`),
  whichever is larger: a far wall reads noisier than the finger;
- *nearer* (more than `occlusion_mm` in front): something in front; the scanline is left out;
- no reading (a hole), or deeper but not on the background: *unknown*.

The edge lies between the last finger pixel `a` and the first background pixel `b` (`a` < `b`, both
pixel centres); the pixels between them are unknown. A mixed pixel, a lost pixel or a hole is as
likely to have been the finger's last pixel as the background's first one (a mixed pixel straddles the
edge; a sensor's holes do not know where the edge is), so the edge's expected place is the middle,
(a + b) / 2: with no unknown pixel the edge lies uniformly between two pixel centres and the middle
is half a step out from the last finger pixel. Scanlines with no background within `reach` pixels, or a
finger pixel after a deeper one (something beside the finger), are left out.

`parallel_edges` then places both edges of the finger at once: a cylinder's silhouette is two straight
lines, parallel on the plane through its axis, and the pair of parallel lines passing between every
scanline's last finger pixel and first background pixel (the posterior mean, every such pair equally
likely) uses all scanlines of both sides for the common direction: a side located only on a few
scanlines off the centre, or under a blob of holes, is not extrapolated along its own scanlines' slope.
"""
from __future__ import annotations

import numpy as np

from pifhands.depth.camera import Intrinsics, back_project


def outward_samples(depth_mm: np.ndarray, pixels: np.ndarray, outward: np.ndarray, n: int) -> np.ndarray:
    """(N, n) depth at pixels + k * outward for k = 1..n (NaN outside the map or no reading)."""
    h, w = depth_mm.shape
    k = np.arange(1, n + 1)
    q = pixels[:, None, :] + k[None, :, None] * outward[:, None, :]
    inside = (q[..., 0] >= 0) & (q[..., 0] < w) & (q[..., 1] >= 0) & (q[..., 1] < h)
    d = np.full(q.shape[:2], np.nan)
    d[inside] = depth_mm[q[..., 1][inside], q[..., 0][inside]]
    d[~(d > 0)] = np.nan
    return d


def _median_beyond(d: np.ndarray, count: int = 3) -> np.ndarray:
    """(N, K) per sample k: the median of the valid readings k+1..k+count (NaN: none)."""
    n, m = d.shape
    pad = np.concatenate([d, np.full((n, count), np.nan)], axis=1)
    windows = np.stack([pad[:, 1 + j:1 + j + m] for j in range(count)], axis=2)
    out = np.full((n, m), np.nan)
    some = np.isfinite(windows).any(axis=2)
    out[some] = np.nanmedian(windows[some], axis=1)
    return out


def _next_valid(d: np.ndarray) -> np.ndarray:
    """(N, K) per sample k: the first valid reading after it (NaN: none)."""
    n, m = d.shape
    idx = np.where(np.isfinite(d), np.arange(m)[None, :], m)
    nxt = np.minimum.accumulate(idx[:, ::-1], axis=1)[:, ::-1]  # first valid index at or after k
    after = np.concatenate([nxt[:, 1:], np.full((n, 1), m)], axis=1)
    pad = np.concatenate([d, np.full((n, 1), np.nan)], axis=1)
    return np.take_along_axis(pad, after, axis=1)


def background_noise(d: np.ndarray, deep: np.ndarray) -> float:
    """The background's per-pixel depth noise (mm) from the differences of neighbouring deep readings on
    a scanline (NaN: too few pairs): a first guess from their lower quartile of absolute values (a
    Gaussian's is 0.3186 sqrt 2 sigma), then 1.4826 x the median absolute deviation, over sqrt 2, of the
    pairs within 5 sqrt 2 first guesses (the pairs on one surface).

    Pairs that straddle two surfaces (the wall and a neighbouring finger beyond a narrow gap, a mixed
    pixel and the wall) only add large differences, and can be half of them or more where a neighbouring
    finger lies a few pixels beyond the edge: a median's spread over all pairs then reads the jumps as
    noise (tens of mm, and takes mixed pixels for background); the lower quartile stands up to three
    quarters of them, and the second step drops them."""
    pair = deep[:, 1:] & deep[:, :-1]
    diff = (d[:, 1:] - d[:, :-1])[pair]
    if len(diff) < 5:
        return float("nan")
    guess = float(np.quantile(np.abs(diff), 0.25)) / (0.3186 * np.sqrt(2.0))
    same = diff[np.abs(diff) <= 5.0 * np.sqrt(2.0) * max(guess, 1e-6)]
    if len(same) < 5:
        return guess
    return float(1.4826 * np.median(np.abs(same - np.median(same))) / np.sqrt(2.0))


def interval_edges(depth_mm: np.ndarray, pixels: np.ndarray, outward: np.ndarray, z: np.ndarray,
                   finger_noise_mm: float, finger_drop_mm: float, continuity_mm: float, occlusion_mm: float,
                   reach: int = 6
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Per edge point (pixel (N, 2) int, unit `outward` step (N, 2) int, depth `z` (N,) mm): the
    silhouette edge's offset from the pixel in pixel steps along `outward`, (a + b) / 2 (module doc),
    whether it was found, `a` (finger pixels beyond the edge point), and the background noise used."""
    d = outward_samples(depth_mm, pixels, outward, reach + 4)
    n = len(d)
    last = np.asarray(z, np.float64).copy()  # the depth of the last finger pixel so far
    a = np.zeros(n, np.int64)
    first_deep = np.full(n, reach + 1)
    with np.errstate(invalid="ignore"):
        for k in range(reach):  # a few steps outwards, vectorised over the scanlines
            dk = d[:, k]
            stopped = first_deep <= k
            allowed = last + finger_noise_mm + finger_drop_mm * np.sqrt(k + 1 - a)  # across holes: a longer drop
            finger = (dk <= allowed) & (dk >= z - occlusion_mm) & ~stopped
            first_deep[(dk > allowed) & ~stopped] = k + 1
            a[finger], last[finger] = k + 1, dk[finger]
        gap = np.maximum(np.arange(1, d.shape[1] + 1)[None, :] - a[:, None], 1)
        allowed = last[:, None] + finger_noise_mm + finger_drop_mm * np.sqrt(gap)
        deep = d > allowed
        nearer = d < z[:, None] - occlusion_mm
        near_finger = (d <= allowed) & ~nearer
    noise = background_noise(d[:, 3:], deep[:, 3:])  # beyond the pixels that can be mixed (the edge's two or three)
    tolerance = max(continuity_mm, 4.0 * noise) if np.isfinite(noise) else continuity_mm
    with np.errstate(invalid="ignore"):
        # on the background's surface: the next reading and the next three's median agree with it
        background = (deep & (np.abs(d - _next_valid(d)) <= tolerance)
                      & (np.abs(d - _median_beyond(d)) <= tolerance))
    k = np.arange(1, reach + 1)[None, :]
    background, nearer, near_finger = background[:, :reach], nearer[:, :reach], near_finger[:, :reach]
    background &= k > a[:, None]
    found = background.any(axis=1)
    b = np.where(found, background.argmax(axis=1) + 1, reach + 1)
    before = k < b[:, None]
    beside = (near_finger & before & (k > first_deep[:, None])).any(axis=1)  # finger again after a deeper pixel
    blocked = (nearer & before).any(axis=1)
    ok = found & ~beside & ~blocked
    return 0.5 * (a + b), ok, a, noise


def surface_noise(pixels: np.ndarray, z: np.ndarray) -> float:
    """The depth noise (mm) of a surface's pixels (N, 2) int with depths z (N,): 1.4826 x the median
    absolute second difference of three pixels in a row (or a column), over sqrt 6 (a smooth surface's
    slope cancels; NaN: too few triples)."""
    lo = pixels.min(axis=0) - 1
    grid = np.full(tuple(pixels.max(axis=0) - lo + 2)[::-1], np.nan)
    q = pixels - lo
    grid[q[:, 1], q[:, 0]] = z
    second = np.concatenate([(grid[:, :-2] - 2 * grid[:, 1:-1] + grid[:, 2:]).ravel(),
                             (grid[:-2] - 2 * grid[1:-1] + grid[2:]).ravel()])
    second = second[np.isfinite(second)]
    if len(second) < 10:
        return float("nan")
    return float(1.4826 * np.median(np.abs(second - np.median(second))) / np.sqrt(6.0))


def finger_tolerance(noise_mm: float, radius_mm: float, step_mm: float) -> tuple[float, float]:
    """How much deeper than the finger's last pixel a pixel of the same finger may read: the difference
    of two readings (3 x sqrt 2 x the noise), and the depth a cylinder of `radius_mm` drops over its last
    pixel step inwards from its silhouette, sqrt(2 r step)."""
    return 3.0 * np.sqrt(2.0) * noise_mm, float(np.sqrt(2.0 * radius_mm * step_mm))


def plane_offsets(pixels: np.ndarray, outward: np.ndarray, steps: np.ndarray, intr: Intrinsics,
                  origin: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(N, 3) points where the rays through pixels + steps x outward (sub-pixel) meet the plane through
    `origin` with `normal` (the finger's axis plane)."""
    uv = pixels.astype(np.float64) + steps[:, None] * outward
    rays = back_project(uv, np.ones(len(uv)), intr)
    return rays * (float(origin @ normal) / (rays @ normal))[:, None]



def parallel_edges(l_in: np.ndarray, w_in: np.ndarray, l_out: np.ndarray, w_out: np.ndarray, side: np.ndarray,
                   step_mm: float, outlier: float = 0.05, slopes: int = 81, offsets: int = 161
                   ) -> tuple[float, float, float, float]:
    """Both silhouette edges of a cylinder at once: the posterior of two parallel lines w' = c_side + s l'
    on the plane through the finger's axis (coordinates per side turned outwards: w' = +-w, l' = +-l),
    each passing between every scanline's last finger pixel (`l_in`, `w_in`) and its first background
    pixel (`l_out`, `w_out`) on that plane, every such pair of lines equally likely and a scanline it
    misses `outlier` times as likely (a misread pixel). `side` (N,) is 0 or 1; `step_mm` the pixel step.

    Pixel centres only say on which side of the edge they lie, so one scanline places its edge anywhere
    between the two pixels (further apart over mixed pixels and holes); the edges of a cylinder are two
    straight lines, parallel on its axis plane, so every scanline of both sides constrains the common
    direction, and a side whose located scanlines lie off the centre's cross-section is not extrapolated
    along its own few scanlines' slope. Returns the posterior means of the width between the lines
    (perpendicular to them), its standard deviation, and each side's line at l' = 0 (c_0, c_1)."""
    l_in, w_in, l_out, w_out = (np.asarray(x, np.float64) for x in (l_in, w_in, l_out, w_out))
    side = np.asarray(side, np.int64)
    l_mid, w_mid = 0.5 * (l_in + l_out), 0.5 * (w_in + w_out)
    # start: the least-squares parallel lines through the midpoints (a common slope, an offset per side)
    design = np.c_[l_mid, side == 0, side == 1].astype(np.float64)
    s0, *c0 = np.linalg.lstsq(design, w_mid, rcond=None)[0]
    extent = max(float(np.ptp(l_mid)), step_mm)
    half_s = 2.5 * step_mm / extent + 0.05
    s = s0 + np.linspace(-half_s, half_s, slopes)
    moments = []
    for k in (0, 1):
        m = side == k
        half_c = float(np.max(np.abs(w_out[m] - w_in[m]))) + step_mm
        c = c0[k] + np.linspace(-half_c, half_c, offsets)
        line_in = c[None, :, None] + s[:, None, None] * l_in[m][None, None, :]
        line_out = c[None, :, None] + s[:, None, None] * l_out[m][None, None, :]
        between = (w_in[m] <= line_in) & (w_out[m] >= line_out)
        log_like = np.where(between, 0.0, np.log(outlier)).sum(axis=2)  # (slopes, offsets)
        moments.append((c, log_like))
    top = max(float(ll.max()) for _, ll in moments)
    like = [np.exp(ll - top) for _, ll in moments]
    z = [p.sum(axis=1) for p in like]  # per slope: each side's total
    c1 = [p @ c for p, (c, _) in zip(like, moments)]  # per slope: sum of c x likelihood
    c2 = [p @ c ** 2 for p, (c, _) in zip(like, moments)]
    weight = z[0] * z[1]
    total = weight.sum()
    cos = 1.0 / np.sqrt(1.0 + s ** 2)
    # per slope: E[c_0 + c_1] and E[(c_0 + c_1)^2] with the two sides independent given the slope
    sum_mean = c1[0] / z[0] + c1[1] / z[1]
    sum_sq = c2[0] / z[0] + c2[1] / z[1] + 2.0 * (c1[0] / z[0]) * (c1[1] / z[1])
    width = float((weight * cos * sum_mean).sum() / total)
    width_sq = float((weight * cos ** 2 * sum_sq).sum() / total)
    edges = [float((weight * cos * c1[k] / z[k]).sum() / total) for k in (0, 1)]
    return width, float(np.sqrt(max(width_sq - width ** 2, 0.0))), edges[0], edges[1]
