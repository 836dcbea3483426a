"""Step 3 seed by seed: instances grown one at a time, one connection at a time, in plain Python.

The cheapest way to grow few instances (small scenes) and the way for skeletons with cycles,
where the order of connections matters: the strongest frontier joint connects first. Each
connection looks only at the rows filed in the 3x3 (or 5x5) cells around a joint, so its cost
does not grow with the image. `pifhands.decoder.waves` grows crowds to the same result.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from pifhands.decoder.cells import Votes, cell_key, cells_above, index_by_cell, neighbour_offsets
from pifhands.decoder.config import DecoderConfig
from pifhands.decoder.skeleton import SkeletonTables

#: CAF row columns (src x, src y, src b, dst x, dst y, dst b, dst s) per direction
_FORWARD = (1, 2, 5, 3, 4, 6, 8)
_BACKWARD = (3, 4, 6, 1, 2, 5, 7)


@dataclass(frozen=True, slots=True)
class CellLists:
    """One image's lookups for one-by-one growth: CIF votes and CAF rows filed by field cell."""

    hr: np.ndarray                       # (K, H, W) vote map (uncapped)
    cell: float                          # its cell size in pixels
    votes: dict[int, list[list[float]]]  # (x, y, c) keyed by (type, cell)
    caf: dict[int, list[list[float]]]    # CAF rows keyed by (bone, direction, source-end cell)
    grid: tuple[int, int]                # field height, width
    stride: int
    near1: tuple[int, ...]               # key steps to the 3x3 cells around a cell
    near2: tuple[int, ...]               # and to the 5x5 ones


def cell_lists(hr: np.ndarray, cell: float, votes: Votes, caf: np.ndarray, stride: int,
               config: DecoderConfig) -> CellLists:
    """File the votes by (type, cell) and the CAF rows (c, x1, y1, x2, y2, b1, b2, s1, s2) twice: by
    (bone, forward, first end's cell) and by (bone, backward, second end's cell)."""
    gh, gw = caf.shape[2:]
    vote_index = index_by_cell(np.stack([votes.x, votes.y, votes.c], axis=1), votes.t, votes.x, votes.y,
                               stride, gh, gw)
    bi, i, j = cells_above(caf, config.caf_threshold)
    vals = caf[bi, :, i, j].astype(np.float64)  # (N, 9)
    vals[:, 5:7] = np.maximum(vals[:, 5:7], config.min_sigma)
    caf_index = index_by_cell(np.concatenate([vals, vals]), np.concatenate([2 * bi, 2 * bi + 1]),
                              np.concatenate([vals[:, 1], vals[:, 3]]), np.concatenate([vals[:, 2], vals[:, 4]]),
                              stride, gh, gw)
    return CellLists(hr, cell, vote_index, caf_index, (gh, gw), stride, neighbour_offsets(gw, 1),
                     neighbour_offsets(gw, 2))


def connect(index: CellLists, key_base: int, x: float, y: float, sigma_floor: float,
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
    if sw <= 0.0:  # a zero tolerance (min_sigma 0): the best one's destination
        return best_w, bx, by, best[ids]
    return best_w, sx / sw, sy / sw, best[ids]


def refine(index: CellLists, t: int, x: float, y: float, radius: float) -> tuple[float, float]:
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


def grow_instance(seed: tuple[float, int, float, float, float], index: CellLists, skeleton: SkeletonTables,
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
            if rscore <= 0.0 or (rx - sx) * (rx - sx) + (ry - sy) * (ry - sy) > tol * tol:
                continue
        if refine_with_cif:
            nx, ny = refine(index, dst, nx, ny, nfloor)
        ix = min(max(int(nx / cell + 0.5), 0), hw - 1)
        iy = min(max(int(ny / cell + 0.5), 0), hh - 1)
        value = math.sqrt(score * min(float(hr[dst, iy, ix]), 1.0))
        if value < 1e-6:
            value = 1e-6
        xs[dst], ys[dst], cs[dst], ss[dst] = nx, ny, value, nscale
        for bj, other, fwd in adjacency[dst]:
            if cs[other] == 0.0:
                push(frontier, (-value, dst, other, bj, fwd))
    return xs, ys, cs, ss


def grow_one_by_one(scores: np.ndarray, types: np.ndarray, xs: np.ndarray, ys: np.ndarray, scales: np.ndarray,
                    index: CellLists, skeleton: SkeletonTables, config: DecoderConfig,
                    cap: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[float]]:
    """Step 3: an instance from every seed not on a joint claimed before it (at most `cap`);
    the instances ((K, 3) keypoints, (K,) scales) and their seed scores. `scales` is each seed's CIF scale."""
    # decoded keypoints per type: (x, y, radius^2) of every joint already claimed
    claimed: list[list[tuple[float, float, float]]] = [[] for _ in range(skeleton.n_keypoints)]
    instances: list[tuple[np.ndarray, np.ndarray]] = []
    seed_scores: list[float] = []
    min_r = config.occupancy_min_radius
    for score, t, x, y, scale in zip(scores.tolist(), types.tolist(), xs.tolist(), ys.tolist(), scales.tolist()):
        if any((x - px) * (x - px) + (y - py) * (y - py) < r2 for px, py, r2 in claimed[t]):
            continue
        if config.refine_with_cif:
            x, y = refine(index, t, x, y, max(config.min_sigma, 0.5 * scale))
        jx, jy, jc, js = grow_instance((score, t, x, y, scale), index, skeleton, config)
        instances.append((np.array([jx, jy, jc]).T, np.array(js)))
        seed_scores.append(score)
        for j in range(skeleton.n_keypoints):
            if jc[j] > 0.0:
                r = js[j] if js[j] > min_r else min_r
                claimed[j].append((jx[j], jy[j], r * r))
        if len(instances) >= cap:
            break
    return instances, seed_scores
