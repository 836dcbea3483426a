"""One checkpoint, every road, one answer.

A small `hand-body-nzl` checkpoint written by the trainer (its stored recipe: trained on the
synthetic world at base_scale 0.25, `decoder.synthetic` low enough to find instances,
`decoder.default` much stricter) decodes the same synthetic images into the same instances,
coordinates and scores, by each road: `Predictor(checkpoint)`, `pifhands predict` with PyTorch and
with ONNX Runtime after `pifhands export`, `pifhands eval --checkpoint`, a 1x1 `pifhands grid` at
the recipe's thresholds (and its plain evaluation), `pifhands scan-scale` at the training size and
the trainer's validation. Roads that print only metrics are observed at the library call they
make with the predictions they score. A seed threshold raised in the stored recipe's
`decoder.synthetic` changes every road alike.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import pytest
import torch

pytest.importorskip("onnx")          # the export road
pytest.importorskip("onnxruntime")   # and its backend

from pifhands.cli.main import main  # noqa: E402
from pifhands.decoder import DecoderConfig  # noqa: E402
from pifhands.inference.predictor import Predictor  # noqa: E402
from pifhands.inference.thresholds import stored_decoder_config  # noqa: E402
from pifhands.synthetic import scene as synthetic  # noqa: E402
from pifhands.training import recipe as cfg  # noqa: E402
from pifhands.training.trainer import Trainer  # noqa: E402

MODEL = "hand-body-nzl"
IMAGES = 3
BASE_SCALE = 0.25
#: the training dataset's thresholds (the ones every road must use) and a stricter default
SYNTHETIC = {"seed_threshold": 0.9, "instance_threshold": 0.0, "keypoint_threshold": 0.0,
             "cif_threshold": 0.1, "caf_threshold": 0.1}
DEFAULT = {"seed_threshold": 0.98, "instance_threshold": 0.1, "keypoint_threshold": 0.15}
#: ONNX Runtime against PyTorch: fields agree to about 1e-6, decoded positions to far below this
RTOL, ATOL = 1e-3, 1e-2

Instances = dict[int, list[tuple[np.ndarray, float]]]   # image id -> (keypoints (K, 3), score), best first


def _config(seed_threshold: float) -> dict[str, Any]:
    c = cfg.load_recipe(MODEL)
    c["dataset"] = "synthetic"
    c["network"].update(backbone="compact-tiny", pretrained=None)
    c["augment"].update(crop_size=97, base_scale=BASE_SCALE)
    c["train"].update(epochs=1, batch_size=2, workers=0, val_images=IMAGES, threads=1, device="cpu")
    c["optim"].update(ema_decay=0)
    c["decoder"] = {"default": dict(DEFAULT), "synthetic": {**SYNTHETIC, "seed_threshold": seed_threshold}}
    return c


def _as_instances(predictions: dict[int, list]) -> Instances:
    return {int(k): sorted(((np.asarray(a.keypoints, np.float64), float(a.score)) for a in v),
                           key=lambda x: -x[1]) for k, v in predictions.items()}


def _written_instances(folder: Path) -> Instances:
    """The instances of the JSON files `pifhands predict` wrote (one per image, named by its stem)."""
    out: Instances = {}
    for f in sorted(folder.glob("*.json")):
        record = json.loads(f.read_text())
        out[int(Path(record["file_name"]).stem)] = sorted(
            ((np.asarray(d["keypoints"], np.float64).reshape(-1, 3), float(d["score"])) for d in record["annotations"]),
            key=lambda x: -x[1])
    return out


def assert_same_instances(expected: Instances, got: Instances, road: str) -> None:
    """Every image has the same instances: each expected one matched by one of `got` (near-equal
    scores may come in either order)."""
    assert set(got) == set(expected), f"{road}: images {sorted(got)} != {sorted(expected)}"
    for image_id, want in expected.items():
        have = list(got[image_id])
        assert len(have) == len(want), f"{road}, image {image_id}: {len(have)} instances, expected {len(want)}"
        for kp, score in want:
            match = next((i for i, (k2, s2) in enumerate(have) if np.isclose(s2, score, rtol=RTOL, atol=1e-4)
                          and np.allclose(k2, kp, rtol=RTOL, atol=ATOL)), None)
            assert match is not None, f"{road}, image {image_id}: no instance like the one of score {score:.5f}"
            have.pop(match)


class _Spy:
    """Wraps a library function a road calls and keeps what the road scored."""

    def __init__(self, monkeypatch, module: Any, name: str, keep: Callable[[tuple, dict, Any], Any]) -> None:
        self.seen: list[Any] = []
        real = getattr(module, name)

        def spy(*args, **kwargs):
            out = real(*args, **kwargs)
            self.seen.append(keep(args, kwargs, out))
            return out

        monkeypatch.setattr(module, name, spy)


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict[str, Any]:
    """The images (arrays and PNG files) and two trainer-written checkpoints of one network: the
    second with decoder.synthetic.seed_threshold raised."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("cross_road")
    pairs = list(synthetic.iter_samples("bench", "val", IMAGES, MODEL))
    folder = root / "images"
    folder.mkdir()
    for image, sample in pairs:
        cv2.imwrite(str(folder / f"{sample.image_id}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    trainers, checkpoints = {}, {}
    for name, seed in (("low", SYNTHETIC["seed_threshold"]), ("high", 0.95)):
        trainer = Trainer(_config(seed), root / name, pairs, pairs, progress=False)
        if trainers:
            trainer.net.load_state_dict(trainers["low"].net.state_dict())
        else:
            # heads strong enough that the untrained network's fields vary with the image
            with torch.no_grad():
                torch.manual_seed(0)
                for head in (trainer.net.cif.conv, trainer.net.caf.conv):
                    head.weight.copy_(100.0 * torch.randn_like(head.weight) / head.weight[0].numel() ** 0.5)
                    head.bias.zero_()
        trainer.save(root / name / "last.pt")
        trainers[name], checkpoints[name] = trainer, root / name / "last.pt"
    yield {"root": root, "pairs": pairs, "folder": folder, "trainers": trainers, "checkpoints": checkpoints}
    torch.set_num_threads(threads)


def _predict_roads(folder: Path, ck: str, tmp_path: Path) -> dict[str, Instances]:
    """`pifhands predict` with PyTorch, and with ONNX Runtime after `pifhands export`, on the image folder."""
    out = {}
    assert main(["predict", str(folder), "--checkpoint", ck, "-o", str(tmp_path / "torch"), "--no-progress"]) == 0
    out["predict"] = _written_instances(tmp_path / "torch")
    onnx = tmp_path / "model.onnx"
    assert main(["export", "--checkpoint", ck, "--onnx", str(onnx)]) == 0
    assert main(["predict", str(folder), "--checkpoint", ck, "-o", str(tmp_path / "ort"), "--no-progress",
                 "--backend", "onnxruntime", "--onnx", str(onnx)]) == 0
    out["predict --backend onnxruntime"] = _written_instances(tmp_path / "ort")
    return out


def _roads(world: dict[str, Any], which: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> dict[str, Instances]:
    """The instances each road decodes from checkpoint `which` on the world's images."""
    from pifhands.evaluation import networks, scale_scan
    from pifhands.evaluation.grid import search as grid_search

    ck, pairs = str(world["checkpoints"][which]), world["pairs"]
    data = ["--dataset", "synthetic", "--preset", "bench", "--split", "val", "--images", str(IMAGES)]
    out: dict[str, Instances] = {}

    preds = Predictor(ck).predict_arrays([im for im, _ in pairs])
    out["Predictor"] = _as_instances({int(s.image_id): p.annotations for (_, s), p in zip(pairs, preds)})

    out.update(_predict_roads(world["folder"], ck, tmp_path))

    scored = _Spy(monkeypatch, networks, "predict_pairs", lambda a, k, done: dict(done.predictions))
    assert main(["eval", "--checkpoint", ck, *data, "--output", str(tmp_path / "eval.json"), "--no-progress"]) == 0
    out["eval --checkpoint"] = _as_instances(scored.seen.pop())

    rows = _Spy(monkeypatch, grid_search, "score_combination", lambda a, k, row: dict(a[1]))
    assert main(["grid", "--checkpoint", ck, *data, "--cache-precision", "float32", "--out", str(tmp_path / "grid"),
                 "--no-progress"]) == 0
    assert len(rows.seen) == 1, "a 1x1 grid at the recipe's thresholds"
    out["grid"] = _as_instances(rows.seen.pop())
    out["grid plain evaluation"] = _as_instances(scored.seen.pop())
    grid = json.loads((tmp_path / "grid" / "grid.json").read_text())
    assert grid["scale"] == BASE_SCALE

    scan = _Spy(monkeypatch, scale_scan, "predict_pairs", lambda a, k, done: dict(done.predictions))
    assert main(["scan-scale", "--checkpoint", ck, *data, "--out", str(tmp_path / "scan"), "--no-progress"]) == 0
    out["scan-scale"] = _as_instances(scan.seen.pop())
    result = json.loads((tmp_path / "scan" / "scale.json").read_text())
    assert [r["scale"] for r in result["results"]] == [BASE_SCALE]

    stats = world["trainers"][which].validate()
    assert stats["n_images"] == IMAGES
    out["trainer validation"] = _as_instances(scored.seen.pop())
    assert not scored.seen and not rows.seen and not scan.seen
    return out


@pytest.fixture(scope="module")
def roads(world) -> dict[str, dict[str, Instances]]:
    """Each checkpoint's instances by every road."""
    out = {}
    for which in world["checkpoints"]:
        with pytest.MonkeyPatch.context() as monkeypatch:
            out[which] = _roads(world, which, monkeypatch, world["root"] / f"roads_{which}")
    return out


def _check_roads(roads: dict[str, Instances]) -> Instances:
    expected = roads["Predictor"]
    assert sum(len(v) for v in expected.values()) > 0, \
        "the checkpoint must find instances for the test to mean anything"
    for road, got in roads.items():
        assert_same_instances(expected, got, road)
    return expected


def test_every_road_decodes_the_same_instances(world, roads):
    from pifhands.inference.export import read_onnx_artefact
    from pifhands.network.checkpoint import read_checkpoint

    ck = world["checkpoints"]["low"]
    stored = read_checkpoint(ck)["meta"]["config"]
    wanted = stored_decoder_config(stored)
    assert wanted == DecoderConfig().updated(**SYNTHETIC)  # the training dataset's section, not decoder.default
    assert Predictor(str(ck)).decoder_config == wanted and Predictor(str(ck)).scale == BASE_SCALE
    found = _check_roads(roads["low"])
    # the export carries the settings the rule gives for the training dataset, and the rule's inputs
    meta = read_onnx_artefact(world["root"] / "roads_low" / "model.onnx").meta
    assert meta["decoder"] == wanted.to_dict()
    assert meta["decoder_dataset"] == "synthetic" and meta["recipe_decoder"] == stored["decoder"]
    # the decoder.default thresholds (what Predictor used to take) would not give these instances
    strict = Predictor(str(ck), decoder=stored_decoder_config(stored, "default")).predict_arrays(
        [im for im, _ in world["pairs"]])
    assert sum(len(p.annotations) for p in strict) < sum(len(v) for v in found.values())


def test_a_threshold_changed_in_the_stored_recipe_changes_every_road_alike(roads):
    low, high = _check_roads(roads["low"]), _check_roads(roads["high"])
    n_low, n_high = sum(len(v) for v in low.values()), sum(len(v) for v in high.values())
    assert 0 < n_high < n_low


@pytest.fixture(scope="module")
def zoom_checkpoint(world) -> Path:
    """The `low` network with a hand zoom network (random weights, a mean-pose prior) in its checkpoint."""
    from pifhands.handzoom.config import ZoomConfig
    from pifhands.handzoom.network import HandZoomNet
    from pifhands.handzoom.stage import zoom_state
    from pifhands.skeletons.builtin import HAND_POSE

    config = ZoomConfig()
    pose = np.asarray(HAND_POSE, np.float64)
    mean_pose = 0.2 * config.crop_size + 0.6 * config.crop_size * (pose - pose.min(0)) / np.ptp(pose, axis=0).max()
    torch.manual_seed(3)
    net = HandZoomNet(config, mean_pose).eval()
    with torch.no_grad():
        net.head.bias.normal_()
    trainer = Trainer(_config(SYNTHETIC["seed_threshold"]), world["root"] / "zoom", world["pairs"], world["pairs"],
                      progress=False)
    trainer.net.load_state_dict(world["trainers"]["low"].net.state_dict())
    trainer.zoom_entry = zoom_state(net)
    trainer.save(world["root"] / "zoom" / "last.pt")
    return world["root"] / "zoom" / "last.pt"


def test_the_zoom_network_in_a_checkpoint_is_applied_alike_by_every_road_that_predicts(world, zoom_checkpoint,
                                                                                   tmp_path, monkeypatch):
    """`Predictor`, `predict` (PyTorch and ONNX Runtime), `eval` and `scan-scale` re-estimate the same
    hands with the checkpoint's zoom network; `--no-hand-zoom` gives the scene network's instances."""
    from pifhands.evaluation import networks, scale_scan

    ck, pairs = str(zoom_checkpoint), world["pairs"]
    data = ["--dataset", "synthetic", "--preset", "bench", "--split", "val", "--images", str(IMAGES)]
    images = [im for im, _ in pairs]
    zoomed = Predictor(ck).predict_arrays(images)
    assert Predictor(ck).hand_zoom is not None
    expected = _as_instances({int(s.image_id): p.annotations for (_, s), p in zip(pairs, zoomed)})
    scene = _as_instances({int(s.image_id): p.annotations
                           for (_, s), p in zip(pairs, Predictor(ck, hand_zoom=False).predict_arrays(images))})
    moved = [not np.allclose(a[0], b[0]) for i in expected for a, b in zip(expected[i], scene[i])]
    assert any(moved), "the zoom network must move some joints for the test to mean anything"

    roads = _predict_roads(world["folder"], ck, tmp_path)
    scored = _Spy(monkeypatch, networks, "predict_pairs", lambda a, k, done: dict(done.predictions))
    assert main(["eval", "--checkpoint", ck, *data, "--output", str(tmp_path / "eval.json"), "--no-progress"]) == 0
    roads["eval --checkpoint"] = _as_instances(scored.seen.pop())
    scan = _Spy(monkeypatch, scale_scan, "predict_pairs", lambda a, k, done: dict(done.predictions))
    assert main(["scan-scale", "--checkpoint", ck, *data, "--out", str(tmp_path / "scan"), "--no-progress"]) == 0
    roads["scan-scale"] = _as_instances(scan.seen.pop())
    assert json.loads((tmp_path / "scan" / "scale.json").read_text())["hand_zoom"] is True
    for road, got in roads.items():
        assert_same_instances(expected, got, road)
    assert main(["scan-scale", "--checkpoint", ck, *data, "--out", str(tmp_path / "scan0"), "--no-progress",
                 "--no-hand-zoom"]) == 0
    assert_same_instances(scene, _as_instances(scan.seen.pop()), "scan-scale --no-hand-zoom")
