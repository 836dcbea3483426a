"""The run's figures keep the validation loss (whole images) off the training loss's axes
and the logged means are the means of the steps they cover."""
from __future__ import annotations

import numpy as np

from pifhands.viz import curves


def _capture(monkeypatch):
    figures = []

    def keep(fig, path, **kw):
        figures.append(fig)
        return path

    monkeypatch.setattr(curves, "save_figure", keep)
    return figures


def _axes_with_line_label(fig, label: str):
    return [ax for ax in fig.axes if any(line.get_label() == label for line in ax.get_lines())]


def test_loss_png_draws_validation_loss_on_its_own_axes(monkeypatch, tmp_path):
    figures = _capture(monkeypatch)
    steps = np.arange(1, 11)
    curves.plot_training_loss(steps, {"total": 100.0 / steps, "cif.conf": 50.0 / steps}, tmp_path / "loss.png",
                              val_steps=[5, 10], val_loss=[800.0, 700.0])
    fig = figures[0]
    train_axes = _axes_with_line_label(fig, "total")
    val_axes = _axes_with_line_label(fig, "val total")
    assert len(train_axes) == 1 and len(val_axes) == 1 and train_axes[0] is not val_axes[0]
    assert "whole images" in val_axes[0].get_ylabel()


def test_plot_log_panels_draw_validation_on_a_second_axis(monkeypatch, tmp_path):
    figures = _capture(monkeypatch)
    x = np.arange(1.0, 31.0)
    curves.plot_loss_panels(x, {"total": 100.0 / x}, tmp_path / "p.png", xlabel="step",
                            val_x=np.array([10.0, 20.0, 30.0]), val_terms={"total": np.array([900.0, 850.0, 800.0])})
    fig = figures[0]
    train_axes = _axes_with_line_label(fig, "train")
    val_axes = _axes_with_line_label(fig, "validation (whole images, right axis)")
    assert len(train_axes) == 1 and len(val_axes) == 1 and train_axes[0] is not val_axes[0]
    # the training axis is scaled to the training values, not stretched to the validation ones
    assert train_axes[0].get_ylim()[1] < 200.0


def test_logged_means_cover_exactly_their_steps_across_an_epoch_end(tmp_path):
    from pifhands.training.log import read_log
    from pifhands.training.trainer import Trainer
    from tests.test_train import tiny_config, toy_records

    conf = tiny_config(epochs=2, log_every=2, val_images=0)  # 3 steps an epoch: records at steps 2, 3, 4, 6
    conf["optim"].update(warmup_steps=20, schedule="constant")  # all six steps in the warm-up
    t = Trainer(conf, tmp_path, toy_records(6), progress=False)
    seen = []
    real = t.train_step

    def recording(images, targets):
        parts = real(images, targets)
        seen.append(parts["lr"])
        return parts

    t.train_step = recording
    t.run()
    logged = [r["loss"]["lr"] for r in read_log(tmp_path / "log.jsonl") if r["type"] == "train"]
    assert np.allclose(logged, [np.mean(seen[0:2]), seen[2], seen[3], np.mean(seen[4:6])])
    assert all(b >= a for a, b in zip(logged, logged[1:]))  # warm-up: the learning rate rises
