import json

import pytest

from pifhands.cli.main import main
from pifhands.synthetic import scene as synthetic
from pifhands.evaluation.oracle import run_oracle
from tests.helpers import FIXTURES



@pytest.mark.parametrize("model", ["hand", "hand-body-nzl", "body-mpii"])
def test_oracle_on_bench_images_is_nearly_perfect(model):
    samples = [s for _, s in synthetic.iter_samples("bench", "val", 25, model)]
    clean = run_oracle(samples, model)
    assert clean["AP"] >= 0.97, clean
    noisy = run_oracle(samples, model, noise=1.0)
    assert noisy["AP"] >= 0.9, noisy
    assert noisy["oracle_noise"] == 1.0 and clean["oracle_noise"] == 0.0


def test_eval_command_writes_stats(tmp_path, capsys):
    out = tmp_path / "stats.json"
    assert main(["eval", "--oracle", "--model", "hand", "--images", "5", "--output", str(out)]) == 0
    stats = json.loads(out.read_text())
    for key in ("AP", "AP50", "AP75", "AR", "decoder_ms_median"):
        assert key in stats
    assert stats["images"] == 5 and stats["AP"] > 0.9
    assert "AP" in capsys.readouterr().out


def test_eval_command_needs_something_to_evaluate(capsys):
    assert main(["eval", "--model", "hand", "--images", "2"]) == 2
    assert "--oracle" in capsys.readouterr().err


@pytest.mark.skipif(not (FIXTURES / "mmpose_samples").is_dir(), reason="shared fixtures not available")
@pytest.mark.parametrize("model,dataset,path,instance_threshold", [
    ("hand", "freihand", "mmpose_samples/freihand/test_freihand.json", None),
    ("hand", "rhd", "mmpose_samples/rhd/test_rhd.json", None),
    ("hand", "onehand10k", "mmpose_samples/onehand10k/test_onehand10k.json", None),  # wrists unlabelled
    ("hand", "coco-wholebody", "mmpose_samples/coco/test_coco_wholebody.json", None),
    # people whose hands COCO-WholeBody marks invalid are body-only instances: 6 of 46 joints
    # score about 0.13, below the default instance threshold (0.15)
    ("hand-body-nzl", "coco-wholebody", "mmpose_samples/coco/test_coco_wholebody.json", "0.01"),
    ("body-mpii", "coco-wholebody", "mmpose_samples/coco/test_coco_wholebody.json", None),  # derived pelvis, thorax
    ("hand", "mpii-nzl", "mmpose_samples/panoptic/test_panoptic.json", None),
    ("hand-body-nzl", "mpii-nzl", "mmpose_samples/panoptic/test_panoptic.json", None),  # no arms: hands join
    ("body-mpii", "mpii", "mmpose_samples/mpii/test_mpii.json", None),
    ("body-mpii", "mpii", "mpii_val_mat/detections.mat", None),
])
def test_oracle_on_real_annotations(model, dataset, path, instance_threshold, tmp_path):
    if not (FIXTURES / path).exists():
        pytest.skip(f"fixture {path} not available")
    out = tmp_path / "stats.json"
    extra = ["--instance-threshold", instance_threshold] if instance_threshold else []
    assert main(["eval", "--oracle", "--model", model, "--dataset", dataset,
                 "--annotations", str(FIXTURES / path), "--output", str(out)] + extra) == 0
    assert json.loads(out.read_text())["AP"] >= 0.99
