"""Step 3 for crowds: seeds grown in waves, every connection of a growth step in one vectorised batch.

A seed's instance depends only on the fields; what depends on the instances before it is only
whether the seed is grown at all (not when it lies on a joint claimed before it). So the next
seeds no instance has claimed are grown together (a wave), then accepted in seed order exactly
as one-by-one visiting accepts them, and the joints of the accepted instances claim the later
seeds. On a skeleton without cycles each joint is reached from one joint only (its neighbour on
the way to the seed), so the order of an instance's connections does not matter: a growth step
makes, for every instance of the wave, all connections one bone farther from its seed at once.
The results are those of `pifhands.decoder.onebyone`, to the last bits of the exponentials
(NumPy's and the math module's differ there).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pifhands.decoder.cells import PAD, CellTable, Votes, cell_keys, cells_above, group_bases
from pifhands.decoder.config import DecoderConfig
from pifhands.decoder.skeleton import SkeletonTables

#: CAF channels (confidence, src x, src y, src b, dst x, dst y, dst b, dst s) filed per direction
_FORWARD = [0, 1, 2, 5, 3, 4, 6, 8]
_BACKWARD = [0, 3, 4, 6, 1, 2, 5, 7]
#: seeds grown in the first wave, and at least in every later one
FIRST_WAVE = 8


@dataclass(frozen=True, slots=True)
class WaveIndex:
    """One image's lookups for growth in waves: the vote map and one table of CAF rows and CIF votes.

    Table groups: 2 * bone + direction for the CAF rows (filed under their source end's cell),
    `vote_group` + type for the votes, filed as rows (c, x, y, 0, x, y, 0, 0) so that a vote
    weighs like an association with its own position at both ends.
    """

    hr: np.ndarray      # (K, H, W) vote map (uncapped)
    cell: float         # its cell size in pixels
    table: CellTable
    vote_group: int
    grid: tuple[int, int]
    stride: int


def wave_index(hr: np.ndarray, cell: float, votes: Votes, caf: np.ndarray, stride: int,
               config: DecoderConfig) -> WaveIndex:
    gh, gw = caf.shape[2:]
    bi, i, j = cells_above(caf, config.caf_threshold)
    vals = caf[bi, :, i, j].astype(np.float64)  # (N, 9)
    vals[:, 5:7] = np.maximum(vals[:, 5:7], config.min_sigma)
    zero = np.zeros_like(votes.x)
    vote_rows = np.stack([votes.c, votes.x, votes.y, zero, votes.x, votes.y, zero, zero], axis=1)
    rows = np.concatenate([vals[:, _FORWARD], vals[:, _BACKWARD], vote_rows])
    vote_group = 2 * caf.shape[0]
    group = np.concatenate([2 * bi, 2 * bi + 1, vote_group + votes.t])
    keys = cell_keys(group, rows[:, 1], rows[:, 2], stride, gh, gw)
    return WaveIndex(hr, cell, CellTable.build(rows, keys, gw), vote_group, (gh, gw), stride)


def _weights(rows: np.ndarray, q: np.ndarray, x: np.ndarray, y: np.ndarray,
             floor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate: confidence x Gaussian of the distance of its source end (sigma: its spread, at
    least the query's `floor`), and that squared distance."""
    dx = rows[:, 1] - x[q]
    dy = rows[:, 2] - y[q]
    d2 = dx * dx + dy * dy
    sig = np.maximum(rows[:, 3], floor[q])
    with np.errstate(divide="ignore", invalid="ignore"):
        return rows[:, 0] * np.exp(-0.5 * d2 / (sig * sig)), d2


def _first_best(w: np.ndarray, q: np.ndarray, start: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per query: the largest weight of its candidates (0 without any) and the first candidate holding it."""
    best = np.zeros(len(count))
    has = count > 0
    if not len(w):
        return best, np.zeros(len(count), dtype=np.int64)
    best[has] = np.maximum.reduceat(w, start[has])
    hit = np.flatnonzero(w == best[q])
    return best, hit[np.minimum(np.searchsorted(hit, start), len(hit) - 1)]


def _wide(floor: np.ndarray, stride: int) -> np.ndarray:
    """Queries that look at the 5x5 cells: three `floor` above one and a half cells."""
    return 3.0 * floor > 1.5 * stride


def connect_average(index: WaveIndex, base: np.ndarray, x: np.ndarray, y: np.ndarray,
                    floor: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Best associations from (x, y) in the groups of key `base`; per query score, destination x, y, scale.

    The destination is the weighted mean of the destinations of the associations that agree with
    the best one (weight above 0.3 of its, destination within 2 of its spreads); score 0: none.
    """
    gh, gw = index.grid
    keys = base + _cells(x, y, index.stride, gh, gw)
    q, rows, start, count = index.table.around(keys, _wide(floor, index.stride))
    w, _ = _weights(rows, q, x, y, floor)
    score, first = _first_best(w, q, start, count)
    best = rows[first] if len(rows) else np.zeros((len(x), 8))
    bx, by = best[:, 4], best[:, 5]
    tol = 2.0 * np.maximum(best[:, 6], floor)
    px, py = rows[:, 4], rows[:, 5]
    ddx = px - bx[q]
    ddy = py - by[q]
    agree = np.where((w > (0.3 * score)[q]) & (ddx * ddx + ddy * ddy < (tol * tol)[q]), w, 0.0)
    n = len(x)
    sw = np.bincount(q, agree, n)
    some = sw > 0.0
    mx = np.divide(np.bincount(q, agree * px, n), sw, out=bx.copy(), where=some)
    my = np.divide(np.bincount(q, agree * py, n), sw, out=by.copy(), where=some)
    return score, mx, my, best[:, 7]


def _cells(x: np.ndarray, y: np.ndarray, stride: int, gh: int, gw: int) -> np.ndarray:
    """Key offset of the field cell nearest to each position within its group (see `cell_keys`)."""
    ci = np.minimum(np.maximum(np.floor(y / stride + 0.5), 0.0), gh - 1)
    cj = np.minimum(np.maximum(np.floor(x / stride + 0.5), 0.0), gw - 1)
    return ci * (gw + 2 * PAD) + cj


def check_and_refine(index: WaveIndex, back: np.ndarray, vote: np.ndarray, x: np.ndarray, y: np.ndarray,
                     floor: np.ndarray, refine: bool
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reverse association and CIF refinement of new joints, in one lookup.

    `back`: key bases of the reverse groups (None: no reverse matching); `vote`: those of the
    joints' vote groups. Returns the reverse score and its best association's destination x, y
    (zeros without reverse matching), and the refined x, y: the mean of the votes within 2 `floor`,
    weighted by confidence x Gaussian of sigma `floor`, where their weights sum to 1e-3 at least.
    """
    n = len(x)
    gh, gw = index.grid
    cells = _cells(x, y, index.stride, gh, gw)
    parts = ([back] if back is not None else []) + ([vote] if refine else [])
    if not parts:
        zero = np.zeros(n)
        return zero, zero, zero, x, y
    m = len(parts)
    keys = np.concatenate([b + cells for b in parts])
    qx, qy, qf = (np.concatenate([a] * m) if m > 1 else a for a in (x, y, floor))
    wide = _wide(qf, index.stride) if back is not None else np.zeros(len(keys), dtype=bool)
    if back is not None and refine:
        wide[n:] = False  # votes are looked up in the 3x3 cells
    q, rows, start, count = index.table.around(keys, wide)
    w, d2 = _weights(rows, q, qx, qy, qf)
    rs = rx = ry = np.zeros(n)
    split = int(start[n]) if m > 1 else len(q)
    if back is not None:
        rs, first = _first_best(w[:split], q[:split], start[:n], count[:n])
        best = rows[first] if split else np.zeros((n, 8))
        rx, ry = best[:, 4], best[:, 5]
    fx, fy = x, y
    if refine:
        lo = split if back is not None else 0
        qr = q[lo:] - (n if back is not None else 0)
        r2 = floor * floor
        wr = np.where(d2[lo:] < (4.0 * r2)[qr], w[lo:], 0.0)
        vx, vy = rows[lo:, 1], rows[lo:, 2]
        sw = np.bincount(qr, wr, n)
        moved = sw >= 1e-3
        fx = np.divide(np.bincount(qr, wr * vx, n), sw, out=x.copy(), where=moved)
        fy = np.divide(np.bincount(qr, wr * vy, n), sw, out=y.copy(), where=moved)
    return rs, rx, ry, fx, fy


@dataclass(frozen=True, slots=True)
class _Steps:
    """A wave's connections, step by step: rows `at[s]:at[s + 1]` are made in step s."""

    src: np.ndarray     # flat index (instance * K + joint) of the joint connected from
    dst: np.ndarray     # flat index of the joint it finds
    joint: np.ndarray   # the found joint's type
    out: np.ndarray     # CAF group (2 * bone + direction) of the connection
    back: np.ndarray    # and of the reverse one
    at: list[int]


def _steps(skeleton: SkeletonTables, start: np.ndarray) -> _Steps:
    """Every connection of a wave whose instances start at joints `start`, ordered by bones from the seed."""
    k = skeleton.n_keypoints
    tree = skeleton.trees
    n = tree.count[start]
    ends = np.cumsum(n)
    e = np.arange(ends[-1] if len(ends) else 0) + np.repeat(tree.start[start] - ends + n, n)
    flat = np.repeat(np.arange(len(start)) * k, n)
    order = np.argsort(tree.depth[e], kind="stable")
    e, flat = e[order], flat[order]
    at = np.searchsorted(tree.depth[e], np.arange(tree.depth.max(initial=0) + 2)).tolist()
    return _Steps(flat + tree.src[e], flat + tree.dst[e], tree.dst[e], tree.out[e], tree.back[e], at)


def grow_wave(wave_t: np.ndarray, wave_x: np.ndarray, wave_y: np.ndarray, wave_score: np.ndarray,
              scale: np.ndarray, index: WaveIndex, skeleton: SkeletonTables,
              config: DecoderConfig) -> np.ndarray:
    """Grow one instance from each seed; (M, K, 4) x, y, confidence, scale per joint (confidence 0: not found).

    A connection from a found joint along a bone takes the best association, and, with reverse
    matching, only if the reverse association from its destination leads back to the joint
    (within max(3 floors, its scale, 2 px)); the destination is refined with the CIF votes, and
    its confidence is sqrt(association score x vote map value there).
    """
    m, k = len(wave_t), skeleton.n_keypoints
    min_sigma = config.min_sigma
    hr, cell = index.hr, index.cell
    hh, hw = hr.shape[1:]
    gh, gw = index.grid
    state = np.zeros((m * k, 4))
    home = np.arange(m) * k + wave_t
    x, y = wave_x, wave_y
    if config.refine_with_cif:
        _, _, _, x, y = check_and_refine(index, None, group_bases(index.vote_group + wave_t, gh, gw), x, y,
                                         np.maximum(min_sigma, 0.5 * scale), True)
    state[home] = np.stack([x, y, wave_score, scale], axis=1)
    steps = _steps(skeleton, wave_t)
    out_base = group_bases(steps.out, gh, gw)
    back_base = group_bases(steps.back, gh, gw) if config.reverse_match else None
    vote_base = group_bases(index.vote_group + steps.joint, gh, gw)
    for a, b in zip(steps.at[:-1], steps.at[1:]):
        if a == b:
            continue
        src = steps.src[a:b]
        live = np.flatnonzero(state[src, 2] > 0.0)
        if not len(live):
            break
        live += a
        src = steps.src[live]
        st = state[src]
        sx, sy, s_src = st[:, 0], st[:, 1], st[:, 3]
        floor = np.maximum(0.5 * s_src, min_sigma)
        score, nx, ny, nscale = connect_average(index, out_base[live], sx, sy, floor)
        nfloor = np.maximum(0.5 * nscale, min_sigma)
        rs, rx, ry, nx, ny = check_and_refine(index, None if back_base is None else back_base[live],
                                              vote_base[live], nx, ny, nfloor, config.refine_with_cif)
        ok = score > 0.0
        if back_base is not None:
            tol = np.maximum(np.maximum(3.0 * floor, s_src), 2.0)
            ok &= (rs > 0.0) & ((rx - sx) * (rx - sx) + (ry - sy) * (ry - sy) <= tol * tol)
        sel = np.flatnonzero(ok)
        nx, ny, score, nscale = nx[sel], ny[sel], score[sel], nscale[sel]
        joint = steps.joint[live[sel]]
        ix = np.minimum(np.maximum((nx / cell + 0.5).astype(np.int64), 0), hw - 1)
        iy = np.minimum(np.maximum((ny / cell + 0.5).astype(np.int64), 0), hh - 1)
        value = np.maximum(np.sqrt(score * np.minimum(hr[joint, iy, ix], 1.0)), 1e-6)
        state[steps.dst[live[sel]]] = np.stack([nx, ny, value, nscale], axis=1)
    return state.reshape(m, k, 4)


def _accept(t: np.ndarray, x: np.ndarray, y: np.ndarray, grown: np.ndarray, min_r: float, room: int) -> list[int]:
    """The seeds of a wave that one-by-one visiting accepts (at most `room`): those on no joint of
    an accepted one before them. A joint claims the seeds of its type within its scale (at least `min_r`)."""
    m = len(t)
    hit = _on_joints(t, x, y, grown, min_r) & np.tri(m, k=-1, dtype=bool).T  # [instance, seed]: instance first
    if not hit.any():
        return list(range(min(m, room)))
    columns = hit.T.tolist()
    accepted: list[int] = []
    for s in range(m):
        row = columns[s]
        if not any(row[a] for a in accepted):
            accepted.append(s)
            if len(accepted) >= room:
                break
    return accepted


def _on_joints(t: np.ndarray, x: np.ndarray, y: np.ndarray, grown: np.ndarray, min_r: float) -> np.ndarray:
    """(instances, seeds): the seed lies on the instance's joint of its type."""
    j = grown[:, t]  # (A, S, 4)
    r = np.maximum(j[:, :, 3], min_r)
    dx = x[None, :] - j[:, :, 0]
    dy = y[None, :] - j[:, :, 1]
    return (j[:, :, 2] > 0.0) & (dx * dx + dy * dy < r * r)


def grow_in_waves(scores: np.ndarray, types: np.ndarray, xs: np.ndarray, ys: np.ndarray, scales: np.ndarray,
                  index: WaveIndex, skeleton: SkeletonTables, config: DecoderConfig,
                  cap: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[float]]:
    """Step 3 as `onebyone.grow_one_by_one` does it, grown in waves (the skeleton must be a forest)."""
    min_r = config.occupancy_min_radius
    alive = np.ones(len(scores), dtype=bool)
    instances: list[tuple[np.ndarray, np.ndarray]] = []
    seed_scores: list[float] = []
    size, begin = FIRST_WAVE, 0
    while len(instances) < cap:
        pick = begin + np.flatnonzero(alive[begin:])[:size]
        if not len(pick):
            break
        t, x, y = types[pick], xs[pick], ys[pick]
        grown = grow_wave(t, x, y, scores[pick], scales[pick], index, skeleton, config)
        acc = _accept(t, x, y, grown, min_r, cap - len(instances))
        grown = grown[acc]
        instances.extend((g[:, :3], g[:, 3]) for g in grown)
        seed_scores.extend(scores[pick[acc]].tolist())
        begin = int(pick[-1]) + 1
        later = begin + np.flatnonzero(alive[begin:])
        alive[later[_on_joints(types[later], xs[later], ys[later], grown, min_r).any(axis=0)]] = False
        size = max(FIRST_WAVE, 2 * len(acc))
    return instances, seed_scores
