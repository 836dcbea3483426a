"""The trainer reads --strategy and --dataset-weights and trains on mixed, masked sources."""
import json

import pytest

from pifhands.cli.main import main


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("root")
    for layout in ("mpii-nzl", "mpii", "panoptic"):
        for split, n in (("train", 4), ("val", 2)):
            assert main(["synth", "--layout", layout, "--split", split, "--images", str(n), "--preset", "bench",
                         "--out", str(root / f"synthetic-{layout}")]) == 0
    return root


@pytest.mark.parametrize("strategy,dataset", [("privileged", "synthetic-mpii-nzl"),
                                              ("fusion", "synthetic-mpii-nzl+synthetic-panoptic")])
def test_training_with_a_strategy(data_root, tmp_path, strategy, dataset):
    out = tmp_path / "run"
    args = ["train", "--model", "hand-body-nzl", "--dataset", dataset, "--strategy", strategy,
            "--data-root", str(data_root), "--out", str(out), "--backbone", "compact-tiny", "--epochs", "1",
            "--val-images", "1", "--batch-size", "2", "--crop-size", "129", "--no-progress"]
    if "+" in dataset:
        args += ["--dataset-weights", "0.5,0.5"]
    assert main(args) == 0
    config = json.loads((out / "log.jsonl").read_text().splitlines()[0])
    config = config.get("config", config)
    assert config["data"]["strategy"] == strategy
    assert (out / "last.pt").is_file()


def test_trainer_draws_sources_by_their_weights(tmp_path):
    """A FusedRecords training set keeps its weighted sampler in the trainer (weights 1 : 0 -> only
    the first source's records are drawn)."""
    from pifhands.synthetic import scene as synthetic
    from pifhands.masking.mixing import fuse
    from pifhands.training import recipe as cfg
    from pifhands.training.trainer import Trainer

    pairs = list(synthetic.iter_samples("bench", "val", 4, "hand-body-nzl"))
    a, b = pairs[:2], pairs[2:]
    c = cfg.load_recipe("hand-body-nzl")
    c["network"]["backbone"] = "compact-tiny"
    c["train"].update(batch_size=1, workers=0, val_images=0)
    for weights, allowed in (((1.0, 0.0), {0, 1}), ((0.0, 1.0), {2, 3})):
        fused = fuse([a, b], ["first", "second"], weights)
        trainer = Trainer(c, tmp_path / f"run{weights[0]:g}", fused, progress=False)
        drawn = {int(i if isinstance(i, int) else i[0]) for i in trainer._loader().sampler}
        assert drawn <= allowed and drawn
