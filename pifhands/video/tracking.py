"""Identities across frames: greedy matching on OKS with a short memory.

`OksTracker` keeps tracks of instances of one keypoint set. Each frame:

1. every track predicts where its joints are now: its last joints moved by its per-joint
   velocity (smoothed over frames) times the frames since it was last seen;
2. the OKS of every (track, detection) pair is computed on the joints both have (the model's
   sigmas times `sigma_scale`, the track's keypoint box as the object's area, floored at
   `min_side` px);
3. pairs are taken greedily in order of falling OKS, each track and detection at most once,
   while the OKS reaches `min_oks`;
4. matched tracks take the detection's joints (joints the detection lacks keep the prediction
   and count in the OKS for `joint_memory` frames);
   unmatched detections start new tracks (new ids); tracks unseen for more than `max_age`
   frames are forgotten.

`VideoTracker` runs one `OksTracker` on whole instances (people, or hands for the `hand`
model) and, for models with hands among their parts (`KeypointModel.hands()`), one more on
each instance's hands, all hands in one pool: a hand keeps its id while it moves, even when the
decoder gives it to another person for a frame.

    >>> tracker = VideoTracker(get_model("hand-body-nzl"))                     # doctest: +SKIP
    >>> ids, hand_ids = tracker.update(annotations)                           # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pifhands.annotations.sample import Annotation
from pifhands.skeletons import KeypointModel


@dataclass(frozen=True)
class TrackerConfig:
    """Knobs of the tracker (frames, px, OKS)."""

    min_oks: float = 0.1          # a pair below this OKS is never matched
    sigma_scale: float = 4.0      # the model's OKS sigmas times this: a frame's motion and the
    #                               network's error must not look like another object (hand sigmas
    #                               put OKS 0.5 at 1.8 px for a 30-px hand)
    max_age: int = 10             # frames a track is remembered without a detection
    min_side: float = 16.0        # px; floor of the object side in the OKS
    velocity_smoothing: float = 0.5   # weight of the newest velocity estimate
    min_joints: int = 3           # joints (confidence > 0) a hand needs to be tracked as a hand
    joint_memory: int = 3         # frames a track's joint that detections lack still counts in the OKS


def oks_matrix(tracks: np.ndarray, detections: np.ndarray, sigmas: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """OKS (T, D) between joints (T, K, 3) and (D, K, 3) over the joints either has (confidence > 0):
    a joint only one side has counts as a miss; `areas` (T,) the squared object side of each track."""
    if len(tracks) == 0 or len(detections) == 0:
        return np.zeros((len(tracks), len(detections)))
    d2 = ((tracks[:, None, :, :2] - detections[None, :, :, :2]) ** 2).sum(axis=-1)      # (T, D, K)
    k2 = (2.0 * sigmas) ** 2
    e = np.exp(-d2 / (2.0 * areas[:, None, None] * k2[None, None, :]))
    has_t, has_d = tracks[:, None, :, 2] > 0, detections[None, :, :, 2] > 0
    either = (has_t | has_d).sum(axis=-1)
    return (e * (has_t & has_d)).sum(axis=-1) / np.maximum(either, 1)


def greedy_pairs(oks: np.ndarray, min_oks: float) -> list[tuple[int, int]]:
    """(track, detection) pairs in order of falling OKS, each side at most once, OKS >= min_oks."""
    if oks.size == 0:
        return []
    order = np.argsort(-oks, axis=None, kind="stable")
    rows, cols = np.unravel_index(order, oks.shape)
    keep = oks[rows, cols] >= min_oks
    used_t: set[int] = set()
    used_d: set[int] = set()
    pairs = []
    for t, d in zip(rows[keep].tolist(), cols[keep].tolist()):
        if t in used_t or d in used_d:
            continue
        used_t.add(t)
        used_d.add(d)
        pairs.append((t, d))
        if len(used_t) == oks.shape[0] or len(used_d) == oks.shape[1]:
            break
    return pairs


class OksTracker:
    """Tracks of one keypoint set (K joints with OKS sigmas); ids come from `next_id` (shareable)."""

    def __init__(self, sigmas: np.ndarray, config: TrackerConfig = TrackerConfig(), next_id: list[int] | None = None
                 ) -> None:
        self.sigmas = np.asarray(sigmas, dtype=np.float64)
        self.config = config
        self.match_sigmas = self.sigmas * config.sigma_scale
        self.next_id = next_id if next_id is not None else [1]
        k = len(self.sigmas)
        self.ids = np.zeros(0, dtype=np.int64)
        self.joints = np.zeros((0, k, 3))
        self.velocity = np.zeros((0, k, 2))
        self.unseen = np.zeros(0, dtype=np.int64)     # frames since the track was last matched
        self.joint_unseen = np.zeros((0, k), dtype=np.int64)   # frames since each joint was last detected

    def __len__(self) -> int:
        return len(self.ids)

    def _areas(self, joints: np.ndarray) -> np.ndarray:
        seen = joints[:, :, 2] > 0
        big, small = (np.where(seen[..., None], joints[:, :, :2], -np.inf),
                      np.where(seen[..., None], joints[:, :, :2], np.inf))
        side = (big.max(axis=1) - small.min(axis=1)).max(axis=1)
        side = np.where(np.isfinite(side), side, 0.0)
        return np.maximum(side, self.config.min_side) ** 2

    def predicted(self) -> np.ndarray:
        """The tracks' joints where they are expected in the next frame."""
        out = self.joints.copy()
        out[:, :, :2] += self.velocity * (self.unseen + 1)[:, None, None]
        stale = self.joint_unseen >= self.config.joint_memory   # (a whole track unseen: max_age)
        out[:, :, 2] = np.where(stale, 0.0, out[:, :, 2])
        return out

    def update(self, detections: np.ndarray) -> np.ndarray:
        """Ids (D,) for the joints (D, K, 3) of this frame's detections (a new id where none matches)."""
        detections = np.asarray(detections, dtype=np.float64).reshape(-1, len(self.sigmas), 3)
        pred = self.predicted()
        oks = oks_matrix(pred, detections, self.match_sigmas, self._areas(pred))
        pairs = greedy_pairs(oks, self.config.min_oks)
        out = np.zeros(len(detections), dtype=np.int64)
        matched = np.zeros(len(self.ids), dtype=bool)
        a = self.config.velocity_smoothing
        for t, d in pairs:
            det = detections[d]
            have = det[:, 2] > 0
            gap = self.unseen[t] + 1
            step = np.where(have[:, None] & (self.joints[t, :, 2:] > 0), (det[:, :2] - self.joints[t, :, :2]) / gap,
                            self.velocity[t])
            self.velocity[t] = a * step + (1 - a) * self.velocity[t]
            self.joints[t] = np.where(have[:, None], det, np.concatenate([pred[t, :, :2], self.joints[t, :, 2:]], 1))
            self.joint_unseen[t] = np.where(have, 0, self.joint_unseen[t] + gap)
            self.unseen[t] = 0
            matched[t] = True
            out[d] = self.ids[t]
        self.unseen[~matched] += 1
        fresh = np.setdiff1d(np.arange(len(detections)), [d for _, d in pairs])
        new_ids = np.arange(self.next_id[0], self.next_id[0] + len(fresh), dtype=np.int64)
        self.next_id[0] += len(fresh)
        out[fresh] = new_ids
        keep = self.unseen <= self.config.max_age
        self.ids = np.concatenate([self.ids[keep], new_ids])
        self.joints = np.concatenate([self.joints[keep], detections[fresh]])
        self.velocity = np.concatenate([self.velocity[keep], np.zeros((len(fresh), len(self.sigmas), 2))])
        self.unseen = np.concatenate([self.unseen[keep], np.zeros(len(fresh), dtype=np.int64)])
        fresh_unseen = np.where(detections[fresh, :, 2] > 0, 0, self.config.joint_memory)
        self.joint_unseen = np.concatenate([self.joint_unseen[keep], fresh_unseen.astype(np.int64)])
        return out


class VideoTracker:
    """Ids of a model's instances and, where the model has hands among its parts, of their hands."""

    def __init__(self, model: KeypointModel, config: TrackerConfig = TrackerConfig()) -> None:
        self.model = model
        self.config = config
        sigmas = model.sigmas_array()
        self.instances = OksTracker(sigmas, config)
        self.groups = [h for h in model.hands() if len(h.joints) < model.n_keypoints]
        self.hands = OksTracker(sigmas[self.groups[0].index], config) if self.groups else None

    def update(self, annotations: Sequence[Annotation]) -> tuple[list[int], list[dict[str, int]]]:
        """Per annotation: its track id, and {hand part: hand track id} for its tracked hands."""
        joints = (np.stack([a.keypoints for a in annotations]) if annotations
                  else np.zeros((0, self.model.n_keypoints, 3)))
        ids = self.instances.update(joints).tolist()
        hand_ids: list[dict[str, int]] = [{} for _ in annotations]
        if self.hands is not None:
            owners, hands = [], []
            for i, a in enumerate(annotations):
                for g in self.groups:
                    h = a.keypoints[g.index]
                    if int((h[:, 2] > 0).sum()) >= self.config.min_joints:
                        owners.append((i, g.part))
                        hands.append(h)
            got = self.hands.update(np.stack(hands) if hands else np.zeros((0, len(self.groups[0].joints), 3)))
            for (i, part), hid in zip(owners, got.tolist()):
                hand_ids[i][part] = hid
        return ids, hand_ids
