import numpy as np
import pytest

from pifhands.annotations.sample import Annotation, Sample
from pifhands.annotations.geometry import hflip_sample
from pifhands.fields.encoder import encode_sample
from pifhands.fields.flip import hflip_targets
from pifhands.fields.meta import FieldConfig, field_shape
from pifhands.skeletons import get_model

from .helpers import posed_instance

CFG = FieldConfig()


def one_keypoint(model, k, x, y, v=2.0):
    km = get_model(model)
    kps = np.zeros((km.n_keypoints, 3))
    kps[k] = (x, y, v)
    return Annotation(model, kps, bbox=[x - 50, y - 50, 100, 100])


def test_positive_patch_negative_background_and_scale():
    s = Sample(1, "a", 161, 161, "hand", [one_keypoint("hand", 3, 80.0, 40.0)])
    t = encode_sample(s, config=CFG)
    assert t.cif_conf.shape == (21,) + field_shape(161, 161, 8)
    pos = np.argwhere(t.cif_conf[3] == 1)
    # cells within 1.5 cells of (10, 5) in field units: a 3x3 patch
    assert sorted(map(tuple, pos)) == [(i, j) for i in (4, 5, 6) for j in (9, 10, 11)]
    assert np.all(t.cif_xy[3, 0][t.cif_conf[3] == 1] == 80.0)
    assert np.all(t.cif_xy[3, 1][t.cif_conf[3] == 1] == 40.0)
    assert np.allclose(t.cif_scale[3][t.cif_conf[3] == 1], 100 * get_model("hand").sigmas[3])
    # everything else is negative, nothing is ignored, and unlabelled types are negative
    assert (t.cif_conf[3] == 0).sum() == t.cif_conf[3].size - 9
    assert not np.isnan(t.cif_conf).any()
    assert np.isnan(t.cif_xy[3, 0][t.cif_conf[3] == 0]).all()
    # a single keypoint makes no bone
    assert (t.caf_conf == 1).sum() == 0


def test_ignore_box_and_positive_inside_it():
    ann = one_keypoint("hand", 0, 80.0, 80.0)
    s = Sample(1, "a", 161, 161, "hand", [ann], ignore_boxes=[[60, 60, 40, 40]])
    t = encode_sample(s, config=CFG)
    inside = np.zeros(t.cif_conf.shape[1:], dtype=bool)
    inside[8:13, 8:13] = True  # pixels 64..96 in both directions
    assert np.isnan(t.cif_conf[5][inside]).all() and not np.isnan(t.cif_conf[5][~inside]).any()
    assert np.isnan(t.caf_conf[:, inside]).all()
    # the annotated keypoint inside the box stays positive
    assert (t.cif_conf[0] == 1).sum() == 9
    assert np.isnan(t.cif_conf[0]).sum() == 25 - 9


def test_ignore_mask_marks_cells():
    mask = np.zeros((161, 161), dtype=bool)
    mask[:, :80] = True
    s = Sample(1, "a", 161, 161, "hand", [], ignore_mask=mask)
    t = encode_sample(s, config=CFG)
    assert np.isnan(t.cif_conf[:, :, :10]).all() and (t.cif_conf[:, :, 10:] == 0).all()


def test_types_not_annotated_are_ignored_everywhere():
    ann = posed_instance("hand-body-nzl", (160, 160), 200)
    known = np.zeros(46, dtype=bool)
    known[21:42] = True  # a Panoptic-like source: right hand only
    ann.known = known
    s = Sample(1, "a", 321, 321, "hand-body-nzl", [ann])
    t = encode_sample(s, config=CFG)
    assert np.isnan(t.cif_conf[:21]).all() and np.isnan(t.cif_conf[42:]).all()
    assert (t.cif_conf[21:42] == 1).any() and not np.isnan(t.cif_conf[21:42]).any()
    km = get_model("hand-body-nzl")
    for b, (i, j) in enumerate(km.bones):
        if known[i] and known[j]:
            assert (t.caf_conf[b] == 1).any() and not np.isnan(t.caf_conf[b]).any()
        else:
            assert np.isnan(t.caf_conf[b]).all()


def test_overlapping_keypoints_go_to_the_nearest():
    a = one_keypoint("hand", 0, 80.0, 80.0)
    b = one_keypoint("hand", 0, 96.0, 80.0)  # two cells to the right
    t = encode_sample(Sample(1, "a", 161, 161, "hand", [a, b]), config=CFG)
    xs = t.cif_xy[0, 0]
    assert xs[10, 10] == 80.0 and xs[10, 12] == 96.0
    assert xs[10, 9] == 80.0 and xs[10, 13] == 96.0
    # cell 11 is equidistant: exactly one of them owns it
    assert xs[10, 11] in (80.0, 96.0)


def test_caf_stencil_lies_along_the_bone_and_nearest_bone_wins():
    km = get_model("hand")
    kps = np.zeros((21, 3))
    kps[0] = (40, 80, 2)
    kps[1] = (120, 80, 2)  # wrist -> thumb1 is bone 0, horizontal, 10 cells long
    other = kps.copy()
    other[:, 1] += 16  # a parallel bone two cells below
    t = encode_sample(Sample(1, "a", 161, 161, "hand", [Annotation("hand", kps), Annotation("hand", other)]),
                      config=CFG)
    assert km.bones[0] == (0, 1)
    rows, cols = np.nonzero(t.caf_conf[0] == 1)
    assert set(rows.tolist()) == {10, 12}
    assert cols.min() >= 5 + 1 and cols.max() <= 15 - 1  # trimmed ends
    assert np.all(t.caf_xy1[0, 1][10][t.caf_conf[0, 10] == 1] == 80)
    assert np.all(t.caf_xy1[0, 1][12][t.caf_conf[0, 12] == 1] == 96)
    assert np.all(t.caf_xy2[0, 0][t.caf_conf[0] == 1] == 120)


def test_tiny_bones_still_get_a_positive_cell():
    kps = np.zeros((21, 3))
    kps[0] = (43, 43, 2)
    kps[1] = (45, 45, 2)
    t = encode_sample(Sample(1, "a", 161, 161, "hand", [Annotation("hand", kps)]), config=CFG)
    assert (t.caf_conf[0] == 1).sum() >= 1


def test_occluded_and_unlabelled_keypoints():
    kps = np.zeros((21, 3))
    kps[0] = (40, 40, 1)  # labelled but occluded: positive
    kps[1] = (80, 40, 0)  # not labelled: nothing
    t = encode_sample(Sample(1, "a", 161, 161, "hand", [Annotation("hand", kps)]), config=CFG)
    assert (t.cif_conf[0] == 1).sum() == 9 and (t.cif_conf[1] == 1).sum() == 0


def test_occluded_keypoints_can_be_ignored_instead_of_positive():
    cfg = FieldConfig(occluded="ignore")
    kps = np.zeros((21, 3))
    kps[0] = (40, 40, 1)    # occluded: its patch is ignored for type 0, nothing else
    kps[1] = (80, 40, 2)    # visible: positive as always
    hidden = Annotation("hand", kps)
    other = np.zeros((21, 3))
    other[0] = (48, 40, 2)  # another hand's visible wrist one cell away: its cells stay positive
    t = encode_sample(Sample(1, "a", 161, 161, "hand", [hidden, Annotation("hand", other)]), config=cfg)
    alone = encode_sample(Sample(1, "a", 161, 161, "hand", [hidden]), config=cfg)
    assert (alone.cif_conf[0] == 1).sum() == 0 and np.isnan(alone.cif_conf[0]).sum() == 9
    assert np.isnan(alone.cif_conf[1:]).sum() == 0 and (alone.cif_conf[1] == 1).sum() == 9
    # the bone between the occluded wrist and the visible joint is still a target
    assert (alone.caf_conf[0] == 1).any()
    assert (t.cif_conf[0] == 1).sum() == 9  # the visible wrist's own patch
    assert np.isfinite(t.cif_conf[0]).sum() == t.cif_conf[0].size - 3  # the hidden patch minus the overlap
    with pytest.raises(ValueError, match="occluded"):
        encode_sample(Sample(1, "a", 161, 161, "hand", [hidden]), config=FieldConfig(occluded="drop"))


@pytest.mark.parametrize("model", ["hand-body-nzl", "body-mpii", "hand"])
def test_flip_consistency(model):
    """Encoding a mirrored sample equals mirroring the encoded targets."""
    rng = np.random.default_rng(3)
    anns = [posed_instance(model, (rng.uniform(60, 260), rng.uniform(60, 260)), rng.uniform(60, 160),
                           angle=rng.uniform(-0.5, 0.5)) for _ in range(3)]
    for a in anns:
        a.keypoints[:, :2] += rng.uniform(-3, 3, size=(len(a.keypoints), 2))
    sample = Sample(1, "a", 321, 241, model, anns, ignore_boxes=[[10, 20, 50, 30]])
    direct = encode_sample(hflip_sample(sample), config=CFG)
    mirrored = hflip_targets(encode_sample(sample, config=CFG), model, 321)
    for name, arr in direct.to_dict().items():
        np.testing.assert_allclose(arr, getattr(mirrored, name), atol=1e-4, err_msg=name)
