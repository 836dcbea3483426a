import json

import pytest

from pifhands.cli.main import main
from pifhands.synthetic import scene as synthetic
from pifhands.evaluation.oracle import run_oracle


def _oracle(model, n, noise):
    samples = [s for _, s in synthetic.iter_samples("bench", "val", n, model)]
    predictions = {}
    stats = run_oracle(samples, model, noise=noise, predictions_out=predictions)
    return stats, predictions


@pytest.mark.parametrize("layout", ["coco-results", "predict-json"])
def test_saved_predictions_rescore_to_the_same_ap(tmp_path, layout):
    stats, predictions = _oracle("hand", 6, noise=1.5)
    assert 0.3 < stats["AP"] < 1.0  # noisy enough that a scoring mistake would show
    if layout == "coco-results":
        results = [dict(a.to_coco(image_id), category_id=1) for image_id, anns in predictions.items() for a in anns]
        path = tmp_path / "results.json"
        path.write_text(json.dumps(results))
    else:
        path = tmp_path / "preds"
        path.mkdir()
        for image_id, anns in predictions.items():
            record = {"image_id": image_id, "model": "hand",
                      "annotations": [a.to_coco(image_id) for a in anns]}
            (path / f"{image_id - 1:06d}.json").write_text(json.dumps(record))
    out = tmp_path / "stats.json"
    assert main(["eval", "--model", "hand", "--images", "6", "--predictions", str(path), "--output", str(out)]) == 0
    rescored = json.loads(out.read_text())
    assert rescored["AP"] == pytest.approx(stats["AP"], abs=1e-12)
    assert rescored["AR"] == pytest.approx(stats["AR"], abs=1e-12)


def test_bad_predictions_file_is_reported(tmp_path, capsys):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps([{"score": 1.0}]))
    assert main(["eval", "--model", "hand", "--images", "2", "--predictions", str(path)]) == 2
    assert "COCO results" in capsys.readouterr().err


def test_exactly_one_mode(capsys):
    assert main(["eval", "--model", "hand", "--images", "2", "--oracle", "--predictions", "x.json"]) == 2
    assert "one of" in capsys.readouterr().err


def test_predict_then_eval_scores_like_eval_checkpoint(tmp_path):
    """`pifhands predict` JSON re-scored with `eval --predictions` gives the AP that `eval
    --checkpoint` gives on the same image files, also where the source numbers its images by
    order and not by file name (the MPII layout: 000000.jpg is image 1)."""
    import torch

    from pifhands.synthetic.layouts import write_layout
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network

    torch.manual_seed(0)
    net = create_network("body-mpii", backbone="compact-tiny").eval()
    ck = tmp_path / "model.pt"
    save_checkpoint(ck, net, {"model": "body-mpii", "augment": {"base_scale": 0.5}})
    folder = tmp_path / "synthetic-mpii"
    write_layout(folder, "mpii", 3, preset="bench", split="val")
    annotations = folder / "annot" / "valid.json"
    thresholds = ["--seed-threshold", "0.005", "--instance-threshold", "0.0", "--keypoint-threshold", "0.0",
                  "--cif-threshold", "0.005", "--caf-threshold", "0.005"]
    preds = tmp_path / "preds"
    assert main(["predict", str(folder / "images"), "--checkpoint", str(ck), "-o", str(preds)] + thresholds) == 0
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["eval", "--predictions", str(preds), "--model", "body-mpii", "--dataset", "synthetic-mpii",
                 "--annotations", str(annotations), "--output", str(a)]) == 0
    assert main(["eval", "--checkpoint", str(ck), "--dataset", "synthetic-mpii", "--annotations", str(annotations),
                 "--output", str(b)] + thresholds) == 0
    sa, sb = json.loads(a.read_text()), json.loads(b.read_text())
    assert sa["n_predictions"] == sb["n_predictions"] > 0
    assert sa["images_with_predictions"] == 3
    for key in ("AP", "AR", "AP50"):
        assert sa[key] == pytest.approx(sb[key], abs=1e-12)


def _predict_folder(tmp_path, n):
    _, predictions = _oracle("hand", n, noise=0.0)
    path = tmp_path / "preds"
    path.mkdir()
    for image_id, anns in predictions.items():
        record = {"image_id": image_id, "model": "hand", "annotations": [a.to_coco(image_id) for a in anns]}
        (path / f"{image_id - 1:06d}.json").write_text(json.dumps(record))
    return path


def test_only_the_images_the_predictions_name_are_scored(tmp_path, capsys):
    path = _predict_folder(tmp_path, 3)
    out = tmp_path / "stats.json"
    assert main(["eval", "--model", "hand", "--images", "6", "--predictions", str(path), "--output", str(out),
                 "--no-progress"]) == 0
    printed = capsys.readouterr().out
    stats = json.loads(out.read_text())
    assert stats["images"] == 3 and stats["images_without_predictions"] == 3
    assert stats["AP"] == pytest.approx(1.0, abs=0.02)
    assert "3 of 6 have no prediction record" in printed
    assert main(["eval", "--model", "hand", "--images", "6", "--predictions", str(path), "--output", str(out),
                 "--no-progress", "--all-images"]) == 0
    every = json.loads(out.read_text())
    assert every["images"] == 6 and every["AR"] < 0.8


def test_predictions_that_name_no_ground_truth_image_are_refused(tmp_path, capsys):
    path = tmp_path / "preds"
    path.mkdir()
    (path / "elsewhere.json").write_text(json.dumps({"file_name": "elsewhere.jpg", "model": "hand",
                                                     "annotations": []}))
    assert main(["eval", "--model", "hand", "--images", "2", "--predictions", str(path), "--no-progress"]) == 2
    assert "name none of the 2 ground-truth images" in capsys.readouterr().err
