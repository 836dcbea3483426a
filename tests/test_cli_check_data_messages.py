"""check-data says what it looked for."""
from __future__ import annotations

import json

from pifhands.cli.main import main


def test_a_folder_without_a_readable_file_names_the_formats_looked_for(tmp_path, capsys):
    folder = tmp_path / "panoptic"
    folder.mkdir()
    (folder / "test_panoptic.json").write_text(json.dumps({"images": [], "annotations": [], "categories": []}))
    assert main(["check-data", "--data-root", str(tmp_path), "--no-hash"]) == 1
    out = capsys.readouterr().out
    assert "panoptic-v143" in out and "test_panoptic.json" in out


def test_an_empty_root_lists_the_documented_folder_names(tmp_path, capsys):
    assert main(["check-data", "--data-root", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "mpii-nzl" in err and "panoptic" in err
    assert "hand_labels" not in err and "hand143_panopticdb" not in err
