"""Instance scores are means of joint confidences: never above the best joint, also off-frame."""
import numpy as np

from pifhands.decoder.config import DecoderConfig
from pifhands.decoder.scoring import scored_annotations
from pifhands.decoder.skeleton import SkeletonTables
from pifhands.skeletons import get_model


def _instance(model, points: dict[int, tuple[float, float, float]]) -> np.ndarray:
    data = np.zeros((1, model.n_keypoints, 3))
    for k, (x, y, c) in points.items():
        data[0, k] = (x, y, c)
    return data


def test_an_instance_found_only_outside_the_image_scores_at_most_its_best_joint():
    model = get_model("hand")
    tables = SkeletonTables.of(model)
    # wrist and the thumb's first joints found, all left of the image
    data = _instance(model, {0: (-5.0, 10.0, 0.65), 1: (-8.0, 12.0, 0.6), 2: (-11.0, 14.0, 0.55)})
    config = DecoderConfig().updated(instance_threshold=0.0, keypoint_threshold=0.0)
    out = scored_annotations(data, np.ones((1, model.n_keypoints)), tables, config, extent=(100.0, 100.0))
    assert len(out) == 1
    assert 0.0 < out[0].score <= 0.65 + 1e-9


def test_a_reliable_joint_just_outside_the_frame_does_not_lift_the_score_above_one():
    model = get_model("hand")
    tables = SkeletonTables.of(model)
    inside = {k: (50.0 + k, 50.0, 0.9) for k in range(1, model.n_keypoints)}
    inside[0] = (-1.0, 50.0, 0.9)  # the wrist a pixel off the left edge
    data = _instance(model, inside)
    config = DecoderConfig().updated(instance_threshold=0.0, keypoint_threshold=0.0)
    out = scored_annotations(data, np.ones((1, model.n_keypoints)), tables, config, extent=(100.0, 100.0))
    assert out[0].score <= 0.9 + 1e-9
    assert out[0].score > 0.85
