"""Command errors: one line naming the fix, exit status 2 for usage errors and 1 for failures, no
traceback unless --debug; numbers checked where they are parsed."""
from __future__ import annotations

import json

import pytest
import torch

from pifhands.cli.main import main
from pifhands.network.checkpoint import save_checkpoint
from pifhands.network.model import create_network


def _status(argv: list[str]) -> int:
    """main()'s exit status, also where argparse exits."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


@pytest.fixture(scope="module")
def hand_checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ck") / "hand.pt"
    save_checkpoint(path, create_network("hand", backbone="compact-tiny").eval(),
                    {"model": "hand", "augment": {"base_scale": 0.5}})
    return path


@pytest.mark.parametrize("argv, needle", [
    (["eval", "--oracle", "--model", "hnd"], "unknown keypoint model 'hnd'"),
    (["grid", "--oracle", "--model", "hnd"], "unknown keypoint model 'hnd'"),
    (["eval", "--oracle", "--images", "1", "--seed-threshold", "-0.5"], "between 0 and 1"),
    (["eval", "--oracle", "--images", "1", "--instance-threshold", "5"], "between 0 and 1"),
    (["eval", "--oracle", "--images", "0"], "positive integer"),
    (["eval", "--checkpoint", "CK", "--long-edge", "0"], "positive integer"),
    (["eval", "--checkpoint", "CK", "--long-edge", "-5"], "positive integer"),
    (["grid", "--checkpoint", "CK", "--scale", "0"], "positive number"),
    (["scan-scale", "--checkpoint", "CK", "--long-edge", "0"], "positive integer"),
    (["train", "--out", "OUT", "--max-minutes", "-1"], "positive number"),
    (["train", "--out", "OUT", "--epochs", "0"], "positive integer"),
    (["train", "--out", "OUT", "--lr", "nan"], "NaN"),
    (["eval", "--bogus"], "unrecognized arguments"),
])
def test_usage_errors_are_one_line_with_status_2(argv, needle, hand_checkpoint, tmp_path, capsys):
    argv = [str(hand_checkpoint) if a == "CK" else str(tmp_path / "run") if a == "OUT" else a for a in argv]
    assert _status(argv) == 2
    err = _one_line_error(capsys)
    assert needle in err
    assert not (tmp_path / "run").exists()  # nothing ran


def test_device_without_gpu_is_a_usage_error(hand_checkpoint, capsys):
    if torch.cuda.is_available():
        pytest.skip("this machine has a GPU")
    assert _status(["eval", "--checkpoint", str(hand_checkpoint), "--images", "1", "--device", "cuda"]) == 2
    assert "use --device cpu" in _one_line_error(capsys)


def test_junk_checkpoint_is_one_line(tmp_path, capsys):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(bytes(range(256)) * 20)
    assert _status(["eval", "--checkpoint", str(junk), "--images", "1"]) == 2
    assert str(junk) in _one_line_error(capsys)


def test_unexpected_failure_is_one_line_with_status_1_and_debug_shows_it(monkeypatch, capsys):
    import pifhands.cli.eval as eval_cli

    def broken(args, model):
        raise RuntimeError("something inside\nbroke")

    monkeypatch.setattr(eval_cli, "run_predictions", broken)
    assert _status(["eval", "--predictions", "x.json", "--model", "hand"]) == 1
    err = _one_line_error(capsys)
    assert "RuntimeError: something inside broke" in err and "--debug" in err
    with pytest.raises(RuntimeError):
        main(["--debug", "eval", "--predictions", "x.json", "--model", "hand"])


def test_no_progress_is_accepted_by_every_long_command():
    from pifhands.cli.main import build_parser

    parser = build_parser()
    for command in ("eval", "grid", "train", "scan-scale", "synth"):
        args = parser.parse_args([command, "--no-progress"] + {"eval": [], "grid": [], "synth": ["--out", "x"],
                                                                "train": ["--out", "x"],
                                                                "scan-scale": ["--checkpoint", "c",
                                                                               "--long-edge", "9"]}[command])
        assert args.no_progress is True


def test_eval_of_a_model_that_predicts_nothing_writes_stats(hand_checkpoint, tmp_path, capsys):
    """Point 1: an untrained network finds nothing; eval still ends with a table and stats.json,
    and the empty result has every figure a non-empty one has (0 where ground truth exists)."""
    out = tmp_path / "stats.json"
    assert main(["eval", "--checkpoint", str(hand_checkpoint), "--images", "2", "--seed-threshold", "1.0",
                 "--no-progress", "--output", str(out)]) == 0
    stats = json.loads(out.read_text())
    assert stats["n_predictions"] == 0 and stats["AP"] == 0.0
    assert stats["AP_small"] in (0.0, -1.0) and stats["AP_large"] in (0.0, -1.0)
    assert 0.0 in (stats["AP_small"], stats["AP_large"])
    assert set(stats["metrics"]["oks"]["all"]) >= {"AP", "AR", "AP_small", "AP_large", "AR_small", "AR_large"}


def test_default_eval_images_fit_a_cpu():
    from pifhands.cli.main import build_parser

    assert build_parser().parse_args(["eval", "--oracle"]).images <= 50


def test_synth_help_shows_the_file_pattern_once(capsys):
    with pytest.raises(SystemExit):
        main(["synth", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "images/%06d.jpg" in out and "%%" not in out


@pytest.mark.parametrize("flag", [["--long-edge", "0"], ["--long-edge", "-5"], ["--scale", "0"],
                                  ["--batch-size", "0"]])
def test_predict_refuses_sizes_that_make_no_image(flag, hand_checkpoint, tmp_path, capsys):
    assert _status(["predict", str(tmp_path), "--checkpoint", str(hand_checkpoint), "-o", str(tmp_path / "o"),
                    *flag]) == 2
    assert "must be a positive" in _one_line_error(capsys)
    assert not (tmp_path / "o").exists()
