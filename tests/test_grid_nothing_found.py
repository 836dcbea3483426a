"""A grid where nothing is found recommends nothing and writes no recipe; its colour bars tell
their ticks apart."""
from __future__ import annotations

import json

import torch

from pifhands.cli.main import main
from pifhands.evaluation.grid import recommend
from pifhands.network.checkpoint import save_checkpoint
from pifhands.network.model import create_network
from pifhands.viz import heatmaps


def _rows(ap: float):
    return [{"seed_threshold": s, "instance_threshold": i, "keypoint_threshold": 0.1, "AP": ap, "AR": ap,
             "duplicate_rate": 0.0, "miss_rate": 1.0} for s in (0.1, 0.2) for i in (0.1, 0.3)]


def test_all_zero_ap_recommends_nothing():
    assert recommend(_rows(0.0)) is None
    assert recommend(_rows(0.2)) is not None


def test_colour_bar_ticks_are_distinct_for_a_flat_grid(monkeypatch, tmp_path):
    figures = []
    monkeypatch.setattr(heatmaps, "save_figure", lambda fig, path, **kw: figures.append(fig) or path)
    heatmaps.plot_heatmaps(_rows(0.0), tmp_path, metrics={"AP": True})
    fig = figures[0]
    fig.canvas.draw()
    bar_axes = fig.axes[-1]
    labels = [t.get_text() for t in bar_axes.get_yticklabels() if t.get_text()]
    assert len(labels) >= 2 and len(set(labels)) == len(labels), labels


def test_grid_write_config_refuses_when_nothing_is_found(tmp_path, capsys):
    torch.manual_seed(0)
    ck = tmp_path / "hand.pt"
    save_checkpoint(ck, create_network("hand", backbone="compact-tiny").eval(),
                    {"model": "hand", "augment": {"base_scale": 0.5}})
    recipe = tmp_path / "recipe.json"
    recipe.write_text('{"model": "hand"}\n')
    status = main(["grid", "--checkpoint", str(ck), "--images", "2", "--seed-threshold", "1.0",
                   "--instance-threshold", "0.5", "--no-baseline", "--no-progress", "--out", str(tmp_path / "g"),
                   "--write-config", "--recipe-file", str(recipe)])
    captured = capsys.readouterr()
    assert status == 1
    assert "nothing recommended" in captured.out and "recipe was not changed" in captured.err
    assert recipe.read_text() == '{"model": "hand"}\n'
    assert json.loads((tmp_path / "g" / "grid.json").read_text())["recommended"] is None


def test_grid_write_config_stores_a_setting_that_finds_something(tmp_path):
    recipe = tmp_path / "recipe.json"
    recipe.write_text('{"model": "hand"}\n')
    assert main(["grid", "--oracle", "0.3", "--model", "hand", "--images", "2", "--seed-threshold", "0.1", "0.3",
                 "--no-baseline", "--no-progress", "--out", str(tmp_path / "g"), "--write-config",
                 "--recipe-file", str(recipe)]) == 0
    result = json.loads((tmp_path / "g" / "grid.json").read_text())
    assert result["recommended"]["AP"] > 0
    written = json.loads(recipe.read_text())["decoder"]["synthetic"]
    assert written["seed_threshold"] == result["recommended"]["seed_threshold"]


def test_nothing_found_message_is_true_to_the_table():
    from pifhands.cli.grid import nothing_found

    silent = [dict(r, predictions_per_image=0.0) for r in _rows(0.0)]
    assert "finds no instance" in nothing_found(silent)
    busy = [dict(r, predictions_per_image=p) for r, p in zip(_rows(0.0), (2.0, 3.5, 5.8, 4.0))]
    message = nothing_found(busy)
    assert "no instance" not in message
    assert "no combination reaches AP > 0" in message and "5.8 per image" in message
