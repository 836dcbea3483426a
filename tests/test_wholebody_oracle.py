"""The `wholebody` oracle: ground truth encoded to fields and decoded comes back person by person.

COCO-WholeBody labels many people only partly: an ear hidden by a turned head, faces and hands
marked invalid (small people), feet left out. Such a person must still come out as one instance
that clears the default instance threshold.
"""
import numpy as np
import pytest

from pifhands.annotations.sample import Sample
from pifhands.decoder import DecoderConfig
from pifhands.evaluation.oracle import oracle_predictions
from pifhands.skeletons import get_model
from tests.helpers import FIXTURES, needs_fixture, posed_instance

WB = FIXTURES / "mmpose_samples" / "coco" / "test_coco_wholebody.json"
PARTS = ("body", "foot", "face", "left_hand", "right_hand", "wholebody")


def _body_only(center, size, unlabelled=()):
    """A posed `wholebody` person whose face and hands are not labelled (nor the joints named)."""
    m = get_model("wholebody")
    a = posed_instance("wholebody", center, size)
    for part in ("face", "left_hand", "right_hand"):
        a.keypoints[list(m.parts[part]), 2] = 0.0
    for name in unlabelled:
        a.keypoints[m.keypoints.index(name), 2] = 0.0
    return a


def _decoded(people, config=DecoderConfig()):
    sample = Sample(1, "a.png", 640, 420, "wholebody", people)
    return oracle_predictions([sample], "wholebody", decoder_config=config)[0][1]


def _matches(person, found):
    """The found instances holding every labelled joint of `person`, at its place."""
    labelled = person.keypoints[:, 2] > 0
    return [f for f in found if (f.keypoints[labelled, 2] > 0).all()
            and np.abs(f.keypoints[labelled, :2] - person.keypoints[labelled, :2]).max() < 1.0]


@pytest.mark.parametrize("unlabelled,gap", [(("left_ear",), 80.0), (("left_ear", "left_eye"), 100.0)])
def test_a_person_with_an_unlabelled_ear_or_eye_is_one_instance(unlabelled, gap):
    # the two sides of the body meet in the skeleton at the nose; an unlabelled ear or eye must
    # not cut a person in two. Two overlapping people: were each cut in two, fragment merging
    # could not join the halves (each half could join either person), so the grouping itself
    # must hold (thresholds at 0, so that only the grouping is measured)
    people = [_body_only((150.0, 200.0), 300.0, unlabelled), _body_only((150.0 + gap, 210.0), 280.0, unlabelled)]
    found = _decoded(people, DecoderConfig(instance_threshold=0.0))
    assert len(found) == 2
    assert all(len(_matches(p, found)) == 1 for p in people)


def test_body_only_people_clear_the_default_instance_threshold():
    # no face, no hands, and for the second person no feet: 17 of the 133 joints
    feet = get_model("wholebody").parts["foot"]
    people = [_body_only((150.0, 200.0), 300.0),
              _body_only((400.0, 210.0), 280.0, [get_model("wholebody").keypoints[k] for k in feet])]
    found = _decoded(people)
    assert len(found) == 2 and all(len(_matches(p, found)) == 1 for p in people)
    # each of the five parts weighs the same: body and feet are two fifths of the score, the body one
    assert sorted(round(f.score, 2) for f in found) == [0.2, 0.4]


def test_each_part_weighs_the_same_in_the_score():
    m = get_model("wholebody")
    w = np.asarray(m.score_weights)
    totals = [w[list(idx)].sum() for idx in m.parts.values()]
    assert totals == pytest.approx([totals[0]] * 5) and w.mean() == pytest.approx(1.0)


@needs_fixture("mmpose_samples/coco/test_coco_wholebody.json")
def test_oracle_on_the_fixture_is_exact_in_every_part():
    from pifhands.datasets.registry import load_source
    from pifhands.evaluation.protocols import evaluate_protocol

    samples = load_source("coco-wholebody", WB, "wholebody")
    predictions, _ = oracle_predictions(samples, "wholebody")  # the default thresholds
    results = evaluate_protocol("coco-wholebody", samples, predictions, "wholebody", "coco-wholebody")["results"]
    for part in PARTS:
        assert results[part]["AP"] >= 0.99, (part, results[part])
    # one instance per labelled person, no fragments
    assert sum(len(p) for p in predictions.values()) == results["body"]["n_gt"] == 12
