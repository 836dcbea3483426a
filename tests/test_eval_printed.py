"""What `eval` prints: one summary table (the AP once), PCK and AUC in one unit, and an empty size bin
said in words, not as pycocotools' -1; the stats file keeps every figure."""
from __future__ import annotations

import json
import re

from pifhands.cli.main import main
from pifhands.evaluation.protocols import format_protocol
from pifhands.evaluation.report import format_report


def test_eval_prints_the_ap_once_and_pck_and_auc_in_percent(tmp_path, capsys):
    out = tmp_path / "stats.json"
    assert main(["eval", "--oracle", "--model", "hand", "--images", "3", "--no-progress", "--output", str(out)]) == 0
    printed = capsys.readouterr().out
    ap = f"{json.loads(out.read_text())['AP']:.3f}"
    ap_lines = [line for line in printed.splitlines() if re.search(rf"\b{ap}\b", line)]
    assert len(ap_lines) == 1, printed
    assert not re.search(r"^\s+AP\s+\d", printed, re.M), printed  # no second, two-column summary
    header, row = next((line, nxt) for line, nxt in zip(printed.splitlines(), printed.splitlines()[1:])
                       if "PCK@0.2" in line and "AUC" in line)
    cells = dict(zip(header.split(), row.split()))
    assert float(cells["AUC"]) > 1.0 and float(cells["PCK@0.2"]) > 1.0  # both in %
    assert "PCK and AUC in %" in printed
    stats = json.loads(out.read_text())
    assert stats["metrics"]["protocol"]["results"]["all"]["AP"] == stats["AP"]  # the stats file keeps them all
    assert 0.0 <= stats["metrics"]["hands"]["hand"]["AUC"] <= 1.0


def _oks(small):
    return {"model": "hand", "dataset": "synthetic", "n_images": 1, "n_gt_instances": 1, "n_predictions": 1,
            "oks": {"all": {"AP": 0.5, "AP50": 1.0, "AP75": 0.0, "AR": 0.5, "AP_small": small, "AP_large": 0.5,
                            "n_gt": 1}}}


def test_an_empty_size_bin_is_printed_as_n_a_with_its_reason():
    text = format_report(_oks(-1.0))
    assert "-1.000" not in text and "n/a" in text and "no ground truth in that size bin" in text
    assert "n/a" not in format_report(_oks(0.25))
    protocol = {"protocol": "oks-handbox", "chosen": "asked for", "reproduces": "none",
                "results": {"all": {"AP": 0.5, "AP_small": -1.0, "AP_large": 0.5}}}
    text = format_protocol(protocol)
    assert "-1.000" not in text and "no ground truth in that size bin" in text
