"""show-masks says which source has nothing to draw in the chosen split, and fails when none has."""
from __future__ import annotations

import pytest

from pifhands.cli.main import main


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """A data root: Panoptic-like images in the train split only, MPII+NZL-like ones in both."""
    from pifhands.synthetic.layouts import write_layout

    root = tmp_path_factory.mktemp("root")
    write_layout(root / "synthetic-panoptic", "panoptic", 2, preset="default", split="train")
    for split in ("train", "val"):
        write_layout(root / "synthetic-mpii-nzl", "mpii-nzl", 2, preset="default", split=split)
    return root


def test_a_source_without_samples_in_the_split_fails_with_its_name(root, tmp_path, capsys):
    code = main(["show-masks", "--data-root", str(root), "--dataset", "synthetic-panoptic", "--split", "val",
                 "--model", "hand", "--panel", "96", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and not list(tmp_path.glob("*.png"))
    assert "synthetic-panoptic has no samples in split 'val'" in err and "no figure drawn" in err


def test_the_other_sources_are_drawn_and_the_empty_one_named(root, tmp_path, capsys):
    code = main(["show-masks", "--data-root", str(root), "--dataset", "synthetic-mpii-nzl+synthetic-panoptic",
                 "--split", "val", "--images", "1", "--model", "hand", "--panel", "96", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    names = [p.name for p in tmp_path.glob("*.png")]
    assert code == 0 and len(names) == 1 and names[0].startswith("masks_synthetic-mpii-nzl_"), names
    assert "synthetic-panoptic has no samples in split 'val'" in err
