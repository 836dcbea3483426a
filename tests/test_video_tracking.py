"""The tracker on a synthetic clip: ground truth as detections (noise, dropped instances and frames);
ids survive two hands crossing, no id ever passes to another person or hand."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pifhands.skeletons import get_model
from pifhands.synthetic.clip import crossing_of, generate_clip
from pifhands.synthetic.config import BENCH
from pifhands.synthetic.scene import scene_to_sample
from pifhands.video.tracking import OksTracker, VideoTracker, greedy_pairs, oks_matrix

CONFIG = replace(BENCH, people=(3, 3), width=481, height=481)
SEED, FRAMES = 8, 36
SIDES = ("left", "right")


@pytest.fixture(scope="module")
def clip():
    return list(generate_clip(CONFIG, SEED, FRAMES))


def test_the_clip_crosses_two_hands(clip):
    (a, sa), (b, sb) = crossing_of(CONFIG, SEED, FRAMES)
    assert a != b
    wa = np.array([f.people[a].hand(SIDES[sa])[0, :2] for f in clip])
    wb = np.array([f.people[b].hand(SIDES[sb])[0, :2] for f in clip])
    gap = np.linalg.norm(wa - wb, axis=1)
    # they start apart, pass close to each other, and end where the other started
    assert gap[FRAMES // 2] < 0.5 * gap[0] and np.allclose(wa[-1], wb[0], atol=1.0) \
        and np.allclose(wb[-1], wa[0], atol=1.0)
    assert (clip[0].image != clip[-1].image).any()


def _run(clip, model: str, seed: int = 0) -> dict[tuple, set[int]]:
    """Identity (person, side or part) -> the track ids it was given over the clip."""
    rng = np.random.default_rng(seed)
    tracker = VideoTracker(get_model(model))
    given: dict[tuple, set[int]] = {}
    for t, scene in enumerate(clip):
        if t % 9 == 4:                      # a dropped frame
            tracker.update([])
            continue
        anns = [a for a in scene_to_sample(scene, model, 1, "f").annotations if rng.random() > 0.1]
        for a in anns:
            a.keypoints[:, :2] += rng.normal(0.0, 1.5, (len(a.keypoints), 2))
        ids, hands = tracker.update(anns)
        for a, i, h in zip(anns, ids, hands):
            given.setdefault(("instance", a.extra["person"], a.extra.get("side")), set()).add(i)
            for part, hid in h.items():
                given.setdefault(("hand", a.extra["person"], part), set()).add(hid)
    return given


@pytest.mark.parametrize("model", ["hand", "hand-body-nzl"])
def test_ids_survive_the_crossing(clip, model):
    (a, sa), (b, sb) = crossing_of(CONFIG, SEED, FRAMES)
    given = _run(clip, model)
    if model == "hand":
        crossing = [("instance", a, SIDES[sa]), ("instance", b, SIDES[sb])]
    else:
        crossing = [("hand", a, f"{SIDES[sa]}_hand"), ("hand", b, f"{SIDES[sb]}_hand")]
    assert all(len(given[k]) == 1 for k in crossing), {k: given[k] for k in crossing}
    assert given[crossing[0]] != given[crossing[1]]
    # no id is ever given to two identities (within instances, and within hands)
    for pool in ("instance", "hand"):
        ids = [i for k, v in given.items() if k[0] == pool for i in v]
        assert len(ids) == len(set(ids)), given
    # every identity keeps one id (this clip has no long absence)
    assert all(len(v) == 1 for v in given.values()), given


def test_oks_greedy_and_memory():
    sigmas = np.full(3, 0.1)
    a = np.array([[[0, 0, 1], [10, 0, 1], [0, 10, 1]]], float)
    b = a + [5, 0, 0]
    oks = oks_matrix(a, np.concatenate([b, a]), sigmas, np.array([100.0]))
    assert oks[0, 1] == pytest.approx(1.0) and 0 < oks[0, 0] < 1
    assert greedy_pairs(np.array([[0.9, 0.8], [0.85, 0.1]]), 0.2) == [(0, 0)]   # then (1, 1) is below 0.2
    tracker = OksTracker(sigmas)
    first = tracker.update(a)
    # unseen for a few frames, then seen again where its velocity says: the same id
    for _ in range(3):
        assert len(tracker.update(np.zeros((0, 3, 3)))) == 0
    assert tracker.update(a).tolist() == first.tolist()
    for _ in range(tracker.config.max_age + 1):
        tracker.update(np.zeros((0, 3, 3)))
    assert len(tracker) == 0 and tracker.update(a)[0] != first[0]
