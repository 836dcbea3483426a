"""The masking strategies end to end: strategy -> encoder targets -> the real composite loss.

Random network outputs stand in for a network: every check is on the loss value and on its
gradient with respect to those outputs, cell by cell. The composite loss is a sum of per-cell
terms, so "no loss in a region" is tested two ways: the gradient is exactly zero there, and the
loss does not change at all (bit for bit) when the outputs in that region are replaced.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from pifhands.annotations.sample import Annotation, Sample
from pifhands.masking import strategies as st
from pifhands.masking.inspection import ignored_pixels
from pifhands.fields.encoder import encode_sample
from pifhands.fields.meta import FieldConfig, field_shape
from pifhands.network.heads import HeadConfig
from pifhands.network.losses import LossConfig, composite_loss
from pifhands.skeletons import get_model

from .helpers import posed_instance

CFG = FieldConfig()
HEAD = HeadConfig(stride=CFG.stride)
W = H = 8 * 24 + 1  # 193 px, a 25 x 25 grid


def _targets(sample: Sample) -> dict[str, torch.Tensor]:
    t = encode_sample(sample, W, H, CFG).to_dict()
    return {k: torch.from_numpy(v)[None] for k, v in t.items()}


def _raw(model: str, seed: int = 0) -> dict[str, torch.Tensor]:
    km = get_model(model)
    gh, gw = field_shape(W, H, CFG.stride)
    g = torch.Generator().manual_seed(seed)
    return {"cif": torch.randn(1, km.n_keypoints, 5, gh, gw, generator=g).requires_grad_(True),
            "caf": torch.randn(1, len(km.bones), 9, gh, gw, generator=g).requires_grad_(True)}


def _loss_and_grads(raw: dict[str, torch.Tensor], tg: dict[str, torch.Tensor]):
    total, parts = composite_loss(raw, tg, HEAD, LossConfig(focal_gamma=1.0))
    total.backward()
    return total.detach(), parts, raw["cif"].grad[0].abs().sum(dim=1), raw["caf"].grad[0].abs().sum(dim=1)


def _replaced(raw: dict[str, torch.Tensor], cif_cells: torch.Tensor, caf_cells: torch.Tensor, seed: int = 1):
    """A copy of the outputs with the given (field, i, j) cells replaced by other random values."""
    g = torch.Generator().manual_seed(seed)
    out = {}
    for key, cells in (("cif", cif_cells), ("caf", caf_cells)):
        v = raw[key].detach().clone()
        other = 5.0 * torch.randn(v.shape, generator=g)
        m = cells[None, :, None].expand_as(v)
        v[m] = other[m]
        out[key] = v.requires_grad_(True)
    return out


def _cell_pixels(inside_px: np.ndarray) -> torch.Tensor:
    """(gh, gw) bool: the cells whose pixel (j * stride, i * stride) is True in a (H, W) pixel mask."""
    gh, gw = field_shape(W, H, CFG.stride)
    iy = np.arange(gh) * CFG.stride
    ix = np.arange(gw) * CFG.stride
    return torch.from_numpy(inside_px[np.ix_(iy, ix)])


def _hand(center, size, visibility=2.0, **extra) -> Annotation:
    a = posed_instance("hand", center, size, visibility)
    a.extra.update(extra)
    return a


# ---- privileged masking ----------------------------------------------------------------------------
def _privileged_sample() -> tuple[Sample, Sample]:
    """An MPII+NZL-like frame: person 0 annotated (left hand), person 1 only in MPII; privileged applied."""
    annotated = _hand((60.0, 60.0), 40.0, is_left=True, person=0, mpii_annorect_idx=0, is_mpii=True,
                      mpii_image="x.jpg")
    sample = Sample(1, "x.jpg", W, H, "hand", [annotated], source="mpii-nzl",
                    extra={"is_mpii": True, "mpii_image": "x.jpg"})
    body = np.zeros((16, 3))
    body[15] = (130.0, 140.0, 2)  # left wrist
    body[14] = (100.0, 140.0, 2)  # left elbow
    other = st.MpiiPerson(body=body, annorect_idx=1, head_box=[120, 20, 150, 60])
    me = np.zeros((16, 3))
    me[15] = (annotated.keypoints[0, 0], annotated.keypoints[0, 1], 2)
    index = {"x.jpg": [st.MpiiPerson(body=me, annorect_idx=0), other]}
    masked = st.privileged([sample], index)[0]
    return sample, masked


def test_privileged_region_gives_exactly_zero_loss_and_gradient():
    sample, masked = _privileged_sample()
    assert len(masked.ignore_boxes) == 1  # the other person's left hand (their right wrist is not labelled)
    tg = _targets(masked)
    ignored_px = ignored_pixels(masked)
    cells = _cell_pixels(ignored_px)
    assert cells.sum() > 20
    # the encoder turned the region into ignored cells for every type and bone
    assert torch.isnan(tg["cif_conf"][0][:, cells]).all() and torch.isnan(tg["caf_conf"][0][:, cells]).all()
    raw = _raw("hand")
    total, parts, gcif, gcaf = _loss_and_grads(raw, tg)
    assert torch.isfinite(total) and total > 0
    assert (gcif[:, cells] == 0).all() and (gcaf[:, cells] == 0).all()
    assert (gcif[:, ~cells] > 0).all()  # every other cell is supervised (negative or positive)
    # replacing the outputs in the ignored region changes nothing, bit for bit
    raw2 = _replaced(raw, cells.expand(gcif.shape[0], -1, -1), cells.expand(gcaf.shape[0], -1, -1))
    total2, parts2, _, _ = _loss_and_grads(raw2, tg)
    assert torch.equal(total, total2) and parts == parts2
    # and without the strategy the same cells do carry loss
    _, _, gcif0, _ = _loss_and_grads(_raw("hand"), _targets(sample))
    assert (gcif0[:, cells] > 0).all()


def test_annotated_keypoints_inside_an_ignore_region_keep_their_loss():
    """Rule 4 of the encoder: a labelled hand under a neighbour's ignore box stays positive."""
    sample, _ = _privileged_sample()
    box = np.array([[30.0, 30.0, 60.0, 60.0]])  # over the annotated hand
    masked = Sample(**{**sample.__dict__, "ignore_boxes": box})
    tg = _targets(masked)
    positive = (tg["cif_conf"][0] == 1)
    assert positive.any()
    _, _, gcif, _ = _loss_and_grads(_raw("hand"), tg)
    assert (gcif[positive] > 0).all()


# ---- types the source does not annotate ----------------------------------------------------------
def _panoptic_nzl_sample(with_left_coordinates: bool) -> Sample:
    """A Panoptic-like hand-body-nzl sample: right-hand types known, everything else not."""
    km = get_model("hand-body-nzl")
    known = np.zeros(km.n_keypoints, dtype=bool)
    known[21:42] = True
    full = posed_instance("hand-body-nzl", (96.0, 96.0), 150.0)
    kps = full.keypoints.copy()
    if not with_left_coordinates:
        kps[~known] = 0.0
    ann = Annotation("hand-body-nzl", kps, known=known.copy())
    return Sample(2, "p.jpg", W, H, "hand-body-nzl", [ann], known_types=known, source="panoptic")


@pytest.mark.parametrize("with_left_coordinates", [False, True])
def test_unannotated_types_contribute_zero_loss_everywhere(with_left_coordinates):
    sample = _panoptic_nzl_sample(with_left_coordinates)
    km = get_model("hand-body-nzl")
    known = sample.known_types
    bones = np.asarray(km.bones)
    bone_known = known[bones[:, 0]] & known[bones[:, 1]]
    tg = _targets(sample)
    assert torch.isnan(tg["cif_conf"][0][~torch.from_numpy(known)]).all()
    assert (tg["cif_conf"][0][torch.from_numpy(known)] == 1).any()
    raw = _raw("hand-body-nzl")
    total, parts, gcif, gcaf = _loss_and_grads(raw, tg)
    assert (gcif[~known] == 0).all() and (gcaf[~bone_known] == 0).all()
    assert (gcif[known] > 0).all() and (gcaf[bone_known] > 0).all()
    gh, gw = gcif.shape[1:]
    cif_cells = torch.from_numpy(~known)[:, None, None].expand(-1, gh, gw)
    caf_cells = torch.from_numpy(~bone_known)[:, None, None].expand(-1, gh, gw)
    total2, parts2, _, _ = _loss_and_grads(_replaced(raw, cif_cells, caf_cells), tg)
    assert torch.equal(total, total2) and parts == parts2


# ---- inverse masking -------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["hand", "hand-body-nzl"])
def test_inverse_masking_leaves_loss_only_inside_the_hand_boxes(model):
    if model == "hand":
        anns = [_hand((50.0, 60.0), 36.0, is_left=False), _hand((140.0, 130.0), 30.0, is_left=False)]
        sample = Sample(3, "p.jpg", W, H, "hand", anns, known_types=np.ones(21, bool), source="panoptic")
    else:
        sample = _panoptic_nzl_sample(False)
    masked = st.inverse_masking([sample])[0]
    boxes = masked.extra["masking"]["supervised_boxes"]
    assert len(boxes) == len(sample.annotations)
    inside_px = ~np.asarray(masked.ignore_mask)
    cells = _cell_pixels(inside_px)
    assert 0 < cells.sum() < 0.5 * cells.numel()
    tg = _targets(masked)
    raw = _raw(model)
    total, parts, gcif, gcaf = _loss_and_grads(raw, tg)
    assert total > 0
    assert (gcif[:, ~cells] == 0).all() and (gcaf[:, ~cells] == 0).all()
    known = masked.types_known()
    assert (gcif[known][:, cells] > 0).all()  # inside the boxes every known type is supervised
    assert (gcif[~known] == 0).all()          # ... and the unknown ones nowhere
    nf, nb = gcif.shape[0], gcaf.shape[0]
    total2, parts2, _, _ = _loss_and_grads(_replaced(raw, (~cells).expand(nf, -1, -1), (~cells).expand(nb, -1, -1)), tg)
    assert torch.equal(total, total2) and parts == parts2


def test_inverse_mask_survives_augmentation():
    """The lazy mask converts wherever numpy reads it: through the training augmentation and encoder."""
    from pifhands.training.augment import AugmentConfig, augment

    sample = Sample(3, "p.jpg", W, H, "hand", [_hand((50.0, 60.0), 36.0, is_left=False)],
                    known_types=np.ones(21, bool), source="panoptic")
    masked = st.inverse_masking([sample])[0]
    image = np.zeros((H, W, 3), np.uint8)
    out, aug = augment(image, masked, AugmentConfig(crop_size=129, rotate_degrees=0, flip_probability=0.0,
                                                   scale_range=(1.0, 1.0), crop_bias=1.0, jitter=0.0),
                       np.random.default_rng(0))
    mask = np.asarray(aug.ignore_mask)
    assert mask.shape == (129, 129) and mask.any() and not mask.all()
    vis = aug.annotations[0].visible
    xy = np.round(aug.annotations[0].keypoints[vis, :2]).astype(int)
    inside = (xy >= 0).all(axis=1) & (xy < 129).all(axis=1)
    assert not mask[xy[inside, 1], xy[inside, 0]].any()  # the hand itself is supervised
    t = encode_sample(aug, 129, 129, CFG)
    assert np.isnan(t.cif_conf).any() and (t.cif_conf == 1).any()
