"""Step 4, first part: join the fragments that joints missing from both split apart.

A tree skeleton falls apart where a joint is missing (a hand whose wrist is not seen becomes five
fingers). `gap_paths` lists, once per skeleton, every chain of 2..MERGE_MAX_HOPS bones a join may
bridge; `merge_fragments` joins instances along them (the rule is in its docstring).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from pifhands._util.arrays import row_nanmedian
from pifhands.decoder.config import MERGE_MAX_HOPS
from pifhands.decoder.skeleton import SkeletonTables, hop_distances


class GapPaths(NamedTuple):
    """Every ordered joint pair (u, v) 2..max_hops bones apart, with the joints inside its path."""

    u: np.ndarray      # (P,) int64
    v: np.ndarray      # (P,) int64
    inner: np.ndarray  # (P, K) float32 mask of the path's inner joints
    length: np.ndarray  # (P,) the path's length in the reference pose


def gap_paths(skeleton: SkeletonTables, max_hops: int = MERGE_MAX_HOPS) -> GapPaths:
    """The skeleton's gap paths (computed once per skeleton: decoders are built per image, the paths are not)."""
    return _gap_paths_of(skeleton.n_keypoints, tuple(map(tuple, skeleton.bones.tolist())),
                         tuple(skeleton.ref_len.tolist()), max_hops)


@functools.lru_cache(maxsize=32)
def _gap_paths_of(n: int, bone_pairs: tuple[tuple[int, int], ...], lengths: tuple[float, ...],
                  max_hops: int) -> GapPaths:
    out = _gap_paths(n, np.asarray(bone_pairs, dtype=np.int64).reshape(-1, 2), np.asarray(lengths), max_hops)
    for a in out:
        a.flags.writeable = False
    return out


def _gap_paths(n: int, bones: np.ndarray, lengths: np.ndarray, max_hops: int) -> GapPaths:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    if len(bones) == 0:
        return GapPaths(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, n), np.float32), np.zeros(0))
    w = coo_matrix((np.r_[lengths, lengths], (np.r_[bones[:, 0], bones[:, 1]], np.r_[bones[:, 1], bones[:, 0]])),
                   shape=(n, n)).tocsr()
    dist, pred = shortest_path(w, directed=False, return_predecessors=True)
    hops = hop_distances(n, bones)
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
    return GapPaths(np.array(us, np.int64), np.array(vs, np.int64), np.array(inner, np.float32).reshape(-1, n),
                    np.array(length))


def merge_fragments(data: np.ndarray, scales: np.ndarray, skeleton: SkeletonTables, gaps: GapPaths,
                    max_instances: int, slack: float) -> tuple[np.ndarray, np.ndarray]:
    """Join instances that joints missing from both split apart; (N', K, 3) keypoints and (N', K) scales.

    Fragments A and B (no keypoint type in common) join when a joint u of A and a joint v of
    B are linked in the skeleton by a path of at most MERGE_MAX_HOPS bones whose inner joints
    neither has, and |u - v| is at most `slack` times the reference pose's length of that path
    scaled to the fragments' own bone lengths. A fragment whose candidate partners could not all
    be one instance (two of them share a keypoint type) joins none: in a crowd the pieces of two
    people stay apart rather than join crosswise. Candidates join best ratio first. Only the
    `max_instances` strongest instances take part; the instances joined into another are dropped.
    """
    rank = (data[:, :, 2] * skeleton.weights).sum(axis=1)
    part = np.argsort(-rank, kind="stable")[:max_instances]
    found = data[part, :, 2] > 0
    xy = data[part, :, :2]
    if len(part) < 2 or len(gaps.u) == 0:
        return data, scales
    frag_scale = _fragment_scales(found, xy, skeleton)
    ci, cj, rel = _candidate_joins(found, xy, frag_scale, gaps, slack)
    ok = _unambiguous(ci, cj, found)
    if not ok.any():
        return data, scales
    rel, ci, cj = rel[ok], ci[ok], cj[ok]
    order = np.lexsort((cj, ci, rel))  # best ratio first
    data, scales = data.copy(), scales.copy()
    joined = _join(data, scales, part, found, rank[part], zip(ci[order].tolist(), cj[order].tolist()))
    keep = np.ones(len(data), dtype=bool)
    keep[part[joined]] = False
    return data[keep], scales[keep]


def _fragment_scales(found: np.ndarray, xy: np.ndarray, skeleton: SkeletonTables) -> np.ndarray:
    """Per fragment, the median ratio of its bone lengths to the reference pose's (NaN without a bone)."""
    b0, b1 = skeleton.bones[:, 0], skeleton.bones[:, 1]
    both = found[:, b0] & found[:, b1]
    ratio = np.where(both, np.linalg.norm(xy[:, b0] - xy[:, b1], axis=2) / skeleton.ref_len[None], np.nan)
    return row_nanmedian(ratio)


def _box_gaps_within(found: np.ndarray, xy: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """(n, n): the bounding boxes of two fragments are at most `reach` apart (NaN reach: never)."""
    x, y = xy[:, :, 0], xy[:, :, 1]
    x0, x1 = np.where(found, x, np.inf).min(axis=1), np.where(found, x, -np.inf).max(axis=1)
    y0, y1 = np.where(found, y, np.inf).min(axis=1), np.where(found, y, -np.inf).max(axis=1)
    gx = np.maximum(0.0, np.maximum(x0[None, :] - x1[:, None], x0[:, None] - x1[None, :]))
    gy = np.maximum(0.0, np.maximum(y0[None, :] - y1[:, None], y0[:, None] - y1[None, :]))
    with np.errstate(invalid="ignore"):
        return gx * gx + gy * gy <= (reach * (1.0 + 1e-9)) ** 2


def _candidate_joins(found: np.ndarray, xy: np.ndarray, frag_scale: np.ndarray, gaps: GapPaths,
                     slack: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (fragment i, fragment j, gap path) that passes the rule: i, j and the distance ratio."""
    found_f = found.astype(np.float32)
    free = (found_f @ gaps.inner.T) == 0          # (n, P): no inner joint
    ends_u = found[:, gaps.u] & free
    ends_v = found[:, gaps.v] & free
    # pairs with no keypoint type in common and at least one free path between them
    disjoint = (found_f @ found_f.T) == 0
    np.fill_diagonal(disjoint, False)
    linked = (ends_u.astype(np.float32) @ ends_v.T.astype(np.float32)) > 0
    # and whose bounding boxes are near enough for the longest path to bridge (a lower bound
    # of every end-to-end distance; pairs of two unscaled lone joints never pass)
    reach = slack * np.fmax(frag_scale[:, None], frag_scale[None, :]) * gaps.length.max()
    pi, pj = np.nonzero(disjoint & linked & _box_gaps_within(found, xy, reach))
    q, g = np.nonzero(ends_u[pi] & ends_v[pj])
    ci, cj = pi[q], pj[q]
    d = np.linalg.norm(xy[ci, gaps.u[g]] - xy[cj, gaps.v[g]], axis=1)
    sc = np.fmax(frag_scale[ci], frag_scale[cj])  # the larger scale, or the one that is known
    rel = d / np.maximum(sc * gaps.length[g], 1e-9)
    ok = rel <= slack  # NaN scale (two lone joints) never passes
    return ci[ok], cj[ok], rel[ok]


def _unambiguous(ci: np.ndarray, cj: np.ndarray, found: np.ndarray) -> np.ndarray:
    """Per candidate: neither fragment has candidate partners that share a keypoint type."""
    n = len(found)
    partner = np.zeros((n, n), dtype=np.float32)
    partner[ci, cj] = 1.0
    partner[cj, ci] = 1.0
    ambiguous = ((partner @ found.astype(np.float32)) > 1).any(axis=1)
    return ~ambiguous[ci] & ~ambiguous[cj]


def _join(data: np.ndarray, scales: np.ndarray, part: np.ndarray, found: np.ndarray, rank: np.ndarray,
          candidates) -> np.ndarray:
    """Join candidate pairs in order, in place: the stronger fragment takes the other's joints.

    A pair whose fragments were joined before joins their current hosts, unless those now share
    a keypoint type. Returns, per fragment, whether it was joined into another.
    """
    n = len(part)
    found, r = found.copy(), rank.copy()
    alive = np.ones(n, dtype=bool)
    host = np.arange(n)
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
    return ~alive

