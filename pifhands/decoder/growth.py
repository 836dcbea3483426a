"""Steps 2-3: seeds from the vote map, the CAF index, and instances grown along the bones.

Everything one image needs is built by `prepare` into an `ImageIndex` that is passed to each
step: nothing of an image is kept between calls.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from pifhands.decoder.cells import Votes, cell_key, cells_above, index_by_cell, neighbour_offsets, vote_map
from pifhands.decoder.config import DecoderConfig
from pifhands.decoder.skeleton import SkeletonTables

#: a seed: (score, keypoint type, x, y)
Seed = tuple[float, int, float, float]
#: one grown instance: (K, 3) keypoints (x, y, confidence) and (K,) scales
Instance = tuple[np.ndarray, np.ndarray]

#: CAF row columns (src x, src y, src b, dst x, dst y, dst b, dst s) per direction
_FORWARD = (1, 2, 5, 3, 4, 6, 8)
_BACKWARD = (3, 4, 6, 1, 2, 5, 7)


@dataclass
class Grown:
    """Instances grown from one image's seeds (steps 1-3), before scoring and thresholds.

    Seeds are visited from the strongest down, and a seed's growth depends only on the instances
    grown before it. Where the visiting order is by seed score alone (`monotone`; true when all
    score weights are equal), a decoding at a higher seed threshold visits exactly a prefix of
    these seeds and grows the same instances: `prefix(t)` of them. `timing` holds the
    milliseconds spent preparing the lookups (`prepare_ms`) and growing (`grow_ms`).
    """

    instances: list[Instance]
    seed_scores: list[float]
    seed_threshold: float
    monotone: bool
    extent: tuple[float, float]
    timing: dict[str, float] = field(default_factory=dict)

    def prefix(self, seed_threshold: float) -> int:
        """How many instances a decoding at `seed_threshold` grows (same other settings)."""
        if seed_threshold < self.seed_threshold:
            raise ValueError(f"instances grown at seed threshold {self.seed_threshold:g} cannot give "
                             f"those of the lower threshold {seed_threshold:g}")
        if not self.monotone:
            raise ValueError("seeds were not visited in score order (unequal score weights); decode "
                             "at each seed threshold instead")
        n = 0
        for score in self.seed_scores:
            if not score > seed_threshold:
                break
            n += 1
        return n


@dataclass(frozen=True, slots=True)
class ImageIndex:
    """One image's lookups for growth: the vote map, CIF votes and CAF rows filed by field cell."""

    hr: np.ndarray                       # (K, H, W) vote map
    cell: float                          # its cell size in pixels
    votes: dict[int, list[list[float]]]  # (x, y, c) keyed by (type, cell)
    caf: dict[int, list[list[float]]]    # CAF rows keyed by (bone, direction, source-end cell)
    grid: tuple[int, int]                # field height, width
    stride: int
    near1: tuple[int, ...]               # key steps to the 3x3 cells around a cell
    near2: tuple[int, ...]               # and to the 5x5 ones


def caf_index(caf: np.ndarray, stride: int, config: DecoderConfig) -> dict[int, list[list[float]]]:
    """Association candidates keyed by (bone, direction, source-end cell).

    Entries are the CAF rows (c, x1, y1, x2, y2, b1, b2, s1, s2); a row is filed twice, under
    its first end's cell for the forward direction and its second end's for the backward one.
    """
    gh, gw = caf.shape[2:]
    bi, i, j = cells_above(caf, config.caf_threshold)
    if len(bi) == 0:
        return {}
    vals = caf[bi, :, i, j].astype(np.float64)  # (N, 9)
    vals[:, 5:7] = np.maximum(vals[:, 5:7], config.min_sigma)
    x = np.concatenate([vals[:, 1], vals[:, 3]])
    y = np.concatenate([vals[:, 2], vals[:, 4]])
    group = np.concatenate([2 * bi, 2 * bi + 1])
    return index_by_cell(vals, group, x, y, stride, gh, gw)


def prepare(cif: np.ndarray, caf: np.ndarray, stride: int, config: DecoderConfig) -> tuple[ImageIndex, Votes]:
    """Step 1 and the lookups of steps 2-3 for one image."""
    grid = cif.shape[2:]
    hr, cell, votes = vote_map(cif, stride, config)
    vote_index = index_by_cell(np.stack([votes.x, votes.y, votes.c], axis=1), votes.t, votes.x, votes.y,
                               stride, *grid)
    index = ImageIndex(hr, cell, vote_index, caf_index(caf, stride, config), grid, stride,
                       neighbour_offsets(grid[1], 1), neighbour_offsets(grid[1], 2))
    return index, votes


def seeds(index: ImageIndex, votes: Votes, seed_threshold: float, weights: np.ndarray) -> list[Seed]:
    """Step 2: votes whose map value exceeds `seed_threshold`, one per type and map cell, strongest first."""
    hr, cell = index.hr, index.cell
    k, hh, hw = hr.shape
    types, x, y = votes.t.astype(np.int64), votes.x, votes.y
    if len(types) == 0:
        return []
    ix = np.clip(np.round(x / cell), 0, hw - 1).astype(np.int64)
    iy = np.clip(np.round(y / cell), 0, hh - 1).astype(np.int64)
    score = hr[types, iy, ix]
    keep = score > seed_threshold
    types, x, y, score, ix, iy = types[keep], x[keep], y[keep], score[keep], ix[keep], iy[keep]
    # one seed per (type, high-resolution cell): the strongest
    key = (types * hh + iy) * hw + ix
    order = np.lexsort((-score, key))
    _, first = np.unique(key[order], return_index=True)
    sel = order[first]
    rank = score[sel] * weights[types[sel]]
    sel = sel[np.argsort(-rank, kind="stable")]
    return list(zip(score[sel].tolist(), types[sel].tolist(), x[sel].tolist(), y[sel].tolist()))


def seed_scale(cif: np.ndarray, t: int, x: float, y: float, stride: int, min_sigma: float) -> float:
    """The CIF scale of type `t` at the field cell nearest to (x, y), at least `min_sigma`."""
    gh, gw = cif.shape[2:]
    j = min(max(int(round(x / stride)), 0), gw - 1)
    i = min(max(int(round(y / stride)), 0), gh - 1)
    return float(max(cif[t, 4, i, j], min_sigma))


def connect(index: ImageIndex, key_base: int, x: float, y: float, sigma_floor: float,
            average: bool) -> tuple[float, float, float, float]:
    """Best association from (x, y): (score, dst x, dst y, dst scale); score 0 if none.

    `key_base` is 2 * bone + direction (0 forward, 1 backward). With `average`, the
    destination is the weighted mean over the associations that agree with the best one;
    otherwise the best one's destination.
    """
    gh, gw = index.grid
    stride = index.stride
    key = cell_key(key_base, x, y, stride, gh, gw)
    offsets = index.near1 if 3.0 * sigma_floor <= 1.5 * stride else index.near2
    get = index.caf.get
    cands = []
    for off in offsets:
        rows = get(key + off)
        if rows:
            cands.extend(rows)
    if not cands:
        return 0.0, 0.0, 0.0, 0.0
    isx, isy, isb, idx, idy, idb, ids = _BACKWARD if key_base & 1 else _FORWARD
    best_w = 0.0
    best = None
    weighted = []
    exp = math.exp
    for row in cands:
        dx = row[isx] - x
        dy = row[isy] - y
        sig = row[isb] if row[isb] > sigma_floor else sigma_floor
        w = row[0] * exp(-0.5 * (dx * dx + dy * dy) / (sig * sig))
        weighted.append(w)
        if w > best_w:
            best_w, best = w, row
    if best is None:
        return 0.0, 0.0, 0.0, 0.0
    bx, by = best[idx], best[idy]
    if not average:
        return best_w, bx, by, best[ids]
    # average the destinations of the associations that agree with the best one
    tol = 2.0 * (best[idb] if best[idb] > sigma_floor else sigma_floor)
    tol2 = tol * tol
    sw = sx = sy = 0.0
    cut = 0.3 * best_w
    for w, row in zip(weighted, cands):
        if w > cut:
            px, py = row[idx], row[idy]
            ddx = px - bx
            ddy = py - by
            if ddx * ddx + ddy * ddy < tol2:
                sw += w
                sx += w * px
                sy += w * py
    return best_w, sx / sw, sy / sw, best[ids]


def refine(index: ImageIndex, t: int, x: float, y: float, radius: float) -> tuple[float, float]:
    """Pull a position towards the CIF votes of its type around it."""
    gh, gw = index.grid
    key = cell_key(t, x, y, index.stride, gh, gw)
    r2 = radius * radius
    sw = sx = sy = 0.0
    exp = math.exp
    get = index.votes.get
    for off in index.near1:
        rows = get(key + off)
        if not rows:
            continue
        for vx, vy, vc in rows:
            dx = vx - x
            dy = vy - y
            d2 = dx * dx + dy * dy
            if d2 < 4.0 * r2:
                w = vc * exp(-0.5 * d2 / r2)
                sw += w
                sx += w * vx
                sy += w * vy
    if sw < 1e-3:
        return x, y
    return sx / sw, sy / sw


def grow_instance(seed: tuple[float, int, float, float, float], index: ImageIndex, skeleton: SkeletonTables,
                  config: DecoderConfig) -> tuple[list, list, list, list]:
    """Grow one instance from a seed (score, type, x, y, scale); per-joint x, y, confidence, scale lists."""
    hr, cell = index.hr, index.cell
    hh, hw = hr.shape[1:]
    k = skeleton.n_keypoints
    xs, ys, cs, ss = [0.0] * k, [0.0] * k, [0.0] * k, [0.0] * k
    score0, start, x0, y0, s0 = seed
    xs[start], ys[start], cs[start], ss[start] = x0, y0, score0, s0
    frontier: list[tuple[float, int, int, int, bool]] = []
    adjacency = skeleton.adjacency
    min_sigma = config.min_sigma
    reverse_match, refine_with_cif = config.reverse_match, config.refine_with_cif
    push = heapq.heappush

    for bi, other, forward in adjacency[start]:
        push(frontier, (-score0, start, other, bi, forward))
    while frontier:
        _, src, dst, bi, forward = heapq.heappop(frontier)
        if cs[dst] > 0.0:
            continue
        sx, sy = xs[src], ys[src]
        floor = 0.5 * ss[src]
        if floor < min_sigma:
            floor = min_sigma
        key_fwd, key_back = (2 * bi, 2 * bi + 1) if forward else (2 * bi + 1, 2 * bi)
        score, nx, ny, nscale = connect(index, key_fwd, sx, sy, floor, True)
        if score <= 0.0:
            continue
        nfloor = 0.5 * nscale
        if nfloor < min_sigma:
            nfloor = min_sigma
        if reverse_match:
            rscore, rx, ry, _ = connect(index, key_back, nx, ny, nfloor, False)
            tol = max(3.0 * floor, ss[src], 2.0)
            if rscore <= 0.0 or (rx - sx) ** 2 + (ry - sy) ** 2 > tol * tol:
                continue
        if refine_with_cif:
            nx, ny = refine(index, dst, nx, ny, nfloor)
        ix = min(max(int(nx / cell + 0.5), 0), hw - 1)
        iy = min(max(int(ny / cell + 0.5), 0), hh - 1)
        value = math.sqrt(score * float(hr[dst, iy, ix]))
        if value < 1e-6:
            value = 1e-6
        xs[dst], ys[dst], cs[dst], ss[dst] = nx, ny, value, nscale
        for bj, other, fwd in adjacency[dst]:
            if cs[other] == 0.0:
                push(frontier, (-value, dst, other, bj, fwd))
    return xs, ys, cs, ss


def grow_all(cif: np.ndarray, index: ImageIndex, seed_list: list[Seed], skeleton: SkeletonTables,
             config: DecoderConfig) -> tuple[list[Instance], list[float]]:
    """Step 3: an instance from every seed not on a joint claimed before it; the instances and their seed scores."""
    # decoded keypoints per type: (x, y, radius^2) of every joint already claimed
    claimed: list[list[tuple[float, float, float]]] = [[] for _ in range(skeleton.n_keypoints)]
    instances: list[Instance] = []
    seed_scores: list[float] = []
    min_r = config.occupancy_min_radius
    for score, t, x, y in seed_list:
        if any((x - px) ** 2 + (y - py) ** 2 < r2 for px, py, r2 in claimed[t]):
            continue
        scale = seed_scale(cif, t, x, y, index.stride, config.min_sigma)
        if config.refine_with_cif:
            x, y = refine(index, t, x, y, max(config.min_sigma, 0.5 * scale))
        xs, ys, cs, ss = grow_instance((score, t, x, y, scale), index, skeleton, config)
        instances.append((np.array([xs, ys, cs]).T, np.array(ss)))
        seed_scores.append(score)
        for j in range(skeleton.n_keypoints):
            if cs[j] > 0.0:
                r = ss[j] if ss[j] > min_r else min_r
                claimed[j].append((xs[j], ys[j], r * r))
        if len(instances) >= 4 * config.max_instances:
            break
    return instances, seed_scores
