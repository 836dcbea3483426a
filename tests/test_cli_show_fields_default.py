"""show-fields draws the two overviews by default, detail panels only when asked."""
from __future__ import annotations

import torch

from pifhands.cli.main import main
from pifhands.network.checkpoint import save_checkpoint
from pifhands.network.model import create_network


def test_show_fields_writes_overviews_only_unless_asked(tmp_path):
    torch.manual_seed(0)
    ck = tmp_path / "model.pt"
    save_checkpoint(ck, create_network("hand", backbone="compact-tiny").eval(),
                    {"model": "hand", "dataset": "synthetic", "augment": {"crop_size": 97, "base_scale": 0.75},
                     "data": {"synthetic_preset": "sign", "train_images": 0, "cache_dir": str(tmp_path / "c")}})
    out = tmp_path / "fields"
    assert main(["show-fields", "--checkpoint", str(ck), "--no-augment", "--dpi", "40", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.glob("*.png")) == ["overview_caf.png", "overview_cif.png"]


def test_types_and_bones_all_none_and_names():
    from pifhands.cli.show_fields import _pick

    names = ["wrist", "thumb1", "thumb2"]
    assert _pick(None, names, "type") == [] and _pick(["none"], names, "type") == []
    assert _pick(["all"], names, "type") is None  # render_all: every one
    assert _pick(["thumb2", "0"], names, "type") == [2, 0]
