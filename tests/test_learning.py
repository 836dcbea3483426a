"""The engine learns: a network fits one synthetic scene crop, and decoding it scores high OKS AP.

A check of the whole chain heads -> losses -> decoded fields -> greedy decoder -> OKS scoring on
one consistent example: if the losses and the decoder disagreed about what a field means (an
offset measured from another origin, a spread in other units, a flipped confidence), the
network would fit its targets and the decoded skeletons would still miss.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from pifhands.synthetic import scene as synthetic
from pifhands.annotations.sample import Sample
from pifhands.training.augment import augment
from pifhands.training.datasets import to_float
from pifhands.evaluation.coco import evaluate_oks
from pifhands.fields.encoder import encode_sample
from pifhands.network.losses import cif_positive_fit, composite_loss
from pifhands.network.model import NetworkConfig, PoseNetwork
from pifhands.inference.predictor import Predictor
from pifhands.skeletons import get_model
from pifhands.training import recipe as cfg
from pifhands.training.trainer import build_optimizer


def _in_crop(sample: Sample, width: int, height: int) -> Sample:
    """The crop's ground truth for scoring: instances wholly inside kept, partly inside crowd, outside dropped."""
    anns = []
    for a in sample.annotations:
        xy = a.keypoints[a.visible, :2]
        inside = (xy[:, 0] >= 0) & (xy[:, 0] <= width - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= height - 1)
        if inside.all():
            anns.append(a)
        elif inside.any():
            anns.append(replace(a, iscrowd=True))
    return replace(sample, annotations=anns)


def _crop_with_hands(c: dict, min_positive: int = 40):
    """A recipe-augmented training crop of a bench scene holding a whole hand, its targets and scoring truth."""
    fc, ac = cfg.field_config(c), cfg.augment_config(c)
    rng = np.random.default_rng(3)
    for image, sample in synthetic.iter_samples("bench", "train", 6, c["model"]):
        for _ in range(4):
            crop, s = augment(image, sample, ac, rng, train=True)
            t = encode_sample(s, crop.shape[1], crop.shape[0], fc).to_dict()
            truth = _in_crop(s, crop.shape[1], crop.shape[0])
            whole = [a for a in truth.annotations if not a.iscrowd and a.visible.sum() >= 18]
            if (t["cif_conf"] == 1).sum() >= min_positive and whole:
                return crop, truth, t
    raise AssertionError("no bench crop with a whole hand")


def test_the_network_fits_one_crop_and_its_decoding_scores_high_ap():
    torch.manual_seed(0)
    c = cfg.load_recipe("hand")
    crop, sample, targets = _crop_with_hands(c)
    x = to_float(torch.from_numpy(crop).permute(2, 0, 1)[None])
    tg = {k: torch.from_numpy(v)[None] for k, v in targets.items()}
    net = PoseNetwork("hand", NetworkConfig.from_dict(c["network"]))
    opt = build_optimizer(net, cfg.Recipe.from_config(c).optim)
    for g in opt.param_groups:
        g["lr"] = float(c["optim"]["lr"])
    loss_cfg = cfg.loss_config(c)
    net.train()
    first = None
    for _ in range(120):
        total, parts = composite_loss(net(x), tg, net.config.head, loss_cfg)
        first = parts["total"] if first is None else first
        opt.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), float(c["optim"]["clip_grad_norm"]))
        opt.step()
    assert parts["total"] < 0.5 * first
    net.eval()
    with torch.no_grad():
        raw = net(x)
    conf, err = cif_positive_fit(raw["cif"], tg, net.config.head)
    assert float(conf.median()) > 0.5, "confidence at the positive cells did not rise"
    assert float(err.median()) < 1.5, "positions did not fit (median error in px)"
    # the decoder reads what the losses taught: the fitted crop decodes to its own ground truth
    predictor = Predictor(net, decoder=cfg.decoder_settings(c, "synthetic"), scale=1.0)
    predictions = {sample.image_id: predictor.predict_arrays([crop])[0].annotations}
    stats = evaluate_oks([sample], predictions, get_model("hand"))
    assert stats["AP"] > 0.5, stats
