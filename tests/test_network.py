"""Backbones, heads, losses and checkpoints."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from pifhands.errors import UserError
from pifhands.fields.encoder import encode_annotations
from pifhands.fields.meta import field_shape
from pifhands.network.backbones import create_backbone, list_backbones
from pifhands.network.checkpoint import load_network, read_checkpoint, save_checkpoint
from pifhands.network.heads import HeadConfig, decode_fields
from pifhands.network.losses import LossConfig, composite_loss
from pifhands.network.model import create_network
from tests.helpers import posed_instance


def _targets(model: str, size: int, n: int = 1):
    anns = [posed_instance(model, (size / 2, size / 2), size / 2)]
    t = encode_annotations(anns, model, size, size).to_dict()
    return {k: torch.from_numpy(np.repeat(v[None], n, axis=0)) for k, v in t.items()}


def test_registry_lists_required_backbones():
    for name in ("compact", "resnet18", "resnet50", "shufflenetv2", "mobilenetv3"):
        assert name in list_backbones()
    with pytest.raises(UserError, match="unknown backbone"):
        create_backbone("nope")


@pytest.mark.parametrize("backbone", ["compact-tiny", "shufflenetv2", "resnet18"])
def test_field_shapes_follow_the_contract(backbone):
    net = create_network("hand", backbone=backbone).eval()
    for side in (65, 97, 50):
        out = net(torch.rand(1, 3, side, side + 16))
        gh, gw = field_shape(side + 16, side, 8)
        assert out["cif"].shape == (1, 21, 5, gh, gw)
        assert out["caf"].shape == (1, 20, 9, gh, gw)


def test_stride16_backbones_report_stride():
    assert create_backbone("mobilenetv3").stride == 16
    assert create_backbone("compact").stride == 8


def test_pretrained_error_is_clear(tmp_path):
    with pytest.raises(UserError, match="path of a weights file"):
        create_backbone("compact", pretrained=True)
    with pytest.raises(UserError, match="does not exist"):
        create_backbone("resnet18", pretrained=str(tmp_path / "missing.pth"))
    # a local weights file is loaded
    import torchvision
    ref = torchvision.models.resnet18()
    torch.save(ref.state_dict(), tmp_path / "r18.pth")
    bb = create_backbone("resnet18", pretrained=str(tmp_path / "r18.pth"))
    assert torch.equal(bb.body[0].weight, ref.conv1.weight)


def test_outputs_mean_the_same_in_train_and_eval():
    net = create_network("hand", backbone="compact-tiny")
    x = torch.rand(1, 3, 65, 65)
    net.eval()
    a = net.fields(x)
    net.train()
    raw = net(x)
    net.eval()
    b = net.decode(raw)
    # BN in train mode uses batch statistics: compare layouts and decoding, not values
    assert a["cif"].shape == b["cif"].shape
    head = HeadConfig()
    cif = decode_fields(torch.zeros(1, 1, 5, 3, 4), head)
    assert torch.allclose(cif[0, 0, 0], torch.full((3, 4), 0.5))
    assert torch.allclose(cif[0, 0, 1], torch.arange(4.0).expand(3, 4) * 8)   # x = j * stride
    assert torch.allclose(cif[0, 0, 2], torch.arange(3.0)[:, None].expand(3, 4) * 8)
    assert (cif[0, 0, 3] >= head.bmin).all()


def test_losses_are_finite_and_named():
    net = create_network("hand", backbone="compact-tiny")
    tg = _targets("hand", 97, n=2)
    total, parts = composite_loss(net(torch.rand(2, 3, 97, 97)), tg, net.config.head)
    assert np.isfinite(parts["total"])
    for f in ("cif", "caf"):
        for term in ("conf", "reg", "scale"):
            assert f"{f}.{term}" in parts and np.isfinite(parts[f"{f}.{term}"])
    assert parts["cif.reg"] > 0


def test_ignored_cells_give_zero_loss_and_zero_gradient():
    torch.manual_seed(0)
    k, h, w = 21, 5, 6
    raw = {"cif": torch.randn(1, k, 5, h, w, requires_grad=True),
           "caf": torch.randn(1, 20, 9, h, w, requires_grad=True)}
    nan = float("nan")
    tg = {"cif_conf": torch.full((1, k, h, w), nan), "cif_xy": torch.full((1, k, 2, h, w), nan),
          "cif_scale": torch.full((1, k, h, w), nan), "caf_conf": torch.full((1, 20, h, w), nan),
          "caf_xy1": torch.full((1, 20, 2, h, w), nan), "caf_xy2": torch.full((1, 20, 2, h, w), nan),
          "caf_scale1": torch.full((1, 20, h, w), nan), "caf_scale2": torch.full((1, 20, h, w), nan)}
    # one positive cell, one negative cell, everything else ignored
    tg["cif_conf"][0, 3, 2, 2] = 1.0
    tg["cif_xy"][0, 3, :, 2, 2] = torch.tensor([17.0, 15.0])
    tg["cif_scale"][0, 3, 2, 2] = 2.0
    tg["cif_conf"][0, 4, 1, 1] = 0.0
    total, parts = composite_loss(raw, tg, HeadConfig(), LossConfig())
    assert parts["caf.conf"] == 0.0 and parts["caf.reg"] == 0.0 and parts["caf.scale"] == 0.0
    total.backward()
    g = raw["cif"].grad
    assert torch.isfinite(g).all() and torch.isfinite(raw["caf"].grad).all()
    assert (raw["caf"].grad == 0).all()
    mask = torch.zeros(k, h, w, dtype=torch.bool)
    mask[3, 2, 2] = mask[4, 1, 1] = True
    assert (g[0].permute(1, 0, 2, 3)[:, ~mask] == 0).all()
    assert g[0, 3, :, 2, 2].abs().sum() > 0 and g[0, 4, 0, 1, 1] != 0
    # an all-ignored image: exactly zero everywhere
    for key in ("cif_conf",):
        tg[key][:] = nan
    raw2 = {k2: v.detach().clone().requires_grad_(True) for k2, v in raw.items()}
    total2, parts2 = composite_loss(raw2, tg, HeadConfig())
    total2.backward()
    assert float(total2.detach()) == 0.0 and (raw2["cif"].grad == 0).all()


def test_checkpoint_is_self_describing_and_weights_only(tmp_path):
    net = create_network("hand-body-nzl", backbone="compact-tiny")
    p = tmp_path / "c.pt"
    save_checkpoint(p, net, {"model": "hand-body-nzl"}, epoch=3)
    data = torch.load(p, weights_only=True)
    assert data["meta"]["keypoint_model"] == "hand-body-nzl"
    assert data["meta"]["keypoint_model_data"]["keypoints"][0] == "left_wrist"
    assert data["meta"]["network"]["backbone"] == "compact-tiny"
    assert read_checkpoint(p)["meta"]["epoch"] == 3
    net2 = load_network(p)
    x = torch.rand(1, 3, 65, 65)
    net.eval()
    assert torch.equal(net(x)["cif"], net2(x)["cif"])
    assert not list(tmp_path.glob("*.tmp"))
    (tmp_path / "bad.pt").write_text("nope")
    with pytest.raises(UserError):
        read_checkpoint(tmp_path / "bad.pt")


@pytest.mark.parametrize("n_points", [1, 2])
def test_regression_at_selected_cells_equals_the_full_decoding(n_points):
    """The loss decodes only gathered positive cells; it must read what decode_fields gives there."""
    from pifhands.network.heads import regression_at, regression_parts

    head = HeadConfig(stride=8, bmin=1.0)
    torch.manual_seed(0)
    raw = torch.randn(2, 3, 1 + 4 * n_points, 5, 7)
    xy, b, s = regression_parts(raw, n_points, head)
    n, f, i, j = (torch.tensor([0, 1, 1, 0]), torch.tensor([2, 0, 1, 1]),
                  torch.tensor([4, 0, 2, 3]), torch.tensor([6, 0, 3, 1]))
    rows = raw.permute(0, 1, 3, 4, 2)[n, f, i, j]
    xy_at, b_at, s_at = regression_at(rows, j, i, n_points, head)
    # equal up to the last bit of float32 (softplus may vectorise differently on a gathered layout)
    for got, full in ((xy_at, xy[n, f, :, :, i, j]), (b_at, b[n, f, :, i, j]), (s_at, s[n, f, :, i, j])):
        assert torch.allclose(got, full, rtol=1e-6, atol=0)
    # and the absolute position of cell (i, j) with a zero offset is its pixel (8 j, 8 i)
    zero = torch.zeros_like(rows)
    xy0, _, _ = regression_at(zero, j, i, n_points, head)
    assert torch.equal(xy0[:, 0], torch.stack((j * 8.0, i * 8.0), dim=1))
