"""Score labels of stacked detections on an overlay do not cover one another."""
from __future__ import annotations

import dataclasses
import itertools

import cv2
import numpy as np

from pifhands.viz import draw
from tests.helpers import posed_instance


def _overlap(a, b):
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def test_labels_at_one_anchor_are_moved_apart_and_stay_in_the_image():
    size = (30, 10, 4)
    anchors = [(50, 60)] * 5 + [(52, 12)]
    origins = draw.place_labels(anchors, [size] * len(anchors), (200, 300))
    boxes = [draw.label_box(o, size) for o in origins]
    assert origins[0] == (50, 60)  # a free anchor keeps its place
    for a, b in itertools.combinations(boxes, 2):
        assert not _overlap(a, b), (a, b)
    assert all(b[1] >= 0 and b[3] <= 200 for b in boxes)


def test_an_overlay_of_stacked_detections_writes_each_score_apart(monkeypatch):
    written = []
    real = cv2.putText

    def spy(img, text, org, *args, **kwargs):
        if args and args[2] == (255, 255, 255):  # the white pass over the black outline
            written.append((text, tuple(org)))
        return real(img, text, org, *args, **kwargs)

    monkeypatch.setattr(draw.cv2, "putText", spy)
    hand = posed_instance("hand", (150.0, 120.0), 80.0)
    stacked = [dataclasses.replace(hand, score=s) for s in (0.9, 0.8, 0.7, 0.6)]
    image = np.zeros((240, 320, 3), np.uint8)
    draw.draw_annotations(image, stacked, "hand", show_scores=True)
    assert [t for t, _ in written] == ["0.90", "0.80", "0.70", "0.60"]
    base = max(1, round(min(image.shape[:2]) / 400))
    boxes = [draw.label_box(org, draw._label_size(text, base)) for text, org in written]
    for a, b in itertools.combinations(boxes, 2):
        assert not _overlap(a, b), (a, b)
