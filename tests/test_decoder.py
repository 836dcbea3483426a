import numpy as np
import pytest

from pifhands.annotations.sample import Sample
from pifhands.decoder import CompositeFieldDecoder, DecoderConfig
from pifhands.fields.encoder import encode_sample
from pifhands.fields.oracle import targets_to_fields
from pifhands.fields.flip import hflip_fields
from pifhands.evaluation.coco import evaluate_oks

from .helpers import posed_instance


def oracle_fields(sample, noise=0.0, seed=0):
    return targets_to_fields(encode_sample(sample), 8, noise=noise, rng=np.random.default_rng(seed))


def match_error(pred, gts):
    """Max keypoint error of a prediction against its best-matching ground truth."""
    errs = [np.abs(pred.keypoints[:, :2] - g.keypoints[:, :2]).max() for g in gts]
    return min(errs), int(np.argmin(errs))


def test_overlapping_people_are_separated():
    # two upper bodies whose hands interleave, plus a third overlapping person
    gts = [posed_instance("hand-body-nzl", (200, 200), 220),
           posed_instance("hand-body-nzl", (330, 215), 220),
           posed_instance("hand-body-nzl", (260, 330), 180, angle=0.3)]
    sample = Sample(1, "x", 481, 481, "hand-body-nzl", gts)
    preds = CompositeFieldDecoder("hand-body-nzl").decode(*oracle_fields(sample))
    assert len(preds) == 3
    matched = set()
    for p in preds:
        err, idx = match_error(p, gts)
        assert err < 1e-3
        assert (p.keypoints[:, 2] > 0).all()
        matched.add(idx)
    assert matched == {0, 1, 2}


def test_touching_hands_are_separated():
    gts = [posed_instance("hand", (100, 100), 60), posed_instance("hand", (140, 100), 60, angle=0.4),
           posed_instance("hand", (120, 135), 40, angle=3.0)]
    sample = Sample(1, "x", 241, 241, "hand", gts)
    preds = CompositeFieldDecoder("hand").decode(*oracle_fields(sample))
    assert len(preds) == 3
    assert {match_error(p, gts)[1] for p in preds} == {0, 1, 2}
    assert max(match_error(p, gts)[0] for p in preds) < 1e-3


def test_keypoint_threshold_keeps_coordinates():
    gts = [posed_instance("hand", (120, 120), 100)]
    cif, caf = oracle_fields(Sample(1, "x", 241, 241, "hand", gts))
    cif[5:, 0] *= 0.3  # weaker evidence for the fingers beyond the thumb
    caf[4:, 0] *= 0.3
    low = CompositeFieldDecoder("hand", config=DecoderConfig(keypoint_threshold=0.01)).decode(cif, caf)[0]
    high = CompositeFieldDecoder("hand", config=DecoderConfig(keypoint_threshold=0.5)).decode(cif, caf)[0]
    assert (low.keypoints[:, 2] > 0).all()
    assert (high.keypoints[5:, 2] == 0).all() and (high.keypoints[:5, 2] > 0).all()
    np.testing.assert_allclose(high.keypoints[:, :2], gts[0].keypoints[:, :2], atol=1e-3)
    assert high.score < low.score


def test_instance_and_seed_thresholds():
    gts = [posed_instance("hand", (120, 120), 100)]
    cif, caf = oracle_fields(Sample(1, "x", 241, 241, "hand", gts))
    cif[:, 0] *= 0.4
    caf[:, 0] *= 0.4

    def dec(**kw):
        return CompositeFieldDecoder("hand", config=DecoderConfig(**kw)).decode(cif, caf)

    assert len(dec(instance_threshold=0.1, keypoint_threshold=0.01)) == 1
    assert len(dec(instance_threshold=0.9, keypoint_threshold=0.01)) == 0
    assert len(dec(seed_threshold=0.99)) == 0


def test_force_complete_places_missing_joints():
    gt = posed_instance("hand", (120, 120), 100)
    cif, caf = oracle_fields(Sample(1, "x", 241, 241, "hand", [gt]))
    cif[17:, 0] = 0.0  # the little finger is invisible to the network
    caf[16:, 0] = 0.0
    plain = CompositeFieldDecoder("hand", config=DecoderConfig(keypoint_threshold=0.01)).decode(cif, caf)[0]
    assert (plain.keypoints[17:] == 0).all()
    full = CompositeFieldDecoder("hand", config=DecoderConfig(force_complete=True,
                                                              keypoint_threshold=0.01)).decode(cif, caf)[0]
    assert (full.keypoints[17:, 2] == 0).all()
    assert np.abs(full.keypoints[17:, :2] - gt.keypoints[17:, :2]).max() < 30


def test_no_duplicates_with_noise_and_background():
    gts = [posed_instance("hand-body-nzl", (160 + 160 * i, 200), 200) for i in range(3)]
    sample = Sample(1, "x", 641, 401, "hand-body-nzl", gts)
    preds = CompositeFieldDecoder("hand-body-nzl").decode(*oracle_fields(sample, noise=1.0))
    ap = evaluate_oks([sample], {1: preds}, "hand-body-nzl")["AP"]
    assert ap > 0.9


def test_decoding_is_flip_equivariant():
    gts = [posed_instance("hand-body-nzl", (150, 160), 180), posed_instance("hand-body-nzl", (300, 170), 160)]
    sample = Sample(1, "x", 449, 321, "hand-body-nzl", gts)
    cif, caf = oracle_fields(sample)
    dec = CompositeFieldDecoder("hand-body-nzl")
    direct = sorted(dec.decode(cif, caf), key=lambda a: a.keypoints[44, 0])
    fcif, fcaf = hflip_fields(cif, caf, "hand-body-nzl", 449)
    mirrored = sorted(dec.decode(fcif, fcaf), key=lambda a: -a.keypoints[45, 0])
    assert len(direct) == len(mirrored) == 2
    from pifhands.annotations.geometry import hflip_annotation
    for a, b in zip(direct, mirrored):
        np.testing.assert_allclose(hflip_annotation(b, 449).keypoints[:, :2], a.keypoints[:, :2], atol=1e-3)


def test_mismatched_fields_raise():
    with pytest.raises(ValueError, match="keypoint model"):
        CompositeFieldDecoder("hand").decode(np.zeros((46, 5, 9, 9)), np.zeros((45, 9, 9, 9)))


def test_higher_seed_thresholds_grow_a_prefix_of_the_instances():
    """One growth at a low seed threshold gives exactly what decoding at each higher one gives."""
    from pifhands.synthetic import scene as synthetic

    for _, sample in synthetic.iter_samples("bench", "val", 3, "hand-body-nzl"):
        cif, caf = oracle_fields(sample, noise=1.0, seed=int(sample.image_id))
        cif[:, 0] *= np.random.default_rng(1).uniform(0.05, 1.0, size=cif[:, 0].shape)  # seeds of all strengths
        low = CompositeFieldDecoder("hand-body-nzl", 8, DecoderConfig(seed_threshold=0.01))
        grown = low.grow(cif, caf)
        assert grown.monotone and len(grown.instances) > 0
        counts = set()
        for t in (0.01, 0.1, 0.3, 0.5, 0.7, 0.9):
            direct = CompositeFieldDecoder("hand-body-nzl", 8, DecoderConfig(seed_threshold=t)).decode(cif, caf)
            shared = low.finish(grown, t)
            counts.add(len(shared))
            assert len(direct) == len(shared)
            for a, b in zip(direct, shared):
                assert a.score == b.score
                np.testing.assert_array_equal(a.keypoints, b.keypoints)
        assert len(counts) > 1  # the thresholds did remove instances
        with pytest.raises(ValueError, match="lower threshold"):
            low.finish(grown, 0.001)


def _unlabel(a, names):
    from pifhands.skeletons import get_model

    km = get_model(a.model)
    for n in names:
        a.keypoints[km.index(n), 2] = 0.0
    return a


def test_fragments_split_by_unlabelled_joints_join_again():
    """A hand without its wrist, and with a fingertip whose finger is unlabelled, is one instance."""
    gt = _unlabel(posed_instance("hand", (120, 120), 90), ["wrist", "middle1", "middle2", "middle3"])
    sample = Sample(1, "x", 241, 241, "hand", [gt])
    cif, caf = oracle_fields(sample)
    split = CompositeFieldDecoder("hand", 8,
                                  DecoderConfig(merge_fragments=False, instance_threshold=0.0)).decode(cif, caf)
    assert len(split) == 5  # four fingers and the lone middle fingertip
    preds = CompositeFieldDecoder("hand").decode(cif, caf)
    assert len(preds) == 1
    labelled = gt.visible
    assert ((preds[0].keypoints[:, 2] > 0) == labelled).all()
    np.testing.assert_allclose(preds[0].keypoints[labelled, :2], gt.keypoints[labelled, :2], atol=1e-3)


def test_fragments_of_neighbours_do_not_join_crosswise():
    """Two wristless hands side by side: every piece has candidate partners in both, so each
    hand's fingers join only where that is unambiguous, and never with the other hand's."""
    gts = [_unlabel(posed_instance("hand", (100, 120), 80), ["wrist"]),
           _unlabel(posed_instance("hand", (150, 125), 80, angle=0.2), ["wrist"])]
    sample = Sample(1, "x", 261, 241, "hand", gts)
    preds = CompositeFieldDecoder("hand", 8, DecoderConfig(instance_threshold=0.0)).decode(*oracle_fields(sample))
    for p in preds:
        got = p.keypoints[:, 2] > 0
        errs = [np.abs(p.keypoints[got, :2] - g.keypoints[got, :2]).max() for g in gts]
        assert min(errs) < 1e-3, "a prediction mixes joints of both hands"


def test_finish_keep_all_is_the_plain_decoding_before_its_last_cut():
    """`keep_all` only skips the final cut to `max_instances`: fragment merging still takes part
    among the `max_instances` strongest, so the first `max_instances` are the plain decoding."""
    gt = _unlabel(posed_instance("hand", (120, 120), 90), ["wrist", "middle1", "middle2", "middle3"])
    cif, caf = oracle_fields(Sample(1, "x", 241, 241, "hand", [gt]))
    longer = 0
    for m in (1, 2, 3, 100):
        dec = CompositeFieldDecoder("hand", 8, DecoderConfig(instance_threshold=0.0, max_instances=m))
        plain = dec.decode(cif, caf)
        every = dec.finish(dec.grow(cif, caf), keep_all=True)
        longer += len(every) > len(plain)
        assert len(plain) == min(m, len(every))
        for a, b in zip(every, plain):
            np.testing.assert_array_equal(a.keypoints, b.keypoints)
            assert a.score == b.score
    assert longer > 0


def test_one_decoder_decodes_images_in_a_row_without_carrying_state():
    """A, then B (another grid size), then A again: A's results are identical, and decoding
    leaves nothing of an image on the decoder."""
    a = Sample(1, "x", 241, 241, "hand", [posed_instance("hand", (120, 120), 90),
                                          _unlabel(posed_instance("hand", (60, 70), 50, angle=0.5), ["wrist"])])
    b = Sample(2, "y", 401, 161, "hand", [posed_instance("hand", (100 + 90 * i, 80), 60, angle=0.3 * i)
                                          for i in range(3)])
    fields_a, fields_b = oracle_fields(a, noise=1.0, seed=1), oracle_fields(b, noise=1.0, seed=2)
    dec = CompositeFieldDecoder("hand", 8, DecoderConfig(seed_threshold=0.1))
    held = dict(vars(dec))
    first = dec.decode(*fields_a)
    assert len(first) > 0 and len(dec.decode(*fields_b)) > 0
    grown_b = dec.grow(*fields_b)
    again = dec.decode(*fields_a)
    assert vars(dec).keys() == held.keys() and all(vars(dec)[k] is v for k, v in held.items())
    assert len(again) == len(first)
    for x, y in zip(first, again):
        assert x.score == y.score and x.extra == y.extra
        np.testing.assert_array_equal(x.keypoints, y.keypoints)
    assert len(dec.finish(grown_b)) == len(dec.decode(*fields_b))  # an earlier image's growth still finishes
