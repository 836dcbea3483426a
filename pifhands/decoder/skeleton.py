"""What the decoder computes once per keypoint model: bone arrays, adjacency, hop distances, bone lengths."""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pifhands.skeletons import KeypointModel


def hop_distances(n: int, bones) -> np.ndarray:
    """(K, K) number of bones between every two joints (inf when not connected)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    b = np.asarray(bones, dtype=np.int64).reshape(-1, 2)
    # dense graphs (cycles) take Floyd-Warshall, which needs CSR
    graph = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n)).tocsr()
    return shortest_path(graph, directed=False, unweighted=True)


class RootedTrees(NamedTuple):
    """Per root joint r, the bones of r's piece of the skeleton directed away from r, nearest first:
    rows `start[r]:start[r] + count[r]` of the other arrays (on a skeleton with cycles, a spanning tree)."""

    start: np.ndarray  # (K,) int64
    count: np.ndarray  # (K,) int64
    src: np.ndarray    # joint nearer to the root
    dst: np.ndarray    # joint farther from it
    out: np.ndarray    # CAF group of the connection src -> dst: 2 * bone + (0 forward, 1 backward)
    back: np.ndarray   # and of the reverse connection dst -> src
    depth: np.ndarray  # bones from the root to dst


def rooted_trees(n: int, adjacency) -> RootedTrees:
    """Breadth-first trees from every joint (see `RootedTrees`)."""
    rows: list[tuple[int, int, int, int, int]] = []
    start, count = [], []
    for root in range(n):
        start.append(len(rows))
        depth = {root: 0}
        queue = [root]
        for j in queue:
            for bi, other, forward in adjacency[j]:
                if other not in depth:
                    depth[other] = depth[j] + 1
                    queue.append(other)
                    rows.append((j, other, 2 * bi + (0 if forward else 1),
                                 2 * bi + (1 if forward else 0), depth[other]))
        count.append(len(rows) - start[-1])
    cols = np.array(rows, dtype=np.int64).reshape(-1, 5).T
    return RootedTrees(np.array(start, dtype=np.int64), np.array(count, dtype=np.int64), *cols)


def is_forest(n: int, bones: np.ndarray) -> bool:
    """True when the bones form no cycle: n joints in c connected pieces are joined by n - c bones at most."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    b = np.asarray(bones, dtype=np.int64).reshape(-1, 2)
    if (b[:, 0] == b[:, 1]).any():
        return False
    pieces, _ = connected_components(coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n)), directed=False)
    return len(b) == n - pieces


@dataclass(frozen=True, eq=False)
class SkeletonTables:
    """A keypoint model as the decoder reads it (arrays; nothing here changes per image).

    `adjacency[j]` lists the (bone index, other joint, forward?) triples of joint j; `ref_len`
    is each bone's length in the reference pose; `is_forest` says that no two joints are linked
    by more than one chain of bones (no cycles, no doubled bones); `trees` holds the skeleton as
    seen from each joint (see `RootedTrees`).
    """

    name: str
    n_keypoints: int
    bones: np.ndarray       # (B, 2) int64
    weights: np.ndarray     # (K,) score weights
    pose: np.ndarray        # (K, 2) reference pose
    adjacency: tuple[tuple[tuple[int, int, bool], ...], ...]
    hops: np.ndarray        # (K, K)
    ref_len: np.ndarray     # (B,)
    is_forest: bool
    trees: RootedTrees

    @classmethod
    def of(cls, model: KeypointModel) -> "SkeletonTables":
        bones = np.asarray(model.bones, dtype=np.int64).reshape(-1, 2)
        pose = np.asarray(model.pose, dtype=np.float64)
        adjacency: list[list[tuple[int, int, bool]]] = [[] for _ in range(model.n_keypoints)]
        for bi, (a, b) in enumerate(model.bones):
            adjacency[a].append((bi, b, True))
            adjacency[b].append((bi, a, False))
        ref_len = np.maximum(np.linalg.norm(pose[bones[:, 0]] - pose[bones[:, 1]], axis=1), 1e-9)
        adjacency = tuple(tuple(a) for a in adjacency)
        return cls(model.name, model.n_keypoints, bones, np.asarray(model.score_weights, dtype=np.float64), pose,
                   adjacency, hop_distances(model.n_keypoints, model.bones), ref_len,
                   is_forest(model.n_keypoints, bones), rooted_trees(model.n_keypoints, adjacency))
