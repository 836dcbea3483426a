"""The fields debugger (show-fields) and the loss-curve plot (plot-log)."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from pifhands.cli.main import main
from pifhands.synthetic import scene as synthetic
from pifhands.annotations.sample import Sample
from pifhands.training.augment import AugmentConfig
from pifhands.training.datasets import EpochSampler, PoseDataset
from pifhands.fields.meta import FieldConfig
from pifhands.network.checkpoint import save_checkpoint
from pifhands.network.model import create_network
from pifhands.training.field_views import training_view
from pifhands.viz.fields import (IGNORED, NEGATIVE, POSITIVE, render_caf_panel, render_cif_panel,
                                 render_overview, state_counts, state_image)

SMALL = replace(synthetic.PRESETS["bench"], width=161, height=129, people=(1, 2))
AUG = AugmentConfig(crop_size=97, base_scale=0.75)


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(1)
    return create_network("hand", backbone="compact-tiny").eval()


@pytest.fixture(scope="module")
def pair():
    """A small training image with two labelled hands (image 1 of the split)."""
    image, sample = next(synthetic.iter_samples(SMALL, "train", 1, "hand", start=1))
    assert sum(a.n_labelled > 0 for a in sample.annotations) == 2
    return image, sample


def test_state_image_keeps_three_states_apart():
    conf = np.array([[1.0, 0.0], [np.nan, 1.0]], dtype=np.float32)
    img = state_image(conf)
    assert tuple(img[0, 0]) == pytest.approx(POSITIVE) and tuple(img[0, 1]) == pytest.approx(NEGATIVE)
    assert tuple(img[1, 0]) == pytest.approx(IGNORED)
    assert state_counts(conf) == {"positive": 2, "negative": 1, "ignored": 1}


def test_view_is_what_training_sees(net, pair):
    """Same augmentation draw and targets as the training loader's item (index, seed)."""
    image, sample = pair
    seeds = EpochSampler(1, 0, 2).order()[1]
    item_image, item_targets, _ = PoseDataset([(image, sample)], AUG, FieldConfig())[(0, int(seeds[0]))]
    view = training_view(net, image, sample, AUG, FieldConfig(), seed=int(seeds[0]))
    assert np.array_equal(view.image, item_image.numpy().transpose(1, 2, 0))
    for name, value in view.targets.to_dict().items():
        assert np.array_equal(value, item_targets[name].numpy(), equal_nan=True), name
    assert view.cif.shape[2:] == view.targets.cif_conf.shape[1:] == (13, 13)


def test_panels_show_targets_masks_and_predictions(tmp_path, net, pair):
    image, sample = pair
    masked = Sample(**{**sample.__dict__, "ignore_boxes": np.array([[0.0, 0.0, 60.0, 40.0]])})
    view = training_view(net, image, masked, AUG, FieldConfig(), seed=0, train=False, description="test")
    assert state_counts(view.targets.cif_conf[0])["ignored"] > 0  # the ignore box is visible as a mask
    k = next(k for k in range(21) if (np.nan_to_num(view.targets.cif_conf[k]) > 0.5).any())
    paths = [render_cif_panel(view, k, tmp_path / "cif.png"), render_caf_panel(view, 0, tmp_path / "caf.png"),
             render_overview(view, tmp_path / "ov.png", "cif"), render_overview(view, tmp_path / "ovb.png", "caf")]
    for p in paths:
        assert p.stat().st_size > 5000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError):
        render_overview(view, tmp_path / "x.png", "nothing")


def test_show_fields_command(tmp_path, net, capsys):
    ck = tmp_path / "model.pt"
    save_checkpoint(ck, net, {"model": "hand", "dataset": "synthetic",
                              "data": {"synthetic_preset": "sign", "train_images": 10,
                                       "cache_dir": str(tmp_path / "no-cache")},
                              "augment": AUG.to_dict(), "train": {"seed": 3}})
    out = tmp_path / "fields"
    assert main(["show-fields", "--checkpoint", str(ck), "--index", "2", "--types", "wrist", "4",
                 "--bones", "0", "--out", str(out), "--epoch", "1"]) == 0
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == ["caf_00_wrist-thumb1.png", "cif_00_wrist.png", "cif_04_thumb4.png", "overview_caf.png",
                     "overview_cif.png"]
    assert "synthetic/sign/train #2" in capsys.readouterr().out
    assert main(["show-fields", "--checkpoint", str(ck), "--types", "nope", "--out", str(out)]) == 2
    assert main(["show-fields", "--checkpoint", str(ck), "--types", "none", "--bones", "none", "--no-overview",
                 "--no-augment", "--out", str(tmp_path / "empty")]) == 0
    assert not list((tmp_path / "empty").glob("*.png"))


def _write_log(path: Path) -> None:
    lines = [json.dumps({"type": "config", "config": {}})]
    for step in range(10, 210, 10):
        loss = {"cif.conf": 100.0 / step, "cif.reg": 50.0 + step * 0.01, "caf.conf": 20.0 / step,
                "total": 170.0 / step + 50.0, "lr": 1e-3, "grad_norm": 5.0}
        lines.append(json.dumps({"type": "train", "epoch": step // 100, "step": step, "images_seen": 8 * step,
                                 "train_seconds": step * 0.5, "loss": loss}))
        if step % 100 == 0:
            lines.append(json.dumps({"type": "val", "step": step, "train_seconds": step * 0.5, "AP": step / 400,
                                     "AR": step / 300, "val_loss": 3.0,
                                     "val_losses": {"cif.conf": 1.5, "total": 3.0}}))
    lines.append('{"type": "train", "step": 210, "loss": {"cif.co')  # a run killed mid-write
    path.write_text("\n".join(lines) + "\n")


def test_plot_log_command(tmp_path, capsys):
    from pifhands.cli.plot_log import loss_terms, moving_average, read_log_records

    log = tmp_path / "run" / "log.jsonl"
    log.parent.mkdir()
    _write_log(log)
    records, bad = read_log_records(log)
    assert bad == 1 and loss_terms(records) == ["cif.conf", "cif.reg", "caf.conf", "total"]
    assert main(["plot-log", str(log.parent), "--x", "minutes"]) == 0
    text = capsys.readouterr().out
    assert "1 unreadable lines skipped" in text and "20 training and 2 validation records" in text
    assert (tmp_path / "run" / "loss_terms.png").stat().st_size > 10000
    assert main(["plot-log", str(log), "--terms", "cif.conf", "--out", str(tmp_path / "one.png"), "--smooth", "3"]) == 0
    assert (tmp_path / "one.png").is_file()
    assert main(["plot-log", str(log), "--terms", "nope"]) == 2
    assert main(["plot-log", str(tmp_path / "missing.jsonl")]) == 2
    ma = moving_average(np.array([1.0, np.nan, 3.0, 5.0]), 3)
    assert ma[0] == pytest.approx(1.0) and ma[1] == pytest.approx(2.0) and ma[2] == pytest.approx(4.0)
