"""What the decoder computes once per keypoint model: bone arrays, adjacency, hop distances, bone lengths."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pifhands.skeletons import KeypointModel


def hop_distances(n: int, bones) -> np.ndarray:
    """(K, K) number of bones between every two joints (inf when not connected)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    b = np.asarray(bones, dtype=np.int64).reshape(-1, 2)
    graph = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n)).tocsr()  # dense graphs (cycles) take Floyd-Warshall, which needs CSR
    return shortest_path(graph, directed=False, unweighted=True)


@dataclass(frozen=True, eq=False)
class SkeletonTables:
    """A keypoint model as the decoder reads it (arrays; nothing here changes per image).

    `adjacency[j]` lists the (bone index, other joint, forward?) triples of joint j; `ref_len`
    is each bone's length in the reference pose.
    """

    name: str
    n_keypoints: int
    bones: np.ndarray       # (B, 2) int64
    weights: np.ndarray     # (K,) score weights
    pose: np.ndarray        # (K, 2) reference pose
    adjacency: tuple[tuple[tuple[int, int, bool], ...], ...]
    hops: np.ndarray        # (K, K)
    ref_len: np.ndarray     # (B,)

    @classmethod
    def of(cls, model: KeypointModel) -> "SkeletonTables":
        bones = np.asarray(model.bones, dtype=np.int64).reshape(-1, 2)
        pose = np.asarray(model.pose, dtype=np.float64)
        adjacency: list[list[tuple[int, int, bool]]] = [[] for _ in range(model.n_keypoints)]
        for bi, (a, b) in enumerate(model.bones):
            adjacency[a].append((bi, b, True))
            adjacency[b].append((bi, a, False))
        ref_len = np.maximum(np.linalg.norm(pose[bones[:, 0]] - pose[bones[:, 1]], axis=1), 1e-9)
        return cls(model.name, model.n_keypoints, bones, np.asarray(model.score_weights, dtype=np.float64), pose,
                   tuple(tuple(a) for a in adjacency), hop_distances(model.n_keypoints, model.bones), ref_len)
