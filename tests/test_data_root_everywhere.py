"""A real dataset is named the same way on every command that reads ground truth: --dataset NAME
with --data-root DIR (as `pifhands train` takes it), or --annotations FILE_OR_DIR."""
import argparse
import json

import pytest

from pifhands.cli.common import pair_source
from pifhands.cli.main import build_parser, main


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    from pifhands.synthetic.layouts import write_layout

    root = tmp_path_factory.mktemp("data") / "datasets"
    write_layout(root / "synthetic-mpii", "mpii", 3, preset="bench", split="val")
    return root


@pytest.mark.parametrize("command", ["train", "eval", "grid", "scan-scale", "show-fields"])
def test_every_command_that_reads_a_dataset_takes_data_root(command):
    parser = build_parser()
    required = {"train": ["--out", "o"], "scan-scale": ["--checkpoint", "c"], "show-fields": ["--checkpoint", "c"]}
    args = parser.parse_args([command, *required.get(command, []), "--dataset", "mpii", "--data-root", "d"])
    assert args.data_root == "d"


def _namespace(**kw) -> argparse.Namespace:
    base = dict(dataset="synthetic-mpii", preset="bench", split="val", images=3, annotations=None, data_root=None,
                format=None)
    return argparse.Namespace(**{**base, **kw})


def test_data_root_gives_the_samples_that_annotations_give(root):
    annotations = root / "synthetic-mpii" / "annot" / "valid.json"
    by_root = [s for _, s in pair_source(_namespace(data_root=str(root)), "body-mpii")]
    by_file = [s for _, s in pair_source(_namespace(annotations=str(annotations)), "body-mpii")]
    assert len(by_root) == len(by_file) > 0
    assert [s.file_name for s in by_root] == [s.file_name for s in by_file]


def test_grid_scores_the_same_by_data_root_and_by_annotations(root, tmp_path, capsys):
    annotations = root / "synthetic-mpii" / "annot" / "valid.json"
    common = ["grid", "--oracle", "0", "--model", "body-mpii", "--dataset", "synthetic-mpii", "--images", "3",
              "--seed-threshold", "0.2", "--instance-threshold", "0.1", "--no-progress", "--no-baseline"]
    assert main(common + ["--data-root", str(root), "--out", str(tmp_path / "a")]) == 0
    assert main(common + ["--annotations", str(annotations), "--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "grid.json").read_text())["rows"]
    b = json.loads((tmp_path / "b" / "grid.json").read_text())["rows"]
    assert [r["AP"] for r in a] == [r["AP"] for r in b] and a[0]["AP"] > 0.5
    capsys.readouterr()
    assert main(common + ["--data-root", str(root), "--annotations", str(annotations)]) == 2
    assert "not both" in capsys.readouterr().err


def test_a_real_dataset_without_its_folder_says_where_it_looked(tmp_path, capsys):
    assert main(["grid", "--oracle", "0", "--model", "body-mpii", "--dataset", "mpii", "--data-root",
                 str(tmp_path / "nowhere"), "--no-progress", "--no-baseline"]) == 2
    err = capsys.readouterr().err
    assert "--data-root" in err and "nowhere" in err
