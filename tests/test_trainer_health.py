"""The checkpoint kept after a diverged run holds good weights."""
from __future__ import annotations

import pytest
import torch

from pifhands.network.checkpoint import load_network
from pifhands.training.trainer import Trainer, TrainingDiverged
from tests.test_train import tiny_config, toy_records


def test_a_huge_learning_rate_never_leaves_a_bad_last_checkpoint(tmp_path):
    torch.set_num_threads(1)
    conf = tiny_config(epochs=6, val_images=0, checkpoint_every=1)
    conf["optim"].update(optimizer="sgd", lr=1e4, warmup_steps=0, clip_grad_norm=0)
    t = Trainer(conf, tmp_path, toy_records(4), progress=False)
    with pytest.raises(TrainingDiverged) as info:
        t.run()
    assert "step" in str(info.value)
    if not (tmp_path / "last.pt").is_file():  # diverged before the first checkpoint
        assert "no checkpoint was written" in str(info.value)
        return
    assert "is untouched" in str(info.value)
    net = load_network(tmp_path / "last.pt")
    for name, v in net.state_dict().items():
        assert not v.is_floating_point() or bool(torch.isfinite(v).all()), name
    image = torch.from_numpy(toy_records(1, seed=5)[0][0]).permute(2, 0, 1)[None].float() / 255.0
    with torch.no_grad():
        fields = net(image)
    for part in fields:
        assert bool(torch.isfinite(part).all())


def test_save_refuses_weights_that_give_non_finite_fields(tmp_path):
    conf = tiny_config(epochs=1, val_images=0)
    t = Trainer(conf, tmp_path, toy_records(2), progress=False)
    t.run()
    good = (tmp_path / "last.pt").read_bytes()
    with torch.no_grad():
        for p in t.net.parameters():
            p.mul_(1e30)  # finite, but the fields overflow
    with pytest.raises(TrainingDiverged, match="untouched"):
        t.save(tmp_path / "last.pt")
    assert (tmp_path / "last.pt").read_bytes() == good
