"""`pifhands synth`'s progress bar counts every image it writes, in every layout."""
from __future__ import annotations

import re

import pytest

from pifhands.cli.main import main


@pytest.mark.parametrize("layout", ["mpii", "coco"])
def test_progress_bar_ends_at_the_image_count(tmp_path, capsys, layout):
    assert main(["synth", "--layout", layout, "--images", "5", "--workers", "1",
                 "--out", str(tmp_path / layout)]) in (0, None)
    counts = re.findall(r"(\d+)/5 ", capsys.readouterr().err)
    assert counts and counts[-1] == "5", counts
