"""The greedy composite-field decoder: seeds from CIF, growth along CAF with reverse matching.

Input: decoded fields in pixels (see `pifhands.fields.meta`). Output: a list of `Annotation`s
whose keypoints hold (x, y, confidence), best first.

Steps:
1. CIF cells above `cif_threshold` vote with their confidence into a high-resolution map per
   keypoint type (a small Gaussian splat around each predicted position).
2. Seeds are those votes whose map value at their own position exceeds `seed_threshold`; one seed
   per type and map cell is kept, and seeds are visited from the strongest down.
3. A seed that falls on a keypoint already claimed by an earlier instance (same type, within its
   occupancy radius) is skipped; otherwise it starts a new instance that grows along the bones:
   the strongest frontier joint connects first. A connection picks the CAF vectors whose source
   end lies near the joint (weighted by confidence and a Gaussian of the distance), takes their
   destination end, optionally refines it with nearby CIF votes, and — with reverse matching —
   accepts it only if the reverse association from there leads back to the joint.
   A new joint's confidence is sqrt(connection score x CIF map value there); growth continues
   from every joint found, weakest last.
4. Fragment merging (`merge_fragments`): where a joint is missing, a tree skeleton falls apart
   (a hand whose wrist is not seen becomes five fingers). Two instances without a keypoint type
   in common join when they hold two joints linked by a chain of at most MERGE_MAX_HOPS bones
   through joints missing from both, no farther apart than the reference pose allows
   (`merge_slack` times the chain's length, scaled to the fragments' own bones), unless one of
   them has candidate partners that cannot all be one instance (in a crowd, pieces of two
   people stay apart rather than join crosswise).
   Keypoint NMS: a keypoint that sits on the same-type keypoint of a higher-scoring instance
   loses its confidence. `keypoint_threshold` then zeroes low confidences (coordinates stay).
   The instance score is the score-weighted mean confidence over the keypoints that should be
   in the image: those found inside it, plus missing ones whose nearest found joint along the
   skeleton is inside it (joints reached off-frame through the association field count as
   found). A person cut by the image border is not punished for its missing half; a fragment
   of a visible hand is. With fewer than FIT_MIN_JOINTS confident joints the score is scaled by
   n / FIT_MIN_JOINTS. Instances below `instance_threshold` are dropped.
5. With `force_complete`, joints never reached are placed where the model's reference pose,
   fitted (rotation, scale, shift) to the found joints, puts them, with confidence 0.
"""
from __future__ import annotations

import functools
import heapq
import math
import time
from dataclasses import dataclass, asdict, replace
from typing import Any

import numpy as np

from pifhands.annotations.sample import Annotation
from pifhands.skeletons import KeypointModel, get_model


#: the score of an instance with fewer confident joints is scaled by n / FIT_MIN_JOINTS
FIT_MIN_JOINTS = 4
#: fragments join across at most this many bones of joints missing from both
MERGE_MAX_HOPS = 5


@dataclass(frozen=True)
class DecoderConfig:
    """Decoder knobs; see the module docstring and the README for what each one does."""

    seed_threshold: float = 0.2
    instance_threshold: float = 0.15
    keypoint_threshold: float = 0.15
    cif_threshold: float = 0.1
    caf_threshold: float = 0.1
    hr_upsample: int = 1
    vote_norm: float = 6.0
    min_sigma: float = 1.0
    occupancy_min_radius: float = 4.0
    reverse_match: bool = True
    refine_with_cif: bool = True
    nms: bool = True
    force_complete: bool = False
    max_instances: int = 100
    merge_fragments: bool = True
    merge_slack: float = 1.5

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def updated(self, **changes: Any) -> "DecoderConfig":
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


@dataclass
class _Votes:
    """CIF cells above threshold: type, x, y, confidence."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    c: np.ndarray


#: cells of the index grid carry a border of PAD cells so that neighbourhood lookups need no bounds checks
PAD = 2


def _cell_key(group: int, x: float, y: float, stride: int, gh: int, gw: int) -> int:
    """Index key of the (padded) field cell nearest to (x, y); positions off the grid go to its border."""
    ci = int(math.floor(y / stride + 0.5))
    cj = int(math.floor(x / stride + 0.5))
    ci = 0 if ci < 0 else (gh - 1 if ci >= gh else ci)
    cj = 0 if cj < 0 else (gw - 1 if cj >= gw else cj)
    return (group * (gh + 2 * PAD) + ci + PAD) * (gw + 2 * PAD) + cj + PAD


def _neighbour_offsets(gw: int, reach: int) -> tuple[int, ...]:
    row = gw + 2 * PAD
    return tuple(di * row + dj for di in range(-reach, reach + 1) for dj in range(-reach, reach + 1))


def _index_by_cell(rows: np.ndarray, group: np.ndarray, x: np.ndarray, y: np.ndarray, stride: int,
                   gh: int, gw: int) -> dict[int, list[list[float]]]:
    """Rows keyed by (group, nearest field cell of (x, y)) as in `_cell_key`, as lists for fast lookups."""
    ci = np.clip(np.floor(y / stride + 0.5), 0, gh - 1).astype(np.int64)
    cj = np.clip(np.floor(x / stride + 0.5), 0, gw - 1).astype(np.int64)
    keys = (group.astype(np.int64) * (gh + 2 * PAD) + ci + PAD) * (gw + 2 * PAD) + cj + PAD
    order = np.argsort(keys, kind="stable")
    keys = keys[order]
    as_lists = rows[order].tolist()
    uniq, starts = np.unique(keys, return_index=True)
    ends = np.append(starts[1:], len(keys))
    return {k: as_lists[a:b] for k, a, b in zip(uniq.tolist(), starts.tolist(), ends.tolist())}


def _hop_distances(n: int, bones) -> np.ndarray:
    """(K, K) number of bones between every two joints (inf when not connected)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    b = np.asarray(bones, dtype=np.int64).reshape(-1, 2)
    graph = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n))
    return shortest_path(graph, directed=False, unweighted=True)


@dataclass
class Grown:
    """Instances grown from one image's seeds (steps 1-3), before scoring and thresholds.

    Seeds are visited from the strongest down, and a seed's growth depends only on the instances
    grown before it. Where the visiting order is by seed score alone (`monotone`; true when all
    score weights are equal), a decoding at a higher seed threshold visits exactly a prefix of
    these seeds and grows the same instances: `prefix(t)` of them.
    """

    instances: list[tuple[np.ndarray, np.ndarray]]
    seed_scores: list[float]
    seed_threshold: float
    monotone: bool
    extent: tuple[float, float]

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


@functools.lru_cache(maxsize=32)
def _gap_paths_of(n: int, bone_pairs: tuple[tuple[int, int], ...], lengths: tuple[float, ...], max_hops: int):
    """`_gap_paths` once per skeleton: decoders are built per image (`decode`), the paths are not."""
    out = _gap_paths(n, np.asarray(bone_pairs, dtype=np.int64).reshape(-1, 2), np.asarray(lengths), max_hops)
    for a in out:
        a.flags.writeable = False
    return out


def _gap_paths(n: int, bones: np.ndarray, lengths: np.ndarray, max_hops: int):
    """Every ordered joint pair 2..max_hops bones apart: ends u, v, inner-joint mask (P, n), path length."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    if len(bones) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, n), np.float32), np.zeros(0)
    w = coo_matrix((np.r_[lengths, lengths], (np.r_[bones[:, 0], bones[:, 1]], np.r_[bones[:, 1], bones[:, 0]])),
                   shape=(n, n)).tocsr()
    dist, pred = shortest_path(w, directed=False, return_predecessors=True)
    hops = _hop_distances(n, bones)
    us, vs, inner, length = [], [], [], []
    for u in range(n):
        for v in range(n):
            if u == v or not (2 <= hops[u, v] <= max_hops) or not np.isfinite(dist[u, v]):
                continue
            mask = np.zeros(n, np.float32)
            k = pred[u, v]
            while k != u:
                mask[k] = 1.0
                k = pred[u, k]
            us.append(u)
            vs.append(v)
            inner.append(mask)
            length.append(dist[u, v])
    return np.array(us, np.int64), np.array(vs, np.int64), np.array(inner, np.float32).reshape(-1, n), np.array(length)


class CompositeFieldDecoder:
    """Decode CIF/CAF fields of one image into instances of a keypoint model."""

    def __init__(self, model: KeypointModel | str, stride: int = 8, config: DecoderConfig = DecoderConfig()):
        self.model = get_model(model)
        self.stride = stride
        self.config = config
        self.bones = np.asarray(self.model.bones, dtype=np.int64).reshape(-1, 2)
        self.weights = np.asarray(self.model.score_weights, dtype=np.float64)
        self.pose = np.asarray(self.model.pose, dtype=np.float64)
        # adjacency: for each joint the (bone index, other joint, forward?) triples
        self.adjacency: list[list[tuple[int, int, bool]]] = [[] for _ in range(self.model.n_keypoints)]
        for bi, (a, b) in enumerate(self.model.bones):
            self.adjacency[a].append((bi, b, True))
            self.adjacency[b].append((bi, a, False))
        self.hops = _hop_distances(self.model.n_keypoints, self.model.bones)
        self._ref_len = np.maximum(np.linalg.norm(self.pose[self.bones[:, 0]] - self.pose[self.bones[:, 1]], axis=1), 1e-9)
        self._gap_u, self._gap_v, self._gap_inner, self._gap_len = _gap_paths_of(
            self.model.n_keypoints, tuple(map(tuple, self.bones.tolist())), tuple(self._ref_len.tolist()),
            MERGE_MAX_HOPS)
        self.last_timing: dict[str, float] = {}

    # ---- preprocessing ------------------------------------------------
    def _hr_map(self, cif: np.ndarray) -> tuple[np.ndarray, float, _Votes]:
        cfg = self.config
        k, _, gh, gw = cif.shape
        cell = self.stride / cfg.hr_upsample
        hh, hw = (gh - 1) * cfg.hr_upsample + 1, (gw - 1) * cfg.hr_upsample + 1
        flat = np.flatnonzero(cif[:, 0] > cfg.cif_threshold)
        t, rest = np.divmod(flat, gh * gw)
        i, j = np.divmod(rest, gw)
        c = cif[t, 0, i, j].astype(np.float64)
        x = cif[t, 1, i, j].astype(np.float64)
        y = cif[t, 2, i, j].astype(np.float64)
        b = np.maximum(cif[t, 3, i, j].astype(np.float64), cfg.min_sigma)
        # 3x3 splat around the nearest high-resolution cell
        hx, hy = x / cell, y / cell
        cx0, cy0 = np.round(hx), np.round(hy)
        offs = np.array([-1.0, 0.0, 1.0])
        ox = (cx0[:, None, None] + offs[None, None, :])
        oy = (cy0[:, None, None] + offs[None, :, None])
        sig = (np.maximum(b, cell) / cell)[:, None, None]
        w = np.exp(-0.5 * (((ox - hx[:, None, None]) ** 2) + ((oy - hy[:, None, None]) ** 2)) / sig ** 2)
        w = w * (c / cfg.vote_norm)[:, None, None]
        ox = np.broadcast_to(ox, w.shape).reshape(-1)
        oy = np.broadcast_to(oy, w.shape).reshape(-1)
        tt = np.broadcast_to(t[:, None, None], w.shape).reshape(-1)
        w = w.reshape(-1)
        inside = (ox >= 0) & (ox < hw) & (oy >= 0) & (oy < hh)
        flat = (tt[inside] * hh + oy[inside].astype(np.int64)) * hw + ox[inside].astype(np.int64)
        hr = np.asarray(np.bincount(flat, weights=w[inside], minlength=k * hh * hw), dtype=np.float64).reshape(k, hh, hw)
        np.minimum(hr, 1.0, out=hr)
        return hr, cell, _Votes(t, x, y, c)

    def _seeds(self, hr: np.ndarray, cell: float, votes: _Votes) -> list[tuple[float, int, float, float]]:
        k, hh, hw = hr.shape
        types, x, y = votes.t.astype(np.int64), votes.x, votes.y
        if len(types) == 0:
            return []
        ix = np.clip(np.round(x / cell), 0, hw - 1).astype(np.int64)
        iy = np.clip(np.round(y / cell), 0, hh - 1).astype(np.int64)
        score = hr[types, iy, ix]
        keep = score > self.config.seed_threshold
        types, x, y, score, ix, iy = types[keep], x[keep], y[keep], score[keep], ix[keep], iy[keep]
        # one seed per (type, high-resolution cell): the strongest
        key = (types * hh + iy) * hw + ix
        order = np.lexsort((-score, key))
        _, first = np.unique(key[order], return_index=True)
        sel = order[first]
        rank = score[sel] * self.weights[types[sel]]
        sel = sel[np.argsort(-rank, kind="stable")]
        return list(zip(score[sel].tolist(), types[sel].tolist(), x[sel].tolist(), y[sel].tolist()))

    def _caf_index(self, caf: np.ndarray) -> dict[int, list[list[float]]]:
        """Association candidates keyed by (bone, direction, source-end cell).

        Entries are the CAF rows (c, x1, y1, x2, y2, b1, b2, s1, s2); a row is filed twice, under
        its first end's cell for the forward direction and its second end's for the backward one.
        """
        cfg = self.config
        gh, gw = caf.shape[2:]
        flat = np.flatnonzero(caf[:, 0] > cfg.caf_threshold)
        bi, rest = np.divmod(flat, gh * gw)
        i, j = np.divmod(rest, gw)
        if len(bi) == 0:
            return {}
        vals = caf[bi, :, i, j].astype(np.float64)  # (N, 9)
        vals[:, 5:7] = np.maximum(vals[:, 5:7], cfg.min_sigma)
        n = len(bi)
        x = np.concatenate([vals[:, 1], vals[:, 3]])
        y = np.concatenate([vals[:, 2], vals[:, 4]])
        group = np.concatenate([2 * bi, 2 * bi + 1])
        ci = np.clip(np.floor(y / self.stride + 0.5), 0, gh - 1).astype(np.int64)
        cj = np.clip(np.floor(x / self.stride + 0.5), 0, gw - 1).astype(np.int64)
        keys = (group * (gh + 2 * PAD) + ci + PAD) * (gw + 2 * PAD) + cj + PAD
        order = np.argsort(keys, kind="stable")
        keys = keys[order]
        rows = vals.tolist()
        filed = [rows[r] for r in (order % n).tolist()]
        uniq, starts = np.unique(keys, return_index=True)
        ends = np.append(starts[1:], len(keys))
        return {k: filed[a:b] for k, a, b in zip(uniq.tolist(), starts.tolist(), ends.tolist())}

    # ---- growth ---------------------------------------------------------
    #: CAF row columns (src x, src y, src b, dst x, dst y, dst b, dst s) per direction
    _FORWARD = (1, 2, 5, 3, 4, 6, 8)
    _BACKWARD = (3, 4, 6, 1, 2, 5, 7)

    def _connect(self, index: dict, key_base: int, x: float, y: float, sigma_floor: float,
                 grid: tuple[int, int], average: bool) -> tuple[float, float, float, float]:
        """Best association from (x, y): (score, dst x, dst y, dst scale); score 0 if none.

        `key_base` is 2 * bone + direction (0 forward, 1 backward). With `average`, the
        destination is the weighted mean over the associations that agree with the best one;
        otherwise the best one's destination.
        """
        gh, gw = grid
        key = _cell_key(key_base, x, y, self.stride, gh, gw)
        offsets = self._near1 if 3.0 * sigma_floor <= 1.5 * self.stride else self._near2
        get = index.get
        cands = []
        for off in offsets:
            rows = get(key + off)
            if rows:
                cands.extend(rows)
        if not cands:
            return 0.0, 0.0, 0.0, 0.0
        isx, isy, isb, idx, idy, idb, ids = self._BACKWARD if key_base & 1 else self._FORWARD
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

    def _refine(self, votes: dict, t: int, x: float, y: float, radius: float,
                grid: tuple[int, int]) -> tuple[float, float]:
        """Pull a position towards the CIF votes of its type around it."""
        gh, gw = grid
        key = _cell_key(t, x, y, self.stride, gh, gw)
        r2 = radius * radius
        sw = sx = sy = 0.0
        exp = math.exp
        get = votes.get
        for off in self._near1:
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

    def _grow(self, seed: tuple[float, int, float, float, float], hr: np.ndarray, cell: float,
              votes: dict, index: dict, grid: tuple[int, int]) -> tuple[list, list, list, list]:
        """Grow one instance from a seed; returns per-joint x, y, confidence, scale lists."""
        cfg = self.config
        hh, hw = hr.shape[1:]
        k = self.model.n_keypoints
        xs, ys, cs, ss = [0.0] * k, [0.0] * k, [0.0] * k, [0.0] * k
        score0, start, x0, y0, s0 = seed
        xs[start], ys[start], cs[start], ss[start] = x0, y0, score0, s0
        frontier: list[tuple[float, int, int, int, bool]] = []
        adjacency = self.adjacency
        min_sigma = cfg.min_sigma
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
            score, nx, ny, nscale = self._connect(index, key_fwd, sx, sy, floor, grid, True)
            if score <= 0.0:
                continue
            nfloor = 0.5 * nscale
            if nfloor < min_sigma:
                nfloor = min_sigma
            if cfg.reverse_match:
                rscore, rx, ry, _ = self._connect(index, key_back, nx, ny, nfloor, grid, False)
                tol = max(3.0 * floor, ss[src], 2.0)
                if rscore <= 0.0 or (rx - sx) ** 2 + (ry - sy) ** 2 > tol * tol:
                    continue
            if cfg.refine_with_cif:
                nx, ny = self._refine(votes, dst, nx, ny, nfloor, grid)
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

    # ---- main -------------------------------------------------------------
    def __call__(self, cif: np.ndarray, caf: np.ndarray) -> list[Annotation]:
        return self.decode(cif, caf)

    def decode(self, cif: np.ndarray, caf: np.ndarray) -> list[Annotation]:
        return self.finish(self.grow(cif, caf))

    def grow(self, cif: np.ndarray, caf: np.ndarray) -> "Grown":
        """Steps 1-3: every instance grown from the seeds above `seed_threshold`, in seed order."""
        cfg = self.config
        cif = np.asarray(cif, dtype=np.float32)
        caf = np.asarray(caf, dtype=np.float32)
        k = self.model.n_keypoints
        if cif.shape[0] != k or caf.shape[0] != len(self.bones):
            raise ValueError(f"fields do not match keypoint model {self.model.name!r}: CIF has {cif.shape[0]} "
                             f"types (expected {k}), CAF has {caf.shape[0]} bones (expected {len(self.bones)})")
        t0 = time.perf_counter()
        grid = cif.shape[2:]
        self._near1 = _neighbour_offsets(grid[1], 1)
        self._near2 = _neighbour_offsets(grid[1], 2)
        hr, cell, votes = self._hr_map(cif)
        seeds = self._seeds(hr, cell, votes)
        vote_index = _index_by_cell(np.stack([votes.x, votes.y, votes.c], axis=1), votes.t, votes.x, votes.y,
                                    self.stride, *grid)
        caf_index = self._caf_index(caf)
        t1 = time.perf_counter()
        # decoded keypoints per type: (x, y, radius^2) of every joint already claimed
        claimed: list[list[tuple[float, float, float]]] = [[] for _ in range(k)]
        instances: list[tuple[np.ndarray, np.ndarray]] = []
        seed_scores: list[float] = []
        min_r = cfg.occupancy_min_radius
        for score, t, x, y in seeds:
            if any((x - px) ** 2 + (y - py) ** 2 < r2 for px, py, r2 in claimed[t]):
                continue
            seed_scale = self._seed_scale(cif, t, x, y)
            if cfg.refine_with_cif:
                x, y = self._refine(vote_index, t, x, y, max(cfg.min_sigma, 0.5 * seed_scale), grid)
            xs, ys, cs, ss = self._grow((score, t, x, y, seed_scale), hr, cell, vote_index, caf_index, grid)
            instances.append((np.array([xs, ys, cs]).T, np.array(ss)))
            seed_scores.append(score)
            for j in range(k):
                if cs[j] > 0.0:
                    r = ss[j] if ss[j] > min_r else min_r
                    claimed[j].append((xs[j], ys[j], r * r))
            if len(instances) >= 4 * cfg.max_instances:
                break
        order = [s for s, _, _, _ in seeds]
        monotone = all(a >= b for a, b in zip(order, order[1:]))
        extent = ((grid[1] - 1) * self.stride, (grid[0] - 1) * self.stride)
        self.last_timing = {"prepare_ms": (t1 - t0) * 1e3, "grow_ms": (time.perf_counter() - t1) * 1e3}
        return Grown(instances, seed_scores, cfg.seed_threshold, monotone, extent)

    def finish(self, grown: "Grown", seed_threshold: float | None = None, keep_all: bool = False) -> list[Annotation]:
        """Steps 4-5 on grown instances; a `seed_threshold` above the one they grew with keeps
        only the instances a decoding at that threshold would have grown (see `Grown.prefix`).

        `keep_all` returns every instance above the thresholds instead of the `max_instances`
        best; everything before that last cut (fragment merging among the `max_instances`
        strongest included) is as in a plain decoding, so cutting the result later gives it.
        """
        t0 = time.perf_counter()
        instances = grown.instances
        if seed_threshold is not None and seed_threshold != grown.seed_threshold:
            instances = instances[:grown.prefix(seed_threshold)]
        annotations = self._finish(instances, grown.extent, keep_all)
        self.last_timing["finish_ms"] = (time.perf_counter() - t0) * 1e3
        return annotations

    def _seed_scale(self, cif: np.ndarray, t: int, x: float, y: float) -> float:
        gh, gw = cif.shape[2:]
        j = min(max(int(round(x / self.stride)), 0), gw - 1)
        i = min(max(int(round(y / self.stride)), 0), gh - 1)
        return float(max(cif[t, 4, i, j], self.config.min_sigma))

    def _finish(self, instances: list[tuple[np.ndarray, np.ndarray]], extent: tuple[float, float],
                keep_all: bool = False) -> list[Annotation]:
        cfg = self.config
        if not instances:
            return []
        data = np.stack([d for d, _ in instances])  # (N, K, 3)
        scales = np.stack([s for _, s in instances])
        if cfg.merge_fragments and len(data) > 1:
            data, scales = self._merge_fragments(data, scales)
        expected_weight, factor, fitted = self._expected(data, extent)
        score = (data[:, :, 2] * self.weights).sum(axis=1) / expected_weight * factor
        order = np.argsort(-score, kind="stable")
        data, scales, fitted = data[order], scales[order], fitted[order]
        expected_weight, factor = expected_weight[order], factor[order]
        if cfg.nms and len(data) > 1:
            self._keypoint_nms(data, scales)
        conf = data[:, :, 2]
        conf[conf < cfg.keypoint_threshold] = 0.0
        score = (conf * self.weights).sum(axis=1) / expected_weight * factor
        keep = np.nonzero(score >= max(cfg.instance_threshold, 1e-12))[0]
        keep = keep[np.argsort(-score[keep], kind="stable")]
        if not keep_all:
            keep = keep[:cfg.max_instances]
        out = []
        for n in keep:
            kps = data[n].copy()
            if cfg.force_complete:
                missing = (kps[:, 0] == 0) & (kps[:, 1] == 0)
                kps[missing, 0] = fitted[n, missing].real
                kps[missing, 1] = fitted[n, missing].imag
            out.append(Annotation(model=self.model.name, keypoints=kps, score=float(score[n]),
                                  extra={"scales": [round(float(s), 3) for s in scales[n]]}))
        return out

    def _merge_fragments(self, data: np.ndarray, scales: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Join instances that joints missing from both split apart (module docstring, step 4).

        Fragments A and B (no keypoint type in common) join when a joint u of A and a joint v of
        B are linked in the skeleton by a path of at most MERGE_MAX_HOPS bones whose inner joints
        neither has, and |u - v| is at most `merge_slack` times the reference pose's length of
        that path scaled to the fragments' own bone lengths. A fragment whose candidate partners
        could not all be one instance (two of them share a keypoint type) joins none: in a crowd
        the pieces of two people stay apart rather than join crosswise. Candidates join best
        ratio first. Only the `max_instances` strongest instances take part.
        """
        n_all = len(data)
        rank = (data[:, :, 2] * self.weights).sum(axis=1)
        part = np.argsort(-rank, kind="stable")[: self.config.max_instances]
        found_all = data[:, :, 2] > 0
        found = found_all[part]
        xy = data[part, :, :2]
        n = len(part)
        if n < 2 or len(self._gap_u) == 0:
            return data, scales
        # per-fragment scale: median ratio of its bone lengths to the reference pose's
        b0, b1 = self.bones[:, 0], self.bones[:, 1]
        both = found[:, b0] & found[:, b1]
        ratio = np.where(both, np.linalg.norm(xy[:, b0] - xy[:, b1], axis=2) / self._ref_len[None], np.nan)
        frag_scale = np.full(n, np.nan)
        have = both.any(axis=1)
        if have.any():
            frag_scale[have] = np.nanmedian(ratio[have], axis=1)
        found_f = found.astype(np.float32)
        free = (found_f @ self._gap_inner.T) == 0          # (n, P): no inner joint
        ends_u = found[:, self._gap_u] & free
        ends_v = found[:, self._gap_v] & free
        # pairs with no keypoint type in common and at least one free path between them
        disjoint = (found_f @ found_f.T) == 0
        np.fill_diagonal(disjoint, False)
        linked = (ends_u.astype(np.float32) @ ends_v.T.astype(np.float32)) > 0
        # and whose bounding boxes are near enough for the longest path to bridge (a lower bound
        # of every end-to-end distance; pairs of two unscaled lone joints never pass)
        x, y = xy[:, :, 0], xy[:, :, 1]
        x0, x1 = np.where(found, x, np.inf).min(axis=1), np.where(found, x, -np.inf).max(axis=1)
        y0, y1 = np.where(found, y, np.inf).min(axis=1), np.where(found, y, -np.inf).max(axis=1)
        gx = np.maximum(0.0, np.maximum(x0[None, :] - x1[:, None], x0[:, None] - x1[None, :]))
        gy = np.maximum(0.0, np.maximum(y0[None, :] - y1[:, None], y0[:, None] - y1[None, :]))
        reach = self.config.merge_slack * np.fmax(frag_scale[:, None], frag_scale[None, :]) * self._gap_len.max()
        with np.errstate(invalid="ignore"):
            near = gx * gx + gy * gy <= (reach * (1.0 + 1e-9)) ** 2
        pi, pj = np.nonzero(disjoint & linked & near)
        if len(pi) == 0:
            return data, scales
        q, g = np.nonzero(ends_u[pi] & ends_v[pj])
        ci, cj = pi[q], pj[q]
        d = np.linalg.norm(xy[ci, self._gap_u[g]] - xy[cj, self._gap_v[g]], axis=1)
        sc = np.fmax(frag_scale[ci], frag_scale[cj])  # the larger scale, or the one that is known
        rel = d / np.maximum(sc * self._gap_len[g], 1e-9)
        ok = rel <= self.config.merge_slack  # NaN scale (two lone joints) never passes
        rel, ci, cj = rel[ok], ci[ok], cj[ok]
        # ambiguous pieces stay apart: a fragment whose candidate partners could not all belong
        # to one instance (two of them share a keypoint type) joins none of them
        partner = np.zeros((n, n), dtype=np.float32)
        partner[ci, cj] = 1.0
        partner[cj, ci] = 1.0
        ambiguous = ((partner @ found_f) > 1).any(axis=1)
        ok = ~ambiguous[ci] & ~ambiguous[cj]
        if not ok.any():
            return data, scales
        rel, ci, cj = rel[ok], ci[ok], cj[ok]
        order = np.lexsort((cj, ci, rel))  # best ratio first
        candidates = zip(ci[order].tolist(), cj[order].tolist())
        alive = np.ones(n, dtype=bool)
        host = np.arange(n)
        data, scales = data.copy(), scales.copy()
        r = rank[part].copy()
        for i, j in candidates:
            while not alive[i]:  # follow earlier merges to the fragments' current hosts
                i = host[i]
            while not alive[j]:
                j = host[j]
            if i == j or (found[i] & found[j]).any():
                continue
            if r[j] > r[i]:
                i, j = j, i
            take = found[j]
            data[part[i], take] = data[part[j], take]
            scales[part[i], take] = scales[part[j], take]
            found[i] |= take
            r[i] += r[j]
            alive[j] = False
            host[j] = i
        keep = np.ones(n_all, dtype=bool)
        keep[part[~alive]] = False
        return data[keep], scales[keep]

    def _expected(self, data: np.ndarray, extent: tuple[float, float]):
        """Per instance: score weight of the joints that should be in the image, a small-instance
        factor, and the fitted reference pose (see the module docstring)."""
        # every joint reached has a position, also off-frame ones whose confidence is ~0 (there is
        # no CIF evidence outside the image)
        found = data[:, :, 2] > 0
        reliable = data[:, :, 2] > 1e-3
        width, height = extent
        x, y = data[:, :, 0], data[:, :, 1]
        inside = found & (x >= 0) & (x <= width) & (y >= 0) & (y <= height)
        # a missing joint is expected in the image when the found joint nearest to it along the
        # skeleton is (an arm that leaves the frame takes its hand along; a finger does not)
        hops = np.where(found[:, None, :], self.hops[None], np.inf)  # (N, K, K): joint -> found joint
        nearest = np.argmin(hops, axis=2)  # (N, K)
        expected = np.take_along_axis(inside, nearest, axis=1)
        expected |= inside
        weight = np.maximum((expected * self.weights).sum(axis=1), 1e-9)
        factor = np.minimum(1.0, reliable.sum(axis=1) / FIT_MIN_JOINTS)
        return weight, factor, self._fit_pose(data, found)

    def _fit_pose(self, data: np.ndarray, found: np.ndarray) -> np.ndarray:
        """(N, K) complex positions of the reference pose fitted (rotation, scale, shift) to the found joints.

        Instances with fewer than two joints get their found positions and NaN elsewhere.
        """
        p = self.pose[:, 0] + 1j * self.pose[:, 1]  # (K,)
        q = data[:, :, 0] + 1j * data[:, :, 1]  # (N, K)
        m = found.astype(np.float64)
        n = np.maximum(m.sum(axis=1, keepdims=True), 1.0)
        pc = (m * p).sum(axis=1, keepdims=True) / n
        qc = (m * q).sum(axis=1, keepdims=True) / n
        num = (m * (q - qc) * np.conj(p - pc)).sum(axis=1, keepdims=True)
        den = (m * np.abs(p - pc) ** 2).sum(axis=1, keepdims=True)
        a = np.where(den > 0, num / np.maximum(den, 1e-12), 0.0)
        fitted = a * (p - pc) + qc
        few = found.sum(axis=1) < 2
        fitted[few] = np.where(found[few], q[few], np.nan + 0j)
        return np.where(found, q, fitted)

    def _keypoint_nms(self, data: np.ndarray, scales: np.ndarray) -> None:
        """Zero keypoints that sit on the same-type keypoint of a higher-scoring instance (in place)."""
        conf = data[:, :, 2]
        alive = conf > 0  # (N, K); suppressed keypoints still suppress lower ones, as they stand
        radius2 = np.maximum(scales, self.config.occupancy_min_radius) ** 2
        suppressed = np.zeros_like(alive)
        for t in np.nonzero(alive.sum(axis=0) > 1)[0]:
            idx = np.nonzero(alive[:, t])[0]  # instances holding type t, best first
            xy = data[idx, t, :2]
            d2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(axis=2)  # [j, i]
            near = np.tril(d2 < radius2[idx, t][None, :], k=-1)  # i ranks above j and covers it
            suppressed[idx[near.any(axis=1)], t] = True
        conf[suppressed] = 0.0


def decode(cif: np.ndarray, caf: np.ndarray, model: KeypointModel | str, config: DecoderConfig = DecoderConfig(),
           stride: int = 8) -> list[Annotation]:
    """Decode one image's fields (see CompositeFieldDecoder)."""
    return CompositeFieldDecoder(model, stride, config).decode(cif, caf)
